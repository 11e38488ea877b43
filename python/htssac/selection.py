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
  each setting (:func:`grid_tag`),
* ``summary.md`` – a short human-readable summary embedding the plots.

The grid does not re-estimate mutual information: the four tables are computed once and
the thresholds are re-applied by :func:`decide` (the rule of docs/design.md, in Rust).  The
replay reader, the tables, the rule and the threshold names are knnmi's
(:mod:`htssac.knnmi`); they are importable from here too.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import checks, knnmi
from .fileio import atomic_write_csv, atomic_write_json, atomic_write_text, check_output_folder
from .knnmi import THRESHOLD_KEYS as THRESHOLD_KEYS
from .knnmi import Decision as Decision
from .knnmi import ReplayData as ReplayData
from .knnmi import SelectionTables as SelectionTables
from .knnmi import apply_thresholds as apply_thresholds
from .knnmi import decide as decide
from .knnmi import load_replay as load_replay
from .knnmi import threshold_values
from .layout import HistoryLayout
from .outputs import atomic_savefig, markdown_table, pyplot, tidy_markdown
from .training.run_folder import is_run_folder


def _finite(x: float) -> float:
    return float(x) if math.isfinite(float(x)) else -math.inf


# --------------------------------------------------------------------------------------
# threshold grids (Table 6)
# --------------------------------------------------------------------------------------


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
    return _checked_grid(out)


def _checked_grid(grid: Mapping[str, Any]) -> dict[str, list[float]]:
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


def check_selection_args(
    thresholds: Mapping[str, float] | str | None = None,
    grid: Mapping[str, Sequence[float]] | str | None = None,
    max_delay: int = 10,
    alpha: float = 0.05,
    permutations: int | None = None,
    seed: int = 0,
) -> dict[str, list[float]] | str | None:
    """Refuse bad selection settings before any work (and before the pipeline's collect
    stage); returns the grid as :func:`threshold_grid` takes it, or ``"default"``/``None``.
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
    return _checked_grid(grid)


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


def default_grid(th: Mapping[str, float]) -> dict[str, list[float]]:
    """θ_c and θ_d at ½×, 1× and 2× the used values (the kind of sweep of Table 6)."""
    out = {}
    for key in ("theta_c", "theta_d"):
        v = float(th[key])
        vals = [v * 0.5, v, v * 2.0] if v > 0 else [v - 0.1, v, v + 0.1]
        out[key] = [round(x, 6) for x in vals]
    return out


def write_grid_table(rows: Sequence[Mapping[str, Any]], out: Path, n_channels: int) -> None:
    """``threshold_grid.csv`` and ``threshold_grid.md`` (Table 6) in ``out``."""
    atomic_write_csv(out / "threshold_grid.csv", rows, GRID_COLUMNS)
    atomic_write_text(
        out / "threshold_grid.md",
        "Input width per threshold setting (paper Table 6); uniform 10-step history "
        f"would be {10 * n_channels}, no history {n_channels}.\n\n"
        + markdown_table(rows, GRID_COLUMNS),
    )


GRID_LAYOUT_DIR = "grid"
"""Where :func:`run_selection` writes each grid row's layout (``OUT/grid/<tag>.json``)."""

GRID_COLUMNS = [*THRESHOLD_KEYS, "width", "kept", "dropped", "key", "max_length", "key_channels"]

# --------------------------------------------------------------------------------------
# plots
# --------------------------------------------------------------------------------------


def _channel_axis(ax: Any, names: Sequence[str]) -> None:
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names, rotation=90, fontsize=7)
    ax.set_xlim(-0.6, len(names) - 0.4)
    ax.grid(alpha=0.3)


def plot_relevance(tables: SelectionTables, th: Mapping[str, float], ax: Any) -> None:
    x = np.arange(len(tables.channel_names))
    ax.plot(x, tables.relevance, "o-", color="tab:red", ms=3, label="relevance I(X_i; R)")
    ax.axhline(th["theta_a"], color="tab:red", ls="--", lw=1, label=f"θ_a = {th['theta_a']:.3g}")
    ax.set_ylabel("MI (nats)")
    _channel_axis(ax, tables.channel_names)
    ax.legend(fontsize=7, loc="upper right")


def plot_change_rate(tables: SelectionTables, th: Mapping[str, float], ax: Any) -> None:
    x = np.arange(len(tables.channel_names))
    ax.plot(
        x,
        tables.change_rate,
        "s-",
        color="tab:blue",
        ms=3,
        label=f"ΔI_j (reference {tables.reference})",
    )
    ax.axhline(th["theta_b"], color="tab:blue", ls="--", lw=1, label=f"θ_b = {th['theta_b']:.3g}")
    ax.axhline(0.0, color="black", lw=0.5)
    ax.set_ylabel("ΔI (nats)")
    _channel_axis(ax, tables.channel_names)
    ax.legend(fontsize=7, loc="upper right")


def plot_redundancy_line(tables: SelectionTables, th: Mapping[str, float], ax: Any) -> None:
    """Each channel's largest redundancy with a more relevant channel (Fig. 4, yellow)."""
    names = tables.channel_names
    rel = tables.relevance
    red = tables.redundancy
    worst = np.zeros(len(names))
    for i in range(len(names)):
        more = [
            j for j in range(len(names)) if j != i and (_finite(rel[j]), -j) > (_finite(rel[i]), -i)
        ]
        worst[i] = max((red[i, j] for j in more), default=0.0)
    ax.plot(
        np.arange(len(names)),
        worst,
        "^-",
        color="goldenrod",
        ms=3,
        label="max I(X_i; X_j) over more relevant j",
    )
    ax.axhline(th["theta_d"], color="goldenrod", ls="--", lw=1, label=f"θ_d = {th['theta_d']:.3g}")
    ax.set_ylabel("MI (nats)")
    _channel_axis(ax, names)
    ax.legend(fontsize=7, loc="upper right")


def plot_redundancy_heatmap(
    tables: SelectionTables, th: Mapping[str, float], fig: Any, ax: Any
) -> None:
    names = tables.channel_names
    red = np.array(tables.redundancy, dtype=float)
    shown = red.copy()
    np.fill_diagonal(shown, np.nan)
    im = ax.imshow(shown, cmap="viridis", interpolation="nearest")
    cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    cb.set_label("I(X_i; X_j) (nats)")
    lo, hi = (
        np.nanmin(shown) if np.isfinite(shown).any() else 0,
        np.nanmax(shown) if np.isfinite(shown).any() else 1,
    )
    if lo <= th["theta_d"] <= hi:
        cb.ax.axhline(th["theta_d"], color="red", lw=1.5)
    ii, jj = np.nonzero(np.triu(red >= th["theta_d"], 1))
    ax.scatter(jj, ii, marker="x", color="red", s=12, label=f"≥ θ_d = {th['theta_d']:.3g}")
    ax.scatter(ii, jj, marker="x", color="red", s=12)
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names, rotation=90, fontsize=6)
    ax.set_yticks(range(len(names)))
    ax.set_yticklabels(names, fontsize=6)
    ax.set_title("redundancy I(X_i; X_j), red × = redundant pair")
    if ii.size:
        ax.legend(fontsize=7, loc="upper right")


def plot_delay_mi(
    tables: SelectionTables,
    th: Mapping[str, float],
    lengths: Mapping[str, int],
    ax: Any,
    top: int = 8,
) -> None:
    names = tables.channel_names
    delays = np.arange(tables.delay_mi.shape[0])
    peak = np.nanmax(tables.delay_mi, axis=0)
    highlight = set(np.argsort(-np.nan_to_num(peak, nan=-np.inf))[:top].tolist())
    for i, name in enumerate(names):
        if i in highlight:
            ax.plot(
                delays,
                tables.delay_mi[:, i],
                "o-",
                ms=3,
                lw=1.4,
                label=f"{name} (L={lengths.get(name, 0)})",
            )
        else:
            ax.plot(delays, tables.delay_mi[:, i], color="grey", lw=0.6, alpha=0.5)
    ax.axhline(th["theta_c"], color="red", ls="--", lw=1.2, label=f"θ_c = {th['theta_c']:.3g}")
    ax.set_xlabel("delay d (control steps)")
    ax.set_ylabel("D_i(d) = I(X_{i,t−d}; R_t) (nats)")
    ax.set_title(f"time-delay MI (top {min(top, len(names))} channels coloured)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)


def write_plots(
    tables: SelectionTables, th: Mapping[str, float], lengths: Mapping[str, int], out: Path
) -> list[str]:
    """Write the selection's PNG plots into ``out``; returns their file names."""
    plt = pyplot()
    wide = max(7.0, 0.22 * len(tables.channel_names) + 2)
    files = []
    for fname, fn in (("relevance.png", plot_relevance), ("change_rate.png", plot_change_rate)):
        fig, ax = plt.subplots(figsize=(wide, 3.4))
        fn(tables, th, ax)
        atomic_savefig(fig, out / fname)
        files.append(fname)

    fig, axes = plt.subplots(3, 1, figsize=(wide, 8.5), sharex=True)
    plot_relevance(tables, th, axes[0])
    plot_change_rate(tables, th, axes[1])
    plot_redundancy_line(tables, th, axes[2])
    axes[0].set_title("Fig. 4: relevance (a), change rate (b), redundancy (d)")
    atomic_savefig(fig, out / "fig4.png")
    files.append("fig4.png")

    side = max(6.0, 0.2 * len(tables.channel_names) + 2)
    fig, ax = plt.subplots(figsize=(side + 1, side))
    plot_redundancy_heatmap(tables, th, fig, ax)
    atomic_savefig(fig, out / "redundancy.png")
    files.append("redundancy.png")

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    plot_delay_mi(tables, th, lengths, ax)
    atomic_savefig(fig, out / "delay_mi.png")
    files.append("delay_mi.png")
    return files


# --------------------------------------------------------------------------------------
# the whole step
# --------------------------------------------------------------------------------------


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


def _default_select() -> Callable[..., knnmi.Selection]:
    """:func:`htssac.knnmi.select` (tests replace it)."""
    return knnmi.select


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
    if is_run_folder(out):
        # its layout.json is the run's own: overwriting it would break the run
        raise ValueError(f"{out} is a training run folder; write the selection elsewhere")
    check_output_folder(out, "selection folder")
    data = buffer if isinstance(buffer, ReplayData) else load_replay(buffer, max_samples)
    if select_fn is None:
        select_fn = _default_select()
    kwargs: dict[str, Any] = dict(
        names=list(data.channel_names),
        episode=data.episode,
        max_delay=max_delay,
        thresholds=dict(thresholds) if isinstance(thresholds, Mapping) else thresholds,
        alpha=alpha,
        seed=seed,
        k=k,
    )
    if permutations is not None:
        kwargs["permutations"] = permutations
    if log:
        log(
            f"select: {data.obs.shape[0]} transitions × {data.obs.shape[1]} channels, max delay {max_delay}"
        )
    sel = select_fn(data.obs, data.rew, **kwargs)
    tables = SelectionTables.from_selection(sel)
    used = {k2: float(v) for k2, v in dict(sel.thresholds).items() if k2 in THRESHOLD_KEYS}
    lengths = {str(k2): int(v) for k2, v in dict(sel.history_lengths).items()}
    layout = HistoryLayout.from_lengths(list(tables.channel_names), lengths)

    # selection.json (knnmi's JSON) and layout.json; the folder made only now, so that a
    # refused selection (knnmi's ValueError) leaves nothing behind
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "selection.json", sel.to_json())
    if HistoryLayout.from_json(out / "selection.json") != layout:
        raise ValueError("selection.json does not round-trip to the same history layout")
    atomic_write_text(out / "layout.json", layout.to_json())

    # per-channel table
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
    pvalues = _p_values(sel, len(tables.channel_names))
    for key_p, values in pvalues.items():
        for row, v in zip(rows, values, strict=True):
            row[key_p] = v
    cols = list(rows[0].keys())
    atomic_write_csv(out / "channels.csv", rows, cols)
    atomic_write_text(out / "channels.md", markdown_table(rows, cols))

    plots = write_plots(tables, used, lengths, out) if len(used) == 4 else []

    grid_rows: list[dict[str, Any]] = []
    if grid_spec:
        if len(used) != 4:
            raise ValueError("the threshold grid needs the selection's four thresholds")
        spec = default_grid(used) if grid_spec == "default" else grid_spec
        grid_rows = threshold_grid(tables, used, spec)
        write_grid_table(grid_rows, out, len(tables.channel_names))
        write_grid_layouts(tables, grid_rows, out / GRID_LAYOUT_DIR)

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
    md = [
        "# Feature selection (knnmi, four conditions)\n\n",
        f"Buffer `{summary['buffer']}`: {summary['samples']} transitions, {summary['channels']} channels.\n\n",
        f"Thresholds ({summary['mode']}): "
        + ", ".join(f"{k2} = {v:.4g}" for k2, v in used.items())
        + f"; reference channel `{tables.reference}`.\n\n",
        f"**Input width {layout.width}** ({len(layout.kept_channels)} channels kept, "
        f"{len(dropped)} dropped as redundant; uniform 10-step history: {10 * len(tables.channel_names)}).\n\n",
        "Key channels: " + (", ".join(f"`{c}`" for c in sel.key_channels) or "none") + "\n\n",
    ]
    md += [f"![{p}]({p})\n\n" for p in plots]
    md.append("## Channels\n\n" + markdown_table(rows, cols))
    if grid_rows:
        md.append("\n## Threshold grid (Table 6)\n\n" + markdown_table(grid_rows, GRID_COLUMNS))
    atomic_write_text(out / "summary.md", tidy_markdown("".join(md)))
    if log:
        log(
            f"select: width {layout.width} ({len(layout.kept_channels)} kept, {len(dropped)} dropped), "
            f"key {list(sel.key_channels)}; report in {out}"
        )
    return summary
