"""docs/results.md: generated from the stores' reports, and kept current."""

from __future__ import annotations

import json
from pathlib import Path

from htssac.cli import main
from htssac.experiments.results import write_results

ROOT = Path(__file__).resolve().parents[1]


def test_the_committed_results_page_is_current():
    """CI's check: docs/results.md is what `htssac results` makes of the stores now."""
    assert write_results(ROOT / "docs" / "results.md", ROOT / "docs" / "experiments", check=True), (
        "docs/results.md is not current: run `htssac results` and commit it"
    )


DOCS_LIMIT_MB = 30
"""What docs/ may hold besides the stored actors (issue 45): traces and figures are kept
small where they are written (htssac.rollout.STORED_TRACE_CHANNELS, outputs.palette_png)."""


def test_docs_stay_small_besides_the_stored_actors():
    files = [p for p in (ROOT / "docs").rglob("*") if p.is_file() and p.suffix != ".pt"]
    megabytes = sum(p.stat().st_size for p in files) / 1e6
    assert megabytes <= DOCS_LIMIT_MB, f"docs/ holds {megabytes:.1f} MB besides the actors"


def _report(folder: Path, **over) -> None:
    speed = {"method": "HTS-SAC", "flat_mean": 1.5, "flat_n": 3, "slope_mean": 0.4, "slope_n": 3}
    fall = {"method": "HTS-SAC", "flat_mean": 0.1, "slope_mean": 1.0}
    diff = {"method": "HTS-SAC", "baseline": "SAC", "terrain": "flat", "speed_diff": 0.3,
            "speed_ci80_low": 0.1, "speed_ci80_high": 0.5, "fall_rate_diff": -0.1,
            "fall_rate_ci80_low": -0.3, "fall_rate_ci80_high": 0.1}  # fmt: skip
    report = {
        "runs": [{"train terrain": "curriculum", "steps": 150000}] * 3,
        "speed": [speed],
        "fall_rate": [fall],
        "baseline": "SAC",
        "differences": [diff, {**diff, "terrain": "slope", "speed_ci80_low": None}],
        **over,
    }
    (folder / "report").mkdir(parents=True)
    (folder / "report" / "report.json").write_text(json.dumps(report))


def test_a_campaign_section_says_what_differs_in_plain_words(tmp_path, capsys):
    experiments, page = tmp_path / "docs" / "experiments", tmp_path / "docs" / "results.md"
    _report(experiments / "mine")
    args = ["results", "--out", str(page), "--experiments", str(experiments)]
    assert main([*args, "--check"]) == 1  # nothing written yet
    assert main(args) == 0
    text = page.read_text()
    assert "## mine" in text and "3 run(s), trained on curriculum for 150,000 steps" in text
    assert "| HTS-SAC | 3 | 1.50 (0.10) | 0.40 (1.00) |" in text
    assert "| HTS-SAC | flat | faster: +0.30 [+0.10, +0.50] | not told apart: -0.10" in text
    assert "no interval: fewer than 2 runs a side" in text
    assert "(experiments/mine/report/speed_per_terrain.png)" in text
    capsys.readouterr()
    assert main([*args, "--check"]) == 0
    (experiments / "mine" / "report" / "report.json").write_text("{broken")
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "report.json: not a readable report" in err


def test_reports_rebuild_from_the_stores_in_the_same_command(tmp_path, capsys):
    """`htssac results --reports`: each campaign's report (tables, figures) from its store,
    then the page from the reports."""
    from test_report import fake_run

    store = tmp_path / "experiments" / "tiny"
    (store / "runs").mkdir(parents=True)
    (store / "campaign.toml").write_text(
        'title = "tiny"\nconfig = "flat-walking"\n[[group]]\nalgos = "sac"\nseeds = "0-1"\n'
    )
    for seed in (0, 1):
        fake_run(store / "runs", "sac", seed, 900, 0.5)
    page = tmp_path / "results.md"
    argv = ["results", "--reports", "--experiments", str(tmp_path / "experiments")]
    assert main([*argv, "--out", str(page)]) == 0
    assert (store / "report" / "report.json").is_file()
    assert (store / "report" / "speed_per_terrain.png").is_file()
    assert "## tiny" in page.read_text() and "tiny/report/speed_per_terrain.png" in page.read_text()
    assert main([*argv, "--check", "--out", str(page)]) == 2
    assert "pick one" in capsys.readouterr().err
