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

The modules, by role: :mod:`.estimators` (the estimates), :mod:`.conditions` (thresholds,
the decision rule, :func:`select`), :mod:`.replay` (replay buffers), :mod:`.cli` (the
``knnmi`` console script), all re-exported here.  The selection report that ``htssac
select`` writes is :mod:`.selection`, with :mod:`.grid` (threshold grids) and
:mod:`.plots`; import it from there (``from htssac.knnmi.selection import
run_selection``): the estimators need none of the report's files and figures.
"""

from __future__ import annotations

from .cli import cli_main
from .conditions import (
    DEFAULT_THRESHOLDS,
    THRESHOLD_KEYS,
    Decision,
    Selection,
    SelectionTables,
    apply_thresholds,
    decide,
    select,
    threshold_values,
)
from .estimators import (
    PermutationResult,
    change_rate,
    conditional_mutual_info,
    delay_mi,
    mutual_info,
    permutation_test,
    redundancy,
    relevance,
)
from .replay import ReplayData, load_replay

__all__ = [
    "DEFAULT_THRESHOLDS",
    "THRESHOLD_KEYS",
    "Decision",
    "PermutationResult",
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
