"""``htssac results``: docs/results.md, every campaign's result on one page."""

from __future__ import annotations

import argparse

from htssac.experiments.results import EXPERIMENTS, RESULTS_PAGE

HELP = "write docs/results.md from the results stores (each campaign's report)"
DESCRIPTION = (
    "Read every campaign's report under docs/experiments/*/report/report.json (rebuilt "
    "by htssac sweep from the stored runs) and write one page: per campaign the speed "
    "and fall rate per method and terrain, the speed figure, and each method against the "
    "baseline with its 80 % interval in plain words. --reports first rebuilds every "
    "campaign's report (its tables and figures) from its store, so that the page and its "
    "figures come from the stored runs in one command. --check only says whether the page "
    "is current (exit 1 if not)."
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default=str(RESULTS_PAGE), help="the page to write")
    parser.add_argument("--experiments", default=str(EXPERIMENTS), help="the campaigns' folder")
    parser.add_argument(
        "--check", action="store_true", help="write nothing; exit 1 if the page is not current"
    )
    parser.add_argument(
        "--reports",
        action="store_true",
        help="first rebuild every campaign's report and figures from its store "
        "(minutes: one report a campaign)",
    )


def run(args: argparse.Namespace) -> int:
    from htssac.experiments.results import rebuild_reports, write_results

    if args.reports and args.check:
        raise ValueError("--reports rebuilds the reports, --check writes nothing: pick one")
    if args.reports:
        rebuild_reports(args.experiments)
    current = write_results(args.out, args.experiments, check=args.check)
    if args.check:
        if not current:
            print(f"results: {args.out} is not current; run `htssac results`")
            return 1
        print(f"results: {args.out} is current")
        return 0
    print(f"results: {args.out} " + ("was already current" if current else "written"))
    return 0
