"""Tests of the PyBullet Laikago environment (issue 3): API, physics, reward, terrains."""

from __future__ import annotations

import dataclasses
import os
import warnings

import gymnasium as gym
import numpy as np
import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")

import htssac  # noqa: E402,F401  (registers htssac/Laikago-v0)
from htssac.channels import CHANNEL_NAMES  # noqa: E402
from htssac.envs import LaikagoEnv, LaikagoOptions, record_rollout, write_rollout  # noqa: E402

ENV_ID = "htssac/Laikago-v0"
TERRAINS = ("flat", "slope", "stairs", "rough")


def trot(t: float, f: float = 3.0, hip: float = 0.1, knee: float = 0.3) -> np.ndarray:
    """A scripted open-loop trot: diagonal legs in phase, knee a quarter cycle ahead."""
    phase = 2 * np.pi * f * t + np.array([0.0, np.pi, np.pi, 0.0])
    a = np.zeros(12, dtype=np.float32)
    a[1::3] = hip * np.sin(phase)
    a[2::3] = knee * np.sin(phase + np.pi / 2)
    return a


def run(env: gym.Env, actions, seed: int = 0):
    obs, info = env.reset(seed=seed)
    out = {"obs": [obs], "rew": [], "info": [info]}
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out["obs"].append(obs)
        out["rew"].append(r)
        out["info"].append(info)
        if term or trunc:
            break
    return out


# ----- gymnasium API ------------------------------------------------------------------------
@pytest.mark.parametrize("robot", ["laikago", "a1"])
@pytest.mark.parametrize("terrain", TERRAINS)
def test_env_checker_and_spawn(terrain: str, robot: str) -> None:
    from gymnasium.utils.env_checker import check_env

    env = gym.make(ENV_ID, terrain=terrain, robot=robot)
    with warnings.catch_warnings():
        # Unbounded observation Box (positions, velocities) is deliberate.
        warnings.filterwarnings("ignore", message=".*infinity.*")
        check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=1)
    assert obs.shape == (37,) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    assert env.action_space.shape == (12,) and env.action_space.dtype == np.float32
    assert env.unwrapped.channel_names == CHANNEL_NAMES
    # Spawned resting on the terrain: four feet down, at standing height above it.
    assert info["foot_contacts"].all()
    rs = env.unwrapped.robot_spec
    clearance = info["base_position"][2] - info["terrain_height"]
    assert rs.min_height < clearance < rs.spawn_height + 0.01
    for key, shape in [
        ("base_position", (3,)),
        ("base_velocity", (3,)),
        ("rpy", (3,)),
        ("foot_contacts", (4,)),
        ("joint_angles", (12,)),
        ("joint_velocities", (12,)),
        ("joint_torques", (12,)),
    ]:
        assert np.shape(info[key]) == shape, key
    for key in ("energy", "fell", "x_progress", "invalid_action_count"):
        assert key in info
    env.close()


def test_render_and_video(tmp_path) -> None:
    env = gym.make(ENV_ID, render_mode="rgb_array", render_width=64, render_height=48)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 1
    summary = record_rollout(env, None, tmp_path / "roll.gif", steps=6, seed=0, every=3)
    assert summary["path"].stat().st_size > 0 and summary["frames"] == 3
    with pytest.raises(ValueError):
        write_rollout([frame], tmp_path / "x.avi")
    mp4 = write_rollout([frame] * 8, tmp_path / "roll.mp4", fps=8)
    assert (tmp_path / "roll.mp4").stat().st_size > 0, mp4
    env.close()


def test_sb3_sac_trains_a_few_hundred_steps() -> None:
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.logger import Logger

    torch.set_num_threads(1)
    env = gym.make(ENV_ID, episode_steps=100)
    model = SAC(
        "MlpPolicy",
        env,
        learning_starts=50,
        buffer_size=1000,
        batch_size=32,
        policy_kwargs={"net_arch": [16, 16]},
        device="cpu",
        seed=0,
        verbose=0,
    )
    # A silent in-memory logger: SB3's default one would create a /tmp/SB3-* folder.
    model.set_logger(Logger(folder=None, output_formats=[]))
    before = [p.detach().clone() for p in model.actor.parameters()]
    model.learn(total_timesteps=250)
    # SB3 stepped our env 250 times, kept every transition, and trained on them
    assert model.num_timesteps == 250 and model.replay_buffer.size() == 250
    stored = model.replay_buffer.observations[:250, 0]
    assert stored.shape == (250, 37) and np.isfinite(stored).all()
    assert np.abs(np.diff(stored[:, 9:21], axis=0)).max() > 0  # joints moved
    assert any(not torch.equal(a, b) for a, b in zip(before, model.actor.parameters()))
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))
    env.close()


# ----- physics -----------------------------------------------------------------------------
def test_zero_action_stands_1000_steps() -> None:
    env = LaikagoEnv(terrain="flat")
    obs, info = env.reset(seed=0)
    z0 = info["base_position"][2]
    zero = np.zeros(12, dtype=np.float32)
    for t in range(1000):
        obs, r, term, trunc, info = env.step(zero)
        assert not term, f"fell at step {t}"
        assert abs(info["base_position"][2] - z0) < 0.05
    assert trunc, "episode_steps=1000 truncates after 1000 control steps"
    env.close()


def test_scripted_trot_moves_forward_and_rewards_sum_to_dx() -> None:
    env = LaikagoEnv(terrain="flat")
    out = run(env, [trot(0.01 * t) for t in range(300)])
    info = out["info"][-1]
    assert not info["fell"]
    assert info["x_progress"] > 0.5
    x0 = out["info"][0]["base_position"][0]
    assert np.sum(out["rew"]) == pytest.approx(info["base_position"][0] - x0, abs=1e-9)
    assert np.sum(out["rew"]) == pytest.approx(info["x_progress"], abs=1e-9)
    env.close()


def run_beside_default(actions, **options):
    """The same actions on flat in the default environment and in one with the reward
    ``options``: (default run, run with options, its control step).  Asserts that the
    options change the reward only, never the motion."""
    runs, dt = [], None
    for kwargs in ({}, options):
        env = LaikagoEnv(terrain="flat", **kwargs)
        runs.append(run(env, actions))
        dt = env.control_dt
        env.close()
    assert np.allclose(runs[0]["obs"], runs[1]["obs"])
    return runs[0], runs[1], dt


def test_max_rewarded_speed_caps_each_steps_forward_reward() -> None:
    acts = [trot(0.01 * t) for t in range(300)]
    free, capped, dt = run_beside_default(acts, max_rewarded_speed=0.1)
    dx = np.asarray(free["rew"])
    limit = 0.1 * dt
    assert (dx > limit).any() and (dx < limit).any()
    assert np.allclose(capped["rew"], np.minimum(dx, limit), atol=1e-12)
    assert np.sum(capped["rew"]) < capped["info"][-1]["x_progress"]
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="max_rewarded_speed"):
            LaikagoEnv(max_rewarded_speed=bad)


def test_heading_width_scales_each_forward_step_by_its_heading() -> None:
    acts = [trot(0.01 * t) for t in range(300)]
    free, course, _ = run_beside_default(acts, heading_width=0.05)
    dx = np.asarray(free["rew"])
    yaw = np.array([i["rpy"][2] for i in free["info"][1:]])
    assert np.abs(yaw).max() > 0.01  # the trot turns a little: the factor is not all ones
    expected = np.where(dx > 0, dx * np.exp(-((yaw / 0.05) ** 2)), dx)
    assert np.allclose(course["rew"], expected, atol=1e-12)
    assert (np.asarray(course["rew"])[dx > 0] >= 0).all()  # never negative going forward
    for bad in (0.0, -0.3, float("nan")):
        with pytest.raises(ValueError, match="heading_width"):
            LaikagoEnv(heading_width=bad)


def test_tilt_penalty_subtracts_the_squared_roll_and_pitch_of_each_step() -> None:
    acts = [trot(0.01 * t) for t in range(150)]
    free, tilted, _ = run_beside_default(acts, tilt_penalty=2.0)
    rpy = np.array([info["rpy"] for info in tilted["info"][1:]])
    tilt = rpy[:, 0] ** 2 + rpy[:, 1] ** 2
    assert (tilt > 0).all()
    assert np.allclose(tilted["rew"], np.asarray(free["rew"]) - 2.0 * tilt, atol=1e-12)
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="tilt_penalty"):
            LaikagoEnv(tilt_penalty=bad)


def test_vz_penalty_subtracts_the_squared_vertical_velocity_of_each_step() -> None:
    acts = [trot(0.01 * t) for t in range(150)]
    free, damped, _ = run_beside_default(acts, vz_penalty=0.5)
    vz = np.array([info["base_velocity"][2] for info in damped["info"][1:]])
    assert (np.abs(vz) > 1e-3).any()
    assert np.allclose(damped["rew"], np.asarray(free["rew"]) - 0.5 * vz**2, atol=1e-12)
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="vz_penalty"):
            LaikagoEnv(vz_penalty=bad)


def test_energy_reward_penalises_larger_torques() -> None:
    acts = [trot(0.01 * t) for t in range(150)]
    totals = {}
    for kp in (60.0, 120.0):
        env_dx = LaikagoEnv(kp=kp, sensor_noise=False)
        env_e = LaikagoEnv(kp=kp, sensor_noise=False, reward="dx_energy", w_e=0.005)
        a, b = run(env_dx, acts), run(env_e, acts)
        energy = sum(i["energy"] for i in b["info"][1:])
        assert energy > 0
        # Same motion under both rewards; the energy term is exactly w_e·ΣE.
        assert np.allclose(a["obs"], b["obs"])
        assert np.sum(b["rew"]) == pytest.approx(np.sum(a["rew"]) - 0.005 * energy, abs=1e-9)
        totals[kp] = (energy, np.sum(b["rew"]) - np.sum(a["rew"]))
        env_dx.close()
        env_e.close()
    assert totals[120.0][0] > totals[60.0][0]
    assert totals[120.0][1] < totals[60.0][1]


def test_invalid_actions_are_sanitised_and_counted() -> None:
    env = LaikagoEnv(sensor_noise=False)
    env.reset(seed=0)
    bad = np.full(12, np.nan, dtype=np.float32)
    bad[0] = 5.0
    obs, r, term, trunc, info = env.step(bad)
    assert np.all(np.isfinite(obs)) and info["invalid_action_count"] == 1
    obs, r, term, trunc, info = env.step(np.full(12, np.inf))
    assert info["invalid_action_count"] == 2
    obs, r, term, trunc, info = env.step(np.zeros(12))
    assert info["invalid_action_count"] == 2
    with pytest.raises(ValueError):
        env.step(np.zeros(5))
    assert env.reset(seed=0)[1]["invalid_action_count"] == 0
    env.close()


# ----- reproducibility and terrains ------------------------------------------------------------
@pytest.mark.parametrize("terrain", ["flat", "rough"])
def test_same_seed_same_trajectory(terrain: str) -> None:
    acts = [trot(0.01 * t) for t in range(40)]
    e1, e2 = LaikagoEnv(terrain=terrain), LaikagoEnv(terrain=terrain)
    a = run(e1, acts, seed=7)
    run(e2, acts[:10], seed=3)  # a different history first: resets must not leak state
    b = run(e2, acts, seed=7)
    assert np.array_equal(np.array(a["obs"]), np.array(b["obs"]))
    assert a["rew"] == b["rew"]
    c = run(e1, acts, seed=8)
    assert not np.array_equal(np.array(a["obs"]), np.array(c["obs"]))  # noise differs
    e1.close()
    e2.close()


def test_terrains_differ_in_height_under_the_feet() -> None:
    # Ahead of the robot (rays hit only terrain) and off the stair edges (vertical faces).
    xs = np.linspace(0.513, 12.513, 241)
    profiles = {}
    for name in TERRAINS:
        env = LaikagoEnv(terrain=name, sensor_noise=False)
        env.reset(seed=0)
        profiles[name] = np.array([env.terrain.height(x, 0.05) for x in xs])
        # The height model is what the simulator collides with (ray casts down).
        client = env._client
        hits = client.rayTestBatch([(x, 0.05, 3.0) for x in xs], [(x, 0.05, -1.0) for x in xs])
        ray = np.array([h[3][2] for h in hits])
        assert np.allclose(ray, profiles[name], atol=3e-3), name
        env.close()
    assert np.all(profiles["flat"] == 0)
    assert profiles["slope"].max() > 0.4  # default 10° over 3 m
    assert np.isclose(profiles["stairs"].max(), 0.2)  # 4 steps of 4 cm + landing
    assert profiles["rough"].std() > 0.005
    for i, a in enumerate(TERRAINS):
        for b in TERRAINS[i + 1 :]:
            assert np.abs(profiles[a] - profiles[b]).max() > 0.02, (a, b)
    # The rough heightfield follows the seed; a fixed terrain_seed pins it.
    env = LaikagoEnv(terrain="rough")
    env.reset(seed=0)
    h0 = env.terrain.heights.copy()
    env.reset()
    assert np.array_equal(env.terrain.heights, h0)
    env.reset(seed=1)
    assert not np.array_equal(env.terrain.heights, h0)
    env.close()
    pinned = LaikagoEnv(terrain="rough", terrain_seed=5)
    pinned.reset(seed=0)
    h5 = pinned.terrain.heights.copy()
    pinned.reset(seed=1)
    assert np.array_equal(pinned.terrain.heights, h5)
    pinned.close()


def test_fall_terminates() -> None:
    env = LaikagoEnv(sensor_noise=False, fall_penalty=2.0)
    env.reset(seed=0)
    # Knees fully extended / abduction splayed: the robot collapses within 2 s.
    a = np.tile(np.array([1.0, -1.0, 1.0], dtype=np.float32), 4)
    for _ in range(200):
        obs, r, term, trunc, info = env.step(a)
        if term:
            break
    assert term and info["fell"]
    env.close()


def test_control_rate_options() -> None:
    env = LaikagoEnv(control_hz=50)
    assert env.physics_steps_per_control == 20 and env.control_dt == pytest.approx(0.02)
    env = LaikagoEnv(physics_steps_per_control=5, actuator_latency=0.0, episode_steps=3)
    env.reset(seed=0)
    for _ in range(3):
        *_, trunc, _ = env.step(np.zeros(12))
    assert trunc
    env.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"terrain": "moon"}, "valid terrains"),
        ({"robot": "spot"}, "valid robots"),
        ({"reward": "speed"}, "valid rewards"),
        ({"control_hz": 33}, "control_hz"),
        ({"control_hz": 50, "physics_steps_per_control": 10}, "disagree"),
        ({"physics_steps_per_control": 0}, "physics_steps_per_control"),
        ({"kp": -1}, "kp"),
        ({"kd": float("nan")}, "kd"),
        ({"actuator_latency": -0.001}, "actuator_latency"),
        ({"episode_steps": 0}, "episode_steps"),
        ({"solver_iterations": 0}, "solver_iterations"),
        ({"sensor_noise": -1.0}, "sensor_noise"),
        ({"noise_std": {"gps": 1.0}}, "valid keys"),
        ({"render_mode": "human"}, "render_mode"),
        ({"bogus_option": 1}, "valid options: .*'kp'.*valid parameters"),
        ({"terrain": "slope", "slope_deg": 60}, "slope_deg"),
        ({"terrain": "stairs", "step_height": -0.1}, "step_height"),
        ({"terrain": "rough", "amplitude": "high"}, "amplitude"),
        ({"terrain": "flat", "step_height": 0.1}, "valid parameters"),
        ({"xy_channels": "gps"}, "xy_channels"),
        ({"action_filter_hz": 0.0}, "action_filter_hz"),
        ({"action_filter_hz": "fast"}, "action_filter_hz"),
        ({"friction_range": (1.0, 0.5)}, "friction_range must have low <= high"),
        ({"friction_range": (-0.1, 1.0)}, "friction_range must lie in"),
        ({"friction_range": (0.5, 11.0)}, "friction_range must lie in"),
        ({"friction_range": (0.5, float("nan"))}, "friction_range must be finite"),
        ({"friction_range": 0.5}, "friction_range must be a"),
        ({"friction_range": (0.5, 0.7, 0.9)}, "friction_range must be a"),
        ({"added_mass_range": (1.0, -1.0)}, "added_mass_range must have low <= high"),
        ({"added_mass_range": (float("-inf"), 1.0)}, "added_mass_range must be finite"),
        ({"added_mass_range": ("1", 2.0)}, "added_mass_range must be a number"),
        ({"robot": "a1", "added_mass_range": (-5.0, 0.0)}, "added_mass_range .*positive mass"),
        ({"push_interval_s": 0.0, "push_velocity": 1.0}, "push_interval_s must be > 0"),
        ({"push_interval_s": -2.0, "push_velocity": 1.0}, "push_interval_s must be > 0"),
        ({"push_interval_s": 0.005, "push_velocity": 1.0}, "push_interval_s must be at least"),
        ({"push_interval_s": float("nan"), "push_velocity": 1.0}, "push_interval_s"),
        ({"push_interval_s": 1.0, "push_velocity": 0.0}, "push_velocity must be > 0"),
        ({"push_interval_s": 1.0, "push_velocity": float("inf")}, "push_velocity"),
        ({"push_interval_s": 1.0}, "push_interval_s and push_velocity go together"),
        ({"push_velocity": 1.0}, "push_interval_s and push_velocity go together"),
    ],
)
def test_bad_options_raise(kwargs: dict, match: str) -> None:
    # Direct construction: gym.make would wrap render_mode="human" in HumanRendering.
    with pytest.raises(ValueError, match=match):
        LaikagoEnv(**kwargs)


def test_xy_velocity_channels_are_the_base_velocity_over_a_control_step() -> None:
    env = LaikagoEnv(xy_channels="velocity", sensor_noise=False)
    assert env.channel_names[:3] == ("base_vx", "base_vy", "base_z")
    assert env.channel_names[2:] == CHANNEL_NAMES[2:]
    obs, info = env.reset(seed=0)
    assert obs[0] == 0.0 and obs[1] == 0.0
    start = prev = info["base_position"]
    for n in range(200):
        obs, _, term, _, info = env.step(trot(n * env.control_dt))
        pos = info["base_position"]
        np.testing.assert_allclose(obs[:2], (pos[:2] - prev[:2]) / env.control_dt, atol=1e-5)
        prev = pos
        assert not term
    assert info["x_progress"] == pytest.approx(pos[0] - start[0])  # still a displacement
    # with noise on, the velocity channels get the "linear_velocity" noise
    noisy = LaikagoEnv(xy_channels="velocity", noise_std={"linear_velocity": 0.5})
    obs, _ = noisy.reset(seed=1)
    assert abs(obs[0]) > 1e-3
    env.close()
    noisy.close()


def test_action_filter_smooths_a_step_and_resets_with_the_episode() -> None:
    hz = 5.0
    env = LaikagoEnv(action_filter_hz=hz, sensor_noise=False)
    keep = np.exp(-2 * np.pi * hz * env.control_dt)
    env.reset(seed=0)
    target = np.full(12, 0.5)
    for n in range(1, 4):
        env.step(target)
        np.testing.assert_allclose(env._filtered_action, 0.5 * (1 - keep**n))
    env.reset(seed=0)
    np.testing.assert_array_equal(env._filtered_action, np.zeros(12))
    # the filtered run moves the joints less in the first step than the unfiltered one
    plain = LaikagoEnv(sensor_noise=False)
    q0 = plain.reset(seed=0)[0][9:21]
    dq_plain = np.abs(plain.step(target)[0][9:21] - q0).max()
    dq_filtered = np.abs(env.step(target)[0][9:21] - q0).max()
    assert dq_filtered < 0.5 * dq_plain
    env.close()
    plain.close()


def test_options_are_one_frozen_dataclass_checked_on_construction() -> None:
    env = LaikagoEnv(terrain="slope", slope_deg=12.0, control_hz=50, w_v=100.0)
    assert env.options == LaikagoOptions.from_kwargs(
        "slope", terrain_params={"slope_deg": 12.0}, control_hz=50, w_v=100.0
    )
    assert env.options.physics_steps_per_control == 20 and env.control_dt == 0.02
    assert env.options.action_scale == env.robot_spec.action_scale  # the robot's default
    with pytest.raises(dataclasses.FrozenInstanceError):
        env.options.kp = 1.0  # type: ignore[misc]
    # the same checks without an environment: a config can be checked before any run
    with pytest.raises(ValueError, match="heading_width"):
        LaikagoOptions(heading_width=-1.0)
    with pytest.raises(ValueError, match="slope_deg"):
        LaikagoOptions(terrain="slope", terrain_params={"slope_deg": 80.0})
    with pytest.raises(ValueError, match="given twice"):
        LaikagoOptions.from_kwargs("slope", terrain_params={"slope_deg": 5.0}, slope_deg=6.0)
    env.close()


def test_bad_option_raises_through_gym_make() -> None:
    with pytest.raises(ValueError, match="valid terrains"):
        gym.make(ENV_ID, terrain="moon")


def test_terrain_parameters_apply() -> None:
    env = LaikagoEnv(terrain="stairs", step_height=0.03, steps=2, waves=1)
    assert env.terrain.height(env.terrain.start_length + 0.01, 0.0) == pytest.approx(0.03)
    assert len(env.terrain.sections) == 5
    env = LaikagoEnv(terrain="slope", terrain_params={"slope_deg": 5.0, "up_length": 2.0})
    assert env.terrain.top_height == pytest.approx(2.0 * np.tan(np.radians(5.0)))


# ----- motor model and sensors -----------------------------------------------------------------
def test_motor_model_uses_the_delayed_state_and_clips() -> None:
    from htssac.envs.robots import MotorModel

    def states(q: float, dq: float = 0.0) -> tuple:
        return tuple((q, dq, (0.0,) * 6, 0.0) for _ in range(12))

    motor = MotorModel(kp=2.0, kd=0.5, torque_limit=np.full(12, 3.0), delay=2)
    motor.set_target(np.ones(12))
    motor.fill(states(0.0))
    taus = [motor.torque(states(float(k), 1.0))[0] for k in range(1, 6)]
    # Push k sees the state pushed at k-2 (the fill for the first two pushes).
    expected = [2.0, 2.0, 2.0 * (1 - 1) - 0.5, 2.0 * (1 - 2) - 0.5, 2.0 * (1 - 3) - 0.5]
    expected = [float(np.clip(v, -3.0, 3.0)) for v in expected]
    assert taus == pytest.approx(expected)
    no_delay = MotorModel(kp=2.0, kd=0.0, torque_limit=np.full(12, 10.0), delay=0)
    no_delay.set_target(np.zeros(12))
    no_delay.fill(states(0.0))
    assert no_delay.torque(states(1.0))[0] == pytest.approx(-2.0)


def test_latency_and_noise_options_change_the_run() -> None:
    acts = [trot(0.01 * t) for t in range(30)]
    base = run(LaikagoEnv(sensor_noise=False), acts)
    # Noise-free observations are the true values of info (SDK convention).
    for obs, info in zip(base["obs"], base["info"], strict=True):
        assert np.allclose(obs[9:21], info["joint_angles"], atol=1e-6)
        assert np.allclose(obs[33:], info["foot_contacts"])
        assert np.allclose(obs[3:6], info["rpy"], atol=1e-6)
    no_lag = run(LaikagoEnv(sensor_noise=False, actuator_latency=0.0), acts)
    assert not np.allclose(base["obs"][-1], no_lag["obs"][-1])
    noisy = run(LaikagoEnv(sensor_noise=True), acts)
    diff = np.abs(np.array(noisy["obs"][1:]) - np.array(base["obs"][1:]))
    assert 0 < diff[:, 9:21].mean() < 0.05  # joint-angle noise ~ 0.01 rad
    assert np.all(diff[:, 33:] == 0)  # contacts are never noisy
    # The true state in info does not depend on the noise.
    assert np.allclose(noisy["info"][-1]["base_position"], base["info"][-1]["base_position"])


# ----- domain randomisation and pushes (issue 43) ------------------------------------------------
def _friction(env: LaikagoEnv) -> tuple[list[float], list[float]]:
    """The lateral friction PyBullet holds for every terrain body and every foot link."""
    c = env._client
    ground = [c.getDynamicsInfo(b, -1)[1] for b in env._terrain_bodies]
    feet = [c.getDynamicsInfo(env._robot, link)[1] for link in env._toes + list(env._shin_index)]
    return ground, feet


def test_friction_range_draws_the_foot_terrain_friction_at_every_reset() -> None:
    # stairs: several terrain bodies, every one of which must get the draw
    env = LaikagoEnv(terrain="stairs", friction_range=[0.5, 1.25])
    assert env.options.friction_range == (0.5, 1.25)  # a TOML list becomes a pair

    def episodes(e: LaikagoEnv) -> list[float]:
        drawn = []
        for k in range(5):
            _, info = e.reset(seed=3) if k == 0 else e.reset()
            mu = info["friction"]
            ground, feet = _friction(e)
            assert len(ground) > 1 and 0.5 <= mu <= 1.25
            assert ground == pytest.approx([mu] * len(ground), abs=1e-12)
            assert feet == pytest.approx([1.0] * 8)  # Bullet multiplies: a foot contact has mu
            *_, info = e.step(np.zeros(12))
            assert info["friction"] == mu  # one draw per episode
            drawn.append(mu)
        return drawn

    drawn = episodes(env)
    assert len(set(drawn)) == 5  # differs between resets
    # the same seed draws the same frictions (the env's own np_random)
    again = LaikagoEnv(terrain="stairs", friction_range=(0.5, 1.25))
    assert episodes(again) == drawn
    # off (the default): nothing is drawn or touched
    plain = LaikagoEnv(terrain="stairs")
    assert plain.reset(seed=3)[1]["friction"] is None
    ground, feet = _friction(plain)
    assert ground == [1.0] * len(plain._terrain_bodies) and feet == [1.0] * 8  # URDF, terrain
    for e in (env, again, plain):
        e.close()


def test_friction_acts_on_the_motion() -> None:
    acts = [trot(0.01 * t) for t in range(150)]
    grip = run(LaikagoEnv(sensor_noise=False), acts)
    # mu = 1 is the nominal world (terrain 1 x feet 1): the very same trajectory
    same = run(LaikagoEnv(sensor_noise=False, friction_range=(1.0, 1.0)), acts)
    assert np.array_equal(np.array(same["obs"]), np.array(grip["obs"]))
    # on ice the trot slips: it gets nowhere (measured: it falls after ~0.9 s, -0.01 m;
    # 0.24 m with grip)
    ice = run(LaikagoEnv(sensor_noise=False, friction_range=(0.05, 0.05)), acts)
    assert ice["info"][0]["friction"] == pytest.approx(0.05)
    assert grip["info"][-1]["x_progress"] > ice["info"][-1]["x_progress"] + 0.1


def test_added_mass_range_sets_the_base_mass_from_the_nominal_at_every_reset() -> None:
    from htssac.envs.options import BASE_MASS

    nominal = LaikagoEnv()
    nominal.reset(seed=0)
    inertia = nominal._client.getDynamicsInfo(nominal._robot, -1)[2]
    assert nominal.reset()[1]["added_mass"] == 0.0
    env = LaikagoEnv(added_mass_range=(-1.0, 1.0))
    added = []
    for k in range(30):  # many resets: the mass never accumulates
        _, info = env.reset(seed=5) if k == 0 else env.reset()
        mass, _, local_inertia = env._client.getDynamicsInfo(env._robot, -1)[:3]
        assert -1.0 <= info["added_mass"] <= 1.0
        assert mass == pytest.approx(BASE_MASS["laikago"] + info["added_mass"], abs=1e-9)
        assert local_inertia == pytest.approx(inertia)  # a point mass at the centre of mass
        added.append(info["added_mass"])
    assert len(set(added)) == 30 and min(added) < -0.5 and max(added) > 0.5
    same = LaikagoEnv(added_mass_range=(-1.0, 1.0))
    assert same.reset(seed=5)[1]["added_mass"] == added[0]
    # a heavier base stands lower on the same PD gains
    heavy = LaikagoEnv(added_mass_range=(3.0, 3.0), sensor_noise=False)
    light = LaikagoEnv(sensor_noise=False)
    z = [run(e, [np.zeros(12)] * 50)["info"][-1]["base_position"][2] for e in (heavy, light)]
    assert z[0] < z[1] - 1e-3
    for e in (nominal, env, same, heavy, light):
        e.close()


def test_pushes_change_the_base_velocity_at_the_interval() -> None:
    zero = [np.zeros(12)] * 22
    pushed_env = LaikagoEnv(sensor_noise=False, push_interval_s=0.05, push_velocity=1.0)
    assert pushed_env.options.push_steps == 5
    plain_env = LaikagoEnv(sensor_noise=False)
    pushed, plain = run(pushed_env, zero, seed=2), run(plain_env, zero, seed=2)
    flags = [info["pushed"] for info in pushed["info"]]
    # every 0.05 s of the episode: before steps 6, 11, 16, 21 (not at the reset)
    assert [i for i, f in enumerate(flags) if f] == [6, 11, 16, 21]
    assert not any(info["pushed"] for info in plain["info"])
    assert all(not info["push_dv"].any() for info in plain["info"])
    v_pushed = np.array([info["base_velocity"] for info in pushed["info"]])
    v_plain = np.array([info["base_velocity"] for info in plain["info"]])
    assert np.array_equal(v_pushed[:6], v_plain[:6])  # identical until the first push
    dv = pushed["info"][6]["push_dv"]
    assert dv.shape == (2,) and (np.abs(dv) <= 1.0).all() and np.abs(dv).max() > 0.1
    # the step's velocity jumps by about the push (the feet's friction brakes a little)
    jump = v_pushed[6, :2] - v_plain[6, :2]
    np.testing.assert_allclose(jump, dv, atol=0.05)  # measured: within 0.02
    assert abs(v_pushed[6, 2] - v_plain[6, 2]) < 0.05  # horizontal only
    assert not np.array_equal(pushed["info"][11]["push_dv"], dv)  # a new draw each push
    # the interval counts episode time: a reset starts it again
    _, info = pushed_env.reset()
    flags = [pushed_env.step(np.zeros(12))[4]["pushed"] for _ in range(6)]
    assert flags == [False] * 5 + [True] and not info["pushed"]
    pushed_env.close()
    plain_env.close()


def test_default_options_are_exactly_the_options_off() -> None:
    off = {
        "friction_range": None,
        "added_mass_range": None,
        "push_interval_s": None,
        "push_velocity": None,
    }
    assert LaikagoOptions() == LaikagoOptions(**off)
    acts = [trot(0.01 * t) for t in range(60)]
    for terrain in ("flat", "rough"):
        a = run(LaikagoEnv(terrain=terrain), acts, seed=4)  # noise on: the same draws too
        b = run(LaikagoEnv(terrain=terrain, **off), acts, seed=4)
        assert np.array_equal(np.array(a["obs"]), np.array(b["obs"])), terrain
        assert a["rew"] == b["rew"]


def test_randomisation_passes_through_the_curriculum_and_evaluation_is_nominal() -> None:
    from types import SimpleNamespace

    from htssac.envs.curriculum import TerrainCurriculumEnv, check_laikago_options
    from htssac.evaluation import default_env_factory

    options = {"friction_range": (0.3, 0.4), "added_mass_range": (0.5, 1.0)}
    options.update(push_interval_s=1.0, push_velocity=0.5)
    train = TerrainCurriculumEnv({"weights": {"flat": 1.0, "stairs": 1.0}}, **options)
    _, info = train.reset(seed=0)
    assert 0.3 <= info["friction"] <= 0.4 and 0.5 <= info["added_mass"] <= 1.0
    assert all(c.options.push_steps == 100 for c in train.cells.values())
    # the evaluation version (training's per-epoch evaluation) is nominal
    spec = {"weights": {"flat": 1.0, "stairs": 1.0}, "evaluate": True}
    evaluation = TerrainCurriculumEnv(spec, **options)
    _, info = evaluation.reset(seed=0)
    assert info["friction"] is None and info["added_mass"] == 0.0
    assert all(c.options.push_steps == 0 for c in evaluation.cells.values())
    with pytest.raises(ValueError, match="friction_range"):
        check_laikago_options("curriculum", friction_range=(2.0, 1.0))
    # an evaluation of a run trained with randomisation acts nominally unless asked
    policy = SimpleNamespace(env_id=ENV_ID, env_kwargs={"terrain": "curriculum", **options})
    env = default_env_factory(policy, steps=10)("slope", False)
    _, info = env.reset(seed=0)
    assert info["friction"] is None and info["added_mass"] == 0.0
    assert env.unwrapped.options.push_steps == 0
    asked = default_env_factory(policy, 10, {"friction_range": (0.6, 0.6)})("flat", False)
    assert asked.reset(seed=0)[1]["friction"] == pytest.approx(0.6)
    for e in (train, evaluation, env, asked):
        e.close()
