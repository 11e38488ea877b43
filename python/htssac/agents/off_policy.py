"""What the replay-based agents (SAC, TD3, DDPG) share: precision, optimisers, Polyak
averaging, the deployed policy (the actor, or an average of its weights), acting on one
observation, and saving / loading their state.

Each agent writes its own losses in one ``_update`` (CleanRL style); this base only wraps
it (:meth:`OffPolicyAgent.update`) and steps the optimisers.
"""

from __future__ import annotations

import contextlib
import copy
from typing import Any

import numpy as np
import torch

from htssac.checks import in_range
from htssac.choices import PRECISIONS

from .args import check_obs
from .buffer import Batch


class OffPolicyAgent:
    """Common plumbing of the replay-based agents (acting, saving, Polyak steps)."""

    actor: torch.nn.Module
    actor_average: torch.nn.Module | None = None
    policy_average: float = 0.0
    privileged_dim: int = 0
    """Width of the privileged vector the critic reads beside the history (SAC's option;
    0: none, and the batches carry none)."""
    device: torch.device
    _targets: list[tuple[list[torch.Tensor], list[torch.Tensor]]]

    def _setup_precision(self, precision: str) -> None:
        if precision not in PRECISIONS:
            raise ValueError(f"unknown precision {precision!r}; expected one of {PRECISIONS}")
        self.precision = precision

    def _setup_policy_average(self, rate: float) -> None:
        """Deploy an exponential moving average of the actor's weights, updated
        ``θ̄ ← ρ θ̄ + (1 − ρ) θ`` after every update, with ``rate`` ρ in [0, 1); 0 deploys
        the actor itself.  Why: the deterministic policy of one epoch can fall far more
        often than the next one's; averaging the last ~1/(1 − ρ) updates' weights removes
        the jitter of the latest steps (Polyak–Ruppert averaging).  Exploration and the
        losses still use the actor being trained."""
        in_range("policy_average", rate, 0.0, 1.0, high_open=True)
        self.policy_average = float(rate)
        self.actor_average = None
        if self.policy_average:
            self.actor_average = copy.deepcopy(self.actor).requires_grad_(False)

    @property
    def deployed_actor(self) -> torch.nn.Module:
        """The actor that deterministic acting, evaluation and saved policies use."""
        return self.actor if self.actor_average is None else self.actor_average

    @torch.no_grad()
    def _average_policy(self) -> None:
        if self.actor_average is None:
            return
        for average, weight in zip(
            self.actor_average.parameters(), self.actor.parameters(), strict=True
        ):
            average.lerp_(weight, 1.0 - self.policy_average)

    def _amp(self) -> torch.autocast | contextlib.nullcontext:
        """bf16 autocast for the update's matmuls (AMX on recent Xeons, tensor cores on
        GPUs); weights, optimiser state, losses and log-probabilities stay fp32."""
        if self.precision != "bf16":
            return contextlib.nullcontext()  # a disabled autocast still costs ~3 µs a use
        return torch.autocast(self.device.type, dtype=torch.bfloat16)

    def _optim(self, params) -> torch.optim.Adam:
        # fused Adam (one kernel per tensor, CPU and CUDA since torch 2.4) measured ~10%
        # faster per SAC update here than foreach Adam; foreach is the fallback
        params = list(params)
        try:
            return torch.optim.Adam(params, lr=self.lr, fused=True)
        except (RuntimeError, TypeError, ValueError):
            return torch.optim.Adam(params, lr=self.lr, foreach=True)

    @staticmethod
    def _step(opt: torch.optim.Optimizer) -> None:
        """``opt.step()``, then the gradients dropped."""
        opt.step()
        opt.zero_grad(set_to_none=True)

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
            losses = self._update(b)
            self._average_policy()
            return losses
        finally:
            if ftz:
                torch.set_flush_denormal(False)

    def _update(self, b: Batch) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    @torch.no_grad()
    def polyak_update(self) -> None:
        for targets, sources in self._targets:
            for target, source in zip(targets, sources, strict=True):
                target.lerp_(source, 1.0 - self.polyak)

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

    def _saved_modules(self) -> dict[str, torch.nn.Module]:
        mods = dict(self.modules())
        if self.actor_average is not None:
            mods["actor_average"] = self.actor_average
        return mods

    def state_dict(self) -> dict[str, Any]:
        return {
            "modules": {k: m.state_dict() for k, m in self._saved_modules().items()},
            "optimizers": {k: o.state_dict() for k, o in self.optimizers().items()},
            "extra": self.extra_state(),
        }

    def load_state_dict(self, state: dict[str, Any], policy_only: bool = False) -> None:
        """Load a :meth:`state_dict`; ``policy_only``: only the deployed policy, into both
        the actor and its average (a full checkpoint's ``actor_average`` where it has one,
        else its ``actor``, which is what a saved epoch policy holds)."""
        if policy_only:
            saved = state["modules"]
            weights = saved["actor_average"] if "actor_average" in saved else saved["actor"]
            self.actor.load_state_dict(weights)
            if self.actor_average is not None:
                self.actor_average.load_state_dict(weights)
            return
        mods = self._saved_modules()
        missing = sorted(set(mods) - set(state["modules"]))
        if missing:  # e.g. a checkpoint of an agent trained without policy_average
            raise ValueError(f"the saved agent state has no {missing}: it is another agent's")
        for k, m in mods.items():
            m.load_state_dict(state["modules"][k])
        for k, o in self.optimizers().items():
            o.load_state_dict(state["optimizers"][k])
        self.load_extra_state(state.get("extra", {}))
