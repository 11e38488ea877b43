"""Loading a trained policy from a run folder (the API other modules use)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from htssac.choices import STORED
from htssac.layout import HistoryLayout

from . import checkpoint as ck
from .config import TrainConfig
from .run_folder import (
    CONFIG_FILE,
    EVAL_DIR,
    LAYOUT_FILE,
    POLICY_FILE,
    checkpoint_file,
    epoch_policy_file,
)


class Policy:
    """The deterministic policy of a run.

    ``policy(obs_vector)`` maps one flat history vector (as ``HistoryWrapper(env,
    policy.layout)`` produces it) to an action in the environment's action box.
    """

    def __init__(
        self,
        agent: Any,
        config: TrainConfig,
        layout: HistoryLayout,
        checkpoint: str = "latest",
        step: int | None = None,
        meta: dict[str, Any] | None = None,
    ) -> None:
        self._agent = agent
        self.config = config
        self.layout = layout
        self.checkpoint, self.step = checkpoint, step
        self.meta = dict(meta or {})  # the action box and channels, as checkpoints keep them
        self.algo = config.algo
        self.env_id = config.env_id
        self.env_kwargs = config.env_kwargs

    @torch.inference_mode()
    def __call__(self, obs_vector: np.ndarray) -> np.ndarray:
        obs_vector = np.asarray(obs_vector, dtype=np.float32)
        if obs_vector.shape[-1] != self.layout.width:
            raise ValueError(
                f"observation vector of width {obs_vector.shape[-1]} does not fit the "
                f"policy's layout (width {self.layout.width})"
            )
        x = torch.as_tensor(obs_vector, device=self._agent.device)
        batched = x.dim() == 2
        a = self._agent.deployed_actor.deterministic(x if batched else x.unsqueeze(0))
        a = a.cpu().numpy()
        return a if batched else a[0]

    def __repr__(self) -> str:
        return (
            f"Policy(algo={self.algo!r}, env_id={self.env_id!r}, layout={self.layout!r}, "
            f"checkpoint={self.checkpoint!r}, step={self.step!r})"
        )


def load_policy(
    run_dir: str | os.PathLike[str],
    device: str = "cpu",
    checkpoint: str = "latest",
    stored_in: str = EVAL_DIR,
) -> Policy:
    """The deterministic policy of ``run_dir``'s ``checkpoint``: ``"latest"`` (the last
    checkpoint), ``"best"`` (the best evaluated epoch's, ``checkpoints/best.pt``),
    ``"confirmed"`` (the epoch ``htssac confirm`` chose, ``checkpoints/confirmed.pt``) or
    ``"stored"`` (the actor its evaluation ran, ``eval/policy.pt``: a stored run has only
    that; ``stored_in`` names another evaluation folder of the run, e.g. ``eval-harder``)."""
    run_dir = Path(run_dir)
    _check_run_folder(run_dir)
    if checkpoint == STORED:
        path = run_dir / stored_in / POLICY_FILE
        if not path.is_file():
            raise FileNotFoundError(
                f"{run_dir} keeps no evaluated actor ({stored_in}/{POLICY_FILE}): it was "
                "evaluated before actors were stored, or never"
            )
        return _load(run_dir, path, STORED, device)
    path = checkpoint_file(run_dir, checkpoint)
    if checkpoint == "best" and not path.is_file():
        raise FileNotFoundError(
            f"{run_dir} has no best checkpoint ({path.name}): it was trained without "
            "keep_best, or no epoch has been evaluated yet"
        )
    if checkpoint == "confirmed" and not path.is_file():
        raise FileNotFoundError(
            f"{run_dir} has no confirmed checkpoint ({path.name}): run `htssac confirm "
            f"{run_dir}` first (the run must have been trained with keep_epochs)"
        )
    return _load(run_dir, path, checkpoint, device)


def load_epoch_policy(run_dir: str | os.PathLike[str], step: int, device: str = "cpu") -> Policy:
    """The deterministic policy of the epoch that ended at ``step``, as ``keep_epochs``
    kept it (``checkpoints/epochs/``)."""
    run_dir = Path(run_dir)
    _check_run_folder(run_dir)
    path = epoch_policy_file(run_dir, step)
    if not path.is_file():
        raise FileNotFoundError(
            f"{run_dir} kept no policy of the epoch at step {step} ({path.name}); "
            "runs keep every epoch's policy only when trained with keep_epochs"
        )
    return _load(run_dir, path, f"epoch {int(step)}", device)


def _check_run_folder(run_dir: Path) -> None:
    if not (run_dir / CONFIG_FILE).is_file():
        raise FileNotFoundError(f"not a run folder (no {CONFIG_FILE}): {run_dir}")


def _load(run_dir: Path, path: Path, checkpoint: str, device: str) -> Policy:
    from .factory import build_agent

    config = TrainConfig.from_json(run_dir / CONFIG_FILE)
    state = ck.load_torch(path, device)
    layout = HistoryLayout.from_json(run_dir / LAYOUT_FILE)
    meta = state["meta"]

    class _Box:  # the action box, as build_agent reads it
        shape = (meta["act_dim"],)
        low = np.asarray(meta["act_low"], np.float32)
        high = np.asarray(meta["act_high"], np.float32)

    agent = build_agent(config, layout, _Box, torch.device(device))
    try:
        agent.load_state_dict(state["agent"], policy_only=True)
    except RuntimeError as exc:  # e.g. layout.json replaced by another layout's
        first = str(exc).strip().splitlines()[-1].strip()
        raise ValueError(
            f"{run_dir}: the checkpoint does not fit its config.json/layout.json ({first})"
        ) from None
    agent.deployed_actor.eval()
    # a stored actor names the checkpoint it was saved from: the one its evaluation ran
    source = state.get("from_checkpoint", checkpoint)
    return Policy(agent, config, layout, source, int(state["step"]), meta)


def save_policy(policy: Policy, path: str | os.PathLike[str]) -> None:
    """Write ``policy``'s actor (weights only, with the checkpoint it came from) so that
    :func:`load_policy` with ``checkpoint="stored"`` rebuilds it next to the run's
    ``config.json`` and ``layout.json``; atomic."""
    actor = policy._agent.deployed_actor.state_dict()
    ck.save_torch(
        Path(path),
        {
            "algo": policy.algo,
            "step": policy.step,
            "from_checkpoint": policy.checkpoint,
            "agent": {"modules": {"actor": {k: v.detach().cpu() for k, v in actor.items()}}},
            "meta": policy.meta,
        },
    )
