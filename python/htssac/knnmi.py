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

import json
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import _knnmi, checks
from .fileio import atomic_write_text, read_json_source

__all__ = [
    "DEFAULT_THRESHOLDS",
    "apply_thresholds",
    "Selection",
    "change_rate",
    "cli_main",
    "conditional_mutual_info",
    "delay_mi",
    "load_replay",
    "mutual_info",
    "permutation_test",
    "redundancy",
    "relevance",
    "select",
]

DEFAULT_THRESHOLDS: dict[str, float] = {
    "theta_a": 0.05,
    "theta_b": 0.0,
    "theta_c": 0.3,
    "theta_d": 1.0,
}
"""Default thresholds (nats): θ_c = 0.3 is the paper's; the others are documented choices."""

_THRESHOLD_KEYS = ("theta_a", "theta_b", "theta_c", "theta_d")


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
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.bool_)):
        if not np.all(np.isfinite(arr)) or not np.all(arr == np.round(arr)):
            raise ValueError("episode ids must be integers")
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
        algorithm: KSG algorithm 1 (default) or 2.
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
                thresholds={key: float(d["thresholds"][key]) for key in _THRESHOLD_KEYS},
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
        """The same tables decided again under other thresholds (missing keys keep this
        selection's values); nothing is re-estimated.  ``tiers`` defaults to this one's."""
        unknown = sorted(set(thresholds) - set(_THRESHOLD_KEYS))
        if unknown:
            raise ValueError(f"unknown thresholds {unknown}; valid: {list(_THRESHOLD_KEYS)}")
        values = {**self.thresholds, **{k: float(v) for k, v in thresholds.items()}}
        tiers = self.tiers if tiers is None else [int(t) for t in tiers]
        text = _knnmi.reselect_json(
            self.to_json(), tuple(values[key] for key in _THRESHOLD_KEYS), tiers
        )
        return Selection.from_json(text)

    def summary(self) -> str:
        """A readable table of the decisions."""
        w = max(len(n) for n in self.channel_names)
        peak = np.nanmax(self.delay_mi, axis=0)
        lag = np.nanargmax(self.delay_mi, axis=0)
        lines = [f"{'channel':<{w}}  relevance  change  peak D(d) @lag  L  decision"]
        for i, n in enumerate(self.channel_names):
            L = self.history_lengths[n]
            if L == 0:
                dec = f"dropped (redundant with {self.redundant_with.get(n, '?')})"
            else:
                dec = "key" if n in self.key_channels else "kept"
            lines.append(
                f"{n:<{w}}  {self.relevance[i]:9.4f}  {self.change_rate[i]:6.3f}  "
                f"{peak[i]:9.4f} @{lag[i]:<3d} {L:2d}  {dec}"
            )
        t = self.thresholds
        lines.append(
            f"width {self.width}; {len(self.key_channels)} key, {len(self.dropped_channels)} dropped; "
            f"reference {self.reference}; thresholds ({self.threshold_mode}) "
            f"a={t['theta_a']:.4g} b={t['theta_b']:.4g} c={t['theta_c']:.4g} d={t['theta_d']:.4g}"
        )
        return "\n".join(lines)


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
            rounded up to the next tier.
    """
    x2, r1 = _xr(X, r)
    d = x2.shape[1]
    if names is not None:
        names = [str(n) for n in names]
        if len(names) != d:
            raise ValueError(f"{len(names)} names given for {d} columns")
    auto = False
    values = dict(DEFAULT_THRESHOLDS)
    if isinstance(thresholds, str):
        if thresholds != "auto":
            raise ValueError(f"thresholds must be a mapping or 'auto', got {thresholds!r}")
        auto = True
    elif thresholds is not None:
        unknown = sorted(set(thresholds) - set(_THRESHOLD_KEYS))
        if unknown:
            raise ValueError(f"unknown thresholds {unknown}; valid: {list(_THRESHOLD_KEYS)}")
        for key, v in thresholds.items():
            try:
                values[key] = float(v)
            except (TypeError, ValueError):
                raise ValueError(f"threshold {key} must be a number, got {v!r}") from None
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
        tuple(values[key] for key in _THRESHOLD_KEYS),
        auto,
        alpha,
        _check_int("permutations", permutations, 1),
        _check_int("seed", seed, 0, 2**64 - 1),
        values["theta_d"],
        None if block_length is None else _check_int("block_length", block_length, 1),
        None if tiers is None else [_check_int("tiers entry", t, 1) for t in tiers],
        _check_k(k),
        _check_algorithm(algorithm),
        True,
        _check_threads(threads),
    )
    return Selection.from_json(text)


def apply_thresholds(selection: Selection, thresholds: Mapping[str, float]) -> dict[str, int]:
    """History length per channel (0 = dropped) of ``selection``'s tables under
    ``thresholds``: the decision rule of :func:`select`, in one place (Rust)."""
    return selection.with_thresholds(thresholds).history_lengths


def load_replay(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Load a replay ``.npz`` (DESIGN.md format) without pickles, checking its keys."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"replay file not found: {p}")
    try:
        with np.load(p, allow_pickle=False) as data:
            out = {key: data[key] for key in data.files}
    except Exception as exc:  # zip or format errors
        raise ValueError(f"cannot read replay file {p}: {exc}") from None
    missing = [key for key in ("obs", "rew", "episode", "channel_names") if key not in out]
    if missing:
        raise ValueError(f"{p} is not a replay buffer: missing keys {missing}")
    return out


def cli_main(argv: Sequence[str] | None = None) -> int:
    """The ``knnmi`` console script: runs the Rust command line through the extension."""
    args = list(sys.argv if argv is None else ["knnmi", *argv])
    args[0] = "knnmi"
    sys.stdout.flush()
    code = _knnmi.cli_main(args)
    if argv is None:
        sys.exit(code)
    return code
