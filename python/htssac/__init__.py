"""htssac: knnmi mutual-information feature selection and heterogeneous time-series SAC.

Importing the package registers the gymnasium environment ``htssac/Laikago-v0``; the
simulator (PyBullet) and PyTorch load only when they are used.
"""

from __future__ import annotations

from .channels import CHANNEL_NAMES
from .layout import HistoryLayout

__version__ = "0.1.0"
__all__ = ["CHANNEL_NAMES", "HistoryLayout", "__version__"]

ENV_ID = "htssac/Laikago-v0"


def _register_envs() -> None:
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="htssac.envs.curriculum:make_laikago",
            max_episode_steps=None,
        )


_register_envs()
