"""PPO and SAC configs: defaults, hyper-parameter and activation checks, the static name lists."""

import pytest
from pydantic import ValidationError

from robustlab.agents.sb3.config import (
    PPO_HYPERPARAMS,
    SAC_HYPERPARAMS,
    PpoConfig,
    SacConfig,
)


@pytest.mark.parametrize(("algo", "names"), [("ppo", PPO_HYPERPARAMS), ("sac", SAC_HYPERPARAMS)])
def test_static_hyperparameters_equal_the_installed_sb3s_signature(algo, names):
    # SB3 is not pinned: an upgrade that adds or drops a constructor argument fails here.
    from robustlab.agents.sb3.train import valid_hyperparams

    assert list(names) == valid_hyperparams(algo)


def test_misspelt_hyperparameter_lists_the_valid_ones():
    with pytest.raises(ValidationError) as err:
        PpoConfig(hyperparams={"n_step": 64})
    assert "unknown PPO hyper-parameter(s) ['n_step']; valid: batch_size, clip_range," in str(
        err.value
    )
    with pytest.raises(ValidationError, match=r"unknown SAC hyper-parameter\(s\) \['n_epochs'\]"):
        SacConfig(hyperparams={"n_epochs": 4})
    with pytest.raises(ValidationError, match=r"\['seed'\] cannot be set in hyperparams"):
        SacConfig(hyperparams={"seed": 1})
    with pytest.raises(ValidationError, match=r"unknown key 'steps'; known: timesteps, n_envs, "):
        SacConfig.model_validate({"steps": 10})


def test_activation_names_are_checked():
    assert PpoConfig(policy_kwargs={"activation_fn": "relu"}).policy_kwargs["activation_fn"] == (
        "relu"
    )
    with pytest.raises(
        ValidationError,
        match=r"activation_fn: expected one of \['elu', 'leaky_relu', 'relu', 'tanh'\], "
        r"got 'sigmoid'",
    ):
        SacConfig(policy_kwargs={"activation_fn": "sigmoid"})


def test_defaults():
    assert PpoConfig().n_envs == 8 and SacConfig().n_envs == 1
    assert PpoConfig().policy == "MlpPolicy"
    assert PpoConfig().timesteps == SacConfig().timesteps == 100_000


def test_trained_timesteps_rounds_up_to_whole_rounds():
    assert PpoConfig(timesteps=20000).trained_timesteps() == (
        32768,
        "PPO's 8 envs × 2048 n_steps, rounded up to whole rollouts",
    )
    assert PpoConfig(timesteps=30000, hyperparams={"n_steps": 64}).trained_timesteps()[0] == 30208
    assert PpoConfig(timesteps=16384).trained_timesteps() == (16384, "")
    assert SacConfig(timesteps=1000).trained_timesteps() == (1000, "")
    assert SacConfig(timesteps=1001, n_envs=4).trained_timesteps() == (
        1004,
        "SAC's 4 envs × 1 train_freq steps, rounded up to whole collection rounds",
    )
    two = SacConfig(timesteps=1001, hyperparams={"train_freq": [2, "step"]}).trained_timesteps()
    assert two[0] == 1002


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_trained_timesteps_is_what_sb3_trains(algo):
    from robustlab.agents.sb3.train import train_sb3
    from robustlab.envs import CartPoleVectorEnv

    if algo == "ppo":
        config = PpoConfig(timesteps=300, n_envs=2, hyperparams={"n_steps": 64, "batch_size": 64})
    else:
        config = SacConfig(timesteps=301, n_envs=4, hyperparams={"learning_starts": 400})
    result = train_sb3(config, CartPoleVectorEnv, 0)
    assert result.train_steps == config.trained_timesteps()[0] == {"ppo": 384, "sac": 304}[algo]


def test_a_measured_rate_belongs_to_its_exact_settings(monkeypatch):
    from robustlab.agents.sb3 import config as config_module

    settings = {
        "n_envs": 4,
        "policy_kwargs": {"net_arch": [64, 64]},
        "hyperparams": {"gamma": 0.98},
    }
    measured = SacConfig.model_validate({**settings, "timesteps": 1000})
    monkeypatch.setattr(
        config_module,
        "MEASURED_TRAIN_RATES",
        ((measured.rate_key(), 400.0, "a timed run"),),
    )
    # the budget and stop_at do not change the speed of a step
    other_budget = SacConfig.model_validate(
        {**settings, "timesteps": 50_000, "stop_at": {"success": 0.95}}
    )
    assert other_budget.measured_train_rate() == (400.0, "a timed run")
    assert SacConfig.model_validate({**settings, "n_envs": 8}).measured_train_rate() is None
    assert PpoConfig.model_validate(settings).measured_train_rate() is None, "PPO is not SAC"


def test_every_shipped_measured_rate_is_a_valid_config_of_its_algorithm():
    from robustlab.agents.sb3.config import MEASURED_TRAIN_RATES

    classes = {"ppo": PpoConfig, "sac": SacConfig}
    for settings, rate, source in MEASURED_TRAIN_RATES:
        fields = {k: v for k, v in settings.items() if k != "algo"}
        config = classes[settings["algo"]].model_validate(fields)
        assert config.rate_key() == settings and rate > 0 and source
