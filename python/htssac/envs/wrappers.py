"""Observation-history wrapper: the raw 37 channels → a flat heterogeneous history vector.

The wrapper keeps the last ``layout.max_length`` raw observations of *its own* episode in
an array ``history[d, c]`` (delay ``d``, channel ``c``) and returns ``layout.build``.  At a
reset every delay is the episode's first observation (the padding rule of
:mod:`htssac.layout`), so nothing leaks across episodes.

Vector environments: wrap every sub-environment *before* vectorising, e.g.::

    SyncVectorEnv([lambda: HistoryWrapper(gym.make("htssac/Laikago-v0"), layout)] * 4)

Each sub-env then owns its history and the vector env's autoreset calls the wrapper's
``reset``, which pads the new episode.  (A wrapper around the vector env would not see
per-sub-env resets.)
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..layout import HistoryLayout


def channel_names_of(env: gym.Env) -> tuple[str, ...]:
    """The environment's channel names; ``obs0, obs1, ...`` for generic Box envs."""
    names = getattr(env.unwrapped, "channel_names", None)
    if names is not None:
        return tuple(names)
    return tuple(f"obs{i}" for i in range(int(np.prod(env.observation_space.shape))))


class HistoryWrapper(gym.Wrapper):
    """Turn the raw observation into ``layout``'s flat history vector (float32).

    ``layout`` is a :class:`HistoryLayout` over the environment's channels
    (:func:`channel_names_of`) or an int ``L`` (every channel with history ``L``).  The
    one online history rule: training, evaluation and the replay buffer's histories all
    agree with it.  ``info["raw_obs"]`` carries the current raw observation (float32, for
    the replay buffer, which stores raw channels).
    """

    def __init__(self, env: gym.Env, layout: HistoryLayout | int) -> None:
        super().__init__(env)
        names = channel_names_of(env)
        if not isinstance(layout, HistoryLayout):
            layout = HistoryLayout.uniform(names, int(layout))
        layout.check_fits(names)
        self.layout = layout
        self._history = np.zeros((layout.max_length, len(names)), dtype=np.float32)
        self._channels, self._delays = layout.entries
        self.observation_space = spaces.Box(-np.inf, np.inf, (layout.width,), np.float32)

    @property
    def history(self) -> np.ndarray:
        """A copy of the raw history, ``[delay, channel]``."""
        return self._history.copy()

    def _vector(self) -> np.ndarray:
        return self._history[self._delays, self._channels]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._history[:] = np.asarray(obs).reshape(-1)
        info["raw_obs"] = self._history[0].copy()
        return self._vector(), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self._history.shape[0] > 1:
            # Shift delays by one (overlapping copy: numpy handles the memmove).
            self._history[1:] = self._history[:-1]
        self._history[0] = np.asarray(obs).reshape(-1)
        info["raw_obs"] = self._history[0].copy()
        return self._vector(), reward, terminated, truncated, info
