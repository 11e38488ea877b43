"""The estimators: KSG mutual information, its conditional form, the four conditions'
tables one at a time, and permutation tests (all in nats, computed in Rust)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import _knnmi
from .arguments import (
    as_2d,
    channels_and_reward,
    check_algorithm,
    check_int,
    check_k,
    check_seed,
    check_threads,
    episode_ids,
)


def mutual_info(
    x: Any,
    y: Any,
    k: int = 3,
    algorithm: int = 1,
    normalize: bool = True,
    threads: int | None = None,
) -> float:
    """KSG estimate of I(X; Y) in nats.

    Args:
        x, y: 1-D arrays (one variable) or 2-D arrays (samples × variables), equal rows.
        k: neighbours (≥ 1).
        algorithm: KSG algorithm 1 (default; Gao et al.'s rule for tied values) or 2,
            which has no tie rule and raises ``ValueError`` for a variable with more than
            N/1000 rows each equal to more than k other rows (every function here does
            the same).
        normalize: standardise each column first (a constant column gives 0).
        threads: worker threads (default: all cores).
    """
    x2, y2 = as_2d(x, "x"), as_2d(y, "y")
    if x2.shape[0] != y2.shape[0]:
        raise ValueError(f"x has {x2.shape[0]} rows but y has {y2.shape[0]}")
    return _knnmi.mutual_info(
        x2, y2, check_k(k), check_algorithm(algorithm), bool(normalize), check_threads(threads)
    )


def conditional_mutual_info(
    x: Any, y: Any, z: Any, k: int = 3, normalize: bool = True, threads: int | None = None
) -> float:
    """I(X; Y | Z) in nats (Frenzel–Pompe KSG form)."""
    x2, y2, z2 = as_2d(x, "x"), as_2d(y, "y"), as_2d(z, "z")
    for name, a in (("y", y2), ("z", z2)):
        if a.shape[0] != x2.shape[0]:
            raise ValueError(f"x has {x2.shape[0]} rows but {name} has {a.shape[0]}")
    return _knnmi.conditional_mutual_info(
        x2, y2, z2, check_k(k), bool(normalize), check_threads(threads)
    )


def relevance(
    X: Any, r: Any, k: int = 3, algorithm: int = 1, threads: int | None = None
) -> np.ndarray:
    """Condition (a): I(X_i; R) for every column i of X, shape (d,)."""
    x2, r1 = channels_and_reward(X, r)
    return _knnmi.relevance(
        x2, r1, check_k(k), check_algorithm(algorithm), True, check_threads(threads)
    )


def change_rate(
    X: Any,
    r: Any,
    reference: int | None = None,
    k: int = 3,
    algorithm: int = 1,
    threads: int | None = None,
) -> np.ndarray:
    """Condition (b): ΔI_j = I({X_ref, X_j}; R) − I(X_ref; R), shape (d,).

    ``reference`` defaults to the most relevant column; its own entry is 0.
    """
    x2, r1 = channels_and_reward(X, r)
    if reference is not None and not 0 <= int(reference) < x2.shape[1]:
        raise ValueError(f"reference {reference} out of range for {x2.shape[1]} columns")
    _, values = _knnmi.change_rate(
        x2,
        r1,
        None if reference is None else int(reference),
        check_k(k),
        check_algorithm(algorithm),
        True,
        check_threads(threads),
    )
    return values


def delay_mi(
    X: Any,
    r: Any,
    max_delay: int,
    episode: Any = None,
    k: int = 3,
    algorithm: int = 1,
    threads: int | None = None,
) -> np.ndarray:
    """Condition (c): D[d, i] = I(X_{i, t−d}; R_t), shape (max_delay + 1, d).

    Pairs never cross an episode boundary (``episode``: one integer id per row, in time
    order).
    """
    x2, r1 = channels_and_reward(X, r)
    max_delay = check_int("max_delay", max_delay, 0)
    return _knnmi.delay_mi(
        x2,
        r1,
        max_delay,
        episode_ids(episode, x2.shape[0]),
        check_k(k),
        check_algorithm(algorithm),
        True,
        check_threads(threads),
    )


def redundancy(X: Any, k: int = 3, algorithm: int = 1, threads: int | None = None) -> np.ndarray:
    """Condition (d): I(X_i; X_j) for every pair, symmetric (d, d) with a NaN diagonal."""
    return _knnmi.redundancy(
        as_2d(X, "X"), check_k(k), check_algorithm(algorithm), True, check_threads(threads)
    )


@dataclass(frozen=True)
class PermutationResult:
    """A permutation test of one estimate."""

    estimate: float
    p_value: float
    null_quantiles: dict[float, float]
    null: np.ndarray


def permutation_test(
    x: Any,
    y: Any,
    episode: Any = None,
    permutations: int = 100,
    seed: int = 0,
    block_length: int = 1,
    k: int = 3,
    algorithm: int = 1,
    threads: int | None = None,
) -> PermutationResult:
    """Significance of I(X; Y) against surrogates with Y shuffled in blocks.

    Blocks of ``block_length`` consecutive samples never straddle an episode boundary;
    the p-value is (1 + #{null ≥ estimate}) / (1 + permutations).
    """
    x2, y2 = as_2d(x, "x"), as_2d(y, "y")
    if x2.shape[0] != y2.shape[0]:
        raise ValueError(f"x has {x2.shape[0]} rows but y has {y2.shape[0]}")
    est, p, quantiles, null = _knnmi.permutation_test(
        x2,
        y2,
        episode_ids(episode, x2.shape[0]),
        check_int("permutations", permutations, 1),
        check_seed(seed),
        check_int("block_length", block_length, 1),
        check_k(k),
        check_algorithm(algorithm),
        True,
        check_threads(threads),
    )
    return PermutationResult(est, p, dict(quantiles), null)
