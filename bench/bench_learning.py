"""Time to walk: SAC, HTS-SAC, Stable-Baselines3's SAC and PPO, trained in one invocation.

Every method trains on the same environment (the htssac config's ``env_options``) for the
same budget, on the same cores.  Every ``--eval-every`` steps the deterministic policy runs
one 1000-step episode on flat ground.  The policy *walks* when that run covers >= 0.4 m/s
over the full 10 s without a fall (``htssac.rollout.walks``).  Time to walk is the training
step and the wall seconds of the first evaluation where it walks; a policy that has walked
should keep walking, so each run also reports the share of its later evaluations that walk.

Methods:

* ``sac``, ``td-sac``, ``hts-sac`` (needs ``--layout``), ``ppo``: htssac's trainer with
  ``--config`` and ``--set`` overrides.  PPO has no replay actor to average, and htssac
  refuses ``policy_average`` > 0 for it, so the bench sets ``policy_average = 0`` for PPO
  alone, after ``--set`` (as ``htssac pipeline`` does for its PPO run); everything else is
  the config's.  PPO's evaluations are the trainer's epoch evaluations, like the other
  htssac methods', logged at the end of the first rollout (``n_envs`` x ``n_steps`` steps)
  at or after each multiple of ``--eval-every``, so its steps to walk are those steps;
* ``sac-sb3-settings``: htssac's SAC with Stable-Baselines3's defaults (100 learning-start
  steps, one update per step, initial alpha 1.0, tau 0.005, target entropy -12);
* ``sb3-sac``: Stable-Baselines3's SAC with its defaults except gamma, which is the
  config's (its 0.99 default learns to lunge and fall, docs/learning/README.md).

Cores: every run, whatever its method, gets the same share of the same cores.  ``--cores``
(default: the first two CPUs this process may use) are the CPUs every run is pinned to
(``os.sched_setaffinity``, where the platform has it); ``--jobs`` runs train at once, each
with len(cores) / jobs torch threads (htssac's ``torch_threads``, SB3's
``torch.set_num_threads``): ``--jobs 1`` one run at a time with 2 threads, ``--jobs 2`` two
at a time with one thread each.  Each run's result records its cores, jobs and threads,
and ``summary.md`` says them, with ``--note`` (what else ran on the machine; kept in
``OUT/note.txt`` for later ``--report-only`` calls).

Both sides' wall time runs from the start of training and includes their evaluations
so far (not the one at the step it is logged with).  Each run's curve, status and final
evaluation on all four terrains (``--final-episodes`` runs each) land under
``OUT/runs/<method>-s<seed>/``; finished runs are skipped when the command is run again,
so a killed benchmark continues.  The summary is rebuilt from whatever runs have
finished: ``summary.md`` and ``summary.csv`` (one row per method: runs, median steps and
wall minutes to the first walk, runs that walked, median share of later evaluations that
walk, the final policy's flat speed and fall rate, mean over the runs), ``runs.csv`` (one
row per run), ``curves.csv`` and ``curves.png``.

Usage::

    OMP_NUM_THREADS=1 python bench/bench_learning.py --config paper \\
        --methods sac,hts-sac,sb3-sac,ppo --seeds 0,1,2 --steps 150000 --jobs 1 \\
        --layout docs/learning/time-to-walk/hts-layout.json --out docs/learning/ttw \\
        --note "nothing else ran"
    python bench/bench_learning.py --out docs/learning/ttw --report-only
    python bench/bench_learning.py --config paper --out docs/learning/ttw \\
        --reevaluate --final-episodes 10   # the final policies again, on 10 runs each
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import math
import multiprocessing
import os
import platform
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from htssac.choices import TERRAIN_NAMES as TERRAINS

HTSSAC_METHODS = ("sac", "hts-sac", "ppo", "td-sac", "sac-sb3-settings")
SB3_METHOD = "sb3-sac"
METHODS = ("sac", "hts-sac", SB3_METHOD, "ppo", "td-sac", "sac-sb3-settings")
"""Every method, in the order the summary lists them."""
DEFAULT_METHODS = "sac,hts-sac,sb3-sac,ppo"
"""The issue's four methods (hts-sac needs ``--layout``)."""

SB3_SETTINGS = {
    # Stable-Baselines3 SAC defaults in htssac's vocabulary (tau 0.005 = polyak 0.995;
    # target entropy -dim(A) is htssac's default too).
    "start_steps": 100,
    "update_after": 100,
    "update_every": 1,
    "alpha": 1.0,
    "polyak": 0.995,
    "batch_size": 256,
    "lr": 3e-4,
    "hidden_sizes": [256, 256],
}
"""Overrides that turn htssac's SAC into Stable-Baselines3's settings."""

FINAL_EVAL_SEED = 100
"""Seed of the final evaluation's episode 0 (then +1, ...)."""

DEFAULT_CORES = 2
"""How many cores every run shares when ``--cores`` is not given (the issue's two)."""

SB3_MODEL = "sb3_model.zip"
"""Stable-Baselines3's saved model in its run folder (a checkpoint: never committed)."""

CURVE_COLUMNS = ("method", "seed", "step", "wall_s", "speed", "steps_survived", "fell", "walks")
RESULT_FILE = "result.json"
NOTE_FILE = "note.txt"
"""``OUT/note.txt``: the last ``--note``, so that a later ``--report-only`` keeps it."""

RUN_COLUMNS = (
    "method", "seed", "steps", "walk_step", "walk_wall_s", "walk_wall_min",
    "later_walk_share", "final_speed", "final_survived", "walking_evals", "evals",
    "final_episodes", *(f"{t}_{k}" for t in TERRAINS for k in ("speed", "fell")),
    "cores", "jobs", "torch_threads",
)  # fmt: skip
"""The columns of ``runs.csv``, one row per run."""

METHOD_COLUMNS = (
    "method", "runs", "walk_step", "walk_wall_min", "runs_walked", "later_walk_share",
    "flat_speed", "flat_fell",
)  # fmt: skip
"""The columns of ``summary.csv`` (and of ``summary.md``'s first table), one row per method."""
METHOD_HEADERS = (
    "method", "runs", "median steps to first walk", "median wall min to first walk",
    "runs that walked", "median later-walk share", "final flat speed (m/s, mean)",
    "final flat fall rate (mean)",
)  # fmt: skip


# ----- one run ------------------------------------------------------------------------------
def _htssac_config(method: str, seed: int, args: argparse.Namespace):
    from htssac.training import TrainConfig

    cfg = TrainConfig.from_toml(args.config) if args.config else TrainConfig()
    algo = "sac" if method == "sac-sb3-settings" else method
    over: dict[str, Any] = {"algo": algo, "seed": seed, "total_steps": args.steps}
    over.update({"steps_per_epoch": args.eval_every, "eval_episodes": 1, "eval_steps": 1000})
    over.update({"progress": False, "save_replay": False, "terrain": "flat"})
    if method == "sac-sb3-settings":
        over.update(SB3_SETTINGS)
    if method == "hts-sac":
        if not args.layout:
            raise ValueError("method hts-sac needs --layout LAYOUT.json")
        over["layout"] = str(Path(args.layout).resolve())
    cfg = cfg.with_overrides(over, source="bench_learning", from_text=False)
    cfg = cfg.with_overrides(dict(args.set), source="--set")
    # after --set: every method gets the bench's threads, whatever the config says
    last: dict[str, Any] = {"torch_threads": args.torch_threads}
    if algo == "ppo":
        # PPO has no replay actor to average: the config's policy_average is refused for it
        last["policy_average"] = 0.0
    return cfg.with_overrides(last, source="bench_learning", from_text=False).validate()


def _curve_from_metrics(run_dir: Path, method: str, seed: int) -> list[dict[str, Any]]:
    from htssac.experiments.report.runs import read_csv
    from htssac.rollout import walks

    rows = []
    for r in read_csv(run_dir / "metrics.csv"):
        if r.get("eval_speed", "") in ("", "nan"):
            continue
        speed, survived = float(r["eval_speed"]), float(r["eval_steps"])
        fell = float(r["fell_rate"]) > 0
        rows.append(
            {
                "method": method,
                "seed": seed,
                "step": int(r["step"]),
                "wall_s": float(r["wall_time_s"]),
                "speed": speed,
                "steps_survived": int(round(survived)),
                "fell": fell,
                "walks": walks(speed, fell, int(round(survived)), 1000),
            }
        )
    return rows


def _run_htssac(method: str, seed: int, args: argparse.Namespace, run_dir: Path) -> list[dict]:
    from htssac.training import train

    cfg = _htssac_config(method, seed, args)
    resume = (run_dir / "config.json").is_file()
    train(cfg, run_dir, resume=resume)
    evaluate_final(run_dir, args.final_episodes)
    return _curve_from_metrics(run_dir, method, seed)


def evaluate_final(run_dir: Path, episodes: int, policy: Any = None) -> None:
    """The final policy on the four terrains, ``episodes`` 1000-step runs each, on episode
    seeds that no training-time evaluation used."""
    from htssac.evaluation import evaluate_run

    evaluate_run(
        run_dir, terrains="all", steps=1000, episodes=episodes, seed=FINAL_EVAL_SEED,
        out_dir=run_dir / "eval", policy=policy, log=None,
    )  # fmt: skip


class SB3Policy:
    """A Stable-Baselines3 model as the policy callable that htssac's evaluation takes."""

    layout = None
    algo = SB3_METHOD

    def __init__(self, model: Any, env_kwargs: dict[str, Any]) -> None:
        self.model = model
        self.env_id = "htssac/Laikago-v0"
        self.env_kwargs = env_kwargs

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.model.predict(obs, deterministic=True)[0]


def _run_sb3(seed: int, args: argparse.Namespace, run_dir: Path) -> list[dict]:
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    import htssac  # noqa: F401  (registers the environment)
    from htssac.fileio import atomic_write_csv
    from htssac.rollout import rollout, walks

    cfg = _htssac_config("sac", seed, args)
    env_kwargs = _sb3_env_kwargs(seed, args)
    torch.set_num_threads(args.torch_threads)  # the same threads as htssac's runs
    env = gym.make("htssac/Laikago-v0", **env_kwargs)
    eval_env = gym.make("htssac/Laikago-v0", **env_kwargs)
    model = SAC("MlpPolicy", env, gamma=cfg.gamma, seed=seed, device="cpu", verbose=0)
    policy = SB3Policy(model, env_kwargs)
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    eval_seed = [seed + 1_000_003]  # the first reset seeds the eval env, as htssac's does

    class EvalEvery(BaseCallback):
        def _on_step(self) -> bool:
            step = self.num_timesteps
            if step % args.eval_every and step != args.steps:
                return True
            wall = time.perf_counter() - t0
            trace = rollout(
                eval_env, policy, 1000, "flat", seed=eval_seed.pop() if eval_seed else None
            )
            m = trace.metrics()
            rows.append(
                {
                    "method": SB3_METHOD,
                    "seed": seed,
                    "step": step,
                    "wall_s": wall,
                    "speed": m["speed"],
                    "steps_survived": m["steps_survived"],
                    "fell": m["fell"],
                    "walks": walks(m["speed"], m["fell"], m["steps_survived"], 1000),
                }
            )
            atomic_write_csv(run_dir / "curve.csv", rows, CURVE_COLUMNS)
            return True

    model.learn(total_timesteps=args.steps, callback=EvalEvery())
    model.save(run_dir / SB3_MODEL)
    evaluate_final(run_dir, args.final_episodes, policy)
    env.close()
    eval_env.close()
    return rows


def _pin(cores: Sequence[int], pinned: bool) -> None:
    """Keep this process (and the threads it starts from now on) on ``cores``."""
    if pinned:
        os.sched_setaffinity(0, cores)


def run_one(method: str, seed: int, args: argparse.Namespace) -> dict[str, Any]:
    """Train and evaluate one (method, seed); write and return its result."""
    from htssac.fileio import atomic_write_csv, atomic_write_json
    from htssac.training.machine import keep_freed_memory

    _pin(args.cores, args.pinned)  # before torch starts its threads, which inherit it
    keep_freed_memory()
    run_dir = Path(args.out) / "runs" / f"{method}-s{seed}"
    run_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if method == SB3_METHOD:
        rows = _run_sb3(seed, args, run_dir)
    else:
        rows = _run_htssac(method, seed, args, run_dir)
    atomic_write_csv(run_dir / "curve.csv", rows, CURVE_COLUMNS)
    result = {
        "method": method,
        "seed": seed,
        "steps": args.steps,
        "eval_every": args.eval_every,
        "process_wall_s": time.perf_counter() - t0,
        # the cores this (last) session of the run had: what its wall times depend on
        "cores": list(args.cores),
        "pinned": args.pinned,
        "jobs": args.jobs,
        "torch_threads": args.torch_threads,
    }
    result.update(_final_terrains(run_dir))
    atomic_write_json(run_dir / RESULT_FILE, result)
    return result


def _final_terrains(run_dir: Path) -> dict[str, Any]:
    """``final_episodes`` and ``final_terrains`` of a run's result, from its eval/."""
    final = json.loads((run_dir / "eval" / "eval.json").read_text())
    return {
        "final_episodes": int(final["summary"][0]["episodes"]),
        "final_terrains": {
            s["terrain"]: {k: s[k] for k in ("speed_mean", "fall_rate", "steps_survived_mean")}
            for s in final["summary"]
        },
    }


def reevaluate(out: Path, episodes: int, args: argparse.Namespace) -> list[str]:
    """Evaluate every finished run's final policy again with ``episodes`` runs per terrain
    (htssac runs from their checkpoint, SB3 runs from their saved model) and update its
    result; runs already evaluated so are left as they are.  Returns what was redone."""
    from htssac.fileio import atomic_write_json

    redone = []
    for result_path in sorted((out / "runs").glob(f"*/{RESULT_FILE}")):
        run_dir, result = result_path.parent, json.loads(result_path.read_text())
        if result.get("final_episodes", 1) == episodes:
            continue
        policy = None
        if result["method"] == SB3_METHOD:
            if not (run_dir / SB3_MODEL).is_file():
                print(f"{run_dir.name}: no saved SB3 model; its final evaluation stays", flush=True)
                continue
            policy = _load_sb3(run_dir, result["seed"], args)
        evaluate_final(run_dir, episodes, policy)
        result.update(_final_terrains(run_dir))
        atomic_write_json(result_path, result)
        redone.append(run_dir.name)
        print(f"{run_dir.name}: final policy evaluated on {episodes} episodes", flush=True)
    return redone


def _sb3_env_kwargs(seed: int, args: argparse.Namespace) -> dict[str, Any]:
    """SB3 trains on the htssac config's environment (and gamma), on flat ground."""
    return {**_htssac_config("sac", seed, args).env_kwargs, "terrain": "flat"}


def _load_sb3(run_dir: Path, seed: int, args: argparse.Namespace) -> SB3Policy:
    from stable_baselines3 import SAC

    import htssac  # noqa: F401  (registers the environment)

    model = SAC.load(run_dir / SB3_MODEL, device="cpu")
    return SB3Policy(model, _sb3_env_kwargs(seed, args))


def _run_one_logged(method: str, seed: int, args: argparse.Namespace) -> str:
    run_one(method, seed, args)
    return f"{method} seed {seed} done"


# ----- summary: the pure parts ----------------------------------------------------------------
def first_walk(curve: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
    """The first evaluation of a curve (in step order) at which the policy walks."""
    for row in sorted(curve, key=lambda r: r["step"]):
        if row["walks"]:
            return row
    return None


def later_walk_share(curve: Sequence[dict[str, Any]]) -> float:
    """The share of the evaluations after the first walking one (in step order) that walk
    too; NaN when the policy never walked or first walked at its last evaluation."""
    ordered = sorted(curve, key=lambda r: r["step"])
    first = next((i for i, r in enumerate(ordered) if r["walks"]), None)
    later = ordered[first + 1 :] if first is not None else []
    if not later:
        return float("nan")
    return sum(bool(r["walks"]) for r in later) / len(later)


def _number(value: Any) -> float:
    """A row's cell as a float (NaN for a blank one, as old ``summary.csv`` rows have)."""
    return float("nan") if value in ("", None) else float(value)


def censored_median(values: Sequence[float]) -> float:
    """The median of times to walk where NaN marks a run that never walked: such a run
    counts as later than every run that walked, and the median is NaN when it falls on
    one (more than half never walked, or the middle pair of an even count includes one)."""
    if not values:
        return float("nan")
    m = float(np.median([math.inf if math.isnan(v) else v for v in map(_number, values)]))
    return m if math.isfinite(m) else float("nan")


def _finite_median(values: Sequence[float]) -> float:
    kept = [v for v in map(_number, values) if math.isfinite(v)]
    return float(np.median(kept)) if kept else float("nan")


def _finite_mean(values: Sequence[float]) -> float:
    kept = [v for v in map(_number, values) if math.isfinite(v)]
    return float(np.mean(kept)) if kept else float("nan")


def run_row(result: dict[str, Any], curve: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One run's row of ``runs.csv`` from its ``result.json`` and curve (NaN: none)."""
    nan = float("nan")
    walk = first_walk(curve)
    last = max(curve, key=lambda r: r["step"]) if curve else None
    cores = result.get("cores")
    row: dict[str, Any] = {
        "method": result["method"],
        "seed": result["seed"],
        "steps": result["steps"],
        "walk_step": walk["step"] if walk else nan,
        "walk_wall_s": round(walk["wall_s"], 1) if walk else nan,
        "walk_wall_min": round(walk["wall_s"] / 60, 1) if walk else nan,
        "later_walk_share": round(later_walk_share(curve), 3),
        "final_speed": round(last["speed"], 3) if last else nan,
        "final_survived": last["steps_survived"] if last else nan,
        "walking_evals": sum(bool(r["walks"]) for r in curve),
        "evals": len(curve),
        "final_episodes": result.get("final_episodes", 1),  # old results: one run each
        # old results did not record their cores
        "cores": ",".join(map(str, cores)) if cores is not None else "",
        "jobs": result.get("jobs", ""),
        "torch_threads": result.get("torch_threads", ""),
    }
    terrains = result.get("final_terrains", {})
    for t in TERRAINS:
        ft = terrains.get(t)
        row[f"{t}_speed"] = round(ft["speed_mean"], 3) if ft else nan
        row[f"{t}_fell"] = ft["fall_rate"] if ft else nan
    return row


def _method_order(method: str) -> tuple[int, str]:
    return (METHODS.index(method) if method in METHODS else len(METHODS), method)


def method_rows(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The per-method rows of ``summary.csv`` from the runs' rows (:func:`run_row`):
    medians over the runs of the steps and wall minutes to the first walk
    (:func:`censored_median`) and of the later-walk share (of the runs that have one),
    the runs that walked, and the final flat speed and fall rate, mean over the runs."""
    out = []
    for m in sorted({r["method"] for r in rows}, key=_method_order):
        mine = [r for r in rows if r["method"] == m]
        walk_step = censored_median([r["walk_step"] for r in mine])
        out.append(
            {
                "method": m,
                "runs": len(mine),
                "walk_step": walk_step if math.isnan(walk_step) else int(round(walk_step)),
                "walk_wall_min": round(censored_median([r["walk_wall_min"] for r in mine]), 1),
                "runs_walked": sum(math.isfinite(_number(r["walk_step"])) for r in mine),
                "later_walk_share": round(_finite_median([r["later_walk_share"] for r in mine]), 2),
                "flat_speed": round(_finite_mean([r["flat_speed"] for r in mine]), 3),
                "flat_fell": round(_finite_mean([r["flat_fell"] for r in mine]), 2),
            }
        )
    return out


def cores_said(results: Sequence[dict[str, Any]]) -> str:
    """What cores the runs had (their results' ``cores``, ``pinned``, ``jobs`` and
    ``torch_threads``): one sentence when they all had the same, else one per setting
    naming its runs."""
    groups: dict[str, list[str]] = {}
    for r in results:
        if r.get("cores") is None:
            said = "not recorded (runs of an earlier version of this benchmark)"
        else:
            cores = ",".join(map(str, r["cores"]))
            pin = "pinned" if r.get("pinned") else "not pinned: the platform cannot"
            jobs, threads = int(r["jobs"]), int(r["torch_threads"])
            said = (
                f"cores {cores} ({pin}), {jobs} run{'s' * (jobs > 1)} at a time, "
                f"{threads} torch thread{'s' * (threads > 1)} a run"
            )
        groups.setdefault(said, []).append(f"{r['method']}-s{r['seed']}")
    if not groups:
        return "Cores: no finished runs."
    if len(groups) == 1:
        said = next(iter(groups))
        return f"Cores: {said}." if said.startswith("not") else f"Cores: every run {said}."
    parts = [f"{said} ({', '.join(names)})" for said, names in groups.items()]
    return "Cores: NOT the same for every run: " + "; ".join(parts) + "."


# ----- summary: files -----------------------------------------------------------------------
def _read_runs(out: Path) -> list[tuple[dict[str, Any], list[dict[str, Any]]]]:
    from htssac.experiments.report.runs import read_csv

    runs = []
    for result_path in sorted((out / "runs").glob(f"*/{RESULT_FILE}")):
        result = json.loads(result_path.read_text())
        curve = [
            {
                **r,
                "seed": int(r["seed"]),
                "step": int(r["step"]),
                "wall_s": float(r["wall_s"]),
                "speed": float(r["speed"]),
                "steps_survived": int(r["steps_survived"]),
                "fell": r["fell"] == "True",
                "walks": r["walks"] == "True",
            }
            for r in read_csv(result_path.parent / "curve.csv")
        ]
        runs.append((result, curve))
    return runs


def _machine() -> str:
    import torch

    from htssac.training.machine import cpu_model

    return (
        f"{cpu_model()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"torch {torch.__version__}"
    )


def _episodes_said(rows: list[dict[str, Any]]) -> str:
    counts = sorted({r["final_episodes"] for r in rows})
    return " or ".join(map(str, counts)) if counts else "N"


def _plot_curves(runs: list[tuple[dict[str, Any], list[dict[str, Any]]]], path: Path) -> None:
    """``curves.png``: every run's evaluations against steps and wall minutes."""
    from htssac.outputs import atomic_savefig, pyplot

    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharey="row")
    methods = sorted({r["method"] for r, _ in runs}, key=_method_order)
    colors = {m: f"C{i}" for i, m in enumerate(methods)}
    for result, curve in runs:
        c = sorted(curve, key=lambda r: r["step"])
        if not c:
            continue
        m = result["method"]
        steps = [r["step"] / 1000 for r in c]
        walls = [r["wall_s"] / 60 for r in c]
        label = f"{m} s{result['seed']}"
        for col, x in enumerate((steps, walls)):
            axes[0, col].plot(x, [r["speed"] for r in c], color=colors[m], alpha=0.8, label=label)
            axes[1, col].plot(x, [r["steps_survived"] for r in c], color=colors[m], alpha=0.8)
    for col, xlabel in enumerate(("training steps (k)", "wall time (min)")):
        axes[0, col].axhline(0.4, color="k", ls="--", lw=0.8)
        axes[1, col].axhline(1000, color="k", ls="--", lw=0.8)
        axes[1, col].set_xlabel(xlabel)
    axes[0, 0].set_ylabel("eval speed over 10 s (m/s)")
    axes[1, 0].set_ylabel("eval steps survived (of 1000)")
    if runs:
        axes[0, 0].legend(fontsize=7, ncol=2)
    fig.suptitle("Time to walk: deterministic 1000-step flat evaluations during training")
    fig.tight_layout()
    atomic_savefig(fig, path)
    plt.close(fig)


def _read_note(out: Path) -> str:
    path = out / NOTE_FILE
    return path.read_text().strip() if path.is_file() else ""


def summary_markdown(
    runs: list[tuple[dict[str, Any], list[dict[str, Any]]]], machine: str, note: str
) -> str:
    """``summary.md``: the machine, the cores, what else ran, the per-method table, then
    the per-run table."""
    from htssac.outputs import markdown_table

    rows = [run_row(result, curve) for result, curve in runs]
    per_method = method_rows(rows)
    eps = _episodes_said(rows)
    lines = [
        "# Time to walk",
        "",
        f"Machine: {machine}.",
        "",
        cores_said([result for result, _ in runs]),
        "",
        f"What else ran: {note or 'not recorded (pass --note)'}",
        "",
        "A policy walks when one deterministic 1000-step flat run covers >= 0.4 m/s over the "
        "full 10 s without falling. Per method: the medians over its runs of the steps and "
        "wall minutes to the first walk, a run that never walked counting as later than "
        "every run that did (– when the median falls on such a run); the runs that walked; "
        "the median over the runs of the share of evaluations after the first walk that walk "
        "too (runs that never walked, or first walked at their last evaluation, left out); "
        f"the final policy's mean speed and fall rate over its {eps} 1000-step flat runs "
        f"(episode seeds from {FINAL_EVAL_SEED}, which no training-time evaluation uses), "
        "mean over the runs. PPO is evaluated at the end of the first rollout at or after "
        "each multiple of the evaluation interval.",
        "",
    ]
    if per_method:
        lines.append(markdown_table(per_method, METHOD_COLUMNS, METHOD_HEADERS).rstrip())
    else:
        lines.append("(no finished runs)")
    short = [c for c in RUN_COLUMNS if c not in ("walk_wall_s", "cores", "jobs", "torch_threads")]
    if rows:
        lines += [
            "",
            "Per run (`walk_*`: the first walking evaluation, – never; `later_walk_share`: "
            "of the evaluations after it; `final_*`: the last evaluation during training; "
            f"`<terrain>_speed`/`_fell`: the final policy over {eps} runs per terrain):",
            "",
            markdown_table(rows, short).rstrip(),
        ]
    lines += ["", "![learning curves](curves.png)", ""]
    return "\n".join(lines)


def write_summary(out: Path) -> str:
    """Rebuild ``summary.md``, ``summary.csv`` (per method), ``runs.csv`` (per run),
    ``curves.csv`` and ``curves.png`` from the finished runs; returns ``summary.md``."""
    from htssac.fileio import atomic_write_csv, atomic_write_text

    runs = _read_runs(out)
    rows = [run_row(result, curve) for result, curve in runs]
    atomic_write_csv(out / "runs.csv", rows, RUN_COLUMNS)
    atomic_write_csv(out / "summary.csv", method_rows(rows), METHOD_COLUMNS)
    atomic_write_csv(out / "curves.csv", [r for _, c in runs for r in c], CURVE_COLUMNS)
    _plot_curves(runs, out / "curves.png")
    text = summary_markdown(runs, _machine(), _read_note(out))
    atomic_write_text(out / "summary.md", text)
    return text


# ----- command line -------------------------------------------------------------------------
def _parse_set(values: list[str]) -> list[tuple[str, str]]:
    out = []
    for v in values:
        if "=" not in v:
            raise ValueError(f"--set takes key=value, got {v!r}")
        k, val = v.split("=", 1)
        if k.strip() == "torch_threads":
            raise ValueError("torch_threads is the bench's: give the cores with --cores/--jobs")
        out.append((k.strip(), val))
    return out


def _parse_list(text: str, what: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise ValueError(f"{what}: empty list")
    return items


def resolve_cores(text: str | None, jobs: int) -> tuple[list[int], bool, int]:
    """``(cores, pinned, torch_threads)`` of ``--cores`` and ``--jobs``: the CPUs every run
    is pinned to (default: the first :data:`DEFAULT_CORES` this process may use; not pinned
    where the platform cannot), and each run's threads, len(cores) / jobs."""
    pinnable = hasattr(os, "sched_setaffinity")
    allowed = sorted(os.sched_getaffinity(0)) if pinnable else list(range(os.cpu_count() or 1))
    if text is None:
        cores = allowed[:DEFAULT_CORES]
    else:
        cores = [int(c) for c in _parse_list(text, "--cores")]
        if len(set(cores)) != len(cores) or not set(cores) <= set(allowed):
            raise ValueError(f"--cores: distinct CPUs of {allowed} please, got {cores}")
    if jobs < 1 or len(cores) % jobs:
        raise ValueError(
            f"--jobs {jobs} does not share {len(cores)} core(s) evenly: every run gets the "
            "same threads, so --jobs must divide the number of --cores"
        )
    return cores, pinnable, len(cores) // jobs


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--config", help="htssac recipe name (paper) or TOML config file; default: TrainConfig()"
    )
    ap.add_argument("--methods", default=DEFAULT_METHODS,
                    help=f"comma list of {', '.join(METHODS)} (default: {DEFAULT_METHODS})")  # fmt: skip
    ap.add_argument("--seeds", default="0,1,2", help="comma list of seeds")
    ap.add_argument("--steps", type=int, default=150_000, help="training steps per run")
    ap.add_argument(
        "--eval-every", type=int, default=5000, help="steps between evaluations (<= 10000)"
    )
    ap.add_argument(
        "--layout", help="layout JSON of hts-sac (e.g. docs/learning/time-to-walk/hts-layout.json)"
    )
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="htssac config override (env_options.* reach SB3 too); repeatable")  # fmt: skip
    ap.add_argument("--cores", metavar="CPU,CPU",
                    help=f"the CPUs every run is pinned to (default: the first {DEFAULT_CORES} "
                    "this process may use)")  # fmt: skip
    ap.add_argument("--jobs", type=int, default=1,
                    help="runs trained at once, each with len(cores)/jobs torch threads")  # fmt: skip
    ap.add_argument(
        "--final-episodes", type=int, default=10,
        help="1000-step runs per terrain of the final policy's evaluation (default 10)",
    )  # fmt: skip
    ap.add_argument(
        "--reevaluate", action="store_true",
        help="only evaluate the finished runs' final policies again with --final-episodes",
    )  # fmt: skip
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--note", help=f"what else ran, for summary.md (kept in OUT/{NOTE_FILE})")
    ap.add_argument("--report-only", action="store_true", help="only rebuild the summary")
    return ap


def _check(args: argparse.Namespace) -> tuple[list[str], list[int]]:
    """Check the options (ValueError) and complete ``args``; the methods and seeds."""
    methods = _parse_list(args.methods, "--methods")
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise ValueError(f"unknown method(s) {bad}; valid: {list(METHODS)}")
    seeds = [int(s) for s in _parse_list(args.seeds, "--seeds")]
    if any(s < 0 for s in seeds):
        raise ValueError("seeds must be >= 0")
    if args.steps < 1 or not 1 <= args.eval_every <= 10_000:
        raise ValueError("--steps >= 1 and 1 <= --eval-every <= 10000 please")
    if args.final_episodes < 1:
        raise ValueError("--final-episodes must be at least 1")
    args.cores, args.pinned, args.torch_threads = resolve_cores(args.cores, args.jobs)
    args.set = _parse_set(args.set)
    if not (args.report_only or args.reevaluate):
        for m in methods:  # refuse a bad config before any training starts
            if m != SB3_METHOD:
                _htssac_config(m, seeds[0], args)
    return methods, seeds


def _train_all(methods: list[str], seeds: list[int], args: argparse.Namespace) -> None:
    out = Path(args.out)
    todo = [  # seed-major: with --jobs, every method's first seed finishes first
        (m, s) for s in seeds for m in methods
        if not (out / "runs" / f"{m}-s{s}" / RESULT_FILE).is_file()
    ]  # fmt: skip
    print(
        f"{len(todo)} run(s) to train ({len(methods) * len(seeds) - len(todo)} finished); "
        f"cores {','.join(map(str, args.cores))}, {args.jobs} at a time, "
        f"{args.torch_threads} torch thread(s) each",
        flush=True,
    )
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(args.jobs, mp_context=ctx) as pool:
        futures = [pool.submit(_run_one_logged, m, s, args) for m, s in todo]
        for f in concurrent.futures.as_completed(futures):
            print(f.result(), flush=True)
            write_summary(out)


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module's docstring); the exit status."""
    args = _parser().parse_args(argv)
    try:
        methods, seeds = _check(args)
    except ValueError as exc:
        print(f"bench_learning: error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    if args.note is not None:  # kept, so that a later --report-only says it too
        from htssac.fileio import atomic_write_text

        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / NOTE_FILE, args.note.strip() + "\n")
    if args.reevaluate:
        reevaluate(out, args.final_episodes, args)
    elif not args.report_only:
        _train_all(methods, seeds, args)
    print(write_summary(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
