"""A tiny SB3 PPO saved to a zip, and a policy module on ``sys.path``, for the external-policy
tests."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

ENV = "robustlab/ContinuousCartPole-v1"

POLICY_MODULE = textwrap.dedent(
    '''
    """A hand-written PD controller of the cart-pole: a user's own policy."""

    import numpy as np

    GAINS = np.array([0.1, 0.3, 8.0, 1.5])


    def act(observations):
        return np.clip(observations @ GAINS, -1.0, 1.0)[:, None]


    class PdPolicy:
        algo = "pd"

        def act(self, obs, deterministic=True):
            return act(obs)

        def reset(self, mask=None):
            pass

        def seed(self, seed):
            pass

        def save(self, directory):
            raise AssertionError("robustlab never saves a user's policy")


    def make_plain():
        return act


    def make_protocol():
        return PdPolicy()


    def make_wrong():
        return 42
    '''
)


def train_tiny_ppo(path: Path, steps: int = 256) -> Path:
    """Train a PPO for a few hundred steps on the continuous cart-pole and save it."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO

    import robustlab  # noqa: F401  (registers the robustlab/ ids)

    torch.set_num_threads(1)
    model = PPO("MlpPolicy", gym.make(ENV), n_steps=128, batch_size=64, n_epochs=1, seed=0)
    model.learn(steps)
    model.save(path)
    return path


@pytest.fixture(scope="session")
def ppo_zip(tmp_path_factory) -> Path:
    """A PPO trained for 256 steps, saved as ``my_ppo.zip`` (shared by the tests: copy it)."""
    return train_tiny_ppo(tmp_path_factory.mktemp("sb3") / "my_ppo.zip")


@pytest.fixture
def policy_module(tmp_path: Path, monkeypatch) -> str:
    """A module ``my_pd`` in a folder put on ``sys.path``; returns the module's name."""
    folder = tmp_path / "code"
    folder.mkdir()
    (folder / "my_pd.py").write_text(POLICY_MODULE)
    monkeypatch.syspath_prepend(str(folder))
    yield "my_pd"
    import sys

    sys.modules.pop("my_pd", None)


def study_text(agents: str, *, episodes: int = 4, name: str = "mine") -> str:
    """A tiny study of ``agents`` (TOML ``[[agents]]`` tables) with one noise sweep."""
    return (
        f'name = "{name}"\nseeds = [0, 1]\nenv = {{ id = "{ENV}" }}\n\n{agents}\n'
        f"[eval]\nepisodes = {episodes}\n\n"
        '[[sweeps]]\nperturbation = "sensor_noise"\nfactor = "std"\nlevels = [0.0, 0.2]\n'
    )
