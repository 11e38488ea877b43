"""History layouts: how many past steps of each observation channel an agent sees.

One :class:`HistoryLayout` type serves the environment wrapper, the networks, the replay
buffer and the feature selection.  A layout gives every channel a history length ``L``
(0 = dropped).  The flat history vector is *channel-major*: for each kept channel, in
channel order, its entries at delays ``0, 1, ..., L-1`` (delay 0 = the current
observation).  At the start of an episode missing past observations are the episode's
first observation (padding).

The JSON form is the ``channel_names`` / ``history_lengths`` subset of knnmi's selection
JSON, so a selection file is also a layout file.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from .fileio import atomic_write_text, read_json_source

LAYOUT_FORMAT = "htssac.layout/1"


@dataclass(frozen=True)
class LayoutGroup:
    """Channels that share one history length: the unit of a temporal encoder.

    ``vector_index[c, d]`` is the position in the flat vector of channel
    ``channels[c]`` at delay ``d``.
    """

    length: int
    channels: tuple[int, ...]
    names: tuple[str, ...]
    vector_index: np.ndarray


@dataclass(frozen=True)
class HistoryLayout:
    """Per-channel history lengths over a fixed list of named channels."""

    channel_names: tuple[str, ...]
    lengths: tuple[int, ...]

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.channel_names)
        lengths = tuple(int(v) for v in self.lengths)
        object.__setattr__(self, "channel_names", names)
        object.__setattr__(self, "lengths", lengths)
        if len(names) != len(lengths):
            raise ValueError(
                f"layout has {len(names)} channel names but {len(lengths)} history lengths"
            )
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"duplicate channel names in layout: {dup}")
        bad = [(n, v) for n, v in zip(names, lengths) if v < 0]
        if bad:
            raise ValueError(f"history lengths must be >= 0, got {bad}")
        if sum(lengths) == 0:
            raise ValueError("layout keeps no channel (every history length is 0)")

    # ----- construction -------------------------------------------------------------
    @classmethod
    def uniform(cls, channel_names: Sequence[str], length: int) -> HistoryLayout:
        """Every channel with the same history length (SAC: 1, TD-SAC: 10)."""
        if int(length) < 1:
            raise ValueError(f"uniform history length must be >= 1, got {length}")
        return cls(tuple(channel_names), (int(length),) * len(channel_names))

    @classmethod
    def from_lengths(
        cls, channel_names: Sequence[str], history_lengths: Mapping[str, int]
    ) -> HistoryLayout:
        """From a name → length mapping; channels missing from it are dropped."""
        unknown = sorted(set(history_lengths) - set(channel_names))
        if unknown:
            raise ValueError(f"unknown channel names in history_lengths: {unknown}")
        return cls(
            tuple(channel_names), tuple(int(history_lengths.get(n, 0)) for n in channel_names)
        )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> HistoryLayout:
        """From the JSON object of a layout or of a knnmi selection."""
        if "history_lengths" not in data:
            raise ValueError("layout JSON has no 'history_lengths' object")
        lengths = data["history_lengths"]
        if not isinstance(lengths, Mapping):
            raise ValueError("'history_lengths' must map channel names to lengths")
        names = data.get("channel_names", list(lengths))
        if isinstance(names, (str, bytes)) or not isinstance(names, Sequence):
            raise ValueError("'channel_names' must be a list of channel names")
        bad = {
            k: v
            for k, v in lengths.items()
            if isinstance(v, bool) or not isinstance(v, (int, np.integer))
        }
        if bad:
            raise ValueError(f"history lengths must be whole numbers, got {bad}")
        return cls.from_lengths(list(names), {str(k): v for k, v in lengths.items()})

    @classmethod
    def from_json(cls, source: str | os.PathLike[str]) -> HistoryLayout:
        """Read a layout (or selection) from a JSON file path or a JSON string."""
        data = read_json_source(source, "layout")
        if not isinstance(data, dict):
            raise ValueError("layout JSON must be an object")
        return cls.from_dict(data)

    @classmethod
    def from_selection(cls, selection: Any) -> HistoryLayout:
        """From a :class:`htssac.knnmi.Selection` (anything with the same fields)."""
        return cls.from_lengths(list(selection.channel_names), dict(selection.history_lengths))

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": LAYOUT_FORMAT,
            "channel_names": list(self.channel_names),
            "history_lengths": dict(self.history_lengths),
            "width": self.width,
        }

    def to_json(self, path: str | os.PathLike[str] | None = None) -> str:
        """The JSON text; also written atomically to ``path`` when given."""
        text = json.dumps(self.to_dict(), indent=2)
        if path is not None:
            atomic_write_text(path, text)
        return text

    # ----- shape --------------------------------------------------------------------
    @property
    def n_channels(self) -> int:
        return len(self.channel_names)

    @property
    def history_lengths(self) -> dict[str, int]:
        return dict(zip(self.channel_names, self.lengths))

    @property
    def width(self) -> int:
        """Length of the flat history vector."""
        return sum(self.lengths)

    @property
    def max_length(self) -> int:
        return max(self.lengths)

    @property
    def kept_channels(self) -> tuple[str, ...]:
        return tuple(n for n, v in zip(self.channel_names, self.lengths) if v > 0)

    @property
    def dropped_channels(self) -> tuple[str, ...]:
        return tuple(n for n, v in zip(self.channel_names, self.lengths) if v == 0)

    @cached_property
    def entries(self) -> tuple[np.ndarray, np.ndarray]:
        """``(channel, delay)`` of every position of the flat vector (int64 arrays)."""
        channels = np.repeat(np.arange(self.n_channels), self.lengths)
        delays = np.concatenate([np.arange(v) for v in self.lengths if v > 0])
        return channels.astype(np.int64), delays.astype(np.int64)

    @cached_property
    def slices(self) -> dict[str, slice]:
        """Name → slice of the flat vector holding that channel's delays 0..L-1."""
        out: dict[str, slice] = {}
        start = 0
        for name, length in zip(self.channel_names, self.lengths):
            if length > 0:
                out[name] = slice(start, start + length)
                start += length
        return out

    def index(self, channel: str, delay: int) -> int:
        """Position of ``channel`` at ``delay`` in the flat vector."""
        if channel not in self.slices:
            raise ValueError(f"channel {channel!r} is not kept by this layout")
        sl = self.slices[channel]
        if not 0 <= delay < sl.stop - sl.start:
            raise ValueError(f"delay {delay} outside the history of {channel!r}")
        return sl.start + delay

    @cached_property
    def groups(self) -> tuple[LayoutGroup, ...]:
        """Kept channels grouped by history length, longest first."""
        out = []
        for length in sorted({v for v in self.lengths if v > 0}, reverse=True):
            chans = tuple(i for i, v in enumerate(self.lengths) if v == length)
            names = tuple(self.channel_names[i] for i in chans)
            idx = np.array(
                [[self.slices[n].start + d for d in range(length)] for n in names],
                dtype=np.int64,
            )
            out.append(LayoutGroup(length, chans, names, idx))
        return tuple(out)

    # ----- building vectors -----------------------------------------------------------
    def build(self, history: np.ndarray) -> np.ndarray:
        """Flat vector(s) from a history array.

        ``history[..., d, c]`` is channel ``c`` at delay ``d`` (``d = 0`` current), with at
        least :attr:`max_length` delays.  Leading batch dimensions are kept.
        """
        history = np.asarray(history)
        if history.shape[-1] != self.n_channels or history.shape[-2] < self.max_length:
            raise ValueError(
                f"history of shape {history.shape} does not fit a layout of "
                f"{self.n_channels} channels and max length {self.max_length}"
            )
        channels, delays = self.entries
        return history[..., delays, channels]

    def check_fits(self, channel_names: Sequence[str]) -> None:
        """Raise ValueError unless this layout is over exactly ``channel_names``."""
        if tuple(channel_names) != self.channel_names:
            missing = sorted(set(channel_names) - set(self.channel_names))
            extra = sorted(set(self.channel_names) - set(channel_names))
            raise ValueError(
                "layout does not fit the environment's channels"
                + (f"; missing {_few(missing)}" if missing else "")
                + (f"; unknown {_few(extra)}" if extra else "")
                + ("" if missing or extra else "; same names in another order")
            )

    def __repr__(self) -> str:
        return (
            f"HistoryLayout(width={self.width}, kept={len(self.kept_channels)}/"
            f"{self.n_channels}, max_length={self.max_length})"
        )


def _few(names: list[str], shown: int = 6) -> str:
    """A list of names for an error line: the first few and how many more."""
    if len(names) <= shown:
        return str(names)
    return f"{names[:shown]} and {len(names) - shown} more ({len(names)} in all)"
