"""Campaign files: parsing, the errors they give, and a campaign finished a run a call."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from htssac.experiments.campaign import load_campaign

ROOT = Path(__file__).resolve().parents[1]

PENDULUM = """
env_id = "Pendulum-v1"
total_steps = 120
steps_per_epoch = 60
hidden_sizes = [8, 8]
batch_size = 16
start_steps = 60
update_after = 60
update_every = 30
eval_episodes = 1
eval_steps = 20
save_replay = false
progress = false
"""


def _campaign(tmp_path, text: str):
    store = tmp_path / "docs" / "experiments" / "tiny"
    store.mkdir(parents=True, exist_ok=True)
    (tmp_path / "configs").mkdir(exist_ok=True)
    (tmp_path / "configs" / "pendulum.toml").write_text(PENDULUM)
    (store / "campaign.toml").write_text(text)
    return store


TWO_GROUPS = """
title = "tiny"
config = "../../../configs/pendulum.toml"
eval_terrains = "flat"
eval_episodes = 2
eval_steps = 10

[set]
gamma = 0.98
env_options = { a = 1 }

[[group]]
algos = "sac"
seeds = "0-1"

[[group]]
algos = "sac"
seeds = "0"
tag = "h16"
total_steps = 60
set = { hidden_sizes = [16, 16], env_options = { b = 2 } }
"""


def test_a_campaign_file_plans_its_groups(tmp_path):
    store = _campaign(tmp_path, TWO_GROUPS)
    campaign = load_campaign(store)  # the folder stands for its campaign.toml
    assert campaign.store == store and campaign.title == "tiny"
    assert [s.name for s in campaign.specs] == ["sac-flat-s0", "sac-flat-s1", "sac-flat-s0-h16"]
    first, tagged = campaign.specs[0].config, campaign.specs[2].config
    assert first.env_id == "Pendulum-v1" and first.gamma == 0.98 and first.total_steps == 120
    assert first.hidden_sizes == (8, 8) and first.env_options == {"a": 1}
    assert tagged.hidden_sizes == (16, 16) and tagged.total_steps == 60
    assert tagged.env_options == {"a": 1, "b": 2}  # env_options merge key by key
    assert campaign.specs[2].tag == "h16"
    evaluate = {"terrains": ["flat"], "steps": 10, "episodes": 2, "checkpoint": "latest"}
    assert campaign.evaluate == evaluate
    best = load_campaign(_campaign(tmp_path, "eval_checkpoint = 'best'\n" + TWO_GROUPS))
    assert best.evaluate["checkpoint"] == "best"


# TWO_GROUPS' settings and evaluation, with groups that stand for its runs
REUSING = (
    TWO_GROUPS[: TWO_GROUPS.index("[[group]]")].replace('"tiny"', '"sizes"')
    + """\
[[group]]
algos = "sac"
seeds = "0-1"
tag = "h8"
reuse = "../tiny"

[[group]]
algos = "sac"
tag = "h16"
total_steps = 60
set = { hidden_sizes = [16, 16], env_options = { b = 2 } }
reuse = "../tiny"
"""
)


def test_a_group_reuses_the_runs_of_another_campaign(tmp_path):
    """``reuse``: each run stands for the other campaign's run of its algorithm, terrain
    and seed with the same settings (whatever its name there); none such, another
    evaluation or a loop of campaigns is refused with the file's name."""
    tiny = _campaign(tmp_path, TWO_GROUPS)
    sizes = tiny.parent / "sizes"
    sizes.mkdir()
    (sizes / "campaign.toml").write_text(REUSING)
    campaign = load_campaign(sizes)
    assert [(s.name, s.reuse) for s in campaign.specs] == [
        ("sac-flat-s0-h8", (str(tiny), "sac-flat-s0")),
        ("sac-flat-s1-h8", (str(tiny), "sac-flat-s1")),
        ("sac-flat-s0-h16", (str(tiny), "sac-flat-s0-h16")),
    ]
    assert all(s.reuse is None for s in load_campaign(tiny).specs)
    for text, match in [
        (REUSING.replace('seeds = "0-1"', 'seeds = "0-2"'), "has no run of sac on flat, seed 2"),
        (REUSING.replace("gamma = 0.98", "gamma = 0.97"), "has no run of sac on flat, seed 0"),
        (REUSING.replace("eval_episodes = 2", "eval_episodes = 3"), "evaluated alike"),
        (REUSING.replace("../tiny", "../none"), "campaign file not found|No such file"),
    ]:
        (sizes / "campaign.toml").write_text(text)
        with pytest.raises((ValueError, FileNotFoundError), match=match) as info:
            load_campaign(sizes)
        assert "sizes/campaign.toml group 1" in str(info.value)
    (sizes / "campaign.toml").write_text(REUSING)
    (tiny / "campaign.toml").write_text(
        TWO_GROUPS + '\n[[group]]\nalgos = "td3"\nreuse = "../sizes"\n'
    )
    with pytest.raises(ValueError, match="reuse each other in a loop"):
        load_campaign(sizes)


@pytest.mark.parametrize(
    "text, match",
    [
        ("[[group]]\nalgos = 'sac'\nseed = '0'\n", r"group 1: unknown key\(s\) \['seed'\]"),
        ("title = 'x'\n", "at least one"),
        ("[[group]]\nseeds = '0'\n", "needs algos"),
        ("[[group]]\nalgos = 'a2c'\n", "group 1: unknown algorithm"),
        ("[[group]]\nalgos = 'sac'\n[[group]]\nalgos = 'sac'\n", "same run"),
        ("[[group]]\nalgos = 'sac'\nset = { batch_size = '64' }\n", "batch_size"),
        ("[[group]]\nalgos = 'sac'\ntag = 'a b'\n", "bad tag"),
        ("[[group]]\nalgos = 'hts-sac'\nlayout = 'none.json'\n", "layout file not found"),
        ("cnofig = 'x'\n[[group]]\nalgos = 'sac'\n", r"unknown key\(s\) \['cnofig'\]"),
        ("[[group]\n", "invalid TOML"),
        (
            "eval_terrains = 'flat'\neval_checkpoint = 'last'\n[[group]]\nalgos = 'sac'\n",
            "eval_checkpoint must be one of",
        ),
        (
            "eval_terrains = 'flat'\neval_steps = 0\n[[group]]\nalgos = 'sac'\n",
            "eval_steps must be a positive integer",
        ),
        (
            "eval_terrains = 'flat'\neval_episodes = 2.5\n[[group]]\nalgos = 'sac'\n",
            "eval_episodes must be a positive integer",
        ),
        ("eval_terrains = 5\n[[group]]\nalgos = 'sac'\n", "eval_terrains: terrains must be"),
        ("eval_terrains = 'moon'\n[[group]]\nalgos = 'sac'\n", "eval_terrains: unknown terrain"),
        ("eval_steps = 500\n[[group]]\nalgos = 'sac'\n", "eval_steps set without eval_terrains"),
        ("[[group]]\nalgos = 'sac'\nseeds = 0.5\n", "group 1: expected a comma-separated"),
        ("[[group]]\nalgos = 'sac'\nterrains = { a = 1 }\n", "group 1: expected a comma"),
        (
            "report_baseline = 'SAC h16'\n[[group]]\nalgos = 'sac'\n",
            r"report_baseline 'SAC h16' is none of the campaign's methods: 'SAC'",
        ),
    ],
)
def test_a_bad_campaign_file_is_refused_with_its_name(tmp_path, text, match):
    store = _campaign(tmp_path, text)
    with pytest.raises((ValueError, FileNotFoundError), match=match) as info:
        load_campaign(store / "campaign.toml")
    assert "campaign.toml" in str(info.value)


def test_the_sweep_command_takes_a_campaign_a_run_at_a_time(tmp_path, capsys):
    pytest.importorskip("ray")
    from htssac import cli

    text = TWO_GROUPS.replace('seeds = "0-1"', 'seeds = "0"').replace("{ a = 1 }", "{ g = 9.0 }")
    text = text.replace(", env_options = { b = 2 }", "")
    text = 'report_baseline = "SAC h16"\n' + text
    # Pendulum has no terrains to be evaluated on: its runs are stored unevaluated
    unevaluated = 'eval_terrains = "flat"\neval_episodes = 2\neval_steps = 10\n'
    assert unevaluated in text
    store = _campaign(tmp_path, text.replace(unevaluated, ""))
    work = tmp_path / "work"
    args = ["sweep", "--campaign", str(store), "--out", str(work), "--num-cpus", "1"]
    assert cli.main([*args, "--algos", "sac"]) == 2
    assert "drop --algos" in capsys.readouterr().err
    assert cli.main([*args, "--max-runs", "0"]) == 2
    assert cli.main([*args, "--max-runs", "1"]) == 0
    summary = json.loads((work / "sweep.json").read_text())
    assert {r["run"]: r["outcome"] for r in summary["runs"]} == {
        "sac-flat-s0": "trained",
        "sac-flat-s0-h16": "later",
    }
    assert [p.name for p in (store / "runs").iterdir()] == ["sac-flat-s0"]
    (session,) = json.loads((store / "runs" / "sac-flat-s0" / "machines.json").read_text())
    assert session["step"] == 0 and session["cpu"]  # where its minutes were spent, kept
    assert json.loads((store / "runs" / "sac-flat-s0" / "config.json").read_text())["gamma"] == 0.98
    assert "sac-flat-s0" in (store / "report" / "report.md").read_text()
    assert "no run of the report's baseline 'SAC h16' yet" in capsys.readouterr().out
    assert json.loads((store / "report" / "report.json").read_text())["baseline"] is None
    assert cli.main(args) == 0  # the second run: the report compares against it
    assert json.loads((store / "report" / "report.json").read_text())["baseline"] == "SAC h16"


def test_a_campaign_killed_at_any_point_loses_and_repeats_no_run(tmp_path):
    """``htssac sweep --campaign`` killed (SIGKILL, Ray and all) again and again, then let
    finish: every run is stored once, whole, with each epoch once, and a run stored before
    a kill is never trained again."""
    import os
    import signal
    import subprocess
    import sys
    import time

    pytest.importorskip("ray")
    text = TWO_GROUPS.replace('seeds = "0-1"', 'seeds = "0-2"').replace("{ a = 1 }", "{ g = 9.0 }")
    text = text.replace(", env_options = { b = 2 }", "")
    text = text.replace('eval_terrains = "flat"\neval_episodes = 2\neval_steps = 10\n', "")
    store = _campaign(tmp_path, text)
    runs = store / "runs"
    args = [sys.executable, "-m", "htssac.cli", "sweep", "--campaign", str(store),
            "--out", str(tmp_path / "work"), "--num-cpus", "1"]  # fmt: skip

    def stored() -> dict[str, str]:
        return {
            p.name: (p / "metrics.csv").read_text()
            for p in sorted(runs.glob("*"))
            if (p / "status.json").is_file() and not p.name.startswith(".")
        }

    seen: dict[str, str] = {}
    for delay in (3.0, 5.0, 7.0, 9.0, 11.0):
        proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)  # fmt: skip
        time.sleep(delay)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        now = stored()
        assert all(now[name] == text for name, text in seen.items())  # kept, not retrained
        seen = now
    final = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert final.returncode == 0, final.stderr
    now = stored()
    assert sorted(now) == ["sac-flat-s0", "sac-flat-s0-h16", "sac-flat-s1", "sac-flat-s2"]
    assert all(now[name] == text for name, text in seen.items())
    for name, metrics in now.items():
        epochs = [line.split(",")[0] for line in metrics.splitlines()[1:]]
        assert epochs == [str(i) for i in range(1, len(epochs) + 1)] and epochs, name
        status = json.loads((runs / name / "status.json").read_text())
        assert status["state"] == "finished" and status["step"] == status["total_steps"]
    assert not list(runs.glob(".*"))  # no half-published copy left behind


_DAMAGEABLE = [
    "config.json", "metrics.csv", "status.json", "machines.json", "layout.json", "run.json",
    "eval/eval.json", "eval/summary.csv", "eval/flat/trace_ep0.npz",
]  # fmt: skip


@pytest.mark.parametrize("name", _DAMAGEABLE)
def test_a_truncated_stored_file_is_one_line_naming_it(tmp_path, capsys, name):
    from htssac import cli

    store = tmp_path / "store"
    for run in ("sac-flat-s0", "sac-flat-s1"):
        src = ROOT / "docs" / "experiments" / "methods-average" / "runs" / run
        shutil.copytree(src, store / "runs" / run)
    target = store / "runs" / "sac-flat-s0" / name
    data = target.read_bytes()
    target.write_bytes(data[: len(data) // 2])
    assert cli.main(["compare", str(store), "--out", str(tmp_path / "report")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(target) in err, err


@pytest.mark.parametrize(
    "name, runs",
    [
        ("methods", 22),
        ("network-size", 8),
        ("energy", 9),
        ("thresholds", 10),
        ("alive-bonus", 2),
        ("fall-penalty", 2),
        ("speed-cap", 5),
        ("critic-layer-norm", 2),
        ("longer-budget", 2),
        ("tilt-penalty", 2),
        ("grouped-encoder", 2),
        ("grouped-encoder-150k", 3),
        ("flat-encoder", 3),
        ("vz-penalty", 2),
        ("confirm-best", 2),
        ("action-filter", 2),
        ("policy-average", 5),
        ("methods-average", 22),
        ("terrain-curriculum", 4),
    ],
)
def test_the_shipped_campaigns_load(name, runs):
    """The committed campaign files parse, find their config and layouts, evaluate the
    best epoch's policy (confirm-best: the confirmed one, from every epoch kept), and plan
    the runs docs/experiments/README.md promises."""
    pytest.importorskip("pybullet")  # the recipe's environment options are validated
    campaign = load_campaign(ROOT / "docs" / "experiments" / name)
    assert len(campaign.specs) == runs
    # the reports compare Reward 2 with Reward 1, and each width with the 256 of `methods`
    baselines = {"energy": "HTS-SAC dx", "network-size": "TD-SAC h256"}
    assert campaign.report_baseline == baselines.get(name)
    confirms = name == "confirm-best"
    assert campaign.evaluate is not None
    assert campaign.evaluate["checkpoint"] == ("confirmed" if confirms else "best")
    assert all(spec.config.keep_epochs == confirms for spec in campaign.specs)
    # per-epoch evaluation runs, which rank the epochs: on a curriculum each terrain once
    per_epoch = 4 if name == "terrain-curriculum" else 5
    assert all(
        spec.config.keep_best and spec.config.eval_episodes == per_epoch for spec in campaign.specs
    )
    stored = campaign.store / "runs"
    planned = {spec.name for spec in campaign.specs}
    assert not stored.is_dir() or {p.name for p in stored.iterdir()} <= planned
