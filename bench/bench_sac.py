"""Training throughput of htssac's SAC against Stable-Baselines3's SAC, in one run.

Both learn on the same environment with the same settings: 256×256 networks, batch 256,
one gradient update per environment step, automatic entropy tuning, Polyak 0.995 (SB3
tau 0.005), learning rate 3e-4, the same torch thread count.  Two figures per library:

* env steps/s: wall time of a training run of ``--steps`` steps (updates from step
  ``--warmup`` on; the random warm-up steps are excluded from the timing), i.e.
  environment stepping + action selection + replay + one update per step, for each
  update schedule of ``--update-every``: ``K`` updates after every ``K`` steps (SB3
  ``train_freq=K, gradient_steps=K``; htssac ``update_every=K``, whose default is 50);
* updates/s: the bare gradient-update loop on a filled buffer.

htssac variants (``--precisions``): ``fp32`` (the default trainer) and ``bf16`` (bf16
autocast products).  ``--collector inline process`` times htssac's trainer both ways in
the same run: inline (the default) and with its environment stepped in a collector
process (``collector = "process"``), which puts the second core to work; the process
variant's CPU-second figure counts the learner's process only.

Both libraries run under the same glibc malloc settings, the ones htssac's trainer sets
process-wide (``htssac.training.machine.keep_freed_memory``); they are set first thing.

Usage::

    OMP_NUM_THREADS=1 PYTHONPATH=python python bench/bench_sac.py --steps 3000
    OMP_NUM_THREADS=1 python bench/bench_sac.py --envs htssac/Laikago-v0 --precisions fp32 \
        --collector inline process --update-every 50 --steps 3000
    OMP_NUM_THREADS=2 PYTHONPATH=python python bench/bench_sac.py --threads 2 --update-every 1
    python bench/bench_sac.py --envs Pendulum-v1 --steps 2000 --updates 1000 --json out.json
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import tempfile
import time

import gymnasium as gym
import numpy as np
import torch

HIDDEN = (256, 256)
BATCH = 256


def _env_kwargs(env_id: str) -> dict:
    return {"terrain": "flat"} if env_id.startswith("htssac/") else {}


# ----- htssac -------------------------------------------------------------------------------------
VARIANTS = ("fp32", "bf16")


def _steps_key(precision: str, collector: str, every: int) -> str:
    """The figure's name: ``htssac_fp32_steps_per_s_every50`` inline (as before the
    process collector existed), ``htssac_fp32_process_steps_per_s_every50`` otherwise."""
    where = "" if collector == "inline" else f"{collector}_"
    return f"htssac_{precision}_{where}steps_per_s_every{every}"


@contextlib.contextmanager
def _variant(name: str):
    """The trainer's precision for variant ``name``."""
    yield name


def htssac_steps_per_s(
    env_id: str,
    warmup: int,
    steps: int,
    seed: int,
    variant: str = "fp32",
    every: int = 1,
    collector: str = "inline",
) -> np.ndarray:
    """Env steps/s of ``htssac.training.train`` over the updating part of a run.

    Every measuring function returns ``[per wall second, per CPU second]``: on a machine
    shared with other jobs the CPU-time figure is the steadier one.
    """
    from htssac.training import TrainConfig, train

    def run(total: int) -> np.ndarray:
        with _variant(variant) as precision:
            return run_precision(total, precision)

    def run_precision(total: int, precision: str) -> np.ndarray:
        cfg = TrainConfig(
            algo="sac", env_id=env_id, total_steps=total, steps_per_epoch=total,
            hidden_sizes=HIDDEN, batch_size=BATCH, lr=3e-4, polyak=0.995,
            start_steps=warmup, update_after=warmup, update_every=every,
            replay_size=max(total, 10_000), eval_episodes=0, save_replay=False,
            progress=False, seed=seed, device="cpu", env_options={}, precision=precision,
            torch_threads=torch.get_num_threads(),  # the trainer sets its own count
            collector=collector,
        )  # fmt: skip
        with tempfile.TemporaryDirectory() as d:
            t, c = time.perf_counter(), time.process_time()
            train(cfg, os.path.join(d, "run"))
            return np.array([time.perf_counter() - t, time.process_time() - c])

    # the difference of two runs removes set-up, warm-up and the final checkpoint
    return steps / np.maximum(run(warmup + steps) - run(warmup), 1e-9)


def htssac_updates_per_s(env_id: str, updates: int, seed: int, variant: str = "fp32") -> np.ndarray:
    from htssac.agents import SAC, ReplayBuffer
    from htssac.envs.wrappers import channel_names_of
    from htssac.layout import HistoryLayout

    torch.manual_seed(seed)
    env = gym.make(env_id, **_env_kwargs(env_id))
    names = channel_names_of(env)
    layout = HistoryLayout.uniform(names, 1)
    a_dim = env.action_space.shape[0]
    low, high = env.action_space.low, env.action_space.high
    with _variant(variant) as precision:
        agent = SAC(layout, a_dim, low, high, HIDDEN, lr=3e-4, precision=precision)
    buf = ReplayBuffer(len(names), a_dim, 20_000, names)
    rng = np.random.default_rng(seed)
    for i in range(5000):
        buf.add(rng.normal(size=len(names)), rng.uniform(-1, 1, a_dim), rng.normal(),
                rng.normal(size=len(names)), False, i % 200 == 199, i // 200, i % 200)  # fmt: skip
    env.close()
    for _ in range(20):
        agent.update(buf.sample(BATCH, layout))
    t, c = time.perf_counter(), time.process_time()
    for _ in range(updates):
        agent.update(buf.sample(BATCH, layout))
    return updates / np.array([time.perf_counter() - t, time.process_time() - c])


# ----- Stable-Baselines3 ------------------------------------------------------------------------
def _sb3_model(env_id: str, warmup: int, seed: int, every: int = 1):
    from stable_baselines3 import SAC as SB3SAC

    env = gym.make(env_id, **_env_kwargs(env_id))
    return SB3SAC(
        "MlpPolicy", env, learning_rate=3e-4, buffer_size=100_000, learning_starts=warmup,
        batch_size=BATCH, tau=0.005, gamma=0.99, train_freq=every, gradient_steps=every,
        policy_kwargs={"net_arch": list(HIDDEN)}, seed=seed, device="cpu", verbose=0,
    )  # fmt: skip


def sb3_steps_per_s(env_id: str, warmup: int, steps: int, seed: int, every: int = 1) -> np.ndarray:
    def run(total: int) -> float:
        model = _sb3_model(env_id, warmup, seed, every)
        t, c = time.perf_counter(), time.process_time()
        model.learn(total_timesteps=total)
        out = np.array([time.perf_counter() - t, time.process_time() - c])
        model.get_env().close()
        return out

    return steps / np.maximum(run(warmup + steps) - run(warmup), 1e-9)


def sb3_updates_per_s(env_id: str, updates: int, seed: int) -> np.ndarray:
    model = _sb3_model(env_id, 5000, seed)
    model.learn(total_timesteps=5000)  # fills the buffer, no updates yet
    model.train(gradient_steps=20, batch_size=BATCH)
    t, c = time.perf_counter(), time.process_time()
    model.train(gradient_steps=updates, batch_size=BATCH)
    dt = np.array([time.perf_counter() - t, time.process_time() - c])
    model.get_env().close()
    return updates / dt


def main() -> None:
    from htssac.training.config import COLLECTORS

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", default=["Pendulum-v1", "htssac/Laikago-v0"])
    parser.add_argument("--warmup", type=int, default=500)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--updates", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=1, help="best of N (noisy machines)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads, both sides")
    parser.add_argument(
        "--update-every", type=int, nargs="+", default=[1, 50], metavar="K",
        help="update schedules to time: K updates after every K steps (SB3 train_freq=K, "
        "gradient_steps=K), i.e. one update per step on average; 50 is htssac's default",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--precisions", nargs="+", default=list(VARIANTS), choices=VARIANTS,
        help="htssac variants to time",
    )  # fmt: skip
    parser.add_argument(
        "--collector", nargs="+", default=["inline"], choices=COLLECTORS,
        help="where htssac's trainer steps its environment (config key collector); "
        "several are timed one after the other in the same run",
    )  # fmt: skip
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args()
    if min(args.update_every) < 1 or args.steps < 1 or args.updates < 1 or args.threads < 1:
        parser.error("--update-every, --steps, --updates and --threads must be positive")

    import htssac  # noqa: F401  (registers the Laikago env)
    from htssac.training.machine import bf16_warning, cpu_has_bf16, cpu_model, keep_freed_memory

    torch.set_num_threads(args.threads)
    # htssac's train() sets glibc's malloc thresholds process-wide; setting them before
    # anything runs puts both libraries under the same allocator settings all run long
    malloc_tuned = keep_freed_memory()
    machine = {
        "cpu": cpu_model(),
        "cpu_bf16": cpu_has_bf16(),
        "cores": os.cpu_count(),
        "torch_threads": args.threads,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "malloc_tuned": malloc_tuned,
    }
    print(json.dumps(machine))
    if "bf16" in args.precisions and (warning := bf16_warning("bf16", torch.device("cpu"))):
        print(f"note: {warning}", flush=True)
    results = []
    for env_id in args.envs:
        try:
            gym.make(env_id, **_env_kwargs(env_id)).close()
        except Exception as exc:  # the Laikago env needs pybullet
            print(f"{env_id}: skipped ({exc})")
            continue
        best: dict[str, np.ndarray] = {}
        for _ in range(args.repeats):  # interleaved so that load changes hit both sides
            figures = {"sb3_updates_per_s": sb3_updates_per_s(env_id, args.updates, args.seed)}
            for every in args.update_every:
                figures[f"sb3_steps_per_s_every{every}"] = sb3_steps_per_s(
                    env_id, args.warmup, args.steps, args.seed, every
                )
            for prec in args.precisions:
                figures[f"htssac_{prec}_updates_per_s"] = htssac_updates_per_s(
                    env_id, args.updates, args.seed, prec
                )
                for collector in args.collector:
                    for every in args.update_every:
                        figures[_steps_key(prec, collector, every)] = htssac_steps_per_s(
                            env_id, args.warmup, args.steps, args.seed, prec, every, collector
                        )
            for k, v in figures.items():
                best[k] = np.maximum(best.get(k, 0.0), v)
        row: dict = {"env": env_id}
        for clock, i in (("wall", 0), ("cpu", 1)):
            r = row[clock] = {k: float(v[i]) for k, v in best.items()}
            for prec in args.precisions:
                r[f"{prec}_updates_ratio"] = (
                    r[f"htssac_{prec}_updates_per_s"] / r["sb3_updates_per_s"]
                )
                for collector in args.collector:
                    for every in args.update_every:
                        key = _steps_key(prec, collector, every)
                        r[key.replace("htssac_", "ratio_")] = (
                            r[key] / r[f"sb3_steps_per_s_every{every}"]
                        )
        results.append(row)
        for clock in ("wall", "cpu"):
            r = row[clock]
            for prec in args.precisions:
                print(
                    f"{env_id} [{clock} clock, {args.threads} thread(s), htssac {prec}]: "
                    f"updates/s htssac {r[f'htssac_{prec}_updates_per_s']:.1f} vs SB3 "
                    f"{r['sb3_updates_per_s']:.1f} (x{r[f'{prec}_updates_ratio']:.2f})",
                    flush=True,
                )
                for collector in args.collector:
                    for every in args.update_every:
                        key = _steps_key(prec, collector, every)
                        print(
                            f"    env steps/s, {every} update(s) every {every} step(s), "
                            f"{collector} collector: htssac {r[key]:.1f} vs SB3 "
                            f"{r[f'sb3_steps_per_s_every{every}']:.1f} "
                            f"(x{r[key.replace('htssac_', 'ratio_')]:.2f})",
                            flush=True,
                        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"machine": machine, "args": vars(args), "results": results}, fh, indent=2)


if __name__ == "__main__":
    main()
