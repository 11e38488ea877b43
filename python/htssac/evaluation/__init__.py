"""Evaluating trained policies on the four terrains (paper §4.2), by role:

* :mod:`.settings`: the default settings, their validation, the environment evaluated;
* :mod:`.summary`: per-episode metrics → per-terrain summary and tables (defines them);
* :mod:`.plots`: the figures;
* :mod:`.run`: evaluating a policy or a run folder (provenance, the stored actor) and a
  stored evaluation again;
* :mod:`.confirm`: scoring a run's best epochs again on validation runs.

The rollout each evaluation run is, and its per-run metrics, are :mod:`htssac.rollout`'s
(training's per-epoch evaluation runs it too); :class:`~htssac.rollout.Trace`, the run
length and walking speed are re-exported here as part of what an evaluation records.
"""

from __future__ import annotations

from htssac.rollout import EVAL_STEPS, WALK_SPEED, Trace

from .confirm import CONFIRM_EPISODES, CONFIRM_TOP, VALIDATION_SEED, confirm_run, ranked_epochs
from .plots import plot_trace
from .run import evaluate_policy, evaluate_run, recheck_run
from .settings import (
    EVAL_CHECKPOINT,
    EVAL_EPISODES,
    EVAL_TERRAINS,
    EnvFactory,
    TerrainParams,
    check_terrain_params,
    default_env_factory,
    evaluation_settings,
    harder_terrain_params,
    parse_terrains,
)
from .summary import (
    EPISODE_COLUMNS,
    MAX_WALKING_FALL_RATE,
    MIN_TRANSPORT_DISTANCE,
    RECHECK_DIGITS,
    SUMMARY_COLUMNS,
    method_walks,
    summarize,
    summary_differences,
)

__all__ = [
    "CONFIRM_EPISODES",
    "CONFIRM_TOP",
    "EPISODE_COLUMNS",
    "EVAL_CHECKPOINT",
    "EVAL_EPISODES",
    "EVAL_STEPS",
    "EVAL_TERRAINS",
    "MAX_WALKING_FALL_RATE",
    "MIN_TRANSPORT_DISTANCE",
    "RECHECK_DIGITS",
    "SUMMARY_COLUMNS",
    "VALIDATION_SEED",
    "WALK_SPEED",
    "EnvFactory",
    "TerrainParams",
    "Trace",
    "check_terrain_params",
    "confirm_run",
    "default_env_factory",
    "evaluate_policy",
    "evaluate_run",
    "evaluation_settings",
    "harder_terrain_params",
    "method_walks",
    "parse_terrains",
    "plot_trace",
    "ranked_epochs",
    "recheck_run",
    "summarize",
    "summary_differences",
]
