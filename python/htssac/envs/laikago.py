"""``htssac/Laikago-v0``: a gymnasium Laikago (or A1) in PyBullet on four terrains.

Conventions (docs/design.md "Laikago environment"):

* Observation: Box(37,) float32 in :data:`htssac.channels.CHANNEL_NAMES` order — base
  position relative to the episode's start (x, y, z), IMU roll/pitch/yaw and their body
  frame rates, 12 joint angles and 12 joint velocities (SDK motor convention), 4 foot
  contacts (0/1).  Gaussian sensor noise is added unless ``sensor_noise=False``; contacts
  are never noisy.  With ``xy_channels="velocity"`` channels 0 and 1 are ``base_vx`` and
  ``base_vy`` instead: the base's world-frame velocity over the last control step (m/s).
* Action: Box(-1, 1, (12,)) normalised joint position targets, SDK target =
  standing pose + action · action_scale.  **Action rule:** non-finite entries (NaN, ±inf)
  become 0 (the standing pose), then every entry is clipped to [-1, 1]; each control step
  whose action needed either fix adds 1 to ``info["invalid_action_count"]`` (per episode).
  A wrong shape raises ValueError.  With ``action_filter_hz`` set, the sanitised action
  first passes a first-order low-pass filter (state reset to 0 with the episode).
* Motor model: PD torque ``kp·(q* − q) − kd·q̇`` computed every 1 ms physics step from the
  joint state ``actuator_latency`` old, clipped to the motor torque limits, applied with
  TORQUE_CONTROL (the default velocity motors are disabled).
* Reward ``"dx"`` (default): ``w_v·Δx`` of the base per control step, so with ``w_v = 1``
  the rewards of an episode sum to ``info["x_progress"]``.  ``"dx_energy"``:
  ``w_v·Δx − w_e·E`` with ``E = Σ|τ·ω|·dt`` over the control step.  Optional
  ``alive_bonus`` per step and ``fall_penalty`` on a fall (both 0 by default),
  ``tilt_penalty`` (0 by default): ``tilt_penalty·(roll² + pitch²)`` of the base after the
  step is subtracted every step, a dense signal against the tilt that the fall rule ends
  a run at,
  ``vz_penalty`` (0 by default): ``vz_penalty·v_z²`` of the base's vertical velocity
  after the step is subtracted every step, a dense signal against bounding and sinking,
  and
  ``max_rewarded_speed`` (m/s, off by default): the rewarded Δx of a step is at most
  ``max_rewarded_speed·control_dt``, so running faster than it earns nothing more
  (backward motion is never capped).
  ``heading_width`` (rad, off by default): a forward Δx of a step is rewarded
  ``exp(−(ψ/heading_width)²)`` of itself, ψ the base's yaw after the step, so that
  progress counts fully only along the course (+x) and not at all across it: a
  bounded heading term that never makes a step's reward negative (so falling never pays).
* **Fall rule (termination):** the base is lower than the robot's ``min_height`` above the
  terrain under it (Laikago 0.25 m, A1 0.14 m; standing is ≈ 0.47 m / 0.26 m), or
  ``|roll| > 0.8`` rad, or ``|pitch| > 0.8`` rad (≈ 46°).  Truncation after
  ``episode_steps`` control steps (default 1000 = 10 s).
* ``info`` of every reset and step (true, noise-free values): ``base_position`` (3,),
  ``base_velocity`` (3,, world frame), ``rpy`` (3,), ``foot_contacts`` (4, bool: the foot, the toe
  sphere or the lower leg's tip within ``FOOT_REACH`` of the toe's centre, touches a
  terrain body with a positive normal force; the observation's contact channels are the
  same), ``body_contact`` (bool: anything but a foot touches the terrain),
  ``foot_edge_contact`` (bool: a foot presses on a face steeper than 45°, a step's riser
  or edge: its contact normal's vertical part is below ``EDGE_NORMAL_Z``), ``joint_angles``,
  ``joint_velocities``, ``joint_torques`` (12, SDK convention; torques of the last
  physics step), ``energy`` (Σ over joints and physics steps of |τ·q̇|·dt in this control
  step, J), ``fell`` (the fall rule above), ``x_progress`` (base x − start x),
  ``invalid_action_count`` (this episode), ``terrain_height`` (under the base),
  ``friction`` (this episode's foot–terrain friction coefficient, None unless
  ``friction_range`` randomises it), ``added_mass`` (kg added to the base this episode, 0
  unless ``added_mass_range``), ``pushed`` (whether this step began with a push) and
  ``push_dv`` ((2,) m/s: that push's velocity change, zeros otherwise).
* **Privileged vector** (``privileged_obs=True``, off by default): ``info["privileged"]``,
  float32 in :data:`PRIVILEGED_NAMES` order, for a critic that sees more than the blind
  actor: the terrain height minus the base's height at the base's y and x offsets
  :data:`PRIVILEGED_HEIGHT_OFFSETS` along the course (the terrains' analytic
  :meth:`~htssac.envs.terrain.Terrain.height`, no ray casts), the curriculum level in
  [0, 1] (0 here: :mod:`htssac.envs.curriculum` sets it) and a one-hot of the terrain.
* **Domain randomisation and pushes** (training options, all off by default:
  :mod:`htssac.envs.randomisation`): ``friction_range`` draws the foot–terrain friction
  and ``added_mass_range`` the base's added mass at every reset; ``push_interval_s`` with
  ``push_velocity`` adds a random horizontal velocity to the base at that interval.
* Reproducibility: ``reset(seed=s)`` seeds the noise and, for the rough terrain, the
  heightfield; the same seed and actions give identical trajectories.  The world is built
  once — the robot spawned ``spawn_height`` above the highest terrain point under its
  feet, then holding the standing pose for 0.3 s so that it rests on all four — and saved
  with ``saveState``; later resets ``restoreState`` it (no URDF reload).
  The rough heightfield is regenerated only on a reset with a seed (or fixed forever by
  ``terrain_seed``).
"""

from __future__ import annotations

import math
import sys
from typing import Any

import gymnasium as gym
import numpy as np
import pybullet
import pybullet_data
from gymnasium import spaces
from pybullet_utils import bullet_client

from ..channels import CHANNEL_NAMES
from ..checks import number
from ..choices import TERRAIN_NAMES
from .options import LaikagoOptions
from .quiet import c_output_silenced
from .randomisation import DynamicsRandomiser
from .robots import PHYSICS_DT, ROBOTS, MotorModel, RobotSpec
from .terrain import Terrain

_NOISE_GROUPS = (
    ("position", slice(0, 3)),  # channels 0 and 1 use "linear_velocity" with xy velocity
    ("orientation", slice(3, 6)),
    ("angular_velocity", slice(6, 9)),
    ("joint_angle", slice(9, 21)),
    ("joint_velocity", slice(21, 33)),
)

MAX_TILT = 0.8
"""Fall rule: |roll| or |pitch| above this (rad) ends the episode."""

FOOT_REACH = 0.05
"""How far (m) from the toe sphere's centre a contact of the lower leg still counts as the
foot's: the leg's tip, 2.7 cm from the toe's centre, is part of the foot."""

EDGE_NORMAL_Z = math.cos(math.radians(45.0))
"""A foot contact whose normal's vertical component is below this (the face is steeper than
45°) is on an edge: a step's riser or its nose, where a foot catches rather than stands.
The slope's 10-15° and the treads are far above it."""

SETTLE_STEPS = 300
"""Physics steps the robot holds the standing pose after spawning, before the saved state."""

PRIVILEGED_HEIGHT_OFFSETS: tuple[float, ...] = tuple(round(0.1 * i, 1) for i in range(-2, 11))
"""x offsets (m, along the course) from the base of the privileged vector's terrain
heights: 0.2 m behind it to 1 m ahead, every 0.1 m."""

PRIVILEGED_NAMES: tuple[str, ...] = (
    *(f"height_{dx:+.1f}" for dx in PRIVILEGED_HEIGHT_OFFSETS),
    "level",
    *(f"terrain_{t}" for t in TERRAIN_NAMES),
)
"""The layout of ``info["privileged"]`` (``privileged_obs``), 18 entries: ``height_<dx>``
is the terrain height at (base x + dx, base y) minus the base's height (m; about −0.47
standing on flat ground); ``level`` the curriculum level over the top level (0 outside a
curriculum); ``terrain_<name>`` a one-hot of the terrain."""

PRIVILEGED_LEVEL = PRIVILEGED_NAMES.index("level")
"""The index of ``level`` in :data:`PRIVILEGED_NAMES`."""


class LaikagoEnv(gym.Env):
    """Quadruped locomotion along +x on a chosen terrain (see the module docstring).

    Keyword options (every one validated, ValueError on a bad value):
    ``terrain`` (flat|slope|stairs|rough), ``robot`` (laikago|a1), ``control_hz`` or
    ``physics_steps_per_control`` (default 10 → 100 Hz), ``actuator_latency`` (s, 0.002),
    ``kp`` (60), ``kd`` (1), ``sensor_noise`` (True/False or a scale factor),
    ``noise_std`` (overrides of :data:`~htssac.envs.options.NOISE_STD`), ``reward`` (dx|dx_energy), ``w_v`` (1),
    ``w_e`` (0.005), ``alive_bonus`` (0), ``fall_penalty`` (0), ``tilt_penalty`` (0, per
    rad²), ``vz_penalty`` (0, per (m/s)²), ``max_rewarded_speed``
    (None: off; else m/s), ``heading_width`` (None: off; else rad), ``episode_steps`` (1000),
    ``action_scale`` (radians of SDK angle per unit action for abduction/hip/knee, the
    robot's default: Laikago 0.4/0.8/0.8), ``action_filter_hz`` (None: off; else the
    cut-off of a first-order low-pass filter on the normalised action, reset to the
    standing pose with the episode), ``xy_channels`` (displacement|velocity, see
    the options' ``XY_CHANNELS``),
    ``terrain_params`` (a mapping, see :mod:`htssac.envs.terrain`; its entries may also be
    given as top-level keywords, e.g. ``slope_deg=12``), ``terrain_seed`` (fixes the rough
    heightfield), ``render_mode`` ("rgb_array"), ``render_width``/``render_height``,
    ``solver_iterations`` (50, PyBullet's default; the contact solver is most of the
    physics cost of a standing or walking robot — 20 runs a trot ~35% faster with
    near-identical motion), and the training-only randomisation (None: off):
    ``friction_range`` (low, high: the foot–terrain friction drawn at every reset),
    ``added_mass_range`` (low, high kg added to the base at every reset),
    ``push_interval_s`` with ``push_velocity`` (s, m/s: a random horizontal push of the
    base at that interval), see :mod:`htssac.envs.randomisation`; ``privileged_obs``
    (False: ``info["privileged"]``, the terrain ahead for a privileged critic).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(self, terrain: str = "flat", robot: str = "laikago", **options: Any) -> None:
        super().__init__()
        # Every option is checked once, where it is defined (htssac.envs.options).
        o = LaikagoOptions.from_kwargs(terrain, robot, **options)
        self.options = o
        self.terrain: Terrain = o.make_terrain()
        self.robot_spec: RobotSpec = ROBOTS[o.robot]
        self.physics_steps_per_control: int = o.physics_steps_per_control or 0
        self.control_dt = o.control_dt
        # Video wrappers read render_fps: one frame per control step.
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.control_dt))}
        self.render_mode = o.render_mode  # gymnasium reads it from the environment

        self._noise_vec = np.zeros(len(CHANNEL_NAMES))
        for key, sl in _NOISE_GROUPS:
            self._noise_vec[sl] = o.noise_std[key] * o.noise_scale
        if o.xy_channels == "velocity":
            self._noise_vec[0:2] = o.noise_std["linear_velocity"] * o.noise_scale
        self.action_scale = np.tile(np.asarray(o.action_scale), 4)
        self._filter_keep = o.filter_keep
        self._filtered_action = np.zeros(12)

        # ----- spaces -------------------------------------------------------------------
        self.channel_names: tuple[str, ...] = (
            ("base_vx", "base_vy") + CHANNEL_NAMES[2:]
            if o.xy_channels == "velocity"
            else CHANNEL_NAMES
        )
        self.observation_space = spaces.Box(-np.inf, np.inf, (len(CHANNEL_NAMES),), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (12,), np.float32)

        # ----- constant vectors -----------------------------------------------------------
        rs = self.robot_spec
        self._dir = rs.direction_vector
        self._off = rs.offset_vector
        self._stand_sdk = rs.standing_vector
        self._stand_urdf = rs.sdk_to_urdf(self._stand_sdk)
        self._motor = MotorModel(o.kp, o.kd, rs.torque_limit_vector, o.latency_steps)
        self._randomiser = DynamicsRandomiser(o)
        # the privileged vector's constant tail: level 0 and this terrain's one-hot
        self._privileged_tail = np.zeros(len(PRIVILEGED_NAMES) - PRIVILEGED_LEVEL, np.float32)
        self._privileged_tail[1 + TERRAIN_NAMES.index(o.terrain)] = 1.0

        # ----- simulation (built lazily on the first reset) -------------------------------
        self._client: bullet_client.BulletClient | None = None
        self._robot = -1
        self._saved_state = -1
        self._saved_motor: Any = None
        self._built_terrain_seed: int | None = None
        self._episode_terrain_seed: int | None = None
        self._reset_done = False

    # ===================================================================================
    # world
    # ===================================================================================
    def _connect(self) -> None:
        with c_output_silenced(sys.stdout):  # PyBullet prints argv[0]= on connecting
            self._client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        c = self._client
        # Bound functions once: BulletClient builds a new partial on every attribute access.
        self._get_joint_states = c.getJointStates
        self._set_motors = c.setJointMotorControlArray
        self._step_sim = c.stepSimulation
        self._get_base = c.getBasePositionAndOrientation
        self._get_base_vel = c.getBaseVelocity
        self._get_contacts = c.getContactPoints
        self._get_link_state = c.getLinkState
        self._euler = c.getEulerFromQuaternion
        self._matrix = c.getMatrixFromQuaternion

    def _build_world(self, terrain_seed: int | None) -> None:
        """(Re)create terrain and robot from scratch, let the robot settle, save the state.

        Rebuilding from ``resetSimulation`` (rather than swapping the terrain body) keeps
        the body order identical for a given seed, which Bullet's determinism needs.
        """
        if self._client is None:
            self._connect()
        c = self._client
        c.resetSimulation()
        c.setPhysicsEngineParameter(
            fixedTimeStep=PHYSICS_DT,
            numSolverIterations=self.options.solver_iterations,
            deterministicOverlappingPairs=1,
        )
        c.setGravity(0.0, 0.0, -9.8)
        rng = np.random.default_rng(terrain_seed) if self.terrain.needs_seed else None
        self._terrain_bodies = self.terrain.build(c, rng)

        rs = self.robot_spec
        c.setAdditionalSearchPath(pybullet_data.getDataPath())
        x0, x1, y0, y1 = rs.footprint
        ground = self.terrain.max_height(x0, x1, y0, y1)
        self._robot = c.loadURDF(rs.urdf, (0.0, 0.0, ground + rs.spawn_height))
        name_to_joint = {}
        link_of = {}
        for j in range(c.getNumJoints(self._robot)):
            info = c.getJointInfo(self._robot, j)
            name_to_joint[info[1].decode()] = j
            link_of[info[12].decode()] = j
        try:
            self._joints = [name_to_joint[n] for n in rs.joint_names]
            self._toes = [link_of[n] for n in rs.toe_names]
        except KeyError as exc:  # pragma: no cover - guards a changed URDF
            raise RuntimeError(f"{rs.urdf} lacks joint/link {exc}") from None
        self._toe_index = {link: i for i, link in enumerate(self._toes)}
        # the lower leg carries the toe: its tip touches the ground beside the toe sphere
        self._shin_index = {self._joints[3 * i + 2]: i for i in range(4)}
        self._disable_velocity_motors()
        feet = self._toes + list(self._shin_index)  # the toe and the lower leg's tip
        self._randomiser.attach(c, self._robot, self._terrain_bodies, feet)
        self._settle()
        self._saved_motor = self._motor.get_state()
        self._saved_state = c.saveState()
        self._built_terrain_seed = terrain_seed

    def _settle(self) -> None:
        """Put the joints in the standing pose and hold it until the robot rests on the
        terrain (:data:`SETTLE_STEPS`)."""
        for i, j in enumerate(self._joints):
            self._client.resetJointState(self._robot, j, float(self._stand_urdf[i]), 0.0)
        self._motor.set_target(self._stand_urdf)
        self._motor.fill(self._get_joint_states(self._robot, self._joints))
        for _ in range(SETTLE_STEPS):
            self._physics_step()

    def _place_at(self, x: float) -> None:
        """Move the robot to ``x`` along the course, standing, as it spawns at 0."""
        rs, c = self.robot_spec, self._client
        x0, x1, y0, y1 = rs.footprint
        ground = self.terrain.max_height(x + x0, x + x1, y0, y1)
        c.resetBasePositionAndOrientation(
            self._robot, (x, 0.0, ground + rs.spawn_height), (0.0, 0.0, 0.0, 1.0)
        )
        c.resetBaseVelocity(self._robot, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self._settle()

    def _disable_velocity_motors(self) -> None:
        # PyBullet's default velocity motors would fight the torques otherwise.
        self._set_motors(self._robot, self._joints, pybullet.VELOCITY_CONTROL, forces=[0.0] * 12)

    def _physics_step(self) -> list[float]:
        """One 1 ms step: PD torque on the delayed state, apply, step. Returns τ."""
        tau = self._motor.torque(self._get_joint_states(self._robot, self._joints))
        self._set_motors(self._robot, self._joints, pybullet.TORQUE_CONTROL, forces=tau)
        self._step_sim()
        return tau

    # ===================================================================================
    # gymnasium API
    # ===================================================================================
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``seed`` fixes noise (and the rough heightfield).

        ``options={"start_x": m}`` starts the robot that far along the course (placed
        standing above the terrain there, then settled as at spawn; progress and rewards
        count from there), ``options={"start_yaw": rad}`` turns it in place to that
        heading first."""
        super().reset(seed=seed)
        if self.terrain.needs_seed:
            if self.options.terrain_seed is not None:
                tseed: int | None = self.options.terrain_seed
            elif seed is not None or self._episode_terrain_seed is None:
                tseed = int(self.np_random.integers(2**31 - 1))
            else:
                tseed = self._episode_terrain_seed
        else:
            tseed = None
        self._episode_terrain_seed = tseed
        if self._client is None or self._saved_state < 0 or tseed != self._built_terrain_seed:
            self._build_world(tseed)
        else:
            self._client.restoreState(self._saved_state)
            self._motor.set_state(self._saved_motor)
            self._disable_velocity_motors()
        # restoreState keeps dynamics properties: the draw sets them anew every episode
        self._randomiser.draw(self.np_random)
        start_x = (options or {}).get("start_x")
        if start_x:  # a random start along the course, for training
            self._place_at(number("start_x", start_x, 0.0))
        yaw = (options or {}).get("start_yaw")
        if yaw:  # turn the settled robot in place: a random heading for training
            yaw = number("start_yaw", yaw)
            c = self._client
            pos, orn = self._get_base(self._robot)
            turn = c.getQuaternionFromEuler((0.0, 0.0, yaw))
            _, orn = c.multiplyTransforms((0, 0, 0), turn, (0, 0, 0), orn)
            c.resetBasePositionAndOrientation(self._robot, pos, orn)
        self._last_tau = np.zeros(12)
        self._energy = 0.0
        self._steps = 0
        self._invalid = 0
        self._fell = False
        pos, _ = self._get_base(self._robot)
        self._start = np.array(pos)
        self._x_prev = float(pos[0])
        self._xy_prev = (float(pos[0]), float(pos[1]))
        self._filtered_action = np.zeros(12)
        self._reset_done = True
        obs, info = self._observe()
        info.update(self._randomiser.reset_info(), pushed=False, push_dv=np.zeros(2))
        return obs, info

    def _sanitize(self, action: Any) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (12,):
            a = a.reshape(-1) if a.size == 12 else None
            if a is None:
                raise ValueError(f"action must have 12 entries, got shape {np.shape(action)}")
        # One comparison catches both: NaN compares False, ±inf and |a| > 1 fail it.
        if not (np.abs(a) <= 1.0).all():
            self._invalid += 1
            a = np.where(np.isfinite(a), a, 0.0)
            a = np.clip(a, -1.0, 1.0)
        return a

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One control step (``physics_steps_per_control`` physics steps)."""
        if not self._reset_done:
            raise RuntimeError("call reset() before step()")
        a = self._sanitize(action)
        if self.options.action_filter_hz is not None:
            self._filtered_action = a + self._filter_keep * (self._filtered_action - a)
            a = self._filtered_action
        target_sdk = self._stand_sdk + a * self.action_scale
        self._motor.set_target((target_sdk + self._off) * self._dir)
        push = None
        if self._randomiser.push_steps:
            push = self._randomiser.push(self.np_random, self._steps)

        # Inline physics loop: this is the hot path (see bench/bench_env.py).  One
        # getJointStates and one setJointMotorControlArray per physics step; the energy
        # Σ|τ·q̇|·dt is computed once per control step from the stored torques and states.
        torque = self._motor.torque
        read, set_motors, step_sim = self._get_joint_states, self._set_motors, self._step_sim
        robot, joints, torque_mode = self._robot, self._joints, pybullet.TORQUE_CONTROL
        taus, states = [], []
        st = self._states  # read by _observe after the last physics step
        for k in range(self.physics_steps_per_control):
            if k:
                st = read(robot, joints)
            tau = torque(st)
            set_motors(robot, joints, torque_mode, forces=tau)
            step_sim()
            taus.append(tau)
            states.append(st)
        dq = np.array([[s[1] for s in st] for st in states])
        self._last_tau = np.array(tau)
        self._energy = float(np.abs(np.array(taus) * dq).sum()) * PHYSICS_DT
        self._steps += 1

        obs, info = self._observe()
        info.update(
            self._randomiser.reset_info(),
            pushed=push is not None,
            push_dv=np.zeros(2) if push is None else push,
        )
        x = info["base_position"][0]
        dx = x - self._x_prev
        self._x_prev = x
        rewarded_dx = dx
        if self.options.max_rewarded_speed is not None:
            rewarded_dx = min(dx, self.options.max_rewarded_speed * self.control_dt)
        if self.options.heading_width is not None and rewarded_dx > 0.0:
            rewarded_dx *= math.exp(-((info["rpy"][2] / self.options.heading_width) ** 2))
        reward = self.options.w_v * rewarded_dx + self.options.alive_bonus
        if self.options.reward == "dx_energy":
            reward -= self.options.w_e * self._energy
        if self.options.tilt_penalty:
            roll, pitch = info["rpy"][0], info["rpy"][1]
            reward -= self.options.tilt_penalty * (roll * roll + pitch * pitch)
        if self.options.vz_penalty:
            vz = info["base_velocity"][2]
            reward -= self.options.vz_penalty * vz * vz
        terminated = bool(info["fell"])
        if terminated:
            reward -= self.options.fall_penalty
        truncated = self._steps >= self.options.episode_steps and not terminated
        return obs, float(reward), terminated, truncated, info

    def _observe(self) -> tuple[np.ndarray, dict[str, Any]]:
        robot = self._robot
        pos, orn = self._get_base(robot)
        lin, (ax, ay, az) = self._get_base_vel(robot)
        rpy = self._euler(orn)
        m = self._matrix(orn)  # row-major rotation body → world
        # World angular velocity into the body frame (Rᵀω), as an IMU gyro measures it.
        gyro = (
            m[0] * ax + m[3] * ay + m[6] * az,
            m[1] * ax + m[4] * ay + m[7] * az,
            m[2] * ax + m[5] * ay + m[8] * az,
        )
        # This reading is also the first physics step's input of the next control step.
        states = self._get_joint_states(robot, self._joints)
        self._states = states
        contacts, body_contact, edge_contact = self._ground_contacts(robot)
        true = np.array(
            pos
            + rpy
            + gyro
            + tuple(s[0] for s in states)
            + tuple(s[1] for s in states)
            + tuple(contacts)
        )
        true[:3] -= self._start
        if self.options.xy_channels == "velocity":
            # Velocity over the last control step (0 at reset), from the true positions.
            px, py = self._xy_prev
            true[0] = (pos[0] - px) / self.control_dt
            true[1] = (pos[1] - py) / self.control_dt
            self._xy_prev = (float(pos[0]), float(pos[1]))
        true[9:21] *= self._dir  # URDF → SDK motor convention
        true[9:21] -= self._off
        true[21:33] *= self._dir
        if self.options.noise_scale > 0.0:
            obs = true.copy()
            obs[:33] += self.np_random.standard_normal(33) * self._noise_vec[:33]
        else:
            obs = true
        ground = self.terrain.height(pos[0], pos[1])
        fell = (
            pos[2] - ground < self.robot_spec.min_height
            or abs(rpy[0]) > MAX_TILT
            or abs(rpy[1]) > MAX_TILT
        )
        self._fell = fell
        info = {
            "base_position": np.array(pos),
            "base_velocity": np.array(lin),
            "rpy": true[3:6],
            "foot_contacts": true[33:37] > 0.5,
            "joint_angles": true[9:21],
            "joint_velocities": true[21:33],
            "joint_torques": self._last_tau * self._dir,
            "energy": self._energy,
            "fell": fell,
            "x_progress": float(pos[0] - self._start[0]),
            "invalid_action_count": self._invalid,
            "terrain_height": ground,
            "body_contact": body_contact,
            "foot_edge_contact": edge_contact,
        }
        if self.options.privileged_obs:
            info["privileged"] = self._privileged(pos)
        return obs.astype(np.float32), info

    def _privileged(self, pos: tuple[float, float, float]) -> np.ndarray:
        """``info["privileged"]`` at base position ``pos`` (:data:`PRIVILEGED_NAMES`)."""
        x, y, z = pos
        height = self.terrain.height
        heights = [height(x + dx, y) - z for dx in PRIVILEGED_HEIGHT_OFFSETS]
        return np.concatenate([np.asarray(heights, np.float32), self._privileged_tail])

    def _ground_contacts(self, robot: int) -> tuple[list[float], bool, bool]:
        """Per leg, whether its foot touches the terrain; whether anything else does; and
        whether a foot presses on an edge (:data:`EDGE_NORMAL_Z`).

        A foot is the toe sphere and the tip of the lower leg, which in about a fifth of
        the steps touches the ground beside the toe or instead of it: a lower-leg contact
        within :data:`FOOT_REACH` of the toe's centre is the foot's.  Only contacts with a
        positive normal force count."""
        contacts = [0.0, 0.0, 0.0, 0.0]
        body_contact = edge_contact = False
        toe_index, shin_index, terrain = self._toe_index, self._shin_index, self._terrain_bodies
        for cp in self._get_contacts(bodyA=robot):
            if cp[9] <= 0.0 or cp[2] not in terrain:
                continue
            link = cp[3]
            i = toe_index.get(link)
            if i is None:
                i = shin_index.get(link)
                if i is not None:
                    toe = self._get_link_state(robot, self._toes[i])[4]
                    if math.dist(toe, cp[5]) > FOOT_REACH:
                        i = None
            if i is None:
                body_contact = True
            else:
                contacts[i] = 1.0
                # the normal on the terrain (B), pointing to the robot: near-horizontal on a riser
                edge_contact = edge_contact or cp[7][2] < EDGE_NORMAL_Z
        return contacts, body_contact, edge_contact

    def render(self) -> np.ndarray | None:
        """An RGB frame (H, W, 3) uint8 from a chase camera (TinyRenderer, headless)."""
        if self.render_mode != "rgb_array":
            return None
        if self._client is None:
            self.reset()
        c = self._client
        pos, _ = self._get_base(self._robot)
        view = c.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=pos, distance=1.6, yaw=40.0, pitch=-25.0, roll=0.0, upAxisIndex=2
        )
        proj = c.computeProjectionMatrixFOV(
            fov=60.0,
            aspect=self.options.render_width / self.options.render_height,
            nearVal=0.05,
            farVal=30.0,
        )
        _, _, rgba, _, _ = c.getCameraImage(
            self.options.render_width,
            self.options.render_height,
            viewMatrix=view,
            projectionMatrix=proj,
            renderer=pybullet.ER_TINY_RENDERER,
        )
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(
            self.options.render_height, self.options.render_width, 4
        )
        return np.ascontiguousarray(rgba[:, :, :3])

    def close(self) -> None:
        if self._client is not None:
            try:
                self._client.disconnect()
            except pybullet.error:  # already gone
                pass
            self._client = None
            self._saved_state = -1
            self._reset_done = False
