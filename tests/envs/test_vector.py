"""The batched environment is N single environments, step for step, resets included."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import robustlab  # noqa: F401
from robustlab.envs import CartPoleEnv, CartPoleParams, CartPoleVectorEnv


@pytest.mark.parametrize("env_id", ["robustlab/ContinuousCartPole-v1", "robustlab/CartPole-v1"])
def test_make_vec_returns_the_batched_env(env_id):
    envs = gym.make_vec(env_id, num_envs=4, vectorization_mode="vector_entry_point")
    assert isinstance(envs, CartPoleVectorEnv)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (4, 4) and obs.dtype == np.float32
    assert envs.single_action_space == gym.make(env_id).action_space


def _plants(n):
    rng = np.random.default_rng(0)
    return [
        CartPoleParams(
            pole_half_length=float(rng.uniform(0.3, 0.8)),
            pole_mass=float(rng.uniform(0.05, 0.3)),
            cart_friction=float(rng.uniform(0, 0.2)),
        )
        for _ in range(n)
    ]


@pytest.mark.parametrize("action_mode", ["continuous", "discrete"])
def test_batched_env_matches_single_envs_with_different_parameters(action_mode):
    n, steps, seed = 8, 3000, 100
    plants = _plants(n)
    batched = CartPoleVectorEnv(num_envs=n, params=plants, action_mode=action_mode)
    singles = [gym.wrappers.TimeLimit(CartPoleEnv(p, action_mode), 500) for p in plants]
    obs_b, _ = batched.reset(seed=seed)
    obs_s = np.array([env.reset(seed=seed + i)[0] for i, env in enumerate(singles)])
    np.testing.assert_array_equal(obs_b, obs_s)
    rng = np.random.default_rng(1)
    needs_reset = np.zeros(n, dtype=bool)
    resets = 0
    for _ in range(steps):
        if action_mode == "continuous":
            actions = rng.uniform(-1, 1, size=(n, 1)).astype(np.float32)
        else:
            actions = rng.integers(2, size=n)
        obs_b, rew_b, term_b, trunc_b, _ = batched.step(actions)
        for i, env in enumerate(singles):
            if needs_reset[i]:  # NEXT_STEP autoreset: this step only resets
                o, r, te, tr = env.reset()[0], 0.0, False, False
                resets += 1
            else:
                o, r, te, tr, _ = env.step(actions[i])
            np.testing.assert_allclose(obs_b[i], o, rtol=1e-6, atol=1e-6)
            assert (rew_b[i], term_b[i], trunc_b[i]) == (r, te, tr)
        needs_reset = term_b | trunc_b
    assert resets > 50, "the comparison must cover many autoresets"


def test_same_step_autoreset_returns_the_reset_observation_and_the_final_one():
    envs = CartPoleVectorEnv(num_envs=2, autoreset_mode=AutoresetMode.SAME_STEP)
    envs.reset(seed=0)
    for _ in range(200):
        obs, _, term, trunc, info = envs.step(np.ones((2, 1), dtype=np.float32))
        if (term | trunc).any():
            break
    done = term | trunc
    assert info["_final_obs"].tolist() == done.tolist()
    assert np.all(np.abs(obs[done]) <= 0.05), "the returned observation starts the next episode"
    assert info["final_obs"].dtype == object, "gymnasium's layout: one observation per env"
    assert np.any(np.abs(np.stack(info["final_obs"][done])) > 0.05)


def test_parameters_can_change_per_env_between_steps():
    envs = CartPoleVectorEnv(num_envs=2)
    envs.reset(seed=0, options={"state": np.tile([0.0, 0.0, 0.05, 0.0], (2, 1))})
    envs.params.set_field("pole_half_length", 1.0, index=1)
    obs, *_ = envs.step(np.zeros((2, 1), dtype=np.float32))
    assert obs[0, 3] > obs[1, 3] > 0


def test_reset_mask_resets_only_the_chosen_envs():
    envs = CartPoleVectorEnv(num_envs=3, autoreset_mode="disabled")
    envs.reset(seed=0)
    for _ in range(5):
        before, *_ = envs.step(np.ones((3, 1), dtype=np.float32))
    after, _ = envs.reset(options={"reset_mask": np.array([True, False, False])})
    np.testing.assert_array_equal(after[1:], before[1:])
    assert np.all(np.abs(after[0]) <= 0.05)


def test_seed_list_gives_one_seed_per_env():
    envs = CartPoleVectorEnv(num_envs=2)
    obs, _ = envs.reset(seed=[7, 3])
    assert np.array_equal(obs[0], CartPoleEnv().reset(seed=7)[0])
    assert np.array_equal(obs[1], CartPoleEnv().reset(seed=3)[0])
    with pytest.raises(ValueError, match="expected one seed or 2 seeds"):
        envs.reset(seed=[1, 2, 3])


def test_external_force_adds_to_the_actuator_but_not_to_the_recorded_force():
    pushed = CartPoleVectorEnv(num_envs=2)
    plain = CartPoleVectorEnv(num_envs=2)
    pushed.reset(seed=0)
    plain.reset(seed=0)
    pushed.external_force[:] = [3.0, 0.0]
    action = np.full((2, 1), 0.2, dtype=np.float32)
    obs_pushed, *_, info = pushed.step(action)
    obs_plain, *_ = plain.step(np.full((2, 1), 0.5, dtype=np.float32))  # 5 N = 2 N + 3 N
    np.testing.assert_allclose(obs_pushed[0], obs_plain[0], rtol=1e-6)  # 0.2 is inexact
    np.testing.assert_allclose(info["force"], [2.0, 2.0], rtol=1e-6)


def test_same_step_autoreset_reports_the_final_true_state():
    envs = CartPoleVectorEnv(num_envs=1, autoreset_mode="same_step")
    envs.reset(seed=0)
    for _ in range(200):
        before = envs.state.copy()
        _, _, term, _, info = envs.step(np.ones((1, 1), dtype=np.float32))
        if term[0]:
            break
    assert term[0] and abs(info["final_state"][0, 2] - before[0, 2]) < 0.1
    assert abs(info["final_state"][0, 2]) > envs.params.angle_limit[0]


# Issue 12: gymnasium's vector info contract, action checks, float32 overflow.


def _until_done(envs, action, steps=200):
    for _ in range(steps):
        out = envs.step(action)
        if (out[2] | out[3]).any():
            return out
    raise AssertionError("no episode ended")


def test_same_step_puts_the_finished_steps_info_in_final_info():
    envs = CartPoleVectorEnv(num_envs=2, autoreset_mode=AutoresetMode.SAME_STEP)
    envs.reset(seed=0, options={"state": [[0.0, 0.0, 0.1, 0.0], [0.0, 0.0, 0.0, 0.0]]})
    _, _, term, _, info = _until_done(envs, np.zeros((2, 1), dtype=np.float32))
    assert term.tolist() == [True, False]
    assert info["final_info"]["failure"][0] == "angle"
    assert info["final_info"]["_failure"].tolist() == [True, False]
    assert info["final_info"]["_force"].tolist() == [True, False]
    assert info["_final_info"].tolist() == [True, False]
    assert info["_force"].tolist() == [False, True]
    assert "failure" not in info
    assert info["final_obs"].dtype == object and info["final_obs"][1] is None
    assert info["_episode_key"].tolist() == [True, False], "the new episode's reset info"


def test_next_step_autoreset_step_carries_the_reset_info():
    envs = CartPoleVectorEnv(num_envs=2)
    envs.reset(seed=0, options={"state": [[0.0, 0.0, 0.1, 0.0], [0.0, 0.0, 0.0, 0.0]]})
    _until_done(envs, np.zeros((2, 1), dtype=np.float32))
    keys = envs.episode_keys.copy()
    _, reward, _, _, info = envs.step(np.zeros((2, 1), dtype=np.float32))
    assert reward.tolist() == [0.0, 1.0]
    assert info["_episode_key"].tolist() == [True, False]
    assert info["episode_key"][0] == envs.episode_keys[0] != keys[0]
    assert info["_force"].tolist() == [False, True]


def test_force_has_a_mask_on_every_step():
    for mode in AutoresetMode:
        envs = CartPoleVectorEnv(num_envs=3, autoreset_mode=mode)
        envs.reset(seed=0)
        info = envs.step(np.zeros((3, 1), dtype=np.float32))[4]
        assert info["_force"].tolist() == [True, True, True], mode


@pytest.mark.parametrize(
    ("shape", "message"),
    [((6, 1), r"got \(6, 1\)"), ((3, 2), r"got \(3, 2\)"), ((1, 3), r"got \(1, 3\)")],
)
def test_wrong_shaped_continuous_actions_raise(shape, message):
    envs = CartPoleVectorEnv(num_envs=3)
    envs.reset(seed=0)
    expected = r"actions: expected shape \(3, 1\) or \(3,\) for 3 continuous cart-pole\(s\), "
    with pytest.raises(ValueError, match=expected + message):
        envs.step(np.zeros(shape, dtype=np.float32))
    assert envs.step(np.zeros(3))[4]["force"].tolist() == [0.0, 0.0, 0.0]  # (N,) is fine


def test_discrete_actions_must_be_0_or_1():
    envs = CartPoleVectorEnv(num_envs=2, action_mode="discrete")
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="actions: expected 0 or 1 for the discrete cart-pole"):
        envs.step(np.array([1, 2]))
    with pytest.raises(TypeError, match="actions: expected real numbers, got dtype <U1"):
        envs.step(np.array(["1", "0"]))


def test_a_state_that_overflows_float32_is_non_finite():
    envs = CartPoleVectorEnv(num_envs=2, autoreset_mode="disabled", position_limit=1e300)
    envs.reset(seed=0)
    envs.state[0, 0] = 1e39  # finite in float64, inf in float32
    obs, _, term, _, info = envs.step(np.zeros((2, 1), dtype=np.float32))
    assert term.tolist() == [True, False]
    assert info["failure"][0] == "non_finite"
    assert np.isfinite(obs).all() and obs[0, 0] == 0.0


def test_rewards_are_float64_as_gymnasiums_vector_envs():
    envs = CartPoleVectorEnv(num_envs=2)
    envs.reset(seed=0)
    assert envs.step(np.zeros((2, 1)))[1].dtype == np.float64


def test_a_masked_reset_keeps_the_other_observations_and_the_state_option_broadcasts():
    envs = CartPoleVectorEnv(num_envs=3, autoreset_mode="disabled")
    obs, _ = envs.reset(seed=0)
    obs, *_ = envs.step(np.ones((3, 1)))
    mask = np.array([False, True, False])
    new, info = envs.reset(options={"reset_mask": mask, "state": [0.0, 0.0, 0.01, 0.0]})
    np.testing.assert_array_equal(new[~mask], obs[~mask])
    np.testing.assert_array_equal(envs.state[1], [0.0, 0.0, 0.01, 0.0])
    assert info["_episode_key"].tolist() == mask.tolist()
    with pytest.raises(ValueError, match=r"options\['state'\]: expected shape \(4,\) or \(3, 4\)"):
        envs.reset(options={"state": np.zeros((2, 4))})


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_pending_resets_are_the_envs_the_next_step_autoresets(mode):
    envs = CartPoleVectorEnv(num_envs=3, max_episode_steps=2, autoreset_mode=mode)
    envs.reset(seed=0)
    assert not envs.pending_resets().any()
    envs.step(np.zeros((3, 1), np.float32))
    envs.step(np.zeros((3, 1), np.float32))  # every episode is truncated here
    expected = mode is AutoresetMode.NEXT_STEP
    assert envs.pending_resets().tolist() == [expected] * 3
    assert envs.step_resetting()[1] == expected
