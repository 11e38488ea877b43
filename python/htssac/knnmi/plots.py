"""The selection report's figures: conditions (a), (b), (d) like the paper's Fig. 4 and
the delay-MI curves of condition (c) like Fig. 5, each with its threshold drawn."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..outputs import atomic_savefig, pyplot
from .conditions import SelectionTables


def _finite(x: float) -> float:
    """A relevance as a sort key: a non-finite one ranks below every finite one."""
    return float(x) if math.isfinite(float(x)) else -math.inf


def _channel_axis(ax: Any, names: Sequence[str]) -> None:
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names, rotation=90, fontsize=7)
    ax.set_xlim(-0.6, len(names) - 0.4)
    ax.grid(alpha=0.3)


def plot_relevance(tables: SelectionTables, th: Mapping[str, float], ax: Any) -> None:
    """Condition (a): each channel's relevance I(X_i; R), with θ_a."""
    x = np.arange(len(tables.channel_names))
    ax.plot(x, tables.relevance, "o-", color="tab:red", ms=3, label="relevance I(X_i; R)")
    ax.axhline(th["theta_a"], color="tab:red", ls="--", lw=1, label=f"θ_a = {th['theta_a']:.3g}")
    ax.set_ylabel("MI (nats)")
    _channel_axis(ax, tables.channel_names)
    ax.legend(fontsize=7, loc="upper right")


def plot_change_rate(tables: SelectionTables, th: Mapping[str, float], ax: Any) -> None:
    """Condition (b): each channel's change rate ΔI_j against the reference, with θ_b."""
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
    """Condition (d): the pairwise redundancies as a heat map, pairs ≥ θ_d crossed."""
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
    """Condition (c): the delay-MI curves D_i(d), the ``top`` highest peaks coloured and
    labelled with their history lengths, with θ_c (Fig. 5)."""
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
