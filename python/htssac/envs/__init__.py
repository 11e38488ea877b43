"""Simulated quadruped environments (PyBullet) and observation-history wrappers.

``import htssac`` registers ``htssac/Laikago-v0`` (entry point
:class:`htssac.envs.laikago.LaikagoEnv`); this package imports PyBullet.
"""

# ruff: noqa: E402  (PyBullet is imported first, quietly)
from __future__ import annotations

import sys

from .quiet import c_output_silenced

with c_output_silenced(sys.stderr):  # PyBullet announces its build time on import
    import pybullet  # noqa: F401

from .laikago import MAX_TILT, LaikagoEnv
from .options import NOISE_STD, REWARDS, LaikagoOptions
from .render import record_rollout, write_rollout
from .robots import ROBOTS, RobotSpec
from .terrain import TERRAIN_NAMES, make_terrain
from .wrappers import HistoryWrapper, channel_names_of

__all__ = [
    "MAX_TILT",
    "NOISE_STD",
    "REWARDS",
    "ROBOTS",
    "TERRAIN_NAMES",
    "HistoryWrapper",
    "channel_names_of",
    "LaikagoEnv",
    "LaikagoOptions",
    "RobotSpec",
    "make_terrain",
    "record_rollout",
    "write_rollout",
]
