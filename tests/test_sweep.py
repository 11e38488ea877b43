"""Sweep on a local Ray: two tiny runs, one failing on purpose, then a resumed restart."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest
from tiny_configs import pendulum_config

from htssac.experiments.sweep import parse_seeds, plan_runs, run_name, run_sweep

ray = pytest.importorskip("ray")
pytest.importorskip("torch")


_pendulum_config = pendulum_config


def test_parse_seeds_and_names():
    assert parse_seeds("0,2") == [0, 2]
    assert parse_seeds("1-3") == [1, 2, 3]
    assert parse_seeds([4]) == [4]
    assert parse_seeds(3) == [3]  # a campaign file's seeds = 3
    with pytest.raises(ValueError, match="comma-separated"):
        parse_seeds(2.5)
    with pytest.raises(ValueError):
        parse_seeds("x")
    assert run_name("sac", "flat", 2) == "sac-flat-s2"


def test_plan_runs_validation(tmp_path):
    cfg = _pendulum_config()
    specs = plan_runs("sac,td3", "0,1", "flat", base_config=cfg, total_steps=50)
    assert [s.name for s in specs] == ["sac-flat-s0", "td3-flat-s0", "sac-flat-s1", "td3-flat-s1"]
    assert all(s.config.total_steps == 50 for s in specs)
    assert specs[1].config.algo == "td3" and specs[2].config.seed == 1
    with pytest.raises(ValueError, match="layout"):
        plan_runs("hts-sac", "0", "flat", base_config=cfg)
    with pytest.raises(ValueError, match="unknown algorithm"):
        plan_runs("a2c", "0", "flat", base_config=cfg)
    # a configuration train() would refuse is refused while planning, before any task
    with pytest.raises(ValueError, match="multiple of n_envs"):
        plan_runs("ppo", "0", "flat", base_config=cfg, total_steps=301)


def test_sweep_failure_and_resume(tmp_path):
    out = tmp_path / "sweep"
    specs = plan_runs("sac", "0,1", "flat", base_config=_pendulum_config())

    def flaky_train(config, run_dir, resume=False):
        """The real trainer; seed 1 dies after its first checkpoint on the first go."""
        from pathlib import Path

        from htssac.training import train

        run_dir = Path(run_dir)
        (run_dir.parent / f"calls-{run_dir.name}.txt").open("a").write(f"resume={resume}\n")
        if config.seed == 1 and not resume:
            train(config.with_overrides({"total_steps": 60}), run_dir)
            (run_dir / "status.json").write_text(
                json.dumps({"state": "running", "step": 60, "total_steps": 120})
            )
            raise RuntimeError("failing on purpose")
        return train(config, run_dir, resume=resume)

    first = run_sweep(out, specs, num_cpus=2, train_fn=flaky_train, log=None)
    assert not ray.is_initialized()
    outcome = {r["run"]: r["outcome"] for r in first["runs"]}
    assert outcome == {"sac-flat-s0": "trained", "sac-flat-s1": "failed"}
    status1 = json.loads((out / "sac-flat-s1" / "status.json").read_text())
    assert status1["state"] == "failed" and "failing on purpose" in status1["error"]
    assert "RuntimeError" in (out / "sac-flat-s1" / "error.txt").read_text()
    assert json.loads((out / "sac-flat-s0" / "status.json").read_text())["state"] == "finished"
    assert "failed" in (out / "sweep.md").read_text()

    second = run_sweep(out, specs, num_cpus=2, train_fn=flaky_train, log=None)
    outcome = {r["run"]: r["outcome"] for r in second["runs"]}
    assert outcome == {"sac-flat-s0": "skipped", "sac-flat-s1": "resumed"}
    assert (out / "calls-sac-flat-s0.txt").read_text() == "resume=False\n"
    assert (out / "calls-sac-flat-s1.txt").read_text() == "resume=False\nresume=True\n"
    status1 = json.loads((out / "sac-flat-s1" / "status.json").read_text())
    assert status1["state"] == "finished" and status1["step"] == 120
    assert not (out / "sac-flat-s1" / "error.txt").exists()

    # a finished run in the folder trained with other settings is refused by name, not
    # reported (or stored) as this sweep's
    longer = plan_runs("sac", "0", "flat", base_config=_pendulum_config(), total_steps=240)
    with pytest.raises(ValueError, match=r"sac-flat-s0 was trained with other .*total_steps"):
        run_sweep(out, longer, num_cpus=2, train_fn=flaky_train, log=None)

    # compare reads the sweep folder
    from htssac import cli

    assert cli.main(["compare", str(out), "--out", str(tmp_path / "rep")]) == 0
    text = (tmp_path / "rep" / "report.md").read_text()
    assert "sac-flat-s0" in text and "sac-flat-s1" in text


def test_sweep_command_errors(tmp_path, capsys):
    from htssac import cli

    assert cli.main(["sweep", "--algos", "hts-sac", "--out", str(tmp_path / "s")]) == 2
    assert "layout" in capsys.readouterr().err
    assert cli.main(["sweep", "--algos", "sac", "--seeds", "x", "--out", str(tmp_path / "s")]) == 2
    assert (
        cli.main(["sweep", "--algos", "sac", "--seeds", "3-1", "--out", str(tmp_path / "s")]) == 2
    )
    assert "bad seed '3-1'" in capsys.readouterr().err
    # refused while planning, before Ray starts or any folder is written
    base = ["sweep", "--algos", "sac", "--seeds", "0", "--out", str(tmp_path / "t")]
    for extra, match in (
        (["--terrains", "moon"], "unknown terrain"),
        (["--num-cpus", "0"], "num_cpus"),
        (["--cpus-per-run", "0"], "cpus_per_run"),
        (["--eval-terrains", "flat", "--eval-steps", "0"], "steps"),
        (["--eval-terrains", "flat", "--eval-episodes", "-1"], "episodes"),
    ):
        assert cli.main([*base, *extra]) == 2, extra
        assert match in capsys.readouterr().err
        assert not (tmp_path / "t").exists() and not ray.is_initialized()


def test_a_closed_pipe_stops_the_command_quietly(tmp_path):
    """`htssac sweep --dry-run ... | head`: the reader has gone. The command stops with the
    shell's status for a closed pipe, and says nothing: no traceback, no "Exception ignored"."""
    from htssac import cli

    args = [sys.executable, "-m", "htssac.cli", "sweep", "--algos", "sac", "--seeds", "0-3"]
    args += ["--out", str(tmp_path / "s"), "--dry-run"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # gone before the command, still importing, writes its first line
    err = proc.stderr.read().decode()
    assert proc.wait() == cli.SIGPIPE_EXIT, err
    assert err == ""


def test_sweep_bad_cluster_address_is_one_error_line(tmp_path, capsys):
    from htssac import cli

    args = ["sweep", "--algos", "sac", "--seeds", "0", "--out", str(tmp_path / "s")]
    assert cli.main([*args, "--address", "bogus://nowhere"]) == 2
    err = capsys.readouterr().err
    assert "cannot join the Ray cluster at 'bogus://nowhere'" in err
    assert "Traceback" not in err and not ray.is_initialized()


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture
def running_ray_cluster(tmp_path):
    """A Ray cluster started with ``ray start`` on this machine, as a user may have one,
    stopped again afterwards (its own processes only: ``ray stop`` would stop them all)."""
    import os
    import signal
    import time
    from pathlib import Path

    ray_cli = Path(sys.executable).with_name("ray")
    if not ray_cli.is_file():
        pytest.skip("no ray command beside this Python")
    port = _free_port()
    head = subprocess.Popen(
        [str(ray_cli), "start", "--head", "--block", f"--port={port}", "--num-cpus=1",
         "--include-dashboard=false", "--disable-usage-stats"],
        stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True,
    )  # fmt: skip
    address = f"127.0.0.1:{port}"
    try:
        for _ in range(120):  # up to a minute for the head to answer
            probe = subprocess.run(
                [str(ray_cli), "status", f"--address={address}"], capture_output=True, timeout=30
            )
            if probe.returncode == 0:
                break
            time.sleep(0.5)
        else:
            pytest.fail("the test's Ray cluster did not start")
        yield address
    finally:
        os.killpg(head.pid, signal.SIGTERM)
        head.wait(timeout=60)


def test_sweep_beside_a_running_cluster_starts_its_own_or_joins_it(tmp_path, running_ray_cluster):
    import os

    env = {
        k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"
    }  # found as `ray start` left it
    config = tmp_path / "pendulum.toml"
    config.write_text(
        'env_id = "Pendulum-v1"\ntotal_steps = 40\nsteps_per_epoch = 20\nhidden_sizes = [8, 8]\n'
        "batch_size = 8\nstart_steps = 20\nupdate_after = 20\neval_steps = 5\nprogress = false\n"
    )
    base = [sys.executable, "-m", "htssac.cli", "sweep", "--algos", "sac", "--seeds", "0",
            "--config", str(config)]  # fmt: skip
    own = subprocess.run([*base, "--out", str(tmp_path / "own"), "--num-cpus", "2"],
                         capture_output=True, text=True, env=env, timeout=300)  # fmt: skip
    assert own.returncode == 0, own.stderr
    assert "started a local Ray of its own (2 CPUs" in own.stdout
    joined = subprocess.run([*base, "--out", str(tmp_path / "joined"), "--address", "auto"],
                            capture_output=True, text=True, env=env, timeout=300)  # fmt: skip
    assert joined.returncode == 0, joined.stderr
    assert "joined the cluster at 'auto' (1 CPUs)" in joined.stdout
    for name in ("own", "joined"):
        status = json.loads((tmp_path / name / "sac-flat-s0" / "status.json").read_text())
        assert status["state"] == "finished"


def _tiny_laikago(**over):
    """A Laikago run of two epochs of 60 steps, for the tests that evaluate."""
    pytest.importorskip("pybullet")
    from htssac.training import TrainConfig

    return TrainConfig(
        total_steps=120, steps_per_epoch=60, hidden_sizes=(8, 8), batch_size=16, start_steps=60,
        update_after=60, update_every=30, eval_episodes=1, eval_steps=10, save_replay=False,
        progress=False, **over,
    )  # fmt: skip


def test_sweep_evaluates_laikago_runs(tmp_path):
    base = _tiny_laikago()
    specs = plan_runs("sac", "0", "flat", base_config=base)
    out = tmp_path / "sweep"
    res = run_sweep(
        out, specs, num_cpus=2, evaluate={"terrains": ["flat", "rough"], "steps": 10}, log=None
    )
    assert res["counts"] == {"trained": 1}
    with (out / "sac-flat-s0" / "eval" / "summary.csv").open() as fh:
        assert [r["terrain"] for r in csv.DictReader(fh)] == ["flat", "rough"]
    # the worker's evaluation names the command that started the sweep, not the worker's
    provenance = json.loads((out / "sac-flat-s0" / "eval" / "eval.json").read_text())["provenance"]
    assert "default_worker" not in provenance["command"] and provenance["command"]
    assert (out / "sac-flat-s0" / "eval" / "policy.pt").is_file()
    # finished and evaluated: a restart starts no task
    again = run_sweep(
        out, specs, num_cpus=2, evaluate={"terrains": ["flat", "rough"], "steps": 10}, log=None
    )
    assert again["counts"] == {"skipped": 1} and not ray.is_initialized()
    # another evaluation asked of the same training: evaluated again, not trained again
    flat_only = run_sweep(
        out, specs, num_cpus=2, evaluate={"terrains": ["flat"], "steps": 10}, log=None
    )
    assert flat_only["counts"] == {"skipped": 1}
    with (out / "sac-flat-s0" / "eval" / "summary.csv").open() as fh:
        assert [r["terrain"] for r in csv.DictReader(fh)] == ["flat"]


def test_sweep_confirms_before_it_evaluates_the_confirmed_checkpoint(tmp_path):
    base = _tiny_laikago()
    confirmed = {"terrains": ["flat"], "steps": 10, "checkpoint": "confirmed"}
    with pytest.raises(ValueError, match="keep_epochs = true; not so for sac-flat-s0"):
        run_sweep(tmp_path / "no", plan_runs("sac", "0", "flat", base_config=base),
                  evaluate=confirmed, log=None)  # fmt: skip
    assert not (tmp_path / "no").exists()
    specs = plan_runs("sac", "0", "flat", base_config=_tiny_laikago(keep_epochs=True))
    out = tmp_path / "sweep"
    res = run_sweep(out, specs, num_cpus=2, evaluate=confirmed, log=None)
    assert res["counts"] == {"trained": 1}, res
    run = out / "sac-flat-s0"
    chosen = json.loads((run / "confirm.json").read_text())["chosen_step"]
    meta = json.loads((run / "eval" / "eval.json").read_text())
    assert meta["checkpoint"] == "confirmed" and meta["checkpoint_step"] == chosen


def test_sweep_without_ray_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    from htssac import cli

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now fails as if not installed
    args = ["sweep", "--algos", "sac", "--seeds", "0", "--out", str(tmp_path / "s")]
    assert cli.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "pip install 'htssac[sweep]'" in err and len(err.splitlines()) == 1


def test_a_run_another_process_trains_keeps_its_status(tmp_path):
    """A run whose folder lock is held elsewhere is left alone by the sweep ("in use")
    and never marked failed, even when a task reaches it and fails on the lock."""
    from htssac.experiments.sweep import execute_run
    from htssac.training import train
    from htssac.training.run_folder import RunFolderLock, read_status

    specs = plan_runs("sac", "0", "flat", base_config=_pendulum_config(total_steps=60))
    run = tmp_path / "sweep" / specs[0].name
    train(specs[0].config, run)
    (run / "status.json").write_text(json.dumps({"state": "running", "step": 60}))
    lock = RunFolderLock(run)
    res = run_sweep(tmp_path / "sweep", specs, num_cpus=1, log=None)
    assert res["counts"] == {"in use": 1} and not ray.is_initialized()
    failed = execute_run(specs[0].config, str(run))
    assert failed["outcome"] == "failed" and "in use by another" in failed["error"]
    assert read_status(run) == {"state": "running", "step": 60}
    assert not (run / "error.txt").exists()
    lock.release()
