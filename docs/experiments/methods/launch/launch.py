"""The launch: the first 250 control steps of each flat evaluation run, per policy.

Re-runs the best checkpoint's deterministic policy on the campaign's flat episode seeds
(0-9, the stored evaluation's) for 250 steps only: the evaluation is deterministic, so a
run's first 250 steps are those of the stored 1000-step run. Writes launch.csv (one row
per run) and launch.png (base height against time, falls in red).

    PYTHONPATH=python python docs/experiments/methods/launch/launch.py OUT RUN_DIR[=LABEL] ...
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from htssac.evaluation import default_env_factory
from htssac.rollout import rollout
from htssac.training.policy import load_policy

STEPS, EPISODES = 250, 10


def main(out: Path, runs: list[str]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rows, curves = [], {}
    for arg in runs:
        path, _, label = arg.partition("=")
        label = label or Path(path).name
        policy = load_policy(path, checkpoint="best")
        env = default_env_factory(policy, STEPS)("flat", False)
        curves[label] = []
        for ep in range(EPISODES):
            t = rollout(env, policy, STEPS, "flat", episode=ep, seed=ep)
            z, c = t.position[:, 2], t.contacts
            airborne = int(np.sum(~c[1:41].any(axis=1)))  # steps with no foot down, first 40
            rows.append(
                {
                    "run": label,
                    "episode": ep,
                    "fell": bool(t.fell),
                    "steps_survived": t.survived,
                    "peak_z_first_40": round(float(z[:41].max()), 3),
                    "airborne_steps_first_40": airborne,
                    "min_z_40_on": round(float(z[40:].min()), 3) if t.survived > 40 else "",
                    "speed_until_end": round(float(t.metrics()["speed_until_end"]), 3),
                }
            )
            curves[label].append((t.fell, np.arange(z.size) * t.dt, z))
            print(label, rows[-1], flush=True)
        env.close()
    with open(out / "launch.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    fig, axes = plt.subplots(1, len(curves), figsize=(3.2 * len(curves), 3), sharey=True)
    for ax, (label, runs_) in zip(np.atleast_1d(axes), curves.items()):
        for fell, t, z in runs_:
            ax.plot(t, z, color="tab:red" if fell else "tab:blue", lw=1, alpha=0.8)
        ax.axhline(0.25, color="grey", ls="--", lw=0.8)  # the fall rule's base height
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("time (s)")
    np.atleast_1d(axes)[0].set_ylabel("base height (m); red: fell")
    fig.tight_layout()
    fig.savefig(out / "launch.png", dpi=110)


if __name__ == "__main__":
    main(Path(sys.argv[1]), sys.argv[2:])
