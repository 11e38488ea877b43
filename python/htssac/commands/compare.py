"""``htssac compare``: one report across methods and seeds from run folders."""

from __future__ import annotations

import argparse
from pathlib import Path

from htssac.evaluation import MAX_WALKING_FALL_RATE, WALK_SPEED
from htssac.experiments.store import ResultsStore, is_store
from htssac.training.run_folder import CONFIG_FILE, METRICS_FILE

HELP = "compare runs: reward curves (80%% bands), per-terrain tables, X - baseline, does it walk"
DESCRIPTION = (
    "Read run folders (config.json, metrics.csv, status.json, eval/summary.csv) and write "
    "REPORT_DIR/report.md (and report.html) with reward curves and 80% confidence bands "
    "over seeds (Fig. 6), speed per terrain (Fig. 10), yaw-angle MSE (Table 5), fall rates, "
    "peak roll and pitch, "
    "energy, final rewards (Table 3), each method - a baseline method (--baseline; SAC by "
    "default) in speed, fall rate and energy per metre with Welch's 80% interval, and "
    "whether each "
    f"method walks on flat (mean speed >= {WALK_SPEED} m/s, mean fall rate <= "
    f"{MAX_WALKING_FALL_RATE:.0%}) with its time to walk and its training-time evaluations "
    "(speed and walk rate against steps), plus CSV tables. Every run is "
    "listed. A folder holding run folders (a sweep) may be given instead of the runs, or a "
    "results store (its finished runs under STORE/runs/)."
)


def expand_run_dirs(paths: list[str]) -> list[Path]:
    """Run folders; a folder without config.json stands for the run folders inside it,
    a results store for its finished runs.

    Plain files among the paths (``sweep/*`` also matches ``sweep.json``) are skipped;
    a path that does not exist is an error."""
    out: list[Path] = []
    files = [p for p in map(Path, paths) if p.is_file()]
    if files and len(files) == len(paths):
        raise ValueError(f"no run folder given, only files: {', '.join(map(str, files))}")
    for p in map(Path, paths):
        if p.is_file():
            continue
        if not p.is_dir():
            raise FileNotFoundError(f"run folder not found: {p}")
        if (p / CONFIG_FILE).is_file() or (p / METRICS_FILE).is_file():
            out.append(p)
            continue
        if is_store(p):
            stored = ResultsStore(p).run_dirs()
            if not stored:
                raise ValueError(f"results store {p} holds no finished run yet")
            out.extend(stored)
            continue
        inner = sorted(q for q in p.iterdir() if q.is_dir() and (q / CONFIG_FILE).is_file())
        if not inner:
            raise ValueError(f"{p} is neither a run folder nor a folder of runs")
        out.extend(inner)
    return out


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "runs", nargs="+", metavar="RUN_DIR", help="run folders (or a sweep folder)"
    )
    parser.add_argument("--out", required=True, help="report folder")
    parser.add_argument("--title", default="htssac comparison", help="report title")
    parser.add_argument(
        "--baseline",
        metavar="METHOD",
        help="the method every other one is compared with per terrain, as the report names "
        "it (e.g. 'SAC', 'TD-SAC h256', 'HTS-SAC dx'); default: SAC, where the runs hold it",
    )


def run(args: argparse.Namespace) -> int:
    from htssac.experiments.report import compare_runs

    runs = expand_run_dirs(args.runs)
    compare_runs(runs, args.out, title=args.title, baseline=args.baseline)
    print(f"compare: {len(runs)} run(s) → {Path(args.out) / 'report.md'}")
    return 0
