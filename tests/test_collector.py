"""Tests of ``collector = "process"``: the replay loop's environment stepped in a
collector process, in lockstep with the learner (htssac.training.collector)."""

from __future__ import annotations

import csv
import json
import multiprocessing
import os
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.envs.classic_control.pendulum import PendulumEnv
from tiny_configs import pendulum_config

from htssac.layout import HistoryLayout
from htssac.training import TrainConfig, load_epoch_policy, train

WALL_CLOCK_COLUMNS = ("wall_time_s", "steps_per_s")


class CrashingPendulum(PendulumEnv):
    """Pendulum that fails on its step ``crash_after + 1``: raises, or ends the process."""

    def __init__(self, crash_after: int = 45, how: str = "raise", **kwargs) -> None:
        super().__init__(**kwargs)
        self.crash_after, self.how, self.steps = crash_after, how, 0

    def step(self, action):
        self.steps += 1
        if self.steps > self.crash_after:
            if self.how == "exit":
                os._exit(3)
            raise RuntimeError(f"boom at step {self.steps}")
        return super().step(action)


# the collector process makes it by the id "test_collector:CrashingPendulum-v0", which
# imports this module there (gymnasium's "module:id" form)
if "CrashingPendulum-v0" not in gym.registry:
    gym.register("CrashingPendulum-v0", entry_point=CrashingPendulum, max_episode_steps=200)


def _rows(run: Path) -> list[dict[str, str]]:
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    return [{k: v for k, v in r.items() if k not in WALL_CLOCK_COLUMNS} for r in rows]


def _replay(run: Path) -> dict[str, np.ndarray]:
    with np.load(run / "replay.npz", allow_pickle=False) as d:
        return {k: d[k] for k in d.files}


def _weights(run: Path) -> dict:
    state = torch.load(run / "checkpoints" / "latest.pt", weights_only=False)
    return state["agent"]["modules"]


def _no_collector_left() -> bool:
    return not multiprocessing.active_children()


def test_process_collection_trains_with_blocks_that_do_not_fit_the_epochs(tmp_path):
    """Blocks end at the update points (every 30 steps) and at the last step (130);
    epochs and checkpoints (65, 130) fall inside blocks."""
    cfg = pendulum_config(
        collector="process", total_steps=130, steps_per_epoch=65, save_replay=True
    )
    summary = train(cfg, tmp_path / "run")
    assert summary["step"] == 130 and _no_collector_left()
    rows = _rows(tmp_path / "run")
    assert [int(r["step"]) for r in rows] == [65, 130]
    for r in rows:
        assert np.isfinite(float(r["q_loss"])) and np.isfinite(float(r["pi_loss"]))
        assert np.isfinite(float(r["eval_return"]))
    d = _replay(tmp_path / "run")
    np.testing.assert_array_equal(d["index"], np.arange(130))
    same = d["episode"][1:] == d["episode"][:-1]  # each step starts where the last ended
    np.testing.assert_array_equal(d["obs"][1:][same], d["next_obs"][:-1][same])
    assert json.loads((tmp_path / "run" / "status.json").read_text())["state"] == "finished"


def test_the_same_seed_gives_the_same_process_run(tmp_path):
    for name in ("a", "b"):
        train(pendulum_config(collector="process", seed=3, save_replay=True), tmp_path / name)
    assert _rows(tmp_path / "a") == _rows(tmp_path / "b")
    a, b = _replay(tmp_path / "a"), _replay(tmp_path / "b")
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    wa, wb = _weights(tmp_path / "a"), _weights(tmp_path / "b")
    for module, weights in wa.items():
        for key, tensor in weights.items():
            assert torch.equal(tensor, wb[module][key]), (module, key)


def test_process_collection_differs_from_inline_by_one_block_of_lag(tmp_path):
    """TD3 without action noise acts deterministically, so the actions name the weights
    that chose them.  Start steps 0-59 are random (the same in both); the first updates
    run at step 60 on the same buffer with the same generator (epoch 1 is the same);
    inline then acts with those weights from step 60, the collector only from step 90
    (steps 60-89 with the initial weights)."""
    from htssac.training import checkpoint as ck
    from htssac.training.factory import build_agent

    runs = {}
    for mode in ("inline", "process"):
        cfg = pendulum_config(
            algo="td3", act_noise=0.0, collector=mode, keep_epochs=True, save_replay=True
        )
        train(cfg, tmp_path / mode)
        runs[mode] = (_rows(tmp_path / mode), _replay(tmp_path / mode))
    (rows_i, inline), (rows_p, process) = runs["inline"], runs["process"]
    assert [r["step"] for r in rows_i] == [r["step"] for r in rows_p] == ["60", "120"]
    assert len(inline["obs"]) == len(process["obs"]) == 120
    for key in ("obs", "act", "rew", "next_obs", "episode", "step", "index"):
        np.testing.assert_array_equal(inline[key][:60], process[key][:60], err_msg=key)
    assert rows_i[0] == rows_p[0]  # the same first updates, the same evaluation
    assert rows_i[1] != rows_p[1]

    ck.seed_everything(cfg.seed)  # the run's initial weights, as the trainer builds them
    space = gym.make("Pendulum-v1").action_space
    layout = HistoryLayout.uniform(("obs0", "obs1", "obs2"), 1)
    initial = build_agent(cfg, layout, space, torch.device("cpu"))
    after_60 = load_epoch_policy(tmp_path / "inline", 60)  # the weights after step 60's updates

    def acts(policy, obs: np.ndarray) -> np.ndarray:
        return np.stack([policy(row) for row in obs])

    first = lambda x: initial.act(x, deterministic=True)  # noqa: E731
    np.testing.assert_allclose(
        inline["act"][60:90], acts(after_60, inline["obs"][60:90]), atol=1e-6
    )
    np.testing.assert_allclose(process["act"][60:90], acts(first, process["obs"][60:90]), atol=1e-6)
    np.testing.assert_allclose(
        process["act"][90:120], acts(after_60, process["obs"][90:120]), atol=1e-6
    )
    assert not np.allclose(process["act"][60:90], inline["act"][60:90])


@pytest.mark.parametrize(
    "how, match",
    [
        ("raise", r"collector process failed during block 30-60: RuntimeError: boom at step 46"),
        ("exit", r"collector process ended \(exit code 3\) before sending block 30-60"),
    ],
)
def test_a_failing_collector_is_a_readable_error_and_leaves_no_process(tmp_path, how, match):
    cfg = pendulum_config(
        collector="process",
        env_id="test_collector:CrashingPendulum-v0",
        env_options={"crash_after": 45, "how": how},
    )
    t = time.monotonic()
    with pytest.raises(RuntimeError, match=f"(?s){match}"):
        train(cfg, tmp_path / "run")
    assert time.monotonic() - t < 60  # a few seconds: the collector's start and 46 steps
    assert _no_collector_left()
    status = json.loads((tmp_path / "run" / "status.json").read_text())
    assert status["state"] == "failed" and "collector process" in status["error"]


def test_a_process_run_resumes_from_its_checkpoint_reproducibly(tmp_path):
    for name in ("a", "b"):
        run = tmp_path / name
        train(pendulum_config(collector="process", total_steps=60, save_replay=True), run)
        state = torch.load(run / "checkpoints" / "latest.pt", weights_only=False)
        assert {"loop_rng", "env_rng", "collector_rng"} <= set(state)
        cfg = pendulum_config(collector="process", total_steps=120, save_replay=True)
        assert train(cfg, run, resume=True)["step"] == 120
        assert _no_collector_left()
        assert [int(r["step"]) for r in _rows(run)] == [60, 120]
        d = _replay(run)
        np.testing.assert_array_equal(d["index"], np.arange(120))
        assert d["truncated"][59]  # the episode running at the checkpoint ended there
    assert _rows(tmp_path / "a") == _rows(tmp_path / "b")
    # the collector is not part of the run's identity: an inline session may go on
    cfg = pendulum_config(collector="inline", total_steps=180, save_replay=True)
    assert train(cfg, tmp_path / "a", resume=True)["step"] == 180


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"collector": "threads"}, "unknown collector 'threads'"),
        ({"collector": "process", "algo": "ppo"}, "option of the replay agents' loop"),
    ],
)
def test_bad_collectors_are_refused_before_training(tmp_path, kw, match):
    with pytest.raises(ValueError, match=match):
        pendulum_config(**kw).validate()
    with pytest.raises(ValueError, match=match):
        train(pendulum_config(**kw), tmp_path / "run")
    assert not (tmp_path / "run" / "checkpoints").exists()
    assert TrainConfig().collector == "inline"
