"""Statistics of a report: means over seeds with their 80% intervals (Student's t for one
method, Welch's for the difference of two)."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np


def t90(df: float) -> float:
    """Quantile 0.90 of Student's t with ``df`` degrees of freedom (80% two-sided)."""
    if not df > 0:
        return float("nan")
    from scipy.stats import t

    return float(t.ppf(0.90, df))


def mean_ci80(values: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean and half-width of the 80% confidence interval of the mean along ``axis``.

    Uses Student's t (n − 1 degrees of freedom); one sample gives a half-width of 0.
    """
    values = np.asarray(values, dtype=float)
    n = values.shape[axis]
    mean = np.nanmean(values, axis=axis)
    if n < 2:
        return mean, np.zeros_like(mean)
    std = np.nanstd(values, axis=axis, ddof=1)
    return mean, t90(n - 1) * std / math.sqrt(n)


def difference_ci80(a: Iterable[float], b: Iterable[float]) -> tuple[float, float, float]:
    """``mean(a) − mean(b)`` and its 80% confidence interval ``(diff, low, high)``.

    Welch's interval (unequal variances, Welch–Satterthwaite degrees of freedom, rounded
    down); NaNs are left out.  Fewer than two finite values on either side: NaN bounds.
    """
    x = np.array([v for v in a if math.isfinite(v)], dtype=float)
    y = np.array([v for v in b if math.isfinite(v)], dtype=float)
    if x.size == 0 or y.size == 0:
        return float("nan"), float("nan"), float("nan")
    diff = float(x.mean() - y.mean())
    if x.size < 2 or y.size < 2:
        return diff, float("nan"), float("nan")
    vx, vy = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    se = math.sqrt(vx + vy)
    if se == 0:
        return diff, diff, diff
    df = (vx + vy) ** 2 / (vx**2 / (x.size - 1) + vy**2 / (y.size - 1))
    half = t90(max(1, int(df))) * se
    return diff, diff - half, diff + half


def mean_std(values: Iterable[float]) -> tuple[float, float, int]:
    """Mean, sample std (0 for one value) and count of the finite ``values``; NaN, NaN, 0
    for none."""
    vals = np.array([v for v in values if math.isfinite(v)], dtype=float)
    if vals.size == 0:
        return float("nan"), float("nan"), 0
    std = float(vals.std(ddof=1)) if vals.size > 1 else 0.0
    return float(vals.mean()), std, int(vals.size)


def fmt_pm(mean: float, std: float, n: int, digits: int = 3) -> str:
    """``mean ± std`` as a report shows it: the mean alone for one value, – for none."""
    if n == 0 or not math.isfinite(mean):
        return "–"
    if n == 1:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"
