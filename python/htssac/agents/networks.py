"""Networks shared by every algorithm: the one MLP builder and the history encoders.

* :func:`mlp` builds every multilayer perceptron; with ``ensemble=E`` it builds ``E``
  independent MLPs evaluated in one batched pass (fused twin critics); the critic options
  (layer norm, DroQ's dropout, CrossQ's :class:`BatchRenorm`) are its arguments.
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

from htssac.checks import in_range, integer, number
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


class BatchRenorm(nn.Module):
    """Batch renormalisation (Ioffe 2017) over the batch axis, CrossQ's critic layer.

    Input ``(B, F)``, or ``(E, B, F)`` for an ensemble of ``E`` members, each with its own
    statistics and affine ``γ, β`` (shape ``(E, 1, F)``).  Train mode normalises with the
    batch, ``x̂ = (x − μ_B) / σ_B · r + d`` with the stop-gradient corrections
    ``r = clip(σ_B / σ, 1/r_max, r_max)`` and ``d = clip((μ_B − μ) / σ, −d_max, d_max)``
    (μ, σ² the running statistics): unclipped, ``x̂ = (x − μ) / σ``, so that a training
    batch and the running statistics eval mode uses give the same output.  Then the
    running statistics move, ``μ ← (1 − m) μ + m μ_B`` (unbiased batch variance for σ²,
    torch's convention), and ``γ x̂ + β`` is returned.

    The warm-up is kept simple, as CrossQ's authors' code does it: for the first ``warmup``
    train-mode calls ``r = 1, d = 0``, plain batch norm while the running statistics are
    still young, then the fixed bounds ``r_max = 3, d_max = 5`` (Ioffe ramps the bounds
    up instead).  The call counter is a buffer, as are the statistics, so a checkpoint
    (``state_dict``) keeps them.  Statistics are computed in fp32 under bf16 autocast.
    """

    def __init__(
        self,
        num_features: int,
        ensemble: int | None = None,
        warmup: int = 100_000,
        momentum: float = 0.01,
        eps: float = 1e-3,
        r_max: float = 3.0,
        d_max: float = 5.0,
    ) -> None:
        super().__init__()
        self.warmup = integer("warmup", warmup, 0)
        self.momentum = in_range("momentum", momentum, 0.0, 1.0, low_open=True)
        self.eps = number("eps", eps, 0.0, strict=True)
        self.r_max, self.d_max = number("r_max", r_max, 1.0), number("d_max", d_max, 0.0)
        shape = (1, num_features) if ensemble is None else (ensemble, 1, num_features)
        self.weight = nn.Parameter(torch.ones(shape))
        self.bias = nn.Parameter(torch.zeros(shape))
        self.register_buffer("running_mean", torch.zeros(shape))
        self.register_buffer("running_var", torch.ones(shape))
        self.register_buffer("steps", torch.zeros((), dtype=torch.long))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x.float()
        if not self.training:
            x_hat = (x - self.running_mean) * torch.rsqrt(self.running_var + self.eps)
            return x_hat * self.weight + self.bias
        mean = x.mean(-2, keepdim=True)
        var = x.var(-2, keepdim=True, correction=0)
        std = (var + self.eps).sqrt()
        with torch.no_grad():
            running_std = (self.running_var + self.eps).sqrt()
            # torch.where, not an if: no device-to-host sync on the step counter
            warm = self.steps >= self.warmup
            r = (std / running_std).clamp(1.0 / self.r_max, self.r_max)
            d = ((mean - self.running_mean) / running_std).clamp(-self.d_max, self.d_max)
            r, d = torch.where(warm, r, 1.0), torch.where(warm, d, 0.0)
            n = x.shape[-2]
            self.running_mean.lerp_(mean, self.momentum)
            self.running_var.lerp_(var * (n / max(n - 1, 1)), self.momentum)
            self.steps += 1
        return ((x - mean) / std * r + d) * self.weight + self.bias

    def extra_repr(self) -> str:
        return f"{tuple(self.weight.shape)}, warmup={self.warmup}, momentum={self.momentum}"


def mlp(
    in_dim: int,
    hidden_sizes: Sequence[int],
    out_dim: int,
    activation: type[nn.Module] = nn.ReLU,
    output_activation: type[nn.Module] | None = None,
    ensemble: int | None = None,
    layer_norm: bool = False,
    dropout: float = 0.0,
    renorm_warmup: int | None = None,
) -> nn.Sequential:
    """The one MLP builder: ``in → hidden_sizes... → out`` with ``activation`` between.

    ``ensemble=E`` gives ``E`` independent MLPs in one module (output ``(E, B, out)``).
    After every hidden linear layer, before the activation, in this order:

    * ``dropout`` > 0: a Dropout of that rate (DroQ);
    * ``layer_norm``: a LayerNorm (DroQ, Walk in the Park).  It has no gain and bias of
      its own, so that ensemble members share nothing; the next linear layer scales.

    ``renorm_warmup=N`` puts a :class:`BatchRenorm` (warm-up of ``N`` calls) on the input,
    which must then be ``(B, in)``, and after every hidden activation: CrossQ's critic,
    with its authors' placement (linear, activation, batch renormalisation).

    With the defaults the layers are ``Linear, activation, …, Linear``.
    """
    sizes = [int(in_dim), *(int(h) for h in hidden_sizes), int(out_dim)]
    layers: list[nn.Module] = []
    if renorm_warmup is not None:  # CrossQ normalises the (shared) input as well
        layers.append(BatchRenorm(sizes[0], warmup=renorm_warmup))
    for i in range(len(sizes) - 1):
        if ensemble is None:
            layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        else:
            layers.append(BatchedLinear(ensemble, sizes[i], sizes[i + 1]))
        if i == len(sizes) - 2:
            if output_activation is not None:
                layers.append(output_activation())
            continue
        if dropout:
            layers.append(nn.Dropout(dropout))
        if layer_norm:
            layers.append(nn.LayerNorm(sizes[i + 1], elementwise_affine=False))
        # in-place ReLU saves one activation-sized allocation per layer
        layers.append(activation(inplace=True) if activation is nn.ReLU else activation())
        if renorm_warmup is not None:
            layers.append(BatchRenorm(sizes[i + 1], ensemble, warmup=renorm_warmup))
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
    DDPG).  ``layer_norm``, ``dropout``, ``renorm_warmup``: see :func:`mlp`.
    ``privileged_dim`` > 0: a privileged critic, whose trunks read the encoded history,
    then the state's privileged vector (``privileged``, ``(B, privileged_dim)``), then the
    action; with 0 (the default) the trunks read the history and the action alone.
    """

    def __init__(
        self,
        layout,
        act_dim,
        hidden_sizes,
        ensemble=2,
        encoder="flat",
        layer_norm=False,
        dropout=0.0,
        renorm_warmup=None,
        privileged_dim=0,
    ):
        super().__init__()
        self.encoder = make_encoder(layout, encoder)
        self.privileged_dim = integer("privileged_dim", privileged_dim, 0)
        self.q = mlp(
            self.encoder.out_dim + self.privileged_dim + act_dim,
            hidden_sizes,
            1,
            ensemble=ensemble,
            layer_norm=layer_norm,
            dropout=dropout,
            renorm_warmup=renorm_warmup,
        )

    def forward(
        self, obs: torch.Tensor, act: torch.Tensor, privileged: torch.Tensor | None = None
    ) -> torch.Tensor:
        if (privileged is None) != (self.privileged_dim == 0):
            raise ValueError(
                f"this critic reads a privileged vector of width {self.privileged_dim} "
                f"(0: none), got {None if privileged is None else tuple(privileged.shape)}"
            )
        if privileged is None:
            x = torch.cat([self.encoder(obs), act], dim=-1)
        else:
            x = torch.cat([self.encoder(obs), privileged, act], dim=-1)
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
