"""Evaluate a trained policy on the four terrains (paper §4.2).

Per terrain and episode a forward run of the deterministic policy for ``steps`` control
steps records the robot's state every step.  The metrics:

* ``speed`` (m/s) = forward distance / the *full* run's duration (``steps × dt``), also when
  the robot fell earlier: a lunge-and-fall policy is not fast (docs/design.md);
* ``fell``, ``steps_survived`` beside it (``fall_rate`` over episodes);
* ``yaw_mse`` (rad²): mean of (yaw − yaw at reset)² over the survived steps, likewise
  ``roll_mse`` and ``pitch_mse`` around 0;
* ``peak_roll``, ``peak_pitch`` (rad): the largest |roll| and |pitch| of the survived
  steps, to read against the fall rule's tilt limit (``MAX_TILT`` of the environment,
  0.8 rad): a gait that rocks near it falls on its next bad step;
* ``y_dev`` (m): mean |y − y₀|, ``y_dev_final``, ``y_var`` (variance of y);
* ``energy`` (J): Σ of the environment's per-step mechanical energy Σ|τ·ω|·dt, ``power``
  (W) over the survived time, ``return`` (Σ reward); per terrain also ``energy_per_m``
  (J/m, the cost of transport: all runs' energy over all runs' forward distance);
* ``fall_x`` and ``fall_cause`` (per run; per terrain ``fall_x_mean`` and ``fall_causes``):
  the forward distance at a fall, and which part of the fall rule ended the run (roll or
  pitch past the tilt limit, or the base too low);
* ``body_contact_share``: the share of the survived steps in which anything but a foot
  (the body, a hip, a knee) touched the ground (NaN for an environment that does not
  report ``info["body_contact"]``).

Written under ``RUN_DIR/eval/``: ``summary.csv``/``summary.md`` (one row per terrain,
mean over episodes), ``episodes.csv`` (one row per episode), ``eval.json``, overview PNGs
(``speed_by_terrain.png``, ``speed_curves.png``) and per terrain a folder with the traces
(``trace_ep0.npz`` …) and plots of episode 0: ``speed.png``, ``trajectory.png``,
``rpy.png``, ``contacts.png`` (Fig. 14 style), ``joints.png``, ``energy.png``; with
``gif=True`` also ``rollout.gif``.
"""

from __future__ import annotations

import json
import math
import os
import time
import zipfile
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .checks import positive_int
from .choices import CHECKPOINT_CHOICES, STORED, TERRAIN_NAMES, TRAINING_TERRAINS
from .fileio import atomic_write_bytes, atomic_write_csv, atomic_write_json, atomic_write_text
from .outputs import atomic_savefig, markdown_table, pyplot, tidy_markdown
from .training.config import LAIKAGO_ID, is_laikago_env
from .training.run_folder import EVAL_DIR, EVAL_FILE, POLICY_FILE, trace_file

TERRAINS = TERRAIN_NAMES
ENV_ID = LAIKAGO_ID
LEG_NAMES = ("FR", "FL", "RR", "RL")

MIN_TRANSPORT_DISTANCE = 0.1
"""m a run below which no energy per metre (cost of transport) is given."""

EVAL_TERRAINS = "all"
"""The terrains evaluated unless told otherwise (:func:`parse_terrains`: all four)."""

EVAL_STEPS = 1000
"""Control steps of an evaluation run unless told otherwise: the paper's 10 s at 100 Hz."""

EVAL_EPISODES = 1
"""Evaluation runs per terrain unless told otherwise."""

EVAL_CHECKPOINT = "latest"
"""The checkpoint evaluated unless told otherwise (:data:`htssac.choices.CHECKPOINT_CHOICES`)."""

WALK_SPEED = 0.4
"""m/s over the full run that a fall-free run must reach to count as walking (docs/design.md)."""


MAX_WALKING_FALL_RATE = 0.2
"""The largest flat fall rate, mean over a method's seeds, at which the method walks
(issue 14: >= :data:`WALK_SPEED` m/s and at most 20 % of the runs fall)."""


def method_walks(mean_speed: float, mean_fall_rate: float) -> bool:
    """Whether a method walks on a terrain by its seeds' mean speed and mean fall rate
    (a mean of fall rates that are exactly 20 % each counts as 20 %, not 20.000...04 %)."""
    fall_rate = round(float(mean_fall_rate), 9)
    return float(mean_speed) >= WALK_SPEED and fall_rate <= MAX_WALKING_FALL_RATE


def walks(speed: float, fell: bool, steps_survived: int, steps: int = EVAL_STEPS) -> bool:
    """The walking criterion of time-to-walk (docs/design.md): a run of ``steps`` control steps
    that survived all of them without a fall at ``speed`` >= :data:`WALK_SPEED` m/s, the
    speed measured as distance over the full run's duration."""
    return (not fell) and int(steps_survived) >= int(steps) and float(speed) >= WALK_SPEED


def parse_terrains(spec: str | Sequence[str] | None, training: bool = False) -> list[str]:
    """``"all"`` / ``None`` → the four terrains; ``"flat,slope"`` → those (validated).

    ``training``: terrains to train on, where ``"curriculum"`` (all four in a mixture)
    is one more."""
    valid = TRAINING_TERRAINS if training else TERRAINS
    if spec is not None and not isinstance(spec, str):
        if not isinstance(spec, Sequence) or not all(isinstance(t, str) for t in spec):
            raise ValueError(f"terrains must be a comma list or a list of names, got {spec!r}")
    if spec is None or spec == "all" or (not isinstance(spec, str) and list(spec) == ["all"]):
        return list(TERRAINS)
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    out = [t.strip() for t in items if t.strip()]
    bad = [t for t in out if t not in valid]
    if bad:
        raise ValueError(f"unknown terrain(s) {bad}; valid: all or {list(valid)}")
    if not out:
        raise ValueError("no terrain given")
    return list(dict.fromkeys(out))


def evaluation_settings(
    terrains: str | Sequence[str] | None = EVAL_TERRAINS,
    steps: Any = EVAL_STEPS,
    episodes: Any = EVAL_EPISODES,
    checkpoint: Any = EVAL_CHECKPOINT,
    *,
    prefix: str = "evaluation ",
    **unknown: Any,
) -> dict[str, Any]:
    """How each finished run of a sweep or campaign is evaluated: the validated keyword
    arguments of :func:`evaluate_run`, defaults filled in, in the form that ``eval.json``
    records them (so that a results store can tell whether a stored run matches).

    Errors name a setting as ``prefix + name`` (a campaign file: ``eval_steps``)."""
    if unknown:
        raise ValueError(
            f"unknown {prefix}setting(s) {sorted(unknown)}; "
            "expected terrains, steps, episodes, checkpoint"
        )
    if checkpoint not in CHECKPOINT_CHOICES:
        raise ValueError(
            f"{prefix}checkpoint must be one of {list(CHECKPOINT_CHOICES)}, got {checkpoint!r}"
        )
    try:
        terrain_list = parse_terrains(terrains)
    except ValueError as exc:
        raise ValueError(f"{prefix}terrains: {exc}") from None
    return {
        "terrains": terrain_list,
        "steps": positive_int(f"{prefix}steps", steps),
        "episodes": positive_int(f"{prefix}episodes", episodes),
        "checkpoint": str(checkpoint),
    }


# --------------------------------------------------------------------------------------
# one rollout
# --------------------------------------------------------------------------------------

_TRACE_PER_STEP = (
    "position", "velocity", "rpy", "contacts", "joint_angles", "joint_velocities",
    "joint_torques", "energy", "reward",
)  # fmt: skip
_TRACE_SCALARS = ("fell", "dt", "steps")
"""What a trace file holds (:meth:`Trace.to_npz_bytes`, :meth:`Trace.read_npz`)."""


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

    @property
    def survived(self) -> int:
        """Control steps taken before the end (fall or ``steps``)."""
        return int(self.position.shape[0] - 1)

    def metrics(self) -> dict[str, Any]:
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
            "body_contact_share": self.body_contact_share(),
            "fall_x": distance if self.fell else math.nan,
            "fall_cause": self.fall_cause(),
        }

    def fall_cause(self) -> str:
        """How the run fell, by the environment's fall rule at its last step: ``"roll"`` or
        ``"pitch"`` (tilted past the limit) or ``"height"`` (the base sank too low); ``""``
        when it did not fall."""
        if not self.fell:
            return ""
        from htssac.envs.laikago import MAX_TILT

        roll, pitch = np.abs(self.rpy[-1, :2])
        if max(roll, pitch) > MAX_TILT:
            return "roll" if roll >= pitch else "pitch"
        return "height"

    def body_contact_share(self) -> float:
        """Share of the run's steps in which anything but a foot touched the ground (NaN
        when not recorded)."""
        if self.body_contact is None or self.survived == 0:
            return math.nan
        touched = self.body_contact[1:]
        return math.nan if np.isnan(touched).any() else float(touched.mean())

    def speed_curve(self) -> np.ndarray:
        """Forward speed Δx/dt per step, zero after the end (length ``steps``)."""
        v = np.zeros(self.steps)
        dx = np.diff(self.position[:, 0]) / self.dt
        v[: dx.size] = dx
        return v

    def to_npz_bytes(self) -> bytes:
        import io

        buf = io.BytesIO()
        np.savez_compressed(
            buf,
            **{name: getattr(self, name) for name in _TRACE_PER_STEP},
            **({} if self.body_contact is None else {"body_contact": self.body_contact}),
            fell=np.bool_(self.fell),
            dt=np.float64(self.dt),
            steps=np.int64(self.steps),
        )
        return buf.getvalue()

    @classmethod
    def read_npz(cls, path: str | os.PathLike[str], terrain: str, episode: int) -> Trace:
        """The trace :meth:`to_npz_bytes` wrote to ``path``; a ValueError names a file
        that is not one (missing arrays, unreadable)."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as npz:
                arrays = {name: npz[name] for name in npz.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:  # cut short, damaged
            raise ValueError(f"{path} is not a readable trace ({exc})") from None
        missing = [name for name in (*_TRACE_PER_STEP, *_TRACE_SCALARS) if name not in arrays]
        if missing:
            raise ValueError(f"{path} is not a trace: it lacks {', '.join(missing)}")
        return cls(
            terrain=terrain,
            episode=int(episode),
            steps=int(arrays["steps"]),
            dt=float(arrays["dt"]),
            fell=bool(arrays["fell"]),
            **{name: arrays[name] for name in _TRACE_PER_STEP},
            body_contact=arrays.get("body_contact"),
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
}


def _record(recs: dict[str, list[Any]], info: Mapping[str, Any]) -> None:
    for key, width in _INFO_KEYS.items():
        if key in info:
            recs[key].append(np.asarray(info[key]).reshape(-1)[:width])
        elif key in ("base_position", "body_contact"):  # unknown, not zero
            recs[key].append(np.full(width, np.nan))
        else:
            recs[key].append(np.zeros(width))


# --------------------------------------------------------------------------------------
# plots
# --------------------------------------------------------------------------------------


def _end_marker(ax: Any, trace: Trace) -> None:
    if trace.fell:
        ax.axvline(
            trace.survived, color="red", ls=":", lw=1, label=f"fell at step {trace.survived}"
        )


def plot_trace(trace: Trace, out: Path) -> list[str]:
    """Episode plots of one trace into ``out``; returns the file names."""
    plt = pyplot()
    steps = np.arange(trace.survived + 1)
    files = []
    m = trace.metrics()

    fig, ax = plt.subplots(figsize=(7, 3.5))
    v = trace.speed_curve()
    ax.plot(np.arange(1, trace.steps + 1), v, lw=0.6, alpha=0.5, label="Δx/dt")
    w = max(1, min(50, trace.steps // 10))
    if v.size >= w:
        ax.plot(
            np.arange(w, trace.steps + 1),
            np.convolve(v, np.ones(w) / w, "valid"),
            lw=1.5,
            label=f"moving mean ({w} steps)",
        )
    ax.axhline(m["speed"], color="black", ls="--", lw=1, label=f"average {m['speed']:.3f} m/s")
    _end_marker(ax, trace)
    ax.set_xlabel("step")
    ax.set_ylabel("forward speed (m/s)")
    ax.set_title(f"{trace.terrain}: speed curve")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    atomic_savefig(fig, out / "speed.png")
    files.append("speed.png")

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    pos = trace.position - trace.position[0]
    axes[0].plot(pos[:, 0], pos[:, 1])
    axes[0].set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    axes[0].set_title("path")
    axes[1].plot(steps, pos[:, 0], label="x")
    axes[1].plot(steps, pos[:, 1], label=f"y (mean |dev| {m['y_dev']:.3f} m, var {m['y_var']:.2e})")
    axes[1].plot(steps, pos[:, 2], label="z")
    _end_marker(axes[1], trace)
    axes[1].set_xlabel("step")
    axes[1].set_ylabel("displacement (m)")
    axes[1].legend(fontsize=7)
    for a in axes:
        a.grid(alpha=0.3)
    atomic_savefig(fig, out / "trajectory.png")
    files.append("trajectory.png")

    fig, ax = plt.subplots(figsize=(7, 3.5))
    deg = np.degrees(np.unwrap(trace.rpy, axis=0))
    for i, name in enumerate(("roll", "pitch", "yaw")):
        ax.plot(steps, deg[:, i], lw=1, label=name)
    _end_marker(ax, trace)
    ax.set_xlabel("step")
    ax.set_ylabel("angle (deg)")
    ax.set_title(f"{trace.terrain}: roll/pitch/yaw (yaw MSE {m['yaw_mse']:.2e} rad²)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    atomic_savefig(fig, out / "rpy.png")
    files.append("rpy.png")

    fig, ax = plt.subplots(figsize=(9, 2.6))
    c = trace.contacts
    for leg in range(4):
        on = np.flatnonzero(c[:, leg])
        off = np.flatnonzero(~c[:, leg])
        ax.scatter(on, np.full(on.size, leg), s=4, color="black", marker="o")
        ax.scatter(off, np.full(off.size, leg), s=4, color="red", marker="o")
    ax.set_yticks(range(4), LEG_NAMES)
    ax.set_xlabel("step")
    ax.set_title("foot contacts (black: stance, red: swing)")
    ax.set_ylim(-0.5, 3.5)
    atomic_savefig(fig, out / "contacts.png")
    files.append("contacts.png")

    fig, axes = plt.subplots(2, 4, figsize=(13, 5), sharex=True)
    for leg in range(4):
        for j, joint in enumerate(("abd", "hip", "knee")):
            axes[0, leg].plot(steps, trace.joint_angles[:, 3 * leg + j], lw=0.8, label=joint)
            axes[1, leg].plot(steps, trace.joint_velocities[:, 3 * leg + j], lw=0.8, label=joint)
        axes[0, leg].set_title(f"{LEG_NAMES[leg]} joint angles (rad)")
        axes[1, leg].set_title(f"{LEG_NAMES[leg]} joint velocities (rad/s)")
        axes[1, leg].set_xlabel("step")
        axes[0, leg].legend(fontsize=6)
    for a in axes.flat:
        a.grid(alpha=0.3)
    atomic_savefig(fig, out / "joints.png")
    files.append("joints.png")

    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(steps, trace.energy / trace.dt, lw=0.7, label="power (W)")
    ax.set_xlabel("step")
    ax.set_ylabel("mechanical power Σ|τ·ω| (W)")
    ax2 = ax.twinx()
    ax2.plot(steps, np.cumsum(trace.energy), color="tab:orange", label="energy (J)")
    ax2.set_ylabel("cumulative energy (J)")
    ax.set_title(f"{trace.terrain}: energy {m['energy']:.1f} J")
    ax.grid(alpha=0.3)
    atomic_savefig(fig, out / "energy.png")
    files.append("energy.png")
    return files


# --------------------------------------------------------------------------------------
# evaluation of a run
# --------------------------------------------------------------------------------------

SUMMARY_COLUMNS = [
    "terrain",
    "episodes",
    "steps",
    "speed_mean",
    "speed_std",
    "distance_mean",
    "fall_rate",
    "steps_survived_mean",
    "speed_until_end_mean",
    "yaw_mse",
    "roll_mse",
    "pitch_mse",
    "peak_roll",
    "peak_pitch",
    "y_dev",
    "y_dev_final",
    "y_var",
    "energy",
    "power",
    "energy_per_m",
    "return_mean",
    "body_contact_share",
    "fall_x_mean",
    "fall_causes",
]
EPISODE_COLUMNS = [
    "terrain",
    "episode",
    "steps",
    "steps_survived",
    "fell",
    "distance",
    "speed",
    "speed_until_end",
    "yaw_mse",
    "roll_mse",
    "pitch_mse",
    "peak_roll",
    "peak_pitch",
    "y_dev",
    "y_dev_final",
    "y_var",
    "energy",
    "power",
    "return",
    "body_contact_share",
    "fall_x",
    "fall_cause",
]


def summarize(terrain: str, rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Mean over episodes of one terrain (``fall_rate`` = fraction of falls)."""

    def mean(key: str) -> float:
        return float(np.mean([float(r[key]) for r in rows]))

    speeds = [float(r["speed"]) for r in rows]
    distance = sum(float(r["distance"]) for r in rows)
    return {
        "terrain": terrain,
        "episodes": len(rows),
        "steps": int(rows[0]["steps"]),
        "speed_mean": float(np.mean(speeds)),
        "speed_std": float(np.std(speeds, ddof=1)) if len(rows) > 1 else 0.0,
        "distance_mean": mean("distance"),
        "fall_rate": float(np.mean([bool(r["fell"]) for r in rows])),
        "steps_survived_mean": mean("steps_survived"),
        "speed_until_end_mean": mean("speed_until_end"),
        "yaw_mse": mean("yaw_mse"),
        "roll_mse": mean("roll_mse"),
        "pitch_mse": mean("pitch_mse"),
        "peak_roll": mean("peak_roll"),
        "peak_pitch": mean("peak_pitch"),
        "y_dev": mean("y_dev"),
        "y_dev_final": mean("y_dev_final"),
        "y_var": mean("y_var"),
        "energy": mean("energy"),
        "power": mean("power"),
        # J per metre forward; undefined for a robot that went nowhere (< 0.1 m a run)
        "energy_per_m": sum(float(r["energy"]) for r in rows) / distance
        if distance >= MIN_TRANSPORT_DISTANCE * len(rows)
        else math.nan,
        "return_mean": mean("return"),
        "body_contact_share": mean("body_contact_share")
        if all("body_contact_share" in r for r in rows)
        else math.nan,
        **_falls(rows),
    }


def _falls(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Where along the course (mean forward distance at the fall) and how (``"pitch 6,
    height 2"``) a terrain's runs fell; NaN and ``""`` without falls."""
    fell = [r for r in rows if bool(r["fell"]) and r.get("fall_cause")]
    causes = Counter(str(r["fall_cause"]) for r in fell)
    return {
        "fall_x_mean": float(np.mean([float(r["fall_x"]) for r in fell])) if fell else math.nan,
        "fall_causes": ", ".join(f"{c} {n}" for c, n in causes.most_common()),
    }


EnvFactory = Callable[[str, bool], Any]


def default_env_factory(
    policy: Any, steps: int, env_overrides: Mapping[str, Any] | None = None
) -> EnvFactory:
    """``(terrain, render) → env``: the policy's environment on ``terrain``, wrapped in
    the policy's history layout, with ``episode_steps = steps``.

    Raises ValueError for a policy of another environment (e.g. ``Pendulum-v1``): it has
    no terrains, speed or falls to measure; pass your own ``env_factory`` for that."""
    env_id = getattr(policy, "env_id", None) or ENV_ID
    if not is_laikago_env(env_id):
        raise ValueError(
            f"the policy was trained on {env_id!r}: this evaluation measures the Laikago "
            f"({ENV_ID}) on its terrains; pass env_factory= to evaluate another environment"
        )

    def make(terrain: str, render: bool) -> Any:
        import gymnasium

        import htssac  # noqa: F401  (registers the environment)
        from htssac.envs import HistoryWrapper

        kwargs = dict(getattr(policy, "env_kwargs", None) or {})
        kwargs.update(env_overrides or {})
        kwargs["terrain"] = terrain
        kwargs["episode_steps"] = int(steps)
        if render:
            kwargs["render_mode"] = "rgb_array"
        else:
            kwargs.pop("render_mode", None)
        env = gymnasium.make(env_id, **kwargs)
        layout = getattr(policy, "layout", None)
        return HistoryWrapper(env, layout) if layout is not None else env

    return make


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
) -> dict[str, Any]:
    """Evaluate ``policy`` on ``terrains`` and write tables and plots into ``out_dir``.

    ``env_factory(terrain, render)`` makes the environment the policy acts in (default:
    :func:`default_env_factory`).  Episode ``i`` is reset with seed ``seed + i``.
    """
    steps = positive_int("evaluation steps", steps)
    episodes = positive_int("evaluation episodes", episodes)
    terrain_list = parse_terrains(terrains)
    factory = env_factory or default_env_factory(policy, steps)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    episode_rows: list[dict[str, Any]] = []
    summary_rows: list[dict[str, Any]] = []
    traces0: dict[str, Trace] = {}
    t_start = time.perf_counter()
    for terrain in terrain_list:
        tdir = out / terrain
        tdir.mkdir(parents=True, exist_ok=True)
        rows = []
        for ep in range(int(episodes)):
            render = gif and ep == 0
            env = factory(terrain, render)
            try:
                trace = rollout(
                    env, policy, int(steps), terrain, ep, seed + ep, gif_every if render else 0
                )
            finally:
                env.close()
            atomic_write_bytes(tdir / trace_file(ep), trace.to_npz_bytes())
            row = trace.metrics()
            rows.append(row)
            if ep == 0:
                traces0[terrain] = trace
                plot_trace(trace, tdir)
                if render and trace.frames:
                    _write_gif(trace, tdir / "rollout.gif", gif_every)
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
    _overview_plots(summary_rows, traces0, out)
    wall = time.perf_counter() - t_start
    speeds = [r["speed_mean"] for r in summary_rows]
    result = {
        **dict(meta or {}),
        "terrains": terrain_list,
        "steps": int(steps),
        "episodes": int(episodes),
        "seed": int(seed),
        "dt": next(iter(traces0.values())).dt if traces0 else None,
        "speed_all_terrains": float(np.mean(speeds)) if speeds else math.nan,
        "summary": summary_rows,
        "episodes_detail": episode_rows,
        "wall_time_s": wall,
    }
    atomic_write_json(out / EVAL_FILE, result)
    atomic_write_text(
        out / "summary.md",
        tidy_markdown(_summary_markdown(result, summary_rows, terrain_list, out)),
    )
    return result


def _write_gif(trace: Trace, path: Path, every: int) -> None:
    from htssac.envs.render import write_rollout

    fps = max(1, int(round(1.0 / (trace.dt * every))))
    tmp = path.with_name(f".{path.stem}.tmp.gif")
    write_rollout(trace.frames or [], tmp, fps=fps)
    os.replace(tmp, path)


def _overview_plots(
    rows: Sequence[Mapping[str, Any]], traces: Mapping[str, Trace], out: Path
) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.5))
    names = [r["terrain"] for r in rows]
    ax.bar(names, [r["speed_mean"] for r in rows], yerr=[r["speed_std"] for r in rows], capsize=3)
    for i, r in enumerate(rows):
        ax.annotate(
            f"falls {r['fall_rate']:.0%}",
            (i, r["speed_mean"]),
            ha="center",
            va="bottom",
            fontsize=7,
            xytext=(0, 3),
            textcoords="offset points",
        )
    ax.set_ylabel("average forward speed (m/s)")
    ax.axhline(0, color="black", lw=0.6)
    ax.set_title("speed per terrain (distance / full run duration)")
    atomic_savefig(fig, out / "speed_by_terrain.png")

    fig, ax = plt.subplots(figsize=(7, 3.5))
    for terrain, trace in traces.items():
        v = trace.speed_curve()
        w = max(1, min(50, trace.steps // 10))
        ax.plot(
            np.arange(w, trace.steps + 1), np.convolve(v, np.ones(w) / w, "valid"), label=terrain
        )
    ax.set_xlabel("step")
    ax.set_ylabel("forward speed, moving mean (m/s)")
    ax.set_title("speed curves (episode 0)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    atomic_savefig(fig, out / "speed_curves.png")


def _summary_markdown(
    result: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], terrains: Sequence[str], out: Path
) -> str:
    title = result.get("run") or "policy"
    md = [f"# Evaluation of {title}\n\n"]
    if result.get("algo"):
        md.append(f"Algorithm {result['algo']}. ")
    md.append(
        f"{result['episodes']} episode(s) of {result['steps']} control steps per terrain "
        f"(dt = {result['dt']} s). Speed = forward distance / (steps × dt), also after a fall. "
        f"Average speed over the terrains: {result['speed_all_terrains']:.3f} m/s.\n\n"
    )
    md.append("![speed per terrain](speed_by_terrain.png)\n\n![speed curves](speed_curves.png)\n\n")
    cols = [
        "terrain",
        "speed_mean",
        "speed_std",
        "fall_rate",
        "steps_survived_mean",
        "yaw_mse",
        "y_dev",
        "y_var",
        "energy",
        "return_mean",
    ]
    md.append(markdown_table(rows, cols))
    for terrain in terrains:
        md.append(f"\n## {terrain}\n\n")
        for png in ("speed", "trajectory", "rpy", "contacts", "joints", "energy"):
            md.append(f"![{terrain} {png}]({terrain}/{png}.png)\n")
        if (out / terrain / "rollout.gif").exists():
            md.append(f"![{terrain} rollout]({terrain}/rollout.gif)\n")
    return "".join(md)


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
) -> dict[str, Any]:
    """Load the run's policy (``htssac.training.load_policy``, from its ``checkpoint``:
    ``"latest"`` or ``"best"``) and evaluate it.

    Results go to ``run_dir/eval`` unless ``out_dir`` is given.
    """
    run = Path(run_dir)
    if not run.is_dir():
        raise FileNotFoundError(f"run folder not found: {run}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    from htssac.training.machine import provenance
    from htssac.training.policy import Policy, load_policy, save_policy

    if policy is None:
        policy = load_policy(run, checkpoint=checkpoint)
    meta = {"run": str(run), "algo": getattr(policy, "algo", None), "provenance": provenance()}
    if getattr(policy, "checkpoint", None) is not None:
        meta.update(checkpoint=policy.checkpoint, checkpoint_step=policy.step)
    layout = getattr(policy, "layout", None)
    if layout is not None:
        meta["layout_width"] = int(layout.width)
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
        meta=meta,
        log=log,
    )
    if isinstance(policy, Policy):  # the actor evaluated, so that this can run again
        save_policy(policy, out / POLICY_FILE)
    return result


RECHECK_DIGITS = 6
"""Significant digits to which a re-run evaluation must equal the stored one (the
tables print 2 to 4)."""


def recheck_run(
    run_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    log: Callable[[str], None] | None = print,
) -> list[str]:
    """Evaluate a run's stored actor (``eval/policy.pt``) again with its stored settings
    (terrains, steps, episodes, seed of ``eval/eval.json``) into ``out_dir`` and compare
    every number of the summary with the stored one to :data:`RECHECK_DIGITS` significant
    digits.  Returns the differences, one line each (empty: reproduced)."""
    run = Path(run_dir)
    stored = _read_eval_json(run / EVAL_DIR / EVAL_FILE)
    if Path(out_dir).resolve() == (run / EVAL_DIR).resolve():
        raise ValueError(f"recheck writes beside the stored evaluation, not over it: {out_dir}")
    result = evaluate_run(
        run,
        terrains=stored["terrains"],
        steps=stored["steps"],
        episodes=stored["episodes"],
        seed=stored.get("seed", 0),
        out_dir=out_dir,
        log=log,
        checkpoint=STORED,
    )
    return summary_differences(stored["summary"], result["summary"])


def summary_differences(
    stored: Sequence[Mapping[str, Any]], new: Sequence[Mapping[str, Any]]
) -> list[str]:
    """The summary numbers (per terrain) that differ to :data:`RECHECK_DIGITS` digits."""

    def same(a: Any, b: Any) -> bool:
        if isinstance(a, str) or isinstance(b, str):  # e.g. fall_causes
            return str(a) == str(b)
        a, b = (math.nan if v is None else float(v) for v in (a, b))  # JSON keeps NaN as null
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return f"{a:.{RECHECK_DIGITS}g}" == f"{b:.{RECHECK_DIGITS}g}"

    old_rows = {r["terrain"]: r for r in stored}
    out = []
    for row in new:
        old = old_rows.get(row["terrain"])
        if old is None:
            out.append(f"{row['terrain']}: not in the stored evaluation")
            continue
        for key, value in row.items():
            if key == "terrain" or key not in old:  # a column added since it was stored
                continue
            if not same(old[key], value):
                out.append(f"{row['terrain']} {key}: stored {old[key]}, now {value}")
    return out


def _read_eval_json(path: Path) -> dict[str, Any]:
    """A stored ``eval.json``, or one readable error naming it."""
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"no stored evaluation to recheck: {path} is missing") from None
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable evaluation ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not an evaluation (not a JSON object)")
    missing = [k for k in ("terrains", "steps", "episodes", "summary") if k not in data]
    if missing:
        raise ValueError(f"{path}: not an evaluation (it lacks {', '.join(missing)})")
    return data
