"""``htssac render``: an animation of a trained policy crossing the terrains."""

from __future__ import annotations

import argparse

from htssac.choices import CHECKPOINT_CHOICES, STORED
from htssac.evaluation import EVAL_STEPS

HELP = "animate a trained policy crossing the terrains, one after the other (GIF or MP4)"
DESCRIPTION = (
    "Run the deterministic policy of RUN_DIR once on each terrain (episode seed 0, as "
    "the evaluation's first run) and write the frames, captioned with the terrain, time "
    "and distance, as one animation. A stored run (a results store's copy, no "
    "checkpoints/) is drawn from the actor its evaluation ran (eval/policy.pt)."
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", help="a run folder or a stored run")
    parser.add_argument("--out", required=True, help="the animation file (.gif or .mp4)")
    parser.add_argument(
        "--terrains", default="all", help="all, or a comma list of flat,slope,stairs,rough"
    )
    parser.add_argument("--steps", type=int, default=EVAL_STEPS, help="control steps per terrain")
    parser.add_argument("--every", type=int, default=5, help="draw every N-th control step")
    parser.add_argument(
        "--checkpoint",
        choices=(*CHECKPOINT_CHOICES, STORED),
        default=argparse.SUPPRESS,
        help="the policy drawn (default: best, or stored for a run without checkpoints/)",
    )


def run(args: argparse.Namespace) -> int:
    from htssac.animation import animate_run

    runs = animate_run(
        args.run_dir,
        args.out,
        terrains=args.terrains,
        steps=args.steps,
        every=args.every,
        checkpoint=getattr(args, "checkpoint", None),
    )
    for r in runs:
        print(
            f"render {r['terrain']}: {r['distance']:.2f} m in {r['steps_survived']} steps"
            + (" (fell)" if r["fell"] else "")
        )
    print(f"render: wrote {args.out}")
    return 0
