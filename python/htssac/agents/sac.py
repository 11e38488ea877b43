"""Soft Actor-Critic (SAC, TD-SAC and HTS-SAC differ only in layout and encoder).

One linear :meth:`SAC.update`, every equation once (CleanRL style):

* target  ``y = r + γ (1 − done) (min_i Q'_i(s', a') − α log π(a'|s'))``, ``a' ~ π(s')``
* critic  ``Σ_i mean (Q_i(s, a) − y)²`` over the fused twin critics
* actor   ``mean (α log π(ã|s) − min_i Q_i(s, ã))``, ``ã ~ π(s)`` reparameterised
* alpha   ``−mean (log α (log π(ã|s) + H̄))`` with target entropy ``H̄ = −dim(A)``
* Polyak  ``θ' ← ρ θ' + (1 − ρ) θ`` as one foreach lerp.
"""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from htssac.layout import HistoryLayout

from .args import check_common, check_obs, finite, in_range, positive_float
from .buffer import Batch
from .networks import (
    _LOG_STD_HALF,
    _LOG_STD_MID,
    EnsembleCritic,
    SquashedGaussianActor,
    min_member_input_grad,
    relu_mlp_backward,
    relu_mlp_forward,
    scalar,
)

PRECISIONS = ("fp32", "bf16")


def _fused_adam_state(state: dict, params: list[torch.Tensor]):
    """``(counter, (steps, exp_avgs, exp_avg_sqs))`` of an Adam state, for the fused call.

    The per-parameter step counters are made 0-d views of one tensor (``counter``), with
    their values, so that one ``add_`` advances them all: ``torch._foreach_add_`` over the
    6-7 counters of a SAC optimiser is a loop of as many ``add_`` calls on CPU, each
    converting the Python 1 to a tensor (8-9 µs measured, against 2 µs for one ``add_``).  The
    kernel reads the same values through the views; ``state_dict`` and ``opt.step()`` see
    ordinary step tensors.  ``counter`` is ``None`` (and the counters are left alone) where
    they differ in device or dtype.
    """
    st = [state[p] for p in params]
    steps = [s["step"] for s in st]
    counter = None
    if len({(t.device, t.dtype, t.dim()) for t in steps}) == 1 and steps[0].dim() == 0:
        counter = torch.stack(steps)
        for i, s in enumerate(st):
            s["step"] = counter[i]
        steps = [s["step"] for s in st]
    return counter, (steps, [s["exp_avg"] for s in st], [s["exp_avg_sq"] for s in st])


class OffPolicyAgent:
    """Common plumbing of the replay-based agents (acting, saving, Polyak steps)."""

    actor: torch.nn.Module
    device: torch.device
    _targets: list[tuple[list[torch.Tensor], list[torch.Tensor]]]

    def _setup_precision(self, precision: str) -> None:
        if precision not in PRECISIONS:
            raise ValueError(f"unknown precision {precision!r}; expected one of {PRECISIONS}")
        self.precision = precision

    def _amp(self) -> torch.autocast | contextlib.nullcontext:
        """bf16 autocast for the update's matmuls (AMX on recent Xeons, tensor cores on
        GPUs); weights, optimiser state, losses and log-probabilities stay fp32."""
        if self.precision != "bf16":
            return contextlib.nullcontext()  # a disabled autocast still costs ~3 µs a use
        return torch.autocast(self.device.type, dtype=torch.bfloat16)

    def _optim(self, params) -> torch.optim.Adam:
        # fused Adam (one kernel per tensor, CPU and CUDA since torch 2.4) measured ~10%
        # faster per SAC update here than foreach Adam, which on CPU is a loop of ~10 ops
        # per tensor; foreach is the fallback for older torch
        params = list(params)
        try:
            return torch.optim.Adam(params, lr=self.lr, fused=True)
        except (RuntimeError, TypeError, ValueError):
            return torch.optim.Adam(params, lr=self.lr, foreach=True)

    def _step(self, opt: torch.optim.Optimizer) -> None:
        """``opt.step()``, then the gradients dropped (``zero_grad(set_to_none=True)``).

        For a fused Adam this calls the fused kernel directly on the optimiser's own state:
        ``Adam.step`` re-gathers parameters, gradients and state and regroups them by
        device and dtype on every call, which measured ~90 µs per call here, as long as
        the kernel itself.  Same kernel, same arguments, so bit-identical results; any
        case it does not cover (first step, foreach Adam, missing gradients, tensor
        hyper-parameters) goes through ``opt.step()``.
        """
        group = opt.param_groups[0]
        params = group["params"]
        state = opt.state
        fast = (
            len(opt.param_groups) == 1
            and group.get("fused")
            and not (group["amsgrad"] or group["maximize"] or group["weight_decay"])
            and not group.get("decoupled_weight_decay")
            and not isinstance(group["lr"], torch.Tensor)
            and len(state) == len(params)
        )
        grads = [p.grad for p in params]
        if fast and all(g is not None for g in grads):
            # the state lists, rebuilt only when the state is (load_state_dict replaces it)
            cache = self.__dict__.setdefault("_adam_lists", {}).get(id(opt))
            if cache is None or cache[0] is not state:
                cache = self._adam_lists[id(opt)] = (state, *_fused_adam_state(state, params))
            _, counter, (steps, exp_avgs, exp_avg_sqs) = cache
            beta1, beta2 = group["betas"]
            if counter is not None:
                counter.add_(1)  # every parameter's step counter, one op
            else:
                torch._foreach_add_(steps, 1)
            torch._fused_adam_(
                params, grads, exp_avgs, exp_avg_sqs, [], steps, amsgrad=False,
                lr=group["lr"], beta1=beta1, beta2=beta2, weight_decay=0.0, eps=group["eps"],
                maximize=False, grad_scale=None, found_inf=None,
            )  # fmt: skip
        else:
            opt.step()
        for p in params:
            p.grad = None

    @staticmethod
    def _requires_grad(params: list[torch.Tensor], flag: bool) -> None:
        # a loop over the optimiser's parameter list: Module.requires_grad_ walks the
        # module tree, ~35 µs per call measured (twice per update)
        for p in params:
            p.requires_grad_(flag)

    def update(self, b: Batch) -> dict[str, torch.Tensor]:
        """One gradient update on a sampled batch; returns the losses as 0-d tensors.

        Runs with denormal floats flushed to zero (FTZ/DAZ), switched off again afterwards
        (torch's default), so nothing outside the update is affected.  Adam's moment
        estimates of weights that stop receiving gradients (dead ReLU units) decay
        geometrically into the denormal range: 8-13% of the SAC Adam state after 1000
        updates on Pendulum.  Arithmetic on denormals takes a slow microcode path on x86,
        and the same training loop ran 25% slower per step without the flush (9.75 vs
        7.79 ms).  A denormal (< 1.2e-38) changes nothing that matters here: Adam divides
        by √v + ε with ε = 1e-8.
        """
        ftz = torch.set_flush_denormal(True)  # False where the CPU has no FTZ/DAZ
        try:
            return self._update(b)
        finally:
            if ftz:
                torch.set_flush_denormal(False)

    def _update(self, b: Batch) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    @torch.no_grad()
    def polyak_update(self) -> None:
        for target, source in self._targets:
            torch._foreach_lerp_(target, source, 1.0 - self.polyak)

    @torch.inference_mode()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Action for one flat history vector (environment scale)."""
        check_obs(obs, self.obs_width)
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.device).unsqueeze(0)
        return self._act(x, deterministic)[0].cpu().numpy()

    def _act(self, x: torch.Tensor, deterministic: bool) -> torch.Tensor:
        raise NotImplementedError

    def modules(self) -> dict[str, torch.nn.Module]:
        raise NotImplementedError

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        raise NotImplementedError

    def extra_state(self) -> dict[str, Any]:
        return {}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        return {
            "modules": {k: m.state_dict() for k, m in self.modules().items()},
            "optimizers": {k: o.state_dict() for k, o in self.optimizers().items()},
            "extra": self.extra_state(),
        }

    def load_state_dict(self, state: dict[str, Any], policy_only: bool = False) -> None:
        mods = self.modules()
        if policy_only:
            self.actor.load_state_dict(state["modules"]["actor"])
            return
        for k, m in mods.items():
            m.load_state_dict(state["modules"][k])
        for k, o in self.optimizers().items():
            o.load_state_dict(state["optimizers"][k])
        self.load_extra_state(state.get("extra", {}))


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
        hand_backward: bool = True,
    ) -> None:
        self.device, hs = check_common(
            layout, act_dim, act_low, act_high, hidden_sizes, gamma, lr, device
        )
        in_range("polyak", polyak, 0.0, 1.0, high_open=True)
        positive_float("alpha", alpha)
        if target_entropy is not None:
            finite("target_entropy", target_entropy)
        self._setup_precision(precision)
        # hand-derived gradients where they apply (see _update_by_hand); False: autograd
        self.hand_backward = bool(hand_backward)
        self.gamma, self.polyak, self.lr = float(gamma), float(polyak), float(lr)
        self.obs_width = layout.width
        self.actor = SquashedGaussianActor(layout, act_dim, hs, act_low, act_high, encoder).to(
            self.device
        )
        self.critic = EnsembleCritic(layout, act_dim, hs, 2, encoder).to(self.device)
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

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Action for one flat history vector (environment scale)."""
        check_obs(obs, self.obs_width)
        a = self.actor.act_numpy(obs, deterministic) if np.ndim(obs) == 1 else None
        return super().act(obs, deterministic) if a is None else a

    def _act(self, x: torch.Tensor, deterministic: bool) -> torch.Tensor:
        return self.actor.deterministic(x) if deterministic else self.actor.sample(x)[0]

    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp())

    @torch.no_grad()
    def _soft_target(self, b: Batch, alpha: torch.Tensor) -> torch.Tensor:
        """``y = r + γ (1 − done) (min_i Q'_i(s', a') − α log π(a'|s'))``, ``a' ~ π(s')``."""
        with self._amp():
            a2, logp2 = self.actor.sample(b.next_obs)
            q_next = self.critic_target(b.next_obs, a2).amin(0)
            q_next = torch.addcmul(q_next, alpha, logp2, value=-1.0)
            return torch.addcmul(b.rew, scalar(1.0) - b.terminated, q_next, value=self.gamma)

    def _update(self, b: Batch) -> dict[str, torch.Tensor]:
        """One gradient step on critics, actor and temperature, then Polyak."""
        alpha = self.log_alpha.detach().exp()
        plain = self._plain_params()
        if plain is not None:
            return self._update_by_hand(b, alpha, *plain)
        y = self._soft_target(b, alpha)
        with self._amp():
            q = self.critic(b.obs, b.act)  # (2, B)
        q_loss = F.mse_loss(q, y.expand_as(q)) * scalar(q.shape[0])  # Σ_i mean (Q_i − y)²
        q_loss.backward()
        self._step(self.critic_opt)

        # freezing the critic (a few tensors) skips its weight gradients in the actor pass
        critic_params = self.critic_opt.param_groups[0]["params"]
        self._requires_grad(critic_params, False)
        with self._amp():
            a, logp = self.actor.sample(b.obs)
            q_pi = self.critic.min_q(b.obs, a)
        self._requires_grad(critic_params, True)
        pi_loss = (alpha * logp - q_pi).mean()
        loss = pi_loss
        if self.auto_entropy:
            entropy_gap = logp.detach() + scalar(self.target_entropy)
            loss = loss - (self.log_alpha * entropy_gap).mean()
        loss.backward()
        self._step(self.actor_opt)

        self.polyak_update()
        return {"q_loss": q_loss.detach(), "pi_loss": pi_loss.detach()}

    def _plain_params(self) -> tuple[list[torch.Tensor], list[torch.Tensor]] | None:
        """Actor and critic parameters for :meth:`_update_by_hand`, or ``None`` where it does
        not apply: bf16, an encoder with parameters (grouped), hooks, frozen parameters, or
        ``hand_backward`` switched off."""
        if not self.hand_backward or self.precision != "fp32":
            return None
        actor, critic = self.actor.plain_params(), self.critic.plain_params()
        if actor is None or critic is None:
            return None
        if not all(p.requires_grad for p in (*actor, *critic)):
            return None
        return actor, critic

    @torch.no_grad()
    def _update_by_hand(
        self,
        b: Batch,
        alpha: torch.Tensor,
        actor: list[torch.Tensor],
        critic: list[torch.Tensor],
    ) -> dict[str, torch.Tensor]:
        """:meth:`_update`'s losses and steps with hand-derived gradients (plain MLPs, fp32).

        The same forward ops and the same products as the autograd path (which
        ``test_hand_backward_matches_autograd`` compares it with), without recording a
        graph or running autograd's engine: 0.8 ms less per Laikago update here (6.4 vs
        7.2 ms).  Gradients, with ``B`` the batch and ``E`` the critics:

        * critic: ``∂/∂Q_e = 2 (Q_e − y) / B``, then back through the ReLU stack;
        * actor: with ``ã = scale·tanh u + bias``, ``u = μ + σ ε``, ``log σ = m + h tanh z``,
          ``∂/∂μ = −(1/B) ∂Q_min/∂ã · scale (1 − tanh² u) + (2α/B) tanh u`` (the tanh-Gaussian
          log-density's derivative in ``u`` is ``2 tanh u``), ``∂/∂log σ = ∂/∂μ · σ ε − α/B``
          and ``∂/∂z = ∂/∂log σ · h (1 − tanh² z)``;
        * temperature: ``∂/∂log α = −mean(log π + H̄)``.
        """
        y = self._soft_target(b, alpha)
        n = b.obs.shape[0]
        x = torch.cat([b.obs, b.act], dim=-1)
        q, acts = relu_mlp_forward(x, critic)
        err = q.squeeze(-1) - y  # (E, B)
        q_loss = err.square().sum() / n  # Σ_e mean_b (Q_e − y)²
        grads = relu_mlp_backward(x, acts, critic, err.mul_(2.0 / n).unsqueeze(-1))
        for p, g in zip(critic, grads, strict=True):
            p.grad = g
        self._step(self.critic_opt)

        head, acts = relu_mlp_forward(b.obs, actor)
        mean, log_std = self.actor.split_head(head)
        noise = torch.randn_like(mean)
        a, logp, tanh_u = self.actor.squash(mean, log_std, noise)
        q_pi, acts_q = relu_mlp_forward(torch.cat([b.obs, a], dim=-1), critic)
        q_pi, member = q_pi.squeeze(-1).min(0)
        pi_loss = (alpha * logp - q_pi).mean()
        grad_a = min_member_input_grad(
            torch.full_like(q_pi, -1.0 / n), member, acts_q, critic, b.obs.shape[1]
        )
        scale = self.actor._buffers["action_scale"]
        d_mean = grad_a.mul_(scale).mul_(1.0 - tanh_u * tanh_u).add_(tanh_u * (2.0 / n) * alpha)
        tanh_z = (log_std - _LOG_STD_MID) / _LOG_STD_HALF
        d_log_std = (d_mean * log_std.exp() * noise).sub_(alpha / n)
        d_z = d_log_std.mul_(_LOG_STD_HALF).mul_(1.0 - tanh_z * tanh_z)
        grads = relu_mlp_backward(b.obs, acts, actor, torch.cat([d_mean, d_z], dim=-1))
        for p, g in zip(actor, grads, strict=True):
            p.grad = g
        if self.auto_entropy:
            self.log_alpha.grad = (logp + self.target_entropy).mean().neg_()
        self._step(self.actor_opt)

        self.polyak_update()
        return {"q_loss": q_loss, "pi_loss": pi_loss}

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
