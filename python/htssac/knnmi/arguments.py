"""Argument conversion and checks of the knnmi wrappers: Python values → what the
extension takes (C-contiguous float64 tables, int64 episode ids, 64-bit integers).

The Rust core checks the values it understands (finite thresholds, increasing tiers,
enough samples); these checks are the ones only Python can make: dtypes, dimensions,
row counts, and integers that a plain ``int()`` would truncate or that overflow 64 bits.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import checks

INT_MAX = 2**63 - 1
"""What every integer argument of the extension holds (usize/u64)."""


def as_2d(a: Any, what: str) -> np.ndarray:
    """``a`` as a C-contiguous float64 table (samples × variables); 1-D is one variable.

    Non-numeric, complex, empty or more than 2-D input raises ``ValueError`` naming
    ``what``.
    """
    arr = np.asarray(a)
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.bool_)
    ):
        raise ValueError(f"{what} must be numeric, got dtype {arr.dtype}")
    if np.iscomplexobj(arr):
        raise ValueError(f"{what} must be real, got a complex array")
    if arr.ndim == 1:
        arr = arr[:, None]
    elif arr.ndim != 2:
        raise ValueError(f"{what} must be 1-D or 2-D (samples × variables), got {arr.ndim}-D")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"{what} is empty (shape {arr.shape})")
    return np.ascontiguousarray(arr, dtype=np.float64)


def as_1d(a: Any, what: str) -> np.ndarray:
    """``a`` as one variable: a contiguous float64 vector (checked like :func:`as_2d`)."""
    arr = as_2d(a, what)
    if arr.shape[1] != 1:
        raise ValueError(f"{what} must be one variable (1-D), got shape {np.shape(a)}")
    return np.ascontiguousarray(arr[:, 0])


def channels_and_reward(X: Any, r: Any) -> tuple[np.ndarray, np.ndarray]:
    """Channels ``X`` (N × d) and reward ``r`` (N) as the conditions take them."""
    x2, r1 = as_2d(X, "X"), as_1d(r, "r")
    if x2.shape[0] != r1.shape[0]:
        raise ValueError(f"X has {x2.shape[0]} rows but r has {r1.shape[0]}")
    return x2, r1


def episode_ids(episode: Any, n: int) -> np.ndarray | None:
    """One int64 episode id per row (``None`` stays ``None``); whole-valued floats are
    accepted, anything else that is not an integer of 64 bits raises ``ValueError``."""
    if episode is None:
        return None
    arr = np.asarray(episode)
    if arr.ndim != 1:
        raise ValueError(f"episode must be 1-D, got shape {arr.shape}")
    if len(arr) != n:
        raise ValueError(f"episode has {len(arr)} rows, expected {n}")
    integral = np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.bool_)
    if not integral:
        if not np.issubdtype(arr.dtype, np.floating):
            raise ValueError(f"episode ids must be integers, got dtype {arr.dtype}")
        # a float id beyond int64 would be cast to garbage, not refused
        if not np.all(np.isfinite(arr)) or not np.all(arr == np.round(arr)):
            raise ValueError("episode ids must be integers")
        if np.any(arr >= 2.0**63) or np.any(arr < -(2.0**63)):
            raise ValueError("episode ids must fit in 64 bits")
    elif arr.dtype == np.uint64 and np.any(arr > INT_MAX):
        raise ValueError("episode ids must fit in 64 bits")
    return np.ascontiguousarray(arr, dtype=np.int64)


def check_int(name: str, value: Any, minimum: int, maximum: int = INT_MAX) -> int:
    """:func:`htssac.checks.integer` within what the extension's integers hold: ``int(1.5)``
    would silently truncate, and a value beyond 64 bits would surface as the extension's
    OverflowError."""
    return checks.integer(name, value, minimum, maximum)


def check_seed(seed: Any) -> int:
    """A seed as the extension takes it (a u64)."""
    return check_int("seed", seed, 0, 2**64 - 1)


def check_k(k: Any) -> int:
    """The number of neighbours (≥ 1)."""
    return check_int("k", k, 1)


def check_algorithm(algorithm: Any) -> int:
    """The KSG algorithm: 1 or 2."""
    if algorithm not in (1, 2):
        raise ValueError(f"algorithm must be 1 or 2, got {algorithm!r}")
    return int(algorithm)


def check_threads(threads: Any) -> int | None:
    """Worker threads (≥ 1), or ``None`` for all cores."""
    return None if threads is None else check_int("threads", threads, 1)


def tier_list(tiers: Sequence[int]) -> list[int]:
    """History tiers as the extension takes them (whole numbers ≥ 1; the rule checks that
    they increase)."""
    return [check_int("tiers entry", t, 1) for t in tiers]


def float_table(a: Any, ndim: int, what: str) -> np.ndarray:
    """A stored table (any numbers, NaN allowed) as a contiguous float64 array of
    ``ndim`` dimensions."""
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a numeric table") from None
    if arr.ndim != ndim:
        raise ValueError(f"{what} must be {ndim}-D, got shape {arr.shape}")
    return np.ascontiguousarray(arr)


def nan_matrix(a: Any) -> np.ndarray:
    """A float matrix with None (JSON null) as NaN."""
    return np.array([[np.nan if v is None else float(v) for v in row] for row in a], dtype=float)
