"""Where the replay loop's transitions come from (``collector``): inline, or a process.

``"inline"`` (the default): the loop steps the training environment itself, acting with
the agent as it is at that step, then updates; one core does both in turn.

``"process"``: **pipelined collection in lockstep**.  A collector process owns the
training environment and a copy of the agent.  The run is cut into blocks that end
where the loop updates (multiples of ``update_every``, and the last step).  When the
learner takes the first transition of block ``j`` it sends the collector its actor's
current weights and the steps of block ``j + 1``, then stores block ``j`` and runs the
updates due at its end while the collector steps block ``j + 1`` on the other core.  So
block ``j + 1`` is collected with the weights after the updates that ended block
``j - 1``: the behaviour policy lags one block (``update_every`` steps) behind inline
collection, and that is the only difference in the algorithm.  Every update samples the
same buffer contents (all steps up to its block's end) with the same generator as inline.

Reproducibility: the hand-over points are fixed steps, so a seed gives the same run
(metrics, buffer, weights) on every try; an inline and a process run of one seed are two
different runs.  The random ``start_steps`` actions come from the loop's generator as
inline, so the first ``start_steps`` transitions and every update up to the first
block collected with the policy are the same in both.  The collector acts with its own
torch generator (seeded with ``seed + COLLECTOR_SEED_OFFSET``, checkpointed as
``collector_rng``); the learner's generator then serves only sampling and updates.

Resume: the checkpoint keeps the collector's generators at the checkpoint's step (the
loop's, the environment's and ``collector_rng``), so the collector restarts from them as
the inline loop restarts its environment: the episode running at the checkpoint ends
there, and the first block after the resume is collected with the checkpoint's weights
(the pipeline starts again; its lag comes back from the second block on).

The collector process is started with the ``spawn`` method (torch and fork do not mix),
uses one torch thread, ignores Ctrl-C (the learner decides) and ends with the learner:
daemonic, and it stops when its pipe closes.  A failure in it is raised in the learner
as a :class:`CollectorError` carrying its traceback; every receive polls the process's
liveness, so nothing waits for a dead collector.
"""

from __future__ import annotations

import multiprocessing as mp
import random
import signal
import time
import traceback
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from htssac.layout import HistoryLayout

from .config import TrainConfig
from .environment import env_rng_state, make_env, start_env
from .epochs import RunSetup, curriculum_level
from .factory import build_agent

COLLECTOR_SEED_OFFSET = 2_000_003
"""The collector process seeds its acting generators with ``seed + COLLECTOR_SEED_OFFSET``."""

RECEIVE_TIMEOUT_S = 900.0
"""The longest wait for one block from a live collector (a curriculum builds its worlds
in the first one) before the learner gives up; a dead collector is noticed at once."""

_POLL_S = 0.2  # how often a waiting learner checks that the collector still lives
_STOP_S = 5.0  # how long a stopping collector may take before it is terminated

Transition = tuple[
    np.ndarray, np.ndarray, float, np.ndarray, bool, bool, np.ndarray | None, np.ndarray | None
]
"""``(obs, act, rew, next_obs, terminated, truncated, privileged, next_privileged)``, raw
observations; the privileged vectors of s and s' are None unless a privileged critic
asks for them (``privileged_critic``)."""
_FIELDS = (
    "obs", "act", "rew", "next_obs", "terminated", "truncated", "privileged", "next_privileged",
)  # fmt: skip


class CollectorError(RuntimeError):
    """The collector process failed or died; the message holds what it said."""


def loop_rng(config: TrainConfig, saved: dict | None = None) -> np.random.Generator:
    """The loop's own generator (the random ``start_steps`` actions): seeded from
    ``config.seed``, or continued from a checkpoint's ``loop_rng``."""
    rng = np.random.default_rng(config.seed)
    if saved is not None:
        rng.bit_generator.state = saved
    return rng


class EnvStepper:
    """The training environment and the behaviour policy, one step at a time: uniform
    random actions before ``start_steps``, then ``act``; a finished episode is followed
    by a reset.  Both collectors step through this one class.  With ``privileged`` the
    transitions carry the environment's ``info["privileged"]`` of s and s'."""

    def __init__(
        self,
        env: gym.Env,
        rng: np.random.Generator,
        act: Callable[[np.ndarray], np.ndarray],
        start_steps: int,
        privileged: bool = False,
    ) -> None:
        self.env, self.rng, self.act, self.start_steps = env, rng, act, int(start_steps)
        self.low, self.high = env.action_space.low, env.action_space.high
        self.privileged = bool(privileged)
        self.x: np.ndarray | None = None
        self.obs: np.ndarray | None = None
        self.priv: np.ndarray | None = None  # the current state's privileged vector

    def start(self, seed: int, env_state: dict | None) -> None:
        """The first reset (:func:`start_env`: seeded, or continued from a checkpoint)."""
        self.x, info = start_env(self.env, seed, env_state)
        self.obs = info["raw_obs"]
        self.priv = info["privileged"] if self.privileged else None

    def step(self, step: int) -> Transition:
        """Act at global step ``step`` and step the environment."""
        if step < self.start_steps:
            a = self.rng.uniform(self.low, self.high).astype(np.float32)
        else:
            a = self.act(self.x)
        x2, r, term, trunc, info = self.env.step(a)
        obs, next_obs = self.obs, info["raw_obs"]
        priv, next_priv = self.priv, (info["privileged"] if self.privileged else None)
        if term or trunc:
            self.x, info = self.env.reset()
            self.obs = info["raw_obs"]
            self.priv = info["privileged"] if self.privileged else None
        else:
            self.x, self.obs, self.priv = x2, next_obs, next_priv
        return obs, a, r, next_obs, term, trunc, priv, next_priv

    def state(self) -> dict[str, Any]:
        """The generators a checkpoint keeps: the loop's and the environment's."""
        return {"loop_rng": self.rng.bit_generator.state, "env_rng": env_rng_state(self.env)}


class InlineCollector:
    """``collector = "inline"``: the environment stepped in the learner's process, with
    the agent itself (the loop's behaviour since the start, bit for bit)."""

    def __init__(self, setup: RunSetup, agent: Any, state: dict | None) -> None:
        config = setup.config
        self.env_view = setup.env  # what the epochs read the curriculum level from
        rng = loop_rng(config, state["loop_rng"] if state else None)
        self._stepper = EnvStepper(
            setup.env, rng, agent.act, config.start_steps, config.privileged_critic
        )
        self._seed, self._env_state = config.seed, state.get("env_rng") if state else None

    def start(self, step: int) -> None:
        """Reset the environment (seeded once, or from the checkpoint)."""
        self._stepper.start(self._seed, self._env_state)

    def step(self, step: int) -> Transition:
        """The transition of global step ``step``."""
        return self._stepper.step(step)

    def state(self, step: int) -> dict[str, Any]:
        """The collection's entries of the checkpoint at ``step``."""
        return self._stepper.state()

    def close(self) -> None:
        """Nothing to release: the trainer closes the environment."""


class EnvView:
    """What the learner reads of the collector's environment: the curriculum level after
    the step it has reached (NaN for an environment without one), as
    :func:`htssac.training.epochs.curriculum_level` reads it."""

    def __init__(self) -> None:
        self.mean_level = float("nan")

    @property
    def unwrapped(self) -> EnvView:
        """Itself, as a gymnasium environment's ``unwrapped`` is the base environment."""
        return self


def block_end(config: TrainConfig, start: int) -> int:
    """Where the block that starts at ``start`` ends: the next update point (a multiple
    of ``update_every``) or the run's last step."""
    k = config.update_every
    return min((start // k + 1) * k, config.steps)


def checkpoint_due(config: TrainConfig, step: int) -> bool:
    """Whether the epochs checkpoint once ``step`` steps are done (their rule:
    multiples of ``checkpoint_every``, default ``steps_per_epoch``, and the last step)."""
    every = config.checkpoint_every or config.steps_per_epoch
    return step % every == 0 or step >= config.steps


class ProcessCollector:
    """``collector = "process"``: the environment stepped in a collector process, a block
    ahead of the learner (see the module's docstring for the protocol and its lag)."""

    def __init__(self, setup: RunSetup, agent: Any, state: dict | None) -> None:
        self.config, self.agent = setup.config, agent
        self.env_view = EnvView()
        layout: HistoryLayout = setup.layout
        self._spec = {
            "config": setup.config.to_dict(),
            "channel_names": list(layout.channel_names),
            "lengths": list(layout.lengths),
            "loop_rng": state["loop_rng"] if state else None,
            "env_rng": state.get("env_rng") if state else None,
            "collector_rng": state.get("collector_rng") if state else None,
        }
        self._proc: Any = None
        self._conn: Any = None
        self._block: dict[str, np.ndarray] = {}
        self._pos = self._n = 0
        self._pending: tuple[int, int] | None = None
        self._snapshots: dict[int, dict[str, Any]] = {}

    def start(self, step: int) -> None:
        """Start the collector process and ask it for the first block."""
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=collector_main, args=(child, self._spec), name="htssac-collector", daemon=True
        )
        self._proc.start()
        child.close()  # the learner's copy: when the collector dies, the pipe says so
        if step < self.config.steps:
            self._request(step)

    def step(self, step: int) -> Transition:
        """The transition of global step ``step``, from the block that holds it."""
        if self._pos == self._n:
            self._next_block(step)
        i = self._pos
        self._pos += 1
        b = self._block
        self.env_view.mean_level = float(b["level"][i])
        term, trunc = bool(b["terminated"][i]), bool(b["truncated"][i])
        priv = next_priv = None
        if "privileged" in b:
            priv, next_priv = b["privileged"][i], b["next_privileged"][i]
        obs, act, rew, next_obs = b["obs"][i], b["act"][i], float(b["rew"][i]), b["next_obs"][i]
        return obs, act, rew, next_obs, term, trunc, priv, next_priv

    def state(self, step: int) -> dict[str, Any]:
        """The collector's generators right after step ``step`` (sent with its block)."""
        if step not in self._snapshots:
            raise CollectorError(f"the collector sent no state for the checkpoint at step {step}")
        return self._snapshots.pop(step)

    def _next_block(self, step: int) -> None:
        """Receive the block that starts at ``step``; ask for the next one with the
        weights the actor has now."""
        if self._pending is None or self._pending[0] != step:
            raise CollectorError(f"no block was asked for from step {step}")
        start, stop = self._pending
        reply = self._receive(f"block {start}-{stop}")
        self._block, self._snapshots = reply["arrays"], {**self._snapshots, **reply["snapshots"]}
        self._pos, self._n = 0, stop - start
        self._pending = None
        if stop < self.config.steps:
            self._request(stop)

    def _request(self, start: int) -> None:
        stop = block_end(self.config, start)
        weights = {k: v.detach().cpu().numpy() for k, v in self.agent.actor.state_dict().items()}
        try:
            self._conn.send(("collect", start, stop, weights))
        except OSError:  # it died before reading: say why, as a receive does
            self._receive(f"block {start}-{stop}")
            raise CollectorError("the collector process stopped reading") from None
        self._pending = (start, stop)

    def _receive(self, what: str) -> dict[str, Any]:
        """The collector's next reply; a CollectorError when it failed, died or is silent
        for ``RECEIVE_TIMEOUT_S``."""
        deadline = time.monotonic() + RECEIVE_TIMEOUT_S
        while not self._conn.poll(_POLL_S):
            if not self._proc.is_alive():
                break  # a last message may still be in the pipe: poll once more below
            if time.monotonic() > deadline:
                raise CollectorError(f"the collector sent no {what} in {RECEIVE_TIMEOUT_S:.0f} s")
        try:
            if not self._conn.poll(0):
                raise EOFError
            kind, payload = self._conn.recv()
        except (EOFError, OSError):
            self._proc.join(_STOP_S)  # it has closed its end: let it finish, for its code
            raise CollectorError(
                f"the collector process ended (exit code {self._proc.exitcode}) before "
                f"sending {what}"
            ) from None
        if kind == "error":  # the exception first, so that its first line says it all
            last = (payload.strip().splitlines() or ["?"])[-1]
            raise CollectorError(
                f"the collector process failed during {what}: {last}\nits traceback:\n{payload}"
            )
        return payload

    def close(self) -> None:
        """Stop the collector (asked, then terminated, then killed) and wait for it."""
        proc, conn = self._proc, self._conn
        if proc is None:
            return
        self._proc = None
        try:
            conn.send(("stop", None, None, None))
        except OSError:
            pass
        deadline = time.monotonic() + _STOP_S
        while proc.is_alive() and time.monotonic() < deadline:
            try:  # a block it is sending would keep it from reading the stop
                if conn.poll(_POLL_S):
                    conn.recv()
            except (EOFError, OSError):
                proc.join(_POLL_S)
        for end in (proc.terminate, proc.kill):
            if not proc.is_alive():
                break
            end()
            proc.join(_STOP_S)
        proc.join()
        conn.close()


def make_collector(
    setup: RunSetup, agent: Any, state: dict | None
) -> InlineCollector | ProcessCollector:
    """The collector of ``setup.config.collector`` (not started yet)."""
    if setup.config.collector == "process":
        return ProcessCollector(setup, agent, state)
    return InlineCollector(setup, agent, state)


# ----- the collector process -----------------------------------------------------------------
def _rng_snapshot() -> dict[str, Any]:
    """The collector's global generators (torch's as a numpy array, for the pipe)."""
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state().numpy(),
    }


def _seed_collector(seed: int, saved: dict[str, Any] | None) -> None:
    if saved is None:
        random.seed(seed + COLLECTOR_SEED_OFFSET)
        np.random.seed((seed + COLLECTOR_SEED_OFFSET) % 2**32)
        torch.manual_seed(seed + COLLECTOR_SEED_OFFSET)
        return
    random.setstate(saved["python"])
    np.random.set_state(saved["numpy"])
    torch.set_rng_state(torch.from_numpy(np.asarray(saved["torch"], np.uint8)))


class _Worker:
    """The collector's environment, agent copy and stepper (in the collector process)."""

    def __init__(self, spec: dict[str, Any]) -> None:
        from htssac.envs.wrappers import HistoryWrapper

        self.config = config = TrainConfig.from_dict(spec["config"])
        layout = HistoryLayout(tuple(spec["channel_names"]), tuple(spec["lengths"]))
        self.env = HistoryWrapper(make_env(config), layout)
        self.agent = build_agent(config, layout, self.env.action_space, torch.device("cpu"))
        _seed_collector(config.seed, spec["collector_rng"])
        rng = loop_rng(config, spec["loop_rng"])
        self.stepper = EnvStepper(
            self.env, rng, self.agent.act, config.start_steps, config.privileged_critic
        )
        self.stepper.start(config.seed, spec["env_rng"])

    def collect(self, start: int, stop: int, weights: dict[str, np.ndarray]) -> dict[str, Any]:
        """Steps ``start .. stop - 1`` with the actor's ``weights``: the arrays of the
        block, and the generators after each step where a checkpoint falls."""
        self.agent.actor.load_state_dict({k: torch.from_numpy(v) for k, v in weights.items()})
        n, env = stop - start, self.env
        obs_dim = len(self.stepper.obs)  # raw channels, as the buffer stores them
        out = {
            "obs": np.zeros((n, obs_dim), np.float32),
            "act": np.zeros((n, *env.action_space.shape), np.float32),
            "rew": np.zeros(n, np.float64),  # the learner sums episode returns from these
            "next_obs": np.zeros((n, obs_dim), np.float32),
            "terminated": np.zeros(n, bool),
            "truncated": np.zeros(n, bool),
            "level": np.zeros(n, np.float64),
        }
        if self.stepper.privileged:
            width = len(self.stepper.priv)
            out["privileged"] = np.zeros((n, width), np.float32)
            out["next_privileged"] = np.zeros((n, width), np.float32)
        snapshots = {}
        for i, step in enumerate(range(start, stop)):
            transition = self.stepper.step(step)
            for key, value in zip(_FIELDS, transition, strict=True):
                if value is not None:  # the privileged vectors, when not collected
                    out[key][i] = value
            out["level"][i] = curriculum_level(env)
            if checkpoint_due(self.config, step + 1):
                snapshots[step + 1] = {**self.stepper.state(), "collector_rng": _rng_snapshot()}
        return {"arrays": out, "snapshots": snapshots}

    def close(self) -> None:
        self.env.close()


def collector_main(conn: Any, spec: dict[str, Any]) -> None:
    """The collector process: answer each ``("collect", start, stop, weights)`` with a
    block until ``("stop", ...)`` or until the learner's end of the pipe closes; a
    failure is sent back as ``("error", traceback)`` before the process ends."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the learner, which stops us
    torch.set_num_threads(1)
    worker = None
    try:
        worker = _Worker(spec)
        while True:
            kind, start, stop, weights = conn.recv()
            if kind == "stop":
                break
            conn.send(("block", worker.collect(start, stop, weights)))
    except (EOFError, BrokenPipeError):
        pass  # the learner is gone
    except BaseException:
        try:
            conn.send(("error", traceback.format_exc()))
        except OSError:
            pass
    finally:
        if worker is not None:
            worker.close()
        conn.close()
