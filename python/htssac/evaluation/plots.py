"""The evaluation's figures: per terrain the plots of episode 0's trace (speed, path,
roll/pitch/yaw, foot contacts in Fig. 14 style, joints, energy) and its GIF, and the
overview plots over the terrains (speed per terrain, speed curves)."""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from htssac.channels import JOINTS, LEGS
from htssac.outputs import atomic_savefig, pyplot
from htssac.rollout import Trace

SPEED_BY_TERRAIN = "speed_by_terrain.png"
"""The overview bar chart of each terrain's mean speed and fall rate."""
SPEED_CURVES = "speed_curves.png"
"""The overview of each terrain's episode-0 speed curve."""
ROLLOUT_GIF = "rollout.gif"
"""A terrain's animation of episode 0 (written when asked for)."""


def _moving_mean(v: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray, int]:
    """``(step, mean, window)``: ``v``'s moving mean over a tenth of the run, at most 50
    steps, so that a short run still shows its shape."""
    w = max(1, min(50, steps // 10))
    return np.arange(w, steps + 1), np.convolve(v, np.ones(w) / w, "valid"), w


def _end_marker(ax: Any, trace: Trace) -> None:
    if trace.fell:
        ax.axvline(
            trace.survived, color="red", ls=":", lw=1, label=f"fell at step {trace.survived}"
        )


def _plot_speed(plt: Any, trace: Trace, m: Mapping[str, Any], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    v = trace.speed_curve()
    ax.plot(np.arange(1, trace.steps + 1), v, lw=0.6, alpha=0.5, label="Δx/dt")
    x, mean, w = _moving_mean(v, trace.steps)
    if v.size >= w:
        ax.plot(x, mean, lw=1.5, label=f"moving mean ({w} steps)")
    ax.axhline(m["speed"], color="black", ls="--", lw=1, label=f"average {m['speed']:.3f} m/s")
    _end_marker(ax, trace)
    ax.set_xlabel("step")
    ax.set_ylabel("forward speed (m/s)")
    ax.set_title(f"{trace.terrain}: speed curve")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    atomic_savefig(fig, path)


def _plot_trajectory(plt: Any, trace: Trace, m: Mapping[str, Any], path: Path) -> None:
    steps = np.arange(trace.survived + 1)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    pos = trace.position - trace.position[0]
    axes[0].plot(pos[:, 0], pos[:, 1])
    axes[0].set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    axes[0].set_title("path")
    axes[1].plot(steps, pos[:, 0], label="x")
    axes[1].plot(steps, pos[:, 1], label=f"y (mean |dev| {m['y_dev']:.3f} m, var {m['y_var']:.2e})")
    axes[1].plot(steps, pos[:, 2], label="z")
    _end_marker(axes[1], trace)
    axes[1].set_xlabel("step")
    axes[1].set_ylabel("displacement (m)")
    axes[1].legend(fontsize=7)
    for a in axes:
        a.grid(alpha=0.3)
    atomic_savefig(fig, path)


def _plot_rpy(plt: Any, trace: Trace, m: Mapping[str, Any], path: Path) -> None:
    steps = np.arange(trace.survived + 1)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    deg = np.degrees(np.unwrap(trace.rpy, axis=0))
    for i, name in enumerate(("roll", "pitch", "yaw")):
        ax.plot(steps, deg[:, i], lw=1, label=name)
    _end_marker(ax, trace)
    ax.set_xlabel("step")
    ax.set_ylabel("angle (deg)")
    ax.set_title(f"{trace.terrain}: roll/pitch/yaw (yaw MSE {m['yaw_mse']:.2e} rad²)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    atomic_savefig(fig, path)


def _plot_contacts(plt: Any, trace: Trace, m: Mapping[str, Any], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(9, 2.6))
    c = trace.contacts
    for leg in range(len(LEGS)):
        on = np.flatnonzero(c[:, leg])
        off = np.flatnonzero(~c[:, leg])
        ax.scatter(on, np.full(on.size, leg), s=4, color="black", marker="o")
        ax.scatter(off, np.full(off.size, leg), s=4, color="red", marker="o")
    ax.set_yticks(range(len(LEGS)), LEGS)
    ax.set_xlabel("step")
    ax.set_title("foot contacts (black: stance, red: swing)")
    ax.set_ylim(-0.5, len(LEGS) - 0.5)
    atomic_savefig(fig, path)


def _plot_joints(plt: Any, trace: Trace, m: Mapping[str, Any], path: Path) -> None:
    steps = np.arange(trace.survived + 1)
    fig, axes = plt.subplots(2, len(LEGS), figsize=(13, 5), sharex=True)
    for leg, leg_name in enumerate(LEGS):
        for j, joint in enumerate(JOINTS):
            column = len(JOINTS) * leg + j
            axes[0, leg].plot(steps, trace.joint_angles[:, column], lw=0.8, label=joint)
            axes[1, leg].plot(steps, trace.joint_velocities[:, column], lw=0.8, label=joint)
        axes[0, leg].set_title(f"{leg_name} joint angles (rad)")
        axes[1, leg].set_title(f"{leg_name} joint velocities (rad/s)")
        axes[1, leg].set_xlabel("step")
        axes[0, leg].legend(fontsize=6)
    for a in axes.flat:
        a.grid(alpha=0.3)
    atomic_savefig(fig, path)


def _plot_energy(plt: Any, trace: Trace, m: Mapping[str, Any], path: Path) -> None:
    steps = np.arange(trace.survived + 1)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(steps, trace.energy / trace.dt, lw=0.7, label="power (W)")
    ax.set_xlabel("step")
    ax.set_ylabel("mechanical power Σ|τ·ω| (W)")
    ax2 = ax.twinx()
    ax2.plot(steps, np.cumsum(trace.energy), color="tab:orange", label="energy (J)")
    ax2.set_ylabel("cumulative energy (J)")
    ax.set_title(f"{trace.terrain}: energy {m['energy']:.1f} J")
    ax.grid(alpha=0.3)
    atomic_savefig(fig, path)


_TRACE_FIGURES: dict[str, Callable[[Any, Trace, Mapping[str, Any], Path], None]] = {
    "speed": _plot_speed,
    "trajectory": _plot_trajectory,
    "rpy": _plot_rpy,
    "contacts": _plot_contacts,
    "joints": _plot_joints,
    "energy": _plot_energy,
}

TRACE_PLOTS = tuple(_TRACE_FIGURES)
"""The plots of a terrain's episode 0 (``<terrain>/<name>.png``), in the order drawn."""


def plot_trace(trace: Trace, out: Path) -> list[str]:
    """Episode plots of one trace into ``out``; returns the file names."""
    plt = pyplot()
    m = trace.metrics()
    files = []
    for name, draw in _TRACE_FIGURES.items():
        draw(plt, trace, m, out / f"{name}.png")
        files.append(f"{name}.png")
    return files


def write_gif(trace: Trace, path: Path, every: int) -> None:
    """The trace's frames (one every ``every`` control steps) as a GIF at ``path``, in real
    time."""
    from htssac.envs.render import write_rollout  # imageio loads only for a GIF

    fps = max(1, int(round(1.0 / (trace.dt * every))))
    tmp = path.with_name(f".{path.stem}.tmp.gif")
    write_rollout(trace.frames or [], tmp, fps=fps)
    os.replace(tmp, path)


def overview_plots(
    rows: Sequence[Mapping[str, Any]], traces: Mapping[str, Trace], out: Path
) -> None:
    """The plots over the terrains into ``out``: :data:`SPEED_BY_TERRAIN` from the summary
    ``rows``, :data:`SPEED_CURVES` from each terrain's episode-0 trace."""
    plt = pyplot()
    _plot_speed_by_terrain(plt, rows, out / SPEED_BY_TERRAIN)
    _plot_speed_curves(plt, traces, out / SPEED_CURVES)


def _plot_speed_by_terrain(plt: Any, rows: Sequence[Mapping[str, Any]], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6, 3.5))
    names = [r["terrain"] for r in rows]
    ax.bar(names, [r["speed_mean"] for r in rows], yerr=[r["speed_std"] for r in rows], capsize=3)
    for i, r in enumerate(rows):
        ax.annotate(
            f"falls {r['fall_rate']:.0%}",
            (i, r["speed_mean"]),
            ha="center",
            va="bottom",
            fontsize=7,
            xytext=(0, 3),
            textcoords="offset points",
        )
    ax.set_ylabel("average forward speed (m/s)")
    ax.axhline(0, color="black", lw=0.6)
    ax.set_title("speed per terrain (distance / full run duration)")
    atomic_savefig(fig, path)


def _plot_speed_curves(plt: Any, traces: Mapping[str, Trace], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for terrain, trace in traces.items():
        x, mean, _ = _moving_mean(trace.speed_curve(), trace.steps)
        ax.plot(x, mean, label=terrain)
    ax.set_xlabel("step")
    ax.set_ylabel("forward speed, moving mean (m/s)")
    ax.set_title("speed curves (episode 0)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    atomic_savefig(fig, path)
