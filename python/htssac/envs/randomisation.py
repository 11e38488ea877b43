"""Domain randomisation of the Laikago environment: friction, added base mass and pushes.

Training options of :class:`~htssac.envs.options.LaikagoOptions`, all off (None) by
default, when the environment touches none of these properties and draws nothing
(docs/design.md "Laikago environment").  Every draw comes from the environment's own
``np_random``, so a seeded run draws the same values again.

* ``friction_range`` (low, high): at every reset one coefficient μ is drawn uniformly
  from it and becomes the friction coefficient of every **foot–terrain contact**: the
  lateral friction of every terrain body is set to μ and that of the feet (the four toe
  links and the four lower-leg links, whose tip is part of the foot) to 1.  Bullet
  multiplies the lateral frictions of the two bodies in a contact, so a foot contact has
  exactly μ (setting both to μ would give μ²); any other link that touches the terrain
  (trunk, hips, thighs) has μ times its URDF value.  Nominal: terrain 1, Laikago links 1,
  so μ = 1 is the nominal Laikago exactly (the A1's URDF sets none: PyBullet's 0.5).
* ``added_mass_range`` (low, high) kg: at every reset Δm is drawn uniformly and the base
  (trunk) mass set to its URDF value + Δm, keeping the URDF's inertia — a point mass at
  the base's centre of mass, which adds no inertia about it.  The mass is always set from
  the nominal value read when the world was built, so it never accumulates.
* ``push_interval_s`` and ``push_velocity`` v: at every multiple n·interval (n ≥ 1) of
  episode time, rounded to whole control steps, the base's horizontal velocity gets a
  change drawn uniformly from [−v, v] m/s per axis (x, y), added to its current velocity
  (``resetBaseVelocity``) before that control step's physics.  The timer starts with the
  episode, so an interval of an episode or more (1000 steps = 10 s by default) never
  pushes.

What was applied is in ``info`` (:meth:`DynamicsRandomiser.reset_info` and
:meth:`DynamicsRandomiser.push`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .options import BASE_MASS, LaikagoOptions

FOOT_FRICTION = 1.0
"""Lateral friction of the feet while ``friction_range`` acts: the terrain's μ is then
the foot contact's coefficient (Bullet multiplies the two)."""


class DynamicsRandomiser:
    """Draws and applies one environment's friction, added mass and pushes."""

    def __init__(self, options: LaikagoOptions) -> None:
        self.friction_range = options.friction_range
        self.added_mass_range = options.added_mass_range
        self.push_velocity = options.push_velocity
        self.push_steps = options.push_steps  # control steps between pushes, 0: none
        self.robot_name = options.robot
        self._client: Any = None
        self._robot = -1
        self._terrain: list[int] = []
        self._feet: list[int] = []
        self.nominal_mass = float("nan")
        self.nominal_inertia: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._episode: dict[str, Any] = {"friction": None, "added_mass": 0.0}

    @property
    def active(self) -> bool:
        """Whether any option is on (off: the environment needs none of this)."""
        return (
            self.friction_range is not None
            or self.added_mass_range is not None
            or self.push_steps > 0
        )

    def attach(
        self, client: Any, robot: int, terrain_bodies: Sequence[int], feet: Sequence[int]
    ) -> None:
        """Take a freshly built world: its bodies, and the base's nominal mass and inertia
        (read before any change, so later resets set them from the URDF's values)."""
        self._client, self._robot = client, robot
        self._terrain, self._feet = list(terrain_bodies), list(feet)
        if self.added_mass_range is None:
            return
        info = client.getDynamicsInfo(robot, -1)
        self.nominal_mass = float(info[0])
        self.nominal_inertia = tuple(float(v) for v in info[2])
        expected = BASE_MASS[self.robot_name]
        if abs(self.nominal_mass - expected) > 1e-6:  # pragma: no cover - guards the URDF
            raise RuntimeError(
                f"the {self.robot_name} base weighs {self.nominal_mass} kg in PyBullet, not "
                f"the {expected} kg that added_mass_range is checked against (options.BASE_MASS)"
            )

    def draw(self, rng: np.random.Generator) -> None:
        """At a reset (after the world is restored): draw and set this episode's friction
        (first) and added base mass (second), each only where its option is on."""
        c, robot = self._client, self._robot
        friction = None
        if self.friction_range is not None:
            friction = float(rng.uniform(*self.friction_range))
            for body in self._terrain:
                c.changeDynamics(body, -1, lateralFriction=friction)
            for link in self._feet:
                c.changeDynamics(robot, link, lateralFriction=FOOT_FRICTION)
        added = 0.0
        if self.added_mass_range is not None:
            added = float(rng.uniform(*self.added_mass_range))
            # the inertia is given too: PyBullet would otherwise recompute it from the
            # collision shape's bounding box when the mass changes
            c.changeDynamics(
                robot,
                -1,
                mass=self.nominal_mass + added,
                localInertiaDiagonal=self.nominal_inertia,
            )
        self._episode = {"friction": friction, "added_mass": added}

    def reset_info(self) -> dict[str, Any]:
        """This episode's draws for ``info``: ``friction`` (the foot–terrain coefficient
        μ, None when not randomised: the URDF's and terrain's own values) and
        ``added_mass`` (kg on the base, 0 when not randomised)."""
        return dict(self._episode)

    def push(self, rng: np.random.Generator, steps_done: int) -> np.ndarray | None:
        """Before control step ``steps_done + 1``: push the base if a push is due, returning
        the velocity change (vx, vy) in m/s, or None."""
        if not self.push_steps or not steps_done or steps_done % self.push_steps:
            return None
        v = float(self.push_velocity or 0.0)
        dv = rng.uniform(-v, v, 2)
        c, robot = self._client, self._robot
        (vx, vy, vz), angular = c.getBaseVelocity(robot)
        c.resetBaseVelocity(robot, (vx + float(dv[0]), vy + float(dv[1]), vz), angular)
        return dv
