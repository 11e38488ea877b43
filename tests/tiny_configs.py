"""Tiny training configurations shared by the sweep, store and campaign tests."""

from __future__ import annotations

from typing import Any

from htssac.training import TrainConfig


def pendulum_config(**over: Any) -> TrainConfig:
    """Two 60-step epochs of SAC on Pendulum with 8×8 networks: seconds per run."""
    base = TrainConfig(
        env_id="Pendulum-v1",
        total_steps=120,
        steps_per_epoch=60,
        hidden_sizes=(8, 8),
        batch_size=16,
        start_steps=60,
        update_after=60,
        update_every=30,
        eval_episodes=1,
        eval_steps=20,
        save_replay=False,
        progress=False,
    )
    return base.with_overrides(over, from_text=False)
