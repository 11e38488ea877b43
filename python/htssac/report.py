"""Cross-run reports.

:func:`compare_runs` reads run folders (``config.json``, ``metrics.csv``,
  ``status.json``, ``eval/summary.csv``) and writes one Markdown report (plus a small
  HTML twin) with the paper's cross-method views: reward curves with 80% confidence bands
  (Fig. 6), final rewards (Table 3), speed per terrain (Fig. 10), each method − a
  baseline (HTS-SAC − SAC by default) in speed, fall rate and energy per metre with its
  80% interval, fall rate, peak roll and pitch, yaw-angle MSE and Y deviation (Table 5,
  also as bars), paths and heading of each run's evaluation episode 0 (Figs. 11–13) and
  its foot contacts on flat (Fig. 14) from the stored traces, energy and energy per metre
  (Figs. 17–19), input width (``layout.json``) against final reward, flat speed and
  fall rate where the methods differ in it (Table 6), and whether each method walks on
  flat, with its time to walk and the speed and walk rate of its training-time
  evaluations against steps.
"""

from __future__ import annotations

import csv
import html
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .checks import integer
from .fileio import atomic_write_csv, atomic_write_json, atomic_write_text
from .outputs import atomic_savefig, markdown_table, pyplot, tidy_markdown
from .training.run_folder import (
    CONFIG_FILE,
    EVAL_DIR,
    EVAL_FILE,
    LAYOUT_FILE,
    METRICS_FILE,
    RUN_SPEC_FILE,
    STATUS_FILE,
    evaluated_checkpoint,
    read_machines,
    trace_file,
)


def read_csv(path: str | os.PathLike[str]) -> list[dict[str, str]]:
    """Rows of a CSV file as dicts of strings (empty list for a missing/empty file); a
    row with fewer or more fields than the header (a file cut short) is a ValueError
    naming the file and line."""
    path = Path(path)
    if not path.is_file():
        return []
    try:
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            rows = list(reader)
            for line, row in enumerate(rows, 2):
                if None in row or None in row.values():  # DictReader's marks of a bad row
                    fields = sum(v is not None for k, v in row.items() if k is not None)
                    fields += len(row.get(None) or ())
                    raise ValueError(
                        f"{path}: line {line} has {fields} fields where the header has "
                        f"{len(reader.fieldnames or ())} (the file is cut short or damaged)"
                    )
            return rows
    except (csv.Error, UnicodeDecodeError) as exc:
        raise ValueError(f"{path} is not a readable CSV file ({exc})") from None
    except OSError as exc:
        raise ValueError(f"{path} cannot be read ({exc.strerror or exc})") from None


def _float(value: Any) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        return float("nan")
    return out


# --------------------------------------------------------------------------------------
# reading runs
# --------------------------------------------------------------------------------------

ALGO_LABELS = {
    "sac": "SAC",
    "td-sac": "TD-SAC",
    "tdsac": "TD-SAC",
    "hts-sac": "HTS-SAC",
    "htssac": "HTS-SAC",
    "td3": "TD3",
    "ddpg": "DDPG",
    "ppo": "PPO",
}
"""Display names of the algorithms, in the paper's spelling."""

ALGO_ORDER = ["HTS-SAC", "SAC", "TD-SAC", "TD3", "DDPG", "PPO"]

PAPER_SPEED = {"HTS-SAC": 0.39, "SAC": 0.33, "TD-SAC": 0.34, "TD3": 0.24}
"""The paper's average speed over all terrains (m/s; DDPG and PPO did not converge)."""

PAPER_FINAL_REWARD = {"HTS-SAC": 923.99, "SAC": 885.32, "TD-SAC": 828.61}
"""The paper's final cumulative training rewards (Table 3)."""


def algo_label(algo: str) -> str:
    """The paper's spelling of an algorithm name (``hts_sac`` → ``HTS-SAC``)."""
    key = str(algo).strip().lower().replace("_", "-")
    return ALGO_LABELS.get(key, str(algo).upper())


def group_label(algo: str, tag: str = "") -> str:
    """The method a run is reported as: the algorithm, and its variant if any
    (``td-sac``, ``h256`` → ``TD-SAC h256``)."""
    return algo_label(algo) + (f" {tag}" if tag else "")


@dataclass
class RunInfo:
    """What :func:`compare_runs` knows about one run folder."""

    path: Path
    name: str
    algo: str
    seed: int | None
    terrain: str
    state: str
    step: int | None
    total_steps: int | None
    metrics: list[dict[str, str]] = field(default_factory=list)
    eval_rows: list[dict[str, str]] = field(default_factory=list)
    error: str | None = None
    tag: str = ""  # a sweep's variant (run.json), e.g. "h512"
    evaluated: str = "–"  # the checkpoint eval/ evaluated, e.g. "best (step 120000)"
    train_eval_steps: int | None = None  # control steps of each training-time evaluation run
    trained_on: str = "–"  # the machines of its training sessions (machines.json)
    input_width: int | None = None  # the policy's input width (layout.json); None: none kept

    @property
    def label(self) -> str:
        """The group the run is reported in (:func:`group_label`)."""
        return group_label(self.algo, self.tag)

    def series(self, column: str) -> tuple[np.ndarray, np.ndarray]:
        """(steps, values) of one ``metrics.csv`` column, its finite points only."""
        pts = [(_float(r.get("step")), _float(r.get(column))) for r in self.metrics if column in r]
        arr = np.array(
            [(s, v) for s, v in pts if math.isfinite(s) and math.isfinite(v)], dtype=float
        ).reshape(-1, 2)
        return arr[:, 0], arr[:, 1]

    def curve(self) -> tuple[np.ndarray, np.ndarray, str]:
        """(steps, returns, column) of the reward curve: eval_return, else train_return."""
        for column in ("eval_return", "train_return", "episode_return", "return"):
            steps, values = self.series(column)
            if steps.size:
                return steps, values, column
        return np.zeros(0), np.zeros(0), ""

    def final_return(self) -> float:
        """Last value of the reward curve (NaN when there is none)."""
        _, values, _ = self.curve()
        return float(values[-1]) if values.size else float("nan")

    def wall_time_s(self) -> float:
        vals = [_float(r.get("wall_time_s")) for r in self.metrics]
        vals = [v for v in vals if math.isfinite(v)]
        return max(vals) if vals else float("nan")

    def timed(self) -> bool:
        """Whether the run's training evaluations can time its walk: it trains on flat,
        evaluates full-length runs, and ``metrics.csv`` records ``walk_rate``."""
        from .evaluation import EVAL_STEPS

        return (
            self.terrain == "flat"
            and (self.train_eval_steps or 0) >= EVAL_STEPS
            and any("walk_rate" in row for row in self.metrics)
        )

    def first_walk(self) -> tuple[float, float] | None:
        """Time to walk of a :meth:`timed` run: (step, wall time in s) of its first
        training evaluation with a walking run (``walk_rate`` > 0); ``None`` if none."""
        if not self.timed():
            return None
        for row in self.metrics:
            step, wall = _float(row.get("step")), _float(row.get("wall_time_s"))
            if _float(row.get("walk_rate")) > 0 and math.isfinite(step) and math.isfinite(wall):
                return step, wall
        return None

    def eval_value(self, terrain: str, column: str) -> float:
        for row in self.eval_rows:
            if row.get("terrain") == terrain:
                return _float(row.get(column))
        return float("nan")


def _read_json(path: Path) -> dict[str, Any]:
    """A JSON object file; ``{}`` when missing, a ValueError naming a damaged one (runs
    write these atomically, so a damaged file is not a write in progress)."""
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path} is not valid JSON ({exc})") from None
    except OSError as exc:
        raise ValueError(f"{path} cannot be read ({exc.strerror or exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path} is not a JSON object")
    return data


def _whole(value: Any, what: str, path: Path) -> int | None:
    """``value`` as an int (``None`` stays ``None``), or a ValueError naming ``path``."""
    return None if value is None else integer(f"{path}: {what}", value, noun="a whole number")


def read_run(path: str | os.PathLike[str]) -> RunInfo:
    """Read one run folder (config.json, status.json, metrics.csv, eval/summary.csv); a
    stored run that refers to another store's keeps its own name and ``run.json`` and
    the files of the run it refers to (:func:`htssac.store.stored_files`)."""
    from .store import stored_files

    named = Path(path)
    if not named.is_dir():
        raise FileNotFoundError(f"run folder not found: {named}")
    spec = _read_json(named / RUN_SPEC_FILE)
    path = stored_files(named)
    config = _read_json(path / CONFIG_FILE)
    status = _read_json(path / STATUS_FILE)
    if not config and not (path / METRICS_FILE).is_file():
        raise ValueError(f"{path} is not a run folder (no config.json or metrics.csv)")
    config_file, status_file = path / CONFIG_FILE, path / STATUS_FILE
    total, total_file = status.get("total_steps"), status_file
    if total is None:
        total, total_file = config.get("total_steps"), config_file
    return RunInfo(
        path=path,
        name=named.name,
        algo=str(config.get("algo", "unknown")),
        seed=_whole(config.get("seed"), "seed", config_file),
        terrain=str(config.get("terrain", "flat")),
        state=str(status.get("state", "unknown")),
        step=_whole(status.get("step"), "step", status_file),
        total_steps=_whole(total, "total_steps", total_file),
        metrics=read_csv(path / METRICS_FILE),
        eval_rows=read_csv(path / EVAL_DIR / "summary.csv"),
        error=status.get("error"),
        tag=str(spec.get("tag") or ""),
        evaluated=_evaluated(_read_json(path / EVAL_DIR / EVAL_FILE)),
        train_eval_steps=_whole(config.get("eval_steps"), "eval_steps", config_file),
        trained_on=machines_label(read_machines(path)),
        input_width=_input_width(path / LAYOUT_FILE),
    )


def _input_width(path: Path) -> int | None:
    """The input width of a run's ``layout.json``; ``None`` when it kept none, a
    ValueError naming a damaged one."""
    from .layout import HistoryLayout

    if not path.is_file():
        return None
    try:
        return HistoryLayout.from_json(path).width
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def machines_label(sessions: Sequence[Mapping[str, Any]]) -> str:
    """Where a run was trained, from its ``machines.json`` sessions: each distinct
    machine once, in order, with how many sessions ran on it, e.g. ``"AMD EPYC, 2 CPUs
    (2 sessions) + Intel Xeon @ 2.00GHz, 2 CPUs"``; ``"–"`` for a run that recorded none
    (trained before machines were recorded)."""
    counts: dict[str, int] = {}
    for session in sessions:
        machine = f"{session.get('cpu') or 'unknown CPU'}, {session.get('logical_cpus')} CPUs"
        if session.get("gpu"):
            machine = f"{session['gpu']} ({machine})"
        counts[machine] = counts.get(machine, 0) + 1
    return (
        " + ".join(machine + (f" ({n} sessions)" if n > 1 else "") for machine, n in counts.items())
        or "–"
    )


def _evaluated(eval_meta: Mapping[str, Any]) -> str:
    """Which policy an ``eval.json`` evaluated (from before it was recorded: the latest)."""
    if not eval_meta:
        return "–"
    step = eval_meta.get("checkpoint_step")
    return evaluated_checkpoint(eval_meta) + (f" (step {step})" if step else "")


# --------------------------------------------------------------------------------------
# statistics
# --------------------------------------------------------------------------------------


def t90(df: float) -> float:
    """Quantile 0.90 of Student's t with ``df`` degrees of freedom (80% two-sided)."""
    if not df > 0:
        return float("nan")
    from scipy.stats import t

    return float(t.ppf(0.90, df))


def mean_ci80(values: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean and half-width of the 80% confidence interval of the mean along ``axis``.

    Uses Student's t (n − 1 degrees of freedom); one sample gives a half-width of 0.
    """
    values = np.asarray(values, dtype=float)
    n = values.shape[axis]
    mean = np.nanmean(values, axis=axis)
    if n < 2:
        return mean, np.zeros_like(mean)
    std = np.nanstd(values, axis=axis, ddof=1)
    return mean, t90(n - 1) * std / math.sqrt(n)


def difference_ci80(a: Iterable[float], b: Iterable[float]) -> tuple[float, float, float]:
    """``mean(a) − mean(b)`` and its 80% confidence interval ``(diff, low, high)``.

    Welch's interval (unequal variances, Welch–Satterthwaite degrees of freedom, rounded
    down); NaNs are left out.  Fewer than two finite values on either side: NaN bounds.
    """
    x = np.array([v for v in a if math.isfinite(v)], dtype=float)
    y = np.array([v for v in b if math.isfinite(v)], dtype=float)
    if x.size == 0 or y.size == 0:
        return float("nan"), float("nan"), float("nan")
    diff = float(x.mean() - y.mean())
    if x.size < 2 or y.size < 2:
        return diff, float("nan"), float("nan")
    vx, vy = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    se = math.sqrt(vx + vy)
    if se == 0:
        return diff, diff, diff
    df = (vx + vy) ** 2 / (vx**2 / (x.size - 1) + vy**2 / (y.size - 1))
    half = t90(max(1, int(df))) * se
    return diff, diff - half, diff + half


def mean_std(values: Iterable[float]) -> tuple[float, float, int]:
    vals = np.array([v for v in values if math.isfinite(v)], dtype=float)
    if vals.size == 0:
        return float("nan"), float("nan"), 0
    std = float(vals.std(ddof=1)) if vals.size > 1 else 0.0
    return float(vals.mean()), std, int(vals.size)


def _fmt_pm(mean: float, std: float, n: int, digits: int = 3) -> str:
    if n == 0 or not math.isfinite(mean):
        return "–"
    if n == 1:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


# --------------------------------------------------------------------------------------
# the report
# --------------------------------------------------------------------------------------


def _groups(runs: Sequence[RunInfo]) -> dict[str, list[RunInfo]]:
    out: dict[str, list[RunInfo]] = {}
    for run in runs:
        out.setdefault(run.label, []).append(run)
    order = {name: i for i, name in enumerate(ALGO_ORDER)}
    return dict(
        sorted(out.items(), key=lambda kv: (order.get(algo_label(kv[1][0].algo), 99), kv[0]))
    )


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


def _plot_reward_curves(groups: Mapping[str, list[RunInfo]], path: Path) -> bool:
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


def _plot_walking(groups: Mapping[str, list[RunInfo]], path: Path) -> bool:
    """How the :meth:`RunInfo.timed` runs learn to walk: the speed and walk rate of their
    training-time evaluations against steps, mean and 80% band over seeds."""
    from .evaluation import WALK_SPEED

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


def _terrains(runs: Sequence[RunInfo]) -> list[str]:
    order = ["flat", "slope", "stairs", "rough"]
    seen = {row.get("terrain", "") for run in runs for row in run.eval_rows}
    seen.discard("")
    return [t for t in order if t in seen] + sorted(seen - set(order))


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


def _plot_speed(groups: Mapping[str, list[RunInfo]], terrains: Sequence[str], path: Path) -> None:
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


def _plot_stability(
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


def _plot_energy(groups: Mapping[str, list[RunInfo]], terrains: Sequence[str], path: Path) -> None:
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
    from .evaluation import Trace

    found = []
    for run in runs:
        file = run.path / EVAL_DIR / terrain / trace_file(0)
        if file.is_file():
            found.append((run, Trace.read_npz(file, terrain, 0)))
    return found


TracesByTerrain = Mapping[str, Mapping[str, list[tuple[RunInfo, Any]]]]
"""terrain → method → (run, trace) of each run's stored evaluation episode 0."""


def _stored_traces(groups: Mapping[str, list[RunInfo]], terrains: Sequence[str]) -> TracesByTerrain:
    """Every stored episode-0 trace, read once for all the figures that draw them."""
    return {
        terrain: {label: _first_traces(runs, terrain) for label, runs in groups.items()}
        for terrain in terrains
    }


def _plot_trajectories(traces: TracesByTerrain, path: Path) -> bool:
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


def _plot_gait(traces: TracesByTerrain, path: Path) -> bool:
    """Foot contacts on flat (Fig. 14): for each method its first run's evaluation
    episode 0, the first :data:`GAIT_SECONDS`, with each foot's stance fraction over the
    whole episode.  False when no run has a stored flat trace."""
    from .evaluation import LEG_NAMES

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
            [f"{name} {d:.0%}" for name, d in zip(LEG_NAMES, duty, strict=False)],
        )
        ax.set_ylim(-0.6, contacts.shape[1] - 0.4)
        ax.set_xlim(0.0, t[-1] if n > 1 else 1.0)
        ax.set_title(f"{label} ({run.name}): stance in black; stance fraction per foot", fontsize=9)
    axes[-1, 0].set_xlabel("time (s)")
    atomic_savefig(fig, path)
    return True


def compare_runs(
    run_dirs: Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    title: str = "htssac comparison",
    baseline: str | None = None,
) -> dict[str, Any]:
    """Write ``out_dir/report.md`` (+ ``report.html``, ``report.json``, CSV tables, PNGs).

    Every run folder is listed, whatever its state.  ``baseline``: the method (a group
    label, e.g. ``"SAC"`` or ``"TD-SAC h256"``) that every other one is compared with,
    per terrain, with Welch's 80% interval; by default SAC where the runs hold it and
    another method.  Returns the report's data.
    """
    if not run_dirs:
        raise ValueError("compare needs at least one run folder")
    runs = [read_run(p) for p in run_dirs]
    names = [r.name for r in runs]
    dups = {n for n in names if names.count(n) > 1}
    for run in runs:
        if run.name in dups:
            run.name = f"{run.path.parent.name}/{run.path.name}"
    groups = _groups(runs)
    baseline = _baseline(groups, baseline)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    terrains = _terrains(runs)

    # ---- runs table
    run_rows = []
    for run in runs:
        run_rows.append(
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
        )
    run_cols = list(run_rows[0].keys())
    atomic_write_csv(out / "runs.csv", run_rows, run_cols)

    # ---- Table 3: final rewards
    final_rows = []
    for label, rs in groups.items():
        m, s, n = mean_std(r.final_return() for r in rs)
        best = max(
            (r.final_return() for r in rs if math.isfinite(r.final_return())), default=float("nan")
        )
        final_rows.append(
            {
                "method": label,
                "runs": len(rs),
                "final_mean": m,
                "final_std": s,
                "best": best,
                "n": n,
                "final return": _fmt_pm(m, s, n, 2),
                "paper": f"{PAPER_FINAL_REWARD[label]:.2f}"
                if label in PAPER_FINAL_REWARD
                else None,
            }
        )
    atomic_write_csv(
        out / "final_rewards.csv",
        final_rows,
        ["method", "runs", "n", "final_mean", "final_std", "best"],
    )

    # ---- Table 5 (yaw MSE) and Fig. 10 (speed) per terrain
    def per_terrain(column: str, digits: int) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
        pretty, raw = [], []
        for label, rs in groups.items():
            prow: dict[str, Any] = {"method": label}
            rrow: dict[str, Any] = {"method": label}
            all_vals = []
            for terrain in terrains:
                vals = [r.eval_value(terrain, column) for r in rs]
                m, s, n = mean_std(vals)
                prow[terrain] = _fmt_pm(m, s, n, digits)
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

    raw_cols = (
        ["method"] + [f"{t}_{s}" for t in terrains for s in ("mean", "std", "n")] + ["all_mean"]
    )
    speed_pretty, speed_raw = per_terrain("speed_mean", 3)
    yaw_pretty, yaw_raw = per_terrain("yaw_mse", 5)
    fall_pretty, fall_raw = per_terrain("fall_rate", 2)
    roll_pretty, roll_raw = per_terrain("peak_roll", 2)
    pitch_pretty, pitch_raw = per_terrain("peak_pitch", 2)
    ydev_pretty, ydev_raw = per_terrain("y_dev", 3)
    yvar_pretty, yvar_raw = per_terrain("y_var", 4)
    energy_pretty, energy_raw = per_terrain("energy", 0)
    cot_pretty, cot_raw = per_terrain("energy_per_m", 1)
    if terrains:
        atomic_write_csv(out / "speed.csv", speed_raw, raw_cols)
        atomic_write_csv(out / "yaw_mse.csv", yaw_raw, raw_cols)
        atomic_write_csv(out / "fall_rate.csv", fall_raw, raw_cols)
        atomic_write_csv(out / "peak_roll.csv", roll_raw, raw_cols)
        atomic_write_csv(out / "peak_pitch.csv", pitch_raw, raw_cols)
        atomic_write_csv(out / "y_deviation.csv", ydev_raw, raw_cols)
        atomic_write_csv(out / "y_variance.csv", yvar_raw, raw_cols)
        atomic_write_csv(out / "energy.csv", energy_raw, raw_cols)
        atomic_write_csv(out / "energy_per_metre.csv", cot_raw, raw_cols)

    # ---- the paper's question, HTS-SAC − SAC, or any method against a baseline
    diff_rows = _difference_rows(groups, terrains, baseline) if terrains and baseline else []
    if diff_rows:
        atomic_write_csv(out / "differences.csv", diff_rows, _difference_columns())

    # ---- issue 14's question: does each method walk on flat, and how soon
    walk_rows = _walking_rows(groups)
    atomic_write_csv(out / "walking.csv", walk_rows, list(walk_rows[0]))

    # ---- Table 6: input width against reward and speed, where the methods differ in it
    width_rows = _width_rows(groups)
    if width_rows:
        atomic_write_csv(
            out / "input_width.csv",
            width_rows,
            ["method", "width", "runs", "n"]
            + [f"{key}_{stat}" for key, _ in WIDTH_PANELS for stat in ("mean", "std")],
        )

    # ---- plots
    curves_drawn = _plot_reward_curves(groups, out / "reward_curves.png")
    walking_drawn = _plot_walking(groups, out / "walking_curves.png")
    width_drawn = _plot_width(width_rows, out / "input_width.png")
    trajectories_drawn = gait_drawn = False
    if terrains:
        _plot_speed(groups, terrains, out / "speed_per_terrain.png")
        _plot_stability(groups, terrains, out / "stability_per_terrain.png")
        _plot_energy(groups, terrains, out / "energy_per_terrain.png")
        traces = _stored_traces(groups, terrains)
        trajectories_drawn = _plot_trajectories(traces, out / "trajectories.png")
        gait_drawn = _plot_gait(traces, out / "gait_flat.png")

    # ---- Markdown
    from .envs import MAX_TILT
    from .evaluation import EVAL_STEPS
    from .evaluation import MAX_WALKING_FALL_RATE as max_fall
    from .evaluation import WALK_SPEED as walk_speed

    t_cols = ["method"] + terrains + ["all terrains"]
    md = [f"# {title}\n"]
    md.append(
        f"{len(runs)} run(s), {len(groups)} method(s): "
        + ", ".join(f"{k} ×{len(v)}" for k, v in groups.items())
        + ".\n"
    )
    md.append("## Runs\n")
    md.append(markdown_table(run_rows, [c for c in run_cols if c != "path"]))
    md.append(
        "\nWall time is summed over a run's training sessions; `trained on` names their "
        "machines (`–`: not recorded), since one 2-CPU machine can run the same steps 3x "
        "slower than another.\n"
    )
    md.append("\nFolders: " + ", ".join(f"`{r.path}`" for r in runs) + "\n")
    failed = [r for r in runs if r.state == "failed"]
    if failed:
        md.append("\nFailed runs:\n")
        md.extend(f"- `{r.name}`: {r.error or 'no error text'}\n" for r in failed)
    md.append("\n## Training reward (Fig. 6)\n")
    if curves_drawn:
        md.append("![reward curves](reward_curves.png)\n")
        md.append(
            "\nMean over seeds with the 80% confidence band of the mean (Student t); curves are "
            "interpolated onto the step range common to a method's runs.\n"
        )
    else:
        md.append("No run has a reward curve in metrics.csv yet.\n")
    md.append("\n## Final rewards (Table 3)\n")
    md.append(markdown_table(final_rows, ["method", "runs", "final return", "best", "paper"]))
    md.append(
        "\nMean ± sample std over runs of the last logged return (the reward-curve column "
        "above); `paper`: the paper's final cumulative training rewards, 20 runs each.\n"
    )
    md.append("\n## Does it walk? Flat ground, mean over seeds, and time to walk\n")
    md.append(_walking_table(walk_rows))
    if walking_drawn:
        md.append("\n![learning to walk](walking_curves.png)\n")
    md.append(
        f"\nA method walks when the mean flat speed of its seeds evaluated on flat is ≥ "
        f"{walk_speed} m/s and their mean flat fall rate ≤ {max_fall:.0%}; the fall rate's "
        "80% interval is Student's t over seeds, clipped to [0, 1]: an interval that holds "
        f"{max_fall:.0%} leaves the verdict to more seeds or runs. Time to walk: "
        "the training step and wall time (summed over a run's sessions, each on its own "
        "machine) of a run's first training evaluation with a walking run (the full "
        f"{EVAL_STEPS}-step run without a fall at ≥ {walk_speed} m/s), median over the runs "
        f"that walked; only runs trained on flat with {EVAL_STEPS}-step evaluations are "
        "timed. The figure shows those runs' training evaluations (the deterministic "
        "policy of each epoch), mean and 80% band over seeds.\n"
    )
    if width_rows:
        md.append("\n## Input width against reward and speed (Table 6)\n")
        if width_drawn:
            md.append("![input width](input_width.png)\n\n")
        md.append(
            markdown_table(
                width_rows,
                [
                    "method",
                    "input width",
                    "runs",
                    "final return",
                    "flat speed (m/s)",
                    "flat fall rate",
                ],
            )
        )
        md.append(
            "\nInput width: the policy's input (`layout.json`: every channel's history "
            "length, summed); mean ± sample std over seeds of the final return (as in "
            "Table 3) and of the flat evaluation's speed and fall rate.\n"
        )
    if terrains:
        md.append("\n## Average forward speed per terrain, m/s (Fig. 10)\n")
        md.append("![speed per terrain](speed_per_terrain.png)\n\n")
        md.append(markdown_table(speed_pretty, [*t_cols, "paper"]))
        md.append(
            "\nSpeed = forward distance / the full run's duration (steps × dt), also for runs "
            "that fell early; `paper`: the paper's average over all terrains (DDPG and PPO did "
            "not converge there).\n"
        )
        if diff_rows:
            md.append(f"\n## Each method − {baseline}, per terrain\n")
            md.append(_difference_table(diff_rows))
            md.append(
                f"\nDifference of the means over seeds (method − {baseline}) with Welch's "
                "80% interval, of the speed, the fall rate and the energy per metre; an "
                "interval that holds 0 does not tell the two apart. – where a side has no "
                "value; no interval where a side has one seed.\n"
            )
        md.append("\n## Fall rate per terrain\n")
        md.append("![fall rate and errors per terrain](stability_per_terrain.png)\n\n")
        md.append(markdown_table(fall_pretty, t_cols))
        md.append(
            _table_pair(
                "Peak roll and peak pitch per terrain, rad",
                ("Peak roll", roll_pretty),
                ("Peak pitch", pitch_pretty),
                t_cols,
            )
        )
        md.append(
            "\nThe largest |roll| and |pitch| of each evaluation run, mean over a seed's runs, "
            "then mean ± std over seeds; a run that tipped over passes the fall rule's "
            f"{MAX_TILT} rad limit at its last step, so read them beside the fall rate. – where "
            "the runs were evaluated before these columns existed.\n"
        )
        md.append("\n## Yaw-angle MSE per terrain, rad² (Table 5)\n")
        md.append(markdown_table(yaw_pretty, t_cols))
        md.append(
            _table_pair(
                "Lateral (Y) deviation and its variance per terrain, m and m² (Table 5)",
                ("Mean lateral deviation |y − y₀| (m)", ydev_pretty),
                ("Variance of y (m²)", yvar_pretty),
                t_cols,
            )
        )
        if trajectories_drawn:
            md.append("\n## Paths and heading, evaluation episode 0 (Figs. 11–13)\n")
            md.append("![paths and yaw](trajectories.png)\n")
        if gait_drawn:
            md.append("\n## Foot contacts on flat (Fig. 14)\n")
            md.append("![gait](gait_flat.png)\n")
        md.append(
            _table_pair(
                "Energy per run (J) and per metre forward (J/m) per terrain (Figs. 17–19)",
                ("Energy per run (J)", energy_pretty),
                ("Energy per metre forward (J/m)", cot_pretty),
                t_cols,
            )
        )
        md.append("\n![energy per terrain](energy_per_terrain.png)\n")
        md.append(
            "\nEnergy = Σ|τ·ω|·dt over a run (it ends at a fall); per metre = all runs' "
            "energy over all runs' forward distance (the cost of transport), blank where "
            "the robot went nowhere.\n"
        )
    else:
        md.append("\nNo run has evaluation tables (eval/summary.csv); run `htssac evaluate`.\n")
    md_text = tidy_markdown("".join(md))
    atomic_write_text(out / "report.md", md_text)
    atomic_write_text(out / "report.html", _markdown_to_html(md_text, title))
    data = {
        "title": title,
        "runs": [{k: v for k, v in row.items()} for row in run_rows],
        "final_rewards": final_rows,
        "speed": speed_raw,
        "yaw_mse": yaw_raw,
        "fall_rate": fall_raw,
        "peak_roll": roll_raw,
        "peak_pitch": pitch_raw,
        "y_deviation": ydev_raw,
        "y_variance": yvar_raw,
        "energy": energy_raw,
        "energy_per_metre": cot_raw,
        "baseline": baseline,
        "differences": diff_rows,
        "walking": walk_rows,
        "input_width": width_rows,
        "terrains": terrains,
    }
    atomic_write_json(out / "report.json", data)
    return data


# evaluation column → (its name in the difference table's CSV, its header, decimals shown)
DIFFERENCE_COLUMNS = (
    ("speed_mean", "speed", "speed (m/s)", 2),
    ("fall_rate", "fall_rate", "fall rate", 2),
    ("energy_per_m", "energy_per_m", "energy per metre (J/m)", 0),
)


def _baseline(groups: Mapping[str, list[RunInfo]], baseline: str | None) -> str | None:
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
    stats = ("", "_baseline", "_diff", "_ci80_low", "_ci80_high")
    keys = [f"{key}{stat}" for _, key, _, _ in DIFFERENCE_COLUMNS for stat in stats]
    return ["method", "baseline", "terrain", "n", "n_baseline", *keys]


def _difference_rows(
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


def _difference_table(rows: Sequence[Mapping[str, Any]]) -> str:
    def shown(row: Mapping[str, Any], key: str, digits: int) -> str:
        diff, low, high = (row[f"{key}{s}"] for s in ("_diff", "_ci80_low", "_ci80_high"))
        if not math.isfinite(diff):
            return "–"
        if not (math.isfinite(low) and math.isfinite(high)):
            return f"{diff:+.{digits}f}"
        return f"{diff:+.{digits}f} [{low:+.{digits}f}, {high:+.{digits}f}]"

    headers = [header for _, _, header, _ in DIFFERENCE_COLUMNS]
    table = [
        {
            "method": row["method"],
            "terrain": row["terrain"],
            "seeds": f"{row['n']} vs {row['n_baseline']}",
            **{h: shown(row, key, d) for (_, key, h, d) in DIFFERENCE_COLUMNS},
        }
        for row in rows
    ]
    return markdown_table(table, ["method", "terrain", "seeds", *headers])


def _table_pair(
    heading: str,
    first: tuple[str, Sequence[Mapping[str, Any]]],
    second: tuple[str, Sequence[Mapping[str, Any]]],
    columns: Sequence[str],
) -> str:
    """A report section of two tables with the same columns, each under its label."""
    parts = [f"\n## {heading}\n"]
    for label, rows in (first, second):
        parts.append(f"\n{label}:\n\n{markdown_table(rows, columns)}")
    return "".join(parts)


def _walking_rows(groups: Mapping[str, list[RunInfo]]) -> list[dict[str, Any]]:
    """Per method: flat speed and fall rate, means over its seeds evaluated on flat;
    whether it walks (:func:`htssac.evaluation.method_walks`; ``None`` without a flat
    evaluation); how many of its :meth:`RunInfo.timed` runs walked in a training
    evaluation, and their median time to walk.  The fall rate's 80% interval is over
    seeds (Student's t, clipped to [0, 1]; NaN with fewer than two seeds): how near the
    verdict is to its limit."""
    from .evaluation import method_walks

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


def _walking_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """:func:`_walking_rows` as the report's Markdown table."""

    def shown(value: float, digits: int) -> str:
        return f"{value:.{digits}f}" if math.isfinite(value) else "–"

    shown_rows = [
        {
            "method": row["method"],
            "seeds on flat": row["flat_n"],
            "flat speed (m/s)": shown(row["flat_speed"], 3),
            "flat fall rate": shown(row["flat_fall_rate"], 2),
            "fall rate, 80% interval": (
                f"[{row['flat_fall_rate_ci80_low']:.2f}, {row['flat_fall_rate_ci80_high']:.2f}]"
                if math.isfinite(row["flat_fall_rate_ci80_low"])
                else "–"
            ),
            "walks": {True: "yes", False: "no", None: "–"}[row["walks"]],
            "walked in training": f"{row['runs_walked_in_training']} of {row['timed_runs']}",
            "time to walk (steps)": shown(row["walk_step_median"], 0),
            "time to walk (min)": shown(row["walk_min_median"], 1),
        }
        for row in rows
    ]
    return markdown_table(shown_rows, list(shown_rows[0]))


def _width_rows(groups: Mapping[str, list[RunInfo]]) -> list[dict[str, Any]]:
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
                "final return": _fmt_pm(*final, 1),
                "flat speed (m/s)": _fmt_pm(*speed, 3),
                "flat fall rate": _fmt_pm(*fall, 2),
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


WIDTH_PANELS = (
    ("final", "final training return"),
    ("flat_speed", "flat speed (m/s)"),
    ("flat_fall_rate", "flat fall rate"),
)


def _plot_width(rows: Sequence[Mapping[str, Any]], path: Path) -> bool:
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


def _markdown_to_html(md: str, title: str) -> str:
    """A tiny Markdown → HTML conversion covering what :func:`compare_runs` writes."""
    body: list[str] = []
    table: list[str] = []

    def flush_table() -> None:
        if not table:
            return
        rows = [r.strip().strip("|").split(" | ") for r in table if not r.startswith("|---")]
        body.append("<table>")
        for i, cells in enumerate(rows):
            tag = "th" if i == 0 else "td"
            body.append(
                "<tr>"
                + "".join(f"<{tag}>{html.escape(c.strip())}</{tag}>" for c in cells)
                + "</tr>"
            )
        body.append("</table>")
        table.clear()

    for line in md.splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        flush_table()
        if line.startswith("# "):
            body.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("## "):
            body.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("!["):
            alt, src = line[2:].split("](", 1)
            body.append(f'<img alt="{html.escape(alt)}" src="{html.escape(src.rstrip(")"))}">')
        elif line.startswith("- "):
            body.append(f"<li>{html.escape(line[2:])}</li>")
        elif line.strip():
            body.append(f"<p>{html.escape(line)}</p>")
    flush_table()
    style = "table{border-collapse:collapse}td,th{border:1px solid #999;padding:2px 6px}"
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
    )
