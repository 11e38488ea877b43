"""``htssac sweep``: algorithms × seeds × terrains as Ray tasks, resumable."""

from __future__ import annotations

import argparse

from htssac.choices import CHECKPOINT_CHOICES
from htssac.evaluation import CONFIRM_TOP, EVAL_CHECKPOINT, EVAL_EPISODES, EVAL_STEPS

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
    "every stored run; a finished campaign trains nothing and needs no Ray. --campaign "
    "FILE takes the runs, their evaluation and the store from a campaign file "
    "(docs/experiments/<campaign>/campaign.toml; see htssac.experiments.campaign; a group with reuse "
    "takes another campaign's runs of the same settings from its store, never trained "
    "twice), and --max-runs N "
    "trains only the next N runs of it, so that a long campaign is finished a few runs a "
    "session by re-running the same command; --only PATTERNS (e.g. 'ppo-*') trains only "
    "the runs whose names match, to pick runs that fit the time at hand. --dry-run prints "
    "what the same command would do (each run stored, skipped, to run, later, in use, to "
    "adopt or waiting, with its "
    "state and step in OUT) and changes nothing."
)

_RUN_OPTIONS = ("algos", "seeds", "terrains", "store", "tag", "total_steps", "config", "set",
                "layout", "eval_terrains")  # fmt: skip
"""What a campaign file gives instead of the command line."""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--campaign",
        default=argparse.SUPPRESS,
        help="campaign file (or its folder): the runs, their evaluation and the results store",
    )
    parser.add_argument(
        "--algos", default=argparse.SUPPRESS, help="comma list, e.g. sac,td-sac,hts-sac"
    )
    parser.add_argument(
        "--seeds", default=argparse.SUPPRESS, help="comma list or range, e.g. 0-4 (default 0,1,2)"
    )
    parser.add_argument(
        "--terrains",
        default=argparse.SUPPRESS,
        help="comma list of training terrains, or all (default flat)",
    )
    parser.add_argument("--out", required=True, help="sweep folder (the run folders, checkpoints)")
    parser.add_argument(
        "--max-runs",
        type=int,
        default=argparse.SUPPRESS,
        help="train at most N of the runs still to do (in plan order); the rest wait for "
        "the next invocation",
    )
    parser.add_argument(
        "--only",
        default=argparse.SUPPRESS,
        metavar="PATTERNS",
        help="comma list of run names or shell patterns, e.g. 'ppo-*,td3-flat-s0': train "
        "only the runs still to do that match (before --max-runs); the rest wait",
    )
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="print the plan (stored, skipped, to run, later, ...; each run's state and step in "
        "OUT) and exit: nothing is trained, written or removed, and Ray is not started",
    )
    parser.add_argument(
        "--store",
        default=argparse.SUPPRESS,
        help="results store: keep each finished run's small results in STORE/runs/<run>/",
    )
    parser.add_argument(
        "--tag",
        default=argparse.SUPPRESS,
        help="variant name appended to the run names and report labels, e.g. h512",
    )
    parser.add_argument("--total-steps", type=int, default=argparse.SUPPRESS, help="steps per run")
    parser.add_argument(
        "--config",
        default=argparse.SUPPRESS,
        help="a recipe (paper, flat-walking) or a TOML config file: the base of every run",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=argparse.SUPPRESS,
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
        "--eval-steps", type=int, default=EVAL_STEPS, help="control steps per evaluation run"
    )
    parser.add_argument(
        "--eval-episodes", type=int, default=EVAL_EPISODES, help="evaluation runs per terrain"
    )
    parser.add_argument(
        "--eval-checkpoint",
        choices=CHECKPOINT_CHOICES,
        default=EVAL_CHECKPOINT,
        help=(
            "the policy evaluated: the last checkpoint, the best evaluated epoch's, or the "
            f"epoch htssac confirm chooses among the best {CONFIRM_TOP} (needs keep_epochs = true)"
        ),
    )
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
    from htssac.experiments.sweep import run_sweep

    max_runs = getattr(args, "max_runs", None)
    if max_runs is not None and max_runs < 1:
        raise ValueError(f"--max-runs must be at least 1, got {max_runs}")
    if getattr(args, "campaign", None):
        from htssac.experiments.campaign import load_campaign

        given = [o for o in _RUN_OPTIONS if getattr(args, o, None)]
        if given:
            flags = ", ".join("--" + o.replace("_", "-") for o in given)
            raise ValueError(f"with --campaign the campaign file gives the runs; drop {flags}")
        campaign = load_campaign(args.campaign, cpus_per_run=args.cpus_per_run)
        specs, evaluate, store = campaign.specs, campaign.evaluate, campaign.store
        report_baseline = campaign.report_baseline
        if args.gpus_per_run > 0:
            specs = [on_gpu(spec) for spec in specs]
    else:
        if not getattr(args, "algos", None):
            raise ValueError("give --algos (e.g. sac,hts-sac) or --campaign FILE")
        specs, evaluate = _plan_from_options(args), _evaluate_from_options(args)
        store = getattr(args, "store", None)
        report_baseline = None
    summary = run_sweep(
        args.out,
        specs,
        address=getattr(args, "address", None),
        num_cpus=getattr(args, "num_cpus", None),
        cpus_per_run=args.cpus_per_run,
        gpus_per_run=args.gpus_per_run,
        evaluate=evaluate,
        ship_code=args.ship_code,
        store=store,
        max_runs=max_runs,
        dry_run=args.dry_run,
        only=args.only.split(",") if getattr(args, "only", None) is not None else None,
        report_baseline=report_baseline,
    )
    return 1 if summary["counts"].get("failed") else 0


def on_gpu(spec):
    """``spec`` trained on CUDA (a run given a GPU share by --gpus-per-run)."""
    import dataclasses

    if spec.config.device != "auto":
        return spec
    return dataclasses.replace(spec, config=spec.config.with_overrides({"device": "cuda"}))


def _plan_from_options(args: argparse.Namespace) -> list:
    from htssac.experiments.sweep import plan_runs
    from htssac.training import TrainConfig

    base = TrainConfig.from_toml(args.config) if getattr(args, "config", None) else TrainConfig()
    overrides = {}
    for item in getattr(args, "set", None) or []:
        if "=" not in item:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        overrides[key.strip()] = value.strip()
    if args.gpus_per_run > 0 and "device" not in overrides:
        overrides["device"] = "cuda"
    return plan_runs(
        args.algos,
        getattr(args, "seeds", "0,1,2"),
        getattr(args, "terrains", "flat"),
        base_config=base,
        total_steps=getattr(args, "total_steps", None),
        layout=getattr(args, "layout", None),
        overrides=overrides,
        cpus_per_run=args.cpus_per_run,
        tag=getattr(args, "tag", ""),
    )


def _evaluate_from_options(args: argparse.Namespace) -> dict | None:
    if not getattr(args, "eval_terrains", None):
        return None
    from htssac.evaluation import evaluation_settings

    return evaluation_settings(
        args.eval_terrains, args.eval_steps, args.eval_episodes, args.eval_checkpoint
    )
