"""Pushes on MuJoCo envs: a force along the cart's slide joint through ``qfrc_applied``, whose
impulse changes the velocities as the model's mass matrix predicts."""

import gymnasium as gym
import numpy as np
import pytest

from robustlab.wrappers import PerturbationError, wrap

mujoco = pytest.importorskip("mujoco")

ENV_ID = "InvertedPendulum-v5"
BODY_MASS = (10.47197551196598, 5.018591641363306)
"""kg: the cart's and the pole's ``body_mass`` in InvertedPendulum-v5's model."""


def _first_step(force: float, seed: int, vector: bool = False):
    if vector:
        env = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync")
    else:
        env = gym.make(ENV_ID)
    env = wrap(env, "push", force=force, times=[0.0], duration=0.04, direction="left")
    env.reset(seed=[seed, seed + 1] if vector else seed)
    base = env.unwrapped.envs[0].unwrapped if vector else env.unwrapped
    mass = np.zeros((base.model.nv, base.model.nv))
    mujoco.mj_fullM(base.model, base.data, mass)  # at the reset state (set_state ran mj_forward)
    action = np.zeros((2, 1) if vector else (1,), dtype=np.float32)
    _, _, _, _, info = env.step(action)
    qvel = base.data.qvel.copy()
    applied = base.data.qfrc_applied.copy()
    env.close()
    return qvel, mass, info, applied


def test_a_push_changes_the_velocities_by_the_impulse_over_the_mass_matrix():
    force, duration = 50.0, 0.04  # N, s: one step of InvertedPendulum-v5
    free, mass, _, _ = _first_step(0.0, seed=3)
    pushed, _, info, applied = _first_step(force, seed=3)
    assert float(info["push"]) == -force, "left: along -x, N"
    np.testing.assert_array_equal(applied, 0.0)  # the push is taken off after its step
    change = pushed - free
    # impulse -F·T on the slider's dof: Δqvel = M⁻¹ [-F·T, 0] to first order in T
    predicted = np.linalg.solve(mass, np.array([-force * duration, 0.0]))
    np.testing.assert_allclose(change, predicted, rtol=0.05)
    # the cart alone would gain F·T/m_cart, cart and pole together F·T/(m_cart + m_pole):
    # the pole, hinged on the cart, takes part of the impulse, so the cart lands in between
    m_cart, m_pole = BODY_MASS
    assert force * duration / (m_cart + m_pole) < -change[0] < force * duration / m_cart


def test_a_push_acts_in_every_slot_of_a_vector_env():
    free, _, _, _ = _first_step(0.0, seed=5, vector=True)
    pushed, _, info, _ = _first_step(30.0, seed=5, vector=True)
    np.testing.assert_array_equal(info["push"], [-30.0, -30.0])
    assert pushed[0] < free[0], "slot 0's cart is pushed left"


def test_an_env_without_a_cart_is_refused_with_the_reason():
    with pytest.raises(PerturbationError, match="Pendulum-v1 has no external force input"):
        wrap(gym.make("Pendulum-v1"), "push", force=5.0, rate=1.0)
    with pytest.raises(PerturbationError, match="none of its actuators drives a slide joint"):
        wrap(gym.make("Reacher-v5"), "push", force=5.0, rate=1.0)
