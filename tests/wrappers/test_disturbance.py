"""Pushes: the plant receives actuator + push exactly (not clipped), at random or fixed times."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from robustlab.envs.dynamics import step_dynamics
from robustlab.envs.params import ParamBatch
from robustlab.wrappers import PerturbationError

from .helpers import assert_identity, assert_single_equals_batched, batched, single

pytestmark = pytest.mark.filterwarnings("ignore:.*WARN.*:UserWarning")


def test_identity_at_zero_level():
    assert_identity([("push", {"force": 0.0, "rate": 1.0})])
    assert_identity([("push", {"force": 5.0})])


def test_fixed_time_push_reaches_the_plant_beyond_saturation():
    env = single([("push", {"force": 30.0, "times": [0.1], "duration": 0.04, "direction": "left"})])
    env.reset(seed=0)
    plant = env.unwrapped
    for step in range(1, 10):
        before = plant.state.copy()
        _, _, terminated, _, info = env.step(np.array([1.0], dtype=np.float32))
        push = -30.0 if step in (6, 7) else 0.0  # t = 0.10 s is step 6, 0.04 s is two steps
        assert info["push"] == push
        assert info["force"] == pytest.approx(10.0)  # the actuator's force, saturated at 10 N
        expected = step_dynamics(before[None], np.array([10.0 + push]), ParamBatch(plant.params, 1))
        np.testing.assert_allclose(plant.state, expected[0], rtol=1e-12)
        assert plant.params.force_max == 10.0  # restored after each push
        if terminated:
            break


def test_push_rate():
    envs = batched([("push", {"force": 5.0, "rate": 2.0, "duration": 0.02})], 500)
    envs.reset(seed=0)
    pushes = 0
    steps = 100
    for _ in range(steps):
        *_, info = envs.step(np.zeros((500, 1), dtype=np.float32))
        pushes += np.count_nonzero(info["push"])
    # p = 1 - exp(-rate dt) per step; autoreset steps (a few %) have no push
    assert (
        0.9 * 500 * steps * (1 - np.exp(-0.04)) < pushes < 1.02 * 500 * steps * (1 - np.exp(-0.04))
    )


@pytest.mark.parametrize("env_id", ["robustlab/ContinuousCartPole-v1", "robustlab/CartPole-v1"])
def test_single_equals_batched(env_id):
    p = [("push", {"force": 8.0, "rate": 3.0, "duration": 0.06})]
    actions = None
    if env_id.endswith("CartPole-v1") and "Continuous" not in env_id:
        actions = np.random.default_rng(0).integers(0, 2, (120, 3))
    assert_single_equals_batched(
        lambda: single(p, env_id=env_id),
        lambda n: batched(p, n, env_id=env_id),
        info_keys=["push", "force"],
        actions=actions,
    )


def test_push_composes_with_action_wrappers_through_the_external_force():
    # push outside action_delay: the delayed action and the push both reach the plant
    env = single(
        [
            ("action_delay", {"steps": 1}),
            ("push", {"force": 30.0, "times": [0.0], "duration": 0.02}),
        ]
    )
    env.reset(seed=0)
    plant = env.unwrapped
    before = plant.state.copy()
    _, _, _, _, info = env.step(np.array([1.0], dtype=np.float32))
    assert info["push"] != 0.0 and info["force"] == 0.0  # the delayed (initial) action is 0
    expected = step_dynamics(before[None], np.array([info["push"]]), ParamBatch(plant.params, 1))
    np.testing.assert_allclose(plant.state, expected[0], rtol=1e-12)
    assert plant.external_force == 0.0  # cleared after the step


def test_push_needs_an_external_force_input():
    import gymnasium as gym

    from robustlab.wrappers import wrap

    with pytest.raises(PerturbationError, match="push: needs an env with an external force"):
        wrap(gym.make("Acrobot-v1"), "push", force=5.0, rate=1.0)


def test_check_env_passes():
    check_env(single([("push", {"force": 5.0, "rate": 5.0})]), skip_render_check=True)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ({"force": -1}, "push: force must be >= 0.0, got -1"),
        ({"force": 1, "times": [-1.0]}, "push: times[0] must be >= 0, got -1"),
        (
            {"force": 1, "direction": "up"},
            "push: direction must be one of 'random', 'right' or 'left', got 'up'",
        ),
    ],
)
def test_bad_arguments(args, message):
    with pytest.raises(PerturbationError) as err:
        single([("push", args)])
    assert str(err.value) == message
