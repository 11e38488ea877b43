"""Tests of htssac.training and `htssac train`: config, artefacts, resume, learning."""

from __future__ import annotations

import copy
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from htssac.cli import main
from htssac.layout import HistoryLayout
from htssac.training import METRIC_COLUMNS, TrainConfig, load_policy, train
from htssac.training.run_folder import read_machines

PENDULUM = ("obs0", "obs1", "obs2")
ROOT = Path(__file__).resolve().parents[1]


def quick(**kw) -> TrainConfig:
    """A tiny Pendulum configuration (a few hundred steps)."""
    base = dict(
        env_id="Pendulum-v1",
        total_steps=400,
        steps_per_epoch=200,
        start_steps=100,
        update_after=100,
        update_every=50,
        batch_size=32,
        hidden_sizes=(32, 32),
        replay_size=10_000,
        eval_episodes=1,
        eval_steps=50,
        n_envs=2,
        n_steps=50,
        ppo_epochs=2,
        minibatch_size=25,
        progress=False,
    )
    base.update(kw)
    return TrainConfig(**base)


# ----- configuration ---------------------------------------------------------------------------
def test_toml_and_overrides(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text(
        'algo = "td3"\nhidden_sizes = [64, 32]\ngamma = 0.98\n[env_options]\nnoise = false\n'
    )
    c = TrainConfig.from_toml(p)
    assert c.algo == "td3" and c.hidden_sizes == (64, 32) and c.gamma == 0.98
    assert c.env_options == {"noise": False}
    c2 = c.with_overrides({"gamma": "0.999", "hidden_sizes": "[8, 8]", "layout": "none"})
    assert c2.gamma == 0.999 and c2.hidden_sizes == (8, 8) and c2.layout is None
    c3 = c2.with_overrides({"env_options.sensor_noise": "0.0", "total-steps": "10"})
    assert c3.env_options == {"noise": False, "sensor_noise": 0.0} and c3.steps == 10
    assert c3.env_kwargs == {"terrain": "flat", "noise": False, "sensor_noise": 0.0}
    assert TrainConfig.from_dict(c3.to_dict()) == c3
    assert TrainConfig(epochs=3, steps_per_epoch=7).steps == 21
    paper = TrainConfig.from_toml("paper")  # a packaged recipe, by name
    assert paper.algo == "hts-sac" and paper.gamma == 0.999
    paper.with_overrides({"layout": str(p)}).validate()  # any existing file passes here


def test_a_recipe_lists_only_what_it_changes_from_its_base(tmp_path):
    from htssac.training.config import RECIPES, recipe_names

    assert {"paper", "flat-walking"} <= set(recipe_names())
    assert TrainConfig.from_toml(RECIPES / "paper.toml") == TrainConfig.from_toml("paper.toml")
    base = TrainConfig.from_toml("flat-walking")
    paper = TrainConfig.from_toml("paper")
    changed = {k for k, v in paper.to_dict().items() if base.to_dict()[k] != v}
    assert changed == {"policy_average", "encoder"}
    # a file of one's own on top of a recipe: env_options merge key by key
    (tmp_path / "mine.toml").write_text(
        'base = "paper"\nseed = 3\n[env_options]\nheading_width = 0.3\n'
    )
    mine = TrainConfig.from_toml(tmp_path / "mine.toml")
    assert mine.seed == 3 and mine.policy_average == 0.999
    assert mine.env_options == {**paper.env_options, "heading_width": 0.3}
    (tmp_path / "a.toml").write_text('base = "b.toml"\n')
    (tmp_path / "b.toml").write_text('base = "a.toml"\n')
    with pytest.raises(ValueError, match="cycle"):
        TrainConfig.from_toml(tmp_path / "a.toml")
    with pytest.raises(FileNotFoundError, match="no recipe of that name.*paper"):
        TrainConfig.from_toml("papr")


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"algo": "a2c"}, "unknown algorithm"),
        ({"total_steps": 0}, "total_steps must be positive"),
        ({"steps_per_epoch": -5}, "steps_per_epoch must be positive"),
        ({"batch_size": 0}, "batch_size must be positive"),
        ({"algo": "hts-sac"}, "hts-sac needs a layout"),
        ({"layout": "/nonexistent/layout.json"}, "layout file not found"),
        ({"encoder": "lstm"}, "unknown encoder"),
        ({"gamma": 1.5}, "gamma"),
        ({"env_id": "NoSuchEnv-v9"}, "cannot make environment"),
        ({"utd": 0.0}, "utd must be positive"),
        ({"utd": 0.001}, "at least one update per block"),
        ({"algo": "td3", "critic_layer_norm": True}, "critic_layer_norm is a SAC option"),
        ({"policy_average": 1.0}, r"policy_average must be in \[0, 1\)"),
        ({"algo": "ppo", "policy_average": 0.9}, "option of the replay agents"),
        ({"terrain": "stairs"}, "Pendulum-v1 has no terrains"),
    ],
)
def test_bad_config_is_one_clear_error_before_training(tmp_path, kw, match):
    with pytest.raises(ValueError, match=match):
        train(quick(**kw), tmp_path / "run")
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_bad_config_keys_and_values(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("gama = 0.9\n")
    with pytest.raises(ValueError, match="unknown config key 'gama'"):
        TrainConfig.from_toml(p)
    p.write_text("gamma = \n")
    with pytest.raises(ValueError, match="invalid TOML"):
        TrainConfig.from_toml(p)
    with pytest.raises(FileNotFoundError):
        TrainConfig.from_toml(tmp_path / "missing.toml")
    with pytest.raises(ValueError, match="bad value"):
        TrainConfig().with_overrides({"batch_size": "many"})


def test_layout_not_fitting_env(tmp_path):
    layout = tmp_path / "layout.json"
    HistoryLayout.uniform(("x", "y", "z"), 2).to_json(layout)
    with pytest.raises(ValueError, match="does not fit the environment"):
        train(quick(algo="hts-sac", layout=str(layout)), tmp_path / "run")


def test_cli_errors_are_one_line_exit_2(tmp_path, capsys):
    assert main(["train", "--env-id", "Pendulum-v1", "--algo", "hts-sac", "--out", str(tmp_path / "r")]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["htssac train: error: hts-sac needs a layout: pass --layout layout.json"]
    assert main(["train", "--set", "nope=1", "--out", str(tmp_path / "r")]) == 2
    assert main(["train", "--resume", str(tmp_path / "none")]) == 2
    assert main(["train", "--env-id", "Pendulum-v1"]) == 2  # no --out


# ----- artefacts and policies -------------------------------------------------------------------
def _write_pendulum_layout(path: Path) -> str:
    HistoryLayout(PENDULUM, (3, 1, 2)).to_json(path)
    return str(path)


@pytest.mark.parametrize(
    "algo, extra",
    [
        ("sac", {}),
        ("td-sac", {"history": 4}),
        ("hts-sac", {"encoder": "flat"}),
        ("hts-sac", {"encoder": "grouped"}),
        ("td3", {}),
        ("ddpg", {}),
        ("ppo", {}),
    ],
)
def test_every_algo_runs_and_writes_artefacts(tmp_path, algo, extra):
    if algo == "hts-sac":
        extra["layout"] = _write_pendulum_layout(tmp_path / "my_layout.json")
    run = tmp_path / "run"
    summary = train(quick(algo=algo, **extra), run)
    assert summary["step"] == 400 and summary["algo"] == algo
    for name in ("config.json", "metrics.csv", "layout.json", "status.json"):
        assert (run / name).is_file(), name
    assert (run / "checkpoints" / "latest.pt").is_file()
    assert list((run / "tensorboard").iterdir())
    status = json.loads((run / "status.json").read_text())
    assert status == {"state": "finished", "step": 400, "total_steps": 400}
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert tuple(rows[0]) == METRIC_COLUMNS and [int(r["epoch"]) for r in rows] == [1, 2]
    assert np.isfinite(float(rows[-1]["eval_return"]))
    policy = load_policy(run)
    assert policy.algo == algo and policy.env_id == "Pendulum-v1" and policy.env_kwargs == {}
    width = {"sac": 3, "td-sac": 12, "hts-sac": 6, "td3": 3, "ddpg": 3, "ppo": 3}[algo]
    assert policy.layout.width == width
    a = policy(np.zeros(width, np.float32))
    assert a.shape == (1,) and -2 <= a[0] <= 2
    np.testing.assert_array_equal(a, policy(np.zeros(width, np.float32)))  # deterministic
    if algo != "ppo":
        with np.load(run / "replay.npz", allow_pickle=False) as d:
            assert d["obs"].shape == (400, 3) and d["act"].shape == (400, 1)
            np.testing.assert_array_equal(d["index"], np.arange(400))
            assert tuple(d["channel_names"]) == PENDULUM
            assert d["truncated"].sum() == 2  # Pendulum: 200-step episodes


WALL_CLOCK_COLUMNS = ("wall_time_s", "steps_per_s")


@pytest.mark.parametrize("algo", ["sac", "hts-sac", "ppo"])
def test_the_same_seed_gives_the_same_run(tmp_path, algo):
    """Equal config and seed: equal metrics (wall clock aside), buffers and final weights;
    the seed fixes the networks' initial weights too, so another seed differs."""
    import torch

    extra = (
        {"layout": _write_pendulum_layout(tmp_path / "layout.json")} if algo == "hts-sac" else {}
    )
    runs = {}
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        train(quick(algo=algo, seed=seed, **extra), tmp_path / name)
        rows = list(csv.DictReader(open(tmp_path / name / "metrics.csv")))
        state = torch.load(tmp_path / name / "checkpoints" / "latest.pt", weights_only=False)
        runs[name] = (
            [{k: v for k, v in r.items() if k not in WALL_CLOCK_COLUMNS} for r in rows],
            state["agent"]["modules"],
        )
    (rows_a, nets_a), (rows_b, nets_b), (_, nets_c) = runs["a"], runs["b"], runs["c"]
    assert rows_a == rows_b
    for module, weights in nets_a.items():
        for key, tensor in weights.items():
            torch.testing.assert_close(tensor, nets_b[module][key], rtol=0, atol=0)
    first = next(iter(nets_a))
    assert any(not torch.equal(t, nets_c[first][k]) for k, t in nets_a[first].items())
    if algo != "ppo":
        with (
            np.load(tmp_path / "a" / "replay.npz") as a,
            np.load(tmp_path / "b" / "replay.npz") as b,
        ):
            assert sorted(a.files) == sorted(b.files)
            for key in a.files:
                np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_existing_run_needs_resume(tmp_path):
    train(quick(total_steps=200), tmp_path / "run")
    with pytest.raises(FileExistsError, match="--resume"):
        train(quick(total_steps=200), tmp_path / "run")
    # resuming a finished run to a larger budget continues it
    s = train(quick(total_steps=300), tmp_path / "run", resume=True)
    assert s["step"] == 300
    with np.load(tmp_path / "run" / "replay.npz") as d:
        np.testing.assert_array_equal(d["index"], np.arange(300))


def test_ppo_resumes_from_its_checkpoint(tmp_path):
    train(quick(algo="ppo", total_steps=200, steps_per_epoch=100), tmp_path / "run")
    s = train(quick(algo="ppo", total_steps=400, steps_per_epoch=100), tmp_path / "run", True)
    assert s["step"] == 400
    rows = list(csv.DictReader(open(tmp_path / "run" / "metrics.csv")))
    assert [int(r["step"]) for r in rows] == [100, 200, 300, 400]


def test_folder_without_checkpoint_trains_afresh(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text("{}")  # killed before its first checkpoint
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        train(quick(total_steps=200), run, resume=True)
    assert train(quick(total_steps=200), run)["step"] == 200
    assert train(quick(total_steps=200).to_dict(), tmp_path / "run2")["step"] == 200


def _snapshot(run: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()}


@pytest.mark.parametrize(
    "change, match",
    [
        ({"hidden_sizes": (64, 64)}, r"cannot change \['hidden_sizes'\]"),
        ({"seed": 3}, r"cannot change \['seed'\]"),
        ({"env_options": {"g": 5.0}}, r"cannot change \['env_options'\]"),
        ({"policy_average": 0.9}, r"cannot change \['policy_average'\]"),
        ({"critic": "droq"}, r"cannot change \['critic'\]"),
        ({"total_steps": 100}, "already at step 200, beyond total_steps=100"),
        ({"lr": float("nan")}, "lr must be finite"),
    ],
)
def test_refused_resume_changes_nothing(tmp_path, change, match):
    run = tmp_path / "run"
    train(quick(total_steps=200), run)
    before = _snapshot(run)
    with pytest.raises(ValueError, match=match):
        train(quick(total_steps=200).with_overrides(change, from_text=False), run, resume=True)
    assert _snapshot(run) == before


def test_utd_sets_the_updates_per_block_and_survives_resume(tmp_path, monkeypatch):
    from htssac.agents import SAC

    calls = []
    update = SAC.update
    monkeypatch.setattr(SAC, "update", lambda self, b: calls.append(1) or update(self, b))
    cfg = quick(total_steps=200, utd=2.0, critic_layer_norm=True)
    assert cfg.updates_per_block == 100
    train(cfg, tmp_path / "run")
    assert len(calls) == 3 * 100  # blocks at steps 100, 150, 200: two updates per step
    saved = TrainConfig.from_json(tmp_path / "run" / "config.json")
    assert saved.utd == 2.0 and saved.critic_layer_norm
    assert train(saved.with_overrides({"total_steps": 300}), tmp_path / "run", True)["step"] == 300
    assert len(calls) == 5 * 100
    with pytest.raises(ValueError, match="critic_layer_norm"):  # a different network
        train(saved.with_overrides({"critic_layer_norm": False}), tmp_path / "run", True)


def test_policy_average_is_the_policy_a_run_evaluates_and_saves(tmp_path):
    """With policy_average the saved policies (latest, best, every kept epoch) are the
    average of the actor's weights, not the actor, and a resume continues the average."""
    import torch

    from htssac.training import checkpoint as ck
    from htssac.training import load_epoch_policy

    run = tmp_path / "run"
    cfg = quick(total_steps=200, policy_average=0.9, keep_epochs=True)
    train(cfg, run)
    state = ck.load_torch(run / "checkpoints" / "latest.pt")
    saved = state["agent"]["modules"]
    assert any(
        not torch.equal(saved["actor"][k], v) for k, v in saved["actor_average"].items()
    )  # the average lags the actor
    obs = np.linspace(-1, 1, 3 * 5, dtype=np.float32).reshape(5, 3)
    policy = load_policy(run, checkpoint="latest")
    reference = copy.deepcopy(policy._agent.actor)
    reference.load_state_dict(saved["actor_average"])
    with torch.no_grad():
        want = reference.deterministic(torch.as_tensor(obs)).numpy()
    np.testing.assert_allclose(policy(obs), want, rtol=1e-6)
    # the one epoch, at step 200: its kept policy and best.pt are the latest average too
    np.testing.assert_allclose(load_epoch_policy(run, 200)(obs), want, rtol=1e-6)
    np.testing.assert_allclose(load_policy(run, checkpoint="best")(obs), want, rtol=1e-6)
    assert train(cfg.with_overrides({"total_steps": 300}), run, True)["step"] == 300
    resumed = ck.load_torch(run / "checkpoints" / "latest.pt")["agent"]["modules"]
    assert "actor_average" in resumed


def test_resuming_a_finished_run_is_a_no_op(tmp_path, capsys):
    run = tmp_path / "run"
    first = train(quick(total_steps=200), run)
    before = _snapshot(run)
    again = train(quick(total_steps=200), run, resume=True)
    assert _snapshot(run) == before
    assert again["step"] == 200 and again["eval_return"] == first["eval_return"]
    assert "already finished at step 200" in capsys.readouterr().err


def test_resume_keeps_the_checkpoint_steps_tensorboard_point(tmp_path):
    accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    run = tmp_path / "run"
    train(quick(total_steps=200, steps_per_epoch=100), run)
    train(quick(total_steps=300, steps_per_epoch=100), run, resume=True)
    acc = accumulator.EventAccumulator(str(run / "tensorboard"))
    acc.Reload()
    assert [e.step for e in acc.Scalars("train/steps_per_s")] == [100, 200, 300]


def test_cli_resume_refuses_out_config_and_fixed_keys(tmp_path, capsys):
    run = tmp_path / "run"
    train(quick(total_steps=200), run)
    before = _snapshot(run)
    for extra in (["--out", str(tmp_path / "o")], ["--config", "c.toml"],
                  ["--set", "env-id=MountainCarContinuous-v0"],
                  ["--set", "env_options.g=5.0"], ["--set", "layout=x.json"]):  # fmt: skip
        assert main(["train", "--resume", str(run), "--no-progress", *extra]) == 2, extra
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "error:" in err[0], (extra, err)
    assert _snapshot(run) == before


def test_cli_bad_run_folders_and_env_options_are_one_line(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    base = ["train", "--env-id", "Pendulum-v1", "--no-progress", "--total-steps", "100"]
    cases = [
        (["--out", str(afile)], "is not a folder"),
        (["--out", str(afile / "sub")], "is a file"),
        (["--out", str(tmp_path / "r"), "--set", "env_options.foo=1"], "with options"),
    ]
    for extra, match in cases:
        assert main([*base, *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and match in err[0], err
    # a run of another environment has no terrains to evaluate on: one line, before any rollout
    run = tmp_path / "pendulum"
    assert main([*base[:-1], "10", "--out", str(run)]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(run), "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "trained on 'Pendulum-v1'" in err[0], err
    assert not (run / "eval").exists()
    bad = tmp_path / "bad"
    (bad / "checkpoints").mkdir(parents=True)
    (bad / "config.json").write_text("[1, 2]")
    (bad / "checkpoints" / "latest.pt").write_bytes(b"")
    assert main(["train", "--resume", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "config.json is not a JSON object" in err[0], err


def test_config_types_are_strict_in_files_and_checked_in_python(tmp_path):
    p = tmp_path / "c.toml"
    for text, match in [
        ('batch_size = "64"\n', "batch_size"),
        ('gamma = "0.9"\n', "gamma"),
        ("hidden_sizes = [64.7, 32]\n", "hidden_sizes"),
        ("layout = 5\n", "layout"),
    ]:
        p.write_text(text)
        with pytest.raises(ValueError, match=match):
            TrainConfig.from_toml(p)
    # --set text is read as a TOML value: "64" is the integer 64 there
    assert TrainConfig().with_overrides({"batch_size": "64"}).batch_size == 64
    with pytest.raises(ValueError, match="hidden_sizes"):
        TrainConfig().with_overrides({"hidden_sizes": "[64.9]"})
    for kw, match in [
        ({"gamma": "0.9"}, "gamma"),
        ({"device": None}, "device"),
        ({"total_steps": 2.5}, "total_steps"),
        ({"lr": float("inf")}, "lr must be finite"),
        ({"alpha": float("nan")}, "alpha must be finite"),
        ({"seed": -1}, "seed must be >= 0"),
        ({"clip_ratio": -1.0}, "clip_ratio"),
        ({"gae_lambda": 5.0}, "gae_lambda"),
        ({"act_noise": -1.0}, "act_noise"),
        ({"replay_size": 10}, "replay_size"),
        ({"algo": "ppo", "total_steps": 301}, "multiple of n_envs"),
    ]:
        with pytest.raises(ValueError, match=match):
            quick(**kw).validate()
    with pytest.raises(ValueError, match="mapping"):
        TrainConfig.from_dict([])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="TrainConfig or a dict"):
        train("not a config", tmp_path / "r")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"critic": "redq"}, r"unknown critic 'redq'; expected one of \('standard', 'droq'"),
        ({"critic": 3}, "config key 'critic': bad value 3"),
        ({"algo": "td3", "critic": "droq"}, "critic 'droq' is a SAC option; algo is 'td3'"),
        ({"algo": "ddpg", "critic": "crossq"}, "critic 'crossq' is a SAC option; algo is 'ddpg'"),
        ({"algo": "ppo", "critic": "droq"}, "critic 'droq' is a SAC option; algo is 'ppo'"),
        ({"critic": "crossq", "critic_layer_norm": True}, "standard critic, not of 'crossq'"),
        ({"critic": "droq", "critic_layer_norm": True}, "standard critic, not of 'droq'"),
        ({"critic": "droq", "critic_dropout": 1.0}, r"critic_dropout must be in \[0, 1\), got 1.0"),
        ({"critic_dropout": -0.1}, r"critic_dropout must be in \[0, 1\), got -0.1"),
        ({"critic_dropout": float("nan")}, "critic_dropout must be finite"),
        ({"critic_renorm_warmup": -1}, "critic_renorm_warmup must be >= 0, got -1"),
        ({"critic_renorm_warmup": 1.5}, "config key 'critic_renorm_warmup': bad value 1.5"),
    ],
)
def test_bad_critic_options_are_refused_naming_the_value(kw, match):
    with pytest.raises(ValueError, match=match):
        quick(**kw).validate()


def test_configs_without_the_critic_keys_are_the_standard_critic():
    """A config.json stored before the critic option loads unchanged; --set reaches it."""
    old = quick().to_dict()
    for key in ("critic", "critic_dropout", "critic_renorm_warmup"):
        del old[key]
    loaded = TrainConfig.from_dict(old).validate()
    assert loaded == quick() and loaded.critic == "standard" and not loaded.critic_layer_norm
    for algo in ("td3", "ddpg"):  # their configs keep validating with the default
        quick(algo=algo).validate()
    cfg = TrainConfig().with_overrides({"critic": "crossq", "critic-renorm-warmup": "500"})
    assert cfg.critic == "crossq" and cfg.critic_renorm_warmup == 500
    assert TrainConfig().with_overrides({"critic_dropout": "0.1"}).critic_dropout == 0.1


def test_a_run_folder_in_use_is_refused(tmp_path):
    from htssac.training.run_folder import RunFolderLock

    run = tmp_path / "run"
    train(quick(total_steps=200), run)
    before = _snapshot(run)
    holder = RunFolderLock(run)  # as another process training into it would hold it
    try:
        with pytest.raises(ValueError, match="in use by another training process"):
            train(quick(total_steps=300), run, resume=True)
    finally:
        holder.release()
    assert _snapshot(run) == before
    assert train(quick(total_steps=300), run, resume=True)["step"] == 300


def test_a_probe_of_the_lock_keeps_no_trainer_out(tmp_path):
    """``in_use`` (what a sweep's summary and --dry-run ask of every run) holds a shared
    lock for an instant; a trainer that meets it waits it out instead of failing."""
    import fcntl
    import os
    import threading

    from htssac.training.run_folder import RunFolderLock, in_use, run_state, write_status

    run = tmp_path / "run"
    run.mkdir()
    assert not in_use(run) and not (run / ".lock").exists()  # the probe creates nothing
    write_status(run, "running", 100, 200)
    holder = RunFolderLock(run)
    assert in_use(run) and run_state(run) == "running"
    holder.release()
    assert not in_use(run) and run_state(run) == "interrupted"
    probe = os.open(run / ".lock", os.O_RDONLY)
    fcntl.flock(probe, fcntl.LOCK_SH)  # a probe caught mid-way
    threading.Timer(0.08, os.close, args=(probe,)).start()
    RunFolderLock(run).release()  # waited for the probe, then locked


def test_replay_files_that_are_not_buffers_are_clear_errors(tmp_path):
    from htssac.agents import ReplayBuffer

    text = tmp_path / "notes.npz"
    text.write_text("hello")
    with pytest.raises(ValueError, match="not a .npz replay buffer"):
        ReplayBuffer.load(text)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(ValueError, match="missing arrays"):
        ReplayBuffer.load(other)


def test_top_level_help_and_selection_into_a_run_folder(tmp_path, capsys):
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0 and "compare" in capsys.readouterr().out
    run = tmp_path / "run"
    train(quick(total_steps=200), run)
    before = _snapshot(run)
    assert main(["select", str(run / "replay.npz"), "--out", str(run)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "training run folder" in err[0], err
    assert _snapshot(run) == before


def test_damaged_checkpoints_and_bad_seeds_are_one_line(tmp_path, capsys):
    run = tmp_path / "run"
    train(quick(total_steps=200), run)
    assert main(["evaluate", str(run), "--terrains", "flat", "--seed", "-1"]) == 2
    assert "seed" in capsys.readouterr().err
    assert main(["select", str(run / "replay.npz"), "--out", str(tmp_path / "s"),
                 "--seed", "-1"]) == 2  # fmt: skip
    assert "seed" in capsys.readouterr().err
    npy = tmp_path / "obs.npy"
    np.save(npy, np.zeros((20, 3)))
    assert main(["select", str(npy), "--out", str(tmp_path / "s")]) == 2
    assert "not a zip archive" in capsys.readouterr().err
    latest = run / "checkpoints" / "latest.pt"
    latest.write_bytes(latest.read_bytes()[:100])  # truncated
    assert main(["evaluate", str(run), "--terrains", "flat"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot read checkpoint" in err[0], err


def test_a_run_without_updates_says_so(tmp_path, capsys):
    train(quick(total_steps=200, update_every=1000), tmp_path / "run")
    assert "no gradient update will run" in capsys.readouterr().err


@pytest.mark.parametrize("native", [False, True, None])
def test_bf16_on_a_cpu_that_would_emulate_it_says_so(tmp_path, capsys, monkeypatch, native):
    from htssac.training import machine

    monkeypatch.setattr(machine, "cpu_has_bf16", lambda: native)
    train(quick(total_steps=200, precision="bf16"), tmp_path / "run")
    said = "without bf16 instructions" in capsys.readouterr().err
    assert said == (native is False)
    assert read_machines(tmp_path / "run")[0]["cpu_bf16"] is native


def test_layout_json_lengths_must_be_whole_numbers(tmp_path):
    p = tmp_path / "layout.json"
    for data, match in [
        ({"history_lengths": {"a": 1.7}}, "whole numbers"),
        ({"history_lengths": {"a": True}}, "whole numbers"),
        ({"history_lengths": {"a": "x"}}, "whole numbers"),
        ({"channel_names": "ab", "history_lengths": {"a": 1}}, "list of channel names"),
    ]:
        p.write_text(json.dumps(data))
        with pytest.raises(ValueError, match=match):
            HistoryLayout.from_json(p)


def test_kill_and_resume_loses_and_duplicates_nothing(tmp_path):
    run = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "python"), "OMP_NUM_THREADS": "1"}
    args = [sys.executable, "-m", "htssac.cli", "train", "--env-id", "Pendulum-v1"]
    args += ["--total-steps", "3000", "--out", str(run), "--no-progress"]
    for kv in ("steps_per_epoch=1000", "checkpoint_every=330", "start_steps=300",
               "update_after=2000", "update_every=10", "batch_size=32",
               "hidden_sizes=[32,32]", "eval_episodes=1", "eval_steps=20"):  # fmt: skip
        args += ["--set", kv]
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    status = run / "status.json"
    deadline = time.time() + 240
    try:
        while time.time() < deadline:
            if status.is_file() and json.loads(status.read_text())["step"] >= 1000:
                break
            assert proc.poll() is None, proc.stdout.read().decode()
            time.sleep(0.05)
        time.sleep(0.3)  # somewhere inside the next checkpoint interval
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    killed_at = json.loads(status.read_text())
    assert killed_at["state"] == "running" and 1000 <= killed_at["step"] < 3000
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    final = json.loads(status.read_text())
    assert final == {"state": "finished", "step": 3000, "total_steps": 3000}
    # one machines.json entry per session: the first from step 0, the resumed one from
    # the checkpoint it loaded, each with the machine it ran on
    first, resumed = read_machines(run)
    assert first["step"] == 0 and 0 < resumed["step"] <= killed_at["step"]
    assert first["started"] <= resumed["started"]
    for session in (first, resumed):
        assert session["cpu"] and session["logical_cpus"] == os.cpu_count()
        assert session["torch_threads"] == 1 and session["device"] == "cpu"
        assert session["torch"] and session["python"]
    with np.load(run / "replay.npz", allow_pickle=False) as d:
        assert len(d["obs"]) == 3000
        np.testing.assert_array_equal(d["index"], np.arange(3000))  # no gap, no duplicate
        # within an episode, every transition starts where the previous one ended
        same = d["episode"][1:] == d["episode"][:-1]
        np.testing.assert_array_equal(d["obs"][1:][same], d["next_obs"][:-1][same])
        ends = ~same
        assert np.all(d["terminated"][:-1][ends] | d["truncated"][:-1][ends])
        # the rolled-back episode was closed as a truncation before 200 steps
        assert (np.diff(np.flatnonzero(np.r_[True, ends])) < 200).any()
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert [int(r["step"]) for r in rows] == [1000, 2000, 3000]
    assert not list((run / "checkpoints").glob("*.tmp"))


# ----- learning ----------------------------------------------------------------------------------
def _pendulum(algo: str, steps: int, **kw) -> TrainConfig:
    return TrainConfig(
        algo=algo,
        env_id="Pendulum-v1",
        total_steps=steps,
        steps_per_epoch=1000,
        hidden_sizes=(128, 128),
        gamma=0.98,
        lr=1e-3,
        start_steps=1000,
        update_after=1000,
        update_every=1,
        replay_size=100_000,
        eval_episodes=5,
        eval_steps=200,
        seed=1,
        progress=False,
        **kw,
    )


def _best_eval(run: Path) -> float:
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    return max(float(r["eval_return"]) for r in rows)


@pytest.mark.slow
@pytest.mark.parametrize(
    "options",
    [{"precision": "fp32"}, {"precision": "bf16"}, {"critic_layer_norm": True, "utd": 2.0}],
)
def test_sac_learns_pendulum(tmp_path, options):
    train(_pendulum("sac", 6000, **options), tmp_path / "run")
    assert _best_eval(tmp_path / "run") > -300


@pytest.mark.slow
def test_td3_learns_pendulum(tmp_path):
    train(_pendulum("td3", 8000), tmp_path / "run")
    assert _best_eval(tmp_path / "run") > -300


class Reach(gym.Env):
    """1-D reaching: move a point to a random target; reward −|distance| per step."""

    observation_space = gym.spaces.Box(-2.0, 2.0, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = 0.0
        self.target = float(self.np_random.uniform(-1, 1))
        self.t = 0
        return self._obs(), {}

    def _obs(self):
        return np.array([self.pos, self.target], np.float32)

    def step(self, action):
        self.pos = float(np.clip(self.pos + 0.1 * float(action[0]), -2, 2))
        self.t += 1
        return self._obs(), -abs(self.pos - self.target), False, self.t >= 40, {}


gym.register("htssac-test/Reach-v0", entry_point=Reach)


@pytest.mark.slow
def test_ppo_improves_on_reach(tmp_path):
    cfg = TrainConfig(
        algo="ppo", env_id="htssac-test/Reach-v0", total_steps=24_000, steps_per_epoch=4000,
        hidden_sizes=(64, 64), n_envs=4, n_steps=250, ppo_epochs=10, minibatch_size=100,
        eval_episodes=5, eval_steps=40, progress=False, seed=0,
    )  # fmt: skip
    train(cfg, tmp_path / "run")
    rows = list(csv.DictReader(open(tmp_path / "run" / "metrics.csv")))
    first, last = float(rows[0]["train_return"]), float(rows[-1]["eval_return"])
    # random play is about −20; reaching and staying scores about −3
    assert last > first + 5 and last > -8, (first, last)


# ----- the best checkpoint ---------------------------------------------------------------------
def _best_epoch(run: Path) -> dict:
    """The metrics row that ranks first by best_key (the first of equals)."""
    from htssac.training.epochs import best_key

    rows = list(csv.DictReader(open(run / "metrics.csv")))
    return max(reversed(rows), key=lambda r: best_key(r))  # reversed: ties go to the earliest


def test_best_checkpoint_is_the_best_evaluated_epoch_and_survives_resume(tmp_path):
    run = tmp_path / "run"
    train(quick(total_steps=400, steps_per_epoch=100, eval_episodes=2), run)
    best = load_policy(run, checkpoint="best")
    assert best.checkpoint == "best" and best.step == int(_best_epoch(run)["step"])
    assert load_policy(run).step == 400  # latest
    # the resumed run ranks its new epochs against the old ones
    train(quick(total_steps=700, steps_per_epoch=100, eval_episodes=2), run, resume=True)
    assert load_policy(run, checkpoint="best").step == int(_best_epoch(run)["step"])
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert all(0.0 <= float(r["walk_rate"]) <= 1.0 for r in rows)  # Pendulum never walks


def test_best_checkpoint_weights_are_that_epochs_policy(tmp_path):
    run = tmp_path / "run"
    # one epoch: best and latest are the same policy
    train(quick(total_steps=200, steps_per_epoch=200), run)
    obs = np.linspace(-1, 1, 3, dtype=np.float32)
    np.testing.assert_array_equal(load_policy(run, checkpoint="best")(obs), load_policy(run)(obs))


def test_keep_epochs_keeps_each_evaluated_epochs_policy_and_follows_a_resume(tmp_path):
    from htssac.training import load_epoch_policy
    from htssac.training.run_folder import epoch_policy_file, kept_epoch_steps

    run = tmp_path / "run"
    train(quick(total_steps=400, steps_per_epoch=100, eval_episodes=2, keep_epochs=True), run)
    assert kept_epoch_steps(run) == [100, 200, 300, 400]
    obs = np.linspace(-1, 1, 3, dtype=np.float32)
    best_step = int(_best_epoch(run)["step"])
    kept_best = load_epoch_policy(run, best_step)
    assert kept_best.step == best_step and kept_best.checkpoint == f"epoch {best_step}"
    np.testing.assert_array_equal(kept_best(obs), load_policy(run, checkpoint="best")(obs))
    np.testing.assert_array_equal(load_epoch_policy(run, 400)(obs), load_policy(run)(obs))
    # an epoch after the checkpoint a resume starts from is rolled back, then trained again
    epoch_policy_file(run, 500).write_bytes(b"from a rolled-back future")
    epoch_policy_file(run, 900).write_bytes(b"from a rolled-back future")
    train(quick(total_steps=600, steps_per_epoch=100, eval_episodes=2, keep_epochs=True), run,
          resume=True)  # fmt: skip
    assert kept_epoch_steps(run) == [100, 200, 300, 400, 500, 600]
    assert load_epoch_policy(run, 500).step == 500
    with pytest.raises(FileNotFoundError, match="kept no policy of the epoch at step 50 "):
        load_epoch_policy(run, 50)


def test_confirm_needs_kept_epochs_and_the_confirmed_checkpoint_a_confirm(tmp_path):
    from htssac.evaluation import confirm_run

    run = tmp_path / "run"
    train(quick(total_steps=200), run)  # keep_epochs is off by default
    assert not (run / "checkpoints" / "epochs").exists()
    with pytest.raises(ValueError, match="kept no epoch policies .*keep_epochs = true"):
        confirm_run(run)
    with pytest.raises(FileNotFoundError, match="no confirmed checkpoint.*htssac confirm"):
        load_policy(run, checkpoint="confirmed")


def test_confirm_scores_the_top_epochs_again_and_keeps_the_one_that_ranks_first(
    tmp_path, monkeypatch
):
    import htssac.evaluation.confirm as confirm
    from htssac.training.epochs import best_key

    run = tmp_path / "run"
    train(quick(total_steps=500, steps_per_epoch=100, eval_episodes=2, keep_epochs=True), run)
    ranked = confirm.ranked_epochs(run)
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert [r["step"] for r in ranked] == [
        int(r["step"]) for r in sorted(rows, key=best_key, reverse=True)
    ]
    assert ranked[0]["step"] == int(_best_epoch(run)["step"])  # what best.pt picked
    first, second, third = (r["step"] for r in ranked[:3])

    # validation runs with known outcomes: the first two epochs walk one run in two alike,
    # the third walks every run
    class Run:
        def __init__(self, walked: bool):
            self.walked = walked

        def metrics(self):
            survived = 30 if self.walked else 12
            return {"return": 1.0, "speed": 0.5, "steps_survived": survived,
                    "fell": not self.walked, "steps": 30}  # fmt: skip

    def fake_rollout(env, policy, steps, terrain, episode, seed):
        assert steps == 30 and seed == 7 + episode
        return Run(policy.step == third or episode == 0)

    class Env:
        def close(self):
            pass

    monkeypatch.setattr(confirm, "rollout", fake_rollout)
    kw = dict(episodes=2, seed=7, steps=30, env_factory=lambda terrain, render: Env(), log=None)
    result = confirm.confirm_run(run, top=3, **kw)
    assert [c["step"] for c in result["candidates"]] == [first, second, third]
    assert [c["validation"]["walk_rate"] for c in result["candidates"]] == [0.5, 0.5, 1.0]
    assert result["chosen_step"] == third and result["scored"] == 3  # validation reorders
    assert json.loads((run / "confirm.json").read_text())["chosen_step"] == third
    assert load_policy(run, checkpoint="confirmed").step == third
    obs = np.linspace(-1, 1, 3, dtype=np.float32)
    from htssac.training import load_epoch_policy

    confirmed = load_policy(run, checkpoint="confirmed")(obs)
    np.testing.assert_array_equal(confirmed, load_epoch_policy(run, third)(obs))
    # equals on validation: the better-ranked in training wins
    assert confirm.confirm_run(run, top=2, **kw)["chosen_step"] == first
    assert confirm.confirm_run(run, top=50, **kw)["scored"] == len(ranked)
    bad_input = (dict(top=0), "top"), (dict(episodes=0), "episodes"), (dict(seed=-1), "seed")
    for bad, match in bad_input:
        with pytest.raises(ValueError, match=match):
            confirm.confirm_run(run, **{**kw, **bad})
    # a resume trains on past the choice: the choice goes, the epochs before it stay
    train(quick(total_steps=600, steps_per_epoch=100, eval_episodes=2, keep_epochs=True), run,
          resume=True)  # fmt: skip
    assert not (run / "confirm.json").exists()
    with pytest.raises(FileNotFoundError, match="no confirmed checkpoint"):
        load_policy(run, checkpoint="confirmed")
    # a metrics file that is not one says where
    (run / "metrics.csv").write_text("step,walk_rate\nten,0.5\n")
    with pytest.raises(ValueError, match=r"metrics.csv, line 2: no integer step \('ten'\)"):
        confirm.ranked_epochs(run)


def test_no_best_checkpoint_is_a_clear_error_and_a_stale_one_is_removed(tmp_path):
    run = tmp_path / "run"
    train(quick(total_steps=200, keep_best=False), run)
    assert not (run / "checkpoints" / "best.pt").exists()
    with pytest.raises(FileNotFoundError, match="no best checkpoint"):
        load_policy(run, checkpoint="best")
    with pytest.raises(ValueError, match="unknown checkpoint"):
        load_policy(run, checkpoint="newest")
    # a folder killed before its first checkpoint: its best.pt belongs to no run
    fresh = tmp_path / "fresh"
    (fresh / "checkpoints").mkdir(parents=True)
    (fresh / "checkpoints" / "best.pt").write_bytes(b"left over")
    train(quick(total_steps=200, eval_episodes=0), fresh)
    assert not (fresh / "checkpoints" / "best.pt").exists()  # nothing evaluated: no best
