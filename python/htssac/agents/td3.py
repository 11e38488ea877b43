"""TD3 (Fujimoto et al. 2018) on the shared buffer, MLP builder and loop.

* target  ``y = r + γ (1 − done) min_i Q'_i(s', clip(μ'(s') + clip(ε, −c, c)))``
* critic  ``Σ_i mean (Q_i(s, a) − y)²`` (fused twin critics)
* actor   every ``policy_delay`` updates: ``−mean Q_1(s, μ(s))``, then Polyak on all targets.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np
import torch

from htssac.checks import in_range, non_negative_float, positive_int
from htssac.layout import HistoryLayout

from .args import check_common
from .buffer import Batch
from .networks import DeterministicActor, EnsembleCritic
from .off_policy import OffPolicyAgent


class TD3(OffPolicyAgent):
    """TD3; with ``twin=False, policy_delay=1, target_noise=0`` it is DDPG."""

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
        target_noise: float = 0.2,
        noise_clip: float = 0.5,
        policy_delay: int = 2,
        twin: bool = True,
        encoder: str = "flat",
        device: str | torch.device = "cpu",
        precision: str = "fp32",
        policy_average: float = 0.0,
    ) -> None:
        self.device, hs = check_common(
            layout, act_dim, act_low, act_high, hidden_sizes, gamma, lr, device
        )
        in_range("polyak", polyak, 0.0, 1.0, high_open=True)
        for name, value in (("act_noise", act_noise), ("target_noise", target_noise)):
            non_negative_float(name, value)
        non_negative_float("noise_clip", noise_clip)
        positive_int("policy_delay", policy_delay)
        self._setup_precision(precision)
        self.gamma, self.polyak, self.lr = float(gamma), float(polyak), float(lr)
        self.obs_width = layout.width
        self.actor = DeterministicActor(layout, act_dim, hs, act_low, act_high, encoder).to(
            self.device
        )
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self._setup_policy_average(policy_average)
        self.critic = EnsembleCritic(layout, act_dim, hs, 2 if twin else 1, encoder).to(self.device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = self._optim(self.actor.parameters())
        self.critic_opt = self._optim(self.critic.parameters())
        scale = self.actor.action_scale
        # noise parameters are fractions of the half-range of the action box
        self.act_noise = float(act_noise)
        self.target_noise = target_noise * scale
        self.noise_clip = noise_clip * scale
        self._smooth = target_noise > 0
        self.policy_delay = int(policy_delay)
        self.n_updates = 0
        self._pi_loss = torch.zeros((), device=self.device)
        self._targets = [
            (list(self.critic_target.parameters()), list(self.critic.parameters())),
            (list(self.actor_target.parameters()), list(self.actor.parameters())),
        ]

    def _act(self, x: torch.Tensor, deterministic: bool) -> torch.Tensor:
        if deterministic:
            return self.deployed_actor(x)
        a = self.actor(x)
        if self.act_noise == 0:
            return a
        scale, bias = self.actor.action_scale, self.actor.action_bias
        a = a + self.act_noise * scale * torch.randn_like(a)
        return torch.maximum(torch.minimum(a, bias + scale), bias - scale)

    def _update(self, b: Batch) -> dict[str, torch.Tensor]:
        """One critic step; an actor step and Polyak every ``policy_delay`` calls."""
        with torch.no_grad(), self._amp():
            a2 = self.actor_target(b.next_obs)
            if self._smooth:
                noise = torch.randn_like(a2) * self.target_noise
                a2 = a2 + torch.maximum(torch.minimum(noise, self.noise_clip), -self.noise_clip)
                lo = self.actor.action_bias - self.actor.action_scale
                hi = self.actor.action_bias + self.actor.action_scale
                a2 = torch.maximum(torch.minimum(a2, hi), lo)
            q_next = self.critic_target(b.next_obs, a2).amin(0)
            y = b.rew + self.gamma * (1.0 - b.terminated) * q_next
        with self._amp():
            q = self.critic(b.obs, b.act)
        q_loss = (q - y).pow(2).mean(1).sum()
        q_loss.backward()
        self._step(self.critic_opt)

        self.n_updates += 1
        if self.n_updates % self.policy_delay == 0:
            self.critic.requires_grad_(False)  # the actor's loss trains the actor only
            with self._amp():
                pi_loss = -self.critic(b.obs, self.actor(b.obs))[0].mean()
            self.critic.requires_grad_(True)
            pi_loss.backward()
            self._step(self.actor_opt)
            self.polyak_update()
            self._pi_loss = pi_loss.detach()
        return {"q_loss": q_loss.detach(), "pi_loss": self._pi_loss}

    @property
    def alpha(self) -> float:
        return float("nan")

    def modules(self) -> dict[str, torch.nn.Module]:
        return {
            "actor": self.actor,
            "actor_target": self.actor_target,
            "critic": self.critic,
            "critic_target": self.critic_target,
        }

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"actor": self.actor_opt, "critic": self.critic_opt}

    def extra_state(self) -> dict:
        return {"n_updates": self.n_updates}

    def load_extra_state(self, state: dict) -> None:
        self.n_updates = int(state.get("n_updates", 0))
