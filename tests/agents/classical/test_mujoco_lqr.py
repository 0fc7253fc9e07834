"""LQR on MuJoCo's InvertedPendulum-v5: finite-difference linearisation, dlqr design, balance."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("mujoco")

from robustlab.agents.classical.mujoco_lqr import (
    MujocoLqrConfig,
    design_mujoco_lqr,
    linearise_mujoco,
    load_mujoco_lqr,
    train_mujoco_lqr,
)


@pytest.fixture
def env():
    env = gym.make("InvertedPendulum-v5")
    yield env
    env.close()


def test_the_model_uses_rk4_which_mjd_transition_fd_refuses(env):
    import mujoco

    assert env.unwrapped.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4


def test_linearisation_predicts_a_small_step(env):
    linear = linearise_mujoco(env)
    assert linear.A.shape == (4, 4) and linear.B.shape == (4, 1)
    assert linear.dt == pytest.approx(0.04)
    # the upright pole is unstable: the open loop has an eigenvalue outside the unit circle
    assert np.abs(np.linalg.eigvals(linear.A)).max() > 1.0
    env.reset(seed=0)
    x = np.array([0.001, -0.002, 0.005, 0.003])  # small: the error is second order
    u = np.array([0.02])
    env.unwrapped.set_state(x[:2], x[2:])
    obs, *_ = env.step(u.astype(np.float32))
    predicted = linear.f0 + linear.A @ (x - linear.x0) + linear.B @ (u - linear.u0)
    np.testing.assert_allclose(obs, predicted, rtol=1e-3, atol=1e-7)


def test_lqr_balances_every_episode_to_the_time_limit(env):
    policy = design_mujoco_lqr(env)
    assert policy.info["closed_loop_spectral_radius"] < 1.0
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        steps = 0
        while True:
            obs, _, terminated, truncated, _ = env.step(policy.act(obs[None])[0])
            steps += 1
            if terminated or truncated:
                break
        assert truncated and not terminated and steps == 1000
        assert abs(obs[1]) < 0.01  # the pole is upright, rad


def test_save_and_load_give_the_same_actions(env, tmp_path):
    policy = train_mujoco_lqr(MujocoLqrConfig(R=2.0), env_id="InvertedPendulum-v5").policy
    policy.save(tmp_path)
    loaded = load_mujoco_lqr(tmp_path)
    obs = np.random.default_rng(0).normal(0, 0.05, size=(8, 4))
    np.testing.assert_array_equal(policy.act(obs), loaded.act(obs))
    assert loaded.act(obs).shape == (8, 1)


def test_q_must_weigh_every_state(env):
    with pytest.raises(ValueError, match=r"Q: expected 4 weights \(\[qpos, qvel\]\), got 2"):
        train_mujoco_lqr(MujocoLqrConfig(Q=(1.0, 1.0)), env_id="InvertedPendulum-v5")
