"""Running a policy through an environment and recording what happened (paper §4.2).

A forward run of a policy for ``steps`` control steps (:func:`rollout`) records the
robot's state every step in a :class:`Trace`; :meth:`Trace.metrics` measures the run:

* ``speed`` (m/s) = forward distance / the *full* run's duration (``steps × dt``), also when
  the robot fell earlier: a lunge-and-fall policy is not fast (docs/design.md);
* ``fell``, ``steps_survived`` beside it;
* ``yaw_mse`` (rad²): mean of (yaw − yaw at reset)² over the survived steps, likewise
  ``roll_mse`` and ``pitch_mse`` around 0;
* ``peak_roll``, ``peak_pitch`` (rad): the largest |roll| and |pitch| of the survived
  steps, to read against the fall rule's tilt limit (``MAX_TILT`` of the environment,
  0.8 rad): a gait that rocks near it falls on its next bad step;
* ``y_dev`` (m): mean |y − y₀|, ``y_dev_final``, ``y_var`` (variance of y);
* ``energy`` (J): Σ of the environment's per-step mechanical energy Σ|τ·ω|·dt, ``power``
  (W) over the survived time, ``return`` (Σ reward);
* ``fall_x`` and ``fall_cause``: the forward distance at a fall, and which part of the
  fall rule ended the run (roll or pitch past the tilt limit, or the base too low);
* ``body_contact_share``: the share of the survived steps in which anything but a foot
  (the body, a hip, a knee) touched the ground (NaN for an environment that does not
  report ``info["body_contact"]``);
* ``edge_contact_share``: the share of the survived steps in which a foot pressed on an
  edge (a step's riser or nose: ``info["foot_edge_contact"]``, NaN where not reported), and
  ``fall_after_edge``: whether a fall came within :data:`EDGE_FALL_WINDOW_S` of such a
  contact (a foot caught on a step edge rather than a tilt from a plain step), read
  against ``after_edge_share``, the share of the survived steps that are that soon after
  one (what a fall at a random step would give).

:func:`walks` is the walking criterion on those metrics.  Training's per-epoch
evaluation and ``htssac evaluate`` (:mod:`htssac.evaluation`) both run this rollout, so
this module depends on neither.
"""

from __future__ import annotations

import io
import math
import os
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

EVAL_STEPS = 1000
"""Control steps of an evaluation run unless told otherwise: the paper's 10 s at 100 Hz."""

WALK_SPEED = 0.4
"""m/s over the full run that a fall-free run must reach to count as walking (docs/design.md)."""


def walks(speed: float, fell: bool, steps_survived: int, steps: int = EVAL_STEPS) -> bool:
    """The walking criterion of time-to-walk (docs/design.md): a run of ``steps`` control steps
    that survived all of them without a fall at ``speed`` >= :data:`WALK_SPEED` m/s, the
    speed measured as distance over the full run's duration."""
    return (not fell) and int(steps_survived) >= int(steps) and float(speed) >= WALK_SPEED


_TRACE_PER_STEP = (
    "position", "velocity", "rpy", "contacts", "joint_angles", "joint_velocities",
    "joint_torques", "energy", "reward",
)  # fmt: skip
_TRACE_SCALARS = ("fell", "dt", "steps")
"""What a trace file holds (:meth:`Trace.to_npz_bytes`, :meth:`Trace.read_npz`)."""

EDGE_FALL_WINDOW_S = 0.3
"""s before a fall within which a foot's edge contact counts as the fall's (``fall_after_edge``):
about one stride at 1.5 m/s."""

_CONTACT_FLAGS = ("body_contact", "edge_contact")
"""The optional per-step 0/1 channels of a trace (NaN where the environment does not say)."""

STORED_TRACE_CHANNELS = ("position", "rpy", "contacts", *_CONTACT_FLAGS)
"""What a results store keeps of a trace (``to_npz_bytes(stored=True)``): the channels its
reports draw, in float32 (7 significant digits: 2 µm at 20 m), a tenth of the full file.
A run's metrics were measured on the full float64 trace before it was stored; the other
channels are made again by evaluating the run's stored actor (``htssac evaluate RUN``),
and the full traces of the runs stored before this rule are in git history
(docs/experiments/README.md).  Read back, the channels left out are NaN."""

_CHANNEL_WIDTH = {"velocity": 3, "joint_angles": 12, "joint_velocities": 12, "joint_torques": 12}
"""Columns of the per-step channels a stored trace may lack (the others are 1-D)."""


@dataclass
class Trace:
    """Per-step records of one evaluation run (index 0 = the state at reset)."""

    terrain: str
    episode: int
    steps: int  # requested run length
    dt: float
    position: np.ndarray  # (T+1, 3)
    velocity: np.ndarray  # (T+1, 3)
    rpy: np.ndarray  # (T+1, 3)
    contacts: np.ndarray  # (T+1, 4) bool
    joint_angles: np.ndarray  # (T+1, 12)
    joint_velocities: np.ndarray  # (T+1, 12)
    joint_torques: np.ndarray  # (T+1, 12)
    energy: np.ndarray  # (T+1,), 0 at reset
    reward: np.ndarray  # (T+1,), 0 at reset
    fell: bool
    frames: list[np.ndarray] | None = None
    body_contact: np.ndarray | None = None
    """(T+1,) 1.0 where anything but a foot touched the ground, NaN where the environment
    does not say; ``None`` for a trace stored before it was recorded."""
    edge_contact: np.ndarray | None = None
    """(T+1,) 1.0 where a foot pressed on an edge, likewise."""

    @property
    def survived(self) -> int:
        """Control steps taken before the end (fall or ``steps``)."""
        return int(self.position.shape[0] - 1)

    def metrics(self) -> dict[str, Any]:
        """The run's metrics (the module docstring defines them), one ``episodes.csv`` row."""
        pos = self.position
        s = max(self.survived, 1)
        distance = float(pos[-1, 0] - pos[0, 0])
        yaw = np.unwrap(self.rpy[:, 2])
        dyaw = yaw[1:] - yaw[0]
        y = pos[:, 1] - pos[0, 1]
        energy = float(self.energy.sum())
        return {
            "terrain": self.terrain,
            "episode": self.episode,
            "steps": self.steps,
            "steps_survived": self.survived,
            "fell": bool(self.fell),
            "distance": distance,
            "speed": distance / (self.steps * self.dt),
            "speed_until_end": distance / (s * self.dt),
            "yaw_mse": float(np.mean(dyaw**2)) if dyaw.size else 0.0,
            "roll_mse": float(np.mean(self.rpy[1:, 0] ** 2)) if self.survived else 0.0,
            "pitch_mse": float(np.mean(self.rpy[1:, 1] ** 2)) if self.survived else 0.0,
            "peak_roll": float(np.max(np.abs(self.rpy[1:, 0]))) if self.survived else 0.0,
            "peak_pitch": float(np.max(np.abs(self.rpy[1:, 1]))) if self.survived else 0.0,
            "y_dev": float(np.mean(np.abs(y[1:]))) if self.survived else 0.0,
            "y_dev_final": float(abs(y[-1])),
            "y_var": float(np.var(pos[:, 1])),
            "energy": energy,
            "power": energy / (s * self.dt),
            "return": float(self.reward.sum()),
            "body_contact_share": self._share(self.body_contact),
            "edge_contact_share": self._share(self.edge_contact),
            "after_edge_share": self._after_edge_share(),
            "fall_x": distance if self.fell else math.nan,
            "fall_cause": self.fall_cause(),
            "fall_after_edge": self.fall_after_edge(),
        }

    def fall_cause(self) -> str:
        """How the run fell, by the environment's fall rule at its last step: ``"roll"`` or
        ``"pitch"`` (tilted past the limit) or ``"height"`` (the base sank too low); ``""``
        when it did not fall."""
        if not self.fell:
            return ""
        # imported here: the environment module loads PyBullet, which a trace need not
        from htssac.envs.laikago import MAX_TILT

        roll, pitch = np.abs(self.rpy[-1, :2])
        if max(roll, pitch) > MAX_TILT:
            return "roll" if roll >= pitch else "pitch"
        return "height"

    def body_contact_share(self) -> float:
        """Share of the run's steps in which anything but a foot touched the ground (NaN
        when not recorded)."""
        return self._share(self.body_contact)

    def fall_after_edge(self) -> bool:
        """Whether the run fell within :data:`EDGE_FALL_WINDOW_S` of a foot's edge contact
        (False without a fall or without edge contacts recorded)."""
        recent = self._after_edge()
        return bool(self.fell and recent is not None and recent.size and recent[-1])

    def _after_edge(self) -> np.ndarray | None:
        """Per survived step, whether a foot touched an edge in the
        :data:`EDGE_FALL_WINDOW_S` up to it (None when not recorded)."""
        if self.edge_contact is None or not math.isfinite(self.dt):
            return None
        touched = self.edge_contact[1:]
        if np.isnan(touched).any():
            return None
        window = max(1, round(EDGE_FALL_WINDOW_S / self.dt))
        return np.convolve(touched > 0, np.ones(window))[: touched.size] > 0

    def _after_edge_share(self) -> float:
        """Share of the survived steps within :data:`EDGE_FALL_WINDOW_S` after an edge
        contact: the chance that a fall at a random step would count as after an edge,
        against which ``fall_after_edge`` is read, a lower bound where the edges are all in one
        part of the course (NaN when not recorded)."""
        recent = self._after_edge()
        return float(recent.mean()) if recent is not None and recent.size else math.nan

    def _share(self, flags: np.ndarray | None) -> float:
        """Share of the survived steps where a per-step 0/1 channel is 1 (NaN when it was
        not recorded)."""
        if flags is None or self.survived == 0:
            return math.nan
        touched = flags[1:]
        return math.nan if np.isnan(touched).any() else float(touched.mean())

    def speed_curve(self) -> np.ndarray:
        """Forward speed Δx/dt per step, zero after the end (length ``steps``)."""
        v = np.zeros(self.steps)
        dx = np.diff(self.position[:, 0]) / self.dt
        v[: dx.size] = dx
        return v

    def to_npz_bytes(self, stored: bool = False) -> bytes:
        """The trace as a compressed ``.npz`` file's bytes (frames left out); ``stored``:
        only :data:`STORED_TRACE_CHANNELS`, floats as float32 (what a results store keeps)."""
        names = [n for n in (*_TRACE_PER_STEP, *_CONTACT_FLAGS) if getattr(self, n) is not None]
        if stored:
            names = [n for n in names if n in STORED_TRACE_CHANNELS]
        arrays = {name: np.asarray(getattr(self, name)) for name in names}
        if stored:
            arrays = {
                n: a.astype(np.float32) if a.dtype.kind == "f" else a for n, a in arrays.items()
            }
        buf = io.BytesIO()
        np.savez_compressed(
            buf,
            **arrays,
            fell=np.bool_(self.fell),
            dt=np.float64(self.dt),
            steps=np.int64(self.steps),
        )
        return buf.getvalue()

    @classmethod
    def read_npz(cls, path: str | os.PathLike[str], terrain: str, episode: int) -> Trace:
        """The trace :meth:`to_npz_bytes` wrote to ``path``, floats as float64; the channels
        a stored trace leaves out are NaN.  A ValueError names a file that is not a trace
        (missing arrays, unreadable)."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as npz:
                arrays = {name: npz[name] for name in npz.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:  # cut short, damaged
            raise ValueError(f"{path} is not a readable trace ({exc})") from None
        required = [n for n in _TRACE_PER_STEP if n in STORED_TRACE_CHANNELS] + [*_TRACE_SCALARS]
        missing = [name for name in required if name not in arrays]
        if missing:
            raise ValueError(f"{path} is not a trace: it lacks {', '.join(missing)}")
        rows = arrays["position"].shape[0]
        per_step = {}
        for name in _TRACE_PER_STEP:
            if name in arrays:
                value = arrays[name]
                per_step[name] = value.astype(np.float64) if value.dtype.kind == "f" else value
            else:  # left out of a stored trace
                shape = (rows, _CHANNEL_WIDTH[name]) if name in _CHANNEL_WIDTH else (rows,)
                per_step[name] = np.full(shape, np.nan)
        flags = {
            name: arrays[name].astype(np.float64) if name in arrays else None
            for name in _CONTACT_FLAGS
        }
        return cls(
            terrain=terrain,
            episode=int(episode),
            steps=int(arrays["steps"]),
            dt=float(arrays["dt"]),
            fell=bool(arrays["fell"]),
            **per_step,
            **flags,
        )


def env_dt(env: Any) -> float:
    """Control step of an environment: ``control_dt`` or ``dt`` of the unwrapped env, NaN
    when it has neither (speeds are then NaN, not made up)."""
    base = getattr(env, "unwrapped", env)
    for name in ("control_dt", "dt"):
        value = getattr(base, name, None)
        if isinstance(value, (int, float)) and value > 0:
            return float(value)
    return math.nan


def rollout(
    env: Any,
    policy: Callable[[np.ndarray], Any],
    steps: int,
    terrain: str,
    episode: int = 0,
    seed: int | None = None,
    render_every: int = 0,
) -> Trace:
    """Run ``policy`` for up to ``steps`` control steps (stops at a fall or truncation).

    The one evaluation rollout: ``htssac evaluate`` and training's per-epoch evaluation
    both run it.  An environment that truncates first (a shorter episode) gives a run of
    that length: its ``steps``, over which the speed is measured, is what it ran.  Envs
    without ``info["base_position"]`` (not the Laikago) record NaN positions, so their
    speed is NaN while return, steps and falls are still measured.
    """
    obs, info = env.reset(seed=seed)
    recs: dict[str, list[Any]] = {k: [] for k in _INFO_KEYS}
    energy, reward = [0.0], [0.0]
    _record(recs, info)
    frames: list[np.ndarray] | None = [] if render_every > 0 else None
    if frames is not None:
        frames.append(np.asarray(env.render()))
    fell = False
    for n in range(1, int(steps) + 1):
        action = policy(obs)
        obs, r, terminated, truncated, info = env.step(action)
        _record(recs, info)
        energy.append(float(info.get("energy", 0.0)))
        reward.append(float(r))
        if frames is not None and n % render_every == 0:
            frames.append(np.asarray(env.render()))
        if terminated or truncated:
            fell = bool(info.get("fell", terminated))
            if truncated and not terminated:
                steps = n
            break
    arr = {
        k: np.asarray(v, dtype=bool if k == "foot_contacts" else np.float64)
        for k, v in recs.items()
    }
    return Trace(
        terrain=terrain,
        episode=episode,
        steps=int(steps),
        dt=env_dt(env),
        position=arr["base_position"],
        velocity=arr["base_velocity"],
        rpy=arr["rpy"],
        contacts=arr["foot_contacts"],
        joint_angles=arr["joint_angles"],
        joint_velocities=arr["joint_velocities"],
        joint_torques=arr["joint_torques"],
        energy=np.asarray(energy),
        reward=np.asarray(reward),
        fell=fell,
        frames=frames,
        body_contact=arr["body_contact"][:, 0],
        edge_contact=arr["foot_edge_contact"][:, 0],
    )


_INFO_KEYS = {
    "base_position": 3,
    "base_velocity": 3,
    "rpy": 3,
    "foot_contacts": 4,
    "joint_angles": 12,
    "joint_velocities": 12,
    "joint_torques": 12,
    "body_contact": 1,
    "foot_edge_contact": 1,
}
"""The ``info`` entries a rollout records, with their widths."""


def _record(recs: dict[str, list[Any]], info: Mapping[str, Any]) -> None:
    for key, width in _INFO_KEYS.items():
        if key in info:
            recs[key].append(np.asarray(info[key]).reshape(-1)[:width])
        elif key in ("base_position", "body_contact", "foot_edge_contact"):  # unknown, not zero
            recs[key].append(np.full(width, np.nan))
        else:
            recs[key].append(np.zeros(width))
