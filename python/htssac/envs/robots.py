"""Robot constants and the PD motor model with actuator latency.

Joint angles are exposed in the *SDK* (motor) convention of docs/design.md; the URDF angle of
a joint is ``(sdk + offset) * direction``.  The PD law runs in URDF coordinates (it is
linear, so this is the same torque up to the sign ``direction``) so that a physics step
needs no conversion at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..channels import LEGS

PHYSICS_DT: float = 0.001
"""Physics time step in seconds (docs/design.md: 1 ms)."""


@dataclass(frozen=True)
class RobotSpec:
    """Everything the environment needs to know about one quadruped model."""

    name: str
    urdf: str
    joint_names: tuple[str, ...]
    """12 actuated joints, leg order FR, FL, RR, RL; abduction, hip, knee within a leg."""
    toe_names: tuple[str, ...]
    """Names of the 4 foot links (``getJointInfo`` child link name), same leg order."""
    standing_pose: tuple[float, float, float]
    """SDK angles (abduction, hip, knee) of the standing pose, the same for every leg."""
    offsets: tuple[float, float, float]
    directions: tuple[float, ...]
    spawn_height: float
    """Base height above the terrain at spawn (m)."""
    torque_limit: tuple[float, float, float]
    """Torque limit (N·m) of the abduction, hip and knee motors."""
    action_scale: tuple[float, float, float]
    """Radians of SDK angle that a normalised action of 1 moves away from standing."""
    min_height: float
    """Fall rule: the base below this height above the terrain ends the episode (m)."""
    footprint: tuple[float, float, float, float]
    """(x_min, x_max, y_min, y_max) of the feet relative to the base, for spawning."""

    def sdk_to_urdf(self, sdk: np.ndarray) -> np.ndarray:
        """URDF joint angles of SDK motor angles (12,)."""
        return (sdk + self.offset_vector) * self.direction_vector

    def urdf_to_sdk(self, urdf: np.ndarray) -> np.ndarray:
        """SDK motor angles of URDF joint angles (12,)."""
        return urdf * self.direction_vector - self.offset_vector

    @property
    def offset_vector(self) -> np.ndarray:
        return np.tile(np.asarray(self.offsets, dtype=np.float64), 4)

    @property
    def direction_vector(self) -> np.ndarray:
        return np.asarray(self.directions, dtype=np.float64)

    @property
    def standing_vector(self) -> np.ndarray:
        """Standing pose, SDK convention, (12,)."""
        return np.tile(np.asarray(self.standing_pose, dtype=np.float64), 4)

    @property
    def torque_limit_vector(self) -> np.ndarray:
        return np.tile(np.asarray(self.torque_limit, dtype=np.float64), 4)

    @property
    def action_scale_vector(self) -> np.ndarray:
        return np.tile(np.asarray(self.action_scale, dtype=np.float64), 4)


LAIKAGO = RobotSpec(
    name="laikago",
    urdf="laikago/laikago_toes_zup.urdf",
    joint_names=tuple(
        name
        for leg in LEGS
        for name in (
            f"{leg}_hip_motor_2_chassis_joint",
            f"{leg}_upper_leg_2_hip_motor_joint",
            f"{leg}_lower_leg_2_upper_leg_joint",
        )
    ),
    toe_names=tuple(f"toe{leg}" for leg in LEGS),
    standing_pose=(0.0, 0.67, -1.25),
    offsets=(0.0, -0.6, 0.66),
    directions=(-1, 1, 1, 1, 1, 1, -1, 1, 1, 1, 1, 1),
    spawn_height=0.48,
    # Laikago's motors peak at roughly 40 N·m; the URDF's 100 N·m effort is not physical.
    torque_limit=(40.0, 40.0, 40.0),
    action_scale=(0.4, 0.8, 0.8),
    min_height=0.25,
    footprint=(-0.33, 0.18, -0.16, 0.16),
)

A1 = RobotSpec(
    name="a1",
    urdf="a1/a1.urdf",
    joint_names=tuple(
        name
        for leg in LEGS
        for name in (f"{leg}_hip_joint", f"{leg}_upper_joint", f"{leg}_lower_joint")
    ),
    toe_names=tuple(f"{leg}_toe" for leg in LEGS),
    standing_pose=(0.0, 0.9, -1.8),
    offsets=(0.0, 0.0, 0.0),
    directions=(1,) * 12,
    spawn_height=0.27,
    torque_limit=(20.0, 33.5, 33.5),
    action_scale=(0.4, 0.8, 0.8),
    min_height=0.14,
    footprint=(-0.22, 0.22, -0.16, 0.16),
)

ROBOTS: dict[str, RobotSpec] = {"laikago": LAIKAGO, "a1": A1}
"""Robot specs by the name that ``robot=`` accepts."""


class MotorModel:
    """PD torque control with an actuator latency of whole physics steps.

    Each physics step the caller pushes the true joint states as PyBullet's
    ``getJointStates`` returns them (12 tuples ``(q, q̇, ...)``, URDF coordinates); the
    torque uses the states pushed ``delay`` physics steps earlier (a 2 ms latency at 1 ms
    steps → 2 steps), as a real motor driver acts on encoder readings that are already
    stale: ``τ = clip(kp·(q* − q_old) − kd·q̇_old, ±limit)``.

    The law is plain Python over 12 floats on purpose: per physics step that is ~3× faster
    than converting to numpy and back, and this loop is the environment's hot path.
    """

    def __init__(self, kp: float, kd: float, torque_limit: np.ndarray, delay: int) -> None:
        self.kp = float(kp)
        self.kd = float(kd)
        self.torque_limit = [float(v) for v in np.asarray(torque_limit).reshape(12)]
        self.delay = int(delay)
        self._size = self.delay + 1
        # Ring of past joint states; after a push, ``_head`` points at the oldest entry,
        # which was pushed ``delay`` pushes ago.
        self._ring: list = [None] * self._size
        self._head = 0
        self.target = [0.0] * 12

    def set_target(self, target: np.ndarray) -> None:
        """New joint position targets q* (12,), URDF coordinates."""
        self.target = np.asarray(target, dtype=np.float64).reshape(12).tolist()

    def fill(self, states: tuple) -> None:
        """Make every delayed reading equal to ``states`` (at spawn)."""
        self._ring = [states] * self._size
        self._head = 0

    def torque(self, states: tuple) -> list[float]:
        """Push the current joint states; the clipped PD torques (12 floats, URDF
        coordinates) on the states ``delay`` physics steps old."""
        ring = self._ring
        head = self._head
        ring[head] = states
        head += 1
        if head == self._size:
            head = 0
        self._head = head
        kp, kd = self.kp, self.kd
        out = []
        for (q, dq, _, _), t, lim in zip(ring[head], self.target, self.torque_limit, strict=True):
            v = kp * (t - q) - kd * dq
            out.append(lim if v > lim else (-lim if v < -lim else v))
        return out

    def get_state(self) -> tuple[list, int, list[float]]:
        """A copy of the internal state, to restore with :meth:`set_state`."""
        return list(self._ring), self._head, list(self.target)

    def set_state(self, state: tuple[list, int, list[float]]) -> None:
        ring, head, target = state
        self._ring = list(ring)
        self._head = head
        self.target = list(target)
