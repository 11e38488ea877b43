"""The four terrains: flat, slope (uphill then downhill), stair waves, rough heightfield.

The robot spawns at x = y = 0 and walks along +x.  Every terrain lies on a ground plane
at z = 0 and knows its own height :meth:`Terrain.height` (used to spawn the robot above
the local terrain and for the fall rule).  Slopes and stairs are static boxes (exact flat
faces and sharp step edges); rough ground is a seeded ``GEOM_HEIGHTFIELD``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import pybullet
import pybullet_data

from htssac.checks import integer, number
from htssac.choices import TERRAIN_NAMES

_FRICTION = 1.0
_COLOR_A = (0.55, 0.5, 0.45, 1.0)
_COLOR_B = (0.45, 0.55, 0.5, 1.0)


def _positive(name: str, value: Any, *, allow_zero: bool = False) -> float:
    return number(f"terrain parameter {name}", value, 0.0, strict=not allow_zero)


@dataclass
class Terrain:
    """Base class: a ground plane at z = 0 (the flat terrain)."""

    name: str = field(default="flat", init=False)
    needs_seed: bool = field(default=False, init=False)
    """Whether the shape depends on a random seed (rebuilt when the seed changes)."""
    width: float = 6.0
    """Extent in y (m) of the shaped part of the terrain."""

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.init and f.type == "int":  # counts (stair steps, waves)
                setattr(
                    self, f.name, integer(f"terrain parameter {f.name}", getattr(self, f.name), 1)
                )
            elif f.init:
                setattr(self, f.name, _positive(f.name, getattr(self, f.name)))

    @classmethod
    def parameter_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls) if f.init)

    def build(self, client: Any, rng: np.random.Generator | None) -> list[int]:
        """Create the terrain's bodies in ``client``; returns their ids."""
        # A GEOM_PLANE collides faster than plane.urdf's 200 m box (~20% per physics step
        # for the Laikago's convex meshes); plane.urdf's checker mesh is only its visual.
        client.setAdditionalSearchPath(pybullet_data.getDataPath())
        col = client.createCollisionShape(pybullet.GEOM_PLANE)
        vis = client.createVisualShape(pybullet.GEOM_MESH, fileName="plane100.obj")
        plane = client.createMultiBody(0.0, col, vis)
        client.changeDynamics(plane, -1, lateralFriction=_FRICTION)
        return [plane]

    def height(self, x: float, y: float) -> float:
        """Terrain surface height (m) at ``(x, y)``."""
        return 0.0

    def max_height(self, x0: float, x1: float, y0: float, y1: float) -> float:
        """Highest surface point over the rectangle (sampled every 2 cm)."""
        xs = np.linspace(x0, x1, max(2, int((x1 - x0) / 0.02) + 1))
        ys = np.linspace(y0, y1, max(2, int((y1 - y0) / 0.02) + 1))
        return max(self.height(float(x), float(y)) for x in xs for y in ys)


def _box(
    client: Any,
    center: tuple[float, float, float],
    half: tuple[float, float, float],
    pitch: float = 0.0,
    color: tuple[float, float, float, float] = _COLOR_A,
) -> int:
    col = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
    vis = client.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=color)
    orn = client.getQuaternionFromEuler((0.0, pitch, 0.0))
    body = client.createMultiBody(0.0, col, vis, basePosition=center, baseOrientation=orn)
    client.changeDynamics(body, -1, lateralFriction=_FRICTION)
    return body


@dataclass
class SlopeTerrain(Terrain):
    """Flat run-up, an uphill ramp, a plateau, a downhill ramp, then flat ground.

    The uphill ramp rises at ``slope_deg`` over ``up_length`` (horizontal metres); the
    downhill ramp descends the same height over ``down_length``.
    """

    slope_deg: float = 10.0
    start_length: float = 1.5
    up_length: float = 3.0
    top_length: float = 1.0
    down_length: float = 3.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.slope_deg >= 45.0:
            raise ValueError(f"slope_deg must be in (0, 45), got {self.slope_deg}")
        self.name = "slope"
        self._x = np.cumsum([self.start_length, self.up_length, self.top_length, self.down_length])
        self.top_height = self.up_length * math.tan(math.radians(self.slope_deg))

    def build(self, client: Any, rng: np.random.Generator | None) -> list[int]:
        bodies = super().build(client, rng)
        x0, x1, x2, x3 = (float(v) for v in self._x)
        h, hw, t = self.top_height, self.width / 2, 0.2
        for xa, xb, za, zb in ((x0, x1, 0.0, h), (x2, x3, h, 0.0)):
            angle = math.atan2(zb - za, xb - xa)
            length = math.hypot(xb - xa, zb - za)
            # Rotation about y by -angle tilts the box's x axis up the ramp; its top face
            # then passes through both ends of the ramp's surface line.
            normal = (-math.sin(angle), 0.0, math.cos(angle))
            mid = ((xa + xb) / 2, 0.0, (za + zb) / 2)
            center = tuple(m - t / 2 * n for m, n in zip(mid, normal, strict=True))
            bodies.append(_box(client, center, (length / 2, hw, t / 2), pitch=-angle))
        bodies.append(
            _box(client, ((x1 + x2) / 2, 0.0, h / 2), ((x2 - x1) / 2, hw, h / 2), 0.0, _COLOR_B)
        )
        return bodies

    def height(self, x: float, y: float) -> float:
        if abs(y) > self.width / 2:
            return 0.0
        x0, x1, x2, x3 = self._x
        h = self.top_height
        if x <= x0 or x >= x3:
            return 0.0
        if x < x1:
            return h * (x - x0) / (x1 - x0)
        if x <= x2:
            return h
        return h * (x3 - x) / (x3 - x2)


@dataclass
class StairsTerrain(Terrain):
    """Stair waves: ``waves`` times (``steps`` steps up, a landing, ``steps`` steps down,
    flat ``gap_length``), starting ``start_length`` ahead of the robot."""

    step_height: float = 0.04
    step_length: float = 0.3
    steps: int = 4
    top_length: float = 0.6
    waves: int = 2
    start_length: float = 1.5
    gap_length: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        self.name = "stairs"
        # Piecewise-constant profile: (x_start, x_end, height) of every raised section.
        sections: list[tuple[float, float, float]] = []
        x = self.start_length
        for _ in range(self.waves):
            for k in range(1, self.steps + 1):
                sections.append((x, x + self.step_length, k * self.step_height))
                x += self.step_length
            sections.append((x, x + self.top_length, (self.steps + 1) * self.step_height))
            x += self.top_length
            for k in range(self.steps, 0, -1):
                sections.append((x, x + self.step_length, k * self.step_height))
                x += self.step_length
            x += self.gap_length
        self.sections = sections
        self._starts = np.array([s[0] for s in sections])

    def build(self, client: Any, rng: np.random.Generator | None) -> list[int]:
        bodies = super().build(client, rng)
        hw = self.width / 2
        for i, (xa, xb, h) in enumerate(self.sections):
            color = _COLOR_A if i % 2 == 0 else _COLOR_B
            bodies.append(
                _box(client, ((xa + xb) / 2, 0.0, h / 2), ((xb - xa) / 2, hw, h / 2), 0.0, color)
            )
        return bodies

    def height(self, x: float, y: float) -> float:
        if abs(y) > self.width / 2:
            return 0.0
        i = int(np.searchsorted(self._starts, x, side="right")) - 1
        if i < 0:
            return 0.0
        xa, xb, h = self.sections[i]
        return h if x < xb else 0.0


@dataclass
class RoughTerrain(Terrain):
    """Seeded random heightfield ("real land"): smoothed uniform noise in
    ``[0, amplitude]`` on a ``resolution`` grid over ``x ∈ [-x_behind, length]``.

    A small pad under the spawn footprint is levelled so that the robot starts resting on
    all four feet.
    """

    needs_seed: bool = field(default=True, init=False)
    amplitude: float = 0.05
    resolution: float = 0.1
    length: float = 25.0
    x_behind: float = 3.0
    smoothing: float = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        self.smoothing = int(self.smoothing)
        self.name = "rough"
        self.nx = int(round((self.length + self.x_behind) / self.resolution)) + 1
        self.ny = int(round(self.width / self.resolution)) + 1
        self.heights = np.zeros((self.nx, self.ny))

    def generate(self, rng: np.random.Generator) -> np.ndarray:
        """The (nx, ny) height grid for ``rng``; row i is x = -x_behind + i·resolution."""
        h = rng.uniform(0.0, 1.0, size=(self.nx, self.ny))
        for _ in range(self.smoothing):
            # 3×3 box filter with edge padding: removes single-cell spikes that a foot
            # would catch on, while keeping the ground uneven at the scale of a step.
            p = np.pad(h, 1, mode="edge")
            h = sum(p[i : i + self.nx, j : j + self.ny] for i in range(3) for j in range(3)) / 9.0
        lo, hi = h.min(), h.max()
        h = (h - lo) / max(hi - lo, 1e-12) * self.amplitude
        xs = -self.x_behind + np.arange(self.nx) * self.resolution
        ys = -self.width / 2 + np.arange(self.ny) * self.resolution
        pad = (np.abs(xs + 0.08)[:, None] <= 0.45) & (np.abs(ys)[None, :] <= 0.3)
        h[pad] = self.amplitude / 2
        return h

    def build(self, client: Any, rng: np.random.Generator | None) -> list[int]:
        bodies = super().build(client, rng)
        if rng is None:
            raise ValueError("the rough terrain needs a random generator")
        self.heights = self.generate(rng)
        # Heightfield data: x varies fastest (rows = x), matching meshScale (dx, dy, 1).
        data = self.heights.T.reshape(-1)
        col = client.createCollisionShape(
            pybullet.GEOM_HEIGHTFIELD,
            meshScale=(self.resolution, self.resolution, 1.0),
            heightfieldData=data.tolist(),
            numHeightfieldRows=self.nx,
            numHeightfieldColumns=self.ny,
        )
        # Bullet centres the field on the body origin, in z at the middle of its range.
        center = (
            -self.x_behind + (self.nx - 1) * self.resolution / 2,
            -self.width / 2 + (self.ny - 1) * self.resolution / 2,
            (self.heights.min() + self.heights.max()) / 2,
        )
        body = client.createMultiBody(0.0, col, basePosition=center)
        client.changeDynamics(body, -1, lateralFriction=_FRICTION)
        client.changeVisualShape(body, -1, rgbaColor=_COLOR_A)
        bodies.append(body)
        return bodies

    def height(self, x: float, y: float) -> float:
        u = (x + self.x_behind) / self.resolution
        v = (y + self.width / 2) / self.resolution
        if not (0.0 <= u <= self.nx - 1 and 0.0 <= v <= self.ny - 1):
            return 0.0
        i, j = min(int(u), self.nx - 2), min(int(v), self.ny - 2)
        fu, fv = u - i, v - j
        h = self.heights
        return float(
            (1 - fu) * (1 - fv) * h[i, j]
            + fu * (1 - fv) * h[i + 1, j]
            + (1 - fu) * fv * h[i, j + 1]
            + fu * fv * h[i + 1, j + 1]
        )


TERRAINS: dict[str, type[Terrain]] = {
    "flat": Terrain,
    "slope": SlopeTerrain,
    "stairs": StairsTerrain,
    "rough": RoughTerrain,
}


def make_terrain(name: str, params: Mapping[str, Any] | None = None) -> Terrain:
    """The terrain ``name`` with parameters ``params``; ValueError on unknown names."""
    if name not in TERRAINS:
        raise ValueError(f"unknown terrain {name!r}; valid terrains: {list(TERRAIN_NAMES)}")
    cls = TERRAINS[name]
    params = dict(params or {})
    valid = cls.parameter_names()
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise ValueError(
            f"unknown parameters {unknown} for terrain {name!r}; valid parameters: {list(valid)}"
        )
    return cls(**params)
