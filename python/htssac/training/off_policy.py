"""The training loop of the replay agents (SAC, TD-SAC, HTS-SAC, TD3, DDPG).

Resume contract: everything needed to continue is checkpointed (model, optimisers,
replay buffer, RNG states, counters, metrics so far).  A resumed run rolls back to the
last checkpoint: the episode that was running there is closed as a truncation (its last
stored transition keeps its real ``next_obs``, so no fake transition is created) and
the environment starts a new episode.  Every environment step is stored exactly once,
with its global step index in the buffer's ``index`` column.
"""

from __future__ import annotations

import numpy as np
import torch

from .environment import env_rng_state, start_env
from .epochs import Epochs, RunSetup, start_or_resume
from .factory import build_agent
from .run_folder import CHECKPOINT_DIR, REPLAY_FILE


def train_off_policy(setup: RunSetup) -> dict:
    """Train into ``setup.out_dir``; returns the summary (that of the checkpoint when a
    resumed run has nothing left to do)."""
    from htssac.agents import ReplayBuffer

    config, env, out_dir = setup.config, setup.env, setup.out_dir
    low, high = env.action_space.low, env.action_space.high
    rng = np.random.default_rng(config.seed)
    agent, state, finished = start_or_resume(
        setup, lambda: build_agent(config, setup.layout, env.action_space, setup.device)
    )
    if finished is not None:
        return finished
    if state is None:
        buffer = ReplayBuffer(
            len(setup.names), len(low), config.replay_size, setup.names, setup.device
        )
        episode = 0
    else:
        buffer = ReplayBuffer.load(
            out_dir / CHECKPOINT_DIR / state["buffer_file"], config.replay_size, setup.device
        )
        buffer.mark_truncated_last()  # the running episode ends at the checkpoint
        rng.bit_generator.state = state["loop_rng"]
        episode = state["episode"] + 1
    book = Epochs(setup, agent, state)
    step, total, layout = book.step, config.steps, setup.layout

    x, info = start_env(env, config.seed, state.get("env_rng") if state else None)
    obs = info["raw_obs"]
    ep_ret, ep_step = 0.0, 0
    loss_sum: dict[str, torch.Tensor] = {}
    n_updates = 0

    def epoch_stats() -> dict:
        nonlocal loss_sum, n_updates
        stats = {"alpha": agent.alpha}
        stats.update({k: float(v) / max(n_updates, 1) for k, v in loss_sum.items()})
        loss_sum, n_updates = {}, 0
        return stats

    def loop_state() -> dict:
        return {
            "episode": episode,
            "loop_rng": rng.bit_generator.state,
            "env_rng": env_rng_state(env),
        }

    try:
        while step < total:
            if step < config.start_steps:
                a = rng.uniform(low, high).astype(np.float32)
            else:
                a = agent.act(x)
            x2, r, term, trunc, info = env.step(a)
            next_obs = info["raw_obs"]
            buffer.add(obs, a, r, next_obs, term, trunc, episode, ep_step, step)
            step += 1
            ep_ret += float(r)
            ep_step += 1
            if term or trunc:
                book.episode_end(ep_ret)
                episode += 1
                x, info = env.reset()
                obs = info["raw_obs"]
                ep_ret, ep_step = 0.0, 0
            else:
                x, obs = x2, next_obs

            if step >= config.update_after and step % config.update_every == 0:
                batches = buffer.sample_batches(config.updates_per_block, config.batch_size, layout)
                for batch in batches:
                    for k, v in agent.update(batch).items():
                        loss_sum[k] = loss_sum[k] + v if k in loss_sum else v
                    n_updates += 1
            book.after(step, epoch_stats, loop_state, buffer)
    finally:
        book.close()
    if config.save_replay:
        buffer.save(out_dir / REPLAY_FILE)
    return book.finish()
