"""Soft Actor-Critic (SAC, TD-SAC and HTS-SAC differ only in layout and encoder).

One linear :meth:`SAC._update`, every equation once (CleanRL style), with autograd:

* target  ``y = r + γ (1 − done) (min_i Q'_i(s', a') − α log π(a'|s'))``, ``a' ~ π(s')``
* critic  ``Σ_i mean (Q_i(s, a) − y)²`` over the fused twin critics
* actor   ``mean (α log π(ã|s) − min_i Q_i(s, ã))``, ``ã ~ π(s)`` reparameterised
* alpha   ``−mean (log α (log π(ã|s) + H̄))`` with target entropy ``H̄ = −dim(A)``
* Polyak  ``θ' ← ρ θ' + (1 − ρ) θ`` on every target parameter (``lerp_``).

With ``policy_average`` the deterministic policy is an average of the actor's weights
(:meth:`OffPolicyAgent._setup_policy_average`).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from htssac.checks import finite, in_range, positive_float
from htssac.layout import HistoryLayout

from .args import check_common
from .buffer import Batch
from .networks import EnsembleCritic, SquashedGaussianActor
from .off_policy import OffPolicyAgent


class SAC(OffPolicyAgent):
    """SAC with fused twin critics, target critics and automatic entropy tuning."""

    def __init__(
        self,
        layout: HistoryLayout,
        act_dim: int,
        act_low: np.ndarray,
        act_high: np.ndarray,
        hidden_sizes: Sequence[int] = (256, 256),
        gamma: float = 0.99,
        polyak: float = 0.995,
        lr: float = 3e-4,
        alpha: float = 0.2,
        auto_entropy: bool = True,
        target_entropy: float | None = None,
        encoder: str = "flat",
        device: str | torch.device = "cpu",
        precision: str = "fp32",
        critic_layer_norm: bool = False,
        policy_average: float = 0.0,
    ) -> None:
        self.device, hs = check_common(
            layout, act_dim, act_low, act_high, hidden_sizes, gamma, lr, device
        )
        in_range("polyak", polyak, 0.0, 1.0, high_open=True)
        positive_float("alpha", alpha)
        if target_entropy is not None:
            finite("target_entropy", target_entropy)
        self._setup_precision(precision)
        self.gamma, self.polyak, self.lr = float(gamma), float(polyak), float(lr)
        self.obs_width = layout.width
        self.actor = SquashedGaussianActor(layout, act_dim, hs, act_low, act_high, encoder).to(
            self.device
        )
        self._setup_policy_average(policy_average)
        self.critic = EnsembleCritic(
            layout, act_dim, hs, 2, encoder, layer_norm=bool(critic_layer_norm)
        ).to(self.device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.critic_opt = self._optim(self.critic.parameters())
        self.auto_entropy = bool(auto_entropy)
        self.target_entropy = float(-act_dim if target_entropy is None else target_entropy)
        self.log_alpha = torch.tensor(
            float(np.log(alpha)), device=self.device, requires_grad=self.auto_entropy
        )
        # the temperature steps with the actor: one optimiser call instead of two (the two
        # losses touch disjoint parameters, so the sum's gradients are each loss's own)
        params = list(self.actor.parameters()) + ([self.log_alpha] if self.auto_entropy else [])
        self.actor_opt = self._optim(params)
        self._targets = [(list(self.critic_target.parameters()), list(self.critic.parameters()))]

    def _act(self, x: torch.Tensor, deterministic: bool) -> torch.Tensor:
        return self.deployed_actor.deterministic(x) if deterministic else self.actor.sample(x)[0]

    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp())

    @torch.no_grad()
    def _soft_target(self, b: Batch, alpha: torch.Tensor) -> torch.Tensor:
        """``y = r + γ (1 − done) (min_i Q'_i(s', a') − α log π(a'|s'))``, ``a' ~ π(s')``."""
        with self._amp():
            a2, logp2 = self.actor.sample(b.next_obs)
            q_next = self.critic_target(b.next_obs, a2).amin(0)
            return b.rew + self.gamma * (1.0 - b.terminated) * (q_next - alpha * logp2)

    def _update(self, b: Batch) -> dict[str, torch.Tensor]:
        """One gradient step on critics, actor and temperature, then Polyak."""
        alpha = self.log_alpha.detach().exp()
        y = self._soft_target(b, alpha)
        with self._amp():
            q = self.critic(b.obs, b.act)  # (2, B)
        q_loss = F.mse_loss(q, y.expand_as(q)) * q.shape[0]  # Σ_i mean (Q_i − y)²
        q_loss.backward()
        self._step(self.critic_opt)

        # the critic is frozen for the actor's loss: its gradient reaches the actor only
        self.critic.requires_grad_(False)
        with self._amp():
            a, logp = self.actor.sample(b.obs)
            q_pi = self.critic(b.obs, a).amin(0)
        self.critic.requires_grad_(True)
        pi_loss = (alpha * logp - q_pi).mean()
        loss = pi_loss
        if self.auto_entropy:
            entropy_gap = logp.detach() + self.target_entropy
            loss = loss - (self.log_alpha * entropy_gap).mean()
        loss.backward()
        self._step(self.actor_opt)

        self.polyak_update()
        return {"q_loss": q_loss.detach(), "pi_loss": pi_loss.detach()}

    def modules(self) -> dict[str, torch.nn.Module]:
        return {"actor": self.actor, "critic": self.critic, "critic_target": self.critic_target}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"actor": self.actor_opt, "critic": self.critic_opt}

    def extra_state(self) -> dict[str, Any]:
        return {"log_alpha": self.log_alpha.detach().cpu()}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        if "log_alpha" in state:
            with torch.no_grad():
                self.log_alpha.copy_(state["log_alpha"])
