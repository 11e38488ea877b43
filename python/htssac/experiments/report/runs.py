"""Reading run folders: what a report knows about each run (:class:`RunInfo`), and how
runs are labelled, grouped by method and matched to the terrains they were evaluated on."""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from htssac.checks import integer
from htssac.choices import TERRAIN_NAMES
from htssac.fileio import read_json_file
from htssac.training.run_folder import (
    CONFIG_FILE,
    EVAL_DIR,
    EVAL_FILE,
    LAYOUT_FILE,
    METRICS_FILE,
    RUN_SPEC_FILE,
    STATUS_FILE,
    evaluated_checkpoint,
    read_machines,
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
        from htssac.evaluation import EVAL_STEPS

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


def _read_object(path: Path) -> dict[str, Any]:
    """A run's JSON object file, ``{}`` when it is absent."""
    return read_json_file(path, dict, missing={})


def _whole(value: Any, what: str, path: Path) -> int | None:
    """``value`` as an int (``None`` stays ``None``), or a ValueError naming ``path``."""
    return None if value is None else integer(f"{path}: {what}", value, noun="a whole number")


def read_run(path: str | os.PathLike[str]) -> RunInfo:
    """Read one run folder (config.json, status.json, metrics.csv, eval/summary.csv); a
    stored run that refers to another store's keeps its own name and ``run.json`` and
    the files of the run it refers to (:func:`htssac.experiments.store.stored_files`)."""
    from ..store import stored_files

    named = Path(path)
    if not named.is_dir():
        raise FileNotFoundError(f"run folder not found: {named}")
    spec = _read_object(named / RUN_SPEC_FILE)
    path = stored_files(named)
    config = _read_object(path / CONFIG_FILE)
    status = _read_object(path / STATUS_FILE)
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
        evaluated=_evaluated(_read_object(path / EVAL_DIR / EVAL_FILE)),
        train_eval_steps=_whole(config.get("eval_steps"), "eval_steps", config_file),
        trained_on=machines_label(read_machines(path)),
        input_width=_input_width(path / LAYOUT_FILE),
    )


def _input_width(path: Path) -> int | None:
    """The input width of a run's ``layout.json``; ``None`` when it kept none, a
    ValueError naming a damaged one."""
    from htssac.layout import HistoryLayout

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


def group_runs(runs: Sequence[RunInfo]) -> dict[str, list[RunInfo]]:
    """The runs by method (:attr:`RunInfo.label`), the paper's algorithms first
    (:data:`ALGO_ORDER`), then by label."""
    out: dict[str, list[RunInfo]] = {}
    for run in runs:
        out.setdefault(run.label, []).append(run)
    order = {name: i for i, name in enumerate(ALGO_ORDER)}
    return dict(
        sorted(out.items(), key=lambda kv: (order.get(algo_label(kv[1][0].algo), 99), kv[0]))
    )


def eval_terrains(runs: Sequence[RunInfo]) -> list[str]:
    """The terrains the runs were evaluated on: the four in their usual order, then any
    other by name."""
    seen = {row.get("terrain", "") for run in runs for row in run.eval_rows}
    seen.discard("")
    return [t for t in TERRAIN_NAMES if t in seen] + sorted(seen - set(TERRAIN_NAMES))
