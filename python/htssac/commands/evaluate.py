"""``htssac evaluate``: forward runs of a trained policy on the four terrains."""

from __future__ import annotations

import argparse

from htssac.choices import CHECKPOINT_CHOICES
from htssac.evaluation import EVAL_CHECKPOINT, EVAL_EPISODES, EVAL_STEPS, EVAL_TERRAINS

HELP = "evaluate a trained run on terrains: speed, falls, yaw MSE, Y deviation, traces, plots"
DESCRIPTION = (
    "Run the deterministic policy of RUN_DIR forward on each terrain and write, under "
    "RUN_DIR/eval/, tables (Markdown, CSV) of average forward speed (distance / full run "
    "duration), fall rate, steps survived, yaw-angle MSE, Y deviation and variance, energy; "
    "PNG plots (speed curve, path, roll/pitch/yaw, foot-contact timeline, joints, energy) "
    "and optionally a GIF."
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", help="a trained run folder (config.json, checkpoints/)")
    parser.add_argument(
        "--terrains", default=EVAL_TERRAINS, help="all, or a comma list of flat,slope,stairs,rough"
    )
    parser.add_argument("--steps", type=int, default=EVAL_STEPS, help="control steps per run")
    parser.add_argument("--episodes", type=int, default=EVAL_EPISODES, help="runs per terrain")
    parser.add_argument("--seed", type=int, default=0, help="seed of episode 0 (then +1, ...)")
    parser.add_argument(
        "--checkpoint",
        choices=CHECKPOINT_CHOICES,
        default=EVAL_CHECKPOINT,
        help=(
            "latest: the last checkpoint; best: the best evaluated epoch's (checkpoints/best.pt); "
            "confirmed: the epoch htssac confirm chose (checkpoints/confirmed.pt)"
        ),
    )
    parser.add_argument("--gif", action="store_true", help="also write a GIF of episode 0")
    parser.add_argument(
        "--out", default=argparse.SUPPRESS, help="output folder (omitted: RUN_DIR/eval)"
    )


def run(args: argparse.Namespace) -> int:
    from htssac.evaluation import evaluate_run, parse_terrains

    evaluate_run(
        args.run_dir,
        terrains=parse_terrains(args.terrains),
        steps=args.steps,
        episodes=args.episodes,
        gif=args.gif,
        seed=args.seed,
        out_dir=getattr(args, "out", None),
        checkpoint=args.checkpoint,
    )
    return 0
