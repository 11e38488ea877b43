"""Smoke tests on the Laikago environment: every algorithm with every layout kind."""

from __future__ import annotations

import csv
import json

import gymnasium as gym
import numpy as np
import pytest
import torch

pytest.importorskip("pybullet")

from htssac.agents import ReplayBuffer  # noqa: E402
from htssac.channels import CHANNEL_NAMES  # noqa: E402
from htssac.envs import HistoryWrapper  # noqa: E402
from htssac.layout import HistoryLayout  # noqa: E402
from htssac.training import TrainConfig, load_policy, train  # noqa: E402

ENV_OPTIONS = {"episode_steps": 120}


def hts_layout(path) -> str:
    """A heterogeneous layout like a selection gives: long, medium, short and dropped."""
    lengths = {n: 1 for n in CHANNEL_NAMES}
    lengths.update({"pitch": 10, "pitch_rate": 10, "roll": 5, "base_z": 5, "yaw": 3})
    lengths.update({"base_x": 0, "base_y": 0})
    HistoryLayout.from_lengths(CHANNEL_NAMES, lengths).to_json(path)
    return str(path)


def test_buffer_histories_equal_history_wrapper_online():
    layout = HistoryLayout.from_json(hts_layout_text())
    env = HistoryWrapper(gym.make("htssac/Laikago-v0", terrain="flat", episode_steps=40), layout)
    buf = ReplayBuffer(37, 12, 1000, CHANNEL_NAMES)
    rng = np.random.default_rng(0)
    states, nexts = [], []
    x, info = env.reset(seed=0)
    raw, episode, t = info["raw_obs"], 0, 0
    for _ in range(90):
        a = rng.uniform(-1, 1, 12).astype(np.float32)
        x2, r, term, trunc, info = env.step(a)
        buf.add(raw, a, r, info["raw_obs"], term, trunc, episode, t)
        states.append(x)
        nexts.append(x2)
        t += 1
        if term or trunc:
            x, info = env.reset()
            raw, episode, t = info["raw_obs"], episode + 1, 0
        else:
            x, raw = x2, info["raw_obs"]
    s, n = buf.histories(torch.arange(len(buf)), layout)
    np.testing.assert_array_equal(s.numpy(), np.stack(states))
    np.testing.assert_array_equal(n.numpy(), np.stack(nexts))
    env.close()


def hts_layout_text() -> str:
    lengths = {n: 1 for n in CHANNEL_NAMES}
    lengths.update({"pitch": 10, "roll": 4, "base_x": 0})
    return HistoryLayout.from_lengths(CHANNEL_NAMES, lengths).to_json()


@pytest.mark.parametrize(
    "algo, extra, width",
    [
        ("sac", {}, 37),
        ("td-sac", {}, 370),
        ("hts-sac", {"encoder": "flat"}, 63),
        ("hts-sac", {"encoder": "grouped"}, 63),
        ("td3", {}, 37),
        ("ddpg", {}, 37),
        ("ppo", {}, 37),
        ("td3", {"history": 10, "algo_layout": "uniform10"}, 370),
    ],
)
def test_every_algo_runs_on_laikago(tmp_path, algo, extra, width):
    extra = dict(extra)
    if algo == "hts-sac":
        extra["layout"] = hts_layout(tmp_path / "layout.json")
    if extra.pop("algo_layout", None):
        path = tmp_path / "uniform10.json"
        HistoryLayout.uniform(CHANNEL_NAMES, 10).to_json(path)
        extra["layout"] = str(path)
    cfg = TrainConfig(
        algo=algo, terrain="flat", env_options=ENV_OPTIONS, total_steps=300,
        steps_per_epoch=150, start_steps=100, update_after=100, update_every=50,
        batch_size=32, hidden_sizes=(32, 32), replay_size=1000, eval_episodes=1,
        eval_steps=40, n_envs=2, n_steps=75, ppo_epochs=1, minibatch_size=50,
        progress=False, **extra,
    )  # fmt: skip
    s = train(cfg, tmp_path / "run")
    assert s["step"] == 300
    rows = list(csv.DictReader(open(tmp_path / "run" / "metrics.csv")))
    assert len(rows) == 2 and np.isfinite(float(rows[-1]["eval_speed"]))
    assert 0 <= float(rows[-1]["fell_rate"]) <= 1 and 0 <= float(rows[-1]["walk_rate"]) <= 1
    policy = load_policy(tmp_path / "run")
    assert policy.layout.width == width and policy.env_kwargs["terrain"] == "flat"
    env = HistoryWrapper(gym.make(policy.env_id, **policy.env_kwargs), policy.layout)
    x, _ = env.reset(seed=3)
    a = policy(x)
    assert a.shape == (12,) and np.all(np.abs(a) <= 1)
    env.close()
    if algo != "ppo":
        with np.load(tmp_path / "run" / "replay.npz", allow_pickle=False) as d:
            assert d["obs"].shape == (300, 37) and tuple(d["channel_names"]) == CHANNEL_NAMES


def test_cli_evaluates_the_best_checkpoint(tmp_path):
    from htssac.cli import main
    from htssac.training.epochs import best_key

    cfg = TrainConfig(
        terrain="flat", env_options=ENV_OPTIONS, total_steps=300, steps_per_epoch=100,
        start_steps=100, update_after=100, update_every=50, batch_size=32,
        hidden_sizes=(32, 32), replay_size=1000, eval_episodes=2, eval_steps=40,
        save_replay=False, progress=False,
    )  # fmt: skip
    train(cfg, tmp_path / "run")
    rows = list(csv.DictReader(open(tmp_path / "run" / "metrics.csv")))
    best = max(reversed(rows), key=best_key)  # ties go to the earliest epoch
    out = tmp_path / "ev"
    args = ["evaluate", str(tmp_path / "run"), "--checkpoint", "best", "--terrains", "flat"]
    assert main([*args, "--steps", "20", "--out", str(out)]) == 0
    meta = json.loads((out / "eval.json").read_text())
    assert meta["checkpoint"] == "best" and meta["checkpoint_step"] == int(best["step"])


def test_cli_confirms_among_the_best_epochs_and_evaluates_the_confirmed_one(tmp_path, capsys):
    from htssac.cli import main
    from htssac.evaluation import ranked_epochs

    cfg = TrainConfig(
        terrain="flat", env_options=ENV_OPTIONS, total_steps=300, steps_per_epoch=100,
        start_steps=100, update_after=100, update_every=50, batch_size=32,
        hidden_sizes=(32, 32), replay_size=1000, eval_episodes=2, eval_steps=40,
        save_replay=False, progress=False, keep_epochs=True,
    )  # fmt: skip
    run = tmp_path / "run"
    train(cfg, run)
    top2 = [r["step"] for r in ranked_epochs(run)[:2]]
    confirm = ["confirm", str(run), "--top", "2", "--episodes", "2", "--steps", "20"]
    assert main(confirm) == 0
    result = json.loads((run / "confirm.json").read_text())
    assert [c["step"] for c in result["candidates"]] == top2 and result["chosen_step"] in top2
    assert result["terrain"] == "flat" and result["seed"] == 100_000
    out = tmp_path / "ev"
    args = ["evaluate", str(run), "--checkpoint", "confirmed", "--terrains", "flat"]
    assert main([*args, "--steps", "20", "--out", str(out)]) == 0
    meta = json.loads((out / "eval.json").read_text())
    assert meta["checkpoint"] == "confirmed" and meta["checkpoint_step"] == result["chosen_step"]
    # bad input: one readable line, exit 2
    assert main(["confirm", str(run), "--top", "0"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "htssac confirm: error: top must be a positive integer, got 0"
    )


def test_a_curriculum_run_logs_its_level_and_resumes_with_it(tmp_path):
    """A terrain-curriculum run: curriculum_level in metrics.csv, its per-epoch evaluation
    on the four terrains in turn, and a resume that restores the levels."""
    options = {"episode_steps": 30, "curriculum": {"levels": 3, "start_level": 2}}
    cfg = TrainConfig(
        env_id="htssac/Laikago-v0", terrain="curriculum", env_options=options,
        total_steps=120, steps_per_epoch=60, start_steps=60, update_after=60, update_every=30,
        batch_size=16, hidden_sizes=(16, 16), eval_episodes=4, eval_steps=10, progress=False,
    )  # fmt: skip
    train(cfg, tmp_path / "run")
    rows = list(csv.DictReader(open(tmp_path / "run" / "metrics.csv")))
    levels = [float(r["curriculum_level"]) for r in rows]
    assert all(0.0 <= lv <= 2.0 for lv in levels)  # random actions: demoted from 2
    state = torch.load(tmp_path / "run" / "checkpoints" / "latest.pt", weights_only=False)
    saved = state["env_rng"]["resume_state"]
    assert sum(saved["levels"].values()) / 3 == levels[-1]
    train(cfg.with_overrides({"total_steps": 180}, from_text=False), tmp_path / "run", resume=True)
    rows = list(csv.DictReader(open(tmp_path / "run" / "metrics.csv")))
    assert [int(r["step"]) for r in rows] == [60, 120, 180]


def test_training_randomises_and_its_per_epoch_evaluation_does_not():
    from htssac.training.environment import make_env

    randomised = {"friction_range": (0.5, 1.25), "push_interval_s": 2.0, "push_velocity": 0.5}
    for terrain in ("flat", "curriculum"):
        config = TrainConfig(terrain=terrain, env_options={**ENV_OPTIONS, **randomised})
        train_env, eval_env = make_env(config), make_env(config, evaluation=True)
        try:
            _, info = train_env.reset(seed=0)
            assert 0.5 <= info["friction"] <= 1.25, terrain
            _, info = eval_env.reset(seed=0)
            assert info["friction"] is None and info["added_mass"] == 0.0, terrain
        finally:
            train_env.close()
            eval_env.close()
