"""What one SAC gradient update costs at each hidden size of `network-size`, on this CPU.

TD-SAC's input (37 channels x 10 steps = 370 wide), batch 256, one torch thread: the
update is ~90 % of a training step here, so the ratios estimate a run's cost.

    OMP_NUM_THREADS=1 PYTHONPATH=python python docs/experiments/network-size/update_cost.py
"""

from __future__ import annotations

import time

import numpy as np
import torch

from htssac.agents import SAC, ReplayBuffer
from htssac.layout import HistoryLayout

CHANNELS, HISTORY, ACT_DIM, BATCH = 37, 10, 12, 256


def main() -> None:
    torch.set_num_threads(1)
    names = tuple(f"c{i}" for i in range(CHANNELS))
    layout = HistoryLayout(names, (HISTORY,) * CHANNELS)
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(CHANNELS, ACT_DIM, 5000, names)
    for i in range(3000):  # three 1000-step episodes of random transitions
        buf.add(rng.normal(size=CHANNELS), rng.uniform(-1, 1, ACT_DIM), rng.normal(),
                rng.normal(size=CHANNELS), False, i % 1000 == 999, i // 1000, i % 1000)  # fmt: skip
    low, high = -np.ones(ACT_DIM, np.float32), np.ones(ACT_DIM, np.float32)
    base = None
    for hidden in (128, 256, 512, 1024):
        agent = SAC(layout, ACT_DIM, low, high, hidden_sizes=(hidden, hidden))
        batches = [buf.sample(BATCH, layout) for _ in range(25)]
        for batch in batches[:5]:  # warm-up
            agent.update(batch)
        start = time.perf_counter()
        for batch in batches[5:]:
            agent.update(batch)
        ms = (time.perf_counter() - start) / 20 * 1000
        base = ms if hidden == 256 else base
        ratio = f", {ms / base:.1f}x the 256-wide update" if base else ""
        print(f"hidden {hidden}: {ms:.1f} ms per update{ratio}", flush=True)


if __name__ == "__main__":
    main()
