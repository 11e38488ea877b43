"""An animation of a trained policy crossing the terrains, one after the other.

The frames of one deterministic run per terrain (the evaluation's rollout, episode seed
0), each captioned with the terrain, the time and the distance so far, written as one
GIF or MP4 (:func:`htssac.envs.render.write_rollout`).  A stored run is animated from
the actor its evaluation ran (``eval/policy.pt``), so a fresh clone can draw it.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .checks import positive_int
from .evaluation import default_env_factory, parse_terrains
from .rollout import EVAL_STEPS, rollout


def caption(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` with ``text`` on a dark band along its top edge (Pillow's default font)."""
    from PIL import Image, ImageDraw

    image = Image.fromarray(np.asarray(frame, dtype=np.uint8))
    draw = ImageDraw.Draw(image)
    draw.rectangle((0, 0, image.width, 16), fill=(20, 20, 20))
    draw.text((4, 2), text, fill=(255, 255, 255))
    return np.asarray(image)


def crossing_frames(
    policy: Callable[[np.ndarray], Any],
    terrains: Sequence[str] | str | None = "all",
    steps: int = EVAL_STEPS,
    every: int = 5,
    env_factory: Callable[[str, bool], Any] | None = None,
) -> tuple[list[np.ndarray], list[dict[str, Any]], float]:
    """Captioned frames of one run per terrain, in turn, each run's metrics, and the
    control step (s) of the environment."""
    steps, every = positive_int("animation steps", steps), positive_int("frame interval", every)
    factory = env_factory or default_env_factory(policy, steps)
    frames: list[np.ndarray] = []
    runs, dt = [], 0.01
    for terrain in parse_terrains(terrains):
        env = factory(terrain, True)
        try:
            trace = rollout(env, policy, steps, terrain, 0, 0, every)
        finally:
            env.close()
        x0 = trace.position[0, 0]
        for i, frame in enumerate(trace.frames or []):
            step = min(i * every, trace.survived)
            x = trace.position[step, 0] - x0
            text = f"{terrain}  t = {step * trace.dt:4.1f} s  x = {x:5.2f} m"
            if trace.fell and step == trace.survived:
                text += "  fell"
            frames.append(caption(frame, text))
        runs.append(trace.metrics())
        dt = trace.dt
    return frames, runs, dt


def animate_run(
    run_dir: str | os.PathLike[str],
    out: str | os.PathLike[str],
    terrains: Sequence[str] | str | None = "all",
    steps: int = EVAL_STEPS,
    every: int = 5,
    checkpoint: str | None = None,
) -> list[dict[str, Any]]:
    """Animate the policy of ``run_dir`` (``checkpoint``; default: the stored actor of a
    stored run, else the best epoch's) crossing ``terrains`` into ``out`` (.gif or .mp4,
    written atomically); returns each terrain's run metrics."""
    from htssac.choices import STORED
    from htssac.envs.render import write_rollout
    from htssac.training.policy import load_policy
    from htssac.training.run_folder import CHECKPOINT_DIR

    run, out = Path(run_dir), Path(out)
    if out.suffix.lower() not in (".gif", ".mp4"):
        raise ValueError(f"the animation is written as .gif or .mp4, not {out.name!r}")
    if checkpoint is None:
        checkpoint = "best" if (run / CHECKPOINT_DIR).is_dir() else STORED
    policy = load_policy(run, checkpoint=checkpoint)
    frames, runs, dt = crossing_frames(policy, terrains, steps, every)
    fps = max(1, int(round(1.0 / (dt * every))))  # real time
    tmp = out.with_name(f".{out.stem}.tmp{out.suffix}")
    write_rollout(frames, tmp, fps=fps)
    os.replace(tmp, out)
    return runs
