"""The terrain curriculum: its checks, its level rule, its episodes and its resume."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("pybullet")

import htssac.envs  # noqa: E402,F401  (registers htssac/Laikago-v0)
from htssac.envs.curriculum import (  # noqa: E402
    DIFFICULTY,
    CurriculumSpec,
    TerrainCurriculumEnv,
)
from htssac.envs.laikago import LaikagoEnv  # noqa: E402

SHORT = {"episode_steps": 5}


@pytest.mark.parametrize(
    "options, match",
    [
        ({"weights": {"flat": 1.0, "lava": 1.0}}, r"unknown terrain\(s\) \['lava'\]"),
        ({"weights": {"flat": 0.0, "slope": 0.0}}, "sum to a positive number"),
        ({"weights": {"flat": -1.0}}, "weight of flat"),
        ({"start_level": -1}, "start_level"),
        ({"levels": 0}, "levels"),
        ({"start_level": 6, "levels": 6}, "start_level"),
        ({"promote_distance": 1.0, "demote_distance": 2.0}, "must be below"),
        ({"speed": 3}, r"unknown curriculum option\(s\) \['speed'\]"),
        ({"weights": "flat"}, "must be a table"),
        ({"start_x": -1.0}, "start_x"),
    ],
)
def test_bad_curricula_are_one_clear_error(options, match):
    with pytest.raises(ValueError, match=match):
        CurriculumSpec.from_mapping(options)
    with pytest.raises(ValueError, match=match):  # and through gymnasium, as a config gives it
        gym.make("htssac/Laikago-v0", terrain="curriculum", curriculum=options)


def test_a_bad_curriculum_in_a_config_is_one_line_from_the_cli(tmp_path, capsys):
    from htssac.cli import main

    config = tmp_path / "c.toml"
    config.write_text(
        'env_id = "htssac/Laikago-v0"\nterrain = "curriculum"\n'
        "[env_options.curriculum]\nweights = { flat = 1.0, stairs = -2.0 }\n"
    )
    code = main(["train", "--config", str(config), "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and "stairs" in err


def test_level_rule_promotes_far_runs_and_demotes_short_ones():
    spec = CurriculumSpec(levels=3, promote_distance=5.0, demote_distance=2.0)
    assert spec.next_level("slope", 0, 6.0, False) == 1
    assert spec.next_level("slope", 2, 6.0, False) == 2  # the top stays the top
    assert spec.next_level("slope", 1, 6.0, True) == 1  # far, but fell: no promotion
    assert spec.next_level("slope", 1, 3.0, False) == 1
    assert spec.next_level("slope", 1, 1.0, False) == 0
    assert spec.next_level("slope", 0, 1.0, True) == 0
    assert spec.next_level("flat", 0, 9.0, False) == 0  # flat ground has one level
    # level l of L is (l + 1) / L of the top difficulty
    name, top = DIFFICULTY["stairs"]
    assert spec.terrain_params("stairs", 0) == {name: pytest.approx(top / 3)}
    assert spec.terrain_params("stairs", 2) == {name: pytest.approx(top)}
    assert spec.terrain_params("flat", 0) == {}


def test_a_short_episode_demotes_at_the_next_reset_and_info_names_the_cell():
    env = TerrainCurriculumEnv({"weights": {"slope": 1.0}, "levels": 4, "start_level": 2}, **SHORT)
    _, info = env.reset(seed=0)
    assert (info["terrain_name"], info["terrain_level"]) == ("slope", 2)
    assert env.mean_level == 2.0
    zero = np.zeros(12, np.float32)
    for _ in range(5):
        _, _, term, trunc, info = env.step(zero)
    assert trunc and not term and info["terrain_level"] == 2  # standing: no distance
    _, info = env.reset()
    assert info["terrain_level"] == 1 and env.levels == {"slope": 1}
    name, top = DIFFICULTY["slope"]
    assert getattr(env.cells[("slope", 1)].terrain, name) == pytest.approx(top * 2 / 4)
    env.close()


def test_terrains_are_drawn_by_weight():
    env = TerrainCurriculumEnv({"weights": {"flat": 3.0, "rough": 1.0}}, **SHORT)
    env.reset(seed=1)
    drawn = [env.reset()[1]["terrain_name"] for _ in range(200)]
    assert set(drawn) == {"flat", "rough"}
    assert 0.65 < drawn.count("flat") / len(drawn) < 0.85
    env.close()


def test_evaluation_version_cycles_every_terrain_at_its_default_size():
    env = gym.make(
        "htssac/Laikago-v0", terrain="curriculum", curriculum={"evaluate": True, "start_level": 3}
    ).unwrapped
    names = [env.reset(seed=0 if i == 0 else None)[1]["terrain_name"] for i in range(8)]
    assert names == ["flat", "slope", "stairs", "rough"] * 2
    for terrain in ("slope", "stairs", "rough"):
        assert env.cells[(terrain, 0)].terrain == LaikagoEnv(terrain).terrain
    env.close()


def test_resume_state_continues_the_same_episodes():
    spec = {"weights": {"flat": 1.0, "slope": 1.0, "stairs": 1.0}, "start_yaw": 0.5}

    def draws(env, n):
        out = []
        for _ in range(n):
            _, info = env.reset()
            out.append((info["terrain_name"], info["terrain_level"], float(info["rpy"][2])))
        return out

    a = TerrainCurriculumEnv(spec, **SHORT)
    a.reset(seed=3)
    draws(a, 3)
    saved = a.resume_state()
    expected = draws(a, 4)
    b = TerrainCurriculumEnv(spec, **SHORT)
    b.reset(seed=99)
    b.load_resume_state(saved)
    assert draws(b, 4) == expected
    assert any(abs(yaw) > 0.01 for _, _, yaw in expected)  # the random headings
    a.close()
    b.close()


def test_random_starts_spread_the_episodes_along_the_course():
    spec = {"weights": {"slope": 1.0}, "start_x": 4.0}
    env = TerrainCurriculumEnv(spec, sensor_noise=False, episode_steps=50)
    starts = []
    for i in range(6):
        _, info = env.reset(seed=5 if i == 0 else None)
        x, _, z = info["base_position"]
        cell = env.cells[(info["terrain_name"], info["terrain_level"])]
        assert 0.0 <= x <= 4.0 + 0.05 and info["x_progress"] == 0.0
        assert z - cell.terrain.height(x, 0.0) > 0.3  # standing on the ramp, not in it
        starts.append(x)
        for _ in range(50):  # it stands where it was put
            _, _, terminated, _, info = env.step(np.zeros(12))
            assert not terminated
    assert max(starts) - min(starts) > 1.0
    # the evaluation version always starts at the start of the course
    evaluation = TerrainCurriculumEnv({**spec, "evaluate": True}, sensor_noise=False)
    assert abs(evaluation.reset(seed=5)[1]["base_position"][0]) < 0.05
    env.close()
    evaluation.close()


def test_a_start_along_the_course_is_deterministic():
    env = LaikagoEnv("stairs", sensor_noise=False)
    a = env.reset(seed=1, options={"start_x": 2.2})[0]
    b = env.reset(seed=1, options={"start_x": 2.2})[0]
    np.testing.assert_array_equal(a, b)
    assert env.reset(seed=1)[1]["base_position"][0] == pytest.approx(0.0, abs=0.05)
    with pytest.raises(ValueError, match="start_x"):
        env.reset(options={"start_x": -1.0})
    env.close()


def test_a_fixed_terrain_ignores_the_curriculum_option():
    env = gym.make("htssac/Laikago-v0", terrain="stairs", curriculum={"levels": 2}).unwrapped
    assert isinstance(env, LaikagoEnv) and env.terrain.name == "stairs"
    env.close()
