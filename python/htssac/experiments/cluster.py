"""Ray for a sweep: a local Ray of the sweep's own, or a cluster it joins, with the
workers able to import ``htssac`` (:func:`start_ray`), and the log's line on which it is
(:func:`ray_in_use`)."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

from htssac.training.run_folder import COMMAND_VARIABLE

_PACKAGE = Path(__file__).resolve().parents[1]
"""The ``htssac`` package folder (what ``ship_code`` uploads to a cluster's workers)."""


def _package_path() -> str:
    """The folder that holds the ``htssac`` package (what local workers need on their path)."""
    return str(_PACKAGE.parent)


def start_ray(
    address: str | None,
    ship_code: bool,
    num_cpus: int | None,
    cpus_per_run: float,
    gpus_per_run: float,
) -> tuple[Any, bool]:
    """Ray, joined to ``address`` or a new local one of its own: ``(ray, started_here)``."""
    try:
        import ray
    except ModuleNotFoundError:
        raise ValueError(
            "htssac sweep needs Ray, an optional extra: pip install 'htssac[sweep]'"
        ) from None
    if ray.is_initialized():
        return ray, False
    if address:
        runtime_env = {"py_modules": [str(_PACKAGE)]}
        try:
            ray.init(
                address=address,
                log_to_driver=False,
                runtime_env=runtime_env if ship_code else None,
            )
        except Exception as exc:  # Ray raises many types for a bad address
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            raise ValueError(
                f"cannot join the Ray cluster at {address!r}: {type(exc).__name__}"
                + (f": {first}" if first else "")
            ) from exc
        return ray, True
    # local workers inherit the driver's environment: make htssac importable
    path = os.environ.get("PYTHONPATH", "")
    if _package_path() not in path.split(os.pathsep):
        os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (_package_path(), path) if p)
    os.environ.setdefault("OMP_NUM_THREADS", str(max(1, int(cpus_per_run))))
    # the workers' evaluations record the sweep's command, not their own (provenance)
    os.environ.setdefault(
        COMMAND_VARIABLE, " ".join([os.path.basename(sys.argv[0]), *sys.argv[1:]])
    )
    ray.init(
        address="local",  # our own, also where a cluster already runs on this machine
        num_cpus=num_cpus or os.cpu_count() or 1,
        num_gpus=None if gpus_per_run else 0,
        include_dashboard=False,
        log_to_driver=False,
        logging_level="ERROR",
    )
    return ray, True


def ray_in_use(ray: Any, address: str | None, started_here: bool) -> str:
    """One line for the log: which Ray the runs go to, and its CPUs."""
    cpus = ray.cluster_resources().get("CPU", 0)
    if not started_here:
        return f"ray: the Ray this process had already started ({cpus:g} CPUs)"
    if address:
        return f"ray: joined the cluster at {address!r} ({cpus:g} CPUs)"
    return (
        f"ray: started a local Ray of its own ({cpus:g} CPUs; --address auto joins a running one)"
    )
