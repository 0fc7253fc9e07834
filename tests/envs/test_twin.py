"""The IP02 twin: its derived sim, its physics against an independent implementation, energy,
the batch against the single env, and the sim it reduces to with its extras off."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import robustlab  # noqa: F401  (registers the ids)
from robustlab.envs import CartPoleEnv
from robustlab.envs.twin import (
    PRESETS,
    LabCartPoleTwinEnv,
    LabCartPoleTwinVectorEnv,
    TwinExtras,
    TwinParams,
    TwinPlant,
    energy,
    integrate,
    twin_sim_params,
)


def test_the_motor_law_folds_into_the_issue_s_numbers():
    p = TwinParams()
    assert p.force_per_volt == pytest.approx(1.26, abs=0.005)
    assert p.back_emf_damping == pytest.approx(6.3, abs=0.05)
    sim = twin_sim_params("long")
    assert sim.cart_friction == pytest.approx(11.7, abs=0.05)
    assert sim.cart_friction == pytest.approx(5.4 + p.back_emf_damping, rel=1e-12)
    assert sim.cart_mass == pytest.approx(0.50, abs=0.002)
    assert sim.force_max == pytest.approx(8.0 * p.force_per_volt, rel=1e-12)
    assert (sim.pole_mass, sim.pole_half_length) == (0.23, pytest.approx(0.3205))
    short = twin_sim_params("short")
    assert (short.pole_mass, short.pole_half_length) == (0.127, pytest.approx(0.16825))
    assert p.cart_encoder == pytest.approx(22.7485e-6, rel=1e-5)  # Quanser's K_EC
    assert p.position_limit == pytest.approx(0.357)


def test_the_sim_id_is_registered_with_the_derived_params():
    env = gym.make("robustlab/LabCartPoleTwinSim-v0")
    assert env.unwrapped.params == twin_sim_params("long")


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="unknown twin extra"):
        LabCartPoleTwinEnv(friction=True)
    with pytest.raises(ValueError, match="preset: expected one of ideal, real"):
        LabCartPoleTwinEnv(preset="rig")
    with pytest.raises(ValueError, match="TwinParams.cart_mass: expected > 0"):
        TwinParams(cart_mass=0.0)
    with pytest.raises(ValueError, match="pole: expected 'long' or 'short'"):
        TwinParams.with_pole("medium")
    assert PRESETS["real"] == TwinExtras(True, True, True, True)
    assert LabCartPoleTwinEnv(preset="real", latency=False).extras.latency is False
    env = LabCartPoleTwinEnv(coulomb=1.0, coulomb_friction=2.0)  # a study's floats
    assert env.extras.coulomb is True and env.twin.coulomb_friction == 2.0


# --- an independent implementation: Pyrado's mass-matrix form, one scalar at a time ----------


def _accelerations(s, volts, p: TwinParams, ex: TwinExtras):
    _, xd, th, thd = s
    current = (
        p.motor_efficiency * volts - p.gear_ratio * p.torque_constant * xd / p.pinion_radius
    ) / p.armature_resistance
    if ex.saturation:
        current = min(max(current, -p.current_max), p.current_max)
    force = (
        p.gear_efficiency
        * p.gear_ratio
        * p.motor_efficiency
        * p.torque_constant
        * current
        / p.pinion_radius
    )
    m, lh = p.pole_mass, p.pole_half_length
    j_eq = p.cart_mass + p.gear_efficiency * p.gear_ratio**2 * p.rotor_inertia / p.pinion_radius**2
    a = np.array([[m + j_eq, m * lh * math.cos(th)], [m * lh * math.cos(th), 4 / 3 * m * lh**2]])
    friction = p.coulomb_friction * math.tanh(xd / p.coulomb_velocity) if ex.coulomb else 0.0
    b = np.array(
        [
            force - p.cart_damping * xd - friction + m * lh * math.sin(th) * thd**2,
            m * lh * p.gravity * math.sin(th) - p.pole_damping * thd,
        ]
    )
    xdd, thdd = np.linalg.solve(a, b)
    return np.array([xd, xdd, thd, thdd])


def _reference_episode(p, ex, start, actions, dt=0.02, h=0.001):
    """States and observations of one episode, written apart from robustlab.envs.twin."""
    s, pending = np.array(start, dtype=float), 0.0
    steps = round(dt / h)

    def quantise(v, q):
        return round(v / q) * q if ex.quantisation else v

    last = (quantise(s[0] - dt * s[1], p.cart_encoder), quantise(s[2] - dt * s[3], p.pole_encoder))
    states, observations = [], []
    for a in actions:
        volts = a * p.voltage_max
        if ex.saturation:
            volts = min(max(volts, -p.voltage_max), p.voltage_max)
        if ex.latency:
            volts, pending = pending, volts
        for _ in range(steps):
            k1 = _accelerations(s, volts, p, ex)
            k2 = _accelerations(s + h / 2 * k1, volts, p, ex)
            k3 = _accelerations(s + h / 2 * k2, volts, p, ex)
            k4 = _accelerations(s + h * k3, volts, p, ex)
            s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        states.append(s.copy())
        if ex.quantisation:
            now = (quantise(s[0], p.cart_encoder), quantise(s[2], p.pole_encoder))
            observations.append([now[0], (now[0] - last[0]) / dt, now[1], (now[1] - last[1]) / dt])
            last = now
        else:
            observations.append(list(s))
    return np.array(states), np.array(observations)


@pytest.mark.parametrize("preset", ["ideal", "real"])
def test_the_single_env_agrees_with_an_independent_implementation(preset):
    env = LabCartPoleTwinEnv(preset=preset)
    actions = np.random.default_rng(3).uniform(-1.3, 1.3, 60) * np.array([0.0] + [1.0] * 59)
    start = [0.01, -0.02, 0.03, 0.1]
    env.reset(options={"state": start})
    states, observations = [], []
    for a in actions:
        obs, *_ = env.step([a])  # past the limits too: the physics goes on
        states.append(env.state)
        observations.append(obs)
    ref_states, ref_obs = _reference_episode(env.twin, env.extras, start, actions)
    np.testing.assert_allclose(np.array(states), ref_states, rtol=0, atol=1e-10)
    # float32 observations; quantised rates may differ by one count where a rounding ties
    p = env.twin
    atol = (2 * p.pole_encoder / 0.02) if preset == "real" else 1e-5
    np.testing.assert_allclose(np.array(observations), ref_obs, rtol=1e-6, atol=atol)


def test_the_batch_follows_single_envs_bit_for_bit_across_autoresets():
    n, steps = 3, 80
    envs = LabCartPoleTwinVectorEnv(n, preset="real", max_episode_steps=30)
    singles = [
        gym.make("robustlab/LabCartPoleTwin-v0", preset="real", max_episode_steps=30)
        for _ in range(n)
    ]
    obs, _ = envs.reset(seed=5)
    single_obs = [e.reset(seed=5 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.array(single_obs))
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, n, 1)).astype(np.float32)
    done = np.zeros(n, dtype=bool)
    for t in range(steps):
        obs, rewards, terminated, truncated, _ = envs.step(actions[t])
        for i, e in enumerate(singles):
            if done[i]:
                o, _ = e.reset()
                r, te, tr = 0.0, False, False
            else:
                o, r, te, tr, _ = e.step(actions[t, i])
            np.testing.assert_array_equal(obs[i], o)
            assert (rewards[i], terminated[i], truncated[i]) == (r, te, tr)
        done = terminated | truncated
    assert envs.elapsed_steps.max() < steps  # some env did reset on the way


def test_energy_is_conserved_without_motor_friction_and_damping():
    p = TwinParams(torque_constant=0.0, cart_damping=0.0, pole_damping=0.0)
    state = np.array([[0.0], [0.3], [2.0], [-1.0]])
    e0 = energy(state, p)[0]
    after = integrate(state, np.zeros(1), p, TwinExtras(), duration=10.0, substeps=10_000)
    assert abs(energy(after, p)[0] - e0) < 1e-8 * abs(e0)
    # ...and the motor's back-EMF and the damping take energy out
    damped = integrate(state, np.zeros(1), TwinParams(), TwinExtras(), duration=1.0, substeps=1000)
    assert energy(damped, TwinParams())[0] < energy(state, TwinParams())[0]


def test_with_extras_off_and_euler_at_the_control_step_the_twin_is_its_sim():
    # Same model, same integrator: only the order of the floating-point operations differs
    # (Cramer's rule here, gymnasium's expressions there), so 1e-12 over 50 steps (1 s).
    twin = LabCartPoleTwinEnv(substep=0.02, integrator="euler")
    sim = CartPoleEnv(twin_sim_params("long"))
    start = [0.02, 0.0, -0.03, 0.05]
    twin.reset(options={"state": start})
    sim.reset(options={"state": start})
    for a in np.random.default_rng(1).uniform(-1, 1, 50):
        twin.step([a])
        sim.step([a])
        np.testing.assert_allclose(twin.state, sim.state, rtol=1e-12, atol=1e-12)


def test_rk4_sub_steps_differ_from_the_sim_s_euler_by_its_local_error():
    # The sim's Euler step differs from the twin's (near exact) RK4 by O(dt²) per step: halving
    # the control step quarters the one-step difference.
    rng = np.random.default_rng(2)
    states = rng.uniform(-0.1, 0.1, (4, 20))
    volts = rng.uniform(-8, 8, 20)
    gaps = []
    for dt in (0.02, 0.01):
        fine = TwinPlant(20, TwinParams(), TwinExtras(), time_step=dt, substep=0.001)
        euler = TwinPlant(
            20, TwinParams(), TwinExtras(), time_step=dt, substep=dt, integrator="euler"
        )
        for plant in (fine, euler):
            plant.reset(np.ones(20, dtype=bool), states.T)
            plant.step(volts / 8.0)
        gaps.append(np.abs(fine.state - euler.state).max())
    assert 3.0 < gaps[0] / gaps[1] < 5.0
    # At 50 Hz the gap is large: the cart's mechanical time constant M / b = 0.50 / 11.7 = 43 ms
    # is barely two control steps, so Euler's error on x_dot and theta_dot reaches ~0.16 per step.
    assert gaps[0] < 0.2


def test_the_real_preset_reads_encoders_and_delays_the_voltage():
    env = LabCartPoleTwinEnv(preset="real")
    obs, _ = env.reset(seed=0)
    p = env.twin
    assert obs[0] == pytest.approx(round(obs[0] / p.cart_encoder) * p.cart_encoder, abs=1e-9)
    _, _, _, _, info = env.step([1.0])
    assert info["voltage"] == 0.0  # the first step applies the reset's zero
    _, _, _, _, info = env.step([2.0])
    assert info["voltage"] == 8.0  # the last action, clipped to the amplifier's 8 V
    ideal = LabCartPoleTwinEnv()
    ideal.reset(seed=0)
    assert ideal.step([1.5])[4]["voltage"] == 12.0  # unsaturated
