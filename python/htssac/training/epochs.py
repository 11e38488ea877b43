"""What both training loops share, on the step counter: epochs and checkpoints.

Every ``steps_per_epoch`` steps an epoch ends with one row in the metrics (wall time,
steps/s, training return, the agent's statistics and the deterministic evaluation);
every ``checkpoint_every`` steps (default: every epoch) the run is checkpointed.  With
``keep_best`` the policy of the best evaluated epoch so far (:func:`best_key`) rides in
every checkpoint and is published as ``checkpoints/best.pt``, so a resume keeps it; with
``keep_epochs`` every evaluated epoch's policy is kept as well (for ``htssac confirm``).  The
loops (:mod:`.off_policy`, :mod:`.on_policy`) only step, store and update.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from htssac.layout import HistoryLayout
from htssac.rollout import rollout, walks

from . import checkpoint as ck
from .config import TrainConfig
from .environment import EVAL_SEED_OFFSET, env_rng_state, start_env
from .metrics import MetricsLog, run_summary
from .run_folder import (
    finished_at,
    latest_checkpoint,
    roll_back_epoch_policies,
    save_best_checkpoint,
    save_checkpoint,
    save_epoch_policy,
    write_status,
)

EVAL_KEYS = ("eval_return", "eval_speed", "eval_steps", "fell_rate", "walk_rate")


def evaluate_epoch(
    act: Callable[[np.ndarray], Any], env: gym.Env | None, config: TrainConfig
) -> dict:
    """Deterministic-policy runs of ``eval_steps`` on ``env`` (history-wrapped), scored by
    :func:`score_runs`."""
    if env is None or config.eval_episodes == 0 or config.eval_steps == 0:
        return dict.fromkeys(EVAL_KEYS, float("nan"))
    return score_runs(
        [
            rollout(env, act, config.eval_steps, config.terrain).metrics()
            for _ in range(config.eval_episodes)
        ]
    )


def curriculum_level(env: Any) -> float:
    """A terrain curriculum's mean level (NaN for any other environment)."""
    return float(getattr(getattr(env, "unwrapped", None), "mean_level", float("nan")))


def score_runs(runs: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """The :data:`EVAL_KEYS` of some evaluation runs (:meth:`htssac.rollout.Trace.metrics`
    rows): mean return, forward speed (m/s over the full planned run), steps survived,
    fall rate and walk rate (the share of runs that :func:`htssac.rollout.walks`)."""
    return {
        "eval_return": float(np.mean([r["return"] for r in runs])),
        "eval_speed": float(np.mean([r["speed"] for r in runs])),
        "eval_steps": float(np.mean([r["steps_survived"] for r in runs])),
        "fell_rate": float(np.mean([r["fell"] for r in runs])),
        "walk_rate": float(
            np.mean([walks(r["speed"], r["fell"], r["steps_survived"], r["steps"]) for r in runs])
        ),
    }


def best_key(row: dict) -> tuple[float, float, float] | None:
    """How epochs rank for ``best.pt``: the share of evaluation runs that walked, then the
    mean speed (m/s over the full run, so a fall counts against it; an environment
    without a position has none), then the mean return; ``None`` when the epoch was not
    evaluated."""
    walk_rate, speed, ret = (
        float(row.get(k, np.nan)) for k in ("walk_rate", "eval_speed", "eval_return")
    )
    if np.isnan(walk_rate) or np.isnan(ret):
        return None
    return walk_rate, -np.inf if np.isnan(speed) else speed, ret


@dataclass
class RunSetup:
    """What the trainer hands a loop: the validated config, the run folder, the
    history-wrapped environments, the layout and channel names, the device, whether it
    resumes, ``begin`` (writes the run's files, given the step it trains from) and the
    checkpoint's ``meta``."""

    config: TrainConfig
    out_dir: Path
    env: gym.Env
    eval_env: gym.Env | None
    layout: HistoryLayout
    names: tuple[str, ...]
    device: torch.device
    resume: bool
    begin: Callable[[int], None]
    meta: dict[str, Any]


def start_or_resume(
    setup: RunSetup, make_agent: Callable[[], Any]
) -> tuple[Any, dict | None, dict | None]:
    """``(agent, state, finished)``.  The global RNGs are seeded from ``config.seed``
    before ``make_agent()`` builds the networks, so the seed fixes their initial weights
    too; a fresh run returns ``(agent, None, None)``, a resumed one loads its checkpoint
    into the agent and the RNGs (``(agent, state, None)``), unless it has nothing left
    to do (``(agent, state, its summary)``, nothing loaded)."""
    config = setup.config
    ck.seed_everything(config.seed)
    agent = make_agent()
    if not setup.resume:
        return agent, None, None
    state = ck.load_torch(latest_checkpoint(setup.out_dir), setup.device)
    if finished_at(state, config, setup.out_dir):
        step, wall = int(state["step"]), float(state["wall_time_s"])
        return agent, state, run_summary(config, setup.out_dir, step, wall, state["metrics"])
    agent.load_state_dict(state["agent"])
    ck.set_rng_state(state["rng"])
    return agent, state, None


class Epochs:
    """The epoch and checkpoint bookkeeping of one run (fresh, or from a checkpoint).

    ``begin`` (the trainer's) writes the run's files; it is called here, after the
    checkpoint has loaded, so that a refused resume writes nothing.
    """

    def __init__(self, setup: RunSetup, agent: Any, state: dict[str, Any] | None) -> None:
        config, out_dir, eval_env = setup.config, setup.out_dir, setup.eval_env
        self.config, self.out_dir, self.agent = config, out_dir, agent
        self.eval_env, self.meta, self.env = eval_env, setup.meta, setup.env
        if state is None:
            self.step, self.epoch, self.wall0, rows = 0, 0, 0.0, []
            self.recent: deque[float] = deque(maxlen=20)
        else:
            self.step, self.epoch = int(state["step"]), int(state["epoch"])
            self.wall0, rows = float(state["wall_time_s"]), state["metrics"]
            self.recent = deque(state["recent_returns"], maxlen=20)
        self.best: dict[str, Any] | None = state.get("best") if state else None
        setup.begin(self.step)
        save_best_checkpoint(out_dir, self.best)  # best.pt follows the checkpoint
        roll_back_epoch_policies(out_dir, self.step)  # and so do the kept epochs
        if eval_env is not None:
            rng = state.get("eval_env_rng") if state else None
            start_env(eval_env, config.seed + EVAL_SEED_OFFSET, rng)
        # the epoch logged at the checkpoint's step is kept; what came after it is rolled back
        self.metrics = MetricsLog(out_dir, rows, purge_step=self.step + 1 if state else None)
        write_status(out_dir, "running", self.step, config.steps)
        self.every = config.checkpoint_every or config.steps_per_epoch
        self.next_epoch = self._next(config.steps_per_epoch)
        self.next_checkpoint = self._next(self.every)
        self.epoch_returns: list[float] = []
        self.t_start = time.perf_counter()
        self.t_epoch, self.step_epoch = self.t_start, self.step
        self.bar = _progress(config, self.step)

    def _next(self, period: int) -> int:
        return (self.step // period + 1) * period

    def wall_time(self) -> float:
        """Training wall time of the run so far, earlier sessions included."""
        return self.wall0 + time.perf_counter() - self.t_start

    def episode_end(self, episode_return: float) -> None:
        self.recent.append(float(episode_return))
        self.epoch_returns.append(float(episode_return))

    def after(
        self, step: int, stats: Callable[[], dict], state: Callable[[], dict], buffer=None
    ) -> None:
        """Call after the loop has reached ``step``: the progress bar, and the epoch row
        (``stats()``: the agent's statistics since the last epoch) and the checkpoint
        (``state()``: the loop's own entries) where they are due."""
        self.step = step
        total = self.config.steps
        if self.bar is not None and (step - self.bar.n >= 200 or step >= total):
            # tqdm shows steps/s itself; the postfix adds the recent episode return
            self.bar.set_postfix_str(
                f"return {np.mean(self.recent):.1f}" if self.recent else "", False
            )
            self.bar.update(step - self.bar.n)
        if step >= self.next_epoch or step >= total:
            self.next_epoch = self._next(self.config.steps_per_epoch)
            self._end_epoch(stats())
        if step >= self.next_checkpoint or step >= total:
            self.next_checkpoint = self._next(self.every)
            common = {
                "algo": self.config.algo,
                "step": step,
                "epoch": self.epoch,
                "wall_time_s": self.wall_time(),
                "agent": self.agent.state_dict(),
                "rng": ck.rng_state(),
                "eval_env_rng": env_rng_state(self.eval_env) if self.eval_env else None,
                "metrics": self.metrics.rows,
                "recent_returns": list(self.recent),
                "best": self.best,
                "meta": self.meta,
            }
            save_checkpoint(self.out_dir, {**common, **state()}, buffer)
            write_status(self.out_dir, "running", step, total)

    def _end_epoch(self, stats: dict) -> None:
        self.epoch += 1
        now = time.perf_counter()
        row = {
            "epoch": self.epoch,
            "step": self.step,
            "wall_time_s": self.wall0 + now - self.t_start,
            "steps_per_s": (self.step - self.step_epoch) / max(now - self.t_epoch, 1e-9),
            "train_return": float(np.mean(self.epoch_returns or self.recent or [np.nan])),
            "curriculum_level": curriculum_level(self.env),
            **stats,
        }
        act = lambda v: self.agent.act(v, deterministic=True)  # noqa: E731
        row.update(evaluate_epoch(act, self.eval_env, self.config))
        self.metrics.log(row)
        snapshot = None
        if self.config.keep_epochs and best_key(row) is not None:
            snapshot = self._policy_snapshot(row)
            save_epoch_policy(self.out_dir, snapshot)
        if self.config.keep_best:
            self._keep_if_best(row, snapshot)
        self.epoch_returns = []
        self.t_epoch, self.step_epoch = time.perf_counter(), self.step

    def _policy_snapshot(self, row: dict) -> dict[str, Any]:
        """This epoch's policy with its ``best_key`` entries, loadable like a checkpoint."""
        policy = self.agent.deployed_actor.state_dict()
        actor = {k: v.detach().cpu().clone() for k, v in policy.items()}
        return {
            "algo": self.config.algo,
            "step": self.step,
            "epoch": self.epoch,
            **{k: row[k] for k in ("walk_rate", "eval_speed", "eval_return")},  # its best_key
            "agent": {"modules": {"actor": actor}},  # what a policy_only load reads
            "meta": self.meta,
        }

    def _keep_if_best(self, row: dict, snapshot: dict | None = None) -> None:
        key = best_key(row)
        if key is None or (self.best is not None and key <= best_key(self.best)):
            return
        self.best = snapshot or self._policy_snapshot(row)
        save_best_checkpoint(self.out_dir, self.best)

    def finish(self) -> dict:
        """Mark the run finished; its summary."""
        write_status(self.out_dir, "finished", self.step, self.config.steps)
        return run_summary(
            self.config, self.out_dir, self.step, self.wall_time(), self.metrics.rows
        )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.update(self.step - self.bar.n)
            self.bar.close()
        self.metrics.close()


def _progress(config: TrainConfig, initial: int):
    if not config.progress:
        return None
    from tqdm import tqdm

    return tqdm(
        total=config.steps, initial=initial, unit="step", dynamic_ncols=True, smoothing=0.05
    )
