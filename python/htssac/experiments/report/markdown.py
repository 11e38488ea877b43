"""The report's Markdown (``report.md``), section by section, and its HTML twin."""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from typing import Any

from htssac.outputs import markdown_table, tidy_markdown

from .figures import Figures
from .runs import RunInfo
from .tables import DIFFERENCE_COLUMNS, ReportTables


def report_markdown(
    title: str,
    runs: Sequence[RunInfo],
    groups: Mapping[str, list[RunInfo]],
    terrains: Sequence[str],
    baseline: str | None,
    tables: ReportTables,
    figures: Figures,
) -> str:
    """The whole ``report.md``: the runs, training, walking and input width, then the
    per-terrain evaluations where runs were evaluated."""
    md = [f"# {title}\n"]
    md.append(
        f"{len(runs)} run(s), {len(groups)} method(s): "
        + ", ".join(f"{k} ×{len(v)}" for k, v in groups.items())
        + ".\n"
    )
    md += _runs_section(runs, tables.runs)
    md += _training_sections(tables, figures)
    md += _walking_section(tables.walking, figures)
    md += _width_section(tables.input_width, figures)
    if terrains:
        t_cols = ["method", *terrains, "all terrains"]
        md += _speed_sections(tables, t_cols, baseline)
        md += _stability_sections(tables, t_cols, figures)
        md += _energy_section(tables, t_cols)
    else:
        md.append("\nNo run has evaluation tables (eval/summary.csv); run `htssac evaluate`.\n")
    return tidy_markdown("".join(md))


def _runs_section(runs: Sequence[RunInfo], run_rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Every run with its state and where it trained, its folder, and why failed ones failed."""
    md = ["## Runs\n"]
    md.append(markdown_table(run_rows, [c for c in run_rows[0] if c != "path"]))
    md.append(
        "\nWall time is summed over a run's training sessions; `trained on` names their "
        "machines (`–`: not recorded), since one 2-CPU machine can run the same steps 3x "
        "slower than another.\n"
    )
    md.append("\nFolders: " + ", ".join(f"`{r.path}`" for r in runs) + "\n")
    failed = [r for r in runs if r.state == "failed"]
    if failed:
        md.append("\nFailed runs:\n")
        md.extend(f"- `{r.name}`: {r.error or 'no error text'}\n" for r in failed)
    return md


def _training_sections(tables: ReportTables, figures: Figures) -> list[str]:
    """The reward curves (Fig. 6) and the final rewards (Table 3)."""
    md = ["\n## Training reward (Fig. 6)\n"]
    if figures.curves:
        md.append("![reward curves](reward_curves.png)\n")
        md.append(
            "\nMean over seeds with the 80% confidence band of the mean (Student t); curves are "
            "interpolated onto the step range common to a method's runs.\n"
        )
    else:
        md.append("No run has a reward curve in metrics.csv yet.\n")
    md.append("\n## Final rewards (Table 3)\n")
    md.append(
        markdown_table(tables.final_rewards, ["method", "runs", "final return", "best", "paper"])
    )
    md.append(
        "\nMean ± sample std over runs of the last logged return (the reward-curve column "
        "above); `paper`: the paper's final cumulative training rewards, 20 runs each.\n"
    )
    return md


def _walking_section(walk_rows: Sequence[Mapping[str, Any]], figures: Figures) -> list[str]:
    """Whether each method walks on flat, and how soon it learnt to (issue 14's question)."""
    from htssac.evaluation import EVAL_STEPS
    from htssac.evaluation import MAX_WALKING_FALL_RATE as max_fall
    from htssac.evaluation import WALK_SPEED as walk_speed

    md = ["\n## Does it walk? Flat ground, mean over seeds, and time to walk\n"]
    md.append(_walking_table(walk_rows))
    if figures.walking:
        md.append("\n![learning to walk](walking_curves.png)\n")
    md.append(
        f"\nA method walks when the mean flat speed of its seeds evaluated on flat is ≥ "
        f"{walk_speed} m/s and their mean flat fall rate ≤ {max_fall:.0%}; the fall rate's "
        "80% interval is Student's t over seeds, clipped to [0, 1]: an interval that holds "
        f"{max_fall:.0%} leaves the verdict to more seeds or runs. Time to walk: "
        "the training step and wall time (summed over a run's sessions, each on its own "
        "machine) of a run's first training evaluation with a walking run (the full "
        f"{EVAL_STEPS}-step run without a fall at ≥ {walk_speed} m/s), median over the runs "
        f"that walked; only runs trained on flat with {EVAL_STEPS}-step evaluations are "
        "timed. The figure shows those runs' training evaluations (the deterministic "
        "policy of each epoch), mean and 80% band over seeds.\n"
    )
    return md


def _width_section(width_rows: Sequence[Mapping[str, Any]], figures: Figures) -> list[str]:
    """Input width against reward and speed (Table 6), where the methods differ in it."""
    if not width_rows:
        return []
    md = ["\n## Input width against reward and speed (Table 6)\n"]
    if figures.width:
        md.append("![input width](input_width.png)\n\n")
    md.append(
        markdown_table(
            width_rows,
            ["method", "input width", "runs", "final return", "flat speed (m/s)", "flat fall rate"],
        )
    )
    md.append(
        "\nInput width: the policy's input (`layout.json`: every channel's history "
        "length, summed); mean ± sample std over seeds of the final return (as in "
        "Table 3) and of the flat evaluation's speed and fall rate.\n"
    )
    return md


def _speed_sections(tables: ReportTables, t_cols: Sequence[str], baseline: str | None) -> list[str]:
    """Speed per terrain (Fig. 10) and each method − the baseline."""
    md = ["\n## Average forward speed per terrain, m/s (Fig. 10)\n"]
    md.append("![speed per terrain](speed_per_terrain.png)\n\n")
    md.append(markdown_table(tables.per_terrain["speed"][0], [*t_cols, "paper"]))
    md.append(
        "\nSpeed = forward distance / the full run's duration (steps × dt), also for runs "
        "that fell early; `paper`: the paper's average over all terrains (DDPG and PPO did "
        "not converge there).\n"
    )
    if tables.differences:
        md.append(f"\n## Each method − {baseline}, per terrain\n")
        md.append(_difference_table(tables.differences))
        md.append(
            f"\nDifference of the means over seeds (method − {baseline}) with Welch's "
            "80% interval, of the speed, the fall rate and the energy per metre; an "
            "interval that holds 0 does not tell the two apart. – where a side has no "
            "value; no interval where a side has one seed.\n"
        )
    return md


def _stability_sections(tables: ReportTables, t_cols: Sequence[str], figures: Figures) -> list[str]:
    """Falls, peak tilt, yaw and lateral errors per terrain (Table 5), and the paths,
    heading and foot contacts of episode 0 (Figs. 11–14)."""
    from htssac.envs import MAX_TILT

    shown = {name: rows for name, (rows, _) in tables.per_terrain.items()}
    md = ["\n## Fall rate per terrain\n"]
    md.append("![fall rate and errors per terrain](stability_per_terrain.png)\n\n")
    md.append(markdown_table(shown["fall_rate"], t_cols))
    md.append(
        _table_pair(
            "Peak roll and peak pitch per terrain, rad",
            ("Peak roll", shown["peak_roll"]),
            ("Peak pitch", shown["peak_pitch"]),
            t_cols,
        )
    )
    md.append(
        "\nThe largest |roll| and |pitch| of each evaluation run, mean over a seed's runs, "
        "then mean ± std over seeds; a run that tipped over passes the fall rule's "
        f"{MAX_TILT} rad limit at its last step, so read them beside the fall rate. – where "
        "the runs were evaluated before these columns existed.\n"
    )
    md.append("\n## Yaw-angle MSE per terrain, rad² (Table 5)\n")
    md.append(markdown_table(shown["yaw_mse"], t_cols))
    md.append(
        _table_pair(
            "Lateral (Y) deviation and its variance per terrain, m and m² (Table 5)",
            ("Mean lateral deviation |y − y₀| (m)", shown["y_deviation"]),
            ("Variance of y (m²)", shown["y_variance"]),
            t_cols,
        )
    )
    if figures.trajectories:
        md.append("\n## Paths and heading, evaluation episode 0 (Figs. 11–13)\n")
        md.append("![paths and yaw](trajectories.png)\n")
    if figures.gait:
        md.append("\n## Foot contacts on flat (Fig. 14)\n")
        md.append("![gait](gait_flat.png)\n")
    return md


def _energy_section(tables: ReportTables, t_cols: Sequence[str]) -> list[str]:
    """Energy per run and per metre forward per terrain (Figs. 17–19)."""
    md = [
        _table_pair(
            "Energy per run (J) and per metre forward (J/m) per terrain (Figs. 17–19)",
            ("Energy per run (J)", tables.per_terrain["energy"][0]),
            ("Energy per metre forward (J/m)", tables.per_terrain["energy_per_metre"][0]),
            t_cols,
        )
    ]
    md.append("\n![energy per terrain](energy_per_terrain.png)\n")
    md.append(
        "\nEnergy = Σ|τ·ω|·dt over a run (it ends at a fall); per metre = all runs' "
        "energy over all runs' forward distance (the cost of transport), blank where "
        "the robot went nowhere.\n"
    )
    return md


def _difference_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """:func:`.tables.difference_rows` as the report's Markdown table: each difference
    with its 80% interval."""

    def shown(row: Mapping[str, Any], key: str, digits: int) -> str:
        diff, low, high = (row[f"{key}{s}"] for s in ("_diff", "_ci80_low", "_ci80_high"))
        if not math.isfinite(diff):
            return "–"
        if not (math.isfinite(low) and math.isfinite(high)):
            return f"{diff:+.{digits}f}"
        return f"{diff:+.{digits}f} [{low:+.{digits}f}, {high:+.{digits}f}]"

    headers = [header for _, _, header, _ in DIFFERENCE_COLUMNS]
    table = [
        {
            "method": row["method"],
            "terrain": row["terrain"],
            "seeds": f"{row['n']} vs {row['n_baseline']}",
            **{h: shown(row, key, d) for (_, key, h, d) in DIFFERENCE_COLUMNS},
        }
        for row in rows
    ]
    return markdown_table(table, ["method", "terrain", "seeds", *headers])


def _table_pair(
    heading: str,
    first: tuple[str, Sequence[Mapping[str, Any]]],
    second: tuple[str, Sequence[Mapping[str, Any]]],
    columns: Sequence[str],
) -> str:
    """A report section of two tables with the same columns, each under its label."""
    parts = [f"\n## {heading}\n"]
    for label, rows in (first, second):
        parts.append(f"\n{label}:\n\n{markdown_table(rows, columns)}")
    return "".join(parts)


def _walking_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """:func:`.tables.walking_rows` as the report's Markdown table."""

    def shown(value: float, digits: int) -> str:
        return f"{value:.{digits}f}" if math.isfinite(value) else "–"

    shown_rows = [
        {
            "method": row["method"],
            "seeds on flat": row["flat_n"],
            "flat speed (m/s)": shown(row["flat_speed"], 3),
            "flat fall rate": shown(row["flat_fall_rate"], 2),
            "fall rate, 80% interval": (
                f"[{row['flat_fall_rate_ci80_low']:.2f}, {row['flat_fall_rate_ci80_high']:.2f}]"
                if math.isfinite(row["flat_fall_rate_ci80_low"])
                else "–"
            ),
            "walks": {True: "yes", False: "no", None: "–"}[row["walks"]],
            "walked in training": f"{row['runs_walked_in_training']} of {row['timed_runs']}",
            "time to walk (steps)": shown(row["walk_step_median"], 0),
            "time to walk (min)": shown(row["walk_min_median"], 1),
        }
        for row in rows
    ]
    return markdown_table(shown_rows, list(shown_rows[0]))


def markdown_to_html(md: str, title: str) -> str:
    """A tiny Markdown → HTML conversion covering what :func:`report_markdown` writes."""
    body: list[str] = []
    table: list[str] = []

    def flush_table() -> None:
        if not table:
            return
        rows = [r.strip().strip("|").split(" | ") for r in table if not r.startswith("|---")]
        body.append("<table>")
        for i, cells in enumerate(rows):
            tag = "th" if i == 0 else "td"
            body.append(
                "<tr>"
                + "".join(f"<{tag}>{html.escape(c.strip())}</{tag}>" for c in cells)
                + "</tr>"
            )
        body.append("</table>")
        table.clear()

    for line in md.splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        flush_table()
        if line.startswith("# "):
            body.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("## "):
            body.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("!["):
            alt, src = line[2:].split("](", 1)
            body.append(f'<img alt="{html.escape(alt)}" src="{html.escape(src.rstrip(")"))}">')
        elif line.startswith("- "):
            body.append(f"<li>{html.escape(line[2:])}</li>")
        elif line.strip():
            body.append(f"<p>{html.escape(line)}</p>")
    flush_table()
    style = "table{border-collapse:collapse}td,th{border:1px solid #999;padding:2px 6px}"
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
    )
