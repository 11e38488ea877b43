"""Cross-run reports.

:func:`compare_runs` reads run folders (``config.json``, ``metrics.csv``,
  ``status.json``, ``eval/summary.csv``) and writes one Markdown report (plus a small
  HTML twin) with the paper's cross-method views: reward curves with 80% confidence bands
  (Fig. 6), final rewards (Table 3), speed per terrain (Fig. 10), each method − a
  baseline (HTS-SAC − SAC by default) in speed, fall rate and energy per metre with its
  80% interval, fall rate, peak roll and pitch, yaw-angle MSE and Y deviation (Table 5,
  also as bars), paths and heading of each run's evaluation episode 0 (Figs. 11–13) and
  its foot contacts on flat (Fig. 14) from the stored traces, energy and energy per metre
  (Figs. 17–19), input width (``layout.json``) against final reward, flat speed and
  fall rate where the methods differ in it (Table 6), and whether each method walks on
  flat, with its time to walk and the speed and walk rate of its training-time
  evaluations against steps.  It runs the steps of the sibling modules in turn.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from htssac.fileio import atomic_write_json, atomic_write_text

from .figures import draw_figures
from .markdown import markdown_to_html, report_markdown
from .runs import RunInfo, eval_terrains, group_runs, read_run
from .tables import ReportTables, choose_baseline, report_tables, write_tables

if TYPE_CHECKING:
    from ..store import ResultsStore


def compare_runs(
    run_dirs: Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    title: str = "htssac comparison",
    baseline: str | None = None,
) -> dict[str, Any]:
    """Write ``out_dir/report.md`` (+ ``report.html``, ``report.json``, CSV tables, PNGs).

    Every run folder is listed, whatever its state.  ``baseline``: the method (a group
    label, e.g. ``"SAC"`` or ``"TD-SAC h256"``) that every other one is compared with,
    per terrain, with Welch's 80% interval; by default SAC where the runs hold it and
    another method.  Returns the report's data.
    """
    if not run_dirs:
        raise ValueError("compare needs at least one run folder")
    runs = _read_runs(run_dirs)
    groups = group_runs(runs)
    baseline = choose_baseline(groups, baseline)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    terrains = eval_terrains(runs)
    tables = report_tables(runs, groups, terrains, baseline)
    write_tables(out, tables, terrains)
    figures = draw_figures(groups, terrains, tables.input_width, out)
    md_text = report_markdown(title, runs, groups, terrains, baseline, tables, figures)
    atomic_write_text(out / "report.md", md_text)
    atomic_write_text(out / "report.html", markdown_to_html(md_text, title))
    data = _report_data(title, terrains, baseline, tables)
    atomic_write_json(out / "report.json", data)
    return data


def _read_runs(run_dirs: Sequence[str | os.PathLike[str]]) -> list[RunInfo]:
    """The run folders, read; runs of the same name are told apart by their parent
    folder's."""
    runs = [read_run(p) for p in run_dirs]
    names = [r.name for r in runs]
    dups = {n for n in names if names.count(n) > 1}
    for run in runs:
        if run.name in dups:
            run.name = f"{run.path.parent.name}/{run.path.name}"
    return runs


def _report_data(
    title: str, terrains: Sequence[str], baseline: str | None, tables: ReportTables
) -> dict[str, Any]:
    """``report.json``: every table's raw rows (what ``htssac results`` reads)."""
    return {
        "title": title,
        "runs": [dict(row) for row in tables.runs],
        "final_rewards": tables.final_rewards,
        **{name: raw for name, (_, raw) in tables.per_terrain.items()},
        "baseline": baseline,
        "differences": tables.differences,
        "walking": tables.walking,
        "input_width": tables.input_width,
        "terrains": list(terrains),
    }


def rebuild_store_report(
    store: ResultsStore, baseline: str | None = None, log: Callable[[str], None] | None = print
) -> Path | None:
    """Rebuild ``store``'s ``report/`` from every done run (None when there is none),
    against ``baseline`` once the store holds a run of it, else against the report's
    default: what a sweep does at its end and ``htssac results --reports`` for all."""
    stored = store.run_dirs()
    if not stored:
        return None
    if baseline not in {read_run(p).label for p in stored}:
        if baseline is not None and log:
            log(f"store: no run of the report's baseline {baseline!r} yet")
        baseline = None
    compare_runs(stored, store.report_dir, title=f"htssac: {store.root.name}", baseline=baseline)
    if log:
        log(f"store: {len(stored)} run(s) in {store.runs_dir}; report {store.report_dir}")
    return store.report_dir
