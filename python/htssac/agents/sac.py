"""Soft Actor-Critic (SAC, TD-SAC and HTS-SAC differ only in layout and encoder).

One linear :meth:`SAC._update`, every equation once (CleanRL style), with autograd:

* target  ``y = r + γ (1 − done) (min_i Q'_i(s', a') − α log π(a'|s'))``, ``a' ~ π(s')``
* critic  ``Σ_i mean (Q_i(s, a) − y)²`` over the fused twin critics
* actor   ``mean (α log π(ã|s) − min_i Q_i(s, ã))``, ``ã ~ π(s)`` reparameterised
* alpha   ``−mean (log α (log π(ã|s) + H̄))`` with target entropy ``H̄ = −dim(A)``
* Polyak  ``θ' ← ρ θ' + (1 − ρ) θ`` on every target parameter (``lerp_``).

The critic is one of :data:`~htssac.choices.CRITICS`:

* ``"standard"``: twin MLPs (with ``critic_layer_norm``, a LayerNorm in each hidden
  layer) and their Polyak target networks, as above.
* ``"droq"`` (Hiraoka et al. 2022, "Dropout Q-functions"): every hidden layer of the twin
  critics is ``Linear → Dropout(critic_dropout) → LayerNorm → ReLU``; target networks
  and Polyak as above.  Dropout is on wherever the critic is read (target, critic loss,
  actor loss), as in DroQ.  DroQ's sample efficiency comes with an update-to-data ratio
  well above 1, which is the config's ``utd`` (e.g. 20, DroQ's choice); its ensemble of
  two critics is SAC's.
* ``"crossq"`` (Bhatt et al. 2024): :class:`~htssac.agents.networks.BatchRenorm` on the
  critic's input and in each hidden layer (``Linear → ReLU → BatchRenorm``), and no
  target network: one train-mode pass of the critic over the concatenated batch
  ``[(s, a); (s', a')]``, so that the normalisation statistics cover both halves, gives
  ``Q_i(s, a)`` and, with stop-gradient ``sg``,

  target  ``y = r + γ (1 − done) (min_i sg(Q_i(s', a')) − α log π(a'|s'))``;

  the actor's loss reads the critic in eval mode (running statistics).  Polyak is then
  a no-op.  BatchRenorm is plain batch norm for ``critic_renorm_warmup`` critic updates,
  then renormalises with fixed bounds (see its class).  Not implemented, and no config
  key for them: CrossQ's wider critic (2048 units; ``hidden_sizes`` is shared with the
  actor), Adam's β₁ = 0.5 and its policy delay of 3 (the actor steps on every update).

With ``policy_average`` the deterministic policy is an average of the actor's weights
(:meth:`OffPolicyAgent._setup_policy_average`).

``privileged_dim`` > 0 makes the critic privileged (asymmetric actor-critic): every
``Q_i(s, ·)`` above also reads the privileged vector of ``s`` (``Batch.privileged``, of
``s'`` in the target), while the actor reads the history alone, so the deployed policy
needs nothing the robot cannot sense.  The equations are the same ones.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from htssac.checks import finite, in_range, integer, positive_float
from htssac.choices import CRITICS
from htssac.layout import HistoryLayout

from .args import check_common
from .buffer import Batch
from .networks import EnsembleCritic, SquashedGaussianActor
from .off_policy import OffPolicyAgent


class SAC(OffPolicyAgent):
    """SAC with fused twin critics, target critics and automatic entropy tuning.

    ``critic`` (one of :data:`~htssac.choices.CRITICS`, see the module's docstring):
    ``"standard"``, ``"droq"`` (dropout rate ``critic_dropout``) or ``"crossq"`` (batch
    renormalisation with a warm-up of ``critic_renorm_warmup`` critic updates, no target
    network: :attr:`critic_target` is None).  ``privileged_dim`` > 0: a privileged critic
    (module docstring); every batch must then carry the privileged vectors.
    """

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
        critic: str = "standard",
        critic_dropout: float = 0.01,
        critic_renorm_warmup: int = 100_000,
        privileged_dim: int = 0,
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
        self.privileged_dim = integer("privileged_dim", privileged_dim, 0)
        self.critic = self._build_critic(
            layout, act_dim, hs, encoder, critic, critic_layer_norm, critic_dropout,
            critic_renorm_warmup,
        )  # fmt: skip
        self.critic_target: EnsembleCritic | None = None
        if critic != "crossq":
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
        self._targets = []
        if self.critic_target is not None:
            self._targets = [
                (list(self.critic_target.parameters()), list(self.critic.parameters()))
            ]

    def _build_critic(
        self,
        layout: HistoryLayout,
        act_dim: int,
        hidden_sizes: tuple[int, ...],
        encoder: str,
        kind: str,
        layer_norm: bool,
        dropout: float,
        renorm_warmup: int,
    ) -> EnsembleCritic:
        """The twin critics of kind ``kind`` (checked here, with its options)."""
        if kind not in CRITICS:
            raise ValueError(f"unknown critic {kind!r}; expected one of {CRITICS}")
        if kind != "standard" and layer_norm:
            raise ValueError(
                f"critic_layer_norm is an option of the standard critic, not of {kind!r} "
                "(droq has its layer norm already, crossq normalises with BatchRenorm)"
            )
        self.critic_kind = kind
        options: dict[str, Any] = {"layer_norm": bool(layer_norm)}
        if kind == "droq":
            p = in_range("critic_dropout", dropout, 0.0, 1.0, high_open=True)
            options = {"layer_norm": True, "dropout": p}
        elif kind == "crossq":
            options = {"renorm_warmup": integer("critic_renorm_warmup", renorm_warmup, 0)}
        options["privileged_dim"] = self.privileged_dim
        return EnsembleCritic(layout, act_dim, hidden_sizes, 2, encoder, **options).to(self.device)

    def _act(self, x: torch.Tensor, deterministic: bool) -> torch.Tensor:
        return self.deployed_actor.deterministic(x) if deterministic else self.actor.sample(x)[0]

    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp())

    def _q_and_target(self, b: Batch, alpha: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``Q_i(s, a)`` ``(2, B)`` and the soft target ``y`` ``(B,)`` (no gradient):
        ``y = r + γ (1 − done) (min_i Q'_i(s', a') − α log π(a'|s'))``, ``a' ~ π(s')``,
        with ``Q'`` the target critics, or for CrossQ the critic itself, evaluated on
        ``(s, a)`` and ``(s', a')`` in one pass and stopped from the gradient (a
        privileged critic reads the privileged vectors of s and s' beside them)."""
        with torch.no_grad(), self._amp():
            a2, logp2 = self.actor.sample(b.next_obs)
        if self.critic_target is None:
            both = None
            if b.privileged is not None:
                both = torch.cat([b.privileged, b.next_privileged])
            with self._amp():
                q_both = self.critic(torch.cat([b.obs, b.next_obs]), torch.cat([b.act, a2]), both)
            q, q_next = q_both.chunk(2, dim=1)
            q_next = q_next.detach()
        else:
            with torch.no_grad(), self._amp():
                q_next = self.critic_target(b.next_obs, a2, b.next_privileged)
            with self._amp():
                q = self.critic(b.obs, b.act, b.privileged)
        y = b.rew + self.gamma * (1.0 - b.terminated) * (q_next.amin(0) - alpha * logp2)
        return q, y

    def _update(self, b: Batch) -> dict[str, torch.Tensor]:
        """One gradient step on critics, actor and temperature, then Polyak."""
        alpha = self.log_alpha.detach().exp()
        q, y = self._q_and_target(b, alpha)
        q_loss = F.mse_loss(q, y.expand_as(q)) * q.shape[0]  # Σ_i mean (Q_i − y)²
        q_loss.backward()
        self._step(self.critic_opt)

        # the critic is frozen for the actor's loss: its gradient reaches the actor only;
        # CrossQ's critic is read with its running statistics (eval mode), while DroQ's
        # keeps its dropout on (train mode), as in its paper
        self.critic.requires_grad_(False).train(self.critic_target is not None)
        with self._amp():
            a, logp = self.actor.sample(b.obs)
            q_pi = self.critic(b.obs, a, b.privileged).amin(0)
        self.critic.requires_grad_(True).train()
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
        mods = {"actor": self.actor, "critic": self.critic}
        if self.critic_target is not None:
            mods["critic_target"] = self.critic_target
        return mods

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"actor": self.actor_opt, "critic": self.critic_opt}

    def extra_state(self) -> dict[str, Any]:
        return {"log_alpha": self.log_alpha.detach().cpu()}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        if "log_alpha" in state:
            with torch.no_grad():
                self.log_alpha.copy_(state["log_alpha"])
