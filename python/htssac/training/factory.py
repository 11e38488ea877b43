"""From a config to the objects a run trains: the history layout and the agent."""

from __future__ import annotations

import numpy as np
import torch

from htssac.choices import SAC_FAMILY
from htssac.layout import HistoryLayout

from .config import TrainConfig


def resolve_layout(config: TrainConfig, names: tuple[str, ...]) -> HistoryLayout:
    """SAC: uniform 1; TD-SAC: uniform ``history``; HTS-SAC (or any ``layout``): the file."""
    if config.layout:
        layout = HistoryLayout.from_json(config.layout)
        layout.check_fits(names)
        return layout
    if config.algo == "hts-sac":
        raise ValueError("hts-sac needs a layout: pass --layout layout.json")
    if config.algo == "td-sac":
        return HistoryLayout.uniform(names, config.history)
    return HistoryLayout.uniform(names, 1)


def build_agent(config: TrainConfig, layout: HistoryLayout, act_space, device: torch.device):
    """The agent object of ``config.algo`` for ``layout`` and the env's action box."""
    from htssac.agents import DDPG, PPO, SAC, TD3

    a_dim = int(np.prod(act_space.shape))
    low, high = np.asarray(act_space.low, np.float32), np.asarray(act_space.high, np.float32)
    common = dict(hidden_sizes=config.hidden_sizes, gamma=config.gamma, lr=config.lr)
    common.update(encoder=config.encoder, device=device)
    off_policy = dict(
        polyak=config.polyak, precision=config.precision, policy_average=config.policy_average
    )
    if config.algo in SAC_FAMILY:
        privileged_dim = 0
        if config.privileged_critic:
            from htssac.envs.laikago import PRIVILEGED_NAMES  # imports PyBullet

            privileged_dim = len(PRIVILEGED_NAMES)
        return SAC(
            layout, a_dim, low, high, alpha=config.alpha, **off_policy,
            auto_entropy=config.auto_entropy, target_entropy=config.target_entropy,
            critic_layer_norm=config.critic_layer_norm, critic=config.critic,
            critic_dropout=config.critic_dropout,
            critic_renorm_warmup=config.critic_renorm_warmup,
            privileged_dim=privileged_dim, **common,
        )  # fmt: skip
    if config.algo == "td3":
        return TD3(
            layout, a_dim, low, high, act_noise=config.act_noise, **off_policy,
            target_noise=config.target_noise, noise_clip=config.noise_clip,
            policy_delay=config.policy_delay, **common,
        )  # fmt: skip
    if config.algo == "ddpg":
        return DDPG(layout, a_dim, low, high, act_noise=config.act_noise, **off_policy, **common)
    if config.algo == "ppo":
        return PPO(
            layout, a_dim, low, high, gae_lambda=config.gae_lambda, clip_ratio=config.clip_ratio,
            epochs=config.ppo_epochs, minibatch_size=config.minibatch_size,
            ent_coef=config.ent_coef, vf_coef=config.vf_coef,
            max_grad_norm=config.max_grad_norm, **common,
        )  # fmt: skip
    raise ValueError(f"unknown algorithm {config.algo!r}")
