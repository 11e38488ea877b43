"""Threshold grids (the paper's Table 6): the four tables decided again under every
combination of threshold values, nothing re-estimated; the input width of each setting,
as a table, and each setting's history layout."""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..fileio import atomic_write_csv, atomic_write_text
from ..layout import HistoryLayout
from ..outputs import markdown_table
from .conditions import THRESHOLD_KEYS, SelectionTables, decide

GRID_LAYOUT_DIR = "grid"
"""Where the selection report writes each grid row's layout (``OUT/grid/<tag>.json``)."""

GRID_COLUMNS = [*THRESHOLD_KEYS, "width", "kept", "dropped", "key", "max_length", "key_channels"]
"""The columns of the grid table, one row per threshold setting."""


def parse_grid(spec: str) -> dict[str, list[float]]:
    """Parse ``"theta_c=0.1,0.2,0.3;theta_d=0.5,0.8"`` (``c=…`` short names accepted)."""
    out: dict[str, list[str]] = {}
    for part in spec.replace(" ", "").split(";"):
        if not part:
            continue
        if "=" not in part:
            raise ValueError(f"grid item {part!r} is not NAME=v1,v2,...")
        name, values = part.split("=", 1)
        name = name.lower().replace("-", "_")
        if not name.startswith("theta_"):
            name = "theta_" + name.removeprefix("theta")
        out[name] = [v for v in values.split(",") if v]
    return checked_grid(out)


def checked_grid(grid: Mapping[str, Any]) -> dict[str, list[float]]:
    """``grid`` with known keys and finite numbers only, else a ValueError naming the item."""
    out: dict[str, list[float]] = {}
    for name, values in grid.items():
        if name not in THRESHOLD_KEYS:
            raise ValueError(f"unknown threshold {name!r} in grid; use {list(THRESHOLD_KEYS)}")
        try:
            if isinstance(values, (str, bytes)):
                raise TypeError
            out[name] = [float(v) for v in values]
        except (TypeError, ValueError):
            raise ValueError(f"grid values for {name} must be numbers, got {values!r}") from None
        if not out[name]:
            raise ValueError(f"grid item {name} has no values")
        if not all(math.isfinite(v) for v in out[name]):
            raise ValueError(f"grid values for {name} must be finite, got {values!r}")
    if not out:
        raise ValueError("empty threshold grid")
    return out


def default_grid(th: Mapping[str, float]) -> dict[str, list[float]]:
    """θ_c and θ_d at ½×, 1× and 2× the used values (the kind of sweep of Table 6)."""
    out = {}
    for key in ("theta_c", "theta_d"):
        v = float(th[key])
        vals = [v * 0.5, v, v * 2.0] if v > 0 else [v - 0.1, v, v + 0.1]
        out[key] = [round(x, 6) for x in vals]
    return out


def threshold_grid(
    tables: SelectionTables, base: Mapping[str, float], grid: Mapping[str, Sequence[float]]
) -> list[dict[str, Any]]:
    """One row per combination of ``grid`` values (other thresholds from ``base``)."""
    keys = [k for k in THRESHOLD_KEYS if k in grid]
    rows = []
    for combo in itertools.product(*(grid[k] for k in keys)):
        th = {k: float(base[k]) for k in THRESHOLD_KEYS}
        th.update(dict(zip(keys, combo, strict=True)))
        dec = decide(tables, th)
        lengths = dec.history_lengths
        rows.append(
            {
                **th,
                "width": dec.width,
                "kept": sum(1 for v in lengths.values() if v > 0),
                "dropped": len(dec.dropped_channels),
                "key": len(dec.key_channels),
                "max_length": max(lengths.values()),
                "key_channels": " ".join(dec.key_channels),
            }
        )
    return rows


def grid_tag(thresholds: Mapping[str, float]) -> str:
    """A short name of a threshold setting, e.g. ``a0.05-b0-c0.15-d0.5`` (a file name and
    a sweep ``--tag``)."""
    return "-".join(f"{key[-1]}{float(thresholds[key]):g}" for key in THRESHOLD_KEYS)


def write_grid_layouts(
    tables: SelectionTables, rows: Sequence[Mapping[str, Any]], out: Path
) -> list[str]:
    """The history layout of every grid row as ``out/<grid_tag>.json`` (what the paper's
    Table 6 trains, e.g. ``htssac sweep --layout out/<tag>.json --tag <tag>``)."""
    names = list(tables.channel_names)
    written = []
    for row in rows:
        th = {key: float(row[key]) for key in THRESHOLD_KEYS}
        lengths = decide(tables, th).history_lengths
        path = out / f"{grid_tag(th)}.json"
        atomic_write_text(path, HistoryLayout.from_lengths(names, lengths).to_json())
        written.append(path.name)
    return written


def write_grid_table(rows: Sequence[Mapping[str, Any]], out: Path, n_channels: int) -> None:
    """``threshold_grid.csv`` and ``threshold_grid.md`` (Table 6) in ``out``."""
    atomic_write_csv(out / "threshold_grid.csv", rows, GRID_COLUMNS)
    atomic_write_text(
        out / "threshold_grid.md",
        "Input width per threshold setting (paper Table 6); uniform 10-step history "
        f"would be {10 * n_channels}, no history {n_channels}.\n\n"
        + markdown_table(rows, GRID_COLUMNS),
    )
