"""Drift and randomisation: the physics really changes, the recorded values follow the schedule,
invalid values end the episode with a reason, single == batched."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

from robustlab.wrappers import INVALID_PARAMETER, PerturbationError, wrap

from .helpers import (
    ENV_ID,
    assert_identity,
    assert_single_equals_batched,
    batched,
    random_actions,
    run_episode,
    single,
)

pytestmark = pytest.mark.filterwarnings("ignore:.*WARN.*:UserWarning")

RAMP = {"schedule": "ramp", "start": 1.0, "end": 2.0, "time": 0.1, "duration": 0.2}
ZERO_FORCE = np.zeros((200, 1), dtype=np.float32)


def drift(**parameters):
    return [("drift", {"parameters": parameters})]


def test_identity_at_zero_level():
    assert_identity(drift())
    assert_identity(drift(pole_half_length={"schedule": "constant", "value": 1.0}))
    assert_identity([("randomize", {"parameters": {}})])
    assert_identity(
        [
            (
                "randomize",
                {"parameters": {"cart_mass": {"distribution": "uniform", "low": 1, "high": 1}}},
            )
        ]
    )


def test_ramp_is_recorded_and_changes_the_trajectory():
    env = single(drift(pole_half_length=RAMP))
    out = run_episode(env, 0, ZERO_FORCE)
    plain = run_episode(single(), 0, ZERO_FORCE)
    lengths = [info["drift"]["pole_half_length"] for info in out["info"][1:]]
    t = np.arange(len(lengths)) * 0.02
    expected = 0.5 * (1.0 + np.clip((t - 0.1) / 0.2, 0, 1))
    np.testing.assert_allclose(lengths, expected, rtol=1e-12)
    assert env.unwrapped.params.pole_half_length == pytest.approx(lengths[-1])
    # identical until the ramp starts (step 6 is the first to run with a longer pole) ...
    np.testing.assert_array_equal(np.array(out["obs"][:7]), np.array(plain["obs"][:7]))
    # ... then a longer pole falls more slowly
    n = min(len(out["obs"]), len(plain["obs"])) - 1
    assert not np.array_equal(out["obs"][n], plain["obs"][n])
    assert len(out["obs"]) > len(plain["obs"])


@pytest.mark.parametrize(
    ("schedule", "expected"),
    [
        ({"schedule": "constant", "value": 3.0, "relative": False}, lambda t: np.full_like(t, 3.0)),
        (
            {"schedule": "step", "start": 1.0, "end": 2.0, "time": 0.1},
            lambda t: np.where(t >= 0.1 - 1e-9, 2.0, 1.0),
        ),
        (
            {"schedule": "sine", "mean": 1.0, "amplitude": 0.5, "period": 0.4},
            lambda t: 1 + 0.5 * np.sin(2 * np.pi * t / 0.4),
        ),
    ],
)
def test_schedules_follow_their_formula(schedule, expected):
    out = run_episode(single(drift(cart_mass=schedule)), 1, ZERO_FORCE[:20])
    masses = np.array([info["drift"]["cart_mass"] for info in out["info"][1:]])
    t = np.arange(len(masses)) * 0.02
    np.testing.assert_allclose(masses, expected(t), rtol=1e-12)


@pytest.mark.parametrize("path", [True, False], ids=["compiled", "uncompiled"])
def test_the_sine_schedule_is_numpys_sine_to_the_last_bit(path):
    # The drift's one sine is math.sin in a compiled function (the C library's); numpy's own
    # np.sin of the same arguments gives the same bits here, over periods, phases and times of
    # long episodes (a platform whose numpy sine differed would fail this, and fuse anyway).
    from robustlab.envs import compiled
    from robustlab.wrappers import plant

    t = np.arange(5000) * 0.02
    kernels = plant.COMPILED if path else plant.PLAIN
    for period in (0.1, 0.4, 1.0, 3.7, 25.0):
        for phase in (0.0, 0.3, -1.0, 3.14159):
            fields = np.zeros((1, 4, len(t)))
            fields[0] = np.array([1.0, 0.5, period, phase])[:, None]
            out = np.empty(len(t))
            base = np.ones(len(t))
            compiled.call(kernels.schedule_values, plant.SINE, True, fields, 0, t, base, out)
            expected = 1.0 + 0.5 * np.sin(2 * np.pi * t / period + phase)
            np.testing.assert_array_equal(out, expected, err_msg=f"{period} {phase}")


def test_random_walk_stays_within_bounds_and_moves():
    walk = {"schedule": "random_walk", "std": 0.2, "low": 0.8, "high": 1.3}
    envs = batched(drift(cart_mass=walk), 64)
    envs.reset(seed=0)
    values = []
    for a in np.zeros((40, 64, 1), dtype=np.float32):
        *_, info = envs.step(a)
        values.append(info["drift"]["cart_mass"])
    values = np.array(values)
    assert values.min() >= 0.8 and values.max() <= 1.3
    assert np.unique(values).size > 100


def test_drift_restores_the_nominal_at_reset():
    env = single(drift(pole_half_length=RAMP))
    run_episode(env, 0, ZERO_FORCE)
    env.reset(seed=1)
    assert env.unwrapped.params.pole_half_length == 0.5


def test_non_finite_or_invalid_values_end_the_episode_with_a_reason():
    wild = {"schedule": "ramp", "start": 1.0, "end": -1.0, "duration": 0.1}
    env = single(drift(pole_mass=wild))
    out = run_episode(env, 0, ZERO_FORCE)
    assert out["done"][-1] == (True, False)
    assert out["info"][-1]["failure"] == INVALID_PARAMETER
    assert len(out["done"]) == 4  # step 4 runs at t = 0.06 s, where the factor is -0.2
    assert env.unwrapped.params.pole_mass > 0  # the plant never got the invalid value
    huge = {"schedule": "constant", "value": 1e300}
    out = run_episode(single(drift(pole_mass=huge, cart_mass=huge)), 0, ZERO_FORCE)
    assert out["done"][-1][0]


def test_invalid_values_in_a_batch_end_only_their_episodes_and_autoreset():
    wild = {"schedule": "sine", "mean": 1.0, "amplitude": 2.0, "period": 0.5}
    p = drift(pole_mass=wild)
    assert_single_equals_batched(
        lambda: single(p), lambda n: batched(p, n), steps=80, info_keys=["drift"]
    )
    envs = batched(p, 4)
    envs.reset(seed=0)
    for a in np.zeros((30, 4, 1), dtype=np.float32):
        _, _, terminated, _, info = envs.step(a)
        if terminated.any():
            assert set(info["failure"][terminated]) <= {INVALID_PARAMETER, "angle", "position"}
    assert np.all(envs.unwrapped.params.pole_mass > 0)


@pytest.mark.parametrize(
    "p",
    [
        drift(
            pole_half_length=RAMP,
            cart_mass={"schedule": "random_walk", "std": 0.05, "low": 0.5, "high": 2},
        ),
        [
            (
                "randomize",
                {
                    "parameters": {
                        "pole_half_length": {
                            "distribution": "uniform",
                            "low": 0.5,
                            "high": 1.5,
                            "coupled": ["pole_mass"],
                        }
                    }
                },
            )
        ],
        [
            (
                "randomize",
                {
                    "parameters": {
                        "cart_mass": {"distribution": "log_uniform", "low": 0.5, "high": 2.0}
                    }
                },
            ),
            ("drift", {"parameters": {"cart_mass": RAMP}}),
        ],
    ],
)
def test_single_equals_batched(p):
    keys = [name for name, _ in p]
    assert (
        assert_single_equals_batched(
            lambda: single(p), lambda n: batched(p, n), steps=150, info_keys=keys
        )
        > 6
    )


def test_randomize_statistics_and_coupling():
    lengths = {"distribution": "uniform", "low": 0.9, "high": 1.1, "coupled": ["pole_mass"]}
    masses = {"distribution": "normal", "mean": 2.0, "std": 0.1, "relative": False}
    envs = batched(
        [("randomize", {"parameters": {"pole_half_length": lengths, "cart_mass": masses}})], 4000
    )
    envs.reset(seed=0)
    params = envs.unwrapped.params
    assert 0.45 <= params.pole_half_length.min() and params.pole_half_length.max() <= 0.55
    assert abs(params.pole_half_length.mean() - 0.5) < 0.002
    assert abs(params.pole_half_length.std() - 0.1 * 0.5 / np.sqrt(3)) < 0.002
    np.testing.assert_allclose(params.pole_mass / 0.1, params.pole_half_length / 0.5)
    assert abs(params.cart_mass.mean() - 2.0) < 0.01 and abs(params.cart_mass.std() - 0.1) < 0.01


def test_randomize_redraws_at_each_reset_and_changes_the_physics():
    p = [
        (
            "randomize",
            {
                "parameters": {
                    "pole_half_length": {"distribution": "uniform", "low": 0.5, "high": 2.0}
                }
            },
        )
    ]
    env = single(p)
    drawn = set()
    for seed in range(5):
        out = run_episode(env, seed, ZERO_FORCE[:3])
        drawn.add(out["info"][1]["randomize"]["pole_half_length"])
        assert (
            out["info"][1]["randomize"]["pole_half_length"] == env.unwrapped.params.pole_half_length
        )
    assert len(drawn) == 5
    a = run_episode(single(p), 0, ZERO_FORCE)
    b = run_episode(single(), 0, ZERO_FORCE)
    assert len(a["obs"]) != len(b["obs"]) or not np.array_equal(a["obs"][-1], b["obs"][-1])


def test_randomize_invalid_draw_fails_at_the_first_step():
    p = [
        (
            "randomize",
            {"parameters": {"pole_mass": {"distribution": "normal", "mean": 0.0, "std": 1.0}}},
        )
    ]
    env = single(p)
    failures = 0
    for seed in range(20):
        out = run_episode(env, seed, ZERO_FORCE[:2])
        if out["info"][1].get("failure") == INVALID_PARAMETER:
            failures += 1
            assert out["done"][0] == (True, False)
    assert 3 < failures < 17


def test_randomize_must_be_inside_drift():
    envs = wrap(gym.make(ENV_ID), "drift", parameters={"cart_mass": RAMP})
    with pytest.raises(
        PerturbationError, match="randomize: must be applied before \\(inside\\) drift"
    ):
        wrap(
            envs,
            "randomize",
            parameters={"cart_mass": {"distribution": "uniform", "low": 1, "high": 2}},
        )


def test_check_env_passes():
    check_env(single(drift(pole_half_length=RAMP)), skip_render_check=True)


def test_needs_replaceable_parameters():
    # MountainCarContinuous's plant is not one robustlab can change (robustlab.envs.external)
    with pytest.raises(PerturbationError, match="drift: needs an env whose unwrapped env exposes"):
        wrap(gym.make("MountainCarContinuous-v0"), "drift", parameters={"cart_mass": RAMP})


def test_external_env_names_its_parameters():
    with pytest.raises(PerturbationError) as error:
        wrap(gym.make("Pendulum-v1"), "drift", parameters={"cart_mass": RAMP})
    assert str(error.value) == (
        "drift: parameters: unknown parameter(s) ['cart_mass'] of Pendulum-v1; known: g, m, l"
    )


@pytest.mark.parametrize(
    ("name", "args", "message"),
    [
        (
            "drift",
            {"parameters": {"pole_len": RAMP}},
            "drift: parameters: unknown cart-pole parameter(s) ['pole_len'] in parameters; known: "
            "gravity, cart_mass, pole_mass, pole_half_length, force_max, time_step, cart_friction, "
            "pole_friction, position_limit, angle_limit",
        ),
        (
            "drift",
            {"parameters": {"cart_mass": {"schedule": "ramp", "end": 2.0, "duration": 0}}},
            "drift: parameters.cart_mass.duration must be > 0.0, got 0",
        ),
        (
            "drift",
            {"parameters": {"cart_mass": {"schedule": "ramp", "end": 2.0}}},
            "drift: parameters.cart_mass.duration is required",
        ),
        (
            "drift",
            {"parameters": {"cart_mass": {"schedule": "wobble"}}},
            "drift: parameters.cart_mass: unknown 'schedule' 'wobble'; known: 'constant', 'step', "
            "'ramp', 'sine', 'random_walk'",
        ),
        (
            "drift",
            {
                "parameters": {
                    "cart_mass": {"schedule": "ramp", "end": 2.0, "duration": 1, "speed": 3}
                }
            },
            "drift: parameters.cart_mass: unknown key 'speed'; known: relative, schedule, start, "
            "end, time, duration",
        ),
        (
            "randomize",
            {"parameters": {"cart_mass": {"distribution": "uniform", "low": 2, "high": 1}}},
            "randomize: parameters.cart_mass: uniform needs low <= high, got low=2.0, high=1.0",
        ),
        (
            "drift",
            {"parameters": {"cart_mass": {"schedule": "constant", "value": float("nan")}}},
            "drift: parameters.cart_mass.value must be a finite number, got nan",
        ),
        (
            "drift",
            {"parameters": {"cart_mass": 2.0}},
            "drift: parameters.cart_mass must be a table, got 2.0",
        ),
        (
            "randomize",
            {"parameters": {"cart_mass": {"distribution": "log_uniform", "low": 0, "high": 1}}},
            "randomize: parameters.cart_mass.low must be > 0.0, got 0",
        ),
    ],
)
def test_bad_arguments(name, args, message):
    with pytest.raises(PerturbationError) as err:
        single([(name, args)])
    assert str(err.value) == message


def test_drift_swept_by_dotted_path_values_are_plain_numbers():
    from robustlab.wrappers import validate_arguments

    cfg = validate_arguments("drift", {"parameters": {"pole_half_length": RAMP}})
    assert cfg.model_dump()["parameters"]["pole_half_length"]["end"] == 2.0
    assert random_actions(1, 1).shape == (1, 1, 1)


@settings(max_examples=15, deadline=None)
@given(
    start=st.floats(0.2, 3.0),
    end=st.floats(0.2, 3.0),
    duration=st.floats(0.02, 2.0),
    seed=st.integers(0, 1000),
)
def test_recorded_ramp_stays_between_its_ends(start, end, duration, seed):
    ramp = {"schedule": "ramp", "start": start, "end": end, "duration": duration}
    out = run_episode(single(drift(cart_mass=ramp)), seed, ZERO_FORCE[:30])
    values = np.array([info["drift"]["cart_mass"] for info in out["info"][1:]])
    assert values.dtype == np.float64 and values[0] == pytest.approx(start)
    assert np.all(values >= min(start, end) - 1e-12) and np.all(values <= max(start, end) + 1e-12)
    assert np.all(np.diff(values) * np.sign(end - start) >= -1e-12)  # monotone towards the end
