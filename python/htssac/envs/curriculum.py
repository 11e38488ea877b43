"""Training on all four terrains at once: a terrain mixture with a difficulty curriculum.

As in legged_gym, every terrain but flat has ``levels`` difficulty levels; level ``l`` of
``L`` sets the terrain's difficulty parameter (:data:`DIFFICULTY`) to ``(l + 1) / L`` of its
top value.  Each episode draws a terrain by ``weights`` and runs at that terrain's current
level; when it ends, the level goes up one if the robot got ``promote_distance`` metres
along the course without falling, and down one if it got less than ``demote_distance``.
The policy stays blind: it sees the same proprioceptive channels as on one terrain.
With ``privileged_obs`` every cell's ``info["privileged"]`` carries the episode's level
over the top level (:data:`~htssac.envs.laikago.PRIVILEGED_NAMES`), for a privileged critic.

Every (terrain, level) is a :class:`~htssac.envs.laikago.LaikagoEnv` of its own, built
once on first use (a rebuild per episode would cost up to 1.5 s on rough ground), so a
rough level keeps one heightfield.  ``evaluate=True`` makes the evaluation version: the
terrains of positive weight in turn, each at the environment's evaluation terrain (the
terrain's defaults), and no level ever changes; it also leaves out the training-only
randomisation (:data:`~htssac.envs.options.RANDOMISATION_OPTIONS`: friction, added mass,
pushes), so that training's per-epoch evaluation acts in the nominal world.  Otherwise the
Laikago options, those included, go to every cell as they are.

``make_laikago`` is what ``htssac/Laikago-v0`` makes: ``terrain="curriculum"`` gives this
environment, any other terrain the one-terrain environment (a ``curriculum`` option is
then ignored, so a curriculum-trained policy's options evaluate it on any terrain).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from htssac.checks import integer, number
from htssac.choices import CURRICULUM, TERRAIN_NAMES

from .laikago import PRIVILEGED_LEVEL, LaikagoEnv
from .options import LaikagoOptions, nominal_options

DIFFICULTY: dict[str, tuple[str, float]] = {
    "slope": ("slope_deg", 15.0),
    "stairs": ("step_height", 0.07),
    "rough": ("amplitude", 0.08),
}
"""Per terrain, the parameter its level scales and the value at the top level: the
harder terrains the project reports for the record (the evaluation's defaults are slope
10°, steps 4 cm, rough 5 cm).  Flat ground has one level."""


@dataclass(frozen=True)
class CurriculumSpec:
    """The mixture and the promotion rule; every field is checked on construction."""

    weights: Mapping[str, float] = field(default_factory=lambda: dict.fromkeys(TERRAIN_NAMES, 1.0))
    """Relative chance of each terrain per episode (terrains left out have weight 0)."""
    levels: int = 6
    start_level: int = 0
    promote_distance: float = 5.5
    """Metres along +x without a fall that promote (past the slope's top and the first
    stair wave, both at their evaluation size)."""
    demote_distance: float = 2.0
    """Metres along +x below which a level goes down (the obstacles start at 1.5 m)."""
    start_yaw: float = 0.0
    """Half-width (rad) of the uniform random heading at the start of a training episode."""
    start_x: float = 0.0
    """A training episode starts at a uniform random x in [0, start_x] m along the course
    (0: always at its start), so that the later sections (the ramp's top, the second
    stair wave) are trained on as often as the first; the level rule then judges the
    distance from that start.  The robot is placed level, in the standing pose: on a
    steep ramp or across a step edge that pose does not hold by itself (measured with a
    zero action: at 15° it slides back and pitches past the fall limit within 0.5 s; on
    the level sections it stands), so there the policy has to catch itself."""
    evaluate: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.weights, Mapping):
            raise ValueError(f"curriculum weights must be a table, got {self.weights!r}")
        unknown = sorted(set(self.weights) - set(TERRAIN_NAMES))
        if unknown:
            raise ValueError(
                f"curriculum weights: unknown terrain(s) {unknown}; valid: {list(TERRAIN_NAMES)}"
            )
        weights = {t: number(f"curriculum weight of {t}", w, 0.0) for t, w in self.weights.items()}
        if not sum(weights.values()) > 0:
            raise ValueError(f"curriculum weights must sum to a positive number, got {weights}")
        object.__setattr__(self, "weights", weights)
        integer("curriculum levels", self.levels, 1)
        integer("curriculum start_level", self.start_level, 0, self.levels - 1)
        number("curriculum promote_distance", self.promote_distance, 0.0, strict=True)
        number("curriculum demote_distance", self.demote_distance, 0.0)
        if self.demote_distance >= self.promote_distance:
            raise ValueError(
                f"curriculum demote_distance ({self.demote_distance}) must be below "
                f"promote_distance ({self.promote_distance})"
            )
        number("curriculum start_yaw", self.start_yaw, 0.0)
        number("curriculum start_x", self.start_x, 0.0)
        if not isinstance(self.evaluate, bool):
            raise ValueError(f"curriculum evaluate must be true or false, got {self.evaluate!r}")

    @classmethod
    def from_mapping(cls, options: Mapping[str, Any] | CurriculumSpec | None) -> CurriculumSpec:
        """A spec from a config table (``[env_options.curriculum]``); unknown keys are a
        ValueError naming the valid ones."""
        if isinstance(options, CurriculumSpec):
            return options
        if options is None:
            return cls()
        if not isinstance(options, Mapping):
            raise ValueError(f"curriculum must be a table of options, got {options!r}")
        valid = list(cls.__dataclass_fields__)
        unknown = sorted(set(options) - set(valid))
        if unknown:
            raise ValueError(f"unknown curriculum option(s) {unknown}; valid: {valid}")
        return cls(**options)

    @property
    def terrains(self) -> tuple[str, ...]:
        """The terrains of positive weight, in :data:`TERRAIN_NAMES` order."""
        return tuple(t for t in TERRAIN_NAMES if self.weights.get(t, 0.0) > 0)

    def level_count(self, terrain: str) -> int:
        """Levels of ``terrain`` (flat ground has one)."""
        return self.levels if terrain in DIFFICULTY else 1

    def next_level(self, terrain: str, level: int, distance: float, fell: bool) -> int:
        """The rule: one level up after ``promote_distance`` metres without a fall, one
        down after less than ``demote_distance``, else the same (within the levels)."""
        if distance >= self.promote_distance and not fell:
            return min(level + 1, self.level_count(terrain) - 1)
        if distance < self.demote_distance:
            return max(level - 1, 0)
        return level

    def terrain_params(self, terrain: str, level: int) -> dict[str, float]:
        """The terrain parameters of ``level`` (``{}``: the terrain's defaults)."""
        if terrain not in DIFFICULTY:
            return {}
        name, top = DIFFICULTY[terrain]
        return {name: top * (level + 1) / self.levels}


class TerrainCurriculumEnv(gym.Env):
    """The terrain mixture (module docstring); the Laikago options go to every terrain."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(
        self, curriculum: Mapping[str, Any] | CurriculumSpec | None = None, **laikago: Any
    ) -> None:
        super().__init__()
        self.curriculum = spec = CurriculumSpec.from_mapping(curriculum)
        if spec.evaluate:  # evaluation is nominal: no randomised friction or mass, no pushes
            laikago = nominal_options(laikago)
        # every cell now (no simulator is started before its first reset), so a bad
        # option fails here, not episodes later
        self.cells: dict[tuple[str, int], LaikagoEnv] = {
            (t, level): LaikagoEnv(t, terrain_params=params, **laikago)
            for (t, level), params in curriculum_cells(spec, laikago).items()
        }
        first = next(iter(self.cells.values()))
        self.observation_space, self.action_space = first.observation_space, first.action_space
        self.channel_names = first.channel_names
        self.control_dt = first.control_dt
        self.render_mode = first.render_mode
        self.metadata = first.metadata
        self.levels = {t: min(spec.start_level, spec.level_count(t) - 1) for t in spec.terrains}
        self._probabilities = np.array([spec.weights[t] for t in spec.terrains])
        self._probabilities = self._probabilities / self._probabilities.sum()
        self._started: set[tuple[str, int]] = set()
        self._active: tuple[str, int] | None = None
        self._episodes = 0
        self._last: tuple[float, bool] | None = None  # (distance, fell) of the open episode

    @property
    def terrain_name(self) -> str | None:
        """The terrain of the current episode."""
        return None if self._active is None else self._active[0]

    @property
    def mean_level(self) -> float:
        """The mean level over the terrains that have levels (NaN when none has)."""
        ranked = [self.levels[t] for t in self.curriculum.terrains if t in DIFFICULTY]
        return float(np.mean(ranked)) if ranked else float("nan")

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        spec = self.curriculum
        if self._last is not None and not spec.evaluate:
            terrain, level = self._active
            self.levels[terrain] = spec.next_level(terrain, level, *self._last)
        if spec.evaluate:
            terrain = spec.terrains[self._episodes % len(spec.terrains)]
            level = 0
        else:
            terrain = spec.terrains[
                int(self.np_random.choice(len(spec.terrains), p=self._probabilities))
            ]
            level = self.levels[terrain]
        self._episodes += 1
        self._active = (terrain, level)
        cell = self.cells[self._active]
        options = dict(options or {})
        if spec.start_yaw and not spec.evaluate:
            options.setdefault("start_yaw", float(self.np_random.uniform(-1, 1) * spec.start_yaw))
        if spec.start_x and not spec.evaluate:
            options.setdefault("start_x", float(self.np_random.uniform(0.0, spec.start_x)))
        # a cell is seeded once, from this env's generator: its rough heightfield is then
        # fixed and its noise stream goes on from episode to episode
        cell_seed = None
        if self._active not in self._started or seed is not None:
            cell_seed = int(self.np_random.integers(2**31 - 1))
            self._started.add(self._active)
        obs, info = cell.reset(seed=cell_seed, options=options)
        self._last = (0.0, False)
        return obs, self._label(info)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._active is None:
            raise RuntimeError("call reset() before step()")
        obs, reward, terminated, truncated, info = self.cells[self._active].step(action)
        self._last = (float(info["x_progress"]), bool(info["fell"]))
        return obs, reward, terminated, truncated, self._label(info)

    def _label(self, info: dict[str, Any]) -> dict[str, Any]:
        info["terrain_name"], info["terrain_level"] = terrain, level = self._active
        if "privileged" in info:  # the cell knows its terrain, not its level
            top = self.curriculum.level_count(terrain) - 1
            info["privileged"][PRIVILEGED_LEVEL] = level / top if top else 0.0
        return info

    # ----- checkpoints: the levels and every generator, so that a resume goes on exactly
    def resume_state(self) -> dict[str, Any]:
        """What a checkpoint keeps of the curriculum (levels, episode count, generators)."""
        return {
            "rng": self.np_random.bit_generator.state,
            "levels": dict(self.levels),
            "episodes": self._episodes,
            "started": sorted(self._started),
            "cells": {
                f"{t}:{lv}": c.np_random.bit_generator.state for (t, lv), c in self.cells.items()
            },
        }

    def load_resume_state(self, state: Mapping[str, Any]) -> None:
        """Continue from :meth:`resume_state` (call after a first, seeded reset)."""
        self.np_random.bit_generator.state = state["rng"]
        self.levels = {t: int(state["levels"].get(t, 0)) for t in self.curriculum.terrains}
        self._episodes = int(state["episodes"])
        self._started = {(str(t), int(lv)) for t, lv in state["started"]}
        for key, rng in state["cells"].items():
            t, lv = key.rsplit(":", 1)
            if (t, int(lv)) in self.cells:
                self.cells[(t, int(lv))].np_random.bit_generator.state = rng
        self._last = None

    def render(self) -> np.ndarray | None:
        return None if self._active is None else self.cells[self._active].render()

    def close(self) -> None:
        for cell in self.cells.values():
            cell.close()


def curriculum_cells(
    spec: CurriculumSpec, laikago: Mapping[str, Any]
) -> dict[tuple[str, int], dict[str, float]]:
    """Every (terrain, level) cell of ``spec`` and its terrain parameters (the evaluation
    version has one cell a terrain, at the terrain's defaults)."""
    given = sorted({"terrain_params", "terrain_seed"} & set(laikago))
    if given:
        raise ValueError(f"the curriculum sets the terrains itself; {given} cannot be given")
    cells = {}
    for t in spec.terrains:
        for level in range(1 if spec.evaluate else spec.level_count(t)):
            cells[(t, level)] = {} if spec.evaluate else spec.terrain_params(t, level)
    return cells


def check_laikago_options(terrain: str = "flat", curriculum: Any = None, **options: Any) -> None:
    """Check the keywords of :func:`make_laikago` without building an environment: one
    ValueError naming the bad option, as the environment itself would raise."""
    if terrain != CURRICULUM:
        LaikagoOptions.from_kwargs(terrain, **options)
        return
    cells = curriculum_cells(CurriculumSpec.from_mapping(curriculum), options)
    for (t, _), params in cells.items():
        LaikagoOptions.from_kwargs(t, terrain_params=params, **options)


def make_laikago(terrain: str = "flat", curriculum: Any = None, **options: Any) -> gym.Env:
    """The environment ``htssac/Laikago-v0`` makes (module docstring)."""
    if terrain == CURRICULUM:
        return TerrainCurriculumEnv(curriculum, **options)
    return LaikagoEnv(terrain, **options)
