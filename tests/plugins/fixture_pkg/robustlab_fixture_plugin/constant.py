"""``constant``: an agent that always applies the same action (a plug-in algorithm)."""

from __future__ import annotations

import numpy as np

from robustlab.agents import Algorithm, TrainResult, write_policy_file
from robustlab.agents.registry import empty_curve
from robustlab.config import StrictConfig


class ConstantConfig(StrictConfig):
    """The agent table of ``algo = "constant"``."""

    action: float = 0.0
    """The action applied at every step, in the env's action units."""


class ConstantPolicy:
    algo = "constant"

    def __init__(self, action: float):
        self.action = float(action)

    def act(self, obs, deterministic=True):
        return np.full((len(obs), 1), self.action)

    def reset(self, mask=None):
        pass

    def seed(self, seed):
        pass

    def save(self, directory):
        write_policy_file(directory, self.algo, action=self.action)


def train(config, make_envs, seed, *, env_id=None, model_params=None):
    return TrainResult(ConstantPolicy(config.action), empty_curve())


def load(directory, meta):
    return ConstantPolicy(meta["action"])


ALGORITHM = Algorithm(
    name="constant",
    config_path="robustlab_fixture_plugin.constant:ConstantConfig",
    train_path="robustlab_fixture_plugin.constant:train",
    loader_path="robustlab_fixture_plugin.constant:load",
    description="always the same action (plug-in fixture)",
    deterministic_in_seed=True,
    curve_axis=None,
)
