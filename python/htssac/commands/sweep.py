"""``htssac sweep``: algorithms × seeds × terrains as Ray tasks, resumable."""

from __future__ import annotations

import argparse

HELP = "method × seed × terrain sweep on Ray (local or cluster), resumable; compare reads it"
DESCRIPTION = (
    "Train every combination of --algos, --seeds and --terrains as one Ray task (with "
    "--cpus-per-run / --gpus-per-run) into OUT/<algo>-<terrain>-s<seed>/. A local Ray is "
    "started unless --address names a cluster. A failed run is recorded (status.json "
    "failed, error.txt) and the others go on; re-running the command skips finished runs "
    "and resumes interrupted or failed ones. Then: htssac compare OUT --out REPORT_DIR. "
    "With --store DIR (a results store kept in git, e.g. docs/experiments/<campaign>) each "
    "finished run's small results go to DIR/runs/<run>/, runs already there are skipped "
    "even on a fresh machine, partial ones are redone, and DIR/report/ is rebuilt from "
    "every stored run; a finished campaign trains nothing and needs no Ray."
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algos", required=True, help="comma list, e.g. sac,td-sac,hts-sac")
    parser.add_argument("--seeds", default="0,1,2", help="comma list or range, e.g. 0-4")
    parser.add_argument(
        "--terrains", default="flat", help="comma list of training terrains, or all"
    )
    parser.add_argument("--out", required=True, help="sweep folder (the run folders, checkpoints)")
    parser.add_argument(
        "--store",
        default=argparse.SUPPRESS,
        help="results store: keep each finished run's small results in STORE/runs/<run>/",
    )
    parser.add_argument(
        "--tag",
        default="",
        help="variant name appended to the run names and report labels, e.g. h512",
    )
    parser.add_argument("--total-steps", type=int, default=argparse.SUPPRESS, help="steps per run")
    parser.add_argument(
        "--config", default=argparse.SUPPRESS, help="TOML training config (base of every run)"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="config override (repeatable)",
    )
    parser.add_argument("--layout", default=argparse.SUPPRESS, help="layout JSON for hts-sac runs")
    parser.add_argument(
        "--eval-terrains",
        default=argparse.SUPPRESS,
        help="evaluate each finished run on these terrains (all or a comma list; omitted: no evaluation)",
    )
    parser.add_argument(
        "--eval-steps", type=int, default=1000, help="control steps per evaluation run"
    )
    parser.add_argument("--eval-episodes", type=int, default=1, help="evaluation runs per terrain")
    parser.add_argument(
        "--address",
        default=argparse.SUPPRESS,
        help="Ray cluster address, e.g. auto or ray://host:10001 (omitted: a local Ray)",
    )
    parser.add_argument(
        "--ship-code",
        action="store_true",
        help="with --address: upload this htssac package to the cluster's workers",
    )
    parser.add_argument(
        "--num-cpus", type=int, default=argparse.SUPPRESS, help="CPUs of the local Ray"
    )
    parser.add_argument("--cpus-per-run", type=float, default=1.0, help="num_cpus of each task")
    parser.add_argument("--gpus-per-run", type=float, default=0.0, help="num_gpus of each task")


def run(args: argparse.Namespace) -> int:
    from htssac.sweep import plan_runs, run_sweep
    from htssac.training import TrainConfig

    base = (
        TrainConfig.from_toml(getattr(args, "config", None))
        if getattr(args, "config", None)
        else TrainConfig()
    )
    overrides = {}
    for item in args.set:
        if "=" not in item:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        overrides[key.strip()] = value.strip()
    if args.gpus_per_run > 0 and "device" not in overrides:
        overrides["device"] = "cuda"
    specs = plan_runs(
        args.algos,
        args.seeds,
        args.terrains,
        base_config=base,
        total_steps=getattr(args, "total_steps", None),
        layout=getattr(args, "layout", None),
        overrides=overrides,
        cpus_per_run=args.cpus_per_run,
        tag=args.tag,
    )
    evaluate = None
    if getattr(args, "eval_terrains", None):
        from htssac.evaluation import parse_terrains

        evaluate = {
            "terrains": parse_terrains(getattr(args, "eval_terrains", None)),
            "steps": args.eval_steps,
            "episodes": args.eval_episodes,
        }
    summary = run_sweep(
        args.out,
        specs,
        address=getattr(args, "address", None),
        num_cpus=getattr(args, "num_cpus", None),
        cpus_per_run=args.cpus_per_run,
        gpus_per_run=args.gpus_per_run,
        evaluate=evaluate,
        ship_code=args.ship_code,
        store=getattr(args, "store", None),
    )
    return 1 if summary["counts"].get("failed") else 0
