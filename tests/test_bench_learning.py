"""The time-to-walk benchmark's pure parts (bench/bench_learning.py): the later-walk
share, the censored medians, the per-run and per-method rows, the cores sentence, and
``--report-only`` on a folder written by an earlier version of the script.  No training."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
import bench_learning as bl  # noqa: E402  (a script, not a package: found through bench/)


def _curve(walks: list[bool], method: str = "sac", seed: int = 0) -> list[dict]:
    """A curve of evaluations every 1000 steps (walking ones at 1 m/s)."""
    return [
        {
            "method": method,
            "seed": seed,
            "step": 1000 * (i + 1),
            "wall_s": 60.0 * (i + 1),
            "speed": 1.0 if w else 0.1,
            "steps_survived": 1000 if w else 100,
            "fell": not w,
            "walks": w,
        }
        for i, w in enumerate(walks)
    ]


def _result(method: str, seed: int, flat_speed: float, flat_fell: float, **extra) -> dict:
    terrains = {
        t: {"speed_mean": flat_speed, "fall_rate": flat_fell, "steps_survived_mean": 900.0}
        for t in bl.TERRAINS
    }
    return {"method": method, "seed": seed, "steps": 5000, "final_terrains": terrains, **extra}


# ----- the later-walk share -----------------------------------------------------------------
def test_later_walk_share_counts_the_evaluations_after_the_first_walk():
    assert bl.later_walk_share(_curve([False, True, True, False, True])) == pytest.approx(2 / 3)
    assert bl.later_walk_share(_curve([True, True, True])) == 1.0
    assert bl.later_walk_share(_curve([False, True, False, False])) == 0.0


def test_later_walk_share_is_nan_without_later_evaluations():
    assert math.isnan(bl.later_walk_share(_curve([False, False, False])))  # never walked
    assert math.isnan(bl.later_walk_share(_curve([False, False, True])))  # walked last
    assert math.isnan(bl.later_walk_share([]))


def test_later_walk_share_follows_the_steps_not_the_row_order():
    curve = _curve([False, True, False, True])
    assert bl.later_walk_share(curve[::-1]) == pytest.approx(0.5)


# ----- medians ------------------------------------------------------------------------------
def test_censored_median_counts_a_run_that_never_walked_as_the_latest():
    nan = float("nan")
    assert bl.censored_median([10.0, nan, 30.0]) == 30.0
    assert bl.censored_median([10.0, 20.0]) == 15.0
    assert math.isnan(bl.censored_median([10.0, nan]))  # the middle pair holds a "never"
    assert math.isnan(bl.censored_median([nan, nan, 10.0]))
    assert math.isnan(bl.censored_median([]))


# ----- rows ---------------------------------------------------------------------------------
def test_run_row_of_a_run_that_walked_and_of_an_old_result():
    result = _result("ppo", 1, 1.2, 0.1, final_episodes=10, cores=[0, 1], jobs=1, torch_threads=2)
    row = bl.run_row(result, _curve([False, True, True, False]))
    assert (row["walk_step"], row["walk_wall_min"]) == (2000, 2.0)
    assert row["later_walk_share"] == 0.5
    assert (row["walking_evals"], row["evals"], row["final_episodes"]) == (2, 4, 10)
    assert (row["flat_speed"], row["flat_fell"], row["cores"]) == (1.2, 0.1, "0,1")
    old = bl.run_row(_result("sac", 0, 0.0, 1.0), _curve([False, False]))  # no cores, episodes
    assert math.isnan(old["walk_step"]) and math.isnan(old["later_walk_share"])
    assert (old["final_episodes"], old["cores"], old["jobs"]) == (1, "", "")


def test_method_rows_side_by_side_per_method():
    runs = [
        (_result("ppo", 0, 1.0, 0.2), _curve([False, True, True, True])),  # share 1.0
        (_result("ppo", 1, 0.5, 0.4), _curve([False, False, False, False])),  # never
        (_result("ppo", 2, 1.5, 0.0), _curve([True, False, True, True])),  # share 2/3
        (_result("sac", 0, 2.0, 0.1), _curve([False, False, True])),  # walked last: no share
    ]
    rows = bl.method_rows([bl.run_row(r, c) for r, c in runs])
    assert [r["method"] for r in rows] == ["sac", "ppo"]  # the order of bl.METHODS
    assert list(rows[0]) == list(bl.METHOD_COLUMNS)
    sac, ppo = rows
    assert (ppo["runs"], ppo["runs_walked"]) == (3, 2)
    assert (ppo["walk_step"], ppo["walk_wall_min"]) == (2000, 2.0)  # median of 1000, 2000, never
    assert ppo["later_walk_share"] == pytest.approx(round((1.0 + 2 / 3) / 2, 2))
    assert (ppo["flat_speed"], ppo["flat_fell"]) == (1.0, 0.2)
    assert (sac["runs"], sac["runs_walked"], sac["walk_step"]) == (1, 1, 3000)
    assert math.isnan(sac["later_walk_share"])


def test_cores_said_names_the_setting_and_a_difference():
    same = dict(cores=[0, 1], pinned=True, jobs=1, torch_threads=2)
    results = [_result("sac", 0, 1, 0, **same), _result("ppo", 0, 1, 0, **same)]
    said = bl.cores_said(results)
    assert said.startswith("Cores: every run cores 0,1")
    assert "cores 0,1 (pinned), 1 run at a time, 2 torch threads a run" in said
    other = _result("sb3-sac", 0, 1, 0, cores=[0, 1], pinned=True, jobs=2, torch_threads=1)
    said = bl.cores_said([*results, other, _result("td-sac", 0, 1, 0)])
    assert said.startswith("Cores: NOT the same") and "(sb3-sac-s0)" in said
    assert "not recorded" in said and "(td-sac-s0)" in said


def test_resolve_cores_shares_the_cores_evenly():
    allowed = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [0]
    cores, _, threads = bl.resolve_cores(str(allowed[0]), 1)
    assert (cores, threads) == ([allowed[0]], 1)
    with pytest.raises(ValueError, match="evenly"):
        bl.resolve_cores(str(allowed[0]), 2)
    with pytest.raises(ValueError, match="--cores"):
        bl.resolve_cores(f"{allowed[0]},{allowed[0]}", 1)
    if len(allowed) >= 2:
        assert bl.resolve_cores(None, 1)[2] == 2 and bl.resolve_cores(None, 2)[2] == 1


def test_ppo_trains_without_policy_average_and_every_method_with_the_threads():
    from htssac.training import TrainConfig

    args = argparse.Namespace(config="paper", steps=4000, eval_every=1000, layout=None)
    args.set, args.torch_threads = [], 2
    ppo = bl._htssac_config("ppo", 0, args)
    sac = bl._htssac_config("sac", 0, args)
    assert (ppo.algo, ppo.policy_average, ppo.torch_threads) == ("ppo", 0.0, 2)
    assert sac.policy_average == TrainConfig.from_toml("paper").policy_average
    assert sac.torch_threads == 2
    args.set = [("policy_average", "0.5")]  # meant for the replay agents: PPO still gets 0
    assert bl._htssac_config("ppo", 0, args).policy_average == 0.0
    assert bl._htssac_config("sac", 0, args).policy_average == 0.5
    with pytest.raises(ValueError, match="torch_threads"):
        bl._parse_set(["torch_threads=4"])


# ----- the summary ----------------------------------------------------------------------------
def test_summary_markdown_has_the_method_table_the_cores_and_the_note():
    same = dict(cores=[0, 1], pinned=True, jobs=1, torch_threads=2, final_episodes=10)
    runs = [
        (_result("sac", 0, 1.5, 0.1, **same), _curve([False, True, True])),
        (_result("ppo", 0, 0.9, 0.3, **same), _curve([False, False, False])),
    ]
    text = bl.summary_markdown(runs, "a test machine", "nothing else ran")
    assert "| " + " | ".join(bl.METHOD_HEADERS) + " |" in text
    assert "| sac | 1 | 2000 | 2 | 1 | 1 | 1.5 | 0.1 |" in text
    assert "| ppo | 1 | – | – | 0 | – | 0.9 | 0.3 |" in text
    assert "What else ran: nothing else ran" in text and "2 torch threads a run" in text
    assert "over its 10 1000-step flat runs" in text


def test_report_only_rebuilds_an_old_folder(tmp_path: Path, capsys):
    """A folder of the script before PPO and the cores were recorded (no final_episodes,
    no cores, per-run summary.csv) still reports; the note is kept for the next call."""
    run = tmp_path / "runs" / "sac-s0"
    run.mkdir(parents=True)
    result = _result("sac", 0, 0.8, 0.5, eval_every=1000, process_wall_s=10.0)
    (run / bl.RESULT_FILE).write_text(json.dumps(result))
    header = ",".join(bl.CURVE_COLUMNS)
    lines = [f"sac,0,{1000 * i},{60.0 * i},{s},{n},{f},{w}" for i, s, n, f, w in [
        (1, 0.1, 100, True, False), (2, 1.0, 1000, False, True), (3, 1.0, 1000, False, True),
    ]]  # fmt: skip
    (run / "curve.csv").write_text("\n".join([header, *lines]) + "\n")
    (tmp_path / "summary.csv").write_text("method,seed,walk_step\nsac,0,2000\n")
    assert bl.main(["--out", str(tmp_path), "--report-only", "--note", "old folder"]) == 0
    text = (tmp_path / "summary.md").read_text()
    assert "| sac | 1 | 2000 | 2 | 1 | 1 | 0.8 | 0.5 |" in text
    assert "not recorded (runs of an earlier version" in text
    head = (tmp_path / "summary.csv").read_text().splitlines()[0]
    assert head == ",".join(bl.METHOD_COLUMNS)
    assert (tmp_path / "runs.csv").is_file() and (tmp_path / "curves.png").is_file()
    assert bl.main(["--out", str(tmp_path), "--report-only"]) == 0  # the note stays
    assert "What else ran: old folder" in (tmp_path / "summary.md").read_text()
    assert "What else ran: old folder" in capsys.readouterr().out
