"""Checks of the constructor arguments every agent shares: one clear ValueError each.

Without them a bad value surfaces later and elsewhere: an empty ``hidden_sizes`` as an
IndexError in the MLP builder, a negative size as a torch RuntimeError, an action box of
the wrong width as actions of the wrong width, ``policy_delay=0`` as a ZeroDivisionError
in the first update.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from htssac.checks import in_range, is_integer, positive_float, positive_int
from htssac.layout import HistoryLayout


def check_common(
    layout: HistoryLayout,
    act_dim: int,
    act_low: np.ndarray,
    act_high: np.ndarray,
    hidden_sizes: Sequence[int],
    gamma: float,
    lr: float,
    device: str | torch.device,
) -> tuple[torch.device, tuple[int, ...]]:
    """Validate what every agent takes; returns the device and the hidden sizes as ints."""
    if not isinstance(layout, HistoryLayout):
        raise ValueError(f"layout must be a HistoryLayout, got {type(layout).__name__}")
    positive_int("act_dim", act_dim)
    for name, bound in (("act_low", act_low), ("act_high", act_high)):
        arr = np.asarray(bound, dtype=np.float64)
        if arr.shape != (act_dim,):
            raise ValueError(f"{name} must have shape ({act_dim},), got {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    if not (np.asarray(act_low, np.float64) < np.asarray(act_high, np.float64)).all():
        raise ValueError("act_low must be below act_high in every dimension")
    sizes = hidden_size_tuple(hidden_sizes)
    in_range("gamma", gamma, 0.0, 1.0, low_open=True)
    positive_float("lr", lr)
    return torch_device(device), sizes


def hidden_size_tuple(hidden_sizes: Sequence[int]) -> tuple[int, ...]:
    """``hidden_sizes`` as a non-empty tuple of positive ints, or a ValueError."""
    try:
        sizes = tuple(hidden_sizes)
    except TypeError:
        raise ValueError(
            f"hidden_sizes must be a sequence of sizes, got {hidden_sizes!r}"
        ) from None
    if not sizes or not all(is_integer(h) and h > 0 for h in sizes):
        raise ValueError(f"hidden_sizes must be one or more positive integers, got {sizes!r}")
    return tuple(int(h) for h in sizes)


def torch_device(device: str | torch.device) -> torch.device:
    try:
        return torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise ValueError(f"unknown device {device!r}; expected e.g. 'cpu' or 'cuda:0'") from None


def check_obs(obs: object, width: int) -> None:
    """An observation (or a batch of them) must end in the layout's width."""
    shape = np.shape(obs)
    if shape[-1:] != (width,) or len(shape) > 2:
        raise ValueError(f"expected an observation of width {width} (or a batch), got {shape}")
