"""The training loop: one for the replay agents (SAC, TD-SAC, HTS-SAC, TD3, DDPG), one
for PPO, sharing evaluation, logging, checkpoints and resume.

Resume contract: everything needed to continue is checkpointed at checkpoint time
(model, optimisers, replay buffer, RNG states, counters, metrics so far).  A resumed run
rolls back to the last checkpoint: the episode that was running there is closed as a
truncation (its last stored transition keeps its real ``next_obs``, so no fake transition
is created) and the environment starts a new episode.  Every environment step is stored
exactly once, with its global step index in the buffer's ``index`` column.
"""

from __future__ import annotations

import csv
import ctypes
import json
import math
import os
import platform
import shutil
import sys
import time
from collections import deque
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from htssac.layout import HistoryLayout

from . import checkpoint as ck
from .config import TrainConfig

METRIC_COLUMNS = (
    "epoch",
    "step",
    "wall_time_s",
    "steps_per_s",
    "train_return",
    "eval_return",
    "eval_speed",
    "eval_steps",
    "fell_rate",
    "alpha",
    "q_loss",
    "pi_loss",
)


# ----- environment helpers -------------------------------------------------------------------
def make_env(config: TrainConfig) -> gym.Env:
    """``gymnasium.make(config.env_id, **config.env_kwargs)`` (Box observations and actions)."""
    if config.is_laikago:
        import htssac  # noqa: F401  (registers htssac/Laikago-v0)
    try:
        env = gym.make(config.env_id, **config.env_kwargs)
    except gym.error.Error as exc:
        raise ValueError(f"cannot make environment {config.env_id!r}: {exc}") from None
    except TypeError as exc:  # an env_options key the environment does not take
        raise ValueError(
            f"cannot make environment {config.env_id!r} with options {config.env_kwargs}: {exc}"
        ) from None
    if not isinstance(env.observation_space, gym.spaces.Box) or not isinstance(
        env.action_space, gym.spaces.Box
    ):
        raise ValueError(f"{config.env_id} needs Box observation and action spaces")
    return env


def channel_names_of(env: gym.Env) -> tuple[str, ...]:
    """The environment's channel names; ``obs0, obs1, ...`` for generic Box envs."""
    names = getattr(env.unwrapped, "channel_names", None)
    if names is not None:
        return tuple(names)
    return tuple(f"obs{i}" for i in range(int(np.prod(env.observation_space.shape))))


def resolve_layout(config: TrainConfig, names: tuple[str, ...]) -> HistoryLayout:
    """SAC: uniform 1; TD-SAC: uniform ``history``; HTS-SAC (or any ``layout``): the file."""
    if config.layout:
        layout = HistoryLayout.from_json(config.layout)
        layout.check_fits(names)
        return layout
    if config.algo == "hts-sac":
        raise ValueError("hts-sac needs a layout: pass --layout layout.json")
    if config.algo == "td-sac":
        return HistoryLayout.uniform(names, config.history)
    return HistoryLayout.uniform(names, 1)


def resolve_device(config: TrainConfig) -> torch.device:
    if config.device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if config.device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError("device 'cuda' requested but CUDA is not available")
    return torch.device(config.device)


def set_threads(config: TrainConfig) -> None:
    # One intra-op thread unless asked: on this project's 2-core machine a second thread
    # made a Laikago SAC update 1.4x faster while nothing else ran (4.96 vs 6.98 ms), but
    # 1.4x slower with one other busy process (10.3 vs 7.2 ms), and ~10x slower when both
    # cores were busy (135 vs 14 ms), because OpenMP's threads wait for each other
    n = config.torch_threads or 1
    torch.set_num_threads(n)


_MALLOC_TUNED = False


def keep_freed_memory() -> bool:
    """Stop glibc from handing freed heap memory back to the kernel (once per process).

    Every update allocates and frees a few MB of tensors.  With glibc's default, dynamic
    thresholds the top of the heap is trimmed whenever enough of it is free, and the
    next update faults the same pages in again: 0 to 190 page faults per SAC update
    measured, depending on where small long-lived objects happen to sit, and 3% slower
    updates on average over four paired training runs (5.71 vs 5.54 ms).  Blocks up to
    32 MiB (glibc's own dynamic maximum) now come from the heap, and up to 128 MiB of
    free heap is kept for reuse.  Process-wide and permanent (glibc cannot go back to
    its dynamic thresholds); a no-op where the C library is not glibc.  Returns whether
    the settings are in effect.
    """
    global _MALLOC_TUNED
    if not _MALLOC_TUNED and platform.libc_ver()[0] == "glibc":
        try:
            mallopt = ctypes.CDLL("libc.so.6").mallopt
        except (OSError, AttributeError):
            return False
        m_trim_threshold, m_mmap_threshold = -1, -3  # <malloc.h>
        _MALLOC_TUNED = bool(mallopt(m_mmap_threshold, 32 << 20)) and bool(
            mallopt(m_trim_threshold, 128 << 20)
        )
    return _MALLOC_TUNED


def episode_seed(seed: int, episode: int) -> int:
    """A reproducible reset seed per episode (so a resumed run needs no env RNG pickle)."""
    return int(np.random.SeedSequence([int(seed), int(episode)]).generate_state(1)[0])


def env_rng_state(env: gym.Env) -> dict | None:
    """The environment's own RNG state (``np_random``), for checkpoints."""
    try:
        return env.unwrapped.np_random.bit_generator.state
    except AttributeError:
        return None


def start_env(env: gym.Env, seed: int, rng_state: dict | None = None) -> np.ndarray:
    """First reset of a run: seed once (gymnasium's convention), later resets unseeded.

    Reseeding every episode would be reproducible but costs a terrain rebuild on rough
    ground (~1.5 s per reset measured); on resume the same seed rebuilds the same world
    and the saved RNG state then continues the episode stream where the checkpoint was.
    """
    obs, _ = env.reset(seed=int(seed))
    if rng_state is not None:
        env.unwrapped.np_random.bit_generator.state = rng_state
        obs, _ = env.reset()
    return np.asarray(obs, dtype=np.float32)


def _control_dt(env: gym.Env) -> float:
    u = env.unwrapped
    for name in ("control_dt", "dt"):
        v = getattr(u, name, None)
        if isinstance(v, (int, float)) and v > 0:
            return float(v)
    return float("nan")


class OnlineHistory:
    """The flat history vector of the current step, kept exactly like the buffer builds it."""

    def __init__(self, layout: HistoryLayout) -> None:
        self.layout = layout
        self.identity = layout.max_length == 1 and layout.width == layout.n_channels
        self.hist = np.zeros((layout.max_length, layout.n_channels), dtype=np.float32)

    def reset(self, obs: np.ndarray) -> np.ndarray:
        self.hist[:] = obs  # padding: the episode's first observation
        return self.vector()

    def push(self, obs: np.ndarray) -> np.ndarray:
        if self.hist.shape[0] > 1:
            self.hist[1:] = self.hist[:-1].copy()
        self.hist[0] = obs
        return self.vector()

    def vector(self) -> np.ndarray:
        if self.identity:
            return self.hist[0].copy()
        return self.layout.build(self.hist)


class HistoryEnv(gym.Wrapper):
    """Flat history observations for PPO's vector envs (same rule as the buffer)."""

    def __init__(self, env: gym.Env, layout: HistoryLayout) -> None:
        super().__init__(env)
        self.history = OnlineHistory(layout)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (layout.width,), np.float32)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return self.history.reset(np.asarray(obs, dtype=np.float32)), info

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        return self.history.push(np.asarray(obs, dtype=np.float32)), r, term, trunc, info


# ----- evaluation -----------------------------------------------------------------------------
def evaluate(act, env: gym.Env, layout: HistoryLayout, config: TrainConfig, epoch: int = 0) -> dict:
    """Deterministic-policy runs: mean return, forward speed (m/s), steps, fall rate.

    Speed = forward distance / the planned run's duration (``eval_steps`` control steps, or
    the env's own episode length when it truncates first), so lunging and falling is not
    rewarded with a high speed.
    """
    nan = float("nan")
    if config.eval_episodes == 0 or config.eval_steps == 0:
        return {"eval_return": nan, "eval_speed": nan, "eval_steps": nan, "fell_rate": nan}
    dt = _control_dt(env)
    rets, speeds, steps, fells = [], [], [], []
    hist = OnlineHistory(layout)
    for _ in range(config.eval_episodes):
        obs, reset_info = env.reset()  # seeded once by start_env
        x = hist.reset(np.asarray(obs, dtype=np.float32))
        ret, n, fell, truncated, info = 0.0, 0, False, False, reset_info
        x0 = _x_of(reset_info)
        while n < config.eval_steps:
            obs, r, term, trunc, info = env.step(act(x))
            ret += float(r)
            n += 1
            x = hist.push(np.asarray(obs, dtype=np.float32))
            if term or trunc:
                fell = bool(info.get("fell", term))
                truncated = bool(trunc and not term)
                break
        rets.append(ret)
        steps.append(n)
        fells.append(fell)
        planned = n if truncated else config.eval_steps
        progress = info.get("x_progress")
        if progress is None and x0 is not None and _x_of(info) is not None:
            progress = _x_of(info) - x0
        speeds.append(float(progress) / (planned * dt) if progress is not None else nan)
    return {
        "eval_return": float(np.mean(rets)),
        "eval_speed": float(np.mean(speeds)),
        "eval_steps": float(np.mean(steps)),
        "fell_rate": float(np.mean(fells)),
    }


def _x_of(info: dict) -> float | None:
    pos = info.get("base_position")
    return None if pos is None else float(pos[0])


# ----- logging --------------------------------------------------------------------------------
class MetricsLog:
    """``metrics.csv`` (rewritten from the kept rows on resume) plus TensorBoard scalars."""

    def __init__(self, run_dir: Path, rows: list[dict], purge_step: int | None) -> None:
        self.path = run_dir / "metrics.csv"
        self.rows = list(rows)
        # rows after the checkpoint belong to a rolled-back future: rewrite the file
        tmp = self.path.with_name("metrics.csv.tmp")
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, METRIC_COLUMNS)
            w.writeheader()
            w.writerows(self.rows)
        os.replace(tmp, self.path)
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(run_dir / "tensorboard"), purge_step=purge_step)
        except ImportError:  # tensorboard is optional at run time
            self.tb = None

    def log(self, row: dict) -> None:
        row = {k: row.get(k, float("nan")) for k in METRIC_COLUMNS}
        self.rows.append(row)
        with open(self.path, "a", newline="") as fh:
            csv.DictWriter(fh, METRIC_COLUMNS).writerow(row)
            fh.flush()
        if self.tb is not None:
            for k, v in row.items():
                if k not in ("epoch", "step") and v is not None and not math.isnan(float(v)):
                    self.tb.add_scalar(f"train/{k}", float(v), int(row["step"]))
            self.tb.flush()

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()


def _progress(config: TrainConfig, total: int, initial: int):
    if not config.progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="step", dynamic_ncols=True, smoothing=0.05)


# ----- agents ---------------------------------------------------------------------------------
def build_agent(config: TrainConfig, layout: HistoryLayout, act_space, device):
    """The agent object of ``config.algo`` for ``layout`` and the env's action box."""
    from htssac.agents import DDPG, PPO, SAC, TD3

    a_dim = int(np.prod(act_space.shape))
    low, high = np.asarray(act_space.low, np.float32), np.asarray(act_space.high, np.float32)
    common = dict(hidden_sizes=config.hidden_sizes, gamma=config.gamma, lr=config.lr)
    common.update(encoder=config.encoder, device=device)
    off_policy = dict(polyak=config.polyak, precision=config.precision)
    if config.algo in ("sac", "td-sac", "hts-sac"):
        return SAC(
            layout, a_dim, low, high, alpha=config.alpha, **off_policy,
            auto_entropy=config.auto_entropy, target_entropy=config.target_entropy,
            critic_layer_norm=config.critic_layer_norm, **common,
        )  # fmt: skip
    if config.algo == "td3":
        return TD3(
            layout, a_dim, low, high, act_noise=config.act_noise, **off_policy,
            target_noise=config.target_noise, noise_clip=config.noise_clip,
            policy_delay=config.policy_delay, **common,
        )  # fmt: skip
    if config.algo == "ddpg":
        return DDPG(layout, a_dim, low, high, act_noise=config.act_noise, **off_policy, **common)
    if config.algo == "ppo":
        return PPO(
            layout, a_dim, low, high, gae_lambda=config.gae_lambda, clip_ratio=config.clip_ratio,
            epochs=config.ppo_epochs, minibatch_size=config.minibatch_size,
            ent_coef=config.ent_coef, vf_coef=config.vf_coef,
            max_grad_norm=config.max_grad_norm, **common,
        )  # fmt: skip
    raise ValueError(f"unknown algorithm {config.algo!r}")


# ----- entry point ----------------------------------------------------------------------------
# what a resumed run must keep: its environment (and world seed) and its networks
FIXED_ON_RESUME = (
    "algo", "env_id", "terrain", "env_options", "encoder", "hidden_sizes", "history", "seed",
    "critic_layer_norm",
)  # fmt: skip


def prepare_run(config: TrainConfig, out_dir: Path, resume: bool) -> TrainConfig:
    """Validate everything (config, env, layout, run folder) before any training starts."""
    out_dir = Path(out_dir)
    latest = out_dir / ck.CHECKPOINT_DIR / ck.LATEST
    _check_run_folder(out_dir)
    if resume:
        if not (out_dir / "config.json").is_file():
            raise FileNotFoundError(f"no run to resume in {out_dir} (config.json missing)")
        if not latest.is_file():
            raise FileNotFoundError(
                f"no checkpoint to resume in {out_dir}; train it afresh with --out"
            )
        saved = TrainConfig.from_json(out_dir / "config.json")
        changed = [k for k in FIXED_ON_RESUME if getattr(saved, k) != getattr(config, k)]
        if changed:
            raise ValueError(
                f"cannot change {changed} of the run in {out_dir} on resume "
                "(train a new run with --out instead)"
            )
        # the run keeps its own copy of the layout, whatever happened to the original
        if config.layout and (out_dir / "layout.json").is_file():
            config = config.with_overrides({"layout": str((out_dir / "layout.json").resolve())})
    elif latest.exists():
        raise FileExistsError(f"{out_dir} already holds a run; use --resume to continue it")
    config.validate()
    if config.layout:
        config = config.with_overrides({"layout": str(Path(config.layout).resolve())})
    return config


def _check_run_folder(out_dir: Path) -> None:
    """The run folder must be (or become, under an existing folder) a directory."""
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"run folder {out_dir} exists and is not a folder")
    parent = out_dir.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"cannot create run folder {out_dir}: {parent} is a file")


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


class RunFolderLock:
    """An exclusive lock on ``RUN/.lock``, so that two processes never write one run.

    ``flock`` locks belong to the open file and the kernel drops them when the process
    ends, a kill included, so a killed run never leaves a stale lock behind.  Taken at
    once when the folder exists, else by :meth:`acquire` after it is created; a no-op
    where ``fcntl`` is missing (Windows).
    """

    def __init__(self, run_dir: Path) -> None:
        self.run_dir, self.fd = run_dir, None
        if run_dir.is_dir():
            self.acquire()

    def acquire(self) -> None:
        if self.fd is not None:
            return
        try:
            import fcntl
        except ImportError:
            return
        fd = os.open(self.run_dir / ".lock", os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise ValueError(f"{self.run_dir} is in use by another training process") from None
        self.fd = fd

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def _train_locked(config: TrainConfig, out_dir: Path, resume: bool, lock: RunFolderLock) -> dict:
    set_threads(config)
    keep_freed_memory()
    device = resolve_device(config)
    env = make_env(config)
    eval_env = None
    try:
        names = channel_names_of(env)
        if resume and (out_dir / "layout.json").is_file():
            layout = HistoryLayout.from_json(out_dir / "layout.json")
            layout.check_fits(names)
        else:
            layout = resolve_layout(config, names)
        started = False

        def begin() -> None:
            """Write the run's files: called by the runner once it is sure to train (on
            resume after the checkpoint has loaded), so a refused resume changes nothing."""
            nonlocal started
            out_dir.mkdir(parents=True, exist_ok=True)
            lock.acquire()
            if not resume:  # a folder killed before its first checkpoint starts afresh
                shutil.rmtree(out_dir / "tensorboard", ignore_errors=True)
            (out_dir / ck.CHECKPOINT_DIR).mkdir(exist_ok=True)
            config.to_json(out_dir / "config.json")
            layout.to_json(out_dir / "layout.json")
            started = True

        eval_env = make_env(config) if config.eval_episodes and config.eval_steps else None
        _note_if_no_updates(config)
        runner = _train_ppo if config.algo == "ppo" else _train_off_policy
        try:
            return runner(config, out_dir, env, eval_env, layout, names, device, resume, begin)
        except BaseException as exc:
            if started:
                step = _last_step(out_dir)
                state = "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed"
                ck.write_status(out_dir, state, step, config.steps, error=repr(exc)[:500])
            raise
    finally:
        env.close()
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


def _last_status(out_dir: Path) -> dict:
    try:
        status = json.loads((out_dir / "status.json").read_text())
    except (OSError, ValueError):
        return {}
    return status if isinstance(status, dict) else {}


def _last_step(out_dir: Path) -> int:
    try:
        return int(_last_status(out_dir)["step"])
    except (KeyError, TypeError, ValueError):
        return 0


def _meta(env: gym.Env, names, layout: HistoryLayout) -> dict[str, Any]:
    return {
        "obs_dim": int(np.prod(env.observation_space.shape)),
        "act_dim": int(np.prod(env.action_space.shape)),
        "act_low": np.asarray(env.action_space.low, np.float32).tolist(),
        "act_high": np.asarray(env.action_space.high, np.float32).tolist(),
        "channel_names": list(names),
        "layout_lengths": list(layout.lengths),
    }


def _checkpoint(run_dir: Path, state: dict, buffer=None) -> None:
    """Buffer first (under a step-stamped name), then ``latest.pt`` naming it."""
    cdir = run_dir / ck.CHECKPOINT_DIR
    old = sorted(cdir.glob("buffer-*.npz"))
    if buffer is not None:
        name = f"buffer-{state['step']:012d}.npz"
        buffer.save(cdir / name)
        state["buffer_file"] = name
    ck.save_torch(cdir / ck.LATEST, state)
    for p in old:  # only now is the previous buffer no longer referenced
        if p.name != state.get("buffer_file"):
            p.unlink(missing_ok=True)


def _resume_point(state: dict, config: TrainConfig, out_dir: Path) -> dict | None:
    """Check a loaded checkpoint against ``total_steps``: the summary of the finished run
    when there is nothing left to do (nothing is written), else ``None``."""
    step, total = int(state["step"]), config.steps
    if step > total:
        raise ValueError(
            f"the run in {out_dir} is already at step {step}, beyond total_steps={total}"
        )
    if step < total:
        return None
    print(f"{out_dir}: already finished at step {step}; nothing to do", file=sys.stderr)
    if _last_status(out_dir).get("state") != "finished":  # killed just before saying so
        ck.write_status(out_dir, "finished", step, total)
    return _summary(config, out_dir, step, state["wall_time_s"], state["metrics"])


def _summary(config, out_dir, step, wall, rows: list[dict]) -> dict:
    last = rows[-1] if rows else {}
    return {
        "run_dir": str(out_dir),
        "algo": config.algo,
        "step": step,
        "total_steps": config.steps,
        "wall_time_s": wall,
        "steps_per_s": last.get("steps_per_s", float("nan")),
        **{k: last.get(k, float("nan")) for k in METRIC_COLUMNS[4:]},
    }


def _train_off_policy(config, out_dir, env, eval_env, layout, names, device, resume, begin):
    from htssac.agents import ReplayBuffer

    total = config.steps
    agent = build_agent(config, layout, env.action_space, device)
    obs_dim = int(np.prod(env.observation_space.shape))
    low, high = env.action_space.low, env.action_space.high
    rng = np.random.default_rng(config.seed)
    if resume:
        state = ck.load_torch(out_dir / ck.CHECKPOINT_DIR / ck.LATEST, device)
        finished = _resume_point(state, config, out_dir)
        if finished is not None:
            return finished
        agent.load_state_dict(state["agent"])
        buffer = ReplayBuffer.load(
            out_dir / ck.CHECKPOINT_DIR / state["buffer_file"], config.replay_size, device
        )
        buffer.mark_truncated_last()  # the running episode ends at the checkpoint
        ck.set_rng_state(state["rng"])
        rng.bit_generator.state = state["loop_rng"]
        step, episode, epoch = state["step"], state["episode"] + 1, state["epoch"]
        wall0, rows = state["wall_time_s"], state["metrics"]
        recent = deque(state["recent_returns"], maxlen=20)
    else:
        ck.seed_everything(config.seed)
        buffer = ReplayBuffer(obs_dim, len(low), config.replay_size, names, device)
        step, episode, epoch, wall0, rows = 0, 0, 0, 0.0, []
        recent = deque(maxlen=20)
    begin()
    # the epoch logged at the checkpoint's step is kept; what came after it is rolled back
    metrics = MetricsLog(out_dir, rows, purge_step=step + 1 if resume else None)
    ck.write_status(out_dir, "running", step, total)
    every = config.checkpoint_every or config.steps_per_epoch
    meta = _meta(env, names, layout)

    hist = OnlineHistory(layout)
    obs = start_env(env, config.seed, state.get("env_rng") if resume else None)
    if eval_env is not None:
        start_env(eval_env, config.seed + 1_000_003, state.get("eval_env_rng") if resume else None)
    x = hist.reset(obs)
    ep_ret, ep_step = 0.0, 0
    epoch_returns: list[float] = []
    loss_sum: dict[str, torch.Tensor] = {}
    n_updates = 0
    t_start = time.perf_counter()
    t_epoch, step_epoch = t_start, step
    bar = _progress(config, total, step)
    act_fn = lambda v: agent.act(v, deterministic=True)  # noqa: E731
    try:
        while step < total:
            if step < config.start_steps:
                a = rng.uniform(low, high).astype(np.float32)
            else:
                a = agent.act(x)
            next_obs, r, term, trunc, info = env.step(a)
            next_obs = np.asarray(next_obs, dtype=np.float32)
            buffer.add(obs, a, r, next_obs, term, trunc, episode, ep_step, step)
            step += 1
            ep_ret += float(r)
            ep_step += 1
            if term or trunc:
                recent.append(ep_ret)
                epoch_returns.append(ep_ret)
                episode += 1
                obs, _ = env.reset()
                obs = np.asarray(obs, dtype=np.float32)
                x = hist.reset(obs)
                ep_ret, ep_step = 0.0, 0
            else:
                obs = next_obs
                x = hist.push(obs)

            if step >= config.update_after and step % config.update_every == 0:
                batches = buffer.sample_batches(config.updates_per_block, config.batch_size, layout)
                for batch in batches:
                    out = agent.update(batch)
                    for k, v in out.items():
                        loss_sum[k] = loss_sum[k] + v if k in loss_sum else v
                    n_updates += 1

            if bar is not None and step % 200 == 0:
                # tqdm shows steps/s itself; the postfix adds the recent episode return
                bar.set_postfix_str(f"return {np.mean(recent):.1f}" if recent else "", False)
                bar.update(step - bar.n)

            if step % config.steps_per_epoch == 0 or step == total:
                epoch += 1
                now = time.perf_counter()
                row = {
                    "epoch": epoch,
                    "step": step,
                    "wall_time_s": wall0 + now - t_start,
                    "steps_per_s": (step - step_epoch) / max(now - t_epoch, 1e-9),
                    "train_return": float(np.mean(epoch_returns or recent or [np.nan])),
                    "alpha": agent.alpha,
                    **{k: float(v) / max(n_updates, 1) for k, v in loss_sum.items()},
                }
                if eval_env is not None:
                    row.update(evaluate(act_fn, eval_env, layout, config, epoch))
                metrics.log(row)
                epoch_returns, loss_sum, n_updates = [], {}, 0
                t_epoch, step_epoch = time.perf_counter(), step
            if step % every == 0 or step == total:
                _checkpoint(
                    out_dir,
                    {
                        "algo": config.algo,
                        "step": step,
                        "episode": episode,
                        "epoch": epoch,
                        "wall_time_s": wall0 + time.perf_counter() - t_start,
                        "agent": agent.state_dict(),
                        "rng": ck.rng_state(),
                        "loop_rng": rng.bit_generator.state,
                        "env_rng": env_rng_state(env),
                        "eval_env_rng": env_rng_state(eval_env) if eval_env else None,
                        "metrics": metrics.rows,
                        "recent_returns": list(recent),
                        "meta": meta,
                    },
                    buffer,
                )
                ck.write_status(out_dir, "running", step, total)
    finally:
        if bar is not None:
            bar.update(step - bar.n)
            bar.close()
        metrics.close()
    wall = wall0 + time.perf_counter() - t_start
    if config.save_replay:
        buffer.save(out_dir / "replay.npz")
    ck.write_status(out_dir, "finished", step, total)
    return _summary(config, out_dir, step, wall, metrics.rows)


def _train_ppo(config, out_dir, env, eval_env, layout, names, device, resume, begin):
    from htssac.agents.ppo import RolloutStorage

    total = config.steps
    agent = build_agent(config, layout, env.action_space, device)
    n_envs = config.n_envs
    if resume:
        state = ck.load_torch(out_dir / ck.CHECKPOINT_DIR / ck.LATEST, device)
        finished = _resume_point(state, config, out_dir)
        if finished is not None:
            return finished
        agent.load_state_dict(state["agent"])
        ck.set_rng_state(state["rng"])
        step, epoch, it = state["step"], state["epoch"], state["iteration"]
        wall0, rows = state["wall_time_s"], state["metrics"]
        recent = deque(state["recent_returns"], maxlen=20)
    else:
        ck.seed_everything(config.seed)
        step, epoch, it, wall0, rows = 0, 0, 0, 0.0, []
        recent = deque(maxlen=20)
    begin()
    # the epoch logged at the checkpoint's step is kept; what came after it is rolled back
    metrics = MetricsLog(out_dir, rows, purge_step=step + 1 if resume else None)
    ck.write_status(out_dir, "running", step, total)
    every = config.checkpoint_every or config.steps_per_epoch
    meta = _meta(env, names, layout)

    venv = gym.vector.SyncVectorEnv(
        [lambda: HistoryEnv(make_env(config), layout) for _ in range(n_envs)],
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
    )
    seeds = [episode_seed(config.seed, it * n_envs + i) for i in range(n_envs)]
    x, _ = venv.reset(seed=seeds)
    if eval_env is not None:
        start_env(eval_env, config.seed + 1_000_003, state.get("eval_env_rng") if resume else None)
    ep_ret = np.zeros(n_envs)
    epoch_returns: list[float] = []
    t_start = time.perf_counter()
    t_epoch, step_epoch = t_start, step
    next_epoch = (step // config.steps_per_epoch + 1) * config.steps_per_epoch
    next_ckpt = (step // every + 1) * every
    bar = _progress(config, total, step)
    act_fn = lambda v: agent.act(v, deterministic=True)  # noqa: E731
    stats: dict[str, float] = {}
    try:
        while step < total:
            T = min(config.n_steps, -(-(total - step) // n_envs))
            ro = RolloutStorage(T, n_envs, layout.width, len(env.action_space.low))
            for _ in range(T):
                a, raw, logp, v = agent.step(x)
                x2, r, term, trunc, info = venv.step(a)
                r = np.asarray(r, dtype=np.float32).copy()
                ep_ret += r
                done = np.logical_or(term, trunc)
                if np.any(trunc & ~term):  # bootstrap time-limit ends from the final obs
                    final = np.stack([info["final_obs"][i] if trunc[i] and not term[i]
                                      else x2[i] for i in range(n_envs)])  # fmt: skip
                    fv = agent.value(final).cpu().numpy()
                    r = r + config.gamma * fv * (trunc & ~term)
                for i in np.flatnonzero(done):
                    recent.append(float(ep_ret[i]))
                    epoch_returns.append(float(ep_ret[i]))
                    ep_ret[i] = 0.0
                ro.add(torch.as_tensor(x), raw, logp, torch.as_tensor(r),
                       torch.as_tensor(done, dtype=torch.float32), v)  # fmt: skip
                x = x2
            step += T * n_envs
            it += 1
            stats = agent.update(ro, agent.value(x).cpu())
            if bar is not None:
                # tqdm shows steps/s itself; the postfix adds the recent episode return
                bar.set_postfix_str(f"return {np.mean(recent):.1f}" if recent else "", False)
                bar.update(step - bar.n)
            if step >= next_epoch or step >= total:
                epoch += 1
                next_epoch = (step // config.steps_per_epoch + 1) * config.steps_per_epoch
                now = time.perf_counter()
                row = {
                    "epoch": epoch,
                    "step": step,
                    "wall_time_s": wall0 + now - t_start,
                    "steps_per_s": (step - step_epoch) / max(now - t_epoch, 1e-9),
                    "train_return": float(np.mean(epoch_returns or recent or [np.nan])),
                    "alpha": float("nan"),
                    **stats,
                }
                if eval_env is not None:
                    row.update(evaluate(act_fn, eval_env, layout, config, epoch))
                metrics.log(row)
                epoch_returns = []
                t_epoch, step_epoch = time.perf_counter(), step
            if step >= next_ckpt or step >= total:
                next_ckpt = (step // every + 1) * every
                _checkpoint(
                    out_dir,
                    {
                        "algo": config.algo,
                        "step": step,
                        "epoch": epoch,
                        "iteration": it,
                        "eval_env_rng": env_rng_state(eval_env) if eval_env else None,
                        "wall_time_s": wall0 + time.perf_counter() - t_start,
                        "agent": agent.state_dict(),
                        "rng": ck.rng_state(),
                        "metrics": metrics.rows,
                        "recent_returns": list(recent),
                        "meta": meta,
                    },
                )
                ck.write_status(out_dir, "running", step, total)
    finally:
        venv.close()
        if bar is not None:
            bar.close()
        metrics.close()
    wall = wall0 + time.perf_counter() - t_start
    ck.write_status(out_dir, "finished", step, total)
    return _summary(config, out_dir, step, wall, metrics.rows)
