"""A run folder: its file names, the lock, the status file, and where a resume starts.

::

    RUN/config.json    the TrainConfig            RUN/layout.json   the history layout
    RUN/metrics.csv    one row per epoch          RUN/tensorboard/  the same, for TensorBoard
    RUN/status.json    running|finished|failed    RUN/replay.npz    the buffer, at the end
    RUN/checkpoints/latest.pt (+ buffer-<step>.npz) the last checkpoint
    RUN/checkpoints/best.pt  the policy of the best evaluated epoch (``keep_best``)
    RUN/checkpoints/epochs/policy-<step>.pt  every evaluated epoch's policy (``keep_epochs``)
    RUN/checkpoints/confirmed.pt  the epoch ``htssac confirm`` chose; RUN/confirm.json why
    RUN/eval/          htssac evaluate's output   RUN/.lock         held while training
    RUN/eval/policy.pt the actor it evaluated (weights only: what a results store keeps)
    RUN/eval-harder/   the same on the harder terrains (``htssac evaluate --harder``)
    RUN/run.json       a sweep's name for the run (algo, terrain, seed, tag)

Torch-free (the checkpoint file itself is :mod:`.checkpoint`'s), so reports and sweeps
can read run folders without importing the trainer.
"""

from __future__ import annotations

import os
import shutil
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from htssac.choices import CHECKPOINT_CHOICES
from htssac.fileio import atomic_write_json, check_output_folder, read_json_file

from .config import TrainConfig

CONFIG_FILE = "config.json"
LAYOUT_FILE = "layout.json"
METRICS_FILE = "metrics.csv"
STATUS_FILE = "status.json"
REPLAY_FILE = "replay.npz"
TENSORBOARD_DIR = "tensorboard"
CHECKPOINT_DIR = "checkpoints"
LATEST = "latest.pt"
BEST = "best.pt"
CONFIRMED = "confirmed.pt"
CHECKPOINTS = dict(zip(CHECKPOINT_CHOICES, (LATEST, BEST, CONFIRMED), strict=True))
EPOCHS_DIR = "epochs"  # under CHECKPOINT_DIR: every evaluated epoch's policy (keep_epochs)
CONFIRM_FILE = "confirm.json"  # htssac confirm's validation scores and choice
EVAL_DIR = "eval"
HARDER_EVAL_DIR = "eval-harder"  # htssac evaluate --harder's output, laid out as EVAL_DIR
EVAL_FILE = "eval.json"  # under EVAL_DIR: htssac evaluate's settings and results
POLICY_FILE = "policy.pt"  # under EVAL_DIR: the actor htssac evaluate evaluated
LOCK_FILE = ".lock"
RUN_SPEC_FILE = "run.json"
COMMAND_VARIABLE = "HTSSAC_COMMAND"
"""Environment variable through which a sweep tells its local workers the command that
started it, so that their evaluations record it (``eval.json``'s provenance)."""
MACHINES_FILE = "machines.json"  # one entry per training session: where and on what


def trace_file(episode: int) -> str:
    """File name of evaluation episode ``episode``'s trace, under ``EVAL_DIR/<terrain>/``."""
    return f"trace_ep{int(episode)}.npz"


RESULT_FILES = (
    CONFIG_FILE, LAYOUT_FILE, METRICS_FILE, RUN_SPEC_FILE, MACHINES_FILE, CONFIRM_FILE,
    *(pattern for folder in (EVAL_DIR, HARDER_EVAL_DIR) for pattern in (
        f"{folder}/*.csv", f"{folder}/*.json", f"{folder}/*.md", f"{folder}/*/{trace_file(0)}",
        f"{folder}/{POLICY_FILE}",
    )),
    STATUS_FILE,
)  # fmt: skip
"""Glob patterns of a run's small results, the status last: what a results store keeps
(no checkpoint, buffer, TensorBoard log or figure; every figure is rebuilt from these).
Of the evaluation traces only episode 0's per terrain, the one the plots show: ten runs
on four terrains would be about 10 MB a run, where every table needs only the CSVs; and
of it a store keeps the channels its reports draw (``htssac.rollout.STORED_TRACE_CHANNELS``).  The
evaluated actor (``eval/policy.pt``, its weights only: 0.1 to 1 MB) is kept so that a
stored evaluation can be run again (``htssac evaluate RUN --recheck``).  The same of the
evaluation on the harder terrains (``eval-harder/``), where a run has one."""

FIXED_ON_RESUME = (
    "algo", "env_id", "terrain", "env_options", "encoder", "hidden_sizes", "history", "seed",
    "critic_layer_norm", "policy_average", "critic", "critic_dropout", "critic_renorm_warmup",
    "privileged_critic",
)  # fmt: skip
"""What a resumed run must keep: its environment (and world seed) and its networks."""


def result_files(run_dir: Path) -> list[Path]:
    """The run's small results (:data:`RESULT_FILES`), relative to ``run_dir``, status last."""
    run_dir = Path(run_dir)
    found: list[Path] = []
    for pattern in RESULT_FILES:
        found.extend(sorted(p.relative_to(run_dir) for p in run_dir.glob(pattern) if p.is_file()))
    return found


def latest_checkpoint(run_dir: Path) -> Path:
    return checkpoint_file(run_dir, "latest")


def checkpoint_file(run_dir: Path, which: str = "latest") -> Path:
    """The file of checkpoint ``which`` (a key of :data:`CHECKPOINTS`) of the run."""
    if which not in CHECKPOINTS:
        raise ValueError(f"unknown checkpoint {which!r}; expected one of {list(CHECKPOINTS)}")
    return Path(run_dir) / CHECKPOINT_DIR / CHECKPOINTS[which]


def epoch_policy_file(run_dir: Path, step: int) -> Path:
    """Where ``keep_epochs`` keeps the policy of the epoch that ended at ``step``."""
    return Path(run_dir) / CHECKPOINT_DIR / EPOCHS_DIR / f"policy-{int(step):012d}.pt"


def kept_epoch_steps(run_dir: Path) -> list[int]:
    """The steps of the epochs whose policies the run kept (``keep_epochs``), ascending."""
    folder = Path(run_dir) / CHECKPOINT_DIR / EPOCHS_DIR
    steps = []
    for path in folder.glob("policy-*.pt"):
        digits = path.stem.removeprefix("policy-")
        if digits.isdigit():
            steps.append(int(digits))
    return sorted(steps)


def roll_back_epoch_policies(run_dir: Path, step: int) -> None:
    """What a run that trains on from ``step`` keeps of its epochs' policies: the kept
    policies of later epochs go (they will be trained again), and so does a confirmed
    choice (``htssac confirm``), which saw neither those nor the epochs still to come;
    ``confirm.json`` first, so that no choice is ever left without it."""
    (Path(run_dir) / CONFIRM_FILE).unlink(missing_ok=True)
    checkpoint_file(run_dir, "confirmed").unlink(missing_ok=True)
    for later in (s for s in kept_epoch_steps(run_dir) if s > step):
        epoch_policy_file(run_dir, later).unlink(missing_ok=True)


def evaluated_checkpoint(eval_meta: Mapping[str, Any]) -> str:
    """Which checkpoint an ``eval.json`` evaluated (one from before it was recorded: the
    latest)."""
    return str(eval_meta.get("checkpoint", "latest"))


def is_run_folder(path: Path) -> bool:
    """Whether ``path`` holds a training run (a checkpoint folder or a status file)."""
    path = Path(path)
    return (path / CHECKPOINT_DIR).is_dir() or (path / STATUS_FILE).is_file()


# ----- status ---------------------------------------------------------------------------------
def write_status(run_dir: Path, state: str, step: int, total_steps: int, **extra: Any) -> None:
    """``status.json``: ``{"state": "running"|"finished"|"failed"|"interrupted", "step",
    "total_steps", ...}``."""
    atomic_write_json(
        Path(run_dir) / STATUS_FILE,
        {"state": state, "step": int(step), "total_steps": int(total_steps), **extra},
    )


def read_status(run_dir: Path) -> dict[str, Any]:
    """The run's status, ``{}`` when there is none; a damaged one (written atomically, so
    never half written by this code) is a ValueError naming it."""
    return read_json_file(Path(run_dir) / STATUS_FILE, dict, missing={})


def read_state(run_dir: Path) -> str | None:
    """The ``state`` of the run's status (``None`` when there is none)."""
    state = read_status(run_dir).get("state")
    return None if state is None else str(state)


def last_step(run_dir: Path) -> int:
    """The step of the last status written (0 when there is none)."""
    try:
        return int(read_status(run_dir)["step"])
    except (KeyError, TypeError, ValueError):
        return 0


# ----- machines -------------------------------------------------------------------------------
def read_machines(run_dir: Path) -> list[dict[str, Any]]:
    """The run's training sessions (``machines.json``), ``[]`` when there is none (a
    damaged file: a ValueError naming it)."""
    machines = read_json_file(Path(run_dir) / MACHINES_FILE, list, missing=[])
    return [m for m in machines if isinstance(m, dict)]


def record_machine(run_dir: Path, step: int, machine: Mapping[str, Any], resume: bool) -> None:
    """Add the session that starts (or resumes) training at ``step`` on ``machine``
    (:func:`htssac.training.machine.describe_machine`) to ``machines.json``, with its
    start time (UTC).  A fresh start begins a new list."""
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    sessions = read_machines(run_dir) if resume else []
    sessions.append({"step": int(step), "started": started, **machine})
    atomic_write_json(Path(run_dir) / MACHINES_FILE, sessions)


# ----- lock -----------------------------------------------------------------------------------
_LOCK_ATTEMPTS, _LOCK_RETRY_S = 5, 0.05


class RunFolderLock:
    """An exclusive lock on ``RUN/.lock``, so that two processes never write one run.

    ``flock`` locks belong to the open file and the kernel drops them when the process
    ends, a kill included, so a killed run never leaves a stale lock behind.  Taken at
    once when the folder exists, else by :meth:`acquire` after it is created; a no-op
    where ``fcntl`` is missing (Windows).
    """

    def __init__(self, run_dir: Path) -> None:
        self.run_dir, self.fd = Path(run_dir), None
        if self.run_dir.is_dir():
            self.acquire()

    def acquire(self) -> None:
        if self.fd is not None:
            return
        try:
            import fcntl
        except ImportError:
            return
        fd = os.open(self.run_dir / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o666)
        for attempt in range(_LOCK_ATTEMPTS):  # outlast an in_use() probe's instant
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError:
                if attempt == _LOCK_ATTEMPTS - 1:
                    os.close(fd)
                    raise ValueError(
                        f"{self.run_dir} is in use by another training process"
                    ) from None
                time.sleep(_LOCK_RETRY_S)
        self.fd = fd

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def in_use(run_dir: Path) -> bool:
    """Whether a training process holds the run's lock now (``False`` where ``fcntl`` is
    missing).  The probe takes a shared lock for an instant and never creates the lock
    file; a trainer that meets it retries (:class:`RunFolderLock`), so it keeps none out."""
    try:
        import fcntl
    except ImportError:
        return False
    try:
        fd = os.open(Path(run_dir) / LOCK_FILE, os.O_RDONLY)
    except OSError:  # no lock file: never trained here
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)  # closing drops the probe's lock
    return False


def run_state(run_dir: Path) -> str | None:
    """:func:`read_state`, except that a run whose status says ``running`` while no process
    holds its lock is ``"interrupted"`` (killed, or its machine gone; a resume continues it)."""
    state = read_state(run_dir)
    if state == "running" and not in_use(run_dir):
        return "interrupted"
    return state


# ----- starting and resuming ------------------------------------------------------------------
def check_run_folder(out_dir: Path) -> None:
    """The run folder must be (or become, under an existing folder) a directory."""
    check_output_folder(out_dir, "run folder")


def prepare_run(config: TrainConfig, out_dir: Path, resume: bool) -> TrainConfig:
    """Validate everything (config, layout, run folder) before any training starts."""
    out_dir = Path(out_dir)
    latest = latest_checkpoint(out_dir)
    check_run_folder(out_dir)
    if resume:
        if not (out_dir / CONFIG_FILE).is_file():
            raise FileNotFoundError(f"no run to resume in {out_dir} ({CONFIG_FILE} missing)")
        if not latest.is_file():
            raise FileNotFoundError(
                f"no checkpoint to resume in {out_dir}; train it afresh with --out"
            )
        saved = TrainConfig.from_json(out_dir / CONFIG_FILE)
        changed = [k for k in FIXED_ON_RESUME if getattr(saved, k) != getattr(config, k)]
        if changed:
            raise ValueError(
                f"cannot change {changed} of the run in {out_dir} on resume "
                "(train a new run with --out instead)"
            )
        # the run keeps its own copy of the layout, whatever happened to the original
        if config.layout and (out_dir / LAYOUT_FILE).is_file():
            config = config.with_overrides({"layout": str((out_dir / LAYOUT_FILE).resolve())})
    elif latest.exists():
        raise FileExistsError(f"{out_dir} already holds a run; use --resume to continue it")
    config.validate()
    if config.layout:
        config = config.with_overrides({"layout": str(Path(config.layout).resolve())})
    return config


def finished_at(state: dict, config: TrainConfig, out_dir: Path) -> bool:
    """Check a loaded checkpoint against ``total_steps``: ``True`` when the run has
    nothing left to do (its status is then made "finished"), ``False`` to continue."""
    step, total = int(state["step"]), config.steps
    if step > total:
        raise ValueError(
            f"the run in {out_dir} is already at step {step}, beyond total_steps={total}"
        )
    if step < total:
        return False
    print(f"{out_dir}: already finished at step {step}; nothing to do", file=sys.stderr)
    if read_status(out_dir).get("state") != "finished":  # killed just before saying so
        write_status(out_dir, "finished", step, total)
    return True


def train_or_resume(
    config: Any, run: Path, train_fn: Callable[..., Any], log: Callable[[str], None] | None = None
) -> str:
    """Train ``config`` into ``run``: skip a finished run, resume an interrupted one.

    Returns ``"skipped"``, ``"resumed"`` or ``"trained"``.  A folder with a config but no
    checkpoint yet (killed before the first save) is cleared and trained afresh.
    """
    state = read_state(run)
    if state == "finished":
        return "skipped"
    has_ckpt = latest_checkpoint(run).is_file()
    if run.exists() and (run / CONFIG_FILE).is_file() and has_ckpt:
        if log:
            log(f"  resuming {run.name} from its last checkpoint (state {state})")
        train_fn(config, run, resume=True)
        return "resumed"
    if run.exists() and any(run.iterdir()):
        shutil.rmtree(run)
    train_fn(config, run, resume=False)
    return "trained"


def save_checkpoint(run_dir: Path, state: dict, buffer: Any = None) -> None:
    """Buffer first (under a step-stamped name), then ``latest.pt`` naming it."""
    from .checkpoint import save_torch

    cdir = Path(run_dir) / CHECKPOINT_DIR
    old = sorted(cdir.glob("buffer-*.npz"))
    if buffer is not None:
        name = f"buffer-{state['step']:012d}.npz"
        buffer.save(cdir / name)
        state["buffer_file"] = name
    save_torch(cdir / LATEST, state)
    for p in old:  # only now is the previous buffer no longer referenced
        if p.name != state.get("buffer_file"):
            p.unlink(missing_ok=True)


def save_epoch_policy(run_dir: Path, snapshot: dict) -> None:
    """Keep one epoch's policy (``keep_epochs``) under :func:`epoch_policy_file`."""
    from .checkpoint import save_torch

    path = epoch_policy_file(run_dir, snapshot["step"])
    path.parent.mkdir(parents=True, exist_ok=True)
    save_torch(path, snapshot)


def save_best_checkpoint(run_dir: Path, best: dict | None) -> None:
    """Publish the run's best epoch (the ``best`` entry its checkpoints carry) as
    ``best.pt``, loadable like ``latest.pt``; ``None`` removes a stale one."""
    from .checkpoint import save_torch

    path = checkpoint_file(run_dir, "best")
    if best is None:
        path.unlink(missing_ok=True)
    else:
        save_torch(path, best)
