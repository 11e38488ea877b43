"""The training loop of PPO: ``n_envs`` environments stepped together, one update per
rollout of ``n_steps`` steps each."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from htssac.envs.wrappers import HistoryWrapper

from .environment import episode_seed, make_env
from .epochs import Epochs, RunSetup, start_or_resume
from .factory import build_agent


def train_ppo(setup: RunSetup) -> dict:
    """Train into ``setup.out_dir`` (``setup.env`` gives the spaces; the rollouts run on
    ``n_envs`` fresh history-wrapped copies).  Returns the summary."""
    from htssac.agents.ppo import RolloutStorage

    config, env, layout = setup.config, setup.env, setup.layout
    n_envs = config.n_envs
    agent, state, finished = start_or_resume(
        setup, lambda: build_agent(config, setup.layout, env.action_space, setup.device)
    )
    if finished is not None:
        return finished
    it = 0 if state is None else state["iteration"]
    book = Epochs(setup, agent, state)
    step, total = book.step, config.steps

    venv = gym.vector.SyncVectorEnv(
        [lambda: HistoryWrapper(make_env(config), layout) for _ in range(n_envs)],
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
    )
    seeds = [episode_seed(config.seed, it * n_envs + i) for i in range(n_envs)]
    x, _ = venv.reset(seed=seeds)
    ep_ret = np.zeros(n_envs)
    stats: dict[str, float] = {}
    try:
        while step < total:
            T = min(config.n_steps, -(-(total - step) // n_envs))
            ro = RolloutStorage(T, n_envs, layout.width, len(env.action_space.low))
            for _ in range(T):
                a, raw, logp, v = agent.step(x)
                x2, r, term, trunc, info = venv.step(a)
                r = np.asarray(r, dtype=np.float32).copy()
                ep_ret += r
                done = np.logical_or(term, trunc)
                if np.any(trunc & ~term):  # bootstrap time-limit ends from the final obs
                    final = np.stack([info["final_obs"][i] if trunc[i] and not term[i]
                                      else x2[i] for i in range(n_envs)])  # fmt: skip
                    fv = agent.value(final).cpu().numpy()
                    r = r + config.gamma * fv * (trunc & ~term)
                for i in np.flatnonzero(done):
                    book.episode_end(float(ep_ret[i]))
                    ep_ret[i] = 0.0
                ro.add(torch.as_tensor(x), raw, logp, torch.as_tensor(r),
                       torch.as_tensor(done, dtype=torch.float32), v)  # fmt: skip
                x = x2
            step += T * n_envs
            it += 1
            stats = agent.update(ro, agent.value(x).cpu())
            epoch_stats = {"alpha": float("nan"), **stats}
            loop_state = {"iteration": it}
            book.after(step, lambda s=epoch_stats: s, lambda s=loop_state: s)
    finally:
        venv.close()
        book.close()
    return book.finish()
