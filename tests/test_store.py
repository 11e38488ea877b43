"""The results store: what it keeps, its skip/redo rule, and a campaign across machines."""

from __future__ import annotations

import json
import shutil
import sys

import numpy as np
import pytest
from tiny_configs import pendulum_config

from htssac.experiments.store import ResultsStore, is_store, stored_files
from htssac.rollout import Trace
from htssac.training.run_folder import write_status

_config = pendulum_config


def _trace_bytes(steps=20):
    """An evaluation trace's file: a robot going forward ``steps`` steps."""
    n = steps + 1
    pos = np.zeros((n, 3))
    pos[:, 0] = np.linspace(0.0, 0.3, n)
    joints = np.full((n, 12), 0.25)
    trace = Trace("flat", 0, steps, 0.01, pos, np.zeros((n, 3)), np.zeros((n, 3)),
                  np.ones((n, 4), bool), joints, joints, joints, np.full(n, 0.5),
                  np.full(n, 0.015), False, body_contact=np.zeros(n))  # fmt: skip
    return trace.to_npz_bytes()


def _fake_run(path, config=None, state="finished", evaluated=True):
    """A run folder as training leaves it, checkpoint and TensorBoard log included."""
    config = config or _config()
    (path / "checkpoints").mkdir(parents=True)
    (path / "checkpoints" / "latest.pt").write_bytes(b"weights")
    (path / "checkpoints" / "buffer-000000000120.npz").write_bytes(b"buffer")
    (path / "tensorboard").mkdir()
    (path / "tensorboard" / "events.out").write_bytes(b"tb")
    config.to_json(path / "config.json")
    (path / "metrics.csv").write_text("step,eval_return\n60,-900\n120,-700\n")
    if evaluated:
        (path / "eval" / "flat").mkdir(parents=True)
        (path / "eval" / "summary.csv").write_text("terrain,speed_mean\nflat,0.5\n")
        eval_settings = {"terrains": ["flat"], "steps": 20, "episodes": 2, "checkpoint": "best"}
        (path / "eval" / "eval.json").write_text(json.dumps(eval_settings))
        (path / "eval" / "flat" / "trace_ep0.npz").write_bytes(_trace_bytes())
        (path / "eval" / "flat" / "trace_ep1.npz").write_bytes(_trace_bytes())  # not kept
        (path / "eval" / "flat" / "speed.png").write_bytes(b"png")
    write_status(path, state, 120, 120)
    return path


def test_publish_keeps_the_small_results_only(tmp_path):
    run = _fake_run(tmp_path / "work" / "sac-flat-s0")
    store = ResultsStore(tmp_path / "store")
    assert store.state("sac-flat-s0") == "absent" and store.run_dirs() == []
    dest = store.publish("sac-flat-s0", run)
    kept = sorted(str(p.relative_to(dest)) for p in dest.rglob("*") if p.is_file())
    assert kept == [
        "config.json",
        "eval/eval.json",
        "eval/flat/trace_ep0.npz",
        "eval/summary.csv",
        "metrics.csv",
        "status.json",
    ]
    assert store.state("sac-flat-s0", evaluated=True) == "done"
    assert store.run_dirs() == [dest] and is_store(store.root)
    # of the trace, what the reports draw, in float32; the joints are left to the actor
    with np.load(dest / "eval/flat/trace_ep0.npz") as stored:
        assert "joint_torques" not in stored.files and stored["position"].dtype == np.float32
    back = Trace.read_npz(dest / "eval/flat/trace_ep0.npz", "flat", 0)
    assert back.position[-1, 0] == pytest.approx(0.3) and np.isnan(back.joint_torques).all()
    # publishing again replaces the stored run whole, leaving nothing hidden behind
    (run / "metrics.csv").write_text("step,eval_return\n120,-100\n")
    store.publish("sac-flat-s0", run)
    assert "-100" in (dest / "metrics.csv").read_text()
    assert [p.name for p in store.runs_dir.iterdir()] == ["sac-flat-s0"]


def test_partial_runs_are_redone_and_unfinished_runs_never_stored(tmp_path):
    store = ResultsStore(tmp_path / "store")
    run = _fake_run(tmp_path / "work" / "a", state="running")
    with pytest.raises(ValueError, match="not finished"):
        store.publish("a", run)
    assert not store.run_path("a").exists()
    # results without a final status (a copy cut short, files put there by hand)
    half = store.run_path("b")
    half.mkdir(parents=True)
    (half / "metrics.csv").write_text("step\n60\n")
    assert store.state("b") == "partial" and store.run_dirs() == []
    # finished, but the campaign evaluates and the evaluation is missing
    store.publish("c", _fake_run(tmp_path / "work" / "c", evaluated=False))
    assert store.state("c") == "done" and store.state("c", evaluated=True) == "partial"
    store.discard("b")
    assert store.state("b") == "absent"
    for bad in ("", ".hidden", "a/b"):
        with pytest.raises(ValueError, match="bad run name"):
            store.run_path(bad)
    with pytest.raises(ValueError, match="is a run folder"):
        ResultsStore(run)


def test_a_stored_run_must_match_the_campaign_settings(tmp_path):
    store = ResultsStore(tmp_path / "store")
    store.publish("r", _fake_run(tmp_path / "work" / "r"))
    store.check_matches("r", _config())
    store.check_matches("r", _config(device="cpu", progress=True, torch_threads=4))
    with pytest.raises(ValueError, match=r"other settings \(gamma, total_steps\)"):
        store.check_matches("r", _config(total_steps=240, gamma=0.9))
    # and evaluated as the campaign evaluates
    evaluate = {"terrains": ["flat"], "steps": 20, "episodes": 2, "checkpoint": "best"}
    store.check_matches("r", _config(), evaluate)
    other = {**evaluate, "episodes": 10, "checkpoint": "latest"}
    with pytest.raises(ValueError, match=r"evaluation episodes, evaluation checkpoint"):
        store.check_matches("r", _config(), other)
    # an eval.json from before the checkpoint was recorded evaluated the latest one, and
    # an evaluation that names no terrains means all four
    eval_file = store.run_path("r") / "eval" / "eval.json"
    eval_file.write_text(json.dumps({"terrains": ["flat"], "steps": 20, "episodes": 2}))
    store.check_matches("r", _config(), {**evaluate, "checkpoint": "latest"})
    with pytest.raises(ValueError, match=r"\(evaluation checkpoint\)"):
        store.check_matches("r", _config(), evaluate)
    with pytest.raises(ValueError, match=r"\(evaluation terrains\)"):
        store.check_matches("r", _config(), {"steps": 20, "episodes": 2})


def test_a_setting_added_after_a_run_was_stored_matches_at_its_default(tmp_path):
    store = ResultsStore(tmp_path / "store")
    store.publish("r", _fake_run(tmp_path / "work" / "r"))
    config_file = store.run_path("r") / "config.json"
    stored = json.loads(config_file.read_text())
    del stored["keep_epochs"]  # a run stored before the setting existed
    config_file.write_text(json.dumps(stored))
    store.check_matches("r", _config())
    with pytest.raises(ValueError, match=r"other settings \(keep_epochs\)"):
        store.check_matches("r", _config(keep_epochs=True))


def test_a_campaign_of_two_tiny_runs_across_machines(tmp_path, monkeypatch):
    """Train two runs into a store; a fresh machine (empty run folder) trains nothing and
    needs no Ray; a half-written stored run is redone; the report is rebuilt from the
    store, and compare reads the store."""
    pytest.importorskip("ray")
    from htssac import cli
    from htssac.experiments.sweep import plan_runs, run_sweep

    store = tmp_path / "docs" / "experiments" / "tiny"
    specs = plan_runs("sac", "0,1", "flat", base_config=_config(), tag="h8")
    assert [s.name for s in specs] == ["sac-flat-s0-h8", "sac-flat-s1-h8"]
    first = run_sweep(tmp_path / "machine1", specs, num_cpus=2, store=store, log=None)
    assert first["counts"] == {"trained": 2}
    for name in ("sac-flat-s0-h8", "sac-flat-s1-h8"):
        run = store / "runs" / name
        assert json.loads((run / "status.json").read_text())["state"] == "finished"
        assert json.loads((run / "run.json").read_text())["tag"] == "h8"
        assert not (run / "checkpoints").exists()
    report = (store / "report" / "report.md").read_text()
    assert "SAC h8" in report and "sac-flat-s1-h8" in report

    # another machine, another day: nothing to train, so Ray is never imported
    monkeypatch.setitem(sys.modules, "ray", None)
    again = run_sweep(tmp_path / "machine2", specs, num_cpus=2, store=store, log=None)
    assert again["counts"] == {"stored": 2}
    assert not (tmp_path / "machine2" / "sac-flat-s0-h8").exists()
    monkeypatch.delitem(sys.modules, "ray")

    # a half-written stored run (results, no final status) is redone
    (store / "runs" / "sac-flat-s1-h8" / "status.json").unlink()
    third = run_sweep(tmp_path / "machine3", specs, num_cpus=2, store=store, log=None)
    outcome = {r["run"]: r["outcome"] for r in third["runs"]}
    assert outcome == {"sac-flat-s0-h8": "stored", "sac-flat-s1-h8": "trained"}
    assert ResultsStore(store).state("sac-flat-s1-h8") == "done"

    # the same campaign with another budget is refused before anything trains
    longer = plan_runs("sac", "0", "flat", base_config=_config(total_steps=180), tag="h8")
    with pytest.raises(ValueError, match="total_steps"):
        run_sweep(tmp_path / "machine4", longer, store=store, log=None)

    assert cli.main(["compare", str(store), "--out", str(tmp_path / "rep")]) == 0
    assert "sac-flat-s0-h8" in (tmp_path / "rep" / "report.md").read_text()


def _tree(root):
    """Every path under ``root`` with its size and modification time."""
    return {
        (str(p.relative_to(root)), p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*")
    }


def test_a_dry_run_plans_like_the_sweep_and_changes_nothing(tmp_path, monkeypatch):
    """--dry-run: every run's outcome as the sweep would decide it (stored, skipped, to
    run, later, in use), each run's state in OUT, and not a file written or removed."""
    from htssac.experiments.sweep import plan_runs, run_sweep
    from htssac.training.run_folder import RunFolderLock, run_state

    monkeypatch.setitem(sys.modules, "ray", None)  # a dry run never needs Ray
    specs = plan_runs("sac", "0-5", "flat", base_config=_config())
    by_seed = {spec.seed: spec for spec in specs}
    store, out = ResultsStore(tmp_path / "store"), tmp_path / "out"
    store.publish("sac-flat-s0", _fake_run(tmp_path / "work" / "s0", by_seed[0].config))
    store.run_path("sac-flat-s1").mkdir(parents=True)  # a partial copy: redone
    (store.run_path("sac-flat-s1") / "metrics.csv").write_text("step\n60\n")
    _fake_run(out / "sac-flat-s2", by_seed[2].config)  # finished here: stored by the sweep
    _fake_run(out / "sac-flat-s3", by_seed[3].config, state="running")  # killed at 120
    _fake_run(out / "sac-flat-s4", by_seed[4].config, state="running")  # trained elsewhere now
    lock = RunFolderLock(out / "sac-flat-s4")
    before = _tree(tmp_path)

    plan = run_sweep(out, specs, store=store, max_runs=2, dry_run=True, log=None)
    rows = {row["run"]: row for row in plan["runs"]}
    assert {name: row["outcome"] for name, row in rows.items()} == {
        "sac-flat-s0": "stored",
        "sac-flat-s1": "to run",
        "sac-flat-s2": "skipped",
        "sac-flat-s3": "to run",
        "sac-flat-s4": "in use",
        "sac-flat-s5": "later",
    }
    assert rows["sac-flat-s3"]["state"] == "interrupted" and rows["sac-flat-s3"]["step"] == 120
    assert rows["sac-flat-s4"]["state"] == "running" and rows["sac-flat-s5"]["state"] == "–"
    assert _tree(tmp_path) == before  # no sweep.json, no run.json, the partial copy kept
    lock.release()
    assert run_state(out / "sac-flat-s4") == "interrupted"

    # a run trained with other settings is refused as the sweep refuses it; an OUT that is
    # not there is not created
    longer = plan_runs("sac", "0", "flat", base_config=_config(total_steps=240))
    with pytest.raises(ValueError, match="total_steps"):
        run_sweep(out, longer, store=store, dry_run=True, log=None)
    lines = []
    run_sweep(tmp_path / "nowhere", specs[:1], dry_run=True, log=lines.append)
    assert not (tmp_path / "nowhere").exists()
    assert "1 to run" in lines[0] and "| sac-flat-s0 | sac |" in lines[-1]


def test_only_picks_the_runs_a_session_trains(tmp_path, monkeypatch, capsys):
    """--only: the runs still to do whose names match a pattern are trained (before
    --max-runs), the rest wait; stored runs stay stored; a pattern that matches no run of
    the sweep is refused by name, from the command line as one error line."""
    from htssac import cli
    from htssac.experiments.sweep import plan_runs, run_sweep

    monkeypatch.setitem(sys.modules, "ray", None)  # dry runs only
    specs = plan_runs("sac,td3", "0-2", "flat", base_config=_config())
    store, out = ResultsStore(tmp_path / "store"), tmp_path / "out"
    store.publish("td3-flat-s0", _fake_run(tmp_path / "work" / "s0", specs[1].config))

    def plan(**kwargs):
        result = run_sweep(out, specs, store=store, dry_run=True, log=None, **kwargs)
        return {row["run"]: row["outcome"] for row in result["runs"]}

    assert plan(only=["td3-*"]) == {
        "sac-flat-s0": "later", "td3-flat-s0": "stored",
        "sac-flat-s1": "later", "td3-flat-s1": "to run",
        "sac-flat-s2": "later", "td3-flat-s2": "to run",
    }  # fmt: skip
    assert plan(only=["td3-*", "sac-flat-s2"], max_runs=2) == {  # the first two in plan order
        "sac-flat-s0": "later", "td3-flat-s0": "stored",
        "sac-flat-s1": "later", "td3-flat-s1": "to run",
        "sac-flat-s2": "to run", "td3-flat-s2": "later",
    }  # fmt: skip
    assert plan(only=["sac-flat-s2"])["sac-flat-s2"] == "to run"
    with pytest.raises(ValueError, match=r"'ppo-\*' match no run of this sweep"):
        plan(only=["sac-*", "ppo-*"])
    with pytest.raises(ValueError, match="no run pattern given"):
        plan(only=[" "])

    args = ["sweep", "--algos", "sac", "--seeds", "0", "--out", str(out), "--dry-run"]
    assert cli.main([*args, "--only", "sac-flat-s0"]) == 0
    assert "| sac-flat-s0 | sac |" in capsys.readouterr().out
    assert cli.main([*args, "--only", "sac-flat-s9"]) == 2
    err = capsys.readouterr().err
    assert "'sac-flat-s9' match no run" in err and len(err.strip().splitlines()) == 1


def test_a_damaged_or_dangling_reference_is_one_clear_error(tmp_path):
    run = tmp_path / "runs" / "r"
    run.mkdir(parents=True)
    (run / "reference.json").write_text('{"source": "../../../nowhere/runs/x"}')
    with pytest.raises(ValueError, match=r"reference.json: the run it refers to is missing"):
        stored_files(run)
    (run / "reference.json").write_text("{not json")
    with pytest.raises(ValueError, match="reference.json: not a readable reference"):
        stored_files(run)
    (run / "reference.json").write_text('{"source": "."}')
    with pytest.raises(ValueError, match="missing|loop"):
        stored_files(run)


def test_a_run_another_campaign_reuses_is_adopted_not_trained(tmp_path, monkeypatch):
    """A run planned with ``reuse`` is referred to in the other store once it is done
    there (a run.json of its own, its settings checked, no file copied), waits while it is
    not, and is never trained here; a run with other settings cannot stand for it."""
    import dataclasses

    import htssac.experiments.report.compare
    from htssac.experiments.sweep import plan_runs, run_sweep

    monkeypatch.setitem(sys.modules, "ray", None)  # nothing to train: Ray is not started
    reports = []  # the fake runs' traces are no traces: the report is only recorded
    monkeypatch.setattr(
        htssac.experiments.report.compare,
        "compare_runs",
        lambda runs, *a, **k: reports.append(runs),
    )
    evaluate = {"terrains": ["flat"], "steps": 20, "episodes": 2, "checkpoint": "best"}
    source = ResultsStore(tmp_path / "methods")
    specs = [
        dataclasses.replace(spec, reuse=(str(source.root), f"sac-flat-s{spec.seed}"))
        for spec in plan_runs("sac", "0-1", "flat", base_config=_config(), tag="h8")
    ]
    source.publish("sac-flat-s0", _fake_run(tmp_path / "work" / "s0", specs[0].config))
    store, out = ResultsStore(tmp_path / "size"), tmp_path / "out"

    def outcomes(**kwargs):
        summary = run_sweep(out, specs, store=store, evaluate=evaluate, log=None, **kwargs)
        return {row["run"]: row["outcome"] for row in summary["runs"]}

    before = _tree(tmp_path)
    assert outcomes(dry_run=True) == {"sac-flat-s0-h8": "to adopt", "sac-flat-s1-h8": "waiting"}
    assert _tree(tmp_path) == before
    assert outcomes() == {"sac-flat-s0-h8": "adopted", "sac-flat-s1-h8": "waiting"}
    adopted = store.run_path("sac-flat-s0-h8")
    assert json.loads((adopted / "run.json").read_text())["name"] == "sac-flat-s0-h8"
    assert sorted(p.name for p in adopted.iterdir()) == ["reference.json", "run.json"]
    assert stored_files(adopted).resolve() == source.run_path("sac-flat-s0").resolve()
    assert (stored_files(adopted) / "eval" / "flat" / "trace_ep0.npz").is_file()
    info, original = (
        htssac.experiments.report.read_run(adopted),
        htssac.experiments.report.read_run(source.run_path("sac-flat-s0")),
    )
    assert (info.name, info.tag) == ("sac-flat-s0-h8", "h8")  # its own name, the other's numbers
    assert info.metrics == original.metrics and info.eval_rows == original.eval_rows
    chained = ResultsStore(tmp_path / "third").adopt(  # a reference to a reference
        "c", adopted, specs[0].config, evaluate, {"name": "c"}
    )
    assert stored_files(chained).resolve() == source.run_path("sac-flat-s0").resolve()
    shutil.rmtree(tmp_path / "third")
    (adopted / "reference.json").write_text('{"source": "../../../size/runs/x"}')
    (tmp_path / "size" / "runs" / "x").mkdir()
    (tmp_path / "size" / "runs" / "x" / "reference.json").write_text(
        '{"source": "../../../size/runs/sac-flat-s0-h8"}'
    )
    with pytest.raises(ValueError, match="the references loop"):
        stored_files(adopted)
    shutil.rmtree(tmp_path / "size" / "runs" / "x")
    store.adopt("sac-flat-s0-h8", source.run_path("sac-flat-s0"), specs[0].config, evaluate,
                specs[0].describe())  # fmt: skip
    moved = tmp_path.with_name(tmp_path.name + "-moved")  # a clone elsewhere: still found
    shutil.copytree(tmp_path, moved)
    assert (stored_files(moved / "size" / "runs" / "sac-flat-s0-h8") / "metrics.csv").is_file()
    assert not (out / "sac-flat-s1-h8").exists()  # waiting is not training
    source.publish("sac-flat-s1", _fake_run(tmp_path / "work" / "s1", specs[1].config))
    assert outcomes() == {"sac-flat-s0-h8": "stored", "sac-flat-s1-h8": "adopted"}
    assert outcomes() == {"sac-flat-s0-h8": "stored", "sac-flat-s1-h8": "stored"}
    assert [[p.name for p in runs] for runs in reports][-1] == ["sac-flat-s0-h8", "sac-flat-s1-h8"]

    with pytest.raises(ValueError, match=r"other settings \(total_steps\)"):
        store.adopt("longer", source.run_path("sac-flat-s0"), _config(total_steps=240))
    with pytest.raises(ValueError, match="evaluation episodes"):
        store.adopt("x", source.run_path("sac-flat-s0"), _config(), {**evaluate, "episodes": 5})
    with pytest.raises(ValueError, match="not done"):
        store.adopt("y", _fake_run(tmp_path / "work" / "cut", state="running"), _config())
    with pytest.raises(ValueError, match="not done"):  # the campaign evaluates; it was not
        store.adopt("z", _fake_run(tmp_path / "work" / "raw", evaluated=False), _config(), evaluate)
    assert sorted(p.name for p in store.runs_dir.iterdir()) == ["sac-flat-s0-h8", "sac-flat-s1-h8"]
    with pytest.raises(ValueError, match="needs a results store"):
        run_sweep(out, specs, log=None, dry_run=True)
