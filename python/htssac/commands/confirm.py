"""``htssac confirm``: score a run's best few epochs again on validation runs."""

from __future__ import annotations

import argparse

from htssac.evaluation import CONFIRM_EPISODES, CONFIRM_TOP, EVAL_STEPS, VALIDATION_SEED

HELP = "re-score a run's best epochs on validation runs; keep the best on them as confirmed.pt"
DESCRIPTION = (
    "best.pt is the epoch that ranked first on a few evaluation runs during training, "
    "which partly picks the luckiest epoch. This takes the TOP epochs by that ranking "
    "(walk rate, then speed, then return), runs each forward EPISODES more times on the "
    "run's training terrain with episode seeds from SEED on (apart from `htssac "
    "evaluate`'s, which start at 0), and copies the one that walked most often (then "
    "fastest) to RUN_DIR/checkpoints/confirmed.pt, with the scores in RUN_DIR/confirm.json. "
    "Evaluate it with `htssac evaluate RUN_DIR --checkpoint confirmed`. The run must have "
    "been trained with keep_epochs = true, which keeps every epoch's policy."
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", help="a run folder trained with keep_epochs = true")
    parser.add_argument("--top", type=int, default=CONFIRM_TOP, help="epochs scored again")
    parser.add_argument(
        "--episodes", type=int, default=CONFIRM_EPISODES, help="validation runs per epoch"
    )
    parser.add_argument(
        "--seed", type=int, default=VALIDATION_SEED, help="seed of validation run 0 (then +1, ...)"
    )
    parser.add_argument("--steps", type=int, default=EVAL_STEPS, help="control steps per run")


def run(args: argparse.Namespace) -> int:
    from htssac.evaluation import confirm_run

    confirm_run(
        args.run_dir, top=args.top, episodes=args.episodes, seed=args.seed, steps=args.steps
    )
    return 0
