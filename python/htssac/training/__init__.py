"""Training: configuration, the loops, run folders and trained-policy loading.

Public API::

    TrainConfig.from_toml(path).with_overrides({...})   # configuration
    train(config, out_dir, resume=False) -> dict         # one run (or its resumption)
    load_policy(run_dir, device="cpu", checkpoint="latest") -> Policy   # "best", "confirmed"
    load_epoch_policy(run_dir, step, device="cpu") -> Policy   # a keep_epochs policy

Modules, one concept each: :mod:`.config`, :mod:`.machine` (device, threads, allocator),
:mod:`.environment`, :mod:`.factory` (layout and agent), :mod:`.run_folder` (file names,
lock, status, resume point), :mod:`.checkpoint` (the checkpoint file), :mod:`.metrics`,
:mod:`.epochs` (the epoch and checkpoint block both loops share), :mod:`.collector` (where
the off-policy loop's transitions come from: inline or a collector process), :mod:`.off_policy`
and :mod:`.on_policy` (the loops), :mod:`.trainer` (``train``), :mod:`.policy`.
The trainer and the policy load torch on first use, so ``TrainConfig`` and the run
folder's names can be imported without it.
"""

from __future__ import annotations

from typing import Any

from htssac.choices import ALGOS

from .config import TrainConfig

__all__ = [
    "ALGOS", "METRIC_COLUMNS", "Policy", "TrainConfig", "load_epoch_policy", "load_policy", "train",
]  # fmt: skip


def __getattr__(name: str) -> Any:
    if name == "train":
        from .trainer import train

        return train
    if name in ("Policy", "load_policy", "load_epoch_policy"):
        from . import policy

        return getattr(policy, name)
    if name == "METRIC_COLUMNS":
        from .metrics import METRIC_COLUMNS

        return METRIC_COLUMNS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
