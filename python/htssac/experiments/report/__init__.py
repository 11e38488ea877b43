"""Cross-run reports (``htssac compare``), by what they report.

:mod:`.runs` reads run folders (:class:`~.runs.RunInfo`) and groups them by method;
:mod:`.stats` the means and 80% intervals; :mod:`.tables` the run, reward, per-terrain,
difference, walking and input-width tables and their CSVs; :mod:`.curves` the learning
curves; :mod:`.figures` the per-terrain, width, path and gait figures; :mod:`.markdown`
``report.md`` and its HTML twin; :mod:`.compare` :func:`compare_runs`, which runs them in
turn and writes ``report.json``, and :func:`rebuild_store_report`, a results store's
report from its runs.
"""

from __future__ import annotations

from .compare import compare_runs, rebuild_store_report
from .runs import RunInfo, read_run

__all__ = ["RunInfo", "compare_runs", "read_run", "rebuild_store_report"]
