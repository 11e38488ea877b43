"""The opt-in privileged critic (issue 43): the environment's privileged terrain vector,
the replay buffer that keeps it, SAC's critic that reads it, and runs that use it while
the actor, evaluation and saved policies stay blind."""

from __future__ import annotations

import csv
import json

import gymnasium as gym
import numpy as np
import pytest
import torch

pytest.importorskip("pybullet")

from htssac.agents import SAC, ReplayBuffer  # noqa: E402
from htssac.channels import CHANNEL_NAMES  # noqa: E402
from htssac.cli import main  # noqa: E402
from htssac.envs import HistoryWrapper, LaikagoEnv  # noqa: E402
from htssac.envs.laikago import (  # noqa: E402
    PRIVILEGED_HEIGHT_OFFSETS,
    PRIVILEGED_LEVEL,
    PRIVILEGED_NAMES,
)
from htssac.layout import HistoryLayout  # noqa: E402
from htssac.training import TrainConfig, load_policy, train  # noqa: E402

WIDTH = len(PRIVILEGED_NAMES)
WALL_CLOCK_COLUMNS = ("wall_time_s", "steps_per_s")


def laikago(**kw) -> TrainConfig:
    """Two 100-step epochs on the slope with 16×16 networks (a few hundred env steps)."""
    base = dict(
        terrain="slope", env_options={"episode_steps": 60}, total_steps=200,
        steps_per_epoch=100, start_steps=50, update_after=50, update_every=50,
        batch_size=16, hidden_sizes=(16, 16), replay_size=1000, eval_episodes=1,
        eval_steps=20, progress=False,
    )  # fmt: skip
    base.update(kw)
    return TrainConfig(**base)


def _layout(path) -> str:
    lengths = {n: 1 for n in CHANNEL_NAMES}
    lengths.update({"pitch": 4, "roll": 3, "base_x": 0})
    HistoryLayout.from_lengths(CHANNEL_NAMES, lengths).to_json(path)
    return str(path)


def _rows(run) -> list[dict[str, str]]:
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    return [{k: v for k, v in r.items() if k not in WALL_CLOCK_COLUMNS} for r in rows]


def _modules(run) -> dict:
    return torch.load(run / "checkpoints" / "latest.pt", weights_only=False)["agent"]["modules"]


def _critic_input_width(modules: dict) -> int:
    weights = [v for k, v in modules["critic"].items() if k.startswith("q.") and v.dim() == 3]
    return weights[0].shape[1]  # BatchedLinear: (ensemble, in, out)


# ----- the environment ------------------------------------------------------------------------
def test_the_privileged_vector_has_its_layout_and_sees_the_slope_ahead():
    assert WIDTH == 18 and PRIVILEGED_NAMES[PRIVILEGED_LEVEL] == "level"
    assert len(PRIVILEGED_HEIGHT_OFFSETS) == 13 and PRIVILEGED_NAMES[-4:] == (
        "terrain_flat", "terrain_slope", "terrain_stairs", "terrain_rough",
    )  # fmt: skip
    env = LaikagoEnv("slope", privileged_obs=True, episode_steps=20)
    try:
        _, info = env.reset(seed=0)
        start = info["privileged"]
        assert start.dtype == np.float32 and start.shape == (WIDTH,)
        heights = start[:13]
        # at the start the ramp (from 1.5 m) is beyond the last point: level ground ahead
        np.testing.assert_allclose(heights, heights[0])
        z = info["base_position"][2]
        assert heights[0] == pytest.approx(info["terrain_height"] - z, abs=1e-6)
        np.testing.assert_array_equal(start[13:], [0, 0, 1, 0, 0])  # level 0, the slope
        _, _, _, _, info = env.step(np.zeros(12))
        assert info["privileged"].shape == (WIDTH,)
        _, info = env.reset(options={"start_x": 1.2})  # the ramp starts 0.3 m ahead
        ahead = info["privileged"][:13]
        assert np.all(np.diff(ahead[5:]) > 0.01) and not np.allclose(ahead, heights)
    finally:
        env.close()
    plain = LaikagoEnv("flat")
    try:
        assert "privileged" not in plain.reset(seed=0)[1]  # off by default: nothing computed
    finally:
        plain.close()
    with pytest.raises(ValueError, match="privileged_obs must be true or false"):
        LaikagoEnv("flat", privileged_obs="yes")


def test_the_curriculum_sets_the_level_of_the_privileged_vector():
    spec = {"weights": {"stairs": 1.0}, "levels": 3, "start_level": 2}
    env = gym.make("htssac/Laikago-v0", terrain="curriculum", curriculum=spec,
                   privileged_obs=True, episode_steps=5)  # fmt: skip
    try:
        _, info = env.reset(seed=0)
        assert info["terrain_level"] == 2 and info["privileged"][PRIVILEGED_LEVEL] == 1.0
        np.testing.assert_array_equal(info["privileged"][-4:], [0, 0, 1, 0])
        _, info = env.reset()  # a demotion: the episode did not move
        assert info["terrain_level"] == 1 and info["privileged"][PRIVILEGED_LEVEL] == 0.5
        _, _, _, _, info = env.step(np.zeros(12))
        assert info["privileged"][PRIVILEGED_LEVEL] == 0.5
    finally:
        env.close()


# ----- buffer and agent ------------------------------------------------------------------------
NAMES = ("a", "b", "c", "d")


def _buffer(privileged_dim: int, n: int = 120, seed: int = 0) -> ReplayBuffer:
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(4, 2, 1000, NAMES, privileged_dim=privileged_dim)
    for i in range(n):
        extra = (rng.normal(size=privileged_dim), rng.normal(size=privileged_dim))
        buf.add(rng.normal(size=4), rng.uniform(-1, 1, 2), rng.normal(), rng.normal(size=4),
                i % 40 == 39, False, i // 40, i % 40, None,
                *(extra if privileged_dim else (None, None)))  # fmt: skip
    return buf


def test_the_buffer_keeps_the_privileged_vectors_only_when_asked(tmp_path):
    layout = HistoryLayout(NAMES, (3, 1, 2, 1))
    plain = _buffer(0)
    b = plain.sample(8, layout)
    assert b.privileged is None and b.next_privileged is None
    assert "privileged" not in plain.arrays()
    buf = _buffer(5)
    torch.manual_seed(0)
    b = buf.sample(8, layout)
    assert b.privileged.shape == (8, 5) and b.next_privileged.shape == (8, 5)
    batches = list(buf.sample_batches(3, 8, layout))
    assert len(batches) == 3 and all(x.privileged.shape == (8, 5) for x in batches)
    buf.save(tmp_path / "r.npz")
    back = ReplayBuffer.load(tmp_path / "r.npz")
    assert back.privileged_dim == 5
    for key, value in buf.arrays().items():
        np.testing.assert_array_equal(back.arrays()[key], value, err_msg=key)
    with pytest.raises(ValueError, match="add\\(\\) needs both"):
        buf.add(np.zeros(4), np.zeros(2), 0.0, np.zeros(4), False, False, 9, 0)
    with pytest.raises(ValueError, match="stores no privileged vectors"):
        plain.add(np.zeros(4), np.zeros(2), 0.0, np.zeros(4), False, False, 9, 0, None,
                  np.zeros(5), np.zeros(5))  # fmt: skip


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"critic": "droq", "policy_average": 0.9},
        {"critic": "crossq", "critic_renorm_warmup": 1},
        {"precision": "bf16", "encoder": "grouped"},
    ],
)
def test_the_privileged_critic_reads_the_vector_and_the_actor_does_not(options):
    torch.manual_seed(0)
    layout = HistoryLayout(NAMES, (3, 1, 2, 1))
    agent = SAC(layout, 2, -np.ones(2), np.ones(2), hidden_sizes=(16, 16), privileged_dim=5,
                **options)  # fmt: skip
    blind = SAC(layout, 2, -np.ones(2), np.ones(2), hidden_sizes=(16, 16), **options)
    assert [p.shape for p in agent.actor.parameters()] == [
        p.shape for p in blind.actor.parameters()
    ]
    extra = _critic_input_width({"critic": agent.critic.state_dict()})
    assert extra - _critic_input_width({"critic": blind.critic.state_dict()}) == 5
    buf = _buffer(5)
    for batch in buf.sample_batches(3, 32, layout):
        out = agent.update(batch)
        assert torch.isfinite(out["q_loss"]) and torch.isfinite(out["pi_loss"])
    agent.critic.eval()
    b = buf.sample(16, layout)
    with torch.no_grad():
        q = agent.critic(b.obs, b.act, b.privileged)
        assert not torch.equal(q, agent.critic(b.obs, b.act, b.privileged + 1.0))
    with pytest.raises(ValueError, match="privileged vector of width 5"):
        agent.critic(b.obs, b.act)
    with pytest.raises(ValueError, match="privileged vector of width 0"):
        blind.critic(b.obs, b.act, b.privileged)


# ----- runs ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "algo, extra",
    [
        ("sac", {}),
        ("hts-sac", {"encoder": "grouped", "critic": "crossq", "utd": 2.0,
                     "policy_average": 0.9, "collector": "process"}),
    ],
)  # fmt: skip
def test_a_privileged_run_trains_resumes_and_evaluates_blind(tmp_path, algo, extra):
    from htssac.evaluation import evaluate_run

    extra = dict(extra)
    if algo == "hts-sac":
        extra["layout"] = _layout(tmp_path / "layout.json")
    run = tmp_path / "run"
    cfg = laikago(algo=algo, privileged_critic=True, **extra)
    assert train(cfg, run)["step"] == 200
    with np.load(run / "replay.npz", allow_pickle=False) as d:
        priv, nxt, episode = d["privileged"], d["next_privileged"], d["episode"]
    assert priv.shape == nxt.shape == (200, WIDTH) and np.isfinite(priv).all()
    same = episode[1:] == episode[:-1]  # within an episode, s' of one step is s of the next
    np.testing.assert_array_equal(priv[1:][same], nxt[:-1][same])
    assert train(cfg.with_overrides({"total_steps": 300}), run, resume=True)["step"] == 300
    assert [int(r["step"]) for r in _rows(run)] == [100, 200, 300]
    with np.load(run / "replay.npz", allow_pickle=False) as d:
        assert d["privileged"].shape == (300, WIDTH)
    policy = load_policy(run)
    assert "privileged_obs" not in policy.env_kwargs  # evaluation and deployment: blind
    width = 37 if algo == "sac" else policy.layout.width
    assert policy.layout.width == width and policy(np.zeros(width, np.float32)).shape == (12,)
    modules = _modules(run)
    actor_in = {k: v.shape for k, v in modules["actor"].items()}
    critic_in = _critic_input_width(modules)
    blind = laikago(algo=algo, **{**extra, "collector": "inline"}, total_steps=50)
    train(blind, tmp_path / "blind")
    assert {k: v.shape for k, v in _modules(tmp_path / "blind")["actor"].items()} == actor_in
    assert critic_in - _critic_input_width(_modules(tmp_path / "blind")) == WIDTH
    result = evaluate_run(run, terrains=["flat"], steps=20, episodes=1, log=None)
    assert json.loads((run / "eval" / "eval.json").read_text()) and result


def test_the_default_path_is_unchanged(tmp_path):
    """A run whose config lacks the key equals one with privileged_critic = false, bit for
    bit, and neither stores a privileged vector or widens its critic."""
    data = laikago(total_steps=100, steps_per_epoch=50).to_dict()
    del data["privileged_critic"]
    train(TrainConfig.from_dict(data), tmp_path / "absent")
    train(TrainConfig.from_dict({**data, "privileged_critic": False}), tmp_path / "off")
    assert _rows(tmp_path / "absent") == _rows(tmp_path / "off")
    a, b = _modules(tmp_path / "absent"), _modules(tmp_path / "off")
    for module, weights in a.items():
        for key, tensor in weights.items():
            torch.testing.assert_close(tensor, b[module][key], rtol=0, atol=0)
    assert _critic_input_width(a) == 37 + 12
    with (
        np.load(tmp_path / "absent" / "replay.npz") as x,
        np.load(tmp_path / "off" / "replay.npz") as y,
    ):
        assert sorted(x.files) == sorted(y.files) and "privileged" not in x.files
        for key in x.files:
            np.testing.assert_array_equal(x[key], y[key], err_msg=key)


@pytest.mark.parametrize("algo", ["td3", "ddpg", "ppo"])
def test_other_algorithms_refuse_it_in_one_line(tmp_path, capsys, algo):
    with pytest.raises(ValueError, match="privileged_critic is an option of the SAC family"):
        train(laikago(algo=algo, privileged_critic=True), tmp_path / "run")
    assert not (tmp_path / "run").exists()
    args = ["train", "--algo", algo, "--out", str(tmp_path / "cli"), "--total-steps", "10"]
    assert main([*args, "--set", "privileged_critic=true"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("htssac train: error: privileged_critic is an")


def test_bad_values_and_environments_are_refused_naming_the_key(tmp_path):
    with pytest.raises(ValueError, match="config key 'privileged_critic': bad value 'yes'"):
        TrainConfig().with_overrides({"privileged_critic": "yes"})
    with pytest.raises(ValueError, match="config key 'privileged_critic': bad value 'true'"):
        TrainConfig.from_dict({"privileged_critic": "true"})
    with pytest.raises(ValueError, match="config key 'privileged_critic'"):
        TrainConfig(privileged_critic=1).validate()
    with pytest.raises(ValueError, match="privileged_critic needs the Laikago"):
        TrainConfig(env_id="Pendulum-v1", privileged_critic=True).validate()


def test_a_resume_keeps_privileged_critic(tmp_path):
    run = tmp_path / "run"
    cfg = laikago(total_steps=100, steps_per_epoch=50)
    train(cfg, run)
    before = {p: p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()}
    change = cfg.with_overrides({"privileged_critic": True, "total_steps": 150})
    with pytest.raises(ValueError, match=r"cannot change \['privileged_critic'\]"):
        train(change, run, resume=True)
    assert {p: p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()} == before


def test_a_privileged_training_env_and_a_blind_evaluation_env():
    from htssac.training.environment import make_env

    config = laikago(privileged_critic=True)
    train_env, eval_env = make_env(config), make_env(config, evaluation=True)
    try:
        assert train_env.reset(seed=0)[1]["privileged"].shape == (WIDTH,)
        assert "privileged" not in eval_env.reset(seed=0)[1]
    finally:
        train_env.close()
        eval_env.close()
    wrapped = HistoryWrapper(make_env(config), 1)
    try:
        assert wrapped.reset(seed=0)[1]["privileged"].shape == (WIDTH,)  # passes the wrapper
    finally:
        wrapped.close()
