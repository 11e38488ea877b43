"""``train()``: one run (or its resumption) into a run folder, on top of the loops."""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from htssac.envs.wrappers import HistoryWrapper, channel_names_of
from htssac.layout import HistoryLayout

from .config import TrainConfig
from .environment import make_env
from .epochs import RunSetup
from .factory import resolve_layout
from .machine import (
    bf16_warning,
    describe_machine,
    keep_freed_memory,
    resolve_device,
    set_threads,
)
from .off_policy import train_off_policy
from .on_policy import train_ppo
from .run_folder import (
    CHECKPOINT_DIR,
    CONFIG_FILE,
    LAYOUT_FILE,
    TENSORBOARD_DIR,
    RunFolderLock,
    last_step,
    prepare_run,
    record_machine,
    write_status,
)


def train(
    config: TrainConfig | dict, out_dir: str | os.PathLike[str], resume: bool = False
) -> dict:
    """Train (or resume) one run into ``out_dir``; returns a summary dict.

    ``config`` is a :class:`TrainConfig` (or its ``to_dict()``).  A folder without a
    checkpoint is (re)started from scratch; one with a checkpoint needs ``resume=True``.

    The summary holds ``run_dir``, ``algo``, ``step``, ``total_steps``, ``wall_time_s``,
    ``steps_per_s`` and the last evaluation (``eval_return``, ``eval_speed``, ...).
    """
    out_dir = Path(out_dir)
    if isinstance(config, dict):
        config = TrainConfig.from_dict(config)
    if not isinstance(config, TrainConfig):
        raise ValueError(f"config must be a TrainConfig or a dict, got {type(config).__name__}")
    config = prepare_run(config, out_dir, resume)
    lock = RunFolderLock(out_dir)
    try:
        return _train_locked(config, out_dir, resume, lock)
    finally:
        lock.release()


def _train_locked(config: TrainConfig, out_dir: Path, resume: bool, lock: RunFolderLock) -> dict:
    set_threads(config)
    keep_freed_memory()
    device = resolve_device(config)
    if (warning := bf16_warning(config.precision, device)) is not None:
        print(f"note: {warning}", file=sys.stderr)
    raw_env = make_env(config)
    env = eval_env = None
    try:
        names = channel_names_of(raw_env)
        if resume and (out_dir / LAYOUT_FILE).is_file():
            layout = HistoryLayout.from_json(out_dir / LAYOUT_FILE)
            layout.check_fits(names)
        else:
            layout = resolve_layout(config, names)
        env = HistoryWrapper(raw_env, layout)
        started = False

        def begin(step: int) -> None:
            """Write the run's files: called by the loop once it is sure to train from
            ``step`` (on resume after the checkpoint has loaded), so a refused resume
            changes nothing."""
            nonlocal started
            out_dir.mkdir(parents=True, exist_ok=True)
            lock.acquire()
            if not resume:  # a folder killed before its first checkpoint starts afresh
                shutil.rmtree(out_dir / TENSORBOARD_DIR, ignore_errors=True)
            (out_dir / CHECKPOINT_DIR).mkdir(exist_ok=True)
            config.to_json(out_dir / CONFIG_FILE)
            layout.to_json(out_dir / LAYOUT_FILE)
            record_machine(out_dir, step, describe_machine(device), resume)
            started = True

        if config.eval_episodes and config.eval_steps:
            eval_env = HistoryWrapper(make_env(config, evaluation=True), layout)
        _note_if_no_updates(config)
        loop = train_ppo if config.algo == "ppo" else train_off_policy
        meta = _meta(raw_env, names, layout)
        setup = RunSetup(config, out_dir, env, eval_env, layout, names, device, resume, begin, meta)
        try:
            return loop(setup)
        except BaseException as exc:
            if started:
                state = "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed"
                step = last_step(out_dir)
                write_status(out_dir, state, step, config.steps, error=repr(exc)[:500])
            raise
    finally:
        (env or raw_env).close()
        if eval_env is not None:
            eval_env.close()


def _note_if_no_updates(config: TrainConfig) -> None:
    """A run that will never update is legal (collecting random data) but rarely meant."""
    if config.algo == "ppo":
        return
    k = config.update_every
    first = -(-max(config.update_after, 1) // k) * k  # the loop updates at multiples of k
    if first > config.steps:
        print(
            f"note: no gradient update will run: the first would come at step {first} "
            f"(update_after={config.update_after}, update_every={k}), after "
            f"total_steps={config.steps}",
            file=sys.stderr,
        )


def _meta(env: gym.Env, names: tuple[str, ...], layout: HistoryLayout) -> dict[str, Any]:
    """What a checkpoint records of the environment, for loading its policy alone."""
    return {
        "obs_dim": int(np.prod(env.observation_space.shape)),
        "act_dim": int(np.prod(env.action_space.shape)),
        "act_low": np.asarray(env.action_space.low, np.float32).tolist(),
        "act_high": np.asarray(env.action_space.high, np.float32).tolist(),
        "channel_names": list(names),
        "layout_lengths": list(layout.lengths),
    }
