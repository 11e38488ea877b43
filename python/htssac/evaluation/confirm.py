"""Confirming the best epoch: the few best-ranked epochs of a run, scored again on
validation runs of their own, and the one that walked most often kept as
``checkpoints/confirmed.pt``.

``best.pt`` is the epoch that ranked first by :func:`htssac.training.epochs.best_key` on
its ``eval_episodes`` training evaluations.  With a handful of runs per epoch and thirty
epochs that walk about as well, the epoch that ranks first is partly the luckiest, and
its own score overstates it (docs/experiments/README.md, "Which policy is evaluated").
Scoring the top few again on fresh runs, whose episode seeds (:data:`VALIDATION_SEED`
on) the final evaluation does not use, picks on evidence the pick has not seen.  It needs
the run's epoch policies: train with ``keep_epochs``.
"""

from __future__ import annotations

import csv
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from htssac.checks import integer, positive_int
from htssac.fileio import atomic_write_bytes, atomic_write_json
from htssac.rollout import EVAL_STEPS, rollout
from htssac.training.run_folder import (
    CHECKPOINT_DIR,
    CONFIRM_FILE,
    EPOCHS_DIR,
    METRICS_FILE,
    checkpoint_file,
    epoch_policy_file,
    in_use,
    kept_epoch_steps,
)

from .settings import EnvFactory, default_env_factory

CONFIRM_TOP = 5
"""Epochs scored again by default: the first five by ``best_key``."""
CONFIRM_EPISODES = 20
"""Validation runs per epoch by default: a walk rate in steps of 0.05."""
VALIDATION_SEED = 100_000
"""Episode seed of the first validation run (then +1, ...): apart from ``htssac
evaluate``'s, which start at 0, and from the training evaluations' environment."""


def confirm_run(
    run_dir: str | os.PathLike[str],
    top: int = CONFIRM_TOP,
    episodes: int = CONFIRM_EPISODES,
    seed: int = VALIDATION_SEED,
    steps: int = EVAL_STEPS,
    env_factory: EnvFactory | None = None,
    log: Callable[[str], None] | None = print,
) -> dict[str, Any]:
    """Score the run's ``top`` best-ranked kept epochs on ``episodes`` validation runs of
    ``steps`` steps on its training terrain (episode ``i`` reset with seed ``seed + i``),
    copy the one that ranks first on them (walk rate, then speed, then return) to
    ``checkpoints/confirmed.pt`` and write ``confirm.json``; its contents are returned.

    ``env_factory(terrain, render)`` makes the environment (default: the policy's own,
    :func:`htssac.evaluation.default_env_factory`).
    """
    from htssac.training.epochs import best_key  # loads torch: only when confirming

    run = Path(run_dir)
    top = positive_int("top", top)
    episodes = positive_int("episodes", episodes)
    steps = positive_int("steps", steps)
    seed = integer("seed", seed, minimum=0)
    candidates = ranked_epochs(run)[:top]
    if in_use(run):
        raise ValueError(f"{run} is still training: confirm it once it has finished")
    t_start = time.perf_counter()
    scored = []
    for rank, row in enumerate(candidates, 1):
        terrain, score = _validate_epoch(run, row["step"], episodes, seed, steps, env_factory)
        scored.append(
            {
                "step": row["step"],
                "rank_in_training": rank,
                "training": {k: row[k] for k in ("walk_rate", "eval_speed", "eval_return")},
                "validation": score,
            }
        )
        if log:
            log(
                f"confirm: epoch at step {row['step']} (rank {rank} in training, walked "
                f"{row['walk_rate']:.2f}): validation walked {score['walk_rate']:.2f}, fell "
                f"{score['fell_rate']:.2f}, {score['eval_speed']:.2f} m/s"
            )
    # max keeps the first of equals: the better-ranked in training
    chosen = max(scored, key=lambda c: best_key(c["validation"]) or (-math.inf,) * 3)
    confirmed = checkpoint_file(run, "confirmed")
    (run / CONFIRM_FILE).unlink(missing_ok=True)  # no confirm.json that names another choice
    atomic_write_bytes(confirmed, epoch_policy_file(run, chosen["step"]).read_bytes())
    result = {
        "chosen_step": chosen["step"],
        "terrain": terrain,
        "top": top,
        "scored": len(scored),
        "episodes": episodes,
        "seed": seed,
        "steps": steps,
        "candidates": scored,
        "wall_time_s": time.perf_counter() - t_start,
    }
    atomic_write_json(run / CONFIRM_FILE, result)
    if log:
        log(
            f"confirm: chose the epoch at step {chosen['step']} (rank "
            f"{chosen['rank_in_training']} in training) -> {confirmed}"
        )
    return result


def _validate_epoch(
    run: Path,
    step: int,
    episodes: int,
    seed: int,
    steps: int,
    env_factory: EnvFactory | None,
) -> tuple[str, dict[str, float]]:
    """``(terrain, score)``: the kept policy of the epoch at ``step`` on ``episodes``
    validation runs on its training terrain, scored as training scores its epochs."""
    from htssac.training.epochs import score_runs  # loads torch: only when confirming
    from htssac.training.policy import load_epoch_policy

    policy = load_epoch_policy(run, step)
    factory = env_factory or default_env_factory(policy, steps)
    terrain = policy.config.terrain
    runs = []
    for ep in range(episodes):
        env = factory(terrain, False)
        try:
            runs.append(rollout(env, policy, steps, terrain, ep, seed + ep).metrics())
        finally:
            env.close()
    return terrain, score_runs(runs)


def ranked_epochs(run_dir: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The run's evaluated epochs whose policies it kept, best first by ``best_key`` (the
    earlier of equals first, as ``best.pt`` picks): ``metrics.csv`` rows with ``step``
    an int and the ranking keys floats.  Raises ValueError when there are none."""
    from htssac.training.epochs import best_key

    run = Path(run_dir)
    if not run.is_dir():
        raise FileNotFoundError(f"run folder not found: {run}")
    kept = set(kept_epoch_steps(run))
    if not kept:
        raise ValueError(
            f"{run} kept no epoch policies ({CHECKPOINT_DIR}/{EPOCHS_DIR}/ is empty or "
            "missing): train it with keep_epochs = true"
        )
    rows = []
    try:
        with open(run / METRICS_FILE, newline="") as fh:
            for line, raw in enumerate(csv.DictReader(fh), 2):
                try:
                    row = {"step": int(raw["step"])}
                except (KeyError, TypeError, ValueError):
                    raise ValueError(
                        f"{run / METRICS_FILE}, line {line}: no integer step ({raw.get('step')!r})"
                    ) from None
                row.update(
                    {k: _float(raw.get(k)) for k in ("walk_rate", "eval_speed", "eval_return")}
                )
                if row["step"] in kept and best_key(row) is not None:
                    rows.append(row)
    except OSError as exc:
        raise ValueError(f"{run}: cannot read {METRICS_FILE}: {exc}") from None
    if not rows:
        raise ValueError(f"{run}: none of its kept epochs was evaluated ({METRICS_FILE})")
    # sorted is stable, reverse included: equals stay in step order
    return sorted(rows, key=best_key, reverse=True)


def _float(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:
        return math.nan
