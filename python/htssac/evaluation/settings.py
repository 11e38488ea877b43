"""How a policy is evaluated: the default settings, their validation, and the environment
an evaluation run acts in (:func:`default_env_factory`)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from htssac import ENV_ID
from htssac.checks import positive_int
from htssac.choices import CHECKPOINT_CHOICES, TERRAIN_NAMES, TRAINING_TERRAINS
from htssac.rollout import EVAL_STEPS
from htssac.training.config import is_laikago_env

EVAL_TERRAINS = "all"
"""The terrains evaluated unless told otherwise (:func:`parse_terrains`: all four)."""

EVAL_EPISODES = 1
"""Evaluation runs per terrain unless told otherwise."""

EVAL_CHECKPOINT = "latest"
"""The checkpoint evaluated unless told otherwise (:data:`htssac.choices.CHECKPOINT_CHOICES`)."""


def parse_terrains(spec: str | Sequence[str] | None, training: bool = False) -> list[str]:
    """``"all"`` / ``None`` → the four terrains; ``"flat,slope"`` → those (validated).

    ``training``: terrains to train on, where ``"curriculum"`` (all four in a mixture)
    is one more."""
    valid = TRAINING_TERRAINS if training else TERRAIN_NAMES
    if spec is not None and not isinstance(spec, str):
        if not isinstance(spec, Sequence) or not all(isinstance(t, str) for t in spec):
            raise ValueError(f"terrains must be a comma list or a list of names, got {spec!r}")
    if spec is None or spec == "all" or (not isinstance(spec, str) and list(spec) == ["all"]):
        return list(TERRAIN_NAMES)
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    out = [t.strip() for t in items if t.strip()]
    bad = [t for t in out if t not in valid]
    if bad:
        raise ValueError(f"unknown terrain(s) {bad}; valid: all or {list(valid)}")
    if not out:
        raise ValueError("no terrain given")
    return list(dict.fromkeys(out))


def evaluation_settings(
    terrains: str | Sequence[str] | None = EVAL_TERRAINS,
    steps: Any = EVAL_STEPS,
    episodes: Any = EVAL_EPISODES,
    checkpoint: Any = EVAL_CHECKPOINT,
    *,
    prefix: str = "evaluation ",
    **unknown: Any,
) -> dict[str, Any]:
    """How each finished run of a sweep or campaign is evaluated: the validated keyword
    arguments of :func:`htssac.evaluation.evaluate_run`, defaults filled in, in the form
    that ``eval.json`` records them (so that a results store can tell whether a stored run
    matches).

    Errors name a setting as ``prefix + name`` (a campaign file: ``eval_steps``)."""
    if unknown:
        raise ValueError(
            f"unknown {prefix}setting(s) {sorted(unknown)}; "
            "expected terrains, steps, episodes, checkpoint"
        )
    if checkpoint not in CHECKPOINT_CHOICES:
        raise ValueError(
            f"{prefix}checkpoint must be one of {list(CHECKPOINT_CHOICES)}, got {checkpoint!r}"
        )
    try:
        terrain_list = parse_terrains(terrains)
    except ValueError as exc:
        raise ValueError(f"{prefix}terrains: {exc}") from None
    return {
        "terrains": terrain_list,
        "steps": positive_int(f"{prefix}steps", steps),
        "episodes": positive_int(f"{prefix}episodes", episodes),
        "checkpoint": str(checkpoint),
    }


TerrainParams = Mapping[str, Mapping[str, Any]]
"""Per terrain, the terrain parameters an evaluation sets (``{"slope": {"slope_deg": 15}}``);
a terrain left out keeps its evaluation size."""


def harder_terrain_params() -> dict[str, dict[str, float]]:
    """The harder terrains the project reports for the record: slope 15°, steps 7 cm, rough
    8 cm, i.e. the curriculum's top level (:data:`htssac.envs.curriculum.DIFFICULTY`, their
    one owner); flat has none."""
    from htssac.envs.curriculum import DIFFICULTY  # the simulator loads only on demand

    return {terrain: {name: top} for terrain, (name, top) in DIFFICULTY.items()}


def check_terrain_params(value: Any) -> dict[str, dict[str, Any]]:
    """``value`` as :data:`TerrainParams` (a plain copy), or a ValueError naming the
    problem.  The parameter names and values are the environment's to check (it names
    the valid ones when it is made)."""
    if not isinstance(value, Mapping):
        raise ValueError(f"terrain_params must be a table of terrain -> parameters, got {value!r}")
    unknown = sorted(str(t) for t in value if t not in TERRAIN_NAMES)
    if unknown:
        raise ValueError(
            f"terrain_params: unknown terrain(s) {unknown}; valid: {list(TERRAIN_NAMES)}"
        )
    out = {}
    for terrain, params in value.items():
        if not isinstance(params, Mapping) or not all(isinstance(k, str) for k in params):
            raise ValueError(
                f"terrain_params[{terrain!r}] must be a table of parameter -> value, got {params!r}"
            )
        out[terrain] = dict(params)
    return out


EnvFactory = Callable[[str, bool], Any]
"""``(terrain, render) → env``: the environment an evaluation run acts in."""


def default_env_factory(
    policy: Any,
    steps: int,
    env_overrides: Mapping[str, Any] | None = None,
    terrain_params: TerrainParams | None = None,
) -> EnvFactory:
    """``(terrain, render) → env``: the policy's environment on ``terrain``, wrapped in
    the policy's history layout, with ``episode_steps = steps`` and that terrain's
    ``terrain_params`` (e.g. :func:`harder_terrain_params`).

    The evaluation is nominal: the training-only randomisation of the policy's
    environment (:data:`htssac.envs.options.RANDOMISATION_OPTIONS`: friction, added base
    mass, pushes) is left out; ``env_overrides`` may ask for it again (e.g.
    ``{"friction_range": (0.5, 0.5)}``).

    Raises ValueError for a policy of another environment (e.g. ``Pendulum-v1``): it has
    no terrains, speed or falls to measure; pass your own ``env_factory`` for that."""
    env_id = getattr(policy, "env_id", None) or ENV_ID
    if not is_laikago_env(env_id):
        raise ValueError(
            f"the policy was trained on {env_id!r}: this evaluation measures the Laikago "
            f"({ENV_ID}) on its terrains; pass env_factory= to evaluate another environment"
        )
    sizes = check_terrain_params(terrain_params or {})

    def make(terrain: str, render: bool) -> Any:
        # imported when an environment is made: gymnasium and the simulator load only then
        import gymnasium

        from htssac.envs import HistoryWrapper
        from htssac.envs.options import nominal_options

        kwargs = nominal_options(getattr(policy, "env_kwargs", None) or {})
        kwargs.update(env_overrides or {})
        kwargs.update(sizes.get(terrain, {}))
        kwargs["terrain"] = terrain
        kwargs["episode_steps"] = int(steps)
        if render:
            kwargs["render_mode"] = "rgb_array"
        else:
            kwargs.pop("render_mode", None)
        env = gymnasium.make(env_id, **kwargs)
        layout = getattr(policy, "layout", None)
        return HistoryWrapper(env, layout) if layout is not None else env

    return make
