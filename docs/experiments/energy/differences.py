"""Reward 2 − Reward 1: each energy weight's runs against the Δx-only runs, per terrain.

For speed, fall rate and energy per metre forward (the cost of transport), the difference
of the seed means with Welch's 80 % interval (`htssac.report.difference_ci80`, the
interval `htssac compare` gives HTS-SAC − SAC).  It reads the store and writes
`report/reward2_minus_reward1.csv` beside the campaign's report, and prints the table:

    PYTHONPATH=python python docs/experiments/energy/differences.py
"""

from __future__ import annotations

import argparse
from pathlib import Path

from htssac.evaluation import TERRAINS
from htssac.fileio import atomic_write_csv
from htssac.outputs import markdown_table
from htssac.report import difference_ci80, mean_std, read_run

HERE = Path(__file__).resolve().parent
# column → (header, decimals shown)
COLUMNS = {
    "speed_mean": ("speed (m/s)", 2),
    "fall_rate": ("fall rate", 2),
    "energy_per_m": ("J/m", 0),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", type=Path, default=HERE / "runs", help="the campaign's runs")
    parser.add_argument("--baseline", default="HTS-SAC dx", help="the group subtracted")
    parser.add_argument("--out", type=Path, default=HERE / "report" / "reward2_minus_reward1.csv")
    args = parser.parse_args()

    groups: dict[str, list] = {}
    for folder in sorted(p for p in args.store.iterdir() if p.is_dir()):
        run = read_run(folder)
        groups.setdefault(run.label, []).append(run)
    if args.baseline not in groups:
        raise SystemExit(f"differences: no runs labelled {args.baseline!r} in {args.store}")
    base = groups.pop(args.baseline)

    rows = []
    for label, runs in groups.items():
        for terrain in TERRAINS:
            row = {"method": label, "terrain": terrain, "seeds": len(runs)}
            for column, (name, digits) in COLUMNS.items():
                a = [r.eval_value(terrain, column) for r in runs]
                b = [r.eval_value(terrain, column) for r in base]
                diff, low, high = difference_ci80(a, b)
                key = column.removesuffix("_mean")
                row[key], row[f"{key}_baseline"] = mean_std(a)[0], mean_std(b)[0]
                row[f"{key}_diff"], row[f"{key}_ci80_low"] = diff, low
                row[f"{key}_ci80_high"] = high
                row[name] = f"{diff:+.{digits}f} [{low:+.{digits}f}, {high:+.{digits}f}]"
            rows.append(row)
    shown = [name for name, _ in COLUMNS.values()]
    raw = [k for k in rows[0] if k not in shown] if rows else []
    atomic_write_csv(args.out, rows, raw)
    print(f"{len(base)} baseline seeds ({args.baseline}); difference [80 % Welch interval]")
    print(markdown_table(rows, ["method", "terrain", "seeds", *shown]))


if __name__ == "__main__":
    main()
