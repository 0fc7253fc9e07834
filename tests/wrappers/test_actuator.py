"""Actuator wrappers: force units (N) on the cart-pole, action units elsewhere; statistics."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from robustlab.wrappers import PerturbationError, wrap

from .echo_env import EchoEnv, echo_vector
from .helpers import assert_identity, assert_single_equals_batched, batched, single

pytestmark = pytest.mark.filterwarnings("ignore:.*WARN.*:UserWarning")


def test_identity_at_zero_level():
    assert_identity([("action_noise", {"std": 0.0})])
    assert_identity([("saturation", {})])
    assert_identity([("saturation", {"force_limit": float("inf")})])


def test_action_noise_is_in_newtons_on_the_cart_pole():
    envs = batched([("action_noise", {"std": 2.0})], 2000)
    envs.reset(seed=0)
    _, _, _, _, info = envs.step(np.zeros((2000, 1), dtype=np.float32))
    force = info["force"]
    assert abs(force.std() - 2.0) < 0.1  # 2 N on a 10 N actuator
    np.testing.assert_allclose(force, info["action_noise"][:, 0], atol=1e-4)
    lab = batched([("action_noise", {"std": 0.2})], 2000, env_id="robustlab/CartPoleLab-v0")
    lab.reset(seed=0)
    *_, info = lab.step(np.zeros((2000, 1), dtype=np.float32))
    assert abs(info["force"].std() - 0.2) < 0.01  # 0.2 N on the lab's 1 N actuator


def test_action_noise_in_action_units_elsewhere():
    envs = wrap(echo_vector(3000, dims=2), "action_noise", std=0.5)
    envs.reset(seed=0)
    obs, *_ = envs.step(np.ones((3000, 2), dtype=np.float32))
    assert abs(obs.mean() - 1.0) < 0.02 and abs(obs.std() - 0.5) < 0.02


def test_saturation_clips_the_force_in_newtons():
    env = single([("saturation", {"force_limit": 4.0})])
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0.9], dtype=np.float32))
    assert info["force"] == pytest.approx(4.0)
    assert info["saturation"][0] == pytest.approx(5.0)
    _, _, _, _, info = env.step(np.array([-0.2], dtype=np.float32))
    assert info["force"] == pytest.approx(-2.0) and info["saturation"][0] == 0
    echo = wrap(EchoEnv(1), "saturation", force_limit=3.0)
    echo.reset(seed=0)
    assert echo.step(np.array([5.0], dtype=np.float32))[0][0] == 3.0


@pytest.mark.parametrize(
    "p", [[("action_noise", {"std": 1.5})], [("saturation", {"force_limit": 3.0})]]
)
def test_single_equals_batched(p):
    name = p[0][0]
    assert (
        assert_single_equals_batched(lambda: single(p), lambda n: batched(p, n), info_keys=[name])
        > 6
    )
    args = p[0][1]
    assert_single_equals_batched(
        lambda: wrap(gym.make("Pendulum-v1"), name, **args),
        lambda n: wrap(
            gym.make_vec("Pendulum-v1", num_envs=n, vectorization_mode="sync"), name, **args
        ),
        steps=30,
        info_keys=[name],
    )


@pytest.mark.parametrize("name", ["action_noise", "saturation"])
def test_check_env_passes(name):
    args = {"std": 1.0} if name == "action_noise" else {"force_limit": 5.0}
    check_env(single([(name, args)]), skip_render_check=True)


@pytest.mark.parametrize(
    ("name", "args", "message"),
    [
        ("action_noise", {"std": -1}, "action_noise: std must be >= 0.0, got -1"),
        ("saturation", {"force_limit": 0}, "saturation: force_limit must be > 0.0, got 0"),
        ("saturation", {"limit": 3}, "saturation: unknown key 'limit'; known: force_limit"),
    ],
)
def test_bad_arguments(name, args, message):
    with pytest.raises(PerturbationError) as err:
        single([(name, args)])
    assert str(err.value) == message


def test_discrete_actions_are_refused():
    with pytest.raises(PerturbationError, match="action_noise: needs a 1-D Box action space"):
        single([("action_noise", {"std": 1.0})], env_id="robustlab/CartPole-v1")


def test_action_noise_at_std_zero_is_the_nominal_condition_bit_for_bit():
    # LQR's actions are float64; a neutral slot passes them down untouched (not cast to the
    # space's float32), beside a noisy slot in the same batch.
    from functools import partial

    import pandas as pd

    from robustlab.agents import ALGORITHMS
    from robustlab.study.environments import make_envs
    from robustlab.study.evaluate import evaluate_groups
    from robustlab.study.spec import EnvSpec

    env = EnvSpec(id="robustlab/ContinuousCartPole-v1")
    lqr = ALGORITHMS["lqr"]
    policy = lqr.train(lqr.make_config({}), None, seed=0, env_id=env.id).policy
    make = partial(make_envs, env)
    stacks = [[("action_noise", {"std": 0.0})], [("action_noise", {"std": 3.0})]]
    quiet, noisy = evaluate_groups([(policy, s) for s in stacks], make, 4, 100)
    [nominal] = evaluate_groups([(policy, [])], make, 4, 100)
    pd.testing.assert_frame_equal(quiet, nominal)
    assert not noisy["rms_x"].equals(nominal["rms_x"])


class _Recorder(EchoEnv):
    """An echo env with a 1-D action space of ``dtype`` that keeps the action it received."""

    def __init__(self, dtype):
        super().__init__(1)
        self.action_space = gym.spaces.Box(-100.0, 100.0, (1,), dtype=dtype)
        self.received = None

    def step(self, action):
        self.received = np.asarray(action)
        return super().step(np.asarray(action, dtype=np.float32))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_action_noise_command_is_rounded_to_the_action_space_dtype(dtype):
    """The noisy command is ``action + noise`` in float64, then in the action space's dtype:
    float32 on the cart-poles, left in float64 on a float64 space (not cut to float32)."""
    recorder = _Recorder(dtype)
    env = wrap(recorder, "action_noise", std=0.5)
    env.reset(seed=3)
    for _ in range(5):
        _, _, _, _, info = env.step(np.array([0.3]))
        noise = np.float64(info["action_noise"][0])
        assert recorder.received.dtype == dtype
        assert recorder.received[0] == dtype(0.3 + noise)
