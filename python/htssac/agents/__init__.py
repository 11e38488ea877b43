"""Reinforcement-learning agents: SAC (and TD-SAC / HTS-SAC through layouts), TD3, DDPG, PPO.

They share one replay buffer (:mod:`.buffer`), one MLP builder and the history encoders
(:mod:`.networks`); the training loop lives in :mod:`htssac.training`.
"""

from __future__ import annotations

from htssac.choices import ENCODERS

from .buffer import Batch, ReplayBuffer
from .ddpg import DDPG
from .networks import make_encoder, mlp
from .ppo import PPO
from .sac import SAC
from .td3 import TD3

__all__ = ["DDPG", "PPO", "ENCODERS", "SAC", "TD3", "Batch", "ReplayBuffer", "make_encoder", "mlp"]
