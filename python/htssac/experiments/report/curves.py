"""Learning curves: each method's training reward and the speed and walk rate of its
training-time evaluations against steps, mean and 80% band over seeds."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from htssac.outputs import atomic_savefig, pyplot

from .runs import RunInfo
from .stats import mean_ci80


def _steps_axis(ax: Any) -> None:
    """Label an x axis of environment steps, ticks as 50k, 100k (long numbers collide)."""
    from matplotlib.ticker import EngFormatter

    ax.set_xlabel("environment steps")
    ax.xaxis.set_major_formatter(EngFormatter(sep=""))


def _draw_mean_band(ax: Any, label: str, curves: Sequence[tuple[np.ndarray, np.ndarray]]) -> None:
    """One method's curves [(steps, values)] as their mean with the 80% band over seeds,
    interpolated onto the step range common to them."""
    lo = max(float(s[0]) for s, _ in curves)
    hi = min(float(s[-1]) for s, _ in curves)
    if hi <= lo or len(curves) == 1:
        grid = curves[0][0] if len(curves) == 1 else np.array([lo])
    else:
        n = max(len(s) for s, _ in curves)
        grid = np.linspace(lo, hi, max(n, 2))
    ys = np.stack([np.interp(grid, s, v) for s, v in curves])
    mean, half = mean_ci80(ys, axis=0)
    (line,) = ax.plot(
        grid, mean, label=f"{label} (n={len(curves)})", marker="." if grid.size < 3 else None
    )
    if len(curves) > 1:
        ax.fill_between(grid, mean - half, mean + half, alpha=0.25, color=line.get_color())


def plot_reward_curves(groups: Mapping[str, list[RunInfo]], path: Path) -> bool:
    """Each method's reward curve (Fig. 6), mean and 80% band over seeds; ``False`` when
    no run has one."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    drawn = False
    column_used = set()
    for label, runs in groups.items():
        curves = [run.curve() for run in runs]
        curves = [(s, v) for s, v, col in curves if s.size and (column_used.add(col) or True)]
        if curves:
            _draw_mean_band(ax, label, curves)
            drawn = True
    _steps_axis(ax)
    ax.set_ylabel("episode return" + (f" ({'/'.join(sorted(column_used))})" if column_used else ""))
    ax.set_title("Training reward, mean and 80% confidence band over seeds")
    ax.grid(alpha=0.3)
    if drawn:
        ax.legend()
    atomic_savefig(fig, path)
    return drawn


WALKING_PANELS = (
    ("eval_speed", "mean speed of the evaluation runs (m/s)"),
    ("walk_rate", "share of the evaluation runs that walked"),
)


def plot_walking(groups: Mapping[str, list[RunInfo]], path: Path) -> bool:
    """How the :meth:`RunInfo.timed` runs learn to walk: the speed and walk rate of their
    training-time evaluations against steps, mean and 80% band over seeds."""
    from htssac.evaluation import WALK_SPEED

    timed = {label: [r for r in rs if r.timed()] for label, rs in groups.items()}
    timed = {label: rs for label, rs in timed.items() if rs}
    if not timed:
        return False
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for ax, (column, title) in zip(axes, WALKING_PANELS, strict=True):
        for label, rs in timed.items():
            curves = [c for c in (r.series(column) for r in rs) if c[0].size]
            if curves:
                _draw_mean_band(ax, label, curves)
        _steps_axis(ax)
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].axhline(WALK_SPEED, color="grey", lw=0.8, ls="--")
    axes[1].set_ylim(-0.02, 1.02)
    labelled = [ax for ax in axes if ax.get_legend_handles_labels()[0]]
    if labelled:
        labelled[0].legend(fontsize=8)
    fig.suptitle("Training-time evaluations on flat, mean and 80% confidence band over seeds")
    atomic_savefig(fig, path)
    return True
