"""The machine a run trains on: torch device, thread count, the allocator setting, and
the description of it that a run folder keeps."""

from __future__ import annotations

import ctypes
import os
import platform
from importlib import metadata
from typing import Any

import torch

from .config import TrainConfig
from .run_folder import COMMAND_VARIABLE


def resolve_device(config: TrainConfig) -> torch.device:
    """``config.device`` as a torch device (``auto``: CUDA when present)."""
    if config.device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if config.device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError("device 'cuda' requested but CUDA is not available")
    return torch.device(config.device)


def set_threads(config: TrainConfig) -> None:
    """One intra-op thread unless ``torch_threads`` asks for more.

    On this project's 2-core machine a second thread made a Laikago SAC update 1.4x faster
    while nothing else ran (4.96 vs 6.98 ms), but 1.4x slower with one other busy process
    (10.3 vs 7.2 ms), and ~10x slower when both cores were busy (135 vs 14 ms), because
    OpenMP's threads wait for each other.
    """
    torch.set_num_threads(config.torch_threads or 1)


_MALLOC_TUNED = False


def keep_freed_memory() -> bool:
    """Stop glibc from handing freed heap memory back to the kernel (once per process).

    Every update allocates and frees a few MB of tensors.  With glibc's default, dynamic
    thresholds the top of the heap is trimmed whenever enough of it is free, and the
    next update faults the same pages in again: 0 to 190 page faults per SAC update
    measured, and 3% slower updates on average over four paired training runs (5.71 vs
    5.54 ms).  Blocks up to 32 MiB (glibc's own dynamic maximum) now come from the heap,
    and up to 128 MiB of free heap is kept for reuse.  Process-wide and permanent (glibc
    cannot go back to its dynamic thresholds); a no-op where the C library is not glibc.
    Returns whether the settings are in effect.
    """
    global _MALLOC_TUNED
    if not _MALLOC_TUNED and platform.libc_ver()[0] == "glibc":
        try:
            mallopt = ctypes.CDLL("libc.so.6").mallopt
        except (OSError, AttributeError):
            return False
        m_trim_threshold, m_mmap_threshold = -1, -3  # <malloc.h>
        _MALLOC_TUNED = bool(mallopt(m_mmap_threshold, 32 << 20)) and bool(
            mallopt(m_trim_threshold, 128 << 20)
        )
    return _MALLOC_TUNED


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else what ``platform`` knows)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


BF16_CPU_FLAGS = ("avx512_bf16", "amx_bf16")
"""``/proc/cpuinfo`` flags of the x86 instructions that compute bf16 products natively."""


def cpu_has_bf16() -> bool | None:
    """Whether the CPU computes bf16 products natively (AVX512-BF16 or AMX), or None where
    ``/proc/cpuinfo`` does not say.  Without them torch emulates bf16: a 256x256 bf16
    matmul under autocast took 28 ms against 0.45 ms in fp32 on a 2-vCPU AVX2 AMD EPYC."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return any(flag in line.split() for flag in BF16_CPU_FLAGS)
    except OSError:
        pass
    return None


def bf16_warning(precision: str, device: torch.device) -> str | None:
    """One line to print when ``precision = "bf16"`` will run emulated, and so far slower
    than fp32, on this machine's CPU; None otherwise."""
    if precision != "bf16" or device.type != "cpu" or cpu_has_bf16() is not False:
        return None
    return (
        f"precision 'bf16' on a CPU without bf16 instructions ({' or '.join(BF16_CPU_FLAGS)}"
        f" in /proc/cpuinfo): torch emulates it, tens of times slower than 'fp32' here"
    )


def describe_machine(device: torch.device) -> dict[str, Any]:
    """What a run's wall times depend on: the CPU and how many of it, torch's threads,
    the device (and GPU), and the versions of the libraries that do the work.  The same
    commit runs 3x slower on one 2-vCPU machine than another, so a run's minutes mean
    little without it."""

    def version(package: str) -> str | None:
        try:
            return metadata.version(package)
        except metadata.PackageNotFoundError:
            return None

    from htssac import __version__ as htssac_version

    gpu = torch.cuda.get_device_name(device) if device.type == "cuda" else None
    return {
        "cpu": cpu_model(),
        "cpu_bf16": cpu_has_bf16(),
        "logical_cpus": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "device": str(device),
        "gpu": gpu,
        "os": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": version("numpy"),
        "pybullet": version("pybullet"),
        "htssac": htssac_version,  # the code that runs, not what pip installed
    }


def source_commit(folder: str | os.PathLike[str] = ".") -> dict[str, Any] | None:
    """The git commit checked out in ``folder`` and whether tracked files differ from it
    (``None`` outside a git checkout, or without git): where the code that ran came from,
    when it was installed from that checkout."""
    import subprocess

    def git(*args: str) -> str:
        done = subprocess.run(
            ["git", "-C", str(folder), *args], capture_output=True, text=True, timeout=10
        )
        if done.returncode != 0:
            raise OSError(done.stderr.strip())
        return done.stdout.strip()

    try:
        commit = git("rev-parse", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "modified": dirty}


def provenance(device: torch.device | None = None) -> dict[str, Any]:
    """Where a result came from: the checkout's commit (:func:`source_commit`), the
    command line, the time (UTC) and the machine (:func:`describe_machine`)."""
    import sys
    import time

    # a sweep's Ray workers run a worker's argv: the sweep names its own command for them
    command = os.environ.get(COMMAND_VARIABLE) or " ".join(
        [os.path.basename(sys.argv[0]), *sys.argv[1:]]
    )
    return {
        "source": source_commit(),
        "command": command,
        "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": describe_machine(device or torch.device("cpu")),
    }
