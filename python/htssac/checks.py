"""The argument checks every Python layer uses: one meaning of "integer" and "number".

* integer: a Python or NumPy integer, not a bool (``1.0``, ``1.5`` and ``"1"`` are not);
* number: a real number (integers included), not a bool, and finite;
* bounds are inclusive unless said otherwise.

Each check returns the value converted (``int`` or ``float``) or raises one ValueError
that names the argument.  Torch-free.
"""

from __future__ import annotations

import math
import numbers
from typing import Any


def is_integer(value: Any) -> bool:
    """Whether ``value`` is an integer in the sense above."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def integer(
    name: str,
    value: Any,
    minimum: int | None = None,
    maximum: int | None = None,
    *,
    noun: str = "an integer",
) -> int:
    """``value`` as an ``int`` in ``[minimum, maximum]``."""
    if not is_integer(value):
        raise ValueError(f"{name} must be {noun}, got {value!r}")
    v = int(value)
    if minimum is not None and v < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value!r}")
    if maximum is not None and v > maximum:
        raise ValueError(f"{name} must be at most {maximum}, got {value!r}")
    return v


def positive_int(name: str, value: Any) -> int:
    """An integer >= 1."""
    if not is_integer(value) or int(value) < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def finite(name: str, value: Any) -> float:
    """``value`` as a finite ``float``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def number(name: str, value: Any, minimum: float | None = None, *, strict: bool = False) -> float:
    """A finite number >= ``minimum`` (> with ``strict``)."""
    v = finite(name, value)
    if minimum is not None and (v < minimum or (strict and v == minimum)):
        raise ValueError(f"{name} must be {'>' if strict else '>='} {minimum}, got {value!r}")
    return v


def positive_float(name: str, value: Any) -> float:
    """A finite number > 0."""
    v = finite(name, value)
    if v <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return v


def non_negative_float(name: str, value: Any) -> float:
    """A finite number >= 0."""
    v = finite(name, value)
    if v < 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return v


def in_range(
    name: str, value: Any, low: float, high: float, low_open: bool = False, high_open: bool = False
) -> float:
    """A finite number inside ``[low, high]`` (ends excluded where ``*_open``)."""
    v = finite(name, value)
    if v < low or v > high or (low_open and v == low) or (high_open and v == high):
        lo, hi = "(" if low_open else "[", ")" if high_open else "]"
        raise ValueError(f"{name} must be in {lo}{low:g}, {high:g}{hi}, got {value!r}")
    return v
