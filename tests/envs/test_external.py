"""Plant parameters of external envs: Pendulum-v1's g, m, l and MuJoCo's model arrays, changed
by robustlab's drift and randomize perturbations."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from robustlab.envs.external import could_be_parameter, env_parameters, external_params
from robustlab.wrappers import PerturbationError, wrap

MASS_RAMP = {"schedule": "ramp", "start": 1.0, "end": 2.0, "duration": 0.5}


def _rollout(env, steps: int, seed: int = 0) -> np.ndarray:
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for k in range(steps):
        obs, *_ = env.step(np.array([np.sin(0.3 * k)], dtype=np.float32))
        out.append(obs)
    return np.array(out)


def test_pendulum_parameters_are_named_with_units():
    params = env_parameters("Pendulum-v1")
    assert {name: p.unit for name, p in params.items()} == {"g": "m/s²", "m": "kg", "l": "m"}


def test_constant_drift_on_pendulum_equals_the_env_built_with_that_mass():
    # Drift writes PendulumEnv.m before every step: the same as an env made with m = 1.5 kg.
    drifted = wrap(
        gym.make("Pendulum-v1"),
        "drift",
        parameters={"m": {"schedule": "constant", "value": 1.5}},
    )
    reference = gym.make("Pendulum-v1")
    reference.unwrapped.m = 1.5
    np.testing.assert_array_equal(_rollout(drifted, 30), _rollout(reference, 30))
    nominal = _rollout(gym.make("Pendulum-v1"), 30)
    assert not np.array_equal(nominal, _rollout(reference, 30))


def test_pendulum_drift_records_the_true_values():
    env = wrap(gym.make("Pendulum-v1"), "drift", parameters={"m": MASS_RAMP})
    env.reset(seed=0)
    for _ in range(11):  # step 11 runs at t = 0.5 s (dt = 0.05 s): the ramp's end
        *_, info = env.step(np.zeros(1, np.float32))
    assert info["drift"]["m"] == pytest.approx(2.0)
    assert env.unwrapped.m == pytest.approx(2.0)


def test_pendulum_randomize_single_equals_batched():
    table = {"l": {"distribution": "uniform", "low": 0.5, "high": 1.5}}
    vector = wrap(
        gym.make_vec("Pendulum-v1", num_envs=3, vectorization_mode="sync"),
        "randomize",
        parameters=table,
    )
    vector.reset(seed=7)
    batched = external_params(vector).param("l")
    singles = []
    for i in range(3):
        env = wrap(gym.make("Pendulum-v1"), "randomize", parameters=table)
        env.reset(seed=7 + i)
        singles.append(env.unwrapped.l)
    np.testing.assert_array_equal(batched, singles)
    assert len(set(singles)) == 3 and all(0.5 <= v <= 1.5 for v in singles)


def test_unknown_parameter_names_the_envs_own():
    with pytest.raises(PerturbationError) as error:
        wrap(gym.make("Pendulum-v1"), "randomize", parameters={
            "pole_mass": {"distribution": "uniform", "low": 0.5, "high": 1.5}})  # fmt: skip
    assert str(error.value) == (
        "randomize: parameters: unknown parameter(s) ['pole_mass'] of Pendulum-v1; known: g, m, l"
    )


def test_an_invalid_value_ends_the_episode():
    env = wrap(
        gym.make("Pendulum-v1"),
        "drift",
        parameters={"l": {"schedule": "step", "start": 1.0, "end": -1.0, "time": 0.1}},
    )
    env.reset(seed=0)
    for _ in range(3):
        *_, terminated, _, info = env.step(np.zeros(1, np.float32))
        if terminated:
            break
    assert terminated and info["failure"] == "invalid_parameter"
    assert env.unwrapped.l > 0  # the last valid value stays


def test_names_a_config_accepts_before_it_knows_its_env():
    assert could_be_parameter("g") and could_be_parameter("pole_mass")
    assert could_be_parameter("hinge_damping") and could_be_parameter("slide_gear")
    assert not could_be_parameter("pole_lenght")


def test_envs_without_a_known_plant_have_no_parameters():
    assert external_params(gym.make("MountainCarContinuous-v0")) is None


# -- MuJoCo ---------------------------------------------------------------------------------


@pytest.fixture
def mujoco():
    return pytest.importorskip("mujoco")


def test_inverted_pendulum_parameters_are_the_models(mujoco):
    params = env_parameters("InvertedPendulum-v5")
    assert list(params) == [
        "cart_mass",
        "pole_mass",
        "slider_damping",
        "hinge_damping",
        "slide_gear",
    ]
    env = gym.make("InvertedPendulum-v5")
    values = {name: external_params(env).param(name)[0] for name in params}
    model = env.unwrapped.model
    assert values["pole_mass"] == model.body_mass[2]
    assert values["slide_gear"] == model.actuator_gear[0, 0] == 100.0
    assert values["hinge_damping"] == values["slider_damping"] == 1.0
    assert external_params(env).param("time_step")[0] == pytest.approx(0.04)


def test_randomized_mass_is_written_to_each_model_with_its_inertia(mujoco):
    table = {"pole_mass": {"distribution": "uniform", "low": 0.5, "high": 2.0}}
    vector = gym.make_vec("InvertedPendulum-v5", num_envs=3, vectorization_mode="sync")
    nominal_mass = vector.envs[0].unwrapped.model.body_mass[2]
    nominal_inertia = vector.envs[0].unwrapped.model.body_inertia[2].copy()
    wrapped = wrap(vector, "randomize", parameters=table)
    wrapped.reset(seed=0)
    for env in vector.envs:
        model = env.unwrapped.model
        factor = model.body_mass[2] / nominal_mass
        assert 0.5 <= factor <= 2.0
        np.testing.assert_allclose(model.body_inertia[2], nominal_inertia * factor)
    masses = [e.unwrapped.model.body_mass[2] for e in vector.envs]
    assert len(set(masses)) == 3  # each copy has its own model


def test_gear_drift_changes_what_an_action_does(mujoco):
    def first_velocity(gear: float) -> float:
        env = wrap(
            gym.make("InvertedPendulum-v5"),
            "drift",
            parameters={"slide_gear": {"schedule": "constant", "value": gear}},
        )
        env.reset(seed=0)
        obs, *_ = env.step(np.ones(1, np.float32))
        return float(obs[2])  # the cart's velocity, m/s

    assert first_velocity(0.5) == pytest.approx(0.5 * first_velocity(1.0), rel=0.05)
