"""The environments of a run: making them from the config, and seeding them once."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from htssac.choices import CURRICULUM

from .config import TrainConfig

EVAL_SEED_OFFSET = 1_000_003
"""The evaluation environment is seeded with ``seed + EVAL_SEED_OFFSET``."""


def make_env(config: TrainConfig, evaluation: bool = False) -> gym.Env:
    """``gymnasium.make(config.env_id, **config.env_kwargs)`` (Box observations and actions).

    ``evaluation``: the environment of training's per-epoch evaluation: nominal (no
    friction or mass randomisation, no pushes), and for a terrain curriculum its
    evaluation version (every terrain in turn, at its evaluation size, levels fixed:
    :mod:`htssac.envs.curriculum`).  A training environment of a ``privileged_critic``
    run carries the privileged vector (``privileged_obs``); the evaluation, which only
    the actor acts in, does not."""
    if config.is_laikago:
        import htssac.envs  # noqa: F401  (registers htssac/Laikago-v0)
    kwargs = config.env_kwargs
    if evaluation and config.is_laikago:
        from htssac.envs.options import nominal_options

        kwargs = nominal_options(kwargs)
        if config.terrain == CURRICULUM:
            kwargs["curriculum"] = {**(kwargs.get("curriculum") or {}), "evaluate": True}
    if config.privileged_critic and not evaluation:
        kwargs = {**kwargs, "privileged_obs": True}
    try:
        env = gym.make(config.env_id, **kwargs)
    except gym.error.Error as exc:
        raise ValueError(f"cannot make environment {config.env_id!r}: {exc}") from None
    except TypeError as exc:  # an env_options key the environment does not take
        raise ValueError(
            f"cannot make environment {config.env_id!r} with options {config.env_kwargs}: {exc}"
        ) from None
    if not isinstance(env.observation_space, gym.spaces.Box) or not isinstance(
        env.action_space, gym.spaces.Box
    ):
        raise ValueError(f"{config.env_id} needs Box observation and action spaces")
    return env


def episode_seed(seed: int, episode: int) -> int:
    """A reproducible reset seed per episode (so a resumed run needs no env RNG pickle)."""
    return int(np.random.SeedSequence([int(seed), int(episode)]).generate_state(1)[0])


def env_rng_state(env: gym.Env | None) -> dict | None:
    """The environment's own RNG state (``np_random``), for checkpoints; an environment
    with more state than that (a terrain curriculum's levels) gives its ``resume_state()``."""
    base = getattr(env, "unwrapped", None)
    if hasattr(base, "resume_state"):
        return {"resume_state": base.resume_state()}
    try:
        return base.np_random.bit_generator.state
    except AttributeError:
        return None


def start_env(env: gym.Env, seed: int, rng_state: dict | None = None) -> tuple[np.ndarray, dict]:
    """First reset of a run: seed once (gymnasium's convention), later resets unseeded.

    Reseeding every episode would be reproducible but costs a terrain rebuild on rough
    ground (~1.5 s per reset measured); on resume the same seed rebuilds the same world
    and the saved RNG state then continues the episode stream where the checkpoint was.
    """
    out = env.reset(seed=int(seed))
    if rng_state is not None:
        if "resume_state" in rng_state:
            env.unwrapped.load_resume_state(rng_state["resume_state"])
        else:
            env.unwrapped.np_random.bit_generator.state = rng_state
        out = env.reset()
    return out
