"""REINFORCE training: lockstep ≡ alone, determinism, learning, softmax, make_envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import robustlab  # noqa: F401  (registers the env ids)
from robustlab.agents import Policy
from robustlab.agents.reinforce.config import ConstantBaseline, ReinforceConfig
from robustlab.agents.reinforce.policy import ReinforcePolicy
from robustlab.agents.reinforce.train import episode_seeds, train_one, train_reinforce

CONT = "robustlab/ContinuousCartPole-v1"
LAB = "robustlab/CartPoleLab-v0"
DISCRETE = "robustlab/CartPole-v1"

MIXED = [
    ReinforceConfig(episodes=8),
    ReinforceConfig(episodes=8, baseline={"kind": "constant", "value": 20}),
    ReinforceConfig(episodes=8, standardize=True),
    ReinforceConfig(episodes=8, baseline={"kind": "average", "rate": 0.1}),
    ReinforceConfig(episodes=8, policy="gaussian_learned", loss_reduction="sum"),
    ReinforceConfig(episodes=8, baseline={"kind": "value"}, log_prob="clipped"),
    ReinforceConfig(episodes=5, hidden_sizes=(16, 16), init="torch", max_grad_norm=1.0),
    ReinforceConfig(episodes=8, optimizer="rmsprop", gamma=0.99, sigma2=25.0),
]


def _evaluate(policy: Policy, env_id: str, n: int = 20, deterministic: bool = True) -> float:
    envs = gym.make_vec(
        env_id, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode="disabled"
    )
    obs, _ = envs.reset(seed=123_456)
    done, total = np.zeros(n, dtype=bool), np.zeros(n)
    while not done.all():
        obs, r, term, trunc, _ = envs.step(policy.act(obs, deterministic=deterministic))
        total += np.where(done, 0.0, r)
        done |= term | trunc
    return float(total.mean())


class _UniformRandom:
    algo = "random"

    def __init__(self):
        self.rng = np.random.default_rng(0)

    def act(self, obs, deterministic=True):
        return self.rng.uniform(-1, 1, size=(len(obs), 1)).astype(np.float32)


def _max_rel_diff(a: ReinforcePolicy, b: ReinforcePolicy) -> float:
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    return max(float((sa[k] - sb[k]).abs().max() / sb[k].abs().max().clamp_min(1e-12)) for k in sa)


def test_batch_matches_alone_within_rounding():
    # Tolerance: batched (A, T, in) @ (A, in, out) matmuls sum in a different order than an
    # agent's own, so results differ at float32 rounding (~1e-7 per op); over 8 episodes the
    # parameters stay within 1e-5 relative and the episodes are the same. Longer training may
    # diverge chaotically once an action near a failure boundary changes an episode's length.
    seeds = [3, 1, 4, 1, 5, 9, 2, 6]
    batch = train_reinforce(MIXED, seeds, CONT)
    for config, seed, together in zip(MIXED, seeds, batch, strict=True):
        alone = train_reinforce([config], [seed], CONT)[0]
        np.testing.assert_array_equal(alone.curve["return"], together.curve["return"])
        assert _max_rel_diff(alone.policy, together.policy) < 1e-5


def test_same_seed_same_model_bitwise():
    a = train_reinforce(MIXED[:3], [0, 1, 2], LAB)
    b = train_reinforce(MIXED[:3], [0, 1, 2], LAB)
    for ra, rb in zip(a, b, strict=True):
        for k, v in ra.policy.state_dict().items():
            assert torch.equal(v, rb.policy.state_dict()[k]), k
        assert ra.curve.equals(rb.curve)
    other = train_reinforce(MIXED[:1], [7], LAB)[0]
    assert not torch.equal(other.policy.layers[0][0], a[0].policy.layers[0][0])


def test_curve_columns_and_timesteps():
    (res,) = train_reinforce([ReinforceConfig(episodes=4)], [0], LAB)
    assert list(res.curve.columns) == ["episode", "timesteps", "return"]
    assert res.curve["episode"].tolist() == [0, 1, 2, 3]
    # one reward per step: returns are the episode lengths, timesteps their running sum
    np.testing.assert_array_equal(res.curve["timesteps"], np.cumsum(res.curve["return"]))


def test_episode_seeds_depend_only_on_agent_seed_and_episode():
    assert episode_seeds([5, 6], 3)[0] == episode_seeds([5], 3)[0]
    assert episode_seeds([5], 3) != episode_seeds([5], 4)


def test_make_envs_factory_and_errors():
    calls = []

    def make(n):
        calls.append(n)
        return gym.make_vec(LAB, num_envs=n, vectorization_mode="vector_entry_point")

    train_reinforce([ReinforceConfig(episodes=2)] * 2, [0, 1], env_id=DISCRETE, make_envs=make)
    assert calls == [2]
    assert len(train_one(ReinforceConfig(episodes=2), make, 0).curve) == 2
    assert calls == [2, 1]
    with pytest.raises(ValueError, match="does not fit action space"):
        train_reinforce([ReinforceConfig(episodes=1)], [0], DISCRETE)
    with pytest.raises(ValueError, match="give env_id or make_envs"):
        train_reinforce([ReinforceConfig(episodes=1)], [0])
    with pytest.raises(ValueError, match="as many seeds"):
        train_reinforce([ReinforceConfig(episodes=1)], [0, 1], LAB)


def test_softmax_reinforce_on_discrete_env():
    config = ReinforceConfig(
        policy="softmax", episodes=60, init="torch", baseline={"kind": "constant", "value": 20}
    )
    results = train_reinforce([config, config], [0, 1], DISCRETE)
    policy = results[0].policy
    obs = np.zeros((5, 4), dtype=np.float32)
    assert policy.act(obs).shape == (5,) and policy.act(obs).dtype == np.int64
    assert set(
        np.unique(policy.act(np.random.default_rng(0).normal(size=(200, 4)), deterministic=False))
    ) <= {0, 1}
    assert np.isfinite(results[1].curve["return"]).all()
    assert _evaluate(policy, DISCRETE) >= 9


def test_learns_on_a_tiny_budget():
    # ContinuousCartPole-v1 (±10 N), constant baseline 20, 300 episodes: ~15 s on one core.
    random_return = _evaluate(_UniformRandom(), CONT)
    assert 10 < random_return < 40
    config = ReinforceConfig(episodes=300, baseline=ConstantBaseline(value=20))
    results = train_reinforce([config, config], [0, 1], CONT)
    test_returns = [_evaluate(r.policy, CONT) for r in results]
    assert np.mean(test_returns) >= 3 * random_return, (test_returns, random_return)
    late = np.mean([r.curve["return"].iloc[-50:].mean() for r in results])
    early = np.mean([r.curve["return"].iloc[:50].mean() for r in results])
    assert late > 2 * early
