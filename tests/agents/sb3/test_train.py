"""PPO and SAC training through Stable-Baselines3: learning, curves, seeding, global generators."""

import contextlib
import random

import numpy as np
import pytest
import torch

from robustlab.agents.sb3 import train as train_module
from robustlab.agents.sb3.config import ACTIVATION_NAMES, PpoConfig
from robustlab.agents.sb3.train import ACTIVATIONS, _policy_kwargs, train_sb3
from robustlab.envs import CartPoleVectorEnv
from tests.agents.sb3.helpers import train

PPO_FAST = {"n_steps": 64, "batch_size": 128, "n_epochs": 5, "learning_rate": 1e-3}
SAC_FAST = {"learning_starts": 500}


def evaluate(policy, num_envs=50, seed=1000):
    envs = CartPoleVectorEnv(num_envs, autoreset_mode="disabled")
    obs, _ = envs.reset(seed=seed)
    returns, alive = np.zeros(num_envs), np.ones(num_envs, dtype=bool)
    for _ in range(500):
        obs, _, terminated, truncated, _ = envs.step(policy.act(obs))
        returns += alive
        alive &= ~(terminated | truncated)
    return returns.mean()


def test_ppo_learns_on_a_tiny_budget():
    result = train("ppo", timesteps=20_000, hyperparams=PPO_FAST)
    assert evaluate(result.policy) > 150  # random ~20; measured 252
    curve = result.curve
    assert list(curve.columns) == ["episode", "timesteps", "return"]
    assert curve["timesteps"].is_monotonic_increasing and curve["timesteps"].max() <= 20_480
    assert curve["return"].tail(20).mean() > 2 * curve["return"].head(20).mean()


def test_sac_learns_on_a_tiny_budget():
    result = train(
        "sac", timesteps=2_000, hyperparams=SAC_FAST, policy_kwargs={"net_arch": [64, 64]}
    )
    assert evaluate(result.policy) > 100  # random ~20; measured 186
    assert len(result.curve) > 10


def test_same_seed_same_model_and_global_generators_untouched():
    np_state = np.random.get_state()[1].copy()  # noqa: NPY002
    states = random.getstate(), np_state, torch.get_rng_state()
    models = [
        train("ppo", seed=s, timesteps=512, hyperparams={"n_steps": 32}).policy.model
        for s in (5, 5, 6)
    ]
    sac = [
        train("sac", seed=5, timesteps=300, hyperparams={"learning_starts": 100}).policy.model
        for _ in range(2)
    ]
    for a, b, equal in ((*models[:2], True), (models[0], models[2], False), (*sac, True)):
        pa, pb = a.policy.state_dict(), b.policy.state_dict()
        same = all(torch.equal(pa[k], pb[k]) for k in pa)
        assert same is equal
    assert random.getstate() == states[0]
    np.testing.assert_array_equal(np.random.get_state()[1], states[1])  # noqa: NPY002
    assert torch.equal(torch.get_rng_state(), states[2])


@pytest.mark.parametrize(
    ("algo", "table"),
    [
        ("ppo", {"timesteps": 512, "hyperparams": {"n_steps": 64, "batch_size": 64}}),
        ("sac", {"timesteps": 250, "hyperparams": {"learning_starts": 50, "gradient_steps": 2}}),
    ],
)
def test_lean_steps_give_the_same_bits(algo, table, monkeypatch):
    # foreach optimizer steps, no mode switches and (SAC) foreach target updates against SB3's
    # own loops: every weight, and SAC's entropy coefficient, bit for bit
    table = {**table, "policy_kwargs": {"net_arch": [32, 32]}}  # small nets: the test's speed
    polyak_calls = []
    fast_polyak = train_module.foreach_polyak_update

    def counted(*args):
        polyak_calls.append(args[2])
        fast_polyak(*args)

    monkeypatch.setattr(train_module, "foreach_polyak_update", counted)
    fast = train(algo, **table).policy.model
    groups = [g for o in _optimizers(fast) for g in o.param_groups]
    assert groups and all(g["foreach"] is True for g in groups)
    assert vars(fast.policy)["set_training_mode"] is train_module._keep_mode
    assert bool(polyak_calls) == (algo == "sac"), "SAC's target updates went through it"
    monkeypatch.setattr(train_module, "foreach_optimizer_steps", lambda model: None)
    monkeypatch.setattr(train_module, "skip_mode_switches", lambda model: False)
    monkeypatch.setattr(train_module, "foreach_target_updates", contextlib.nullcontext)
    loop = train(algo, **table).policy.model
    assert all(g["foreach"] is None for o in _optimizers(loop) for g in o.param_groups)
    assert "set_training_mode" not in vars(loop.policy)
    a, b = fast.policy.state_dict(), loop.policy.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    if algo == "sac":
        assert torch.equal(fast.log_ent_coef, loop.log_ent_coef)


def test_mode_switches_stay_where_a_layer_depends_on_them():
    model = train("ppo", timesteps=64, hyperparams={"n_steps": 64, "batch_size": 64}).policy.model
    model.policy.mlp_extractor.policy_net.append(torch.nn.Dropout(0.1))
    del model.policy.set_training_mode  # back to SB3's own
    assert not train_module.skip_mode_switches(model)
    assert "set_training_mode" not in vars(model.policy)
    model.policy.set_training_mode(False)
    assert not model.policy.mlp_extractor.policy_net[-1].training


def test_foreach_target_update_checks_its_pairs_and_restores_sb3():
    import stable_baselines3.sac.sac as sac_module

    original = sac_module.polyak_update
    with train_module.foreach_target_updates():
        assert sac_module.polyak_update is train_module.foreach_polyak_update
    assert sac_module.polyak_update is original
    with pytest.raises(ValueError, match="^2 parameters for 1 target parameters$"):
        train_module.foreach_polyak_update([torch.zeros(1)] * 2, [torch.zeros(1)], 0.5)
    target = [torch.ones(3)]
    train_module.foreach_polyak_update([torch.zeros(3)], target, 0.25)
    assert torch.equal(target[0], torch.full((3,), 0.75))


def test_foreach_keeps_a_choice_the_config_made():
    table = {"timesteps": 64, "hyperparams": {"n_steps": 64, "batch_size": 64}}
    kept = train("ppo", **table, policy_kwargs={"optimizer_kwargs": {"foreach": False}})
    assert [g["foreach"] for g in kept.policy.model.policy.optimizer.param_groups] == [False]


def _optimizers(model):
    found = [model.ent_coef_optimizer] if getattr(model, "ent_coef_optimizer", None) else []
    if hasattr(model, "actor"):
        return [*found, model.actor.optimizer, model.critic.optimizer]
    return [model.policy.optimizer]


def test_every_activation_name_has_its_torch_class():
    assert tuple(ACTIVATIONS) == ACTIVATION_NAMES
    assert _policy_kwargs({"activation_fn": "relu", "net_arch": [8]}) == {
        "activation_fn": torch.nn.ReLU,
        "net_arch": [8],
    }
    policy = train(
        "ppo",
        timesteps=64,
        n_envs=2,
        hyperparams={"n_steps": 32},
        policy_kwargs={"activation_fn": "elu", "net_arch": [8]},
    ).policy
    assert any(isinstance(m, torch.nn.ELU) for m in policy.model.policy.modules())


def test_training_needs_envs_of_the_configured_count():
    with pytest.raises(ValueError, match="training needs make_envs= or env_id="):
        train_sb3(PpoConfig(timesteps=64), None, 0)
    with pytest.raises(ValueError, match=r"make_envs\(8\) returned 2 envs"):
        train_sb3(PpoConfig(timesteps=64), lambda n: CartPoleVectorEnv(2), 0)
