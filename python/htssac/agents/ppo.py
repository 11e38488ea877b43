"""PPO (Schulman et al. 2017) with GAE, the clipped objective and vector environments.

It keeps its own rollout storage (on-policy data is not replayed) but uses the shared
MLP builder and history encoders.

* GAE   ``δ_t = r_t + γ V(s_{t+1}) (1 − done_t) − V(s_t)``,
        ``A_t = δ_t + γ λ (1 − done_t) A_{t+1}``, returns ``A_t + V(s_t)``
* loss  ``−mean min(ρ A, clip(ρ, 1 ± ε) A) + c_v mean (V − R)² − c_e H``, ``ρ = π/π_old``.
Truncated episodes are bootstrapped: the reward of the last step gets ``γ V(final obs)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from htssac.checks import in_range, non_negative_float, positive_float, positive_int
from htssac.layout import HistoryLayout

from .args import check_common, check_obs
from .networks import GaussianActorCritic


class RolloutStorage:
    """``(T, N)`` arrays of one rollout of ``N`` vector environments."""

    def __init__(self, steps: int, n_envs: int, obs_dim: int, act_dim: int) -> None:
        shape = (steps, n_envs)
        self.obs = torch.zeros((*shape, obs_dim))
        self.raw_act = torch.zeros((*shape, act_dim))
        self.logp = torch.zeros(shape)
        self.rew = torch.zeros(shape)
        self.done = torch.zeros(shape)
        self.value = torch.zeros(shape)
        self.t = 0

    def add(self, obs, raw_act, logp, rew, done, value) -> None:
        t = self.t
        self.obs[t], self.raw_act[t], self.logp[t] = obs, raw_act, logp
        self.rew[t], self.done[t], self.value[t] = rew, done, value
        self.t += 1


class PPO:
    """Clipped PPO with a Gaussian policy (state-independent log std)."""

    def __init__(
        self,
        layout: HistoryLayout,
        act_dim: int,
        act_low: np.ndarray,
        act_high: np.ndarray,
        hidden_sizes: Sequence[int] = (64, 64),
        gamma: float = 0.99,
        lr: float = 3e-4,
        gae_lambda: float = 0.95,
        clip_ratio: float = 0.2,
        epochs: int = 10,
        minibatch_size: int = 64,
        ent_coef: float = 0.0,
        vf_coef: float = 0.5,
        max_grad_norm: float = 0.5,
        encoder: str = "flat",
        device: str | torch.device = "cpu",
    ) -> None:
        self.device, hs = check_common(
            layout, act_dim, act_low, act_high, hidden_sizes, gamma, lr, device
        )
        in_range("gae_lambda", gae_lambda, 0.0, 1.0)
        positive_float("clip_ratio", clip_ratio)
        positive_int("epochs", epochs)
        positive_int("minibatch_size", minibatch_size)
        for name, value in (("ent_coef", ent_coef), ("vf_coef", vf_coef)):
            non_negative_float(name, value)
        positive_float("max_grad_norm", max_grad_norm)
        self.obs_width = layout.width
        self.actor = GaussianActorCritic(layout, act_dim, hs, act_low, act_high, encoder).to(
            self.device
        )
        self.opt = torch.optim.Adam(self.actor.parameters(), lr=lr, eps=1e-5, foreach=True)
        self.gamma, self.lam, self.clip = float(gamma), float(gae_lambda), float(clip_ratio)
        self.epochs, self.minibatch_size = int(epochs), int(minibatch_size)
        self.ent_coef, self.vf_coef = float(ent_coef), float(vf_coef)
        self.max_grad_norm = float(max_grad_norm)
        self.alpha = float("nan")

    @torch.inference_mode()
    def step(self, obs: np.ndarray) -> tuple[np.ndarray, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample for a batch of observations: (env action, raw action, log p, value)."""
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        dist = self.actor.dist(x)
        u = dist.sample()
        return (
            self.actor.to_env(u).cpu().numpy(),
            u.cpu(),
            dist.log_prob(u).sum(-1).cpu(),
            self.actor.value(x).cpu(),
        )

    @torch.inference_mode()
    def value(self, obs: np.ndarray) -> torch.Tensor:
        return self.actor.value(torch.as_tensor(obs, dtype=torch.float32, device=self.device))

    @property
    def deployed_actor(self) -> torch.nn.Module:
        """The actor that evaluation and saved policies use (PPO keeps no average)."""
        return self.actor

    @torch.inference_mode()
    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Action for one flat history vector (environment scale)."""
        check_obs(obs, self.obs_width)
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.device).unsqueeze(0)
        if deterministic:
            return self.actor.deterministic(x)[0].cpu().numpy()
        return self.actor.to_env(self.actor.dist(x).sample())[0].cpu().numpy()

    def update(self, ro: RolloutStorage, last_value: torch.Tensor) -> dict[str, float]:
        """GAE over the rollout, then ``epochs`` passes of minibatch clipped-PPO steps."""
        T = ro.t
        adv = torch.zeros_like(ro.rew[:T])
        gae = torch.zeros_like(last_value)
        next_value = last_value
        for t in reversed(range(T)):
            nonterminal = 1.0 - ro.done[t]
            delta = ro.rew[t] + self.gamma * next_value * nonterminal - ro.value[t]
            gae = delta + self.gamma * self.lam * nonterminal * gae
            adv[t] = gae
            next_value = ro.value[t]
        ret = adv + ro.value[:T]

        dev = self.device
        obs = ro.obs[:T].flatten(0, 1).to(dev)
        raw = ro.raw_act[:T].flatten(0, 1).to(dev)
        old_logp = ro.logp[:T].flatten().to(dev)
        adv, ret = adv.flatten().to(dev), ret.flatten().to(dev)
        n = obs.shape[0]
        mb = min(self.minibatch_size, n)
        stats = {"pi_loss": 0.0, "q_loss": 0.0}
        count = 0
        for _ in range(self.epochs):
            perm = torch.randperm(n, device=dev)
            for start in range(0, n - mb + 1, mb):
                idx = perm[start : start + mb]
                dist = self.actor.dist(obs[idx])
                logp = dist.log_prob(raw[idx]).sum(-1)
                ratio = (logp - old_logp[idx]).exp()
                a = adv[idx]
                if a.numel() > 1:  # one row (a last rollout of one step) has no spread
                    a = (a - a.mean()) / (a.std() + 1e-8)
                pi_loss = -torch.min(ratio * a, ratio.clamp(1 - self.clip, 1 + self.clip) * a)
                pi_loss = pi_loss.mean()
                v_loss = (self.actor.value(obs[idx]) - ret[idx]).pow(2).mean()
                entropy = dist.entropy().sum(-1).mean()
                loss = pi_loss + self.vf_coef * v_loss - self.ent_coef * entropy
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
                self.opt.step()
                stats["pi_loss"] += float(pi_loss.detach())
                stats["q_loss"] += float(
                    v_loss.detach()
                )  # value loss, reported in the q_loss column
                count += 1
        return {k: v / max(count, 1) for k, v in stats.items()}

    def state_dict(self) -> dict[str, Any]:
        return {
            "modules": {"actor": self.actor.state_dict()},
            "optimizers": {"opt": self.opt.state_dict()},
        }

    def load_state_dict(self, state: dict[str, Any], policy_only: bool = False) -> None:
        self.actor.load_state_dict(state["modules"]["actor"])
        if not policy_only:
            self.opt.load_state_dict(state["optimizers"]["opt"])
