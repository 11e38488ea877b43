"""The report's figures of evaluations: bars per method and terrain (speed, stability,
energy), input width against reward, and the paths, heading and foot contacts of each
run's stored evaluation episode 0; and :func:`draw_figures`, which draws every figure."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from htssac.outputs import atomic_savefig, pyplot
from htssac.training.run_folder import EVAL_DIR, trace_file

from .curves import plot_reward_curves, plot_walking
from .runs import RunInfo
from .stats import mean_std
from .tables import WIDTH_PANELS


@dataclass(frozen=True)
class Figures:
    """Which of the figures that may be left out were drawn (the report links those)."""

    curves: bool = False
    walking: bool = False
    width: bool = False
    trajectories: bool = False
    gait: bool = False


def draw_figures(
    groups: Mapping[str, list[RunInfo]],
    terrains: Sequence[str],
    width_rows: Sequence[Mapping[str, Any]],
    out: Path,
) -> Figures:
    """Every figure of the report into ``out``; the per-terrain ones where runs were
    evaluated (``terrains``), ``width_rows`` as :func:`.tables.width_rows` gives them."""
    curves = plot_reward_curves(groups, out / "reward_curves.png")
    walking = plot_walking(groups, out / "walking_curves.png")
    width = plot_width(width_rows, out / "input_width.png")
    if not terrains:
        return Figures(curves, walking, width)
    plot_speed(groups, terrains, out / "speed_per_terrain.png")
    plot_stability(groups, terrains, out / "stability_per_terrain.png")
    plot_energy(groups, terrains, out / "energy_per_terrain.png")
    traces = stored_traces(groups, terrains)
    trajectories = plot_trajectories(traces, out / "trajectories.png")
    gait = plot_gait(traces, out / "gait_flat.png")
    return Figures(curves, walking, width, trajectories, gait)


def _bars_per_terrain(
    ax: Any, groups: Mapping[str, list[RunInfo]], terrains: Sequence[str], column: str
) -> None:
    """One bar per method and terrain: the mean over seeds of an evaluation ``column``,
    with the sample std over seeds as its error bar."""
    width = 0.8 / max(len(groups), 1)
    x = np.arange(len(terrains))
    for i, (label, runs) in enumerate(groups.items()):
        means, errs = [], []
        for terrain in terrains:
            m, s, n = mean_std(run.eval_value(terrain, column) for run in runs)
            means.append(m if n else 0.0)
            errs.append(s if n > 1 else 0.0)
        ax.bar(
            x + (i - (len(groups) - 1) / 2) * width, means, width, yerr=errs, capsize=3, label=label
        )
    ax.set_xticks(x, terrains)
    ax.axhline(0.0, color="black", lw=0.6)
    ax.grid(axis="y", alpha=0.3)


def plot_speed(groups: Mapping[str, list[RunInfo]], terrains: Sequence[str], path: Path) -> None:
    """Average forward speed per method and terrain (Fig. 10)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    _bars_per_terrain(ax, groups, terrains, "speed_mean")
    ax.set_ylabel("average forward speed (m/s)")
    ax.set_title("Speed per terrain (forward distance / full run duration)")
    ax.legend()
    atomic_savefig(fig, path)


STABILITY_PANELS = (
    ("fall_rate", "fall rate"),
    ("yaw_mse", "yaw-angle MSE (rad²)"),
    ("y_dev", "mean lateral deviation |y| (m)"),
    ("y_var", "variance of y (m²)"),
)


def plot_stability(
    groups: Mapping[str, list[RunInfo]], terrains: Sequence[str], path: Path
) -> None:
    """Fall rate, yaw MSE, Y deviation and Y variance per terrain (Table 5 as bars)."""
    _plot_panels(
        groups,
        terrains,
        path,
        STABILITY_PANELS,
        (2, 2),
        "Fall rate and heading/lateral errors per terrain, mean ± std over seeds",
        ylims={"fall_rate": (0.0, 1.05)},
    )


ENERGY_PANELS = (
    ("energy", "energy per run (J)"),
    ("energy_per_m", "energy per metre forward (J/m)"),
)


def plot_energy(groups: Mapping[str, list[RunInfo]], terrains: Sequence[str], path: Path) -> None:
    """Energy per run and per metre (the cost of transport) per terrain (Figs. 18–19)."""
    _plot_panels(
        groups,
        terrains,
        path,
        ENERGY_PANELS,
        (1, 2),
        "Mechanical energy Σ|τ·ω|·dt per terrain, mean ± std over seeds",
    )


def _plot_panels(
    groups: Mapping[str, list[RunInfo]],
    terrains: Sequence[str],
    path: Path,
    panels: Sequence[tuple[str, str]],
    grid: tuple[int, int],
    title: str,
    ylims: Mapping[str, tuple[float, float]] | None = None,
) -> None:
    """A figure of one :func:`_bars_per_terrain` panel per ``(column, title)`` of
    ``panels`` on a ``grid`` of (rows, columns), the legend in the first, saved to ``path``;
    ``ylims``: a column's fixed y range."""
    plt = pyplot()
    rows, cols = grid
    fig, axes = plt.subplots(rows, cols, figsize=(11, 3.5 * rows + 0.7))
    for ax, (column, panel_title) in zip(axes.flat, panels, strict=True):
        _bars_per_terrain(ax, groups, terrains, column)
        ax.set_title(panel_title)
        if ylims and column in ylims:
            ax.set_ylim(*ylims[column])
    axes.flat[0].legend(fontsize=8)
    fig.suptitle(title)
    atomic_savefig(fig, path)


def _first_traces(runs: Sequence[RunInfo], terrain: str) -> list[tuple[RunInfo, Any]]:
    """(run, trace) of each run's evaluation episode 0 on ``terrain``, where stored."""
    from htssac.evaluation import Trace

    found = []
    for run in runs:
        file = run.path / EVAL_DIR / terrain / trace_file(0)
        if file.is_file():
            found.append((run, Trace.read_npz(file, terrain, 0)))
    return found


TracesByTerrain = Mapping[str, Mapping[str, list[tuple[RunInfo, Any]]]]
"""terrain → method → (run, trace) of each run's stored evaluation episode 0."""


def stored_traces(groups: Mapping[str, list[RunInfo]], terrains: Sequence[str]) -> TracesByTerrain:
    """Every stored episode-0 trace, read once for all the figures that draw them."""
    return {
        terrain: {label: _first_traces(runs, terrain) for label, runs in groups.items()}
        for terrain in terrains
    }


def plot_trajectories(traces: TracesByTerrain, path: Path) -> bool:
    """Per terrain the X-Y path and the yaw angle of each run's evaluation episode 0
    (Figs. 11-13); an x marks a fall.  Nothing is drawn (False) when no run has a
    stored trace."""
    if not any(found for per_method in traces.values() for found in per_method.values()):
        return False
    terrains = list(traces)
    plt = pyplot()
    fig, axes = plt.subplots(
        len(terrains), 2, figsize=(12, 3.2 * len(terrains)), squeeze=False, layout="constrained"
    )
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for row, terrain in zip(axes, terrains, strict=True):
        for i, (label, found) in enumerate(traces[terrain].items()):
            color = colors[i % len(colors)]
            for j, (_, trace) in enumerate(found):
                pos = trace.position - trace.position[0]
                yaw = np.degrees(np.unwrap(trace.rpy[:, 2]) - trace.rpy[0, 2])
                t = np.arange(pos.shape[0]) * trace.dt
                name = label if j == 0 else None
                row[0].plot(pos[:, 0], pos[:, 1], color=color, lw=0.9, alpha=0.8, label=name)
                row[1].plot(t, yaw, color=color, lw=0.9, alpha=0.8, label=name)
                if trace.fell:
                    row[0].plot(pos[-1, 0], pos[-1, 1], "x", color=color, ms=7)
                    row[1].plot(t[-1], yaw[-1], "x", color=color, ms=7)
        row[0].set_title(f"{terrain}: path (x marks a fall)")
        row[0].set_xlabel("x (m)")
        row[0].set_ylabel("y (m)")
        row[1].set_title(f"{terrain}: yaw − yaw at reset")
        row[1].set_xlabel("time (s)")
        row[1].set_ylabel("yaw (deg)")
        for ax in row:
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Evaluation episode 0 of every run")
    atomic_savefig(fig, path)
    return True


GAIT_SECONDS = 3.0
"""The stretch of flat-ground episode 0 a gait diagram shows, from its start."""


def plot_gait(traces: TracesByTerrain, path: Path) -> bool:
    """Foot contacts on flat (Fig. 14): for each method its first run's evaluation
    episode 0, the first :data:`GAIT_SECONDS`, with each foot's stance fraction over the
    whole episode.  False when no run has a stored flat trace."""
    from htssac.channels import LEGS

    shown = [(label, found[0]) for label, found in traces.get("flat", {}).items() if found]
    if not shown:
        return False
    plt = pyplot()
    fig, axes = plt.subplots(
        len(shown), 1, figsize=(10, 1.7 * len(shown) + 0.6), squeeze=False, layout="constrained"
    )
    for ax, (label, (run, trace)) in zip(axes[:, 0], shown, strict=True):
        contacts = np.asarray(trace.contacts, dtype=bool)
        n = min(contacts.shape[0], int(round(GAIT_SECONDS / trace.dt)) + 1)
        t = np.arange(n) * trace.dt
        duty = contacts[1:].mean(axis=0) if contacts.shape[0] > 1 else np.zeros(contacts.shape[1])
        for leg in range(contacts.shape[1]):
            ax.fill_between(
                t, leg - 0.4, leg + 0.4, where=contacts[:n, leg], step="post", color="black"
            )
        ax.set_yticks(
            range(contacts.shape[1]),
            [f"{name} {d:.0%}" for name, d in zip(LEGS, duty, strict=False)],
        )
        ax.set_ylim(-0.6, contacts.shape[1] - 0.4)
        ax.set_xlim(0.0, t[-1] if n > 1 else 1.0)
        ax.set_title(f"{label} ({run.name}): stance in black; stance fraction per foot", fontsize=9)
    axes[-1, 0].set_xlabel("time (s)")
    atomic_savefig(fig, path)
    return True


def plot_width(rows: Sequence[Mapping[str, Any]], path: Path) -> bool:
    """Final return, flat speed and flat fall rate against input width (Table 6 as a
    figure): mean ± sample std over seeds per method; ``False`` when nothing is drawn."""
    shown = [row for row in rows if math.isfinite(row["width"])]
    if len(shown) < 2:
        return False
    plt = pyplot()
    fig, axes = plt.subplots(1, len(WIDTH_PANELS), figsize=(13, 3.8), layout="constrained")
    algos: dict[str, list[Mapping[str, Any]]] = {}
    for row in shown:  # one line per algorithm: its variants' widths
        algos.setdefault(row["algo"], []).append(row)
    widths = sorted({row["width"] for row in shown})
    for ax, (key, ylabel) in zip(axes, WIDTH_PANELS):
        for algo, algo_rows in algos.items():
            means = np.array([row[f"{key}_mean"] for row in algo_rows], dtype=float)
            stds = np.array([row[f"{key}_std"] for row in algo_rows], dtype=float)
            x = [row["width"] for row in algo_rows]
            ax.errorbar(x, means, yerr=np.nan_to_num(stds), marker="o", capsize=3, label=algo)
        ax.set_xscale("log")
        ax.set_xticks(widths, [str(w) for w in widths])
        ax.minorticks_off()
        ax.set_xlabel("input width")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle("Input width against reward, speed and falls (mean ± std over seeds)")
    atomic_savefig(fig, path)
    plt.close(fig)
    return True
