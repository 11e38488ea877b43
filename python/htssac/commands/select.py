"""``htssac select``: knnmi's four conditions on a replay buffer, with report and grid."""

from __future__ import annotations

import argparse

HELP = "feature selection on a replay .npz: four MI conditions, report, layout, threshold grid"
DESCRIPTION = (
    "Run knnmi's four decision conditions (relevance, change rate, time-delay MI, "
    "redundancy) on the raw channels and rewards of a replay buffer. Writes selection.json, "
    "layout.json, PNG plots (Fig. 4/5 style, thresholds drawn), per-channel tables and, with "
    "--grid, the input width per threshold setting (Table 6) as Markdown and CSV, and "
    "each setting's layout as OUT/grid/<tag>.json."
)


def add_threshold_args(parser: argparse.ArgumentParser) -> None:
    """θ_a..θ_d, --auto and --alpha (shared with ``htssac pipeline``)."""
    g = parser.add_argument_group("thresholds (default: knnmi's defaults)")
    for key, what in (
        ("a", "relevance I(X_i;R)"),
        ("b", "change rate ΔI_j"),
        ("c", "time-delay MI D_i(d)"),
        ("d", "redundancy I(X_i;X_j)"),
    ):
        g.add_argument(
            f"--theta-{key}", type=float, default=argparse.SUPPRESS, help=f"threshold on {what}"
        )
    g.add_argument(
        "--auto", action="store_true", help="thresholds from permutation tests (ignores --theta-*)"
    )
    g.add_argument("--alpha", type=float, default=0.05, help="test level for --auto")
    g.add_argument(
        "--permutations", type=int, default=argparse.SUPPRESS, help="surrogates per test (--auto)"
    )


def thresholds_from_args(args: argparse.Namespace) -> dict[str, float] | str | None:
    """``"auto"``, a full θ dict, or ``None``; a partial set of θ is an error."""
    if getattr(args, "auto", False):
        return "auto"
    given = {k: getattr(args, k, None) for k in ("theta_a", "theta_b", "theta_c", "theta_d")}
    if all(v is None for v in given.values()):
        return None
    missing = [k for k, v in given.items() if v is None]
    if missing:
        raise ValueError(
            "give all four thresholds (--theta-a .. --theta-d) or none, missing "
            + ", ".join("--" + m.replace("_", "-") for m in missing)
        )
    return {k: float(v) for k, v in given.items()}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("buffer", help="replay buffer .npz (obs, rew, episode, channel_names)")
    parser.add_argument("--out", required=True, help="output folder for the selection report")
    add_threshold_args(parser)
    parser.add_argument(
        "--grid",
        default=argparse.SUPPRESS,
        help='threshold grid, e.g. "theta_c=0.1,0.2,0.3;theta_d=0.5,0.8" (others fixed)',
    )
    parser.add_argument("--max-delay", type=int, default=10, help="largest delay d for (c)")
    parser.add_argument("--k", type=int, default=3, help="KSG neighbours")
    parser.add_argument("--seed", type=int, default=0, help="seed (jitter, permutations)")
    parser.add_argument(
        "--max-samples",
        type=int,
        default=argparse.SUPPRESS,
        help="use the first N transitions only",
    )


def run(args: argparse.Namespace) -> int:
    from htssac.knnmi.selection import run_selection

    run_selection(
        args.buffer,
        args.out,
        thresholds=thresholds_from_args(args),
        grid=getattr(args, "grid", None),
        max_delay=args.max_delay,
        alpha=args.alpha,
        permutations=getattr(args, "permutations", None),
        k=args.k,
        seed=args.seed,
        max_samples=getattr(args, "max_samples", None),
    )
    return 0
