"""``htssac evaluate``: forward runs of a trained policy on the four terrains."""

from __future__ import annotations

import argparse
from pathlib import Path

from htssac.choices import CHECKPOINT_CHOICES, STORED
from htssac.evaluation import EVAL_CHECKPOINT, EVAL_EPISODES, EVAL_STEPS, EVAL_TERRAINS

HELP = "evaluate a trained run on terrains: speed, falls, yaw MSE, Y deviation, traces, plots"
DESCRIPTION = (
    "Run the deterministic policy of RUN_DIR forward on each terrain and write, under "
    "RUN_DIR/eval/, tables (Markdown, CSV) of average forward speed (distance / full run "
    "duration), fall rate, steps survived, yaw-angle MSE, Y deviation and variance, energy; "
    "PNG plots (speed curve, path, roll/pitch/yaw, foot-contact timeline, joints, energy) "
    "and optionally a GIF, and the actor it evaluated (eval/policy.pt).  A stored run (a "
    "results store's copy: no checkpoints/) is evaluated from that actor; --recheck runs "
    "its stored evaluation again and says whether every number comes out the same.  "
    "--harder evaluates on the harder terrains of the record (slope 15°, steps 7 cm, rough "
    "8 cm: the curriculum's top level) into RUN_DIR/eval-harder/."
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "run_dir",
        help="a run folder: a trained one (config.json, checkpoints/) or a stored one "
        "(config.json, eval/policy.pt)",
    )
    parser.add_argument(
        "--terrains", default=EVAL_TERRAINS, help="all, or a comma list of flat,slope,stairs,rough"
    )
    parser.add_argument("--steps", type=int, default=EVAL_STEPS, help="control steps per run")
    parser.add_argument("--episodes", type=int, default=EVAL_EPISODES, help="runs per terrain")
    parser.add_argument("--seed", type=int, default=0, help="seed of episode 0 (then +1, ...)")
    parser.add_argument(
        "--checkpoint",
        choices=(*CHECKPOINT_CHOICES, STORED),
        default=argparse.SUPPRESS,
        help=(
            "latest: the last checkpoint; best: the best evaluated epoch's (checkpoints/best.pt); "
            "confirmed: the epoch htssac confirm chose (checkpoints/confirmed.pt); stored: the "
            f"actor of the last evaluation (eval/policy.pt). Default: {EVAL_CHECKPOINT}, or "
            "stored for a run without checkpoints/"
        ),
    )
    parser.add_argument(
        "--recheck",
        action="store_true",
        help="evaluate the stored actor again with the stored settings (eval/eval.json) into "
        "--out (omitted: a temporary folder) and compare every summary number; exit 1 if "
        "any differs",
    )
    parser.add_argument(
        "--harder",
        action="store_true",
        help="the harder terrains (slope 15°, steps 7 cm, rough 8 cm) instead of the "
        "evaluation sizes (10°, 4 cm, 5 cm), into RUN_DIR/eval-harder; with --recheck: "
        "recheck that evaluation",
    )
    parser.add_argument("--gif", action="store_true", help="also write a GIF of episode 0")
    parser.add_argument(
        "--out",
        default=argparse.SUPPRESS,
        help="output folder (omitted: RUN_DIR/eval, with --harder RUN_DIR/eval-harder)",
    )


def run(args: argparse.Namespace) -> int:
    from htssac.evaluation import evaluate_run, harder_terrain_params, parse_terrains
    from htssac.training.run_folder import CHECKPOINT_DIR, HARDER_EVAL_DIR

    if args.recheck:
        return _recheck(args)
    checkpoint = getattr(args, "checkpoint", None)
    if checkpoint is None:
        stored_only = not (Path(args.run_dir) / CHECKPOINT_DIR).is_dir()
        checkpoint = STORED if stored_only else EVAL_CHECKPOINT
    out = getattr(args, "out", None)
    if args.harder and out is None:
        out = Path(args.run_dir) / HARDER_EVAL_DIR
    evaluate_run(
        args.run_dir,
        terrains=parse_terrains(args.terrains),
        steps=args.steps,
        episodes=args.episodes,
        gif=args.gif,
        seed=args.seed,
        out_dir=out,
        checkpoint=checkpoint,
        terrain_params=harder_terrain_params() if args.harder else None,
    )
    return 0


def _recheck(args: argparse.Namespace) -> int:
    import tempfile

    from htssac.evaluation import RECHECK_DIGITS, recheck_run
    from htssac.training.run_folder import EVAL_DIR, HARDER_EVAL_DIR

    given = [f"--{k}" for k in ("checkpoint", "gif") if getattr(args, k, False)]
    if given:
        raise ValueError(f"--recheck takes the stored actor and settings; drop {', '.join(given)}")
    evaluation = HARDER_EVAL_DIR if args.harder else EVAL_DIR
    with tempfile.TemporaryDirectory(prefix="htssac-recheck-") as scratch:
        differences = recheck_run(
            args.run_dir, getattr(args, "out", scratch), evaluation=evaluation
        )
    if differences:
        print(f"recheck: {len(differences)} number(s) differ from the stored evaluation:")
        for line in differences:
            print(f"  {line}")
        return 1
    print(
        f"recheck: the stored evaluation of {args.run_dir} ({evaluation}/) is reproduced "
        f"(every summary number to {RECHECK_DIGITS} significant digits)"
    )
    return 0
