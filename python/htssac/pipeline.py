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

Every run, the collecting SAC's too, trains the recipe ``paper`` (or ``--config``) with
the profile's changes (:data:`PROFILES`) and ``--set`` on top.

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
from .choices import ALGOS, TERRAIN_NAMES
from .experiments.report import compare_runs
from .fileio import atomic_write_json, atomic_write_text, check_output_folder
from .outputs import markdown_table
from .training.config import TrainConfig
from .training.run_folder import LAYOUT_FILE, REPLAY_FILE, train_or_resume

STAGES = ("collect", "select", "train", "evaluate", "report")
MANIFEST_FILE = "pipeline.json"

Log = Callable[[str], None] | None
TrainFn = Callable[..., Any]  # htssac.training.train's signature
PolicyLoader = Callable[[Path], Any]  # a run folder → its policy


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
    # stage 3: training, every run (the collecting SAC too) from the recipe config_path
    hts_steps: int | None = None  # steps of each run; None: the recipe's own budget
    encoder: str | None = None  # HTS-SAC's input network; None: the recipe's
    baselines: tuple[str, ...] = ()
    train_overrides: dict[str, Any] = field(default_factory=dict)  # on top of the recipe
    config_path: str = "paper"  # a packaged recipe's name or a TOML file
    # stage 4: evaluation
    terrains: tuple[str, ...] = TERRAIN_NAMES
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
    "replay_size": 100_000,
    "eval_steps": 300,
    "progress": False,
}
"""What the ``quick`` profile changes of the recipe: sizes for a 2-core CPU (under 10 min),
and no progress bar between the pipeline's own per-stage lines."""

PROFILES: dict[str, dict[str, Any]] = {
    "quick": {
        "buffer_steps": 4000,
        "hts_steps": 15_000,
        "eval_steps": 1000,
        "train_overrides": QUICK_TRAIN,
    },
    "paper": {  # the recipe as it is, its budget too; only the other stages' sizes
        "buffer_steps": 10_000,
        "eval_steps": 1000,
        "eval_episodes": 3,
        "gif": True,
    },
}
"""Each profile's changes to :class:`PipelineSettings`; training starts from the recipe
``config_path`` in every profile, with the profile's ``train_overrides`` on top."""


def describe_profile(profile: str) -> str:
    """What ``profile`` sets, read from :data:`PROFILES`, as the command line's options
    and the recipe's keys (``htssac pipeline --help`` shows it)."""
    changes = PROFILES[profile]
    options = [
        f"--{key.replace('_', '-')}" + ("" if value is True else f" {value}")
        for key, value in changes.items()
        if key != "train_overrides"
    ]
    recipe = changes.get("train_overrides", {})
    on_top = ", ".join(f"{key} = {value!r}" for key, value in recipe.items())
    return f"'{profile}': {' '.join(options)}; " + (
        f"of the recipe: {on_top}" if on_top else "the recipe as it is"
    )


def profile_settings(profile: str) -> PipelineSettings:
    """The settings of profile ``quick`` (minutes on 2 CPU cores) or ``paper`` (the
    paper's sizes): :data:`PROFILES` on top of :class:`PipelineSettings`."""
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; valid: {', '.join(PROFILES)}")
    changes = dict(PROFILES[profile])
    # a copy, so that --set never writes into the profile's table
    changes["train_overrides"] = dict(changes.get("train_overrides", {}))
    return replace(PipelineSettings(profile=profile), **changes)


# --------------------------------------------------------------------------------------
# the runs' training configs
# --------------------------------------------------------------------------------------


def _recipe_config(settings: PipelineSettings, algo: str, **fields: Any) -> TrainConfig:
    """The recipe, the profile's changes and ``--set``, then what the stage fixes: ``algo``
    on flat ground with the pipeline's seed, and ``fields``."""
    stage = {"algo": algo, "terrain": "flat", "seed": settings.seed, **fields}
    recipe = TrainConfig.from_toml(settings.config_path)
    return recipe.with_overrides({**settings.train_overrides, **stage})


def collect_config(settings: PipelineSettings) -> TrainConfig:
    """The config of stage 1: SAC collecting the initial buffer (``buffer_steps``
    transitions, the first ``collect_start_steps`` of them uniform random)."""
    start = settings.collect_start_steps
    return _recipe_config(
        settings,
        "sac",
        total_steps=settings.buffer_steps,
        start_steps=settings.buffer_steps if start is None else start,
        save_replay=True,  # the buffer is the stage's product, whatever the recipe says
    )


def run_config(
    settings: PipelineSettings, algo: str, layout_path: str | os.PathLike[str]
) -> TrainConfig:
    """The config of stage 3's run of ``algo`` (``hts_steps`` steps, or the recipe's);
    HTS-SAC trains on the selected layout ``layout_path`` with ``settings.encoder`` if one
    is given."""
    fields: dict[str, Any] = {}
    if settings.hts_steps is not None:
        fields["total_steps"] = settings.hts_steps
    if algo == "hts-sac":
        fields["layout"] = str(Path(layout_path).resolve())
        if settings.encoder is not None:
            fields["encoder"] = settings.encoder
    if algo == "ppo":
        # PPO has no replay actor to average: the recipe's policy_average is refused for it
        fields["policy_average"] = 0.0
    return _recipe_config(settings, algo, **fields)


def _algos(settings: PipelineSettings) -> list[str]:
    """The runs of stage 3: HTS-SAC, then the baselines."""
    return ["hts-sac", *[a for a in settings.baselines if a != "hts-sac"]]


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


def _say(log: Log, msg: str) -> None:
    if log:
        log(msg)


def _indented(log: Log) -> Log:
    """The log of a stage's own lines, under its ``[i/5]`` line."""
    return (lambda m: log("      " + m)) if log else None


def _begin(run: Path, name: str, log: Log) -> bool:
    """Whether stage ``name`` is still to run (else it is skipped); says which."""
    index = f"[{STAGES.index(name) + 1}/{len(STAGES)}]"
    if stage_done(run, name):
        _say(log, f"{index} {name}: done already, skipped")
        return False
    _say(log, f"{index} {name} ...")
    return True


# --------------------------------------------------------------------------------------
# settings and manifest
# --------------------------------------------------------------------------------------


def _checked(run: Path, settings: PipelineSettings) -> PipelineSettings:
    """``settings`` with the terrains parsed, once every setting is accepted: all are
    refused now, not after hours of the stages before the one that reads them."""
    from .evaluation import parse_terrains
    from .knnmi.selection import check_selection_args

    check_output_folder(run, "pipeline folder")
    settings = replace(settings, terrains=tuple(parse_terrains(list(settings.terrains))))
    for name in ("buffer_steps", "hts_steps", "eval_steps", "eval_episodes"):
        if getattr(settings, name) is not None:
            positive_int(name, getattr(settings, name))
    bad = [a for a in settings.baselines if a not in ALGOS]
    if bad:
        raise ValueError(f"unknown baseline algorithm(s) {bad}; valid: {list(ALGOS)}")
    collect_config(settings).validate()  # reads the recipe
    for algo in _algos(settings)[1:]:  # HTS-SAC's layout is the select stage's product
        run_config(settings, algo, run / "selection" / LAYOUT_FILE).validate()
    check_selection_args(
        settings.thresholds, settings.grid, settings.max_delay, settings.alpha,
        settings.permutations, settings.seed,
    )  # fmt: skip
    return settings


def _start_manifest(run: Path, settings: PipelineSettings) -> dict[str, Any]:
    """Write ``pipeline.json`` with ``settings`` (returned as JSON values); a folder that
    holds a started run with other settings is refused."""
    wanted = json.loads(json.dumps(settings.to_dict()))
    manifest_path = run / MANIFEST_FILE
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
    atomic_write_json(manifest_path, {"settings": wanted, "stages": {}})
    return wanted


def _finish_manifest(
    run: Path,
    wanted: dict[str, Any],
    checks: dict[str, Any],
    runs: Mapping[str, Path],
    t_all: float,
) -> dict[str, Any]:
    """Write the final ``pipeline.json`` (settings, stage markers, widths, runs, times)
    and ``pipeline.md``; returns the manifest."""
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
    atomic_write_json(run / MANIFEST_FILE, manifest)
    atomic_write_text(run / "pipeline.md", _pipeline_markdown(run, manifest))
    return manifest


# --------------------------------------------------------------------------------------
# the stages
# --------------------------------------------------------------------------------------


def _collect(run: Path, settings: PipelineSettings, train_fn: TrainFn, log: Log) -> None:
    """Stage 1: SAC on flat ground writes the initial buffer ``collect/replay.npz``."""
    collect = run / "collect"
    if not _begin(run, "collect", log):
        return
    t0 = time.perf_counter()
    how = train_or_resume(collect_config(settings), collect, train_fn, log)
    if not (collect / REPLAY_FILE).is_file():
        raise FileNotFoundError(f"buffer collection wrote no {collect / REPLAY_FILE}")
    _mark(run, "collect", time.perf_counter() - t0, how=how)
    _say(
        log,
        f"      {settings.buffer_steps} transitions in {collect / REPLAY_FILE} "
        f"({time.perf_counter() - t0:.0f} s)",
    )


def _select(
    run: Path, settings: PipelineSettings, select_fn: Callable[..., Any] | None, log: Log
) -> None:
    """Stage 2: knnmi's four conditions on the buffer → ``selection/`` (``layout.json``)."""
    from .knnmi.selection import run_selection

    if not _begin(run, "select", log):
        return
    t0 = time.perf_counter()
    summary = run_selection(
        run / "collect" / REPLAY_FILE,
        run / "selection",
        thresholds=settings.thresholds,
        grid=settings.grid,
        max_delay=settings.max_delay,
        alpha=settings.alpha,
        permutations=settings.permutations,
        seed=settings.seed,
        select_fn=select_fn,
        log=_indented(log),
    )
    _mark(run, "select", time.perf_counter() - t0, width=summary["width"])


def _train(
    run: Path, settings: PipelineSettings, runs: Mapping[str, Path], train_fn: TrainFn, log: Log
) -> None:
    """Stage 3: HTS-SAC on the selected layout, then each baseline, ``hts_steps`` each."""
    if not _begin(run, "train", log):
        return
    t0 = time.perf_counter()
    layout_path = run / "selection" / LAYOUT_FILE
    hows = {}
    steps = {}
    for algo, folder in runs.items():
        config = run_config(settings, algo, layout_path)
        steps[algo] = config.steps
        _say(log, f"      {algo}: {steps[algo]} steps")
        t1 = time.perf_counter()
        hows[algo] = train_or_resume(config, folder, train_fn, log)
        _say(log, f"      {algo}: {hows[algo]} in {time.perf_counter() - t1:.0f} s")
    _mark(run, "train", time.perf_counter() - t0, runs=hows, steps=steps)


def _evaluate(
    run: Path,
    settings: PipelineSettings,
    runs: Mapping[str, Path],
    policy_loader: PolicyLoader | None,
    log: Log,
) -> None:
    """Stage 4: forward runs of every trained policy on the terrains → ``<run>/eval/``."""
    from .evaluation import evaluate_run

    if not _begin(run, "evaluate", log):
        return
    t0 = time.perf_counter()
    for algo, folder in runs.items():
        res = evaluate_run(
            folder,
            terrains=list(settings.terrains),
            steps=settings.eval_steps,
            episodes=settings.eval_episodes,
            gif=settings.gif,
            seed=settings.seed,
            policy=policy_loader(folder) if policy_loader else None,
            log=_indented(log),
        )
        _say(
            log,
            f"      {algo}: average speed {res['speed_all_terrains']:.3f} m/s over "
            f"{len(settings.terrains)} terrain(s)",
        )
    _mark(run, "evaluate", time.perf_counter() - t0)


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


def _width_checks(run: Path, hts_run: Path, policy_loader: PolicyLoader) -> dict[str, Any]:
    """The input width as each artefact has it: selection, layout, the HTS-SAC run's
    layout, its policy's layout and network; ``consistent`` when they agree."""
    from .layout import HistoryLayout

    sel_dir = run / "selection"
    hts_policy = policy_loader(hts_run)
    selection = json.loads((sel_dir / "selection.json").read_text())
    checks: dict[str, Any] = {
        "selection_width": int(sum(selection["history_lengths"].values())),
        "layout_width": HistoryLayout.from_json(sel_dir / LAYOUT_FILE).width,
        "run_layout_width": HistoryLayout.from_json(hts_run / LAYOUT_FILE).width,
        "policy_layout_width": int(hts_policy.layout.width),
        "network_input_width": network_input_width(hts_policy),
    }
    widths = {v for v in checks.values() if v is not None}
    checks["consistent"] = len(widths) == 1
    return checks


def _report(run: Path, settings: PipelineSettings, runs: Mapping[str, Path], log: Log) -> None:
    """Stage 5: ``report/`` comparing the trained runs."""
    if not _begin(run, "report", log):
        return
    t0 = time.perf_counter()
    compare_runs(list(runs.values()), run / "report", title=f"htssac pipeline ({settings.profile})")
    _mark(run, "report", time.perf_counter() - t0)


def run_pipeline(
    run_dir: str | os.PathLike[str],
    settings: PipelineSettings,
    train_fn: TrainFn | None = None,
    select_fn: Callable[..., Any] | None = None,
    policy_loader: PolicyLoader | None = None,
    log: Log = print,
) -> dict[str, Any]:
    """Run (or resume) the pipeline into ``run_dir``; returns the summary (``pipeline.json``).

    ``train_fn``, ``select_fn`` and ``policy_loader`` replace
    :func:`htssac.training.train`, :func:`htssac.knnmi.select` and
    :func:`htssac.training.load_policy` (tests).
    """
    import htssac.training as training
    from htssac.layout import HistoryLayout

    t_all = time.perf_counter()
    run = Path(run_dir)
    settings = _checked(run, settings)
    wanted = _start_manifest(run, settings)
    train_fn = train_fn or training.train
    runs = {a: run / a for a in _algos(settings)}
    _collect(run, settings, train_fn, log)
    _select(run, settings, select_fn, log)
    _train(run, settings, runs, train_fn, log)
    _evaluate(run, settings, runs, policy_loader, log)
    checks = _width_checks(run, runs["hts-sac"], policy_loader or training.load_policy)
    _report(run, settings, runs, log)
    manifest = _finish_manifest(run, wanted, checks, runs, t_all)
    if not checks["consistent"]:
        raise ValueError(f"widths disagree: {checks}")
    layout = HistoryLayout.from_json(run / "selection" / LAYOUT_FILE)
    _say(
        log,
        f"pipeline done: input width {layout.width} (uniform 10-step: {10 * layout.n_channels}); "
        f"stages took {manifest['wall_time_s_stages']:.0f} s; see {run / 'pipeline.md'}",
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
    steps = (manifest["stages"].get("train") or {}).get("steps") or {}
    trained = ", ".join(f"{algo} {n:,} steps" for algo, n in steps.items()) or "not yet"
    md = [
        f"# htssac pipeline, profile `{s['profile']}`\n\n",
        f"Seed {s['seed']}; buffer {s['buffer_steps']} transitions; training {trained}; "
        f"evaluation {s['eval_episodes']} × {s['eval_steps']} steps on {', '.join(s['terrains'])}.\n\n",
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
