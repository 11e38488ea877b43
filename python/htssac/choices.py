"""The small vocabularies that several layers name: algorithms, input networks, precisions,
critics, checkpoints.

Torch-free, so that the configuration and the command line can check a value without
importing the agents.
"""

from __future__ import annotations

ALGOS: tuple[str, ...] = ("sac", "td-sac", "hts-sac", "td3", "ddpg", "ppo")
"""Algorithms ``htssac train --algo`` knows; the first three are SAC with another layout."""

SAC_FAMILY: tuple[str, ...] = ("sac", "td-sac", "hts-sac")
"""The algorithms that train :class:`htssac.agents.SAC`."""

ENCODERS: tuple[str, ...] = ("flat", "grouped")
"""HTS-SAC input networks (:func:`htssac.agents.make_encoder`)."""

PRECISIONS: tuple[str, ...] = ("fp32", "bf16")
"""Precisions of the off-policy updates (``bf16``: autocast products)."""

CRITICS: tuple[str, ...] = ("standard", "droq", "crossq")
"""SAC critics (:class:`htssac.agents.SAC`): twin MLPs with target networks; DroQ's
(dropout and layer norm, target networks); CrossQ's (batch renormalisation, no target
networks)."""

TERRAIN_NAMES: tuple[str, ...] = ("flat", "slope", "stairs", "rough")
"""The Laikago's terrains (:mod:`htssac.envs.terrain`), in the order reports list them."""

CURRICULUM = "curriculum"
"""The training terrain that is all of them: a mixture with a difficulty curriculum
(:mod:`htssac.envs.curriculum`).  Evaluation runs on the terrains themselves."""

TRAINING_TERRAINS: tuple[str, ...] = (*TERRAIN_NAMES, CURRICULUM)
"""What a run can train on."""

CHECKPOINT_CHOICES: tuple[str, ...] = ("latest", "best", "confirmed")
"""The checkpoints a policy loads from: the last one, the best evaluated epoch's, or the
epoch that ``htssac confirm`` chose on validation runs."""

STORED = "stored"
"""One more source of a policy: the actor a run's last evaluation ran (``eval/policy.pt``),
what a results store keeps of a run's weights."""
