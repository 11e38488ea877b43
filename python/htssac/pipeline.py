"""The paper's flow end to end (Fig. 3), resumable stage by stage.

Stages, each writing into ``RUN_DIR``:

1. ``collect``  – SAC on flat ground collects the initial replay buffer D
   (``collect/replay.npz``; the paper's 10,000 transitions are SAC's start steps);
2. ``select``   – knnmi's four conditions on D → ``selection/`` (selection.json, plots,
   threshold-grid table, ``layout.json``);
3. ``train``    – HTS-SAC on the heterogeneous layout → ``hts-sac/``; optional baselines
   (``--baselines sac,td-sac``) with the same budget → ``sac/`` …;
4. ``evaluate`` – forward runs on the terrains → ``<run>/eval/``;
5. ``report``   – ``report/report.md`` comparing the trained runs, and ``pipeline.md``.

A finished stage leaves ``stages/<stage>.json``; re-running the same command skips it, and
an interrupted training resumes from its last checkpoint.  ``pipeline.json`` records the
resolved settings: a re-run with different settings is refused (use another ``--out``).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from .checks import positive_int
from .experiments.report import compare_runs
from .fileio import atomic_write_json, atomic_write_text, check_output_folder
from .outputs import markdown_table
from .training.run_folder import LAYOUT_FILE, REPLAY_FILE, train_or_resume

STAGES = ("collect", "select", "train", "evaluate", "report")


@dataclass
class PipelineSettings:
    """Every knob of one pipeline run (the profiles fill them in)."""

    profile: str = "quick"
    seed: int = 0
    # stage 1: buffer collection (SAC on flat ground)
    buffer_steps: int = 2000
    collect_start_steps: int | None = None  # default: all of buffer_steps (paper)
    # stage 2: selection
    thresholds: dict[str, float] | str | None = None  # None: knnmi's defaults
    alpha: float = 0.05
    permutations: int | None = None
    max_delay: int = 10
    grid: str | None = "default"  # "default": θ_c and θ_d around the used values
    # stage 3: training
    hts_steps: int = 3000
    encoder: str = "flat"
    baselines: tuple[str, ...] = ()
    train_overrides: dict[str, Any] = field(default_factory=dict)
    config_path: str | None = None
    # stage 4: evaluation
    terrains: tuple[str, ...] = ("flat", "slope", "stairs", "rough")
    eval_steps: int = 300
    eval_episodes: int = 1
    gif: bool = False

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["baselines"] = list(self.baselines)
        d["terrains"] = list(self.terrains)
        return d


QUICK_TRAIN = {
    "hidden_sizes": (64, 64),
    "batch_size": 64,
    "steps_per_epoch": 1000,
    "start_steps": 1000,
    "update_after": 1000,
    "update_every": 50,
    "replay_size": 100_000,
    "eval_episodes": 1,
    "eval_steps": 300,
    "progress": False,
}
"""Training overrides of the ``quick`` profile (sized for a 2-core CPU, under 10 min)."""

PAPER_TRAIN = {
    "hidden_sizes": (256, 256),
    "steps_per_epoch": 5000,
    "start_steps": 10_000,
    "update_after": 1000,
    "update_every": 50,
    "gamma": 0.999,
    "eval_episodes": 1,
    "eval_steps": 1000,
    "env_options": {"xy_channels": "velocity", "w_v": 100.0},
}
"""Training overrides of the ``paper`` profile: the walking recipe of ``configs/paper.toml``
(docs/learning/), which a test keeps in agreement with this table."""


def profile_settings(profile: str) -> PipelineSettings:
    """The defaults of ``quick`` (minutes on 2 CPU cores) or ``paper`` (the paper's sizes)."""
    if profile == "quick":
        return PipelineSettings(
            profile="quick",
            buffer_steps=4000,
            hts_steps=15_000,
            eval_steps=1000,
            train_overrides=dict(QUICK_TRAIN),
        )
    if profile == "paper":
        return PipelineSettings(
            profile="paper",
            buffer_steps=10_000,
            hts_steps=150_000,  # the walking budget (docs/learning/): ~45 min on 2 cores
            eval_steps=1000,
            eval_episodes=3,
            gif=True,
            train_overrides=dict(PAPER_TRAIN),
        )
    raise ValueError(f"unknown profile {profile!r}; valid: quick, paper")


# --------------------------------------------------------------------------------------
# stage bookkeeping
# --------------------------------------------------------------------------------------


def _marker(run_dir: Path, stage: str) -> Path:
    return run_dir / "stages" / f"{stage}.json"


def stage_done(run_dir: str | os.PathLike[str], stage: str) -> bool:
    """Whether ``stage`` finished in ``run_dir`` (its marker file exists)."""
    return _marker(Path(run_dir), stage).is_file()


def _mark(run_dir: Path, stage: str, wall: float, **info: Any) -> None:
    atomic_write_json(
        _marker(run_dir, stage),
        {"stage": stage, "wall_time_s": wall, "finished_at": time.time(), **info},
    )


# --------------------------------------------------------------------------------------
# the pipeline
# --------------------------------------------------------------------------------------


def network_input_width(policy: Any) -> int | None:
    """Input width of the policy network: the ``in_features`` of the actor's first
    ``nn.Linear`` for a flat encoder, else the sum over its input encoders."""
    try:
        import torch.nn as nn
    except ImportError:
        return None
    actor = getattr(getattr(policy, "_agent", None), "actor", None)
    if actor is None:
        return None
    first = next((m for m in actor.modules() if isinstance(m, nn.Linear)), None)
    width = getattr(getattr(policy, "layout", None), "width", None)
    if first is not None and first.in_features == width:
        return int(first.in_features)
    # grouped encoders: probe that the actor takes exactly `width` inputs
    import torch

    try:
        with torch.no_grad():
            actor.deterministic(torch.zeros(1, int(width)))
    except (RuntimeError, IndexError, ValueError):
        return None
    return int(width) if width is not None else None


def _default_train_fn() -> Callable[..., Any]:
    from htssac.training import train

    return train


def _config(settings: PipelineSettings, **fields: Any) -> Any:
    from htssac.training import TrainConfig

    base = TrainConfig.from_toml(settings.config_path) if settings.config_path else TrainConfig()
    over = dict(settings.train_overrides)
    over.update(fields)
    return base.with_overrides(over)


def run_pipeline(
    run_dir: str | os.PathLike[str],
    settings: PipelineSettings,
    train_fn: Callable[..., Any] | None = None,
    select_fn: Callable[..., Any] | None = None,
    policy_loader: Callable[[Path], Any] | None = None,
    log: Callable[[str], None] | None = print,
) -> dict[str, Any]:
    """Run (or resume) the pipeline into ``run_dir``; returns the summary (``pipeline.json``).

    ``train_fn``, ``select_fn`` and ``policy_loader`` replace
    :func:`htssac.training.train`, :func:`htssac.knnmi.select` and
    :func:`htssac.training.load_policy` (tests).
    """
    from .evaluation import evaluate_run, parse_terrains
    from .knnmi.selection import check_selection_args, run_selection
    from .layout import HistoryLayout

    run = Path(run_dir)
    check_output_folder(run, "pipeline folder")
    settings = replace(settings, terrains=tuple(parse_terrains(list(settings.terrains))))
    for name in ("buffer_steps", "hts_steps", "eval_steps", "eval_episodes"):
        positive_int(name, getattr(settings, name))
    if settings.baselines:
        from htssac.training import ALGOS

        bad = [a for a in settings.baselines if a not in ALGOS]
        if bad:
            raise ValueError(f"unknown baseline algorithm(s) {bad}; valid: {list(ALGOS)}")
        for algo in settings.baselines:  # refused now, not after hours of HTS-SAC
            if algo != "hts-sac":
                fields = dict(algo=algo, terrain="flat", seed=settings.seed)
                _config(settings, **fields, total_steps=settings.hts_steps).validate()
    # the select stage's settings, refused now rather than after the collect stage
    check_selection_args(
        settings.thresholds, settings.grid, settings.max_delay, settings.alpha,
        settings.permutations, settings.seed,
    )  # fmt: skip
    wanted = json.loads(json.dumps(settings.to_dict()))
    manifest_path = run / "pipeline.json"
    if manifest_path.is_file():
        try:
            old = json.loads(manifest_path.read_text()).get("settings")
        except (ValueError, AttributeError):
            old = None
        # a start refused before any stage finished or any training checkpointed binds
        # nothing: the corrected command runs with its own settings
        started = any(stage_done(run, st) for st in STAGES) or any(run.glob("*/checkpoints/*"))
        if old is not None and old != wanted and started:
            diff = sorted(k for k in set(old) | set(wanted) if old.get(k) != wanted.get(k))
            raise ValueError(
                f"{run} holds a pipeline run with other settings ({', '.join(diff)}); "
                "re-run with the same options to resume, or use another --out"
            )
    run.mkdir(parents=True, exist_ok=True)  # only once every setting is accepted
    manifest: dict[str, Any] = {"settings": wanted, "stages": {}}
    atomic_write_json(manifest_path, manifest)
    train_fn = train_fn or _default_train_fn()
    t_all = time.perf_counter()

    def say(msg: str) -> None:
        if log:
            log(msg)

    def stage(name: str, index: int) -> bool:
        if stage_done(run, name):
            say(f"[{index}/5] {name}: done already, skipped")
            return False
        say(f"[{index}/5] {name} ...")
        return True

    # 1. collect -------------------------------------------------------------------------
    collect = run / "collect"
    if stage("collect", 1):
        t0 = time.perf_counter()
        start = settings.collect_start_steps
        cfg = _config(
            settings,
            algo="sac",
            terrain="flat",
            seed=settings.seed,
            total_steps=settings.buffer_steps,
            start_steps=settings.buffer_steps if start is None else start,
            save_replay=True,
        )
        how = train_or_resume(cfg, collect, train_fn, say)
        if not (collect / REPLAY_FILE).is_file():
            raise FileNotFoundError(f"buffer collection wrote no {collect / 'replay.npz'}")
        _mark(run, "collect", time.perf_counter() - t0, how=how)
        say(
            f"      {settings.buffer_steps} transitions in {collect / 'replay.npz'} ({time.perf_counter() - t0:.0f} s)"
        )

    # 2. select --------------------------------------------------------------------------
    sel_dir = run / "selection"
    if stage("select", 2):
        t0 = time.perf_counter()
        summary = run_selection(
            collect / REPLAY_FILE,
            sel_dir,
            thresholds=settings.thresholds,
            grid=settings.grid,
            max_delay=settings.max_delay,
            alpha=settings.alpha,
            permutations=settings.permutations,
            seed=settings.seed,
            select_fn=select_fn,
            log=(lambda m: say("      " + m)) if log else None,
        )
        _mark(run, "select", time.perf_counter() - t0, width=summary["width"])

    layout_path = sel_dir / "layout.json"
    layout = HistoryLayout.from_json(layout_path)

    # 3. train ---------------------------------------------------------------------------
    algos = ["hts-sac", *[a for a in settings.baselines if a != "hts-sac"]]
    runs = {a: run / a for a in algos}
    if stage("train", 3):
        t0 = time.perf_counter()
        hows = {}
        for algo in algos:
            fields: dict[str, Any] = dict(
                algo=algo, terrain="flat", seed=settings.seed, total_steps=settings.hts_steps
            )
            if algo == "hts-sac":
                fields.update(layout=str(layout_path.resolve()), encoder=settings.encoder)
            say(f"      {algo}: {settings.hts_steps} steps")
            t1 = time.perf_counter()
            hows[algo] = train_or_resume(_config(settings, **fields), runs[algo], train_fn, say)
            say(f"      {algo}: {hows[algo]} in {time.perf_counter() - t1:.0f} s")
        _mark(run, "train", time.perf_counter() - t0, runs=hows)

    # 4. evaluate ------------------------------------------------------------------------
    if stage("evaluate", 4):
        t0 = time.perf_counter()
        for algo in algos:
            policy = policy_loader(runs[algo]) if policy_loader else None
            res = evaluate_run(
                runs[algo],
                terrains=list(settings.terrains),
                steps=settings.eval_steps,
                episodes=settings.eval_episodes,
                gif=settings.gif,
                seed=settings.seed,
                policy=policy,
                log=(lambda m: say("      " + m)) if log else None,
            )
            say(
                f"      {algo}: average speed {res['speed_all_terrains']:.3f} m/s over {len(settings.terrains)} terrain(s)"
            )
        _mark(run, "evaluate", time.perf_counter() - t0)

    # 5. report --------------------------------------------------------------------------
    if policy_loader is None:
        from htssac.training import load_policy as policy_loader  # type: ignore[no-redef]
    hts_policy = policy_loader(runs["hts-sac"])
    checks = {
        "selection_width": int(
            sum(json.loads((sel_dir / "selection.json").read_text())["history_lengths"].values())
        ),
        "layout_width": layout.width,
        "run_layout_width": HistoryLayout.from_json(runs["hts-sac"] / LAYOUT_FILE).width,
        "policy_layout_width": int(hts_policy.layout.width),
        "network_input_width": network_input_width(hts_policy),
    }
    widths = {v for v in checks.values() if v is not None}
    checks["consistent"] = len(widths) == 1
    if stage("report", 5):
        t0 = time.perf_counter()
        compare_runs(
            [runs[a] for a in algos], run / "report", title=f"htssac pipeline ({settings.profile})"
        )
        _mark(run, "report", time.perf_counter() - t0)

    stages = {}
    for name in STAGES:
        try:
            stages[name] = json.loads(_marker(run, name).read_text())
        except (OSError, ValueError):
            stages[name] = None
    manifest = {
        "settings": wanted,
        "stages": stages,
        "widths": checks,
        "runs": {a: str(p) for a, p in runs.items()},
        "wall_time_s_this_call": time.perf_counter() - t_all,
        "wall_time_s_stages": sum((s or {}).get("wall_time_s", 0.0) for s in stages.values()),
    }
    atomic_write_json(manifest_path, manifest)
    atomic_write_text(run / "pipeline.md", _pipeline_markdown(run, manifest))
    if not checks["consistent"]:
        raise ValueError(f"widths disagree: {checks}")
    say(
        f"pipeline done: input width {layout.width} (uniform 10-step: {10 * layout.n_channels}); "
        f"stages took {manifest['wall_time_s_stages']:.0f} s; see {run / 'pipeline.md'}"
    )
    return manifest


def _pipeline_markdown(run: Path, manifest: Mapping[str, Any]) -> str:
    s = manifest["settings"]
    rows = []
    for name in STAGES:
        info = manifest["stages"].get(name) or {}
        wall = info.get("wall_time_s")
        rows.append(
            {
                "stage": name,
                "done": "yes" if info else "no",
                "wall time (s)": wall if isinstance(wall, float) else math.nan,
            }
        )
    w = manifest["widths"]
    md = [
        f"# htssac pipeline, profile `{s['profile']}`\n\n",
        f"Seed {s['seed']}; buffer {s['buffer_steps']} transitions; training {s['hts_steps']} steps "
        f"per run; evaluation {s['eval_episodes']} × {s['eval_steps']} steps on {', '.join(s['terrains'])}.\n\n",
        markdown_table(rows, ["stage", "done", "wall time (s)"]),
        f"\nInput width: selection {w['selection_width']}, layout {w['layout_width']}, "
        f"network {w['network_input_width']} (consistent: {w['consistent']}).\n\n",
        "- initial replay buffer D (SAC on flat): `collect/replay.npz`\n",
        "- selection report: [selection/summary.md](selection/summary.md), threshold grid "
        "(Table 6): [selection/threshold_grid.md](selection/threshold_grid.md)\n",
        "- layout: [selection/layout.json](selection/layout.json)\n",
    ]
    for algo, path in manifest["runs"].items():
        rel = Path(path).name
        md.append(
            f"- {algo} run: `{rel}/`, evaluation [{rel}/eval/summary.md]({rel}/eval/summary.md)\n"
        )
    md.append("- comparison: [report/report.md](report/report.md)\n")
    return "".join(md)


def settings_from_args(
    profile: str,
    overrides: Mapping[str, Any],
    train_set: Sequence[str] = (),
) -> PipelineSettings:
    """Profile defaults + command-line overrides (``None`` values ignored)."""
    settings = profile_settings(profile)
    changes = {k: v for k, v in overrides.items() if v is not None}
    if "terrains" in changes and isinstance(changes["terrains"], str):
        from .evaluation import parse_terrains

        changes["terrains"] = tuple(parse_terrains(changes["terrains"]))
    if "baselines" in changes and isinstance(changes["baselines"], str):
        changes["baselines"] = tuple(
            a.strip() for a in changes["baselines"].split(",") if a.strip()
        )
    train_over = dict(settings.train_overrides)
    for item in train_set:
        if "=" not in item:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        train_over[key.strip()] = value.strip()
    changes["train_overrides"] = train_over
    return replace(settings, **changes)
