"""DDPG (Lillicrap et al. 2016): TD3's machinery with one critic, no target smoothing and
an actor step every update.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from htssac.layout import HistoryLayout

from .td3 import TD3


class DDPG(TD3):
    """Deep deterministic policy gradient on the shared buffer, networks and loop."""

    def __init__(
        self,
        layout: HistoryLayout,
        act_dim: int,
        act_low: np.ndarray,
        act_high: np.ndarray,
        hidden_sizes: Sequence[int] = (256, 256),
        gamma: float = 0.99,
        polyak: float = 0.995,
        lr: float = 1e-3,
        act_noise: float = 0.1,
        encoder: str = "flat",
        device: str | torch.device = "cpu",
        precision: str = "fp32",
        policy_average: float = 0.0,
    ) -> None:
        super().__init__(
            layout,
            act_dim,
            act_low,
            act_high,
            hidden_sizes=hidden_sizes,
            gamma=gamma,
            polyak=polyak,
            lr=lr,
            act_noise=act_noise,
            target_noise=0.0,
            noise_clip=0.0,
            policy_delay=1,
            twin=False,
            encoder=encoder,
            device=device,
            precision=precision,
            policy_average=policy_average,
        )
