"""Networks shared by every algorithm: the one MLP builder and the history encoders.

* :func:`mlp` builds every multilayer perceptron; with ``ensemble=E`` it builds ``E``
  independent MLPs evaluated in one batched pass (fused twin critics).
* :func:`make_encoder` builds the heterogeneous time-series input network of HTS-SAC:
  ``"flat"`` concatenates the history vector as it is; ``"grouped"`` runs one temporal
  encoder per :class:`~htssac.layout.LayoutGroup` (channels that share a history length)
  and concatenates the features, which are then fused into the actor and critic trunks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional as F

from htssac.choices import ENCODERS
from htssac.layout import HistoryLayout


class BatchedLinear(nn.Module):
    """``E`` independent linear layers applied in one ``baddbmm``.

    Input ``(B, in)`` (shared by all members) or ``(E, B, in)``; output ``(E, B, out)``.
    Initialised like :class:`torch.nn.Linear` member by member.
    """

    def __init__(self, ensemble: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.ensemble = ensemble
        self.in_features = in_features
        self.out_features = out_features
        bound = 1.0 / math.sqrt(in_features)
        self.weight = nn.Parameter(
            torch.empty(ensemble, in_features, out_features).uniform_(-bound, bound)
        )
        self.bias = nn.Parameter(torch.empty(ensemble, 1, out_features).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 2:
            # a shared (B, in) input is broadcast as a stride-0 view, not copied E times
            x = x.expand(self.ensemble, *x.shape)
        return torch.baddbmm(self.bias, x, self.weight)

    def extra_repr(self) -> str:
        return f"ensemble={self.ensemble}, in={self.in_features}, out={self.out_features}"


def mlp(
    in_dim: int,
    hidden_sizes: Sequence[int],
    out_dim: int,
    activation: type[nn.Module] = nn.ReLU,
    output_activation: type[nn.Module] | None = None,
    ensemble: int | None = None,
    layer_norm: bool = False,
) -> nn.Sequential:
    """The one MLP builder: ``in → hidden_sizes... → out`` with ``activation`` between.

    ``ensemble=E`` gives ``E`` independent MLPs in one module (output ``(E, B, out)``).
    ``layer_norm`` puts a LayerNorm after every hidden linear layer, before the activation
    (the critic regularisation of DroQ and of Walk in the Park).  It has no gain and bias
    of its own, so that ensemble members share nothing; the next linear layer scales.
    """
    sizes = [int(in_dim), *(int(h) for h in hidden_sizes), int(out_dim)]
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        if ensemble is None:
            layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        else:
            layers.append(BatchedLinear(ensemble, sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 and layer_norm:
            layers.append(nn.LayerNorm(sizes[i + 1], elementwise_affine=False))
        if i < len(sizes) - 2:
            # in-place ReLU saves one activation-sized allocation per layer
            layers.append(activation(inplace=True) if activation is nn.ReLU else activation())
        elif output_activation is not None:
            layers.append(output_activation())
    return nn.Sequential(*layers)


# ----- history encoders -------------------------------------------------------------------
class FlatEncoder(nn.Module):
    """Plain concatenation: the flat history vector goes to the trunk unchanged."""

    def __init__(self, layout: HistoryLayout) -> None:
        super().__init__()
        self.out_dim = layout.width

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x


class GroupedEncoder(nn.Module):
    """One temporal encoder per history group, features concatenated.

    For a group of ``n`` channels with history length ``L > 1`` the ``(B, n, L)`` block is
    encoded by a temporal filter bank shared by the group's channels (a linear map over
    the delay axis, ``L → k``, ReLU) and mixed across the group's channels by a linear
    layer; the current values (delay 0) are passed through untouched so that the trunk
    never loses the present state.  Groups with ``L = 1`` are passed through.
    """

    def __init__(self, layout: HistoryLayout, filters: int = 4, group_features: int = 32):
        super().__init__()
        self.lengths: list[int] = []
        temporal, mixers = [], []
        out_dim = 0
        for i, group in enumerate(layout.groups):
            self.register_buffer(f"index{i}", torch.as_tensor(group.vector_index), False)
            n, length = len(group.channels), group.length
            self.lengths.append(length)
            out_dim += n  # current values
            if length > 1:
                k = min(filters, length)
                temporal.append(nn.Linear(length, k))
                feats = min(group_features, n * k)
                mixers.append(nn.Linear(n * k, feats))
                out_dim += feats
            else:
                temporal.append(nn.Identity())
                mixers.append(nn.Identity())
        self.temporal = nn.ModuleList(temporal)
        self.mixers = nn.ModuleList(mixers)
        self.out_dim = out_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        parts = []
        for i, length in enumerate(self.lengths):
            block = x[..., getattr(self, f"index{i}")]  # (B, n, L)
            parts.append(block[..., 0])
            if length > 1:
                h = F.relu(self.temporal[i](block))  # (B, n, k)
                parts.append(F.relu(self.mixers[i](h.flatten(-2))))
        return torch.cat(parts, dim=-1)


def make_encoder(layout: HistoryLayout, kind: str = "flat") -> nn.Module:
    """The HTS-SAC input network for ``layout`` (``kind`` in :data:`ENCODERS`)."""
    if kind == "flat":
        return FlatEncoder(layout)
    if kind == "grouped":
        return GroupedEncoder(layout)
    raise ValueError(f"unknown encoder {kind!r}; expected one of {ENCODERS}")


# ----- policy and value modules -----------------------------------------------------------
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


class _Scaled(nn.Module):
    """Holds the affine map from [-1, 1] to the environment's action box."""

    def __init__(self, act_low: torch.Tensor, act_high: torch.Tensor) -> None:
        super().__init__()
        low = torch.as_tensor(act_low, dtype=torch.float32)
        high = torch.as_tensor(act_high, dtype=torch.float32)
        self.register_buffer("action_scale", (high - low) / 2.0)
        self.register_buffer("action_bias", (high + low) / 2.0)


class SquashedGaussianActor(_Scaled):
    """SAC's tanh-Gaussian policy: encoder → trunk → (mean, log std)."""

    def __init__(self, layout, act_dim, hidden_sizes, act_low, act_high, encoder="flat"):
        super().__init__(act_low, act_high)
        self.encoder = make_encoder(layout, encoder)
        self.net = mlp(self.encoder.out_dim, hidden_sizes[:-1], hidden_sizes[-1])
        self.net.append(nn.ReLU(inplace=True))
        self.head = nn.Linear(hidden_sizes[-1], 2 * act_dim)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(mean, log std)`` of the Gaussian before the tanh, each ``(B, dim A)``."""
        # .float(): under bf16 autocast the squashing and log-probabilities stay fp32
        mean, log_std = self.head(self.net(self.encoder(obs))).float().chunk(2, dim=-1)
        # smooth squashing of log std into its range keeps gradients alive at the bounds
        half, mid = (LOG_STD_MAX - LOG_STD_MIN) / 2, (LOG_STD_MAX + LOG_STD_MIN) / 2
        return mean, torch.tanh(log_std) * half + mid

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised action (env scale) and its log-probability ``(B,)``."""
        mean, log_std = self(obs)
        noise = torch.randn_like(mean)
        u = mean + log_std.exp() * noise
        # log N(u; mean, σ) − log |da/du| for a = bias + scale·tanh u, with
        # log(1 − tanh² u) in the stable form 2 (log 2 − u − softplus(−2u))
        log_gauss = -0.5 * noise.square() - log_std - _HALF_LOG_2PI
        log_det = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u)) + self.action_scale.log()
        logp = (log_gauss - log_det).sum(-1)
        return self.action_bias + self.action_scale * torch.tanh(u), logp

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        mean, _ = self(obs)
        return self.action_bias + self.action_scale * torch.tanh(mean)


class DeterministicActor(_Scaled):
    """TD3/DDPG policy: encoder → trunk → tanh → action box."""

    def __init__(self, layout, act_dim, hidden_sizes, act_low, act_high, encoder="flat"):
        super().__init__(act_low, act_high)
        self.encoder = make_encoder(layout, encoder)
        self.net = mlp(self.encoder.out_dim, hidden_sizes, act_dim, output_activation=nn.Tanh)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(self.encoder(obs)).float() * self.action_scale + self.action_bias

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        return self(obs)


class EnsembleCritic(nn.Module):
    """``E`` Q-functions computed in one batched pass: ``Q(s, a)`` of shape ``(E, B)``.

    The history encoder (identity for ``"flat"``) is shared by the members: it is the
    feature extractor, the members are the trunks (twin critics for SAC/TD3, ``E = 1`` for
    DDPG).  ``layer_norm``: see :func:`mlp`.
    """

    def __init__(self, layout, act_dim, hidden_sizes, ensemble=2, encoder="flat", layer_norm=False):
        super().__init__()
        self.encoder = make_encoder(layout, encoder)
        self.q = mlp(
            self.encoder.out_dim + act_dim,
            hidden_sizes,
            1,
            ensemble=ensemble,
            layer_norm=layer_norm,
        )

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        x = torch.cat([self.encoder(obs), act], dim=-1)
        return self.q(x).squeeze(-1).float()


class GaussianActorCritic(_Scaled):
    """PPO's policy (state-independent log std) and value function."""

    def __init__(self, layout, act_dim, hidden_sizes, act_low, act_high, encoder="flat"):
        super().__init__(act_low, act_high)
        self.pi_encoder = make_encoder(layout, encoder)
        self.v_encoder = make_encoder(layout, encoder)
        self.pi = mlp(self.pi_encoder.out_dim, hidden_sizes, act_dim, activation=nn.Tanh)
        self.v = mlp(self.v_encoder.out_dim, hidden_sizes, 1, activation=nn.Tanh)
        self.log_std = nn.Parameter(torch.full((act_dim,), -0.5))
        # small last policy layer: actions start near the middle of the box
        with torch.no_grad():
            self.pi[-1].weight.mul_(0.01)
            self.pi[-1].bias.zero_()

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return self.v(self.v_encoder(obs)).squeeze(-1)

    def dist(self, obs: torch.Tensor) -> torch.distributions.Normal:
        mean = self.pi(self.pi_encoder(obs))
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))

    def to_env(self, u: torch.Tensor) -> torch.Tensor:
        """Raw Gaussian sample → clipped action in the environment's box."""
        return u.clamp(-1.0, 1.0) * self.action_scale + self.action_bias

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        return self.to_env(self.pi(self.pi_encoder(obs)))
