"""The training loop of the replay agents (SAC, TD-SAC, HTS-SAC, TD3, DDPG).

Resume contract: everything needed to continue is checkpointed (model, optimisers,
replay buffer, RNG states, counters, metrics so far).  A resumed run rolls back to the
last checkpoint: the episode that was running there is closed as a truncation (its last
stored transition keeps its real ``next_obs``, so no fake transition is created) and
the environment starts a new episode.  Every environment step is stored exactly once,
with its global step index in the buffer's ``index`` column.

Where the transitions come from is the ``collector`` (:mod:`.collector`): ``"inline"``
(the default) steps the environment here, acting with the agent as it is at that step;
``"process"`` steps it in a collector process one block of ``update_every`` steps ahead,
so that stepping overlaps the updates, and its behaviour policy lags one block behind
(the actor's weights of the previous update point).  Everything else below is the same
loop for both.  Each is reproducible from its seed; an inline and a process run of one
seed differ.
"""

from __future__ import annotations

import dataclasses

import torch

from .collector import make_collector
from .epochs import Epochs, RunSetup, start_or_resume
from .factory import build_agent
from .run_folder import CHECKPOINT_DIR, REPLAY_FILE


def train_off_policy(setup: RunSetup) -> dict:
    """Train into ``setup.out_dir``; returns the summary (that of the checkpoint when a
    resumed run has nothing left to do)."""
    from htssac.agents import ReplayBuffer

    config, out_dir = setup.config, setup.out_dir
    space = setup.env.action_space
    agent, state, finished = start_or_resume(
        setup, lambda: build_agent(config, setup.layout, space, setup.device)
    )
    if finished is not None:
        return finished
    privileged = agent.privileged_dim  # the critic's privileged vector (0: none)
    if state is None:
        buffer = ReplayBuffer(
            len(setup.names), len(space.low), config.replay_size, setup.names, setup.device,
            privileged_dim=privileged,
        )  # fmt: skip
        episode = 0
    else:
        path = out_dir / CHECKPOINT_DIR / state["buffer_file"]
        buffer = ReplayBuffer.load(path, config.replay_size, setup.device)
        if buffer.privileged_dim != privileged:
            raise ValueError(
                f"{path}: holds privileged vectors of width {buffer.privileged_dim}, the "
                f"agent's critic reads {privileged} (0: none)"
            )
        buffer.mark_truncated_last()  # the running episode ends at the checkpoint
        episode = state["episode"] + 1
    collector = make_collector(setup, agent, state)
    # the epochs read the curriculum level from the environment that the collector steps
    book = Epochs(dataclasses.replace(setup, env=collector.env_view), agent, state)
    step, total, layout = book.step, config.steps, setup.layout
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
        return {"episode": episode, **collector.state(step)}

    try:
        collector.start(step)
        while step < total:
            obs, a, r, next_obs, term, trunc, priv, next_priv = collector.step(step)
            buffer.add(obs, a, r, next_obs, term, trunc, episode, ep_step, step, priv, next_priv)
            step += 1
            ep_ret += float(r)
            ep_step += 1
            if term or trunc:
                book.episode_end(ep_ret)
                episode += 1
                ep_ret, ep_step = 0.0, 0

            if step >= config.update_after and step % config.update_every == 0:
                batches = buffer.sample_batches(config.updates_per_block, config.batch_size, layout)
                for batch in batches:
                    for k, v in agent.update(batch).items():
                        loss_sum[k] = loss_sum[k] + v if k in loss_sum else v
                    n_updates += 1
            book.after(step, epoch_stats, loop_state, buffer)
    finally:
        collector.close()
        book.close()
    if config.save_replay:
        buffer.save(out_dir / REPLAY_FILE)
    return book.finish()
