"""Selection glue: replay buffer → knnmi's four conditions → report, grid table, layout.

:func:`run_selection` loads a replay ``.npz`` (docs/design.md format), runs
:func:`htssac.knnmi.select` on the raw channels and the reward, and writes into one folder:

* ``selection.json`` – the full selection (knnmi's JSON; also a layout file),
* ``layout.json`` – the derived :class:`~htssac.layout.HistoryLayout`,
* ``relevance.png``, ``change_rate.png``, ``redundancy.png``, ``fig4.png`` – condition
  (a), (b), (d) like the paper's Fig. 4 with θ_a, θ_b, θ_d drawn,
* ``delay_mi.png`` – the delay-MI curves D_i(d) like Fig. 5 with θ_c drawn,
* ``channels.csv`` / ``channels.md`` – one row per channel (values and decision),
* ``threshold_grid.csv`` / ``threshold_grid.md`` – input width per threshold setting
  (the paper's Table 6), when a grid is asked for, and ``grid/<tag>.json`` the layout of
  each setting (:func:`htssac.knnmi.grid.grid_tag`),
* ``summary.md`` – a short human-readable summary embedding the plots.

The grid does not re-estimate mutual information: the four tables are computed once and
the thresholds are re-applied by :func:`htssac.knnmi.decide` (the rule of docs/design.md,
in Rust).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import checks
from ..fileio import atomic_write_csv, atomic_write_json, atomic_write_text, check_output_folder
from ..layout import HistoryLayout
from ..outputs import markdown_table, tidy_markdown
from ..training.run_folder import is_run_folder
from .conditions import THRESHOLD_KEYS, Selection, SelectionTables, select, threshold_values
from .grid import (
    GRID_COLUMNS,
    GRID_LAYOUT_DIR,
    checked_grid,
    default_grid,
    parse_grid,
    threshold_grid,
    write_grid_layouts,
    write_grid_table,
)
from .plots import write_plots
from .replay import ReplayData, load_replay


def check_selection_args(
    thresholds: Mapping[str, float] | str | None = None,
    grid: Mapping[str, Sequence[float]] | str | None = None,
    max_delay: int = 10,
    alpha: float = 0.05,
    permutations: int | None = None,
    seed: int = 0,
) -> dict[str, list[float]] | str | None:
    """Refuse bad selection settings before any work (and before the pipeline's collect
    stage); returns the grid as :func:`~htssac.knnmi.grid.threshold_grid` takes it, or
    ``"default"``/``None``.
    """

    checks.integer("max_delay", max_delay, 0)
    checks.integer("seed", seed, 0)
    if permutations is not None:
        checks.integer("permutations", permutations, 1)
    if isinstance(thresholds, str):
        if thresholds != "auto":
            raise ValueError(f"thresholds must be a dict, None or 'auto', got {thresholds!r}")
        checks.in_range("alpha", alpha, 0.0, 1.0, low_open=True, high_open=True)
    elif thresholds is not None:
        if not isinstance(thresholds, Mapping):
            raise ValueError(f"thresholds must be a dict, None or 'auto', got {thresholds!r}")
        for key, v in threshold_values(thresholds, base={}).items():
            checks.finite(f"threshold {key}", v)
    if grid is None or grid == "default":
        return grid
    if isinstance(grid, str):
        return parse_grid(grid)
    if not isinstance(grid, Mapping):
        raise ValueError(f"grid must be a string, a dict or 'default', got {grid!r}")
    return checked_grid(grid)


def _p_values(sel: Any, d: int) -> dict[str, list[float]]:
    """Per-channel permutation p-values of an ``auto`` selection (empty otherwise).

    ``delay_mi_p`` (one per channel and delay) is reduced to its minimum over delays.
    """
    out: dict[str, list[float]] = {}
    for name in ("relevance_p", "change_rate_p", "delay_mi_p"):
        try:
            value = getattr(sel, name, None)
        except (KeyError, TypeError):
            value = None
        if value is None:
            continue
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 2 and arr.shape[1] == d:
            arr = np.nanmin(arr, axis=0)
        if arr.shape == (d,):
            out[name.replace("delay_mi_p", "delay_mi_p_min")] = [float(v) for v in arr]
    return out


def _default_select() -> Callable[..., Selection]:
    """:func:`htssac.knnmi.select` (tests replace it)."""
    return select


def _check_out_folder(out: Path) -> None:
    """Refuse a folder the report may not be written into, before any work."""
    if is_run_folder(out):
        # its layout.json is the run's own: overwriting it would break the run
        raise ValueError(f"{out} is a training run folder; write the selection elsewhere")
    check_output_folder(out, "selection folder")


def _run_select(
    data: ReplayData,
    select_fn: Callable[..., Any],
    thresholds: Mapping[str, float] | str | None,
    settings: Mapping[str, Any],
    log: Callable[[str], None] | None,
) -> Any:
    """``select_fn`` on the buffer's channels and reward (``settings``: max_delay, alpha,
    seed, k and permutations, where given)."""
    kwargs: dict[str, Any] = dict(
        names=list(data.channel_names),
        episode=data.episode,
        max_delay=settings["max_delay"],
        thresholds=dict(thresholds) if isinstance(thresholds, Mapping) else thresholds,
        alpha=settings["alpha"],
        seed=settings["seed"],
        k=settings["k"],
    )
    if settings["permutations"] is not None:
        kwargs["permutations"] = settings["permutations"]
    if log:
        log(
            f"select: {data.obs.shape[0]} transitions × {data.obs.shape[1]} channels, max delay {settings['max_delay']}"
        )
    return select_fn(data.obs, data.rew, **kwargs)


def _write_selection(out: Path, sel: Any, layout: HistoryLayout) -> None:
    """``selection.json`` (knnmi's JSON) and ``layout.json``; the folder is made only now,
    so that a refused selection (knnmi's ValueError) leaves nothing behind."""
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "selection.json", sel.to_json())
    if HistoryLayout.from_json(out / "selection.json") != layout:
        raise ValueError("selection.json does not round-trip to the same history layout")
    atomic_write_text(out / "layout.json", layout.to_json())


def _channel_rows(
    sel: Any, tables: SelectionTables, lengths: Mapping[str, int]
) -> list[dict[str, Any]]:
    """One row per channel: its values, history length and decision, and the permutation
    p-values of an ``auto`` selection."""
    key = set(sel.key_channels)
    dropped = set(sel.dropped_channels)
    rows = []
    for i, name in enumerate(tables.channel_names):
        rows.append(
            {
                "channel": name,
                "relevance": float(tables.relevance[i]),
                "change_rate": float(tables.change_rate[i]),
                "delay_mi_max": float(np.nanmax(tables.delay_mi[:, i])),
                "history_length": lengths.get(name, 0),
                "key": "yes" if name in key else "",
                "dropped": "yes" if name in dropped else "",
                "redundant_with": sel.redundant_with.get(name, ""),
            }
        )
    for key_p, values in _p_values(sel, len(tables.channel_names)).items():
        for row, v in zip(rows, values, strict=True):
            row[key_p] = v
    return rows


def _write_grid(
    out: Path,
    tables: SelectionTables,
    used: Mapping[str, float],
    grid_spec: Mapping[str, Sequence[float]] | str | None,
) -> list[dict[str, Any]]:
    """The threshold-grid table and each setting's layout, when a grid is asked for;
    returns the grid's rows (none without a grid)."""
    if not grid_spec:
        return []
    if len(used) != 4:
        raise ValueError("the threshold grid needs the selection's four thresholds")
    spec = default_grid(used) if grid_spec == "default" else grid_spec
    grid_rows = threshold_grid(tables, used, spec)
    write_grid_table(grid_rows, out, len(tables.channel_names))
    write_grid_layouts(tables, grid_rows, out / GRID_LAYOUT_DIR)
    return grid_rows


def _summary_markdown(
    summary: Mapping[str, Any],
    rows: Sequence[Mapping[str, Any]],
    grid_rows: Sequence[Mapping[str, Any]],
) -> str:
    """``summary.md``: the outcome in a few lines, the plots, the channel and grid tables."""
    used = summary["thresholds"]
    n_channels = summary["channels"]
    md = [
        "# Feature selection (knnmi, four conditions)\n\n",
        f"Buffer `{summary['buffer']}`: {summary['samples']} transitions, {n_channels} channels.\n\n",
        f"Thresholds ({summary['mode']}): "
        + ", ".join(f"{k2} = {v:.4g}" for k2, v in used.items())
        + f"; reference channel `{summary['reference']}`.\n\n",
        f"**Input width {summary['width']}** ({summary['kept']} channels kept, "
        f"{len(summary['dropped_channels'])} dropped as redundant; uniform 10-step history: {10 * n_channels}).\n\n",
        "Key channels: "
        + (", ".join(f"`{c}`" for c in summary["key_channels"]) or "none")
        + "\n\n",
    ]
    md += [f"![{p}]({p})\n\n" for p in summary["plots"]]
    md.append("## Channels\n\n" + markdown_table(rows, list(rows[0].keys())))
    if grid_rows:
        md.append("\n## Threshold grid (Table 6)\n\n" + markdown_table(grid_rows, GRID_COLUMNS))
    return tidy_markdown("".join(md))


def run_selection(
    buffer: str | os.PathLike[str] | ReplayData,
    out_dir: str | os.PathLike[str],
    thresholds: Mapping[str, float] | str | None = None,
    grid: Mapping[str, Sequence[float]] | str | None = None,
    max_delay: int = 10,
    alpha: float = 0.05,
    permutations: int | None = None,
    k: int = 3,
    seed: int = 0,
    max_samples: int | None = None,
    select_fn: Callable[..., Any] | None = None,
    log: Callable[[str], None] | None = print,
) -> dict[str, Any]:
    """Run the four conditions on a replay buffer and write the selection report.

    ``thresholds``: ``None`` (knnmi's defaults), a dict of θ_a..θ_d, or ``"auto"``
    (permutation tests at level ``alpha``).  ``select_fn`` replaces
    :func:`htssac.knnmi.select` (tests); it returns a :class:`htssac.knnmi.Selection`.
    Returns a summary dict (also ``summary.json``).
    """
    out = Path(out_dir)
    grid_spec = check_selection_args(thresholds, grid, max_delay, alpha, permutations, seed)
    _check_out_folder(out)
    data = buffer if isinstance(buffer, ReplayData) else load_replay(buffer, max_samples)
    settings = dict(max_delay=max_delay, alpha=alpha, seed=seed, k=k, permutations=permutations)
    sel = _run_select(
        data, select_fn if select_fn is not None else _default_select(), thresholds, settings, log
    )
    tables = SelectionTables.from_selection(sel)
    used = {k2: float(v) for k2, v in dict(sel.thresholds).items() if k2 in THRESHOLD_KEYS}
    lengths = {str(k2): int(v) for k2, v in dict(sel.history_lengths).items()}
    layout = HistoryLayout.from_lengths(list(tables.channel_names), lengths)
    _write_selection(out, sel, layout)

    rows = _channel_rows(sel, tables, lengths)
    cols = list(rows[0].keys())
    atomic_write_csv(out / "channels.csv", rows, cols)
    atomic_write_text(out / "channels.md", markdown_table(rows, cols))
    plots = write_plots(tables, used, lengths, out) if len(used) == 4 else []
    grid_rows = _write_grid(out, tables, used, grid_spec)

    dropped = set(sel.dropped_channels)
    summary = {
        "buffer": str(data.path) if data.path else None,
        "samples": int(data.obs.shape[0]),
        "channels": len(tables.channel_names),
        "width": layout.width,
        "kept": len(layout.kept_channels),
        "dropped_channels": sorted(dropped),
        "key_channels": list(sel.key_channels),
        "reference": tables.reference,
        "thresholds": used,
        "mode": "auto" if thresholds == "auto" else ("given" if thresholds else "default"),
        "history_lengths": lengths,
        "plots": plots,
        "grid_rows": len(grid_rows),
    }
    atomic_write_json(out / "summary.json", summary)
    atomic_write_text(out / "summary.md", _summary_markdown(summary, rows, grid_rows))
    if log:
        log(
            f"select: width {layout.width} ({len(layout.kept_channels)} kept, {len(dropped)} dropped), "
            f"key {list(sel.key_channels)}; report in {out}"
        )
    return summary
