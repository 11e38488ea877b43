"""Cross-run report from synthetic run folders (no training needed)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from htssac.evaluation import Trace
from htssac.experiments.report import compare_runs, read_run
from htssac.experiments.report.runs import algo_label, machines_label
from htssac.experiments.report.stats import mean_ci80
from htssac.fileio import atomic_write_bytes, atomic_write_csv, atomic_write_json
from htssac.layout import HistoryLayout

TERRAINS = ("flat", "slope", "stairs", "rough")


def fake_run(root, algo, seed, final, speed, state="finished", with_eval=True):
    run = root / f"{algo}-flat-s{seed}"
    run.mkdir(parents=True)
    atomic_write_json(
        run / "config.json", {"algo": algo, "seed": seed, "terrain": "flat", "total_steps": 1000}
    )
    atomic_write_json(run / "status.json", {"state": state, "step": 1000, "total_steps": 1000})
    rows = [
        {
            "epoch": e,
            "step": 100 * e,
            "wall_time_s": 2.0 * e,
            "train_return": final * e / 10 - 1,
            "eval_return": final * e / 10,
        }
        for e in range(1, 11)
    ]
    atomic_write_csv(
        run / "metrics.csv", rows, ["epoch", "step", "wall_time_s", "train_return", "eval_return"]
    )
    if with_eval:
        ev = [
            {
                "terrain": t,
                "speed_mean": speed + 0.01 * i,
                "yaw_mse": 0.001 * (i + 1),
                "fall_rate": 0.0,
                "energy": 500.0 + seed,
                "energy_per_m": 40.0 + seed,
            }
            for i, t in enumerate(TERRAINS)
        ]
        atomic_write_csv(run / "eval" / "summary.csv", ev, list(ev[0]))
        meta = {"terrains": list(TERRAINS), "checkpoint": "best", "checkpoint_step": 700}
        atomic_write_json(run / "eval" / "eval.json", meta)
    return run


def test_mean_ci80():
    vals = np.array([[1.0, 2.0], [3.0, 2.0], [5.0, 2.0]])
    mean, half = mean_ci80(vals)
    assert mean.tolist() == [3.0, 2.0]
    assert half[0] == pytest.approx(1.8856 * 2.0 / math.sqrt(3), rel=1e-4)  # t_{0.9, 2}
    assert half[1] == 0.0
    assert mean_ci80(np.array([[4.0]]))[1].tolist() == [0.0]


def test_algo_label():
    assert algo_label("hts-sac") == algo_label("hts_sac") == "HTS-SAC"
    assert algo_label("td-sac") == "TD-SAC" and algo_label("foo") == "FOO"


def test_compare_runs(tmp_path):
    runs = [fake_run(tmp_path, "hts-sac", s, 900 + 10 * s, 0.40) for s in range(3)]
    runs += [fake_run(tmp_path, "sac", s, 880 + 10 * s, 0.30) for s in range(3)]
    runs.append(fake_run(tmp_path, "td3", 0, 100, 0.2, state="failed", with_eval=False))
    out = tmp_path / "report"
    data = compare_runs(runs, out)
    for name in [
        "report.md",
        "report.html",
        "report.json",
        "runs.csv",
        "final_rewards.csv",
        "speed.csv",
        "yaw_mse.csv",
        "fall_rate.csv",
        "energy.csv",
        "energy_per_metre.csv",
        "reward_curves.png",
        "speed_per_terrain.png",
        "energy_per_terrain.png",
    ]:
        assert (out / name).is_file(), name
    md = (out / "report.md").read_text()
    for run in runs:
        assert run.name in md
    assert "![reward curves](reward_curves.png)" in md and "Table 3" in md and "Table 5" in md
    assert "Failed runs" in md and "best (step 700)" in md
    final = {r["method"]: r for r in data["final_rewards"]}
    assert final["HTS-SAC"]["final_mean"] == pytest.approx(910.0)
    assert final["SAC"]["final_std"] == pytest.approx(10.0)
    assert final["HTS-SAC"]["runs"] == 3 and final["TD3"]["runs"] == 1
    with (out / "speed.csv").open() as fh:
        speed = {r["method"]: r for r in csv.DictReader(fh)}
    assert float(speed["HTS-SAC"]["flat_mean"]) == pytest.approx(0.40)
    assert float(speed["SAC"]["all_mean"]) == pytest.approx(0.315)
    assert "0.400" in md  # speed table, formatted
    cot = {r["method"]: r for r in data["energy_per_metre"]}
    assert cot["SAC"]["flat_mean"] == pytest.approx(41.0) and "41.0 ± 1.0" in md
    assert "![energy per terrain](energy_per_terrain.png)" in md
    assert json.loads((out / "report.json").read_text())["terrains"] == list(TERRAINS)
    assert "<table>" in (out / "report.html").read_text()


def test_read_run_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_run(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError):
        read_run(tmp_path / "empty")
    with pytest.raises(ValueError):
        compare_runs([], tmp_path / "out")


@pytest.mark.parametrize(
    "name, content, match",
    [
        ("config.json", "{not json", "config.json is not valid JSON"),
        ("config.json", "[1, 2]", "config.json is not a JSON object"),
        ("config.json", '{"seed": "x"}', "config.json: seed must be a whole number"),
        ("status.json", '{"step": 1.5}', "status.json: step must be a whole number"),
        ("status.json", b"\xff\xfe\x00", "status.json is not valid JSON"),
        ("metrics.csv", b"step,ret\n\xff\xff\n", "metrics.csv is not a readable CSV"),
        ("layout.json", '{"width": 3}', "layout.json: layout JSON has no 'history_lengths'"),
    ],
)
def test_a_damaged_run_file_is_named(tmp_path, name, content, match):
    run = tmp_path / "sac-flat-s0"
    run.mkdir()
    (run / "config.json").write_text('{"algo": "sac", "seed": 0}')
    (run / "metrics.csv").write_text("step,ret\n1,2\n")
    target = run / name
    target.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(ValueError, match=match):
        read_run(run)


def test_compare_paths_skip_files_of_a_sweep_glob(tmp_path) -> None:
    """``htssac compare sweep/*`` matches the sweep's own files too: they are skipped."""
    from htssac.commands.compare import expand_run_dirs

    run = tmp_path / "sac-flat-s0"
    run.mkdir()
    (run / "config.json").write_text("{}")
    (tmp_path / "sweep.json").write_text("{}")
    assert expand_run_dirs([str(run), str(tmp_path / "sweep.json")]) == [run]
    with pytest.raises(ValueError):
        expand_run_dirs([str(tmp_path / "sweep.json")])
    with pytest.raises(FileNotFoundError):
        expand_run_dirs([str(tmp_path / "missing")])


@pytest.mark.parametrize(
    "df, quantile",  # Student's t table, one-sided 0.90
    [(1, 3.078), (2, 1.886), (5, 1.476), (11, 1.363), (13, 1.350), (25, 1.316), (40, 1.303)],
)
def test_t90_matches_the_t_table_between_its_usual_rows(df, quantile):
    from htssac.experiments.report.stats import t90

    assert t90(df) == pytest.approx(quantile, abs=1e-3)
    assert math.isnan(t90(0))


def test_difference_ci80_is_welchs_interval():
    from htssac.experiments.report.stats import difference_ci80, t90

    a, b = [1.0, 2.0, 3.0], [0.0, 0.5, 1.0, 1.5]
    diff, low, high = difference_ci80(a, b)
    va, vb = np.var(a, ddof=1) / 3, np.var(b, ddof=1) / 4
    df = (va + vb) ** 2 / (va**2 / 2 + vb**2 / 3)
    half = t90(int(df)) * math.sqrt(va + vb)
    assert diff == pytest.approx(1.25)
    assert (low, high) == pytest.approx((1.25 - half, 1.25 + half))
    assert difference_ci80([1.0, float("nan"), 1.0], [0.5, 0.5]) == (0.5, 0.5, 0.5)
    one_seed = difference_ci80([1.0], [0.2, 0.4])
    assert one_seed[0] == pytest.approx(0.7) and math.isnan(one_seed[1])
    assert all(math.isnan(v) for v in difference_ci80([], [1.0]))


def test_compare_states_hts_sac_minus_sac_per_terrain(tmp_path):
    runs = [fake_run(tmp_path, "hts-sac", s, 900, 0.40 + 0.02 * s) for s in range(3)]
    runs += [fake_run(tmp_path, "sac", s, 880, 0.30 + 0.04 * s) for s in range(2)]
    data = compare_runs(runs, tmp_path / "report")
    assert data["baseline"] == "SAC"
    flat = next(r for r in data["differences"] if r["terrain"] == "flat")
    assert (flat["method"], flat["baseline"]) == ("HTS-SAC", "SAC")
    assert flat["speed_diff"] == pytest.approx(0.42 - 0.32)
    assert flat["speed_ci80_low"] < flat["speed_diff"] < flat["speed_ci80_high"]
    assert (flat["n"], flat["n_baseline"]) == (3, 2)
    # energy per metre is 40 + seed: means 41 and 40.5
    assert flat["energy_per_m_diff"] == pytest.approx(0.5)
    assert flat["fall_rate_diff"] == 0.0
    md = (tmp_path / "report" / "report.md").read_text()
    assert "## Each method − SAC, per terrain" in md and "80% interval" in md
    assert "| HTS-SAC | flat | 3 vs 2 | +0.10 [" in md
    with open(tmp_path / "report" / "differences.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == len(TERRAINS)
    # a report without a second method has no such section
    alone = compare_runs(runs[:3], tmp_path / "only-hts")
    assert alone["differences"] == [] and alone["baseline"] is None
    assert "Each method −" not in (tmp_path / "only-hts" / "report.md").read_text()


def test_compare_takes_any_method_as_the_baseline(tmp_path, capsys):
    def variant(tag, seed, speed):
        run = fake_run(tmp_path / tag, "td-sac", seed, 800, speed)
        atomic_write_json(run / "run.json", {"tag": tag})
        return run

    runs = [variant("h128", s, 1.0 + 0.1 * s) for s in range(2)]
    runs += [variant("h256", s, 0.5 + 0.1 * s) for s in range(2)]
    runs += [variant("h512", 0, 0.2)]
    data = compare_runs(runs, tmp_path / "report", baseline="TD-SAC h256")
    rows = {(r["method"], r["terrain"]): r for r in data["differences"]}
    assert {method for method, _ in rows} == {"TD-SAC h128", "TD-SAC h512"}
    assert rows["TD-SAC h128", "flat"]["speed_diff"] == pytest.approx(0.5)
    one_seed = rows["TD-SAC h512", "flat"]
    assert one_seed["speed_diff"] == pytest.approx(0.2 - 0.55)
    assert math.isnan(one_seed["speed_ci80_low"])  # one seed a side: no interval
    md = (tmp_path / "report" / "report.md").read_text()
    assert "## Each method − TD-SAC h256, per terrain" in md
    assert "| TD-SAC h512 | flat | 1 vs 2 | -0.35 |" in md
    with pytest.raises(ValueError, match=r"baseline 'TD-SAC' is not a method.*'TD-SAC h256'"):
        compare_runs(runs, tmp_path / "bad", baseline="TD-SAC")
    assert not (tmp_path / "bad").exists()  # refused before anything is written

    from htssac import cli

    rep = tmp_path / "cli"
    assert (
        cli.main(["compare", *map(str, runs), "--out", str(rep), "--baseline", "TD-SAC h128"]) == 0
    )
    assert json.loads((rep / "report.json").read_text())["baseline"] == "TD-SAC h128"
    assert cli.main(["compare", *map(str, runs), "--out", str(rep), "--baseline", "SAC"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "baseline 'SAC' is not a method" in err


def _edit_csv(path, edit):
    """Rewrite the CSV file ``path`` after ``edit(rows)`` has changed its rows in place."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    edit(rows)
    atomic_write_csv(path, rows, list(rows[0]))


def _set_flat(run, fall_rate, first_walk_epoch=None):
    """Give a fake run a flat fall rate, 1000-step training evaluations and walk_rate > 0
    from ``first_walk_epoch`` on."""
    config = json.loads((run / "config.json").read_text())
    atomic_write_json(run / "config.json", {**config, "eval_steps": 1000})
    _edit_csv(run / "eval" / "summary.csv", lambda rows: rows[0].update(fall_rate=fall_rate))

    def walk_rates(metrics):
        for row in metrics:
            walked = first_walk_epoch is not None and int(row["epoch"]) >= first_walk_epoch
            row["walk_rate"] = 0.4 if walked else 0.0

    _edit_csv(run / "metrics.csv", walk_rates)


def test_report_says_whether_each_method_walks_and_how_soon(tmp_path):
    # HTS-SAC: 0.5 m/s, falls 0.1 and 0.3 (mean 0.2: walks); SAC: falls 0.3 and 0.5 (no);
    # TD3: never falls but 0.39 m/s on flat (no); PPO: no flat evaluation.
    hts = [fake_run(tmp_path, "hts-sac", s, 900, 0.5) for s in range(2)]
    sac = [fake_run(tmp_path, "sac", s, 900, 0.5) for s in range(2)]
    td3 = fake_run(tmp_path, "td3", 0, 900, 0.39)
    ppo = fake_run(tmp_path, "ppo", 0, 900, 0.5, with_eval=False)
    _set_flat(td3, 0.0)
    _set_flat(hts[0], 0.1, first_walk_epoch=3)  # step 300 at 6 s
    _set_flat(hts[1], 0.3, first_walk_epoch=6)  # step 600 at 12 s
    _set_flat(sac[0], 0.3, first_walk_epoch=2)
    _set_flat(sac[1], 0.5)  # never walked in training
    data = compare_runs([*hts, *sac, td3, ppo], tmp_path / "report")
    walking = {row["method"]: row for row in data["walking"]}
    assert walking["HTS-SAC"]["walks"] is True
    assert walking["HTS-SAC"]["flat_fall_rate"] == pytest.approx(0.2)
    # over seeds 0.1 and 0.3: 0.2 ± t(0.9; 1 df) · 0.1 = 0.2 ± 0.308, clipped at 0
    assert walking["HTS-SAC"]["flat_fall_rate_ci80_low"] == 0.0
    assert walking["HTS-SAC"]["flat_fall_rate_ci80_high"] == pytest.approx(0.508, abs=1e-3)
    assert math.isnan(walking["TD3"]["flat_fall_rate_ci80_low"])  # one seed: no interval
    assert walking["HTS-SAC"]["runs_walked_in_training"] == 2
    assert walking["HTS-SAC"]["walk_step_median"] == 450
    assert walking["HTS-SAC"]["walk_min_median"] == pytest.approx(9.0 / 60)
    assert walking["SAC"]["walks"] is False
    assert walking["SAC"]["runs_walked_in_training"] == 1
    assert walking["SAC"]["walk_step_median"] == 200
    assert walking["TD3"]["walks"] is False
    assert walking["PPO"]["walks"] is None
    assert math.isnan(walking["PPO"]["walk_step_median"])
    md = (tmp_path / "report" / "report.md").read_text()
    assert "| HTS-SAC | 2 | 0.500 | 0.20 | [0.00, 0.51] | yes | 2 of 2 | 450 | 0.1 |" in md
    assert "| TD3 | 1 | 0.390 | 0.00 | – | no |" in md
    assert "| PPO | 0 | – | – | – | – | 0 of 0 | – | – |" in md
    with open(tmp_path / "report" / "walking.csv", newline="") as fh:
        assert [row["method"] for row in csv.DictReader(fh)] == ["HTS-SAC", "SAC", "TD3", "PPO"]


def test_walking_verdict_at_exactly_the_fall_limit_and_untimed_runs(tmp_path):
    # three seeds that each fell in 2 of 10 runs: the mean is 0.2 (not 0.20000000000000004)
    runs = [fake_run(tmp_path, "sac", s, 900, 0.5) for s in range(3)]
    for run in runs:
        _set_flat(run, 0.2, first_walk_epoch=2)
    # not timed: trained on slope; 300-step training evaluations; no walk_rate column
    slope = fake_run(tmp_path / "slope", "sac", 7, 900, 0.5)
    _set_flat(slope, 0.2, first_walk_epoch=1)
    config = json.loads((slope / "config.json").read_text())
    atomic_write_json(slope / "config.json", {**config, "terrain": "slope"})
    short = fake_run(tmp_path / "short", "sac", 8, 900, 0.5)
    _set_flat(short, 0.2, first_walk_epoch=1)
    config = json.loads((short / "config.json").read_text())
    atomic_write_json(short / "config.json", {**config, "eval_steps": 300})
    old = fake_run(tmp_path / "old", "sac", 9, 900, 0.5)
    _set_flat(old, 0.2)
    _edit_csv(old / "metrics.csv", lambda rows: [row.pop("walk_rate") for row in rows])
    data = compare_runs([*runs, slope, short, old], tmp_path / "report")
    (row,) = data["walking"]
    assert row["walks"] is True and row["flat_n"] == 6
    assert row["timed_runs"] == 3 and row["runs_walked_in_training"] == 3
    assert row["walk_step_median"] == 200


def _store_trace(run, terrain, fell):
    """Episode 0 of ``run`` on ``terrain``: 200 steps forward, a trot-like contact pattern."""
    n = 201
    pos = np.zeros((n, 3))
    pos[:, 0] = np.linspace(0.0, 1.0, n)
    pos[:, 1] = 0.05 * np.sin(np.linspace(0.0, 6.0, n))
    rpy = np.zeros((n, 3))
    rpy[:, 2] = 0.1 * np.sin(np.linspace(0.0, 3.0, n))
    contacts = np.zeros((n, 4), bool)
    contacts[(np.arange(n) // 10) % 2 == 0] = [True, False, False, True]
    z = np.zeros((n, 12))
    trace = Trace(terrain, 0, 200, 0.01, pos, np.zeros((n, 3)), rpy, contacts, z, z, z,
                  np.zeros(n), np.zeros(n), fell)  # fmt: skip
    atomic_write_bytes(run / "eval" / terrain / "trace_ep0.npz", trace.to_npz_bytes())


def test_report_draws_paths_and_gait_from_stored_traces(tmp_path):
    runs = [fake_run(tmp_path, "hts-sac", s, 900, 0.4) for s in range(2)]
    runs.append(fake_run(tmp_path, "sac", 0, 880, 0.3))
    for run in runs[:2]:
        _store_trace(run, "flat", fell=False)
        _store_trace(run, "slope", fell=True)
    out = tmp_path / "report"
    compare_runs(runs, out)
    md = (out / "report.md").read_text()
    for name in ("stability_per_terrain.png", "trajectories.png", "gait_flat.png"):
        assert (out / name).stat().st_size > 0, name
        assert f"]({name})" in md, name
    assert "(Figs. 11–13)" in md and "(Fig. 14)" in md

    bare = tmp_path / "bare"  # no run has a trace: no path or gait figure is claimed
    compare_runs([fake_run(bare, "sac", 1, 880, 0.3)], bare / "report")
    md = (bare / "report" / "report.md").read_text()
    assert "stability_per_terrain.png" in md
    assert "trajectories.png" not in md and "gait_flat.png" not in md
    assert not any(
        (bare / "report" / name).exists() for name in ("trajectories.png", "gait_flat.png")
    )


def test_report_draws_learning_to_walk_for_timed_runs_only(tmp_path):
    runs = [fake_run(tmp_path, "hts-sac", s, 900, 0.5) for s in range(2)]
    for seed, run in enumerate(runs):
        _set_flat(run, 0.1, first_walk_epoch=4 + seed)
        _edit_csv(
            run / "metrics.csv",
            lambda rows: [row.update(eval_speed=0.1 * int(row["epoch"])) for row in rows],
        )
    untimed = fake_run(tmp_path / "untimed", "sac", 0, 880, 0.3)  # no walk_rate column
    data = compare_runs([*runs, untimed], tmp_path / "report")
    md = (tmp_path / "report" / "report.md").read_text()
    assert (tmp_path / "report" / "walking_curves.png").stat().st_size > 0
    assert "![learning to walk](walking_curves.png)" in md
    assert data["walking"][0]["runs_walked_in_training"] == 2
    assert read_run(runs[0]).series("eval_speed")[1].tolist() == pytest.approx(
        [0.1 * e for e in range(1, 11)]
    )

    alone = tmp_path / "alone"  # nothing timed: no figure is claimed
    compare_runs([fake_run(alone, "sac", 1, 880, 0.3)], alone / "report")
    assert "walking_curves.png" not in (alone / "report" / "report.md").read_text()
    assert not (alone / "report" / "walking_curves.png").exists()


def test_report_gives_peak_tilt_per_terrain_where_evaluated(tmp_path):
    new = [fake_run(tmp_path, "hts-sac", s, 900, 0.5) for s in range(2)]
    old = fake_run(tmp_path, "sac", 0, 880, 0.3)  # evaluated before the peak columns
    for seed, run in enumerate(new):
        peaks = {"peak_roll": 0.3 + 0.1 * seed, "peak_pitch": 0.5}
        _edit_csv(
            run / "eval" / "summary.csv",
            lambda rows, peaks=peaks: [row.update(peaks) for row in rows],
        )
    data = compare_runs([*new, old], tmp_path / "report")
    roll = {row["method"]: row for row in data["peak_roll"]}
    assert roll["HTS-SAC"]["flat_mean"] == pytest.approx(0.35)
    assert roll["HTS-SAC"]["flat_n"] == 2 and roll["SAC"]["flat_n"] == 0
    md = (tmp_path / "report" / "report.md").read_text()
    assert "## Peak roll and peak pitch per terrain, rad" in md
    assert "| HTS-SAC | 0.35 ± 0.07 |" in md and "| SAC | – |" in md
    assert "| HTS-SAC | 0.50 ± 0.00 |" in md
    with open(tmp_path / "report" / "peak_pitch.csv", newline="") as fh:
        assert float(next(csv.DictReader(fh))["rough_mean"]) == pytest.approx(0.5)


def test_the_runs_table_names_the_machines_each_run_trained_on(tmp_path):
    moved = fake_run(tmp_path, "sac", 0, 900, 0.4)
    xeon = {"cpu": "Intel Xeon @ 2.00GHz", "logical_cpus": 2, "gpu": None}
    epyc = {"cpu": "AMD EPYC", "logical_cpus": 2, "gpu": None}
    sessions = [{"step": 0, **xeon}, {"step": 500, **epyc}, {"step": 800, **epyc}]
    atomic_write_json(moved / "machines.json", sessions)
    older = fake_run(tmp_path, "sac", 1, 900, 0.4)  # trained before machines were recorded
    compare_runs([moved, older], tmp_path / "report")
    with (tmp_path / "report" / "runs.csv").open() as fh:
        trained_on = {r["run"]: r["trained on"] for r in csv.DictReader(fh)}
    assert trained_on == {
        "sac-flat-s0": "Intel Xeon @ 2.00GHz, 2 CPUs + AMD EPYC, 2 CPUs (2 sessions)",
        "sac-flat-s1": "–",
    }
    gpu = {"cpu": "AMD EPYC", "logical_cpus": 16, "gpu": "NVIDIA H100"}
    assert machines_label([gpu]) == "NVIDIA H100 (AMD EPYC, 16 CPUs)"


def _with_layout(run, tag, lengths):
    """Give a fake run a sweep tag and a layout of the given history lengths."""
    atomic_write_json(run / "run.json", {"tag": tag})
    HistoryLayout.from_lengths(list(lengths), lengths).to_json(run / "layout.json")
    return run


def test_report_sets_input_width_against_reward_and_speed(tmp_path):
    """Table 6: one row per variant with its width, ordered by width, and a figure; a
    report whose methods share one width has no such section."""
    wide = {"a": 4, "b": 2, "c": 1}
    runs = [
        _with_layout(fake_run(tmp_path / "w", "hts-sac", s, 900 + 10 * s, 0.5), "wide", wide)
        for s in range(2)
    ]
    narrow = {"a": 1, "b": 1, "c": 1}
    runs += [
        _with_layout(fake_run(tmp_path / "n", "hts-sac", s, 700 + 10 * s, 0.3), "narrow", narrow)
        for s in range(2)
    ]
    data = compare_runs(runs, tmp_path / "report")
    rows = data["input_width"]
    assert [(r["method"], r["width"]) for r in rows] == [
        ("HTS-SAC narrow", 3),
        ("HTS-SAC wide", 7),
    ]
    assert rows[1]["final_mean"] == pytest.approx(905.0)
    assert rows[1]["flat_speed_mean"] == pytest.approx(0.5)
    md = (tmp_path / "report" / "report.md").read_text()
    assert "Input width against reward and speed (Table 6)" in md
    assert "![input width](input_width.png)" in md
    assert (tmp_path / "report" / "input_width.png").is_file()
    with (tmp_path / "report" / "input_width.csv").open() as fh:
        assert [r["width"] for r in csv.DictReader(fh)] == ["3", "7"]

    same = compare_runs(runs[:2], tmp_path / "same")
    assert same["input_width"] == []
    assert "Table 6" not in (tmp_path / "same" / "report.md").read_text()
