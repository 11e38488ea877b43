"""The checkpoint file (atomic torch save and load) and the RNG states it captures.

The file is written to a temporary name in the same folder, flushed, then moved into
place with ``os.replace``: a kill at any moment leaves either the old or the new file,
never half of one.  Where it lives and what is written before it: :mod:`.run_folder`.
"""

from __future__ import annotations

import os
import pickle
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch


def save_torch(path: Path, obj: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        torch.save(obj, fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def load_torch(path: Path, device: str | torch.device = "cpu") -> Any:
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    # our own files: they hold numpy RNG states and plain dicts besides tensors
    try:
        return torch.load(path, map_location=device, weights_only=False)
    except (RuntimeError, EOFError, OSError, ValueError, pickle.UnpicklingError) as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise ValueError(f"cannot read checkpoint {path}: {first}") from None


def rng_state() -> dict[str, Any]:
    """The global RNG states (python, numpy, torch CPU and CUDA)."""
    state = {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
