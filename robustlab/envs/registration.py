"""Registers robustlab's environment ids with gymnasium (done on ``import robustlab``)."""

from __future__ import annotations

import dataclasses

import gymnasium as gym

from robustlab.envs.twin import twin_sim_params

MAX_EPISODE_STEPS = 500

ENV_IDS: dict[str, dict] = {
    "robustlab/ContinuousCartPole-v1": {"action_mode": "continuous", "force_max": 10.0},
    "robustlab/CartPoleLab-v0": {"action_mode": "continuous", "force_max": 1.0},
    "robustlab/CartPole-v1": {"action_mode": "discrete", "force_max": 10.0},
    # The Quanser IP02 twin's sim (robustlab.envs.twin): its motor law folded into the ideal model.
    "robustlab/LabCartPoleTwinSim-v0": {
        "action_mode": "continuous",
        **dataclasses.asdict(twin_sim_params("long")),
    },
}
"""Each id with the keyword arguments its entry points receive."""

TWIN_IDS: dict[str, dict] = {
    "robustlab/LabCartPoleTwin-v0": {},
    "robustlab/LabCartPoleTwinReal-v0": {"preset": "real"},
}
"""The hardware twin's ids (voltage-driven; ``preset``, ``pole`` and the extras as kwargs)."""


def register_envs() -> None:
    """Register every id in :data:`ENV_IDS` once (single and vector entry points)."""
    for env_id, kwargs in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="robustlab.envs.cartpole:CartPoleEnv",
            vector_entry_point="robustlab.envs.vector:CartPoleVectorEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs=dict(kwargs),
        )
    for env_id, kwargs in TWIN_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="robustlab.envs.twin:LabCartPoleTwinEnv",
                vector_entry_point="robustlab.envs.twin:LabCartPoleTwinVectorEnv",
                max_episode_steps=MAX_EPISODE_STEPS,
                kwargs=dict(kwargs),
            )
