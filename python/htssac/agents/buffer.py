"""The one replay buffer of htssac (SAC, TD-SAC, HTS-SAC, TD3, DDPG).

It stores *raw* observations, one row per transition, together with the episode id and
the step within the episode.  History vectors for any :class:`~htssac.layout.HistoryLayout`
are gathered at sample time, so the same buffer serves SAC (layout width 37), TD-SAC
(370) and HTS-SAC (the selected width), and its saved form is the replay ``.npz`` of
docs/design.md that knnmi reads directly.

History rule (identical to what ``HistoryWrapper`` gives online): the entry of channel
``c`` at delay ``d`` for the transition at time ``t`` comes from ``obs[t - min(d, s_t)]``
where ``s_t`` is the step of ``t`` within its episode, i.e. missing past steps are the
episode's first observation.  The next-state history is ``[next_obs_t, obs_t, obs_{t-1},
...]`` under the same rule.

With ``privileged_dim`` > 0 (a privileged critic, :class:`~htssac.agents.SAC`) every
transition also stores the privileged vectors of ``s`` and ``s'`` (no history: the
current ones), sampled into :attr:`Batch.privileged` and :attr:`Batch.next_privileged`
and saved as the arrays ``privileged`` and ``next_privileged``; without it nothing more is
stored, sampled or saved.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from htssac.checks import integer
from htssac.fileio import require_npz
from htssac.layout import HistoryLayout

# rows gathered at once by ReplayBuffer.sample_batches (e.g. 32 batches of 256)
_ROWS_PER_GATHER = 8192
REPLAY_KEYS = ("obs", "act", "rew", "next_obs", "terminated", "truncated", "episode")
PRIVILEGED_KEYS = ("privileged", "next_privileged")
"""The replay arrays of a buffer with privileged vectors (of s and s')."""


@dataclass
class Batch:
    """One sampled mini-batch (torch tensors on the agent's device); the privileged
    vectors of s and s' are None unless the buffer stores them."""

    obs: torch.Tensor
    act: torch.Tensor
    rew: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor
    privileged: torch.Tensor | None = None
    next_privileged: torch.Tensor | None = None

    def tensors(self) -> dict[str, torch.Tensor]:
        """The fields that hold a tensor, by name."""
        return {k: v for k, v in vars(self).items() if v is not None}


class _Gather:
    """Precomputed index tensors that turn raw rows into history vectors for a layout."""

    def __init__(self, layout: HistoryLayout) -> None:
        channels, delays = layout.entries
        self.channels = torch.from_numpy(channels)
        self.delays = torch.from_numpy(delays)
        # next-state history: delay 0 is next_obs, delay d >= 1 is obs at delay d - 1
        self.next_is_new = self.delays == 0
        self.next_delays = (self.delays - 1).clamp_(min=0)
        self.identity = layout.max_length == 1 and bool(
            (self.channels == torch.arange(layout.n_channels)).all()
        )
        self.max_length = layout.max_length


class ReplayBuffer:
    """Ring buffer of raw transitions with history vectors built at sample time.

    Storage is numpy; torch tensors are zero-copy views of the same memory, so ``add`` is a
    handful of numpy row writes and ``sample`` a few vectorised torch gathers (no Python
    loop over samples).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        capacity: int,
        channel_names: Sequence[str] | None = None,
        device: str | torch.device = "cpu",
        privileged_dim: int = 0,
    ) -> None:
        if capacity < 1:
            raise ValueError(f"replay capacity must be >= 1, got {capacity}")
        if obs_dim < 1 or act_dim < 1:
            raise ValueError(f"obs_dim and act_dim must be >= 1, got {obs_dim}, {act_dim}")
        self.privileged_dim = integer("privileged_dim", privileged_dim, 0)
        self.obs_dim = int(obs_dim)
        self.act_dim = int(act_dim)
        self.capacity = int(capacity)
        self.channel_names = (
            tuple(channel_names)
            if channel_names is not None
            else tuple(f"obs{i}" for i in range(obs_dim))
        )
        if len(self.channel_names) != self.obs_dim:
            raise ValueError("channel_names must have one name per observation column")
        self.device = torch.device(device)
        n = self.capacity
        self.obs = np.zeros((n, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((n, obs_dim), dtype=np.float32)
        self.act = np.zeros((n, act_dim), dtype=np.float32)
        self.rew = np.zeros(n, dtype=np.float32)
        self.terminated = np.zeros(n, dtype=bool)
        # the same flags as float32, the form the update uses (one gather, no conversion)
        self._term_f32 = np.zeros(n, dtype=np.float32)
        self.truncated = np.zeros(n, dtype=bool)
        self.episode = np.zeros(n, dtype=np.int64)
        self.step = np.zeros(n, dtype=np.int64)  # step within the episode (0 = first)
        self.index = np.zeros(n, dtype=np.int64)  # global step index of the transition
        # the privileged vectors of s and s' (0 columns, never read, when not stored)
        self.privileged = np.zeros(
            (n if self.privileged_dim else 0, self.privileged_dim), np.float32
        )
        self.next_privileged = np.zeros_like(self.privileged)
        self._views()
        self.ptr = 0  # next row to write
        self.size = 0
        self._gathers: dict[tuple, _Gather] = {}
        self._last_gather: tuple[HistoryLayout, _Gather] | None = None

    def _views(self) -> None:
        self._t_obs = torch.from_numpy(self.obs)
        self._t_next_obs = torch.from_numpy(self.next_obs)
        self._t_act = torch.from_numpy(self.act)
        self._t_rew = torch.from_numpy(self.rew)
        self._t_term = torch.from_numpy(self._term_f32)
        self._t_step = torch.from_numpy(self.step)
        self._t_privileged = torch.from_numpy(self.privileged)
        self._t_next_privileged = torch.from_numpy(self.next_privileged)

    def __len__(self) -> int:
        return self.size

    # ----- writing --------------------------------------------------------------------
    def add(
        self,
        obs: np.ndarray,
        act: np.ndarray,
        rew: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
        episode: int,
        step: int,
        index: int | None = None,
        privileged: np.ndarray | None = None,
        next_privileged: np.ndarray | None = None,
    ) -> None:
        """Append one transition (``step`` = its position within ``episode``); a buffer
        with ``privileged_dim`` needs the privileged vectors of s and s', one without
        takes none."""
        i = self.ptr
        if self.privileged_dim:
            if privileged is None or next_privileged is None:
                raise ValueError("this buffer stores privileged vectors: add() needs both")
            self.privileged[i] = privileged
            self.next_privileged[i] = next_privileged
        elif privileged is not None or next_privileged is not None:
            raise ValueError("this buffer stores no privileged vectors (privileged_dim=0)")
        self.obs[i] = obs
        self.act[i] = act
        self.rew[i] = rew
        self.next_obs[i] = next_obs
        self.terminated[i] = terminated
        self._term_f32[i] = terminated
        self.truncated[i] = truncated
        self.episode[i] = episode
        self.step[i] = step
        self.index[i] = (self.index[i - 1] + 1 if self.size else 0) if index is None else index
        self.ptr = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def mark_truncated_last(self) -> None:
        """End the newest episode with a truncation (used when a run resumes)."""
        if self.size and not self.terminated[self.ptr - 1]:
            self.truncated[self.ptr - 1] = True

    # ----- reading --------------------------------------------------------------------
    def _gather_for(self, layout: HistoryLayout) -> _Gather:
        last = self._last_gather
        if last is not None and last[0] is layout:  # the same (immutable) layout again
            return last[1]
        key = (layout.channel_names, layout.lengths)
        g = self._gathers.get(key)
        if g is None:
            layout.check_fits(self.channel_names)
            g = self._gathers[key] = _Gather(layout)
        self._last_gather = (layout, g)
        return g

    def time_order(self) -> np.ndarray:
        """Physical row indices from oldest to newest."""
        start = (self.ptr - self.size) % self.capacity
        return (start + np.arange(self.size)) % self.capacity

    def histories(
        self, rows: torch.Tensor, layout: HistoryLayout
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """History vectors ``(state, next_state)`` of the given physical rows."""
        g = self._gather_for(layout)
        if g.identity:
            # index_select copies whole rows; advanced indexing (t[rows]) takes a general
            # strided path, ~2x slower here, and sampling right after an update runs
            # with cold caches (measured 160 -> 83 us for the five gathers of a batch)
            return self._t_obs.index_select(0, rows), self._t_next_obs.index_select(0, rows)
        # how far back this row may reach: within its episode and within what is stored
        oldest = (self.ptr - self.size) % self.capacity
        age = (rows - oldest) % self.capacity
        reach = torch.minimum(self._t_step[rows], age).unsqueeze(1)
        src = (rows.unsqueeze(1) - torch.minimum(g.delays, reach)) % self.capacity
        state = self._t_obs[src, g.channels]
        src_next = (rows.unsqueeze(1) - torch.minimum(g.next_delays, reach)) % self.capacity
        nxt = self._t_obs[src_next, g.channels]
        cur = self._t_next_obs[rows][:, g.channels]
        nxt = torch.where(g.next_is_new, cur, nxt)
        return state, nxt

    def sample(self, batch_size: int, layout: HistoryLayout) -> Batch:
        """A uniform random mini-batch with history vectors for ``layout``."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        # while filling, rows 0..size-1 are the stored rows; once full, every row is
        rows = torch.randint(0, self.size, (batch_size,))
        obs, nxt = self.histories(rows, layout)
        act = self._t_act.index_select(0, rows)
        rew = self._t_rew.index_select(0, rows)
        batch = Batch(obs, act, rew, nxt, self._t_term.index_select(0, rows))
        if self.privileged_dim:
            batch.privileged = self._t_privileged.index_select(0, rows)
            batch.next_privileged = self._t_next_privileged.index_select(0, rows)
        if self.device.type != "cpu":
            moved = {k: t.to(self.device, non_blocking=True) for k, t in batch.tensors().items()}
            batch = Batch(**moved)
        return batch

    def sample_batches(self, count: int, batch_size: int, layout: HistoryLayout) -> Iterator[Batch]:
        """``count`` independent uniform mini-batches, gathered a few at a time.

        The same distribution as ``count`` calls of :meth:`sample` while nothing is added
        in between (as in the trainer's block of ``update_every`` updates), with one
        ``randint`` and one gather per chunk instead of per batch: right after an update
        the caches are cold and the five gathers of one batch cost ~80 µs, most of it per
        call, not per row.  A chunk holds at most ``_ROWS_PER_GATHER`` rows (at least one
        batch), so memory stays bounded for any ``count``; the batches are contiguous
        slices of it.
        """
        if count < 0 or batch_size <= 0:
            raise ValueError(f"need count >= 0 and batch_size > 0, got {count}, {batch_size}")
        per_chunk = max(1, _ROWS_PER_GATHER // batch_size)
        while count > 0:
            n = min(count, per_chunk)
            big = self.sample(n * batch_size, layout).tensors()
            parts = [t.split(batch_size) for t in big.values()]
            for fields in zip(*parts, strict=True):
                yield Batch(**dict(zip(big, fields, strict=True)))
            count -= n

    # ----- saving ---------------------------------------------------------------------
    def arrays(self) -> dict[str, np.ndarray]:
        """The stored transitions in time order, as the replay ``.npz`` arrays."""
        order = self.time_order()
        arrays = {
            "obs": self.obs[order],
            "act": self.act[order],
            "rew": self.rew[order],
            "next_obs": self.next_obs[order],
            "terminated": self.terminated[order],
            "truncated": self.truncated[order],
            "episode": self.episode[order],
            "step": self.step[order],
            "index": self.index[order],
            "channel_names": np.array(self.channel_names, dtype=np.str_),
        }
        if self.privileged_dim:
            arrays["privileged"] = self.privileged[order]
            arrays["next_privileged"] = self.next_privileged[order]
        return arrays

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the replay ``.npz`` atomically (temporary file, then ``os.replace``)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as fh:
            np.savez(fh, **self.arrays())
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)

    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str],
        capacity: int | None = None,
        device: str | torch.device = "cpu",
    ) -> ReplayBuffer:
        """Read a replay ``.npz`` (pickles refused); the newest ``capacity`` rows are kept."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"replay file not found: {path}")
        require_npz(path)
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in (*REPLAY_KEYS, "channel_names") if k not in data]
            if missing:
                raise ValueError(f"{path}: not a replay buffer, missing arrays {missing}")
            obs = data["obs"]
            if obs.ndim != 2 or data["act"].ndim != 2 or len(data["act"]) != len(obs):
                raise ValueError(f"{path}: obs and act must be 2-D arrays of the same length")
            n, obs_dim = obs.shape
            act = data["act"]
            cap = int(capacity or max(n, 1))
            privileged = _privileged_arrays(path, data, n)
            names = [str(s) for s in data["channel_names"]]
            dim = 0 if privileged is None else privileged[0].shape[1]
            buf = cls(obs_dim, act.shape[1], cap, names, device, privileged_dim=dim)
            keep = slice(max(0, n - cap), n)
            m = keep.stop - keep.start
            if privileged is not None:
                buf.privileged[:m] = privileged[0][keep]
                buf.next_privileged[:m] = privileged[1][keep]
            buf.obs[:m] = obs[keep]
            buf.act[:m] = act[keep]
            buf.rew[:m] = data["rew"][keep]
            buf.next_obs[:m] = data["next_obs"][keep]
            buf.terminated[:m] = data["terminated"][keep]
            buf._term_f32[:m] = buf.terminated[:m]
            buf.truncated[:m] = data["truncated"][keep]
            buf.episode[:m] = data["episode"][keep]
            if "step" in data:
                buf.step[:m] = data["step"][keep]
            else:
                buf.step[:m] = _steps_from_episodes(buf.episode[:m])
            buf.index[:m] = data["index"][keep] if "index" in data else np.arange(n)[keep]
        buf.size = m
        buf.ptr = m % cap
        return buf


def _privileged_arrays(path: Path, data: Any, n: int) -> tuple[np.ndarray, np.ndarray] | None:
    """The replay file's privileged vectors of s and s' (None when it has none)."""
    present = [k for k in PRIVILEGED_KEYS if k in data]
    if not present:
        return None
    if len(present) == 1:
        raise ValueError(f"{path}: has {present[0]!r} without its pair {list(PRIVILEGED_KEYS)}")
    arrays = tuple(data[k] for k in PRIVILEGED_KEYS)
    if any(a.ndim != 2 or a.shape != arrays[0].shape or len(a) != n for a in arrays):
        raise ValueError(f"{path}: the privileged arrays must be 2-D, one row per transition")
    return arrays


def _steps_from_episodes(episode: np.ndarray) -> np.ndarray:
    """Step within the episode from a time-ordered episode-id column."""
    n = len(episode)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
    first = np.repeat(starts, np.diff(np.r_[starts, n]))
    return np.arange(n) - first
