"""Per-episode metrics (:meth:`htssac.rollout.Trace.metrics`, which defines them) → the
per-terrain summary, its tables, and whether a method walks.

A terrain's summary is the mean over its episodes of each run's metric, with:

* ``speed_mean``, ``speed_std`` (m/s, over the full runs) and ``fall_rate`` (the
  fraction of runs that fell);
* ``energy_per_m`` (J/m, the cost of transport: all runs' energy over all runs' forward
  distance; NaN below :data:`MIN_TRANSPORT_DISTANCE` a run);
* ``fall_x_mean`` and ``fall_causes``: the mean forward distance at a fall, and how the
  runs fell (``"pitch 6, height 2"``); ``falls_after_edge``: how many of the falls came
  within :data:`~htssac.rollout.EDGE_FALL_WINDOW_S` of a foot on an edge (a step's riser
  or nose), against ``after_edge_share`` (the share of the time that soon after one: the
  falls a random moment would give).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from htssac.outputs import markdown_table
from htssac.rollout import WALK_SPEED

from .plots import ROLLOUT_GIF, SPEED_BY_TERRAIN, SPEED_CURVES, TRACE_PLOTS

MIN_TRANSPORT_DISTANCE = 0.1
"""m a run below which no energy per metre (cost of transport) is given."""

MAX_WALKING_FALL_RATE = 0.2
"""The largest flat fall rate, mean over a method's seeds, at which the method walks
(issue 14: >= :data:`~htssac.rollout.WALK_SPEED` m/s and at most 20 % of the runs fall)."""


def method_walks(mean_speed: float, mean_fall_rate: float) -> bool:
    """Whether a method walks on a terrain by its seeds' mean speed and mean fall rate
    (a mean of fall rates that are exactly 20 % each counts as 20 %, not 20.000...04 %)."""
    fall_rate = round(float(mean_fall_rate), 9)
    return float(mean_speed) >= WALK_SPEED and fall_rate <= MAX_WALKING_FALL_RATE


SUMMARY_COLUMNS = [
    "terrain",
    "episodes",
    "steps",
    "speed_mean",
    "speed_std",
    "distance_mean",
    "fall_rate",
    "steps_survived_mean",
    "speed_until_end_mean",
    "yaw_mse",
    "roll_mse",
    "pitch_mse",
    "peak_roll",
    "peak_pitch",
    "y_dev",
    "y_dev_final",
    "y_var",
    "energy",
    "power",
    "energy_per_m",
    "return_mean",
    "body_contact_share",
    "edge_contact_share",
    "after_edge_share",
    "fall_x_mean",
    "fall_causes",
    "falls_after_edge",
]
"""The columns of ``summary.csv``, one row per terrain."""

EPISODE_COLUMNS = [
    "terrain",
    "episode",
    "steps",
    "steps_survived",
    "fell",
    "distance",
    "speed",
    "speed_until_end",
    "yaw_mse",
    "roll_mse",
    "pitch_mse",
    "peak_roll",
    "peak_pitch",
    "y_dev",
    "y_dev_final",
    "y_var",
    "energy",
    "power",
    "return",
    "body_contact_share",
    "edge_contact_share",
    "after_edge_share",
    "fall_x",
    "fall_cause",
    "fall_after_edge",
]
"""The columns of ``episodes.csv``, one row per run."""


def summarize(terrain: str, rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Mean over episodes of one terrain (``fall_rate`` = fraction of falls)."""

    def mean(key: str) -> float:
        return float(np.mean([float(r[key]) for r in rows]))

    speeds = [float(r["speed"]) for r in rows]
    distance = sum(float(r["distance"]) for r in rows)
    return {
        "terrain": terrain,
        "episodes": len(rows),
        "steps": int(rows[0]["steps"]),
        "speed_mean": float(np.mean(speeds)),
        "speed_std": float(np.std(speeds, ddof=1)) if len(rows) > 1 else 0.0,
        "distance_mean": mean("distance"),
        "fall_rate": float(np.mean([bool(r["fell"]) for r in rows])),
        "steps_survived_mean": mean("steps_survived"),
        "speed_until_end_mean": mean("speed_until_end"),
        "yaw_mse": mean("yaw_mse"),
        "roll_mse": mean("roll_mse"),
        "pitch_mse": mean("pitch_mse"),
        "peak_roll": mean("peak_roll"),
        "peak_pitch": mean("peak_pitch"),
        "y_dev": mean("y_dev"),
        "y_dev_final": mean("y_dev_final"),
        "y_var": mean("y_var"),
        "energy": mean("energy"),
        "power": mean("power"),
        # J per metre forward; undefined for a robot that went nowhere (< 0.1 m a run)
        "energy_per_m": sum(float(r["energy"]) for r in rows) / distance
        if distance >= MIN_TRANSPORT_DISTANCE * len(rows)
        else math.nan,
        "return_mean": mean("return"),
        **{
            share: mean(share) if all(share in r for r in rows) else math.nan
            for share in ("body_contact_share", "edge_contact_share", "after_edge_share")
        },
        **_falls(rows),
    }


def _falls(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Where along the course (mean forward distance at the fall) and how (``"pitch 6,
    height 2"``) a terrain's runs fell; NaN and ``""`` without falls."""
    fell = [r for r in rows if bool(r["fell"]) and r.get("fall_cause")]
    causes = Counter(str(r["fall_cause"]) for r in fell)
    return {
        "fall_x_mean": float(np.mean([float(r["fall_x"]) for r in fell])) if fell else math.nan,
        "fall_causes": ", ".join(f"{c} {n}" for c, n in causes.most_common()),
        "falls_after_edge": sum(bool(r.get("fall_after_edge")) for r in fell),
    }


_MARKDOWN_COLUMNS = (
    "terrain", "speed_mean", "speed_std", "fall_rate", "steps_survived_mean", "yaw_mse",
    "y_dev", "y_var", "energy", "return_mean",
)  # fmt: skip
"""The summary columns that ``summary.md``'s table shows (``summary.csv`` has them all)."""


def summary_markdown(
    result: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], terrains: Sequence[str], out: Path
) -> str:
    """``summary.md`` of an evaluation ``result`` written into ``out``: the settings, the
    overview plots, the table of ``rows`` and each terrain's plots (and GIF, if written)."""
    title = result.get("run") or "policy"
    md = [f"# Evaluation of {title}\n\n"]
    if result.get("algo"):
        md.append(f"Algorithm {result['algo']}. ")
    md.append(
        f"{result['episodes']} episode(s) of {result['steps']} control steps per terrain "
        f"(dt = {result['dt']} s). Speed = forward distance / (steps × dt), also after a fall. "
        f"Average speed over the terrains: {result['speed_all_terrains']:.3f} m/s.\n\n"
    )
    if result.get("terrain_params"):
        sizes = "; ".join(
            f"{terrain}: " + ", ".join(f"{name} = {value}" for name, value in params.items())
            for terrain, params in result["terrain_params"].items()
        )
        md.append(f"Terrain sizes other than the evaluation's: {sizes}.\n\n")
    md.append(f"![speed per terrain]({SPEED_BY_TERRAIN})\n\n![speed curves]({SPEED_CURVES})\n\n")
    md.append(markdown_table(rows, list(_MARKDOWN_COLUMNS)))
    for terrain in terrains:
        md.append(f"\n## {terrain}\n\n")
        for png in TRACE_PLOTS:
            md.append(f"![{terrain} {png}]({terrain}/{png}.png)\n")
        if (out / terrain / ROLLOUT_GIF).exists():
            md.append(f"![{terrain} rollout]({terrain}/{ROLLOUT_GIF})\n")
    return "".join(md)


RECHECK_DIGITS = 6
"""Significant digits to which a re-run evaluation must equal the stored one (the
tables print 2 to 4)."""


def summary_differences(
    stored: Sequence[Mapping[str, Any]], new: Sequence[Mapping[str, Any]]
) -> list[str]:
    """The summary numbers (per terrain) that differ to :data:`RECHECK_DIGITS` digits."""

    def same(a: Any, b: Any) -> bool:
        if isinstance(a, str) or isinstance(b, str):  # e.g. fall_causes
            return str(a) == str(b)
        a, b = (math.nan if v is None else float(v) for v in (a, b))  # JSON keeps NaN as null
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return f"{a:.{RECHECK_DIGITS}g}" == f"{b:.{RECHECK_DIGITS}g}"

    old_rows = {r["terrain"]: r for r in stored}
    out = []
    for row in new:
        old = old_rows.get(row["terrain"])
        if old is None:
            out.append(f"{row['terrain']}: not in the stored evaluation")
            continue
        for key, value in row.items():
            if key == "terrain" or key not in old:  # a column added since it was stored
                continue
            if not same(old[key], value):
                out.append(f"{row['terrain']} {key}: stored {old[key]}, now {value}")
    return out
