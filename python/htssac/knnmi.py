"""knnmi from Python: exact, fast KSG mutual information and HTS-SAC's four conditions.

NumPy in, NumPy out.  Inputs of any float (or integer/bool) dtype and any memory order
are accepted; 1-D arrays are one variable, 2-D arrays are samples × variables.  The
estimates run in Rust with the GIL released.  Invalid input raises ``ValueError``
naming the problem.  All values are in nats.

Example::

    >>> import numpy as np
    >>> from htssac import knnmi
    >>> x = np.random.default_rng(0).normal(size=5000)
    >>> y = x + np.random.default_rng(1).normal(size=5000)
    >>> round(knnmi.mutual_info(x, y), 1)   # closed form: 0.5·ln 2 ≈ 0.35
    0.3
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import _knnmi, checks
from .fileio import atomic_write_text, read_json_source, require_npz

__all__ = [
    "DEFAULT_THRESHOLDS",
    "THRESHOLD_KEYS",
    "Decision",
    "ReplayData",
    "Selection",
    "SelectionTables",
    "apply_thresholds",
    "change_rate",
    "cli_main",
    "conditional_mutual_info",
    "decide",
    "delay_mi",
    "load_replay",
    "mutual_info",
    "permutation_test",
    "redundancy",
    "relevance",
    "select",
    "threshold_values",
]

DEFAULT_THRESHOLDS: dict[str, float] = {
    "theta_a": 0.05,
    "theta_b": 0.0,
    "theta_c": 0.3,
    "theta_d": 1.0,
}
"""Default thresholds (nats): θ_c = 0.3 is the paper's; the others are documented choices."""

THRESHOLD_KEYS: tuple[str, ...] = ("theta_a", "theta_b", "theta_c", "theta_d")
"""The names of the four thresholds, in the order of conditions (a)–(d)."""


def threshold_values(
    given: Mapping[str, Any] | None, base: Mapping[str, float] = DEFAULT_THRESHOLDS
) -> dict[str, float]:
    """``base`` updated by ``given``, as floats in :data:`THRESHOLD_KEYS` order.

    A name outside :data:`THRESHOLD_KEYS` or a value that is not a number raises
    ``ValueError``; whether a value is usable (finite) is the rule's check (Rust).
    """
    given = dict(given or {})
    unknown = sorted(set(given) - set(THRESHOLD_KEYS))
    if unknown:
        raise ValueError(f"unknown thresholds {unknown}; valid: {list(THRESHOLD_KEYS)}")
    out = {key: float(base[key]) for key in THRESHOLD_KEYS if key in base}
    for key, v in given.items():
        try:
            out[key] = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"threshold {key} must be a number, got {v!r}") from None
    return {key: out[key] for key in THRESHOLD_KEYS if key in out}


def _as_2d(a: Any, what: str) -> np.ndarray:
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


def _as_1d(a: Any, what: str) -> np.ndarray:
    arr = _as_2d(a, what)
    if arr.shape[1] != 1:
        raise ValueError(f"{what} must be one variable (1-D), got shape {np.shape(a)}")
    return np.ascontiguousarray(arr[:, 0])


def _episode(episode: Any, n: int) -> np.ndarray | None:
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
    elif arr.dtype == np.uint64 and np.any(arr > _INT_MAX):
        raise ValueError("episode ids must fit in 64 bits")
    return np.ascontiguousarray(arr, dtype=np.int64)


_INT_MAX = 2**63 - 1  # what every integer argument of the extension holds (usize/u64)


def _check_int(name: str, value: Any, minimum: int, maximum: int = _INT_MAX) -> int:
    """:func:`htssac.checks.integer` within what the extension's integers hold: ``int(1.5)``
    would silently truncate, and a value beyond 64 bits would surface as the extension's
    OverflowError."""
    return checks.integer(name, value, minimum, maximum)


def _check_k(k: int) -> int:
    return _check_int("k", k, 1)


def _check_algorithm(algorithm: int) -> int:
    if algorithm not in (1, 2):
        raise ValueError(f"algorithm must be 1 or 2, got {algorithm!r}")
    return int(algorithm)


def _check_threads(threads: int | None) -> int | None:
    return None if threads is None else _check_int("threads", threads, 1)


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
    x2, y2 = _as_2d(x, "x"), _as_2d(y, "y")
    if x2.shape[0] != y2.shape[0]:
        raise ValueError(f"x has {x2.shape[0]} rows but y has {y2.shape[0]}")
    return _knnmi.mutual_info(
        x2, y2, _check_k(k), _check_algorithm(algorithm), bool(normalize), _check_threads(threads)
    )


def conditional_mutual_info(
    x: Any, y: Any, z: Any, k: int = 3, normalize: bool = True, threads: int | None = None
) -> float:
    """I(X; Y | Z) in nats (Frenzel–Pompe KSG form)."""
    x2, y2, z2 = _as_2d(x, "x"), _as_2d(y, "y"), _as_2d(z, "z")
    for name, a in (("y", y2), ("z", z2)):
        if a.shape[0] != x2.shape[0]:
            raise ValueError(f"x has {x2.shape[0]} rows but {name} has {a.shape[0]}")
    return _knnmi.conditional_mutual_info(
        x2, y2, z2, _check_k(k), bool(normalize), _check_threads(threads)
    )


def _xr(X: Any, r: Any) -> tuple[np.ndarray, np.ndarray]:
    x2, r1 = _as_2d(X, "X"), _as_1d(r, "r")
    if x2.shape[0] != r1.shape[0]:
        raise ValueError(f"X has {x2.shape[0]} rows but r has {r1.shape[0]}")
    return x2, r1


def relevance(
    X: Any, r: Any, k: int = 3, algorithm: int = 1, threads: int | None = None
) -> np.ndarray:
    """Condition (a): I(X_i; R) for every column i of X, shape (d,)."""
    x2, r1 = _xr(X, r)
    return _knnmi.relevance(
        x2, r1, _check_k(k), _check_algorithm(algorithm), True, _check_threads(threads)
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
    x2, r1 = _xr(X, r)
    if reference is not None and not 0 <= int(reference) < x2.shape[1]:
        raise ValueError(f"reference {reference} out of range for {x2.shape[1]} columns")
    _, values = _knnmi.change_rate(
        x2,
        r1,
        None if reference is None else int(reference),
        _check_k(k),
        _check_algorithm(algorithm),
        True,
        _check_threads(threads),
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
    x2, r1 = _xr(X, r)
    max_delay = _check_int("max_delay", max_delay, 0)
    return _knnmi.delay_mi(
        x2,
        r1,
        max_delay,
        _episode(episode, x2.shape[0]),
        _check_k(k),
        _check_algorithm(algorithm),
        True,
        _check_threads(threads),
    )


def redundancy(X: Any, k: int = 3, algorithm: int = 1, threads: int | None = None) -> np.ndarray:
    """Condition (d): I(X_i; X_j) for every pair, symmetric (d, d) with a NaN diagonal."""
    return _knnmi.redundancy(
        _as_2d(X, "X"), _check_k(k), _check_algorithm(algorithm), True, _check_threads(threads)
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
    x2, y2 = _as_2d(x, "x"), _as_2d(y, "y")
    if x2.shape[0] != y2.shape[0]:
        raise ValueError(f"x has {x2.shape[0]} rows but y has {y2.shape[0]}")
    est, p, quantiles, null = _knnmi.permutation_test(
        x2,
        y2,
        _episode(episode, x2.shape[0]),
        _check_int("permutations", permutations, 1),
        _check_int("seed", seed, 0, 2**64 - 1),
        _check_int("block_length", block_length, 1),
        _check_k(k),
        _check_algorithm(algorithm),
        True,
        _check_threads(threads),
    )
    return PermutationResult(est, p, dict(quantiles), null)


@dataclass
class Selection:
    """The outcome of :func:`select`: per-channel decisions and every MI table.

    ``history_lengths`` maps channel name → L (0 = dropped as redundant).  The JSON form
    (:meth:`to_json`) is also a history-layout file (:class:`htssac.HistoryLayout`).
    """

    channel_names: list[str]
    history_lengths: dict[str, int]
    key_channels: list[str]
    dropped_channels: list[str]
    redundant_with: dict[str, str]
    reference: str
    thresholds: dict[str, float]
    threshold_mode: str
    relevance: np.ndarray
    change_rate: np.ndarray
    delay_mi: np.ndarray
    redundancy: np.ndarray
    k: int
    algorithm: int
    max_delay: int
    n_samples: int
    tiers: list[int] | None = None
    auto: dict[str, Any] | None = field(default=None)

    @property
    def width(self) -> int:
        """Width of the flat history vector: the sum of the history lengths."""
        return int(sum(self.history_lengths.values()))

    @property
    def relevance_p(self) -> np.ndarray | None:
        """Max-statistic adjusted p-values of the relevances (auto thresholds only)."""
        return None if self.auto is None else np.asarray(self.auto["relevance_p"])

    @property
    def change_rate_p(self) -> np.ndarray | None:
        return None if self.auto is None else np.asarray(self.auto["change_rate_p"])

    @property
    def delay_mi_p(self) -> np.ndarray | None:
        return None if self.auto is None else np.asarray(self.auto["delay_mi_p"])

    def to_dict(self) -> dict[str, Any]:
        """The JSON object: Python's one copy of the selection schema, the one Rust's
        ``Selection::to_json`` writes (a test holds the two to the same keys and values);
        NaN redundancies are null."""

        def clean(a: np.ndarray) -> Any:
            return [[None if not np.isfinite(v) else float(v) for v in row] for row in a]

        return {
            "format": "htssac.selection/1",
            "channel_names": list(self.channel_names),
            "history_lengths": {n: int(self.history_lengths[n]) for n in self.channel_names},
            "width": self.width,
            "key_channels": list(self.key_channels),
            "dropped_channels": list(self.dropped_channels),
            "redundant_with": dict(self.redundant_with),
            "reference": self.reference,
            "thresholds": dict(self.thresholds),
            "threshold_mode": self.threshold_mode,
            "k": self.k,
            "algorithm": self.algorithm,
            "max_delay": self.max_delay,
            "n_samples": self.n_samples,
            "tiers": self.tiers,
            "relevance": [float(v) for v in self.relevance],
            "change_rate": [float(v) for v in self.change_rate],
            "delay_mi": [[float(v) for v in row] for row in self.delay_mi],
            "redundancy": clean(self.redundancy),
            "auto": self.auto,
        }

    def to_json(self, path: str | os.PathLike[str] | None = None) -> str:
        """The JSON text (the same schema as the ``knnmi select --json`` output); also
        written atomically to ``path`` when given."""
        text = json.dumps(self.to_dict(), indent=2)
        if path is not None:
            atomic_write_text(path, text)
        return text

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Selection:
        """A selection from its JSON object (:meth:`to_dict`, or ``knnmi select --json``);
        a missing or malformed field raises ``ValueError``."""
        try:
            names = [str(n) for n in d["channel_names"]]
            red = np.array(
                [[np.nan if v is None else float(v) for v in row] for row in d["redundancy"]],
                dtype=float,
            )
            sel = cls(
                channel_names=names,
                history_lengths={n: int(d["history_lengths"][n]) for n in names},
                key_channels=list(d["key_channels"]),
                dropped_channels=list(d["dropped_channels"]),
                redundant_with=dict(d.get("redundant_with") or {}),
                reference=str(d["reference"]),
                thresholds={key: float(d["thresholds"][key]) for key in THRESHOLD_KEYS},
                threshold_mode=str(d.get("threshold_mode", "manual")),
                relevance=np.asarray(d["relevance"], dtype=float),
                change_rate=np.asarray(d["change_rate"], dtype=float),
                delay_mi=np.asarray(d["delay_mi"], dtype=float).reshape(-1, len(names)),
                redundancy=red.reshape(len(names), len(names)),
                k=int(d["k"]),
                algorithm=int(d["algorithm"]),
                max_delay=int(d["max_delay"]),
                n_samples=int(d["n_samples"]),
                tiers=d.get("tiers"),
                auto=d.get("auto"),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"not a knnmi selection: {exc!r}") from None
        return sel

    @classmethod
    def from_json(cls, source: str | os.PathLike[str]) -> Selection:
        """Parse a selection from JSON text or a JSON file path."""
        data = read_json_source(source, "selection")
        if not isinstance(data, dict):
            raise ValueError("selection JSON must be an object")
        return cls.from_dict(data)

    def with_thresholds(
        self, thresholds: Mapping[str, float], tiers: Sequence[int] | None = None
    ) -> Selection:
        """The same tables decided again by :func:`decide` under other thresholds (missing
        keys keep this selection's values); nothing is re-estimated.  ``tiers`` defaults
        to this one's.  The result is a manual selection (no permutation details)."""
        values = threshold_values(thresholds, base=self.thresholds)
        tiers = self.tiers if tiers is None else _tiers(tiers)
        tables = dataclasses.replace(
            SelectionTables.from_selection(self), tiers=None if tiers is None else tuple(tiers)
        )
        dec = decide(tables, values)
        return dataclasses.replace(
            self,
            history_lengths=dec.history_lengths,
            key_channels=dec.key_channels,
            dropped_channels=dec.dropped_channels,
            redundant_with=dec.redundant_with,
            thresholds=values,
            threshold_mode="manual",
            tiers=tiers,
            auto=None,
        )

    def summary(self) -> str:
        """The decision table (one row per channel: relevance, change rate, peak delay MI
        and its lag, L, decision; p-values with automatic thresholds) and a summary line:
        the text ``knnmi select`` prints, from the same renderer (Rust)."""
        return _knnmi.render_selection(self.to_json())


def select(
    X: Any,
    r: Any,
    names: Sequence[str] | None = None,
    episode: Any = None,
    max_delay: int = 10,
    thresholds: Mapping[str, float] | str | None = None,
    k: int = 3,
    *,
    alpha: float = 0.05,
    permutations: int = 100,
    seed: int = 0,
    block_length: int | None = None,
    tiers: Sequence[int] | None = None,
    algorithm: int = 1,
    threads: int | None = None,
) -> Selection:
    """Run the four conditions on channels ``X`` (N × d) and reward ``r`` (N) and decide.

    Args:
        names: channel names (default ``x0, x1, …``).
        episode: episode id per row (time order); delayed pairs stay inside episodes.
        max_delay: largest delay of condition (c).
        thresholds: a mapping with any of ``theta_a``…``theta_d`` (the rest default to
            :data:`DEFAULT_THRESHOLDS`), or ``"auto"``: θ_a, θ_b, θ_c become the (1 − alpha)
            quantiles of max-statistic permutation nulls (rewards block-shuffled within
            episodes, ``permutations`` surrogates, ``seed``), so a pure-noise channel is
            called key or given history with probability ≤ alpha; θ_d stays as given.
        tiers: optional increasing history tiers, e.g. ``[1, 5, 10]``: each length is
            rounded up to the next tier, and one beyond the last tier is cut to it.
    """
    x2, r1 = _xr(X, r)
    d = x2.shape[1]
    if names is not None:
        names = [str(n) for n in names]
        if len(names) != d:
            raise ValueError(f"{len(names)} names given for {d} columns")
    auto = isinstance(thresholds, str)
    if isinstance(thresholds, str) and thresholds != "auto":
        raise ValueError(f"thresholds must be a mapping or 'auto', got {thresholds!r}")
    values = threshold_values(None if isinstance(thresholds, str) else thresholds)
    max_delay = _check_int("max_delay", max_delay, 0)
    try:
        alpha = float(alpha)
    except (TypeError, ValueError):
        raise ValueError(f"alpha must be a number, got {alpha!r}") from None
    text = _knnmi.select_json(
        x2,
        r1,
        names,
        _episode(episode, x2.shape[0]),
        max_delay,
        tuple(values.values()),
        auto,
        alpha,
        _check_int("permutations", permutations, 1),
        _check_int("seed", seed, 0, 2**64 - 1),
        values["theta_d"],
        None if block_length is None else _check_int("block_length", block_length, 1),
        None if tiers is None else _tiers(tiers),
        _check_k(k),
        _check_algorithm(algorithm),
        True,
        _check_threads(threads),
    )
    return Selection.from_json(text)


def _tiers(tiers: Sequence[int]) -> list[int]:
    """History tiers as the extension takes them (whole numbers ≥ 1; the rule checks that
    they increase)."""
    return [_check_int("tiers entry", t, 1) for t in tiers]


# --------------------------------------------------------------------------------------
# the decision rule on stored tables
# --------------------------------------------------------------------------------------


def _nan_matrix(a: Any) -> np.ndarray:
    """A float matrix with None (JSON null) as NaN."""
    return np.array([[np.nan if v is None else float(v) for v in row] for row in a], dtype=float)


@dataclass(frozen=True)
class SelectionTables:
    """The four conditions' estimates: everything the thresholds are applied to."""

    channel_names: tuple[str, ...]
    relevance: np.ndarray  # (d,)
    change_rate: np.ndarray  # (d,), reference entry 0
    delay_mi: np.ndarray  # (max_delay + 1, d)
    redundancy: np.ndarray  # (d, d), NaN diagonal
    reference: str
    tiers: tuple[int, ...] | None = None  # optional history tiers, e.g. (1, 5, 10)

    @classmethod
    def from_selection(cls, sel: Any) -> SelectionTables:
        """The tables of a :class:`Selection` (or anything with its table fields)."""
        tiers = getattr(sel, "tiers", None)
        return cls(
            tuple(str(n) for n in sel.channel_names),
            np.asarray(sel.relevance, dtype=float),
            np.asarray(sel.change_rate, dtype=float),
            np.asarray(sel.delay_mi, dtype=float),
            _nan_matrix(sel.redundancy),
            str(sel.reference),
            tuple(int(t) for t in tiers) if tiers else None,
        )

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> SelectionTables:
        """The tables of a selection JSON object (``selection.json``), read by the one
        schema, :meth:`Selection.from_dict`."""
        return cls.from_selection(Selection.from_dict(data))

    @property
    def max_delay(self) -> int:
        """The largest delay of condition (c)."""
        return self.delay_mi.shape[0] - 1


@dataclass(frozen=True)
class Decision:
    """Per-channel outcome of the four conditions under one threshold setting."""

    history_lengths: dict[str, int]
    key_channels: list[str]
    dropped_channels: list[str]
    relevant: list[str]  # (a)
    related: list[str]  # (b)
    delayed: list[str]  # (c): some D_i(d) >= theta_c
    redundant_with: dict[str, str]  # dropped channel -> the more relevant channel kept

    @property
    def width(self) -> int:
        """Width of the flat history vector: the sum of the history lengths."""
        return int(sum(self.history_lengths.values()))


def _float_table(a: Any, ndim: int, what: str) -> np.ndarray:
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a numeric table") from None
    if arr.ndim != ndim:
        raise ValueError(f"{what} must be {ndim}-D, got shape {arr.shape}")
    return np.ascontiguousarray(arr)


def decide(tables: SelectionTables, thresholds: Mapping[str, float]) -> Decision:
    """docs/design.md's rule on the four tables, computed by knnmi (Rust): the one rule that
    :func:`select`, :meth:`Selection.with_thresholds` and the threshold grids use.

    * (a) relevant: relevance ≥ θ_a; (b) related: ΔI > θ_b (the reference is related);
      (c) delayed: some D_i(d) ≥ θ_c, and L_i = 1 + the largest such d, at least 1;
    * (d) channels are visited in decreasing relevance (ties: channel order; NaN last);
      one whose redundancy with an already kept channel is ≥ θ_d is dropped (L = 0): of
      each redundant pair the less relevant goes;
    * key channels meet (a), (b) and (c) and are not dropped;
    * with ``tables.tiers`` (e.g. ``(1, 5, 10)``) each length is rounded up to the next
      tier (the last tier caps it).

    NaN entries meet no threshold, +inf ones every threshold.  ``thresholds`` needs all
    four of :data:`THRESHOLD_KEYS`; a threshold that is not finite, bad tiers or tables
    whose shapes disagree raise ``ValueError``.
    """
    missing = [k for k in THRESHOLD_KEYS if k not in thresholds]
    if missing:
        raise ValueError(f"thresholds need {list(THRESHOLD_KEYS)}, missing {missing}")
    values = threshold_values(thresholds)
    names = list(tables.channel_names)
    if tables.reference not in names:
        raise ValueError(f"reference channel {tables.reference!r} is not one of the channels")
    relevance = _float_table(tables.relevance, 1, "relevance")
    if relevance.shape[0] != len(names):
        raise ValueError(f"{len(names)} channel names for {relevance.shape[0]} relevances")
    out = _knnmi.decide(
        relevance,
        _float_table(tables.change_rate, 1, "change_rate"),
        _float_table(tables.delay_mi, 2, "delay_mi"),
        _float_table(tables.redundancy, 2, "redundancy"),
        names.index(tables.reference),
        tuple(values.values()),
        None if tables.tiers is None else _tiers(tables.tiers),
    )

    def having(flags: Sequence[bool]) -> list[str]:
        return [n for n, f in zip(names, flags, strict=True) if f]

    redundant = out["redundant_with"]
    return Decision(
        history_lengths=dict(zip(names, out["history_lengths"], strict=True)),
        key_channels=having(out["key"]),
        dropped_channels=having([w is not None for w in redundant]),
        relevant=having(out["relevant"]),
        related=having(out["related"]),
        delayed=having(out["delayed"]),
        redundant_with={
            n: names[w] for n, w in zip(names, redundant, strict=True) if w is not None
        },
    )


def apply_thresholds(
    source: Selection | SelectionTables | Any, thresholds: Mapping[str, float]
) -> dict[str, int]:
    """History length per channel (0 = dropped) of ``source``'s tables under
    ``thresholds``, by :func:`decide`.

    ``source`` is a :class:`Selection`, a :class:`SelectionTables` or anything with a
    selection's table fields.  Thresholds not given keep the source's own (a selection's);
    :class:`SelectionTables` carry none, so for them all four are needed.
    """
    base = getattr(source, "thresholds", None) or {}
    if not isinstance(source, SelectionTables):
        source = SelectionTables.from_selection(source)
    return decide(source, threshold_values(thresholds, base=base)).history_lengths


# --------------------------------------------------------------------------------------
# replay buffers
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ReplayData:
    """The selection's inputs from a replay buffer."""

    obs: np.ndarray  # N × d, float64
    rew: np.ndarray  # N
    episode: np.ndarray  # N, int64
    channel_names: tuple[str, ...]
    path: Path | None = None


def load_replay(path: str | os.PathLike[str], max_samples: int | None = None) -> ReplayData:
    """Read ``obs``, ``rew``, ``episode`` and ``channel_names`` from a replay ``.npz``
    (docs/design.md format), without pickles.

    Without ``episode`` the ids come from ``terminated``/``truncated`` (or ``done``);
    without ``channel_names`` the channels are ``x0, x1, …``.  ``max_samples`` keeps the
    first N transitions (the paper used the first 10,000).  A missing file raises
    ``FileNotFoundError``, anything else wrong ``ValueError``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"replay buffer not found: {path}")
    require_npz(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {key: npz[key] for key in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path} is not a readable .npz replay buffer: {exc}") from None
    missing = [k for k in ("obs", "rew") if k not in data]
    if missing:
        raise ValueError(f"{path} has no {missing} array(s); keys: {sorted(data)}")
    obs = np.asarray(data["obs"], dtype=np.float64)
    rew = np.asarray(data["rew"], dtype=np.float64).reshape(-1)
    if obs.ndim != 2 or obs.shape[0] != rew.shape[0]:
        raise ValueError(f"{path}: obs {obs.shape} and rew {rew.shape} do not match")
    if "episode" in data:
        episode = np.asarray(data["episode"], dtype=np.int64).reshape(-1)
    else:
        episode = _episodes_from_flags(data, obs.shape[0])
    if "channel_names" in data:
        names = tuple(str(n) for n in data["channel_names"])
    else:
        names = tuple(f"x{i}" for i in range(obs.shape[1]))
    if len(names) != obs.shape[1]:
        raise ValueError(f"{path}: {len(names)} channel names for {obs.shape[1]} columns")
    if max_samples is not None and max_samples > 0:
        obs, rew, episode = obs[:max_samples], rew[:max_samples], episode[:max_samples]
    if obs.shape[0] < 10:
        raise ValueError(f"{path}: only {obs.shape[0]} transitions, need at least 10")
    return ReplayData(obs, rew, episode, names, path)


def _episodes_from_flags(data: Mapping[str, np.ndarray], n: int) -> np.ndarray:
    done = np.zeros(n, dtype=bool)
    for key in ("terminated", "truncated", "done"):
        if key in data:
            done |= np.asarray(data[key], dtype=bool).reshape(-1)[:n]
    return np.concatenate([[0], np.cumsum(done[:-1])]).astype(np.int64)


def cli_main(argv: Sequence[str] | None = None) -> int:
    """The ``knnmi`` console script: runs the Rust command line through the extension."""
    args = list(sys.argv if argv is None else ["knnmi", *argv])
    args[0] = "knnmi"
    sys.stdout.flush()
    code = _knnmi.cli_main(args)
    if argv is None:
        sys.exit(code)
    return code
