"""Unit tests of htssac.agents: replay buffer, networks, SAC/TD3/DDPG/PPO updates."""

from __future__ import annotations

import copy
import csv

import numpy as np
import pytest
import torch
from tiny_configs import pendulum_config

from htssac.agents import DDPG, PPO, SAC, TD3, ReplayBuffer, make_encoder, mlp
from htssac.agents.networks import BatchedLinear, BatchRenorm, EnsembleCritic
from htssac.layout import HistoryLayout
from htssac.training import train

NAMES = ("a", "b", "c", "d")


def _episodes(rng, lengths, dim=4):
    """Synthetic episodes: list of (obs sequence of len T+1, actions)."""
    return [(rng.normal(size=(n + 1, dim)).astype(np.float32), n) for n in lengths]


def _fill(buf, episodes, truncate_last=True):
    """Add episodes to ``buf`` keeping the manual online history for each transition."""
    rows = []  # (hist_at_t, hist_at_t+1) manual histories
    L = 12
    g = 0
    for e, (obs, n) in enumerate(episodes):
        hist = np.repeat(obs[:1], L, axis=0)  # padding with the first observation
        for t in range(n):
            next_hist = np.concatenate([obs[t + 1 : t + 2], hist[:-1]], axis=0)
            term = t == n - 1 and not truncate_last
            trunc = t == n - 1 and truncate_last
            buf.add(obs[t], np.array([t], np.float32), float(g), obs[t + 1], term, trunc, e, t, g)
            rows.append((hist.copy(), next_hist.copy()))
            hist = next_hist
            g += 1
    return rows


@pytest.mark.parametrize("lengths", [(1, 0, 3, 2), (5, 5, 5, 5), (10, 1, 0, 4)])
@pytest.mark.parametrize("capacity", [1000, 37])
def test_buffer_histories_match_online_history(lengths, capacity):
    rng = np.random.default_rng(0)
    layout = HistoryLayout(NAMES, lengths)
    buf = ReplayBuffer(len(NAMES), 1, capacity, NAMES)
    rows = _fill(buf, _episodes(rng, [7, 1, 15, 30]))
    order = buf.time_order()
    first = len(rows) - buf.size  # transitions that the ring has overwritten
    # rows whose episode start is still stored must match exactly
    keep = [i for i, r in enumerate(order) if buf.step[r] <= i]
    assert len(keep) > buf.size // 2
    state, nxt = buf.histories(torch.as_tensor(order[keep]), layout)
    for j, i in enumerate(keep):
        h, hn = rows[first + i]
        np.testing.assert_array_equal(state[j].numpy(), layout.build(h))
        np.testing.assert_array_equal(nxt[j].numpy(), layout.build(hn))


def test_buffer_sample_shapes_and_identity_fast_path():
    rng = np.random.default_rng(1)
    buf = ReplayBuffer(4, 1, 100, NAMES)
    _fill(buf, _episodes(rng, [20, 20]))
    b1 = buf.sample(64, HistoryLayout.uniform(NAMES, 1))
    assert b1.obs.shape == (64, 4) and b1.next_obs.shape == (64, 4)
    b10 = buf.sample(64, HistoryLayout.uniform(NAMES, 10))
    assert b10.obs.shape == (64, 40) and b10.act.shape == (64, 1)
    assert b10.rew.shape == (64,) and b10.terminated.dtype == torch.float32
    with pytest.raises(ValueError, match="does not fit"):
        buf.sample(8, HistoryLayout.uniform(("x", "y", "z", "w"), 1))


@pytest.mark.parametrize("lengths", [(1, 1, 1, 1), (3, 1, 2, 4)])
def test_buffer_sample_batches_are_aligned_batches_in_bounded_chunks(monkeypatch, lengths):
    import htssac.agents.buffer as buffer_module

    monkeypatch.setattr(buffer_module, "_ROWS_PER_GATHER", 50)  # 3 batches of 16 a chunk
    rng = np.random.default_rng(2)
    layout = HistoryLayout(NAMES, lengths)
    buf = ReplayBuffer(4, 1, 100, NAMES)
    _fill(buf, _episodes(rng, [20, 20]))
    batches = list(buf.sample_batches(7, 16, layout))
    assert len(batches) == 7
    for b in batches:
        assert b.obs.shape == (16, layout.width) and b.act.shape == (16, 1)
        # the reward of a transition is its global index, here also its row: every
        # field of a batch comes from the same rows
        rows = b.rew.long()
        state, nxt = buf.histories(rows, layout)
        torch.testing.assert_close(b.obs, state, rtol=0, atol=0)
        torch.testing.assert_close(b.next_obs, nxt, rtol=0, atol=0)
        torch.testing.assert_close(b.act[:, 0], torch.as_tensor(buf.act[rows.numpy(), 0]))
    drawn = torch.cat([b.rew for b in batches])
    assert buf.size == 40 and drawn.unique().numel() > 30  # fresh draws per batch
    assert list(buf.sample_batches(0, 16, layout)) == []
    with pytest.raises(ValueError, match="batch_size"):
        list(buf.sample_batches(3, 0, layout))


def test_buffer_save_is_design_npz_in_time_order(tmp_path):
    rng = np.random.default_rng(2)
    buf = ReplayBuffer(4, 1, 25, NAMES)
    _fill(buf, _episodes(rng, [10, 12, 9]))  # 31 transitions in a ring of 25: wrapped
    path = tmp_path / "replay.npz"
    buf.save(path)
    with np.load(path, allow_pickle=False) as d:
        for key in ("obs", "act", "rew", "next_obs", "terminated", "truncated", "episode"):
            assert key in d
        assert d["obs"].shape == (25, 4) and d["channel_names"].dtype.kind == "U"
        assert tuple(d["channel_names"]) == NAMES
        assert d["terminated"].dtype == bool and d["truncated"].dtype == bool
        np.testing.assert_array_equal(d["index"], np.arange(6, 31))  # time order
        np.testing.assert_array_equal(d["rew"], np.arange(6, 31, dtype=np.float32))
        # consecutive rows of an episode chain obs -> next_obs
        same = d["episode"][1:] == d["episode"][:-1]
        np.testing.assert_array_equal(d["obs"][1:][same], d["next_obs"][:-1][same])
    loaded = ReplayBuffer.load(path, capacity=25)
    np.testing.assert_array_equal(loaded.arrays()["obs"], buf.arrays()["obs"])
    np.testing.assert_array_equal(loaded.arrays()["step"], buf.arrays()["step"])
    layout = HistoryLayout(NAMES, (3, 1, 0, 2))
    rows = torch.arange(25)
    a = buf.histories(torch.as_tensor(buf.time_order()), layout)
    b = loaded.histories(rows, layout)
    torch.testing.assert_close(a[0], b[0])
    torch.testing.assert_close(a[1], b[1])


def test_mlp_builder_and_batched_linear_match_separate_layers():
    net = mlp(5, (8, 8), 3)
    assert net(torch.zeros(2, 5)).shape == (2, 3)
    bl = BatchedLinear(2, 5, 3)
    x = torch.randn(7, 5)
    out = bl(x)
    for e in range(2):
        torch.testing.assert_close(out[e], x @ bl.weight[e] + bl.bias[e, 0])
    torch.testing.assert_close(
        bl(torch.stack([x, 2 * x])), torch.stack([out[0], (2 * x) @ bl.weight[1] + bl.bias[1, 0]])
    )


@pytest.mark.parametrize("kind", ["flat", "grouped"])
def test_encoders(kind):
    layout = HistoryLayout(NAMES, (4, 1, 0, 4))
    enc = make_encoder(layout, kind)
    y = enc(torch.randn(6, layout.width))
    assert y.shape == (6, enc.out_dim)
    critic = EnsembleCritic(layout, 2, (16, 16), 2, kind)
    assert critic(torch.randn(6, layout.width), torch.randn(6, 2)).shape == (2, 6)
    with pytest.raises(ValueError, match="unknown encoder"):
        make_encoder(layout, "lstm")


def test_grouped_encoder_of_a_one_step_layout_is_the_flat_one():
    # The recipe sets encoder = "grouped" for every method: SAC, TD3 and DDPG see one step
    # of every channel, and their networks must not change with it.
    layout = HistoryLayout.uniform(NAMES, 1)
    x = torch.randn(6, layout.width)
    flat, grouped = make_encoder(layout, "flat"), make_encoder(layout, "grouped")
    assert grouped.out_dim == flat.out_dim and not list(grouped.parameters())
    torch.testing.assert_close(grouped(x), flat(x), rtol=0, atol=0)


def _batch(layout, n=300, seed=3):
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(4, 2, 1000, NAMES)
    for i in range(n):
        buf.add(rng.normal(size=4), rng.uniform(-1, 1, 2), rng.normal(), rng.normal(size=4),
                i % 50 == 49, False, i // 50, i % 50)  # fmt: skip
    return buf.sample(64, layout)


@pytest.mark.parametrize("encoder", ["flat", "grouped"])
@pytest.mark.parametrize("cls", [SAC, TD3, DDPG])
def test_off_policy_update_changes_parameters_and_state_roundtrip(cls, encoder):
    torch.manual_seed(0)
    layout = HistoryLayout(NAMES, (3, 1, 2, 1))
    low, high = -np.ones(2, np.float32), np.ones(2, np.float32)
    agent = cls(layout, 2, low, high, hidden_sizes=(32, 32), encoder=encoder)
    before = [p.clone() for p in agent.actor.parameters()]
    b = _batch(layout)
    for _ in range(3):
        out = agent.update(b)
    assert torch.isfinite(out["q_loss"])
    assert any(not torch.equal(p, q) for p, q in zip(before, agent.actor.parameters(), strict=True))
    a = agent.act(np.zeros(layout.width, np.float32))
    assert a.shape == (2,) and np.all(np.abs(a) <= 1)
    state = agent.state_dict()
    clone = cls(layout, 2, low, high, hidden_sizes=(32, 32), encoder=encoder)
    clone.load_state_dict(state)
    x = np.ones(layout.width, np.float32)
    np.testing.assert_allclose(agent.act(x, True), clone.act(x, True))


@pytest.mark.parametrize("cls", [SAC, TD3, DDPG])
def test_policy_average_is_an_average_of_the_actor_and_is_the_deployed_policy(cls):
    torch.manual_seed(1)
    layout = HistoryLayout(NAMES, (3, 1, 2, 1))
    low, high = -np.ones(2, np.float32), np.ones(2, np.float32)
    agent = cls(layout, 2, low, high, hidden_sizes=(16, 16), policy_average=0.9)
    b = _batch(layout)
    for _ in range(3):
        before = [p.clone() for p in agent.actor_average.parameters()]
        agent.update(b)
        for old, new, weight in zip(
            before, agent.actor_average.parameters(), agent.actor.parameters(), strict=True
        ):
            torch.testing.assert_close(new, 0.9 * old + 0.1 * weight)
    x = np.linspace(-1, 1, layout.width, dtype=np.float32)
    obs = torch.as_tensor(x).unsqueeze(0)
    with torch.no_grad():
        average = agent.actor_average.deterministic(obs)[0].numpy()
        online = agent.actor.deterministic(obs)[0].numpy()
    np.testing.assert_allclose(agent.act(x, deterministic=True), average, rtol=1e-6)
    assert not np.allclose(average, online)
    full = cls(layout, 2, low, high, hidden_sizes=(16, 16), policy_average=0.9)
    full.load_state_dict(agent.state_dict())  # training continues with both
    np.testing.assert_allclose(full.act(x, True), average, rtol=1e-6)
    torch.testing.assert_close(list(full.actor.parameters()), list(agent.actor.parameters()))
    policy = cls(layout, 2, low, high, hidden_sizes=(16, 16))  # a plain agent loads the policy
    policy.load_state_dict(agent.state_dict(), policy_only=True)
    np.testing.assert_allclose(policy.act(x, True), average, rtol=1e-6)
    with pytest.raises(ValueError, match=r"has no \['actor_average'\]"):
        full.load_state_dict(policy.state_dict())  # a plain agent's state, no average
    with pytest.raises(ValueError, match="policy_average"):
        cls(layout, 2, low, high, hidden_sizes=(16, 16), policy_average=1.0)


@pytest.mark.parametrize("cls", [SAC, TD3])
def test_bf16_precision_updates_in_fp32_state(cls):
    layout = HistoryLayout(NAMES, (3, 1, 2, 1))
    agent = cls(layout, 2, -np.ones(2), np.ones(2), hidden_sizes=(32, 32), precision="bf16")
    out = agent.update(_batch(layout))
    assert out["q_loss"].dtype == torch.float32 and torch.isfinite(out["q_loss"])
    assert all(p.dtype == torch.float32 for p in agent.actor.parameters())
    with pytest.raises(ValueError, match="unknown precision"):
        cls(layout, 2, -np.ones(2), np.ones(2), precision="fp8")


def test_sac_log_prob_is_the_tanh_gaussian_density():
    """The folded log-probability equals the change-of-variables formula term by term."""
    layout = HistoryLayout.uniform(NAMES, 1)
    agent = SAC(layout, 2, np.array([-2.0, 0.0]), np.array([2.0, 0.5]), hidden_sizes=(16,))
    obs = 3 * torch.randn(200, layout.width)
    torch.manual_seed(4)
    a, logp = agent.actor.sample(obs)
    torch.manual_seed(4)
    mean, log_std = agent.actor(obs)
    u = mean + log_std.exp() * torch.randn_like(mean)
    scale, bias = agent.actor.action_scale, agent.actor.action_bias
    ref = torch.distributions.Normal(mean, log_std.exp()).log_prob(u)
    ref = (ref - torch.log(scale * (1 - torch.tanh(u) ** 2) + 1e-12)).sum(-1)
    ok = torch.tanh(u).abs().max(-1).values < 0.999  # the reference loses digits near ±1
    torch.testing.assert_close(a, torch.tanh(u) * scale + bias)
    torch.testing.assert_close(logp[ok], ref[ok], rtol=1e-4, atol=1e-4)


def test_update_leaves_denormals_enabled():
    """FTZ/DAZ is on inside the update only: afterwards denormals compute as before."""
    layout = HistoryLayout.uniform(NAMES, 1)
    agent = SAC(layout, 2, -np.ones(2), np.ones(2), hidden_sizes=(16,))
    tiny = torch.tensor([1e-39])  # a float32 denormal
    before = float(tiny * 2.0)
    agent.update(_batch(layout))
    assert float(tiny * 2.0) == before


def _recording_steps(agent):
    """Make ``agent._step`` record a copy of every gradient it is about to apply."""
    seen: list[torch.Tensor] = []
    step = agent._step

    def recording(opt):
        seen.extend(p.grad.clone() for g in opt.param_groups for p in g["params"])
        step(opt)

    agent._step = recording
    return seen


def _textbook_sample(actor, obs):
    """A tanh-Gaussian sample and its log-density by the change-of-variables formula."""
    mean, log_std = actor(obs)
    u = mean + log_std.exp() * torch.randn_like(mean)
    scale, bias = actor.action_scale, actor.action_bias
    logp = torch.distributions.Normal(mean, log_std.exp()).log_prob(u)
    logp = (logp - torch.log(scale * (1 - torch.tanh(u) ** 2) + 1e-12)).sum(-1)
    return torch.tanh(u) * scale + bias, logp


@pytest.mark.parametrize("auto_entropy", [True, False])
@pytest.mark.parametrize(("lengths", "hidden"), [((1, 1, 1, 1), (32, 32)), ((3, 1, 2, 1), (16,))])
def test_sac_update_applies_the_textbook_losses(lengths, hidden, auto_entropy):
    """The critic gradient and the actor loss of one update equal an independent
    computation of SAC's equations (same random draws, torch.distributions density)."""
    layout = HistoryLayout(NAMES, lengths)
    torch.manual_seed(0)
    low, high = np.array([-2.0, 0.0]), np.array([2.0, 0.5])  # scale and offset both matter
    agent = SAC(layout, 2, low, high, hidden_sizes=hidden, alpha=0.3, auto_entropy=auto_entropy)
    ref = copy.deepcopy(agent)
    seen = _recording_steps(agent)
    b = _batch(layout, n=64)
    torch.manual_seed(10)
    out = agent.update(b)

    torch.manual_seed(10)
    alpha = ref.log_alpha.detach().exp()
    with torch.no_grad():
        a2, logp2 = _textbook_sample(ref.actor, b.next_obs)
        q_next = ref.critic_target(b.next_obs, a2).min(0).values - alpha * logp2
        y = b.rew + ref.gamma * (1 - b.terminated) * q_next
    q = ref.critic(b.obs, b.act)
    q_loss = ((q[0] - y) ** 2).mean() + ((q[1] - y) ** 2).mean()
    critic_grads = torch.autograd.grad(q_loss, list(ref.critic.parameters()))
    torch.testing.assert_close(out["q_loss"], q_loss.detach(), rtol=1e-4, atol=1e-5)
    for g, g_ref in zip(seen[: len(critic_grads)], critic_grads, strict=True):
        torch.testing.assert_close(g, g_ref, rtol=1e-4, atol=1e-6)

    ref.critic.load_state_dict(agent.critic.state_dict())  # the actor sees the stepped critic
    with torch.no_grad():
        a, logp = _textbook_sample(ref.actor, b.obs)
        pi_loss = (alpha * logp - ref.critic(b.obs, a).min(0).values).mean()
    torch.testing.assert_close(out["pi_loss"], pi_loss, rtol=1e-4, atol=1e-5)
    assert all(o.dim() == 0 and not o.requires_grad for o in out.values())
    if auto_entropy:  # d/d log α of −log α (log π + H̄): −mean(log π + H̄)
        g_alpha = seen[-1]
        torch.testing.assert_close(
            g_alpha, -(logp + agent.target_entropy).mean(), rtol=1e-4, atol=1e-5
        )
    else:
        assert float(agent.log_alpha) == pytest.approx(np.log(0.3))


def test_critic_layer_norm_option():
    layout = HistoryLayout.uniform(NAMES, 1)
    agent = SAC(layout, 2, -np.ones(2), np.ones(2), hidden_sizes=(16, 16), critic_layer_norm=True)
    norms = [m for m in agent.critic.q if isinstance(m, torch.nn.LayerNorm)]
    assert len(norms) == 2 and not any(
        isinstance(m, torch.nn.LayerNorm) for m in agent.actor.modules()
    )
    before = copy.deepcopy(agent.critic.state_dict())
    agent.update(_batch(layout))
    assert any(not torch.equal(v, agent.critic.state_dict()[k]) for k, v in before.items())
    clone = SAC(layout, 2, -np.ones(2), np.ones(2), hidden_sizes=(16, 16), critic_layer_norm=True)
    clone.load_state_dict(agent.state_dict())
    obs = torch.randn(5, layout.width)
    act = torch.rand(5, 2) * 2 - 1
    torch.testing.assert_close(clone.critic(obs, act), agent.critic(obs, act))


# ----- critic options: standard, DroQ, CrossQ ------------------------------------------------
def _sac(layout, hidden=(16, 16), **kw):
    return SAC(layout, 2, -np.ones(2), np.ones(2), hidden_sizes=hidden, **kw)


def _layer_types(critic):
    return [type(m).__name__ for m in critic.q]


@pytest.mark.parametrize("layer_norm", [False, True])
def test_standard_critic_is_the_critic_of_before(layer_norm):
    """``critic="standard"`` (the default) builds the modules, parameter names and initial
    weights that SAC built before the option existed, so stored checkpoints load."""
    layout = HistoryLayout.uniform(NAMES, 1)
    torch.manual_seed(0)
    default = _sac(layout, critic_layer_norm=layer_norm)
    torch.manual_seed(0)
    agent = _sac(layout, critic_layer_norm=layer_norm, critic="standard")
    block = ["BatchedLinear", *(["LayerNorm"] if layer_norm else []), "ReLU"]
    assert _layer_types(agent.critic) == [*block, *block, "BatchedLinear"]
    step = len(block)
    keys = [f"q.{i}.{p}" for i in (0, step, 2 * step) for p in ("weight", "bias")]
    assert list(agent.critic.state_dict()) == keys
    assert list(agent.modules()) == ["actor", "critic", "critic_target"]
    assert not any(isinstance(m, torch.nn.Dropout) for m in agent.critic.modules())
    for name, module in agent.modules().items():
        sd, ref = module.state_dict(), default.modules()[name].state_dict()
        assert sd.keys() == ref.keys() and all(torch.equal(sd[k], ref[k]) for k in sd)
    b = _batch(layout)
    torch.manual_seed(5)
    out = agent.update(b)
    torch.manual_seed(5)
    ref_out = default.update(b)
    assert all(torch.equal(out[k], ref_out[k]) for k in out)


@pytest.mark.parametrize("critic", ["standard", "droq"])
def test_sac_target_is_polyak_average_with_every_target_critic(critic):
    layout = HistoryLayout.uniform(NAMES, 1)
    agent = _sac(layout, (16,), polyak=0.9, critic=critic)
    t0 = [p.clone() for p in agent.critic_target.parameters()]
    agent.update(_batch(layout))
    for t_old, t_new, p in zip(
        t0, agent.critic_target.parameters(), agent.critic.parameters(), strict=True
    ):
        torch.testing.assert_close(t_new, 0.9 * t_old + 0.1 * p)


def test_droq_critic_is_dropout_then_layer_norm_in_each_hidden_layer():
    layout = HistoryLayout.uniform(NAMES, 1)
    agent = _sac(layout, (32, 32), critic="droq", critic_dropout=0.2)
    block = ["BatchedLinear", "Dropout", "LayerNorm", "ReLU"]
    assert _layer_types(agent.critic) == [*block, *block, "BatchedLinear"]
    assert all(m.p == 0.2 for m in agent.critic.q if isinstance(m, torch.nn.Dropout))
    assert _layer_types(agent.critic_target) == _layer_types(agent.critic)
    assert not any(isinstance(m, torch.nn.Dropout) for m in agent.actor.modules())
    obs, act = torch.randn(64, layout.width), torch.rand(64, 2) * 2 - 1
    with torch.no_grad():
        assert not torch.equal(agent.critic(obs, act), agent.critic(obs, act))  # train mode
        agent.critic.eval()
        torch.testing.assert_close(agent.critic(obs, act), agent.critic(obs, act), rtol=0, atol=0)
        agent.critic.train()
    out = agent.update(_batch(layout))
    assert all(torch.isfinite(v) for v in out.values()) and agent.critic.training


def test_droq_without_dropout_is_the_layer_norm_critic():
    layout = HistoryLayout.uniform(NAMES, 1)
    torch.manual_seed(2)
    droq = _sac(layout, critic="droq", critic_dropout=0.0)
    torch.manual_seed(2)
    layer_norm = _sac(layout, critic_layer_norm=True)
    assert _layer_types(droq.critic) == _layer_types(layer_norm.critic)
    b = _batch(layout)
    torch.manual_seed(5)
    out = droq.update(b)
    torch.manual_seed(5)
    ref = layer_norm.update(b)
    assert all(torch.equal(out[k], ref[k]) for k in out)


def _renorms(critic):
    return [m for m in critic.modules() if isinstance(m, BatchRenorm)]


def test_batch_renorm_is_batch_norm_during_its_warm_up():
    torch.manual_seed(0)
    brn, bn = BatchRenorm(5, warmup=3), torch.nn.BatchNorm1d(5, eps=1e-3, momentum=0.01)
    with torch.no_grad():
        brn.weight.uniform_(0.5, 2.0)
        brn.bias.uniform_(-1.0, 1.0)
        bn.weight.copy_(brn.weight[0])
        bn.bias.copy_(brn.bias[0])
    for _ in range(3):
        x = 3 * torch.randn(32, 5) + 2
        torch.testing.assert_close(brn(x), bn(x))
        torch.testing.assert_close(brn.running_mean[0], bn.running_mean)
        torch.testing.assert_close(brn.running_var[0], bn.running_var)
    assert int(brn.steps) == 3
    brn.eval()
    bn.eval()
    x = torch.randn(7, 5)
    torch.testing.assert_close(brn(x), bn(x))


def test_batch_renorm_after_warm_up_normalises_with_the_running_statistics():
    """Within the bounds the train-mode output is ``(x − μ) / σ`` of the running
    statistics (what eval mode gives), with gradients of the batch-normalised form;
    outside them r and d are clipped to r_max = 3 and d_max = 5."""
    torch.manual_seed(1)
    brn = BatchRenorm(4, warmup=0)
    with torch.no_grad():
        brn.running_mean.fill_(0.5)
        brn.running_var.fill_(2.0)
    x = (torch.randn(64, 4) + 0.7).requires_grad_(True)
    brn.eval()
    expected = brn(x).detach()
    brn.train()
    out = brn(x)
    torch.testing.assert_close(out, expected)
    # r and d are constants for autograd: the gradient is r times batch norm's
    mean, std = x.mean(0), (x.var(0, unbiased=False) + brn.eps).sqrt()
    r = (std / (2.0 + brn.eps) ** 0.5).detach()
    g = torch.randn(64, 4)
    (grad,) = torch.autograd.grad(out, x, g)
    (ref,) = torch.autograd.grad((x - mean) / std * r, x, g)
    torch.testing.assert_close(grad, ref)
    with torch.no_grad():  # running statistics far from the batch: clipped corrections
        brn.running_mean.fill_(-100.0)
        brn.running_var.fill_(1e-6)
        x = torch.randn(64, 4)
        plain = (x - x.mean(0)) / (x.var(0, unbiased=False) + brn.eps).sqrt()
        torch.testing.assert_close(brn(x), plain * 3.0 + 5.0)


def test_batch_renorm_keeps_statistics_per_ensemble_member():
    brn = BatchRenorm(3, ensemble=2, warmup=10, momentum=1.0)
    x = torch.stack([torch.randn(50, 3), 10 + torch.randn(50, 3)])
    out = brn(x)
    assert out.shape == (2, 50, 3) and brn.running_mean.shape == (2, 1, 3)
    torch.testing.assert_close(brn.running_mean, x.mean(1, keepdim=True))
    torch.testing.assert_close(out.mean(1), torch.zeros(2, 3), rtol=0, atol=1e-5)


def test_crossq_critic_has_batch_renorm_and_no_target_network():
    layout = HistoryLayout(NAMES, (3, 1, 2, 1))
    agent = _sac(layout, (32, 32), critic="crossq", encoder="grouped")
    block = ["BatchedLinear", "ReLU", "BatchRenorm"]
    assert _layer_types(agent.critic) == ["BatchRenorm", *block, *block, "BatchedLinear"]
    assert agent.critic_target is None and agent._targets == []
    assert list(agent.modules()) == ["actor", "critic"]
    assert list(agent.state_dict()["modules"]) == ["actor", "critic"]
    assert not any(isinstance(m, BatchRenorm) for m in agent.actor.modules())


def test_crossq_update_moves_the_running_statistics_and_a_checkpoint_keeps_them():
    layout = HistoryLayout(NAMES, (3, 1, 2, 1))
    agent = _sac(layout, critic="crossq", critic_renorm_warmup=2)
    before = {k: v.clone() for k, v in agent.critic.state_dict().items() if "running" in k}
    for _ in range(4):
        out = agent.update(_batch(layout))
    assert all(torch.isfinite(v) for v in out.values())
    saved = agent.state_dict()["modules"]["critic"]
    assert before and all(not torch.equal(v, saved[k]) for k, v in before.items())
    # one train-mode pass per update: the actor's loss reads the running statistics
    assert [int(m.steps) for m in _renorms(agent.critic)] == [4, 4, 4]
    clone = _sac(layout, critic="crossq", critic_renorm_warmup=2)
    obs, act = torch.randn(9, layout.width), torch.rand(9, 2) * 2 - 1
    agent.critic.eval()
    clone.critic.eval()
    with torch.no_grad():
        assert not torch.allclose(clone.critic(obs, act), agent.critic(obs, act))
        clone.load_state_dict(agent.state_dict())
        torch.testing.assert_close(clone.critic(obs, act), agent.critic(obs, act))
    for mine, theirs in zip(_renorms(agent.critic), _renorms(clone.critic), strict=True):
        assert int(mine.steps) == int(theirs.steps) == 4
        torch.testing.assert_close(mine.running_var, theirs.running_var)


@pytest.mark.parametrize("warmup", [0, 100])
def test_crossq_update_applies_the_joint_pass_target_and_losses(warmup):
    """CrossQ's critic gradient equals the loss of one train-mode pass over the joint
    batch, with the next-state half stopped from the gradient; the actor's loss reads
    the stepped critic in eval mode."""
    layout = HistoryLayout(NAMES, (3, 1, 2, 1))
    torch.manual_seed(0)
    agent = _sac(layout, (32, 32), critic="crossq", alpha=0.3, critic_renorm_warmup=warmup)
    for _ in range(2):  # running statistics away from their initial values
        agent.update(_batch(layout, seed=7))
    ref = copy.deepcopy(agent)
    alone = copy.deepcopy(agent.critic)
    seen = _recording_steps(agent)
    b = _batch(layout, n=64)
    torch.manual_seed(10)
    out = agent.update(b)

    torch.manual_seed(10)
    alpha = ref.log_alpha.detach().exp()
    with torch.no_grad():
        a2, logp2 = _textbook_sample(ref.actor, b.next_obs)
    both = ref.critic(torch.cat([b.obs, b.next_obs]), torch.cat([b.act, a2]))
    q, q_next = both[:, : len(b.obs)], both[:, len(b.obs) :]

    def loss(q_next):
        y = b.rew + ref.gamma * (1 - b.terminated) * (q_next.min(0).values - alpha * logp2)
        return ((q[0] - y) ** 2).mean() + ((q[1] - y) ** 2).mean()

    params = list(ref.critic.parameters())
    grads = torch.autograd.grad(loss(q_next.detach()), params, retain_graph=True)
    through_next = torch.autograd.grad(loss(q_next), params)
    torch.testing.assert_close(out["q_loss"], loss(q_next).detach(), rtol=1e-4, atol=1e-5)
    for g, g_ref in zip(seen[: len(grads)], grads, strict=True):
        torch.testing.assert_close(g, g_ref, rtol=1e-4, atol=1e-6)
    # a gradient through the next-state half would be another one
    assert any(not torch.allclose(g, g_bad) for g, g_bad in zip(seen, through_next))
    if warmup:  # batch norm: the statistics of (s, a) alone would give other values
        with torch.no_grad():
            assert not torch.allclose(alone(b.obs, b.act), q, atol=1e-3)

    ref.critic.load_state_dict(agent.critic.state_dict())
    ref.critic.eval()
    with torch.no_grad():
        a, logp = _textbook_sample(ref.actor, b.obs)
        pi_loss = (alpha * logp - ref.critic(b.obs, a).min(0).values).mean()
    torch.testing.assert_close(out["pi_loss"], pi_loss, rtol=1e-4, atol=1e-5)
    assert agent.critic.training  # back in train mode for the next update


@pytest.mark.parametrize("critic", ["droq", "crossq"])
def test_bf16_precision_with_each_critic(critic):
    layout = HistoryLayout(NAMES, (3, 1, 2, 1))
    agent = _sac(layout, (32, 32), precision="bf16", critic=critic, critic_renorm_warmup=1)
    for _ in range(3):
        out = agent.update(_batch(layout))
    assert out["q_loss"].dtype == torch.float32 and torch.isfinite(out["q_loss"])
    assert all(p.dtype == torch.float32 for p in agent.critic.parameters())
    assert all(torch.isfinite(m.running_var).all() for m in _renorms(agent.critic))


def test_the_config_passes_the_critic_options_to_sac():
    from htssac.training.factory import build_agent

    layout = HistoryLayout.uniform(NAMES, 1)
    space = type("Box", (), {"shape": (2,), "low": -np.ones(2), "high": np.ones(2)})
    droq = build_agent(pendulum_config(critic="droq", critic_dropout=0.3), layout, space, "cpu")
    assert [m.p for m in droq.critic.modules() if isinstance(m, torch.nn.Dropout)] == [0.3] * 2
    cfg = pendulum_config(critic="crossq", critic_renorm_warmup=7)
    crossq = build_agent(cfg, layout, space, "cpu")
    assert crossq.critic_target is None
    assert [m.warmup for m in _renorms(crossq.critic)] == [7, 7, 7]
    standard = build_agent(pendulum_config(), layout, space, "cpu")
    assert standard.critic_kind == "standard" and standard.critic_target is not None


@pytest.mark.parametrize(
    "options", [{"critic": "droq", "utd": 4.0}, {"critic": "crossq", "critic_renorm_warmup": 30}]
)
def test_a_short_pendulum_run_with_each_critic(tmp_path, monkeypatch, options):
    """Train, checkpoint and resume with the option: finite losses, and the checkpoint
    holds the critic's own state (target networks, or BatchRenorm statistics)."""
    calls = []
    update = SAC.update
    monkeypatch.setattr(SAC, "update", lambda self, b: calls.append(1) or update(self, b))
    cfg = pendulum_config(**options)
    train(cfg, tmp_path / "run")
    train(cfg.with_overrides({"total_steps": 180}), tmp_path / "run", resume=True)
    rows = list(csv.DictReader(open(tmp_path / "run" / "metrics.csv")))
    assert len(rows) == 3
    assert all(np.isfinite(float(r[k])) for r in rows for k in ("q_loss", "pi_loss"))
    saved = torch.load(tmp_path / "run" / "checkpoints" / "latest.pt", weights_only=False)
    modules = saved["agent"]["modules"]
    if options["critic"] == "crossq":
        assert "critic_target" not in modules
        steps = [v for k, v in modules["critic"].items() if k.endswith(".steps")]
        assert len(steps) == 3 and all(int(s) == len(calls) for s in steps)  # resumed count
    else:
        assert modules["critic_target"].keys() == modules["critic"].keys()


@pytest.mark.parametrize(
    "cls, kw, match",
    [
        (SAC, {"hidden_sizes": ()}, "hidden_sizes"),
        (SAC, {"hidden_sizes": (-4,)}, "hidden_sizes"),
        (DDPG, {"hidden_sizes": (0,)}, "hidden_sizes"),
        (SAC, {"act_dim": 2}, "act_low must have shape"),
        (SAC, {"act_low": np.array([1.0]), "act_high": np.array([-1.0])}, "below act_high"),
        (SAC, {"gamma": 2.0}, "gamma"),
        (SAC, {"polyak": 1.5}, "polyak"),
        (SAC, {"critic": "redq"}, "unknown critic 'redq'"),
        (SAC, {"critic": "droq", "critic_dropout": 1.0}, r"critic_dropout must be in \[0, 1\)"),
        (SAC, {"critic": "crossq", "critic_layer_norm": True}, "not of 'crossq'"),
        (SAC, {"critic": "droq", "critic_layer_norm": True}, "not of 'droq'"),
        (SAC, {"critic": "crossq", "critic_renorm_warmup": -1}, "critic_renorm_warmup"),
        (SAC, {"act_dim": 0}, "act_dim"),
        (SAC, {"device": "tpu"}, "unknown device"),
        (SAC, {"layout": None}, "HistoryLayout"),
        (TD3, {"policy_delay": 0}, "policy_delay"),
        (PPO, {"minibatch_size": 0}, "minibatch_size"),
        (PPO, {"gae_lambda": 5.0}, "gae_lambda"),
    ],
)
def test_agent_arguments_are_checked(cls, kw, match):
    args = {"layout": HistoryLayout.uniform(NAMES, 1), "act_dim": 1,
            "act_low": np.array([-1.0]), "act_high": np.array([1.0])}  # fmt: skip
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        cls(args.pop("layout"), args.pop("act_dim"), args.pop("act_low"), args.pop("act_high"),
            hidden_sizes=args.pop("hidden_sizes", (8,)), **args)  # fmt: skip


@pytest.mark.parametrize("cls", [SAC, TD3, PPO])
def test_acting_on_an_observation_of_the_wrong_width_is_a_clear_error(cls):
    agent = cls(HistoryLayout.uniform(NAMES, 1), 1, np.array([-1.0]), np.array([1.0]),
                hidden_sizes=(8,))  # fmt: skip
    assert agent.act(np.zeros(4, np.float32)).shape == (1,)
    for bad in (np.zeros(3, np.float32), np.zeros((2, 2, 4), np.float32)):
        with pytest.raises(ValueError, match="width 4"):
            agent.act(bad)


def test_ppo_update_on_a_one_row_rollout_stays_finite():
    from htssac.agents.ppo import RolloutStorage

    layout = HistoryLayout.uniform(NAMES, 1)
    agent = PPO(layout, 1, np.array([-1.0]), np.array([1.0]), hidden_sizes=(8,), minibatch_size=1)
    obs = np.zeros((1, 4), np.float32)
    a, raw, logp, v = agent.step(obs)
    ro = RolloutStorage(1, 1, 4, 1)
    ro.add(torch.as_tensor(obs), raw, logp, torch.ones(1), torch.zeros(1), v)
    stats = agent.update(ro, agent.value(obs).cpu())
    assert all(np.isfinite(v) for v in stats.values())
    assert all(torch.isfinite(p).all() for p in agent.actor.parameters())


def test_ppo_update_runs():
    from htssac.agents.ppo import RolloutStorage

    layout = HistoryLayout.uniform(NAMES, 2)
    agent = PPO(layout, 2, -np.ones(2), np.ones(2), hidden_sizes=(16,), minibatch_size=16, epochs=2)
    ro = RolloutStorage(8, 3, layout.width, 2)
    for _ in range(8):
        obs = np.random.randn(3, layout.width).astype(np.float32)
        a, raw, logp, v = agent.step(obs)
        assert a.shape == (3, 2) and np.all(np.abs(a) <= 1)
        ro.add(torch.as_tensor(obs), raw, logp, torch.ones(3), torch.zeros(3), v)
    stats = agent.update(ro, torch.zeros(3))
    assert np.isfinite(stats["pi_loss"]) and np.isfinite(stats["q_loss"])
