"""``htssac results``: docs/results.md, every campaign's result on one page."""

from __future__ import annotations

import argparse

from htssac.experiments.results import EXPERIMENTS, RESULTS_PAGE

HELP = "write docs/results.md from the results stores (each campaign's report)"
DESCRIPTION = (
    "Read every campaign's report under docs/experiments/*/report/report.json (rebuilt "
    "by htssac sweep from the stored runs) and write one page: per campaign the speed "
    "and fall rate per method and terrain, the speed figure, and each method against the "
    "baseline with its 80 % interval in plain words. --check only says whether the page "
    "is current (exit 1 if not)."
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default=str(RESULTS_PAGE), help="the page to write")
    parser.add_argument("--experiments", default=str(EXPERIMENTS), help="the campaigns' folder")
    parser.add_argument(
        "--check", action="store_true", help="write nothing; exit 1 if the page is not current"
    )


def run(args: argparse.Namespace) -> int:
    from htssac.experiments.results import write_results

    current = write_results(args.out, args.experiments, check=args.check)
    if args.check:
        if not current:
            print(f"results: {args.out} is not current; run `htssac results`")
            return 1
        print(f"results: {args.out} is current")
        return 0
    print(f"results: {args.out} " + ("was already current" if current else "written"))
    return 0
