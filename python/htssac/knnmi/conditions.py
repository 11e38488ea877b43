"""The four decision conditions: thresholds, the decision rule on the four tables
(docs/design.md, computed in Rust), and :func:`select`, which estimates the tables and
decides in one call (:class:`Selection`, its JSON form)."""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import _knnmi
from ..fileio import atomic_write_text, read_json_source
from .arguments import (
    channels_and_reward,
    check_algorithm,
    check_int,
    check_k,
    check_seed,
    check_threads,
    episode_ids,
    float_table,
    nan_matrix,
    tier_list,
)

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
        """Max-statistic adjusted p-values of the change rates (auto thresholds only)."""
        return None if self.auto is None else np.asarray(self.auto["change_rate_p"])

    @property
    def delay_mi_p(self) -> np.ndarray | None:
        """Adjusted p-values of the delay MIs, per delay and channel (auto thresholds only)."""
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
            red = nan_matrix(d["redundancy"])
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
        tiers = self.tiers if tiers is None else tier_list(tiers)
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
    x2, r1 = channels_and_reward(X, r)
    d = x2.shape[1]
    if names is not None:
        names = [str(n) for n in names]
        if len(names) != d:
            raise ValueError(f"{len(names)} names given for {d} columns")
    auto = isinstance(thresholds, str)
    if isinstance(thresholds, str) and thresholds != "auto":
        raise ValueError(f"thresholds must be a mapping or 'auto', got {thresholds!r}")
    values = threshold_values(None if isinstance(thresholds, str) else thresholds)
    max_delay = check_int("max_delay", max_delay, 0)
    try:
        alpha = float(alpha)
    except (TypeError, ValueError):
        raise ValueError(f"alpha must be a number, got {alpha!r}") from None
    text = _knnmi.select_json(
        x2,
        r1,
        names,
        episode_ids(episode, x2.shape[0]),
        max_delay,
        tuple(values.values()),
        auto,
        alpha,
        check_int("permutations", permutations, 1),
        check_seed(seed),
        values["theta_d"],
        None if block_length is None else check_int("block_length", block_length, 1),
        None if tiers is None else tier_list(tiers),
        check_k(k),
        check_algorithm(algorithm),
        True,
        check_threads(threads),
    )
    return Selection.from_json(text)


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
            nan_matrix(sel.redundancy),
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
    relevance = float_table(tables.relevance, 1, "relevance")
    if relevance.shape[0] != len(names):
        raise ValueError(f"{len(names)} channel names for {relevance.shape[0]} relevances")
    out = _knnmi.decide(
        relevance,
        float_table(tables.change_rate, 1, "change_rate"),
        float_table(tables.delay_mi, 2, "delay_mi"),
        float_table(tables.redundancy, 2, "redundancy"),
        names.index(tables.reference),
        tuple(values.values()),
        None if tables.tiers is None else tier_list(tables.tiers),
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
