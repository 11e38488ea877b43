"""Evaluating a policy, or a run folder's policy, on the four terrains, and evaluating a
stored run again (``htssac evaluate --recheck``).

Per terrain and episode one :func:`htssac.rollout.rollout` of the deterministic policy
(its metrics: :mod:`htssac.rollout`; per terrain: :mod:`.summary`).  Written under
``RUN_DIR/eval/``: ``summary.csv``/``summary.md`` (one row per terrain, mean over
episodes), ``episodes.csv`` (one row per episode), ``eval.json`` (with the provenance and
the checkpoint evaluated), overview PNGs and per terrain a folder with the traces
(``trace_ep0.npz`` …) and plots of episode 0 (:mod:`.plots`), with ``gif=True`` also
``rollout.gif``; and the actor evaluated (``policy.pt``), so that it can run again.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from htssac.checks import positive_int
from htssac.choices import STORED
from htssac.fileio import (
    atomic_write_bytes,
    atomic_write_csv,
    atomic_write_json,
    atomic_write_text,
    read_json_file,
)
from htssac.outputs import tidy_markdown
from htssac.rollout import EVAL_STEPS, Trace, rollout
from htssac.training.run_folder import EVAL_DIR, EVAL_FILE, POLICY_FILE, trace_file

from .plots import ROLLOUT_GIF, overview_plots, plot_trace, write_gif
from .settings import (
    EVAL_CHECKPOINT,
    EVAL_EPISODES,
    EVAL_TERRAINS,
    EnvFactory,
    TerrainParams,
    check_terrain_params,
    default_env_factory,
    parse_terrains,
)
from .summary import (
    EPISODE_COLUMNS,
    SUMMARY_COLUMNS,
    summarize,
    summary_differences,
    summary_markdown,
)


def _evaluate_terrain(
    policy: Callable[[np.ndarray], Any],
    factory: EnvFactory,
    terrain: str,
    tdir: Path,
    steps: int,
    episodes: int,
    seed: int,
    gif: bool,
    gif_every: int,
) -> tuple[list[dict[str, Any]], Trace]:
    """One terrain's runs into ``tdir``: each run's trace file and metrics row, episode 0's
    plots (and GIF); returns the rows and episode 0's trace."""
    rows = []
    for ep in range(episodes):
        render = gif and ep == 0
        env = factory(terrain, render)
        try:
            trace = rollout(env, policy, steps, terrain, ep, seed + ep, gif_every if render else 0)
        finally:
            env.close()
        atomic_write_bytes(tdir / trace_file(ep), trace.to_npz_bytes())
        rows.append(trace.metrics())
        if ep == 0:
            first = trace
            plot_trace(trace, tdir)
            if render and trace.frames:
                write_gif(trace, tdir / ROLLOUT_GIF, gif_every)
    return rows, first


def evaluate_policy(
    policy: Callable[[np.ndarray], Any],
    out_dir: str | os.PathLike[str],
    terrains: Sequence[str] | str | None = EVAL_TERRAINS,
    steps: int = EVAL_STEPS,
    episodes: int = EVAL_EPISODES,
    gif: bool = False,
    seed: int = 0,
    env_factory: EnvFactory | None = None,
    gif_every: int = 4,
    meta: Mapping[str, Any] | None = None,
    log: Callable[[str], None] | None = print,
    terrain_params: TerrainParams | None = None,
) -> dict[str, Any]:
    """Evaluate ``policy`` on ``terrains`` and write tables and plots into ``out_dir``.

    ``env_factory(terrain, render)`` makes the environment the policy acts in (default:
    :func:`~.settings.default_env_factory`, with ``terrain_params``' sizes, e.g.
    :func:`~.settings.harder_terrain_params`; ``eval.json`` records them).  Episode ``i``
    is reset with seed ``seed + i``.
    """
    steps = positive_int("evaluation steps", steps)
    episodes = positive_int("evaluation episodes", episodes)
    terrain_list = parse_terrains(terrains)
    sizes = check_terrain_params(terrain_params or {})
    if env_factory is not None and sizes:
        raise ValueError(
            "terrain_params size the default environment; an env_factory sizes its own"
        )
    factory = env_factory or default_env_factory(policy, steps, terrain_params=sizes)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    episode_rows: list[dict[str, Any]] = []
    summary_rows: list[dict[str, Any]] = []
    traces0: dict[str, Trace] = {}
    t_start = time.perf_counter()
    for terrain in terrain_list:
        tdir = out / terrain
        tdir.mkdir(parents=True, exist_ok=True)
        rows, traces0[terrain] = _evaluate_terrain(
            policy, factory, terrain, tdir, steps, episodes, seed, gif, gif_every
        )
        episode_rows.extend(rows)
        summary = summarize(terrain, rows)
        summary_rows.append(summary)
        if log:
            log(
                f"evaluate {terrain}: speed {summary['speed_mean']:.3f} m/s, fall rate "
                f"{summary['fall_rate']:.2f}, survived {summary['steps_survived_mean']:.0f}/{steps} "
                f"steps, yaw MSE {summary['yaw_mse']:.2e}"
            )

    atomic_write_csv(out / "episodes.csv", episode_rows, EPISODE_COLUMNS)
    atomic_write_csv(out / "summary.csv", summary_rows, SUMMARY_COLUMNS)
    overview_plots(summary_rows, traces0, out)
    wall = time.perf_counter() - t_start
    speeds = [r["speed_mean"] for r in summary_rows]
    result = {
        **dict(meta or {}),
        "terrains": terrain_list,
        "steps": int(steps),
        "episodes": int(episodes),
        "seed": int(seed),
        **({"terrain_params": sizes} if sizes else {}),
        "dt": next(iter(traces0.values())).dt if traces0 else None,
        "speed_all_terrains": float(np.mean(speeds)) if speeds else math.nan,
        "summary": summary_rows,
        "episodes_detail": episode_rows,
        "wall_time_s": wall,
    }
    atomic_write_json(out / EVAL_FILE, result)
    atomic_write_text(
        out / "summary.md",
        tidy_markdown(summary_markdown(result, summary_rows, terrain_list, out)),
    )
    return result


def _run_meta(run: Path, policy: Any) -> dict[str, Any]:
    """What ``eval.json`` records of the evaluated run beside the results: the run, the
    algorithm, the machine and software (provenance), the checkpoint and the layout."""
    from htssac.training.machine import provenance  # loads torch: only when evaluating

    meta = {"run": str(run), "algo": getattr(policy, "algo", None), "provenance": provenance()}
    if getattr(policy, "checkpoint", None) is not None:
        meta.update(checkpoint=policy.checkpoint, checkpoint_step=policy.step)
    layout = getattr(policy, "layout", None)
    if layout is not None:
        meta["layout_width"] = int(layout.width)
    return meta


def evaluate_run(
    run_dir: str | os.PathLike[str],
    terrains: Sequence[str] | str | None = EVAL_TERRAINS,
    steps: int = EVAL_STEPS,
    episodes: int = EVAL_EPISODES,
    gif: bool = False,
    seed: int = 0,
    out_dir: str | os.PathLike[str] | None = None,
    policy: Any = None,
    env_factory: EnvFactory | None = None,
    log: Callable[[str], None] | None = print,
    checkpoint: str = EVAL_CHECKPOINT,
    terrain_params: TerrainParams | None = None,
) -> dict[str, Any]:
    """Load the run's policy (``htssac.training.load_policy``, from its ``checkpoint``:
    ``"latest"``, ``"best"``, ``"confirmed"`` or ``"stored"``) and evaluate it, on the
    terrains' evaluation sizes or ``terrain_params``' (:func:`evaluate_policy`).

    Results go to ``run_dir/eval`` unless ``out_dir`` is given.
    """
    run = Path(run_dir)
    if not run.is_dir():
        raise FileNotFoundError(f"run folder not found: {run}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    from htssac.training.policy import Policy, load_policy, save_policy  # loads torch

    if policy is None:
        policy = load_policy(run, checkpoint=checkpoint)
    out = Path(out_dir or run / EVAL_DIR)
    result = evaluate_policy(
        policy,
        out,
        terrains=terrains,
        steps=steps,
        episodes=episodes,
        gif=gif,
        seed=seed,
        env_factory=env_factory,
        meta=_run_meta(run, policy),
        log=log,
        terrain_params=terrain_params,
    )
    if isinstance(policy, Policy):  # the actor evaluated, so that this can run again
        save_policy(policy, out / POLICY_FILE)
    return result


def recheck_run(
    run_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    log: Callable[[str], None] | None = print,
    evaluation: str = EVAL_DIR,
) -> list[str]:
    """Evaluate the actor a run's stored ``evaluation`` ran (``eval/policy.pt``; with
    ``evaluation="eval-harder"`` that folder's) again with its stored settings (terrains,
    their sizes, steps, episodes, seed of its ``eval.json``) into ``out_dir`` and compare
    every number of the summary with the stored one to
    :data:`~.summary.RECHECK_DIGITS` significant digits.  Returns the differences, one
    line each (empty: reproduced)."""
    from htssac.training.policy import load_policy  # loads torch

    run = Path(run_dir)
    stored = _read_eval_json(run / evaluation / EVAL_FILE)
    if Path(out_dir).resolve() == (run / evaluation).resolve():
        raise ValueError(f"recheck writes beside the stored evaluation, not over it: {out_dir}")
    result = evaluate_run(
        run,
        terrains=stored["terrains"],
        steps=stored["steps"],
        episodes=stored["episodes"],
        seed=stored.get("seed", 0),
        out_dir=out_dir,
        policy=load_policy(run, checkpoint=STORED, stored_in=evaluation),
        log=log,
        terrain_params=stored.get("terrain_params"),
    )
    return summary_differences(stored["summary"], result["summary"])


def _read_eval_json(path: Path) -> dict[str, Any]:
    """A stored ``eval.json``, or one readable error naming it."""
    if not path.is_file():
        raise FileNotFoundError(f"no stored evaluation to recheck: {path} is missing")
    data = read_json_file(path, dict)
    missing = [k for k in ("terrains", "steps", "episodes", "summary") if k not in data]
    if missing:
        raise ValueError(f"{path}: not an evaluation (it lacks {', '.join(missing)})")
    return data
