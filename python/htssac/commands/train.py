"""``htssac train``: train SAC, TD-SAC, HTS-SAC, TD3, DDPG or PPO, or resume a run."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from htssac.choices import ALGOS, TRAINING_TERRAINS
from htssac.training.run_folder import CONFIG_FILE

HELP = "train an agent (sac, td-sac, hts-sac, td3, ddpg, ppo) or resume a run"
DESCRIPTION = (
    "Train one agent into a run folder (config.json, metrics.csv, tensorboard/, "
    "checkpoints/, layout.json, replay.npz, status.json). Settings come from the defaults, "
    "then --config FILE (TOML), then the explicit flags, then --set KEY=VALUE. "
    "`htssac train --resume RUN_DIR` continues a killed run from its last checkpoint."
)


# flag -> config key, for the explicit flags (None = not given)
_FLAGS = {
    "algo": "algo",
    "terrain": "terrain",
    "layout": "layout",
    "encoder": "encoder",
    "total_steps": "total_steps",
    "seed": "seed",
    "env_id": "env_id",
    "device": "device",
}


def configure(parser: argparse.ArgumentParser) -> None:
    # SUPPRESS: an absent flag leaves the config value alone (and the help shows the
    # config's default in the text instead of a misleading "default: None")
    arg = dict(default=argparse.SUPPRESS)
    parser.add_argument("--algo", choices=ALGOS, help="algorithm (config default: sac)", **arg)
    parser.add_argument(
        "--terrain",
        choices=TRAINING_TERRAINS,
        help="Laikago terrain (config default: flat); curriculum: all four in a mixture "
        "with a difficulty curriculum ([env_options.curriculum] sets it up)",
        **arg,
    )
    parser.add_argument(
        "--layout", metavar="JSON", help="history layout JSON (required by hts-sac)", **arg
    )
    parser.add_argument(
        "--encoder",
        choices=("flat", "grouped"),
        help="HTS-SAC input network (config default: flat)",
        **arg,
    )
    parser.add_argument(
        "--total-steps",
        type=int,
        metavar="N",
        help="environment steps (config default: epochs x steps_per_epoch)",
        **arg,
    )
    parser.add_argument("--out", metavar="RUN_DIR", help="run folder to create", **arg)
    parser.add_argument(
        "--config",
        metavar="RECIPE|FILE",
        help="a packaged recipe by name (paper: the project's recipe; flat-walking) or a TOML "
        "config file",
        **arg,
    )
    parser.add_argument("--seed", type=int, help="random seed (config default: 0)", **arg)
    parser.add_argument(
        "--env-id", metavar="ID", help="gymnasium id (config default: htssac/Laikago-v0)", **arg
    )
    parser.add_argument(
        "--device", help="auto (CUDA when present), cpu or cuda[:N] (config default: auto)", **arg
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override any config key (TOML value syntax), e.g. --set gamma=0.999",
    )
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR", **arg)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _overrides(args: argparse.Namespace) -> dict:
    out = {key: getattr(args, flag) for flag, key in _FLAGS.items() if hasattr(args, flag)}
    if getattr(args, "no_progress", False):
        out["progress"] = False
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        out[key.strip()] = value.strip()
    return out


def run(args: argparse.Namespace) -> int:
    from htssac.training import TrainConfig, train
    from htssac.training.config import normalize_key

    overrides = _overrides(args)
    if getattr(args, "resume", None):
        run_dir = Path(args.resume)
        for flag in ("out", "config"):
            if getattr(args, flag, None):
                raise ValueError(
                    f"--{flag} cannot be combined with --resume: a resumed run keeps its "
                    "folder and its config.json (change settings with --set)"
                )
        if not (run_dir / CONFIG_FILE).is_file():
            raise FileNotFoundError(f"no run to resume in {run_dir} (config.json missing)")
        # the run keeps its own layout.json; train() refuses the other settings a run
        # cannot change (environment, networks, seed) by comparing with config.json
        if "layout" in {normalize_key(k) for k in overrides}:
            raise ValueError("cannot change ['layout'] of an existing run on resume")
        # --no-progress holds for this invocation only, not for every later resume
        overrides.setdefault("progress", True)
        config = TrainConfig.from_json(run_dir / CONFIG_FILE).with_overrides(overrides)
        summary = train(config, run_dir, resume=True)
    else:
        out = getattr(args, "out", None)
        if not out:
            raise ValueError("--out RUN_DIR is required (or --resume RUN_DIR)")
        path = getattr(args, "config", None)
        config = TrainConfig.from_toml(path) if path else TrainConfig()
        config = config.with_overrides(overrides, source="command line")
        summary = train(config, out)
    shown = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in summary.items()}
    print(json.dumps(shown))
    return 0
