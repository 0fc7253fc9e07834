"""Identification on robustlab's env with a known, non-nominal plant, under sensor noise and a
step of observation latency; the identified model's file; the twin's unexplained residual."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import robustlab
from robustlab.agents.classical import LqrConfig, lqr_gain
from robustlab.sysid import ExcitationConfig, identify, load_identified, prbs, write_identified
from robustlab.wrappers import wrap

TRUTH = {"cart_mass": 1.3, "pole_half_length": 0.6, "cart_friction": 0.5}
"""A plant away from the nominal (1.0 kg, 0.5 m, frictionless) the fit starts from."""


def _plant():
    env = gym.make("robustlab/ContinuousCartPole-v1", **TRUTH)
    env = wrap(env, "sensor_noise", std=0.01)
    return wrap(env, "obs_delay", steps=1)


def _covers(result) -> dict[str, bool]:
    return {f: low <= TRUTH[f] <= high for f, (low, high) in result.intervals.items()}


def test_each_estimate_is_within_5_percent_from_20_episodes():
    result = identify(_plant(), episodes=20, seed=0)
    assert result.delay_steps == 1
    assert result.prior.cart_mass == 1.0  # the registered nominal, not the plant's truth
    for name, truth in TRUTH.items():
        assert getattr(result.params, name) == pytest.approx(truth, rel=0.05), name
    assert set(result.intervals) == set(TRUTH)
    # the sim is the plant's model: what is left is the sensors' 0.01 noise
    assert all(0.008 < r < 0.012 for r in result.residual_rms.values())


@pytest.mark.slow
def test_the_95_percent_intervals_cover_the_truth_in_90_percent_of_50_repeats():
    covered = {name: 0 for name in TRUTH}
    for repeat in range(50):
        result = identify(_plant(), episodes=20, seed=1000 * repeat)
        for name, ok in _covers(result).items():
            covered[name] += ok
    assert all(count >= 45 for count in covered.values()), covered


def test_the_identified_model_is_written_read_back_and_designable(tmp_path):
    env = gym.make("robustlab/ContinuousCartPole-v1", cart_mass=1.3)
    result = robustlab.identify(env, episodes=2, seed=0)
    for suffix in (".toml", ".json"):
        path = write_identified(result, tmp_path / f"model{suffix}")
        back = load_identified(path)
        assert back.params == result.params and back.intervals == result.intervals
    K = lqr_gain(LqrConfig(), back.params)
    assert K.shape == (1, 4) and np.all(np.isfinite(K))
    (tmp_path / "bad.toml").write_text("params = 3\n")
    with pytest.raises(ValueError, match="bad.toml: not an identified model"):
        load_identified(tmp_path / "bad.toml")


def test_the_same_call_gives_the_same_result_and_bad_input_is_named():
    env = gym.make("robustlab/ContinuousCartPole-v1", cart_mass=1.3)
    a = identify(env, episodes=2, seed=3)
    b = identify(env, episodes=2, seed=3)
    assert a.params == b.params
    with pytest.raises(ValueError, match=r"fields: unknown parameter\(s\) \['mass'\]"):
        identify(env, episodes=1, fields=("mass",))
    with pytest.raises(ValueError, match="cannot tell the nominal model"):
        identify(gym.make("Pendulum-v1"), episodes=1)
    with pytest.raises(ValueError, match="amplitude: expected in"):
        ExcitationConfig(amplitude=2.0)
    levels = prbs(np.random.default_rng(0), 50, ExcitationConfig(amplitude=0.2))
    assert set(np.unique(levels)) == {-0.2, 0.2}


def test_on_the_twin_the_latency_is_found_and_the_residual_exceeds_the_ideal_twin_s():
    real = identify(gym.make("robustlab/LabCartPoleTwin-v0", preset="real"), episodes=4, seed=0)
    ideal = identify(gym.make("robustlab/LabCartPoleTwin-v0"), episodes=4, seed=0)
    assert real.delay_steps == 1 and ideal.delay_steps == 0
    assert real.residual_rms["theta_dot"] > ideal.residual_rms["theta_dot"]
