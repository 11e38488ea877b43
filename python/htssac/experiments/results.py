"""``docs/results.md``: every campaign's result on one page, generated from the stores.

Each campaign's report (``STORE/report/report.json``, which ``htssac sweep`` rebuilds
from the stored runs) gives the page a section: what was trained, speed and fall rate
per method and terrain, and each method against the report's baseline with Welch's 80 %
interval in plain words.  Nothing is typed by hand, so the page is as current as the
stores; ``htssac results --check`` (run by the tests) says when it is not, and
``htssac results --reports`` rebuilds every report, figures included, from the stores
first (:func:`rebuild_reports`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from htssac.choices import TERRAIN_NAMES
from htssac.fileio import atomic_write_text

from .store import REPORT_DIR

REPORT_FILE = "report.json"
EXPERIMENTS = Path("docs") / "experiments"
RESULTS_PAGE = Path("docs") / "results.md"
HEADLINE = ("methods-average", "terrain-curriculum")
"""The campaigns the page shows first: the current comparison and the current work."""


def campaign_reports(root: str | os.PathLike[str] = EXPERIMENTS) -> dict[str, dict[str, Any]]:
    """Every campaign under ``root`` with a report, by name (a damaged report.json is a
    ValueError naming it)."""
    out = {}
    for path in sorted(Path(root).glob(f"*/{REPORT_DIR}/{REPORT_FILE}")):
        try:
            out[path.parents[1].name] = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"{path}: not a readable report ({exc})") from None
    return out


def _cell(speed: Mapping[str, Any], fall: Mapping[str, Any] | None, terrain: str) -> str:
    mean = speed.get(f"{terrain}_mean")
    if mean is None:
        return "–"
    falls = None if fall is None else fall.get(f"{terrain}_mean")
    return f"{mean:.2f} ({falls:.2f})" if falls is not None else f"{mean:.2f}"


def _verdict(row: Mapping[str, Any], key: str, unit: str, lower: str, higher: str) -> str:
    diff, lo, hi = (row.get(f"{key}_diff"), row.get(f"{key}_ci80_low"), row.get(f"{key}_ci80_high"))
    if diff is None:
        return "–"
    if lo is None or hi is None:
        return f"{diff:+.2f}{unit} (no interval: fewer than 2 runs a side)"
    if lo == hi == diff == 0:
        return "the same in every run (0.00)"
    interval = f"{diff:+.2f}{unit} [{lo:+.2f}, {hi:+.2f}]"
    if lo > 0:
        return f"{higher}: {interval}"
    if hi < 0:
        return f"{lower}: {interval}"
    return f"not told apart: {interval}"


def campaign_section(name: str, report: Mapping[str, Any], link_root: str) -> str:
    """The page's section for one campaign."""
    runs = report.get("runs", [])
    terrains = [t for t in TERRAIN_NAMES if any(f"{t}_mean" in r for r in report.get("speed", []))]
    trained_on = sorted({str(r.get("train terrain")) for r in runs})
    steps = sorted({r.get("steps") for r in runs if isinstance(r.get("steps"), int)})
    md = [f"## {name}\n\n"]
    md.append(
        f"{len(runs)} run(s), trained on {', '.join(trained_on) or '–'} for "
        f"{', '.join(f'{s:,}' for s in steps) or '–'} steps. "
        f"[Report]({link_root}/{name}/{REPORT_DIR}/report.md), "
        f"[campaign]({link_root}/{name}/campaign.toml).\n\n"
    )
    falls = {r["method"]: r for r in report.get("fall_rate", [])}
    speeds = report.get("speed", [])
    if speeds and terrains:
        md.append("Mean speed in m/s (fall rate) over each method's seeds:\n\n")
        md.append("| method | seeds | " + " | ".join(terrains) + " |\n")
        md.append("|---|---|" + "---|" * len(terrains) + "\n")
        for row in speeds:
            seeds = max((row.get(f"{t}_n") or 0) for t in terrains)
            cells = [_cell(row, falls.get(row["method"]), t) for t in terrains]
            md.append(f"| {row['method']} | {seeds} | " + " | ".join(cells) + " |\n")
        md.append("\n")
        figure = Path(link_root) / name / REPORT_DIR / "speed_per_terrain.png"
        md.append(f"![{name}: speed per terrain]({figure.as_posix()})\n\n")
    diffs = report.get("differences", [])
    if diffs:
        base = report.get("baseline") or diffs[0].get("baseline")
        md.append(f"Each method − {base}, per terrain (80 % interval over seeds):\n\n")
        md.append("| method | terrain | speed (m/s) | fall rate |\n|---|---|---|---|\n")
        for row in diffs:
            speed = _verdict(row, "speed", "", "slower", "faster")
            fall = _verdict(row, "fall_rate", "", "falls less", "falls more")
            md.append(f"| {row['method']} | {row['terrain']} | {speed} | {fall} |\n")
        md.append("\n")
    return "".join(md)


def results_page(reports: Mapping[str, Mapping[str, Any]], link_root: str = "experiments") -> str:
    """The whole page: the headline campaigns first, then the others by name."""
    order = [n for n in HEADLINE if n in reports] + sorted(set(reports) - set(HEADLINE))
    md = [
        "# Results\n\n",
        "Generated by `htssac results` from the results stores under `docs/experiments/` "
        "(each campaign's `report/report.json`); do not edit by hand. Speeds are forward "
        "distance over the full 10 s run, also after a fall "
        "([design.md](design.md#evaluation)). Campaigns: "
        + ", ".join(f"[{n}](#{n})" for n in order)
        + ".\n\n",
    ]
    md += [campaign_section(n, reports[n], link_root) for n in order]
    return "".join(md).rstrip() + "\n"


def rebuild_reports(
    root: str | os.PathLike[str] = EXPERIMENTS, log: Callable[[str], None] | None = print
) -> list[Path]:
    """Rebuild every campaign's report (tables and figures) under ``root`` from its
    store, each against its campaign's ``report_baseline``: what ``htssac sweep`` does
    at its end, for all campaigns at once.  Returns the report folders rebuilt."""
    from .campaign import CAMPAIGN_FILE, load_campaign
    from .report import rebuild_store_report
    from .store import ResultsStore

    rebuilt = []
    for path in sorted(Path(root).glob(f"*/{CAMPAIGN_FILE}")):
        campaign = load_campaign(path)
        report = rebuild_store_report(ResultsStore(campaign.store), campaign.report_baseline, log)
        if report is not None:
            rebuilt.append(report)
    return rebuilt


def write_results(
    out: str | os.PathLike[str] = RESULTS_PAGE,
    root: str | os.PathLike[str] = EXPERIMENTS,
    check: bool = False,
) -> bool:
    """Write the page (``check``: only compare); returns whether the file was current."""
    out = Path(out)
    link_root = os.path.relpath(Path(root), out.parent).replace(os.sep, "/")
    text = results_page(campaign_reports(root), link_root)
    current = out.is_file() and out.read_text() == text
    if not check and not current:
        atomic_write_text(out, text)
    return current
