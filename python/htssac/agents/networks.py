"""Networks shared by every algorithm: the one MLP builder and the history encoders.

* :func:`mlp` builds every multilayer perceptron; with ``ensemble=E`` it builds ``E``
  independent MLPs evaluated in one batched pass (fused twin critics).
* :func:`make_encoder` builds the heterogeneous time-series input network of HTS-SAC:
  ``"flat"`` concatenates the history vector as it is; ``"grouped"`` runs one temporal
  encoder per :class:`~htssac.layout.LayoutGroup` (channels that share a history length)
  and concatenates the features, which are then fused into the actor and critic trunks.
"""

from __future__ import annotations

import contextlib
import functools
import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F
from torch.nn.modules import module as _nn_module

from htssac.layout import HistoryLayout

ENCODERS = ("flat", "grouped")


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
        p = self._parameters  # not self.weight: Module.__getattr__ costs ~0.5 µs a lookup
        return torch.baddbmm(p["bias"], x, p["weight"])

    def extra_repr(self) -> str:
        return f"ensemble={self.ensemble}, in={self.in_features}, out={self.out_features}"


def mlp(
    in_dim: int,
    hidden_sizes: Sequence[int],
    out_dim: int,
    activation: type[nn.Module] = nn.ReLU,
    output_activation: type[nn.Module] | None = None,
    ensemble: int | None = None,
) -> nn.Sequential:
    """The one MLP builder: ``in → hidden_sizes... → out`` with ``activation`` between.

    ``ensemble=E`` gives ``E`` independent MLPs in one module (output ``(E, B, out)``).
    """
    sizes = [int(in_dim), *(int(h) for h in hidden_sizes), int(out_dim)]
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        if ensemble is None:
            layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        else:
            layers.append(BatchedLinear(ensemble, sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            # in-place ReLU saves one activation-sized allocation per layer
            layers.append(activation(inplace=True) if activation is nn.ReLU else activation())
        elif output_activation is not None:
            layers.append(output_activation())
    return nn.Sequential(*layers)


def _hooked(m: nn.Module) -> bool:
    g = _nn_module
    return bool(
        m._forward_hooks or m._forward_pre_hooks or m._backward_hooks or m._backward_pre_hooks
        or g._global_forward_hooks or g._global_forward_pre_hooks
        or g._global_backward_hooks or g._global_backward_pre_hooks
    )  # fmt: skip


def run(m: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """``m(x)``, with the same ops but without nn.Module's call machinery for the plain
    layers built here (Sequential, Linear, BatchedLinear, ReLU, Tanh, FlatEncoder).

    Each ``Module.__call__`` costs ~2.4 µs before the op itself (three Python frames, the
    hook checks, the attribute lookups of ``forward``); the actor and critic passes of one
    SAC update make ~30 of them.  A module with hooks (or any global module hook) is
    called as usual, and so is any other module type.
    """
    if _hooked(m):
        return m(x)
    t = type(m)
    if t is nn.Sequential:
        for layer in m._modules.values():
            x = run(layer, x)
        return x
    if t is nn.Linear:
        p = m._parameters
        return F.linear(x, p["weight"], p["bias"])
    if t is nn.ReLU:
        return torch.relu_(x) if m.inplace else torch.relu(x)
    if t is BatchedLinear or t is nn.Tanh:
        return m.forward(x)
    if t is FlatEncoder:
        return x
    return m(x)


def plain_relu_params(layers: Sequence[nn.Module], linear: type) -> list[torch.Tensor] | None:
    """``[W0, b0, W1, b1, ...]`` of a plain ``linear, ReLU, ..., ReLU, linear`` stack (the
    layers :func:`mlp` builds), or ``None`` for any other stack, a missing bias or a hooked
    layer: the hand-written passes below then do not apply."""
    n = len(layers)
    if n % 2 == 0 or [type(m) for m in layers] != [linear, nn.ReLU] * (n // 2) + [linear]:
        return None
    if any(_hooked(m) for m in layers):
        return None
    params = []
    for m in layers[::2]:
        w, b = m._parameters["weight"], m._parameters["bias"]
        if w is None or b is None:
            return None
        params += [w, b]
    return params


def relu_mlp_forward(
    x: torch.Tensor, params: Sequence[torch.Tensor]
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """The forward pass of a plain ReLU stack from its :func:`plain_relu_params`, with the
    post-ReLU activations that :func:`relu_mlp_backward` needs.

    2-D weights are :class:`torch.nn.Linear`'s ``(out, in)``, 3-D ones
    :class:`BatchedLinear`'s ``(E, in, out)`` (a 2-D ``x`` is then shared by the members).
    The same ops as the modules' own forward, so the same values bit for bit.
    """
    acts: list[torch.Tensor] = []
    h, last = x, len(params) - 2
    for i in range(0, len(params), 2):
        w, b = params[i], params[i + 1]
        if w.dim() == 3:
            if h.dim() == 2:
                h = h.expand(w.shape[0], *h.shape)
            h = torch.baddbmm(b, h, w)
        else:
            h = torch.addmm(b, h, w.t())
        if i < last:
            h = h.relu_()
            acts.append(h)
    return h, acts


_relu_backward = torch.ops.aten.threshold_backward


def relu_mlp_backward(
    x: torch.Tensor,
    acts: Sequence[torch.Tensor],
    params: Sequence[torch.Tensor],
    grad_out: torch.Tensor,
) -> list[torch.Tensor]:
    """The parameter gradients ``[dW0, db0, ...]`` of a plain ReLU stack for the output
    gradient ``grad_out``, from the input and activations of :func:`relu_mlp_forward`.

    The products autograd would run (no input gradient for the first layer), without its
    graph: recording the forward and running the engine cost ~0.8 ms per SAC update here
    (:meth:`htssac.agents.SAC._update_by_hand`).
    """
    grads: list[torch.Tensor] = list(params)  # placeholders, each replaced below
    inputs, d = [x, *acts], grad_out
    for j in range(len(params) // 2 - 1, -1, -1):
        w, h = params[2 * j], inputs[j]
        if w.dim() == 3:
            if h.dim() == 2:
                h = h.expand(w.shape[0], *h.shape)
            grads[2 * j] = torch.bmm(h.transpose(1, 2), d)
            grads[2 * j + 1] = d.sum(1, keepdim=True)
            if j:
                d = _relu_backward(torch.bmm(d, w.transpose(1, 2)), h, 0)
        else:
            grads[2 * j] = d.t().mm(h)
            grads[2 * j + 1] = d.sum(0)
            if j:
                d = _relu_backward(d.mm(w), h, 0)
    return grads


@functools.cache
def scalar(value: float) -> torch.Tensor:
    """``value`` as a 0-d float32 CPU tensor, for elementwise ops with float32 tensors on
    any device.  The same results as the Python number, which torch converts to a tensor
    on every call (~1.3 µs per op measured, forward and backward)."""
    return torch.tensor(value, dtype=torch.float32)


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
_LOG_STD_MID, _LOG_STD_HALF = (LOG_STD_MAX + LOG_STD_MIN) / 2, (LOG_STD_MAX - LOG_STD_MIN) / 2
# per action dimension: the Gaussian's −½ log 2π and the 2 log 2 of log(1 − tanh² u)
_LOGP_CONST = -0.5 * math.log(2 * math.pi) - 2.0 * math.log(2.0)
_LOG_STD_MID_T, _LOG_STD_HALF_T = scalar(_LOG_STD_MID), scalar(_LOG_STD_HALF)
_TWO, _MINUS_TWO = scalar(2.0), scalar(-2.0)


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
        mods = self._modules
        return self.split_head(run(mods["head"], run(mods["net"], run(mods["encoder"], obs))))

    @staticmethod
    def split_head(h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The head's output ``(B, 2·dim A)`` as ``(mean, log std)``."""
        # .float(): under bf16 autocast the squashing and log-probabilities stay fp32
        mean, log_std = h.float().chunk(2, dim=-1)
        # smooth squashing of log std into its range keeps gradients alive at the bounds
        return mean, torch.tanh(log_std).mul(_LOG_STD_HALF_T).add(_LOG_STD_MID_T)

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised action (env scale) and its log-probability ``(B,)``."""
        mean, log_std = self(obs)
        return self.squash(mean, log_std, torch.randn_like(mean))[:2]

    def squash(
        self, mean: torch.Tensor, log_std: torch.Tensor, noise: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(action, log π(action), tanh u)`` for the Gaussian sample ``u = mean + σ·noise``."""
        u = torch.addcmul(mean, log_std.exp(), noise)
        # log N(u) − log|d tanh(u)/du| − log scale, with log(1 − tanh² u) in the stable
        # form 2 (log 2 − u − softplus(−2u)), i.e. per dimension
        # 2 (u + softplus(−2u) − ¼ ε² − ½ log σ) plus constants, which are folded into one
        t = torch.addcmul(u + F.softplus(u.mul(_MINUS_TWO)), noise, noise, value=-0.25)
        logp = torch.sub(t, log_std, alpha=0.5).sum(-1).mul(_TWO).sub_(self._logp_offset())
        b, tanh_u = self._buffers, torch.tanh(u)
        return torch.addcmul(b["action_bias"], tanh_u, b["action_scale"]), logp, tanh_u

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        mean, _ = self(obs)
        return torch.addcmul(self.action_bias, torch.tanh(mean), self.action_scale)

    def plain_params(self) -> list[torch.Tensor] | None:
        """Trunk and head as one plain ReLU stack (:func:`plain_relu_params`), or ``None``
        (an encoder with parameters, another layer type, hooks)."""
        mods = self._modules
        if type(mods["encoder"]) is not FlatEncoder or any(
            _hooked(m) for m in (self, mods["encoder"], mods["net"])
        ):
            return None
        return plain_relu_params([*mods["net"]._modules.values(), mods["head"]], nn.Linear)

    def _logp_offset(self) -> torch.Tensor:
        """``Σ log scale − dim(A)·const`` (a 0-d float32 tensor), recomputed when the scale
        changes."""
        s = self._buffers["action_scale"]
        key = (s.data_ptr(), s._version)
        cache = self.__dict__.get("_logp_cache")
        if cache is None or cache[0] != key:
            value = float(s.log().sum()) - s.numel() * _LOGP_CONST
            cache = self.__dict__["_logp_cache"] = (key, scalar(value))
        return cache[1]

    def act_numpy(self, obs: np.ndarray, deterministic: bool) -> np.ndarray | None:
        """One action for one observation vector, computed in numpy; ``None`` if unsupported.

        Per environment step a torch forward at batch 1 is ~20 dispatched ops (75-95 µs
        measured); the same products on numpy views of the weights take ~25 µs.  The views
        share memory with the parameters, which the optimiser updates in place, so they
        are always current; they are rebuilt when a parameter is re-allocated.  Only for a
        flat encoder on CPU in fp32.  The noise comes from torch's generator, so the random
        stream is the one the torch path would use.
        """
        params = self._np_params()
        if params is None:
            return None
        layers, (w_head, b_head), scale, bias = params
        h = np.asarray(obs, dtype=np.float32)
        for w, b in layers:
            h = w @ h
            h += b
            np.maximum(h, 0.0, out=h)
        out = w_head @ h + b_head
        mean = out[: len(scale)]
        if not deterministic:
            std = np.exp(_LOG_STD_MID + _LOG_STD_HALF * np.tanh(out[len(scale) :]))
            mean = mean + std * torch.randn(len(scale)).numpy()
        return np.tanh(mean) * scale + bias

    def _np_params(self):
        # validity key: the modules themselves and the memory of their tensors, read
        # straight from the module dicts (a cache hit costs ~3 µs; walking the modules
        # through Module.__getattr__ took ~9 µs, ~40 right after an update)
        mods, bufs = self._modules, self._buffers
        layers = (*mods["net"]._modules.values(), mods["head"])
        tensors = [t for m in layers for t in m._parameters.values() if t is not None]
        tensors += [bufs["action_scale"], bufs["action_bias"]]
        key = (mods["encoder"], *layers, *[t.data_ptr() for t in tensors])
        cache = self.__dict__.get("_np_cache")
        if cache is not None and cache[0] == key:
            return cache[1]
        params = None
        if (
            plain_relu_params(layers, nn.Linear) is not None
            and isinstance(mods["encoder"], FlatEncoder)
            and all(t.device.type == "cpu" and t.dtype == torch.float32 for t in tensors)
        ):
            arrays = [t.detach().numpy() for t in tensors]
            pairs = list(zip(arrays[:-2:2], arrays[1:-2:2], strict=True))
            params = (pairs[:-1], pairs[-1], arrays[-2], arrays[-1])
        self.__dict__["_np_cache"] = (key, params)
        return params


class DeterministicActor(_Scaled):
    """TD3/DDPG policy: encoder → trunk → tanh → action box."""

    def __init__(self, layout, act_dim, hidden_sizes, act_low, act_high, encoder="flat"):
        super().__init__(act_low, act_high)
        self.encoder = make_encoder(layout, encoder)
        self.net = mlp(self.encoder.out_dim, hidden_sizes, act_dim, output_activation=nn.Tanh)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        mods, b = self._modules, self._buffers
        h = run(mods["net"], run(mods["encoder"], obs)).float()
        return h * b["action_scale"] + b["action_bias"]

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        return self(obs)


class EnsembleCritic(nn.Module):
    """``E`` Q-functions computed in one batched pass: ``Q(s, a)`` of shape ``(E, B)``.

    The history encoder (identity for ``"flat"``) is shared by the members: it is the
    feature extractor, the members are the trunks (twin critics for SAC/TD3, ``E = 1`` for
    DDPG).
    """

    def __init__(self, layout, act_dim, hidden_sizes, ensemble=2, encoder="flat"):
        super().__init__()
        self.encoder = make_encoder(layout, encoder)
        self.q = mlp(self.encoder.out_dim + act_dim, hidden_sizes, 1, ensemble=ensemble)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        mods = self._modules
        x = torch.cat([run(mods["encoder"], obs), act], dim=-1)
        return run(mods["q"], x).squeeze(-1).float()

    def plain_params(self) -> list[torch.Tensor] | None:
        """The members' trunk as one plain ensemble ReLU stack on ``[obs, act]``
        (:func:`plain_relu_params`), or ``None``."""
        mods = self._modules
        if type(mods["encoder"]) is not FlatEncoder or any(
            _hooked(m) for m in (self, mods["encoder"], mods["q"])
        ):
            return None
        return plain_relu_params(list(mods["q"]._modules.values()), BatchedLinear)

    def min_q(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """``min_e Q_e(s, a)`` of shape ``(B,)``, the same values as ``self(obs, act).min(0)``.

        When the trunk is frozen (no parameter requires a gradient, as in SAC's actor
        loss) and a plain BatchedLinear/ReLU stack, the backward runs each row through its
        minimising member only: the gradient of a min is zero for the other member, so
        autograd's full backward spends half of its products on zeros.  That is one
        256×256×256 product and half of two ReLU masks fewer per SAC update, which
        measured 3% faster (Pendulum, interleaved A/B on the same state).
        """
        feat = run(self._modules["encoder"], obs)
        params = plain_relu_params(list(self._modules["q"]._modules.values()), BatchedLinear)
        if params is None or any(p.requires_grad for p in params) or feat.requires_grad:
            return self(obs, act).min(0).values
        return _FrozenMinQ.apply(feat, act, *params)


def min_member_input_grad(
    grad: torch.Tensor,
    member: torch.Tensor,
    acts: Sequence[torch.Tensor],
    params: Sequence[torch.Tensor],
    skip: int,
) -> torch.Tensor:
    """The gradient, for the input columns from ``skip`` on, of ``min_e Q_e`` of an
    ensemble ReLU stack (:func:`relu_mlp_forward`), for the output gradient ``grad (B,)``.

    Each row goes through its minimising member ``member`` only: the gradient of a min is
    zero for the other members, so running them all would spend half of the products on
    zeros.  Rows are grouped by member (ascending within a member, as ``nonzero`` gives).
    """
    # per layer, the members' transposed weights and saved activations, as views
    wts = [w.transpose(1, 2).unbind(0) for w in params[::2]]  # (out, in) each
    hs = [h.unbind(0) for h in acts]
    order = member.argsort(stable=True)
    counts = member.bincount(minlength=len(wts[0])).tolist()
    out = grad.new_zeros(grad.shape[0], params[0].shape[1] - skip)
    for e, rows in enumerate(order.split_with_sizes(counts)):
        if counts[e] == 0:
            continue
        d = grad.index_select(0, rows).unsqueeze(1)  # (n_e, 1)
        for j in range(len(wts) - 1, -1, -1):
            w = wts[j][e]
            if j == 0:
                w = w[:, skip:]
            d = d * w if d.shape[1] == 1 else d.mm(w)
            if j > 0:
                d = _relu_backward(d, hs[j - 1][e].index_select(0, rows), 0)
        out.index_copy_(0, rows, d if d.dtype == out.dtype else d.to(out.dtype))
    return out


class _FrozenMinQ(torch.autograd.Function):
    """``min_e`` of a frozen ensemble BatchedLinear/ReLU trunk on ``[feat, act]``, with the
    gradient for ``act`` only (:func:`min_member_input_grad`)."""

    @staticmethod
    def forward(ctx, feat, act, *params):  # type: ignore[override]
        h, acts = relu_mlp_forward(torch.cat([feat, act], dim=-1), params)
        q, member = h.squeeze(-1).float().min(0)
        ctx.save_for_backward(member, *acts, *params)
        ctx.n_acts, ctx.feat_dim = len(acts), feat.shape[-1]
        dev = feat.device.type
        ctx.amp = (torch.is_autocast_enabled(dev), torch.get_autocast_dtype(dev), dev)
        return q

    @staticmethod
    def backward(ctx, g):  # type: ignore[override]
        member, *rest = ctx.saved_tensors
        acts, params = rest[: ctx.n_acts], rest[ctx.n_acts :]
        enabled, dtype, dev = ctx.amp
        amp = torch.autocast(dev, dtype=dtype) if enabled else contextlib.nullcontext()
        with amp:
            ga = min_member_input_grad(g, member, acts, params, ctx.feat_dim)
        return (None, ga, *([None] * len(params)))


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
