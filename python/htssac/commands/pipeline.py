"""``htssac pipeline``: buffer → selection → HTS-SAC → evaluation → report (resumable)."""

from __future__ import annotations

import argparse

from htssac.pipeline import PROFILES, describe_profile

from .select import add_threshold_args, thresholds_from_args

HELP = "the paper's flow: SAC buffer, knnmi selection, HTS-SAC training, evaluation, report"
DESCRIPTION = (
    "Run the paper's flow into RUN_DIR: SAC on flat ground collects the initial replay "
    "buffer; knnmi's four conditions select channels and history lengths (report with "
    "plots and the threshold-grid table); HTS-SAC trains on the heterogeneous layout; the "
    "policy is evaluated on the terrains; a Markdown report compares the runs. Progress is "
    "printed per stage; re-running the same command skips finished stages and resumes an "
    "interrupted training. Every run trains the recipe 'paper' (or --config) with the "
    "profile's changes and --set on top; options left out take the profile's values. "
    "'quick' takes minutes on 2 CPU cores and writes every artefact; 'paper' trains the "
    "recipe's own budget (docs/learning/). "
    + ". ".join(describe_profile(name) for name in PROFILES)
    + "."
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="pipeline folder RUN_DIR")
    parser.add_argument(
        "--profile",
        choices=list(PROFILES),
        default="quick",
        help="the budget of every stage (the profiles are described above)",
    )
    parser.add_argument("--seed", type=int, default=argparse.SUPPRESS, help="seed of every stage")
    parser.add_argument(
        "--buffer-steps",
        type=int,
        default=argparse.SUPPRESS,
        help="transitions of the initial buffer",
    )
    parser.add_argument(
        "--collect-start-steps",
        type=int,
        default=argparse.SUPPRESS,
        help="uniform-random steps of the collecting SAC (default: the whole buffer, as the "
        "paper's 10,000 start steps; smaller lets SAC update while it collects)",
    )
    parser.add_argument(
        "--hts-steps", type=int, default=argparse.SUPPRESS, help="training steps per run"
    )
    parser.add_argument(
        "--encoder",
        choices=["flat", "grouped"],
        default=argparse.SUPPRESS,
        help="HTS-SAC input network (default: the recipe's)",
    )
    parser.add_argument(
        "--baselines",
        default=argparse.SUPPRESS,
        help="also train these with the same budget, e.g. sac,td-sac (default none)",
    )
    parser.add_argument(
        "--terrains", default=argparse.SUPPRESS, help="all, or a comma list of terrains"
    )
    parser.add_argument(
        "--eval-steps", type=int, default=argparse.SUPPRESS, help="control steps per run"
    )
    parser.add_argument(
        "--eval-episodes", type=int, default=argparse.SUPPRESS, help="runs per terrain"
    )
    parser.add_argument(
        "--gif", action="store_true", default=argparse.SUPPRESS, help="write rollout GIFs"
    )
    add_threshold_args(parser)
    parser.add_argument(
        "--max-delay", type=int, default=argparse.SUPPRESS, help="largest delay for (c)"
    )
    parser.add_argument(
        "--grid",
        default=argparse.SUPPRESS,
        help='threshold grid for Table 6 (default: θ_c, θ_d at ½×, 1×, 2×), e.g. "theta_c=0.1,0.3"',
    )
    parser.add_argument(
        "--config",
        default=argparse.SUPPRESS,
        help="training recipe (a packaged name or a TOML file) every run starts from "
        "(default: paper)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="training config override (repeatable), e.g. --set gamma=0.999",
    )


def run(args: argparse.Namespace) -> int:
    from htssac.pipeline import run_pipeline, settings_from_args

    thresholds = thresholds_from_args(args)
    a = vars(args)
    overrides = {
        "seed": a.get("seed"),
        "buffer_steps": a.get("buffer_steps"),
        "hts_steps": a.get("hts_steps"),
        "collect_start_steps": a.get("collect_start_steps"),
        "encoder": a.get("encoder"),
        "baselines": a.get("baselines"),
        "terrains": a.get("terrains"),
        "eval_steps": a.get("eval_steps"),
        "eval_episodes": a.get("eval_episodes"),
        "gif": a.get("gif"),
        "thresholds": thresholds,
        "alpha": a.get("alpha") if thresholds == "auto" else None,
        "permutations": a.get("permutations"),
        "max_delay": a.get("max_delay"),
        "grid": a.get("grid"),
        "config_path": a.get("config"),
    }
    settings = settings_from_args(args.profile, overrides, args.set)
    run_pipeline(args.out, settings)
    return 0
