"""The Laikago environment's options: one frozen dataclass that checks itself.

Every option of :class:`~htssac.envs.laikago.LaikagoEnv` is a field here, validated once in
``__post_init__`` (one readable ValueError naming the option), so the environment, the
curriculum and the configs that build them all share one definition of what is valid.
The module docstring of :mod:`htssac.envs.laikago` says what each option does.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..checks import finite, integer, number
from .robots import PHYSICS_DT, ROBOTS
from .terrain import TERRAIN_NAMES, TERRAINS, Terrain, make_terrain

REWARDS: tuple[str, ...] = ("dx", "dx_energy")

XY_CHANNELS: tuple[str, ...] = ("displacement", "velocity")
"""What observation channels 0 and 1 hold: the paper's base displacement x, y from the
episode's start (``base_x``, ``base_y``), or the base's world-frame velocity over the last
control step (``base_vx``, ``base_vy``, m/s).  The displacement grows without bound as the
robot gets faster, so a policy meets values it never trained on; the velocity stays in the
range of the gait."""

RENDER_MODES: tuple[str, ...] = ("rgb_array",)

NOISE_STD: dict[str, float] = {
    "position": 0.005,
    "linear_velocity": 0.05,
    "orientation": 0.01,
    "angular_velocity": 0.05,
    "joint_angle": 0.01,
    "joint_velocity": 0.1,
}
"""Default standard deviations of the Gaussian sensor noise, per channel group (SI units)."""

DEFAULT_STEPS_PER_CONTROL = 10
"""Physics steps of 1 ms per control step: 100 Hz control."""

RANDOMISATION_OPTIONS: tuple[str, ...] = (
    "friction_range",
    "added_mass_range",
    "push_interval_s",
    "push_velocity",
)
"""The training-only options: domain randomisation and pushes
(:mod:`htssac.envs.randomisation`).  An evaluation leaves them out
(:func:`nominal_options`) unless it asks for them."""

BASE_MASS: dict[str, float] = {"laikago": 13.715, "a1": 4.713}
"""The base (trunk) mass of each robot's URDF, kg: ``added_mass_range`` must keep it
positive.  The environment checks it against PyBullet when it builds the world."""

MAX_FRICTION = 10.0
"""Bullet clamps a contact's friction coefficient at 10: a larger one would not act."""


def _optional(name: str, value: Any, check: Any) -> Any:
    return None if value is None else check(name, value)


@dataclass(frozen=True)
class LaikagoOptions:
    """Every option of the Laikago environment, validated on construction.

    ``terrain_params`` holds the terrain's own parameters (see :mod:`htssac.envs.terrain`);
    :meth:`from_kwargs` also takes them as top-level keywords (``slope_deg=12``).  After
    construction ``physics_steps_per_control`` is always set (from ``control_hz`` when only
    that was given), ``action_scale`` is three numbers (the robot's default if None) and
    ``friction_range`` and ``added_mass_range`` are (low, high) tuples of floats or None.
    """

    terrain: str = "flat"
    robot: str = "laikago"
    control_hz: float | None = None
    physics_steps_per_control: int | None = None
    actuator_latency: float = 0.002
    kp: float = 60.0
    kd: float = 1.0
    sensor_noise: bool | float = True
    noise_std: Mapping[str, float] = field(default_factory=dict)
    reward: str = "dx"
    w_v: float = 1.0
    w_e: float = 0.005
    alive_bonus: float = 0.0
    fall_penalty: float = 0.0
    tilt_penalty: float = 0.0
    vz_penalty: float = 0.0
    max_rewarded_speed: float | None = None
    heading_width: float | None = None
    episode_steps: int = 1000
    action_scale: tuple[float, float, float] | None = None
    action_filter_hz: float | None = None
    xy_channels: str = "displacement"
    terrain_params: Mapping[str, Any] = field(default_factory=dict)
    terrain_seed: int | None = None
    render_mode: str | None = None
    render_width: int = 320
    render_height: int = 240
    solver_iterations: int = 50
    friction_range: tuple[float, float] | None = None
    added_mass_range: tuple[float, float] | None = None
    push_interval_s: float | None = None
    push_velocity: float | None = None
    privileged_obs: bool = False

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        self._check_terrain_and_robot()
        put("physics_steps_per_control", self._steps_per_control())
        put("actuator_latency", number("actuator_latency", self.actuator_latency, 0.0))
        put("kp", number("kp", self.kp, 0.0))
        put("kd", number("kd", self.kd, 0.0))
        if not isinstance(self.sensor_noise, (bool, np.bool_)):
            put("sensor_noise", number("sensor_noise", self.sensor_noise, 0.0))
        put("noise_std", self._checked_noise_std())
        self._check_reward()
        put("episode_steps", integer("episode_steps", self.episode_steps, 1))
        put("action_scale", self._checked_action_scale())
        put(
            "action_filter_hz",
            _optional(
                "action_filter_hz",
                self.action_filter_hz,
                lambda n, v: number(n, v, 0.0, strict=True),
            ),
        )
        if self.xy_channels not in XY_CHANNELS:
            raise ValueError(
                f"unknown xy_channels {self.xy_channels!r}; valid: {list(XY_CHANNELS)}"
            )
        put(
            "terrain_seed",
            _optional("terrain_seed", self.terrain_seed, lambda n, v: integer(n, v, 0)),
        )
        if self.render_mode is not None and self.render_mode not in RENDER_MODES:
            raise ValueError(
                f"unknown render_mode {self.render_mode!r}; valid: {list(RENDER_MODES)}"
            )
        put("render_width", integer("render_width", self.render_width, 16))
        put("render_height", integer("render_height", self.render_height, 16))
        put("solver_iterations", integer("solver_iterations", self.solver_iterations, 1))
        self._check_randomisation()
        if not isinstance(self.privileged_obs, (bool, np.bool_)):
            raise ValueError(f"privileged_obs must be true or false, got {self.privileged_obs!r}")
        put("privileged_obs", bool(self.privileged_obs))

    # ----- the checks, one per group of options ------------------------------------------
    def _check_terrain_and_robot(self) -> None:
        if self.robot not in ROBOTS:
            raise ValueError(f"unknown robot {self.robot!r}; valid robots: {list(ROBOTS)}")
        if self.terrain not in TERRAIN_NAMES:
            raise ValueError(
                f"unknown terrain {self.terrain!r}; valid terrains: {list(TERRAIN_NAMES)}"
            )
        if not isinstance(self.terrain_params, Mapping):
            raise ValueError(f"terrain_params must be a table, got {self.terrain_params!r}")
        valid = TERRAINS[self.terrain].parameter_names()
        unknown = sorted(set(self.terrain_params) - set(valid))
        if unknown:
            raise ValueError(
                f"unknown option(s) {unknown}; valid options: {option_names()}; valid "
                f"parameters of terrain {self.terrain!r}: {list(valid)}"
            )
        self.make_terrain()  # the terrain checks its own parameters' values

    def _steps_per_control(self) -> int:
        steps = None
        if self.physics_steps_per_control is not None:
            steps = integer("physics_steps_per_control", self.physics_steps_per_control, 1)
        if self.control_hz is not None:
            hz = number("control_hz", self.control_hz, 0.0, strict=True)
            n = 1.0 / (hz * PHYSICS_DT)
            if abs(n - round(n)) > 1e-6 or round(n) < 1:
                raise ValueError(
                    f"control_hz must divide the {1 / PHYSICS_DT:.0f} Hz physics rate, "
                    f"got {self.control_hz}"
                )
            if steps is not None and steps != round(n):
                raise ValueError(
                    f"control_hz={self.control_hz} and physics_steps_per_control={steps} disagree"
                )
            steps = int(round(n))
        return DEFAULT_STEPS_PER_CONTROL if steps is None else steps

    def _checked_noise_std(self) -> dict[str, float]:
        if not isinstance(self.noise_std, Mapping):
            raise ValueError(f"noise_std must be a table, got {self.noise_std!r}")
        std = dict(NOISE_STD)
        for key, value in self.noise_std.items():
            if key not in NOISE_STD:
                raise ValueError(f"unknown noise_std key {key!r}; valid keys: {list(NOISE_STD)}")
            std[key] = number(f"noise_std[{key!r}]", value, 0.0)
        return std

    def _check_reward(self) -> None:
        if self.reward not in REWARDS:
            raise ValueError(f"unknown reward {self.reward!r}; valid rewards: {list(REWARDS)}")
        object.__setattr__(self, "w_v", number("w_v", self.w_v))
        for name in ("w_e", "alive_bonus", "fall_penalty", "tilt_penalty", "vz_penalty"):
            minimum = None if name == "alive_bonus" else 0.0
            object.__setattr__(self, name, number(name, getattr(self, name), minimum))
        for name in ("max_rewarded_speed", "heading_width"):  # off (None) or > 0
            value = _optional(
                name, getattr(self, name), lambda n, v: number(n, v, 0.0, strict=True)
            )
            object.__setattr__(self, name, value)

    def _checked_action_scale(self) -> tuple[float, float, float]:
        scale = self.action_scale
        if scale is None:
            scale = ROBOTS[self.robot].action_scale
        if isinstance(scale, (str, bytes)) or not hasattr(scale, "__len__") or len(scale) != 3:
            raise ValueError(f"action_scale must be 3 numbers (abd, hip, knee), got {scale!r}")
        a, b, c = (number("action_scale", v, 0.0, strict=True) for v in scale)
        return (a, b, c)

    def _check_randomisation(self) -> None:
        friction = _optional("friction_range", self.friction_range, _checked_range)
        if friction is not None and not 0.0 <= friction[0] <= friction[1] <= MAX_FRICTION:
            raise ValueError(
                f"friction_range must lie in [0, {MAX_FRICTION:g}] (Bullet clamps a contact's "
                f"friction there), got {self.friction_range!r}"
            )
        object.__setattr__(self, "friction_range", friction)
        mass = _optional("added_mass_range", self.added_mass_range, _checked_range)
        if mass is not None and BASE_MASS[self.robot] + mass[0] <= 0.0:
            raise ValueError(
                f"added_mass_range {self.added_mass_range!r} would leave the {self.robot} base "
                f"({BASE_MASS[self.robot]} kg) without a positive mass"
            )
        object.__setattr__(self, "added_mass_range", mass)
        if (self.push_interval_s is None) != (self.push_velocity is None):
            raise ValueError(
                "push_interval_s and push_velocity go together: give both or neither, got "
                f"push_interval_s={self.push_interval_s!r}, push_velocity={self.push_velocity!r}"
            )
        if self.push_interval_s is not None:
            interval = number("push_interval_s", self.push_interval_s, 0.0, strict=True)
            if interval < self.control_dt * (1.0 - 1e-9):
                raise ValueError(
                    f"push_interval_s must be at least one control step ({self.control_dt:g} s), "
                    f"got {self.push_interval_s!r}"
                )
            object.__setattr__(self, "push_interval_s", interval)
            velocity = number("push_velocity", self.push_velocity, 0.0, strict=True)
            object.__setattr__(self, "push_velocity", velocity)

    # ----- derived values ----------------------------------------------------------------
    def make_terrain(self) -> Terrain:
        """The terrain these options describe (a description: nothing is simulated yet)."""
        return make_terrain(self.terrain, dict(self.terrain_params))

    @property
    def control_dt(self) -> float:
        """Seconds per control step."""
        assert self.physics_steps_per_control is not None  # set by __post_init__
        return self.physics_steps_per_control * PHYSICS_DT

    @property
    def noise_scale(self) -> float:
        """The factor on every noise standard deviation (0: no noise)."""
        if isinstance(self.sensor_noise, (bool, np.bool_)):
            return 1.0 if self.sensor_noise else 0.0
        return float(self.sensor_noise)

    @property
    def push_steps(self) -> int:
        """Control steps between pushes, ``push_interval_s`` rounded to whole control
        steps (0: no pushes)."""
        if self.push_interval_s is None:
            return 0
        return max(1, int(round(self.push_interval_s / self.control_dt)))

    @property
    def latency_steps(self) -> int:
        """The actuator latency in whole physics steps."""
        return int(round(self.actuator_latency / PHYSICS_DT))

    @property
    def filter_keep(self) -> float:
        """The action filter's share of the old state per control step (0: no filter).

        The exact discretisation of the first-order low-pass y' = 2πf (a − y) over one
        control step with the action held: y ← y + (1 − e^{−2πf·dt}) (a − y)."""
        if self.action_filter_hz is None:
            return 0.0
        return math.exp(-2.0 * math.pi * self.action_filter_hz * self.control_dt)

    @classmethod
    def from_kwargs(
        cls,
        terrain: str = "flat",
        robot: str = "laikago",
        terrain_params: Mapping[str, Any] | None = None,
        **kwargs: Any,
    ) -> LaikagoOptions:
        """Options from the environment's keywords: a keyword that is no option is a
        parameter of the terrain (``slope_deg=12``), or a ValueError naming the valid ones."""
        names = set(option_names())
        params = dict(terrain_params or {})
        extra = {k: v for k, v in kwargs.items() if k not in names}
        overlap = sorted(set(params) & set(extra))
        if overlap:
            raise ValueError(f"terrain parameters given twice: {overlap}")
        params.update(extra)
        options = {k: v for k, v in kwargs.items() if k in names}
        return cls(terrain=terrain, robot=robot, terrain_params=params, **options)


def _checked_range(name: str, value: Any) -> tuple[float, float]:
    """A (low, high) pair of finite numbers with low <= high (a TOML list is fine)."""
    pair = not isinstance(value, (str, bytes, Mapping)) and hasattr(value, "__len__")
    if not pair or len(value) != 2:
        raise ValueError(f"{name} must be a (low, high) pair of numbers, got {value!r}")
    low, high = (finite(name, v) for v in value)
    if low > high:
        raise ValueError(f"{name} must have low <= high, got {value!r}")
    return (low, high)


def nominal_options(options: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of environment keywords without the training-only
    :data:`RANDOMISATION_OPTIONS`: nominal friction and mass, no pushes."""
    return {k: v for k, v in options.items() if k not in RANDOMISATION_OPTIONS}


def option_names() -> list[str]:
    """Every option's name, in the order of :class:`LaikagoOptions`."""
    return [f.name for f in dataclasses.fields(LaikagoOptions)]
