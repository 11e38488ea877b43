"""Time to walk: htssac's agents against Stable-Baselines3's SAC, trained in one invocation.

Every method trains on the same environment (the htssac config's ``env_options``) for the
same budget.  Every ``--eval-every`` steps the deterministic policy runs one 1000-step
episode on flat ground.  The policy *walks* when that run covers >= 0.4 m/s over the full
10 s without a fall (``htssac.rollout.walks``).  Time to walk is the training step and
the wall seconds of the first evaluation where it walks.

Methods:

* ``sac``, ``td-sac``, ``hts-sac`` (needs ``--layout``): htssac's trainer with
  ``--config`` and ``--set`` overrides;
* ``sac-sb3-settings``: htssac's SAC with Stable-Baselines3's defaults (100 learning-start
  steps, one update per step, initial alpha 1.0, tau 0.005, target entropy -12);
* ``sb3-sac``: Stable-Baselines3's SAC with its defaults except gamma, which is the
  config's (its 0.99 default learns to lunge and fall, docs/design.md).

Both sides' wall time runs from the start of training and includes their evaluations
so far (not the one at the step it is logged with).  Each run's curve, status and final
evaluation on all four terrains land under ``OUT/runs/<method>-s<seed>/``; finished runs
are skipped when the command is run again, so a killed benchmark continues.  The
summary (``summary.md``, ``summary.csv``, ``curves.csv``, ``curves.png``) is rebuilt from
whatever runs have finished.

Usage::

    OMP_NUM_THREADS=1 python bench/bench_learning.py --config flat-walking \\
        --methods sac,sb3-sac --seeds 0,1,2 --steps 150000 --jobs 2 --out docs/learning/ttw
    python bench/bench_learning.py --out docs/learning/ttw --report-only
    python bench/bench_learning.py --config flat-walking --out docs/learning/ttw \\
        --reevaluate --final-episodes 10   # the final policies again, on 10 runs each
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import multiprocessing
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HTSSAC_METHODS = ("sac", "td-sac", "hts-sac", "sac-sb3-settings")
SB3_METHOD = "sb3-sac"
METHODS = HTSSAC_METHODS + (SB3_METHOD,)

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

SB3_MODEL = "sb3_model.zip"
"""Stable-Baselines3's saved model in its run folder (a checkpoint: never committed)."""

CURVE_COLUMNS = ("method", "seed", "step", "wall_s", "speed", "steps_survived", "fell", "walks")
RESULT_FILE = "result.json"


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
    return cfg.with_overrides(dict(args.set), source="--set").validate()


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
    torch.set_num_threads(1)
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


def run_one(method: str, seed: int, args: argparse.Namespace) -> dict[str, Any]:
    """Train and evaluate one (method, seed); write and return its result."""
    from htssac.fileio import atomic_write_csv, atomic_write_json
    from htssac.training.machine import keep_freed_memory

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
        from htssac.fileio import atomic_write_json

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


# ----- summary ------------------------------------------------------------------------------
def first_walk(curve: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The first evaluation of a curve (sorted by step) at which the policy walks."""
    for row in sorted(curve, key=lambda r: r["step"]):
        if row["walks"]:
            return row
    return None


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


def _median(values: list[float], digits: int = 1) -> float | int | str:
    if not values:
        return ""
    m = round(float(np.median(values)), digits)
    return int(m) if digits == 0 else m


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import torch

    return (
        f"{cpu}, {os.cpu_count()} CPUs, one torch thread per run, Python "
        f"{platform.python_version()}, torch {torch.__version__}"
    )


def _episodes_said(rows: list[dict[str, Any]]) -> str:
    counts = sorted({r["final_episodes"] for r in rows})
    return " or ".join(map(str, counts)) if counts else "N"


def write_summary(out: Path, note: str = "") -> str:
    """Rebuild ``summary.md``/``.csv``, ``curves.csv`` and ``curves.png`` from the runs."""
    from htssac.fileio import atomic_write_csv, atomic_write_text
    from htssac.outputs import atomic_savefig, markdown_table, pyplot

    runs = _read_runs(out)
    rows, curves = [], []
    terrains = ("flat", "slope", "stairs", "rough")
    for result, curve in runs:
        curves.extend(curve)
        walk = first_walk(curve)
        last = max(curve, key=lambda r: r["step"]) if curve else None
        row = {
            "method": result["method"],
            "seed": result["seed"],
            "steps": result["steps"],
            "walk_step": walk["step"] if walk else "",
            "walk_wall_s": round(walk["wall_s"], 1) if walk else "",
            "walk_wall_min": round(walk["wall_s"] / 60, 1) if walk else "",
            "final_speed": round(last["speed"], 3) if last else "",
            "final_survived": last["steps_survived"] if last else "",
            "walking_evals": sum(r["walks"] for r in curve),
            "evals": len(curve),
            "final_episodes": result.get("final_episodes", 1),
        }
        for t in terrains:
            ft = result["final_terrains"].get(t)
            row[f"{t}_speed"] = round(ft["speed_mean"], 3) if ft else ""
            row[f"{t}_fell"] = ft["fall_rate"] if ft else ""
        rows.append(row)
    columns = list(rows[0]) if rows else ["method", "seed"]
    atomic_write_csv(out / "summary.csv", rows, columns)
    atomic_write_csv(out / "curves.csv", curves, CURVE_COLUMNS)

    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharey="row")
    methods = sorted({r["method"] for r in curves})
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
    atomic_savefig(fig, out / "curves.png")
    plt.close(fig)

    lines = [
        "# Time to walk",
        "",
        f"Machine: {_machine()}.",
        "",
        "A policy walks when one deterministic 1000-step flat run covers >= 0.4 m/s over the "
        "full 10 s without falling. `walk_step`/`walk_wall_min`: the first evaluation where "
        "it walks (blank: never within the budget). `final_*`: the last evaluation during "
        "training; `<terrain>_speed`/`_fell`: the final policy's mean speed and fall rate "
        f"over {_episodes_said(rows)} 1000-step runs per terrain (episode seeds from "
        f"{FINAL_EVAL_SEED}, which no training-time evaluation uses).",
        "",
    ]
    if note:
        lines += [note, ""]
    short = ["method", "seed", "steps", "walk_step", "walk_wall_min", "final_speed"]
    short += ["final_survived", "walking_evals", "evals"]
    short += [f"{t}_speed" for t in terrains] + [f"{t}_fell" for t in terrains]
    short += ["final_episodes"]
    lines.append(
        markdown_table([{k: r[k] for k in short} for r in rows], short)
        if rows
        else "(no finished runs)"
    )
    per_method = []
    for m in sorted({r["method"] for r in rows}):
        mine = [r for r in rows if r["method"] == m]
        walked = [r for r in mine if r["walk_step"] != ""]
        per_method.append(
            {
                "method": m,
                "seeds walking": f"{len(walked)} of {len(mine)}",
                "median walk step": _median([r["walk_step"] for r in walked], 0),
                "median walk min": _median([r["walk_wall_min"] for r in walked]),
                "mean final speed": round(float(np.mean([r["final_speed"] for r in mine])), 3),
            }
        )
    if per_method:
        lines += ["", "Per method (medians over the seeds that walked):", ""]
        lines.append(markdown_table(per_method, list(per_method[0])))
    lines += ["", "![learning curves](curves.png)", ""]
    text = "\n".join(lines)
    atomic_write_text(out / "summary.md", text)
    return text


# ----- command line -------------------------------------------------------------------------
def _parse_set(values: list[str]) -> list[tuple[str, str]]:
    out = []
    for v in values:
        if "=" not in v:
            raise ValueError(f"--set takes key=value, got {v!r}")
        k, val = v.split("=", 1)
        out.append((k.strip(), val))
    return out


def _parse_list(text: str, what: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise ValueError(f"{what}: empty list")
    return items


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--config", help="htssac recipe name (paper) or TOML config file; default: TrainConfig()"
    )
    ap.add_argument("--methods", default="sac,sb3-sac", help=f"comma list of {', '.join(METHODS)}")
    ap.add_argument("--seeds", default="0,1,2", help="comma list of seeds")
    ap.add_argument("--steps", type=int, default=150_000, help="training steps per run")
    ap.add_argument(
        "--eval-every", type=int, default=5000, help="steps between evaluations (<= 10000)"
    )
    ap.add_argument(
        "--layout", help="layout JSON of hts-sac (e.g. a pipeline's selection/layout.json)"
    )
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="htssac config override (env_options.* reach SB3 too); repeatable")  # fmt: skip
    ap.add_argument("--jobs", type=int, default=1, help="runs trained at once (one core each)")
    ap.add_argument(
        "--final-episodes", type=int, default=10,
        help="1000-step runs per terrain of the final policy's evaluation",
    )  # fmt: skip
    ap.add_argument(
        "--reevaluate", action="store_true",
        help="only evaluate the finished runs' final policies again with --final-episodes",
    )  # fmt: skip
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--note", default="", help="a line for summary.md (e.g. what else ran)")
    ap.add_argument("--report-only", action="store_true", help="only rebuild the summary")
    args = ap.parse_args(argv)
    try:
        methods = _parse_list(args.methods, "--methods")
        bad = [m for m in methods if m not in METHODS]
        if bad:
            raise ValueError(f"unknown method(s) {bad}; valid: {list(METHODS)}")
        seeds = [int(s) for s in _parse_list(args.seeds, "--seeds")]
        if any(s < 0 for s in seeds):
            raise ValueError("seeds must be >= 0")
        if args.steps < 1 or not 1 <= args.eval_every <= 10_000 or args.jobs < 1:
            raise ValueError("--steps >= 1, 1 <= --eval-every <= 10000 and --jobs >= 1 please")
        if args.final_episodes < 1:
            raise ValueError("--final-episodes must be at least 1")
        args.set = _parse_set(args.set)
        out = Path(args.out)
        if not (args.report_only or args.reevaluate):
            for m in methods:  # refuse a bad config before any training starts
                if m != SB3_METHOD:
                    _htssac_config(m, seeds[0], args)
    except ValueError as exc:
        print(f"bench_learning: error: {exc}", file=sys.stderr)
        return 2
    if args.reevaluate:
        reevaluate(out, args.final_episodes, args)
    elif not args.report_only:
        todo = [  # seed-major: with --jobs, every method's first seed finishes first
            (m, s) for s in seeds for m in methods
            if not (out / "runs" / f"{m}-s{s}" / RESULT_FILE).is_file()
        ]  # fmt: skip
        print(f"{len(todo)} run(s) to train ({len(methods) * len(seeds) - len(todo)} finished)")
        ctx = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(args.jobs, mp_context=ctx) as pool:
            futures = [pool.submit(_run_one_logged, m, s, args) for m, s in todo]
            for f in concurrent.futures.as_completed(futures):
                print(f.result(), flush=True)
                write_summary(out, args.note)
    print(write_summary(out, args.note))
    return 0


if __name__ == "__main__":
    sys.exit(main())
