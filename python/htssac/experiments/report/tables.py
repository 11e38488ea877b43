"""The report's tables: one row per run, final rewards per method, the per-terrain
evaluation tables, each method against a baseline, whether each walks, and input width
against reward; and their CSV files."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from htssac.fileio import atomic_write_csv

from .runs import RunInfo, algo_label
from .stats import difference_ci80, fmt_pm, mean_ci80, mean_std

PAPER_SPEED = {"HTS-SAC": 0.39, "SAC": 0.33, "TD-SAC": 0.34, "TD3": 0.24}
"""The paper's average speed over all terrains (m/s; DDPG and PPO did not converge)."""

PAPER_FINAL_REWARD = {"HTS-SAC": 923.99, "SAC": 885.32, "TD-SAC": 828.61}
"""The paper's final cumulative training rewards (Table 3)."""

TERRAIN_TABLES = (
    ("speed", "speed_mean", 3),
    ("yaw_mse", "yaw_mse", 5),
    ("fall_rate", "fall_rate", 2),
    ("peak_roll", "peak_roll", 2),
    ("peak_pitch", "peak_pitch", 2),
    ("y_deviation", "y_dev", 3),
    ("y_variance", "y_var", 4),
    ("energy", "energy", 0),
    ("energy_per_metre", "energy_per_m", 1),
)
"""The per-terrain tables (Fig. 10, Table 5, Figs. 17–19): (the table's name in
``report.json`` and as ``<name>.csv``, the evaluation column, decimals shown)."""

# evaluation column → (its name in the difference table's CSV, its header, decimals shown)
DIFFERENCE_COLUMNS = (
    ("speed_mean", "speed", "speed (m/s)", 2),
    ("fall_rate", "fall_rate", "fall rate", 2),
    ("energy_per_m", "energy_per_m", "energy per metre (J/m)", 0),
)

WIDTH_PANELS = (
    ("final", "final training return"),
    ("flat_speed", "flat speed (m/s)"),
    ("flat_fall_rate", "flat fall rate"),
)
"""Input width is set against these (``<key>_mean``/``_std`` of a width row, Table 6)."""

Rows = list[dict[str, Any]]


@dataclass
class ReportTables:
    """Every table of one report, as the rows its CSV files and ``report.json`` hold."""

    runs: Rows
    final_rewards: Rows
    per_terrain: dict[str, tuple[Rows, Rows]]  # TERRAIN_TABLES name → (shown, raw) rows
    differences: Rows
    walking: Rows
    input_width: Rows


def report_tables(
    runs: Sequence[RunInfo],
    groups: Mapping[str, list[RunInfo]],
    terrains: Sequence[str],
    baseline: str | None,
) -> ReportTables:
    """The tables of a report on ``runs`` (``groups``: them by method); the differences
    need evaluated terrains and a ``baseline``."""
    return ReportTables(
        runs=run_rows(runs),
        final_rewards=final_rows(groups),
        per_terrain={
            name: per_terrain(groups, terrains, column, digits)
            for name, column, digits in TERRAIN_TABLES
        },
        differences=difference_rows(groups, terrains, baseline) if terrains and baseline else [],
        walking=walking_rows(groups),
        input_width=width_rows(groups),
    )


def write_tables(out: Path, tables: ReportTables, terrains: Sequence[str]) -> None:
    """The tables' CSV files in ``out`` (the per-terrain ones where runs were evaluated)."""
    atomic_write_csv(out / "runs.csv", tables.runs, list(tables.runs[0].keys()))
    atomic_write_csv(
        out / "final_rewards.csv",
        tables.final_rewards,
        ["method", "runs", "n", "final_mean", "final_std", "best"],
    )
    if terrains:
        raw_cols = (
            ["method"] + [f"{t}_{s}" for t in terrains for s in ("mean", "std", "n")] + ["all_mean"]
        )
        for name, (_, raw) in tables.per_terrain.items():
            atomic_write_csv(out / f"{name}.csv", raw, raw_cols)
    if tables.differences:
        atomic_write_csv(out / "differences.csv", tables.differences, _difference_columns())
    atomic_write_csv(out / "walking.csv", tables.walking, list(tables.walking[0]))
    if tables.input_width:
        atomic_write_csv(
            out / "input_width.csv",
            tables.input_width,
            ["method", "width", "runs", "n"]
            + [f"{key}_{stat}" for key, _ in WIDTH_PANELS for stat in ("mean", "std")],
        )


def run_rows(runs: Sequence[RunInfo]) -> Rows:
    """One row per run, whatever its state: what, where and how far it trained."""
    return [
        {
            "run": run.name,
            "algo": run.label,
            "seed": run.seed,
            "train terrain": run.terrain,
            "state": run.state,
            "steps": run.step if run.step is not None else "–",
            "final return": run.final_return(),
            "wall time (s)": run.wall_time_s(),
            "trained on": run.trained_on,
            "evaluated on": ",".join(r.get("terrain", "") for r in run.eval_rows) or "–",
            "policy evaluated": run.evaluated,
            "path": str(run.path),
        }
        for run in runs
    ]


def final_rows(groups: Mapping[str, list[RunInfo]]) -> Rows:
    """Per method the final return over its runs (Table 3), beside the paper's."""
    rows = []
    for label, rs in groups.items():
        m, s, n = mean_std(r.final_return() for r in rs)
        best = max(
            (r.final_return() for r in rs if math.isfinite(r.final_return())), default=float("nan")
        )
        rows.append(
            {
                "method": label,
                "runs": len(rs),
                "final_mean": m,
                "final_std": s,
                "best": best,
                "n": n,
                "final return": fmt_pm(m, s, n, 2),
                "paper": f"{PAPER_FINAL_REWARD[label]:.2f}"
                if label in PAPER_FINAL_REWARD
                else None,
            }
        )
    return rows


def per_terrain(
    groups: Mapping[str, list[RunInfo]], terrains: Sequence[str], column: str, digits: int
) -> tuple[Rows, Rows]:
    """Per method an evaluation ``column`` on each terrain, mean ± std over seeds, and its
    mean over the terrains: the rows shown (``digits`` decimals) and the raw rows."""
    pretty, raw = [], []
    for label, rs in groups.items():
        prow: dict[str, Any] = {"method": label}
        rrow: dict[str, Any] = {"method": label}
        all_vals = []
        for terrain in terrains:
            vals = [r.eval_value(terrain, column) for r in rs]
            m, s, n = mean_std(vals)
            prow[terrain] = fmt_pm(m, s, n, digits)
            rrow[f"{terrain}_mean"], rrow[f"{terrain}_std"], rrow[f"{terrain}_n"] = m, s, n
            if n:
                all_vals.append(m)
        if column == "speed_mean":
            paper = PAPER_SPEED.get(label)
            prow["paper"] = f"{paper:.2f}" if paper is not None else "–"
        if all_vals:
            prow["all terrains"] = f"{float(np.mean(all_vals)):.{digits}f}"
            rrow["all_mean"] = float(np.mean(all_vals))
        else:
            prow["all terrains"] = "–"
            rrow["all_mean"] = float("nan")
        pretty.append(prow)
        raw.append(rrow)
    return pretty, raw


def choose_baseline(groups: Mapping[str, list[RunInfo]], baseline: str | None) -> str | None:
    """The method the others are compared with: ``baseline``, checked, or SAC if present."""
    if baseline is None:
        return "SAC" if "SAC" in groups and len(groups) > 1 else None
    if baseline not in groups:
        raise ValueError(
            f"baseline {baseline!r} is not a method of these runs; they hold: "
            + ", ".join(repr(label) for label in groups)
        )
    return baseline


def _difference_columns() -> list[str]:
    """The columns of ``differences.csv``."""
    stats = ("", "_baseline", "_diff", "_ci80_low", "_ci80_high")
    keys = [f"{key}{stat}" for _, key, _, _ in DIFFERENCE_COLUMNS for stat in stats]
    return ["method", "baseline", "terrain", "n", "n_baseline", *keys]


def difference_rows(
    groups: Mapping[str, list[RunInfo]], terrains: Sequence[str], baseline: str
) -> list[dict[str, Any]]:
    """Per other method and terrain: each :data:`DIFFERENCE_COLUMNS` mean, the baseline's,
    and their difference with Welch's 80% interval (:func:`difference_ci80`)."""
    rows = []
    base = groups[baseline]
    for label, runs in groups.items():
        if label == baseline:
            continue
        for terrain in terrains:
            row: dict[str, Any] = {"method": label, "baseline": baseline, "terrain": terrain}
            for column, key, _, _ in DIFFERENCE_COLUMNS:
                a = [r.eval_value(terrain, column) for r in runs]
                b = [r.eval_value(terrain, column) for r in base]
                (row[key], _, n), (row[f"{key}_baseline"], _, n_base) = mean_std(a), mean_std(b)
                if column == "speed_mean":  # the seeds evaluated on this terrain
                    row["n"], row["n_baseline"] = n, n_base
                diff, low, high = difference_ci80(a, b)
                row[f"{key}_diff"], row[f"{key}_ci80_low"] = diff, low
                row[f"{key}_ci80_high"] = high
            rows.append(row)
    return rows


def walking_rows(groups: Mapping[str, list[RunInfo]]) -> list[dict[str, Any]]:
    """Per method: flat speed and fall rate, means over its seeds evaluated on flat;
    whether it walks (:func:`htssac.evaluation.method_walks`; ``None`` without a flat
    evaluation); how many of its :meth:`RunInfo.timed` runs walked in a training
    evaluation, and their median time to walk.  The fall rate's 80% interval is over
    seeds (Student's t, clipped to [0, 1]; NaN with fewer than two seeds): how near the
    verdict is to its limit."""
    from htssac.evaluation import method_walks

    rows = []
    for label, rs in groups.items():
        speed, _, n_speed = mean_std(r.eval_value("flat", "speed_mean") for r in rs)
        falls = [f for f in (r.eval_value("flat", "fall_rate") for r in rs) if math.isfinite(f)]
        fall, _, n_fall = mean_std(falls)
        low = high = math.nan
        if n_fall >= 2:
            half = float(mean_ci80(np.array(falls))[1])
            low, high = max(0.0, fall - half), min(1.0, fall + half)
        firsts = np.array([w for w in (r.first_walk() for r in rs) if w is not None])
        rows.append(
            {
                "method": label,
                "runs": len(rs),
                "flat_n": min(n_speed, n_fall),
                "flat_speed": speed,
                "flat_fall_rate": fall,
                "flat_fall_rate_ci80_low": low,
                "flat_fall_rate_ci80_high": high,
                "walks": method_walks(speed, fall) if n_speed and n_fall else None,
                "timed_runs": sum(r.timed() for r in rs),
                "runs_walked_in_training": len(firsts),
                "walk_step_median": float(np.median(firsts[:, 0])) if len(firsts) else math.nan,
                "walk_min_median": float(np.median(firsts[:, 1])) / 60 if len(firsts) else math.nan,
            }
        )
    return rows


def width_rows(groups: Mapping[str, list[RunInfo]]) -> list[dict[str, Any]]:
    """Per method (the paper's Table 6): its input width, final return and flat speed
    and fall rate (mean ± sample std over seeds), ordered by width; ``[]`` unless the
    methods differ in width, when there is nothing to set against it.  A method whose
    runs disagree on their width lists each width and is left out of the figure."""
    widths = {
        label: sorted({r.input_width for r in rs if r.input_width is not None})
        for label, rs in groups.items()
    }
    if len({tuple(w) for w in widths.values() if w}) < 2:
        return []
    rows = []
    for label, rs in groups.items():
        if not widths[label]:
            continue
        final = mean_std(r.final_return() for r in rs)
        speed = mean_std(r.eval_value("flat", "speed_mean") for r in rs)
        fall = mean_std(r.eval_value("flat", "fall_rate") for r in rs)
        rows.append(
            {
                "method": label,
                "algo": algo_label(rs[0].algo),
                "input width": ", ".join(map(str, widths[label])),
                "width": widths[label][0] if len(widths[label]) == 1 else math.nan,
                "runs": len(rs),
                "final return": fmt_pm(*final, 1),
                "flat speed (m/s)": fmt_pm(*speed, 3),
                "flat fall rate": fmt_pm(*fall, 2),
                "final_mean": final[0],
                "final_std": final[1],
                "flat_speed_mean": speed[0],
                "flat_speed_std": speed[1],
                "flat_fall_rate_mean": fall[0],
                "flat_fall_rate_std": fall[1],
                "n": final[2],
            }
        )
    order = {label: i for i, label in enumerate(groups)}  # the report's method order
    return sorted(rows, key=lambda row: (widths[row["method"]][0], order[row["method"]]))
