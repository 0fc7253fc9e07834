"""Sensor wrappers: identity at zero, statistics as documented, single == batched, any Box env."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

from robustlab.wrappers import PerturbationError, wrap

from .echo_env import EchoEnv, echo_vector
from .helpers import (
    assert_identity,
    assert_single_equals_batched,
    batched,
    random_actions,
    single,
)

pytestmark = pytest.mark.filterwarnings("ignore:.*WARN.*:UserWarning")

ACTIVE = {
    "sensor_noise": {"std": [0.01, 0.1, 0.0, 0.2]},
    "obs_bias": {"offset": [0.01, 0.0, -0.02, 0.0], "walk_std": [0.001, 0.0, 0.002, 0.0]},
    "quantize": {"resolution": [0.01, 0.0, 0.005, 0.05]},
    "dropout": {"probability": 0.2, "duration": 3, "mode": "zero"},
}
ZERO = {
    "sensor_noise": {"std": 0.0},
    "obs_bias": {},
    "quantize": {"resolution": 0.0},
    "dropout": {"probability": 0.0, "duration": 4},
}


@pytest.mark.parametrize("name", list(ZERO))
def test_zero_level_is_the_identity(name):
    assert_identity([(name, ZERO[name])])


@pytest.mark.parametrize("name", list(ACTIVE))
def test_single_equals_batched(name):
    p = [(name, ACTIVE[name])]
    assert (
        assert_single_equals_batched(lambda: single(p), lambda n: batched(p, n), info_keys=[name])
        > 6
    )


@pytest.mark.parametrize("name", list(ACTIVE))
def test_check_env_passes(name):
    check_env(single([(name, ACTIVE[name])]), skip_render_check=True)


@pytest.mark.parametrize("name", list(ACTIVE))
def test_works_on_pendulum(name):
    p = [(name, {"std": 0.1} if name == "sensor_noise" else ACTIVE[name])]
    if name != "sensor_noise":
        p = [(name, {k: (v[:3] if isinstance(v, list) else v) for k, v in ACTIVE[name].items()})]
    check_env(wrap(gym.make("Pendulum-v1"), *p[0][:1], **p[0][1]), skip_render_check=True)
    assert_single_equals_batched(
        lambda: wrap(gym.make("Pendulum-v1"), p[0][0], **p[0][1]),
        lambda n: wrap(
            gym.make_vec("Pendulum-v1", num_envs=n, vectorization_mode="sync"), p[0][0], **p[0][1]
        ),
        steps=30,
        info_keys=[name],
    )


def _readings(name, args, num_envs=512, steps=40):
    envs = wrap(echo_vector(num_envs, dims=2), name, **args)
    envs.reset(seed=1)
    values = np.full((num_envs, 2), 0.5, dtype=np.float32)
    out, infos = [], []
    for _ in range(steps):
        obs, *_, info = envs.step(values)
        out.append(obs)
        infos.append(info)
    return np.array(out[1:]), infos[1:]  # the first step's obs is an echo of 0.5 too


def test_noise_statistics_match_the_std():
    obs, infos = _readings("sensor_noise", {"std": [0.1, 0.0]})
    assert abs(obs[..., 0].mean() - 0.5) < 0.003
    assert abs(obs[..., 0].std() - 0.1) < 0.002
    np.testing.assert_array_equal(obs[..., 1], 0.5)
    np.testing.assert_allclose(infos[-1]["sensor_noise"][:, 0], obs[-1, :, 0] - 0.5, atol=1e-6)


def test_bias_offset_and_random_walk_statistics():
    obs, infos = _readings("obs_bias", {"offset": [0.2, -0.1], "walk_std": [0.01, 0.0]}, steps=101)
    np.testing.assert_allclose(obs[..., 1], 0.4, atol=1e-6)
    # after t steps the walk has std 0.01·sqrt(t); obs step k (k = 2..) is walk step k
    final = obs[-1, :, 0] - 0.7
    assert abs(final.mean()) < 0.01
    assert abs(final.std() - 0.01 * np.sqrt(101)) < 0.012
    assert infos[-1]["obs_bias"].shape == (512, 2)


def test_quantisation_grid():
    env = wrap(EchoEnv(2), "quantize", resolution=[0.25, 0.0])
    env.reset(seed=0)
    for value in (0.1, 0.13, -0.37, 2.6):
        obs, *_, info = env.step(np.array([value, value], dtype=np.float32))
        assert obs[0] == np.float32(np.round(value / 0.25) * 0.25)
        assert obs[1] == np.float32(value)
        assert info["quantize"][0] == pytest.approx(obs[0] - value, abs=1e-6)


@pytest.mark.parametrize("duration", [1, 4])
def test_dropout_rate_and_modes(duration):
    p = 0.05
    obs, infos = _readings(
        "dropout", {"probability": p, "duration": duration, "mode": "zero"}, steps=400
    )
    expected = p * duration / (p * duration + 1 - p)
    lost = np.array([i["dropout"] for i in infos])
    assert abs(lost.mean() - expected) < 0.01
    np.testing.assert_array_equal(obs[lost], 0.0)
    np.testing.assert_array_equal(obs[~lost], 0.5)


def test_dropout_holds_the_last_value():
    env = wrap(EchoEnv(1), "dropout", probability=0.3, duration=2, mode="hold")
    env.reset(seed=2)
    last = 0.0
    seen_hold = False
    for t in range(200):
        obs, *_, info = env.step(np.array([float(t)], dtype=np.float32))
        if info["dropout"][0]:
            assert obs[0] == last
            seen_hold = True
        else:
            assert obs[0] == t
        last = obs[0]
    assert seen_hold


def test_whole_observation_dropout():
    _obs, infos = _readings("dropout", {"probability": 0.1, "independent": False})
    lost = np.array([i["dropout"] for i in infos])
    np.testing.assert_array_equal(lost[..., 0], lost[..., 1])


def test_noise_widens_only_the_noisy_dimensions():
    env = single([("sensor_noise", {"std": [0.1, 0.0, 0.0, 0.0]})])
    assert env.observation_space.low[0] == -np.inf
    assert env.observation_space.low[2] == single().observation_space.low[2]


@pytest.mark.parametrize(
    ("name", "args", "message"),
    [
        ("sensor_noise", {"std": -0.1}, "sensor_noise: std must be >= 0, got -0.1"),
        ("sensor_noise", {"std": [0.1, -1]}, "sensor_noise: std[1] must be >= 0, got -1"),
        (
            "sensor_noise",
            {"std": [0.1, 0.2]},
            "sensor_noise: std has 2 values but the space has 4 dimensions",
        ),
        (
            "sensor_noise",
            {"stdd": 1},
            "sensor_noise: unknown key 'stdd'; did you mean 'std'? known: std",
        ),
        ("sensor_noise", {"std": True}, "sensor_noise: std must be a number, got True"),
        ("dropout", {"probability": 1.5}, "dropout: probability must be <= 1.0, got 1.5"),
        ("dropout", {"duration": 0}, "dropout: duration must be >= 1, got 0"),
        ("dropout", {"mode": "last"}, "dropout: mode must be one of 'hold' or 'zero', got 'last'"),
        ("quantize", {"resolution": -1}, "quantize: resolution must be >= 0, got -1"),
        ("obs_bias", {"walk_std": [-0.1]}, "obs_bias: walk_std[0] must be >= 0, got -0.1"),
    ],
)
def test_bad_arguments(name, args, message):
    with pytest.raises(PerturbationError) as err:
        single([(name, args)])
    assert str(err.value) == message


def test_needs_a_box_observation():
    with pytest.raises(PerturbationError, match="sensor_noise: needs a 1-D Box observation space"):
        wrap(gym.make("FrozenLake-v1"), "sensor_noise", std=0.1)


@settings(max_examples=15, deadline=None)
@given(
    std=st.lists(st.floats(0, 2), min_size=4, max_size=4),
    resolution=st.just(0.0) | st.floats(0.001, 0.5),
    seed=st.integers(0, 2**31),
)
def test_shapes_and_dtypes_are_kept(std, resolution, seed):
    p = [("sensor_noise", {"std": std}), ("quantize", {"resolution": resolution})]
    env = single(p)
    obs, _ = env.reset(seed=seed)
    assert obs.shape == (4,) and obs.dtype == np.float32
    obs, *_ = env.step(random_actions(1, 1)[0, 0])
    assert obs.shape == (4,) and obs.dtype == np.float32
    envs = batched(p, 2)
    obs, _ = envs.reset(seed=seed)
    assert obs.shape == (2, 4) and obs.dtype == np.float32
    if resolution > 0:
        grid = obs / np.float32(resolution)
        np.testing.assert_allclose(grid, np.round(grid), atol=1e-3)


def test_a_loss_longer_than_the_episode_is_named():
    from robustlab.study import StudyError, parse_study
    from robustlab.wrappers.horizon import HorizonWarning

    with pytest.warns(HorizonWarning, match=r"dropout: duration: a loss of 600 steps is longer "
                      r"than the episode \(500 steps\)"):  # fmt: skip
        wrap(gym.make("robustlab/ContinuousCartPole-v1"), "dropout", probability=0.1, duration=600)
    data = {
        "name": "lost",
        "seeds": [0],
        "agents": [{"name": "lqr", "algo": "lqr", "train_perturbations": [
            {"name": "dropout", "arguments": {"probability": 0.01, "duration": 501}}]}],
    }  # fmt: skip
    with pytest.raises(StudyError) as refused:
        parse_study(data, "lost.toml")
    assert str(refused.value) == (
        "lost.toml: agents[0].train_perturbations[0]: dropout: duration: a loss of 501 steps is "
        "longer than the episode (500 steps); expected at most 500 (a reading lost for the rest "
        "of the episode)"
    )


@pytest.mark.parametrize("path", ["compiled", "uncompiled"])
def test_the_flat_noise_pass_gives_the_bits_of_the_loop_over_slots(path):
    # add_noise's pass for noise on all four dimensions of every slot reads the draws' words
    # as uint16 table indices; it must give what the loop over slots and the stream give.
    from robustlab import streams
    from robustlab.envs import compiled
    from robustlab.wrappers import sensor

    kernels = sensor.COMPILED if path == "compiled" else sensor.PLAIN
    n = 37
    rng = np.random.default_rng(0)
    keys = rng.integers(0, 2**63, n, dtype=np.uint64)
    elapsed = rng.integers(0, 500, n)
    std = rng.uniform(0.0, 0.1, (n, 4)).astype(np.float32)
    below = rng.standard_normal((n, 4)).astype(np.float32)
    results = []
    for every in (True, False):
        noise, out = np.empty_like(below), np.empty_like(below)
        compiled.call(
            kernels.add_noise, keys, elapsed, np.ones(n, dtype=bool), every, np.arange(4), std,
            below, noise, out, streams.NORMAL_TABLE, np.zeros(n, dtype=np.uint64),
        )  # fmt: skip
        results.append((noise, out))
    expected = streams.normal(keys, elapsed, 4) * std
    for noise, out in results:
        np.testing.assert_array_equal(noise, expected)
        np.testing.assert_array_equal(out, below + expected)
