"""Replay buffers as the selection reads them: ``obs``, ``rew``, ``episode`` and
``channel_names`` from a ``.npz`` (docs/design.md format), without pickles."""

from __future__ import annotations

import os
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..fileio import require_npz


@dataclass(frozen=True)
class ReplayData:
    """The selection's inputs from a replay buffer."""

    obs: np.ndarray  # N × d, float64
    rew: np.ndarray  # N
    episode: np.ndarray  # N, int64
    channel_names: tuple[str, ...]
    path: Path | None = None


def load_replay(path: str | os.PathLike[str], max_samples: int | None = None) -> ReplayData:
    """Read ``obs``, ``rew``, ``episode`` and ``channel_names`` from a replay ``.npz``
    (docs/design.md format), without pickles.

    Without ``episode`` the ids come from ``terminated``/``truncated`` (or ``done``);
    without ``channel_names`` the channels are ``x0, x1, …``.  ``max_samples`` keeps the
    first N transitions (the paper used the first 10,000).  A missing file raises
    ``FileNotFoundError``, anything else wrong ``ValueError``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"replay buffer not found: {path}")
    require_npz(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {key: npz[key] for key in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path} is not a readable .npz replay buffer: {exc}") from None
    missing = [k for k in ("obs", "rew") if k not in data]
    if missing:
        raise ValueError(f"{path} has no {missing} array(s); keys: {sorted(data)}")
    obs = np.asarray(data["obs"], dtype=np.float64)
    rew = np.asarray(data["rew"], dtype=np.float64).reshape(-1)
    if obs.ndim != 2 or obs.shape[0] != rew.shape[0]:
        raise ValueError(f"{path}: obs {obs.shape} and rew {rew.shape} do not match")
    if "episode" in data:
        episode = np.asarray(data["episode"], dtype=np.int64).reshape(-1)
    else:
        episode = _episodes_from_flags(data, obs.shape[0])
    if "channel_names" in data:
        names = tuple(str(n) for n in data["channel_names"])
    else:
        names = tuple(f"x{i}" for i in range(obs.shape[1]))
    if len(names) != obs.shape[1]:
        raise ValueError(f"{path}: {len(names)} channel names for {obs.shape[1]} columns")
    if max_samples is not None and max_samples > 0:
        obs, rew, episode = obs[:max_samples], rew[:max_samples], episode[:max_samples]
    if obs.shape[0] < 10:
        raise ValueError(f"{path}: only {obs.shape[0]} transitions, need at least 10")
    return ReplayData(obs, rew, episode, names, path)


def _episodes_from_flags(data: Mapping[str, np.ndarray], n: int) -> np.ndarray:
    """Episode ids from the end flags: a new episode starts after every ended row."""
    done = np.zeros(n, dtype=bool)
    for key in ("terminated", "truncated", "done"):
        if key in data:
            done |= np.asarray(data[key], dtype=bool).reshape(-1)[:n]
    return np.concatenate([[0], np.cumsum(done[:-1])]).astype(np.int64)
