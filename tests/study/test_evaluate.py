"""Batched evaluation: rows per episode, common random numbers, levels side by side."""

from functools import partial

import numpy as np
import pandas as pd
import pytest

from robustlab.agents import ALGORITHMS
from robustlab.study.environments import make_envs
from robustlab.study.evaluate import evaluate, evaluate_levels
from robustlab.study.spec import EnvSpec
from robustlab.wrappers import PerturbationError

ENV = EnvSpec(id="robustlab/ContinuousCartPole-v1")


@pytest.fixture(scope="module")
def lqr():
    entry = ALGORITHMS["lqr"]
    return entry.train(entry.make_config({}), None, seed=0, env_id=ENV.id).policy


class ConstantPolicy:
    """Pushes with a fixed action: a policy that fails in a known way."""

    algo = "constant"

    def __init__(self, action: float):
        self.action = action

    def act(self, obs, deterministic=True):
        return np.full((len(obs), 1), self.action, dtype=np.float32)

    def reset(self, mask=None):
        pass

    def seed(self, seed):
        pass

    def save(self, directory):
        raise NotImplementedError


def test_rows_measure_each_episode(lqr):
    rows = evaluate(lqr, partial(make_envs, ENV), episodes=6, seed=3)
    assert rows["episode"].tolist() == list(range(6))
    assert rows["length"].eq(500).all() and rows["success"].all()
    assert (rows["return"] == rows["length"]).all()
    assert (rows["rms_theta"] < 0.05).all() and (rows["effort"] > 0).all()


def test_a_failing_policy_records_length_and_reason():
    rows = evaluate(ConstantPolicy(1.0), partial(make_envs, ENV), episodes=4, seed=0)
    assert (rows["length"] < 100).all() and not rows["success"].any()
    assert set(rows["failure"]) <= {"angle", "position"}
    assert np.allclose(rows["effort"], 10.0), "RMS of a constant 10 N push"


class RecordingPolicy(ConstantPolicy):
    """Remembers the first observations it was shown."""

    def act(self, obs, deterministic=True):
        if not hasattr(self, "first"):
            self.first = obs.copy()
        return super().act(obs, deterministic)


def test_episode_i_starts_from_seed_plus_i_whatever_the_agent():
    import gymnasium as gym

    left, right = RecordingPolicy(-1.0), RecordingPolicy(1.0)
    evaluate(left, partial(make_envs, ENV), episodes=5, seed=7)
    evaluate(right, partial(make_envs, ENV), episodes=5, seed=7)
    np.testing.assert_array_equal(left.first, right.first)
    for i in range(5):
        single, _ = gym.make(ENV.id).reset(seed=7 + i)
        np.testing.assert_array_equal(left.first[i], single)
    again = evaluate(ConstantPolicy(1.0), partial(make_envs, ENV), episodes=5, seed=7)
    pd.testing.assert_frame_equal(
        again, evaluate(ConstantPolicy(1.0), partial(make_envs, ENV), 5, 7)
    )


@pytest.mark.parametrize(
    "stacks",
    [
        [[("sensor_noise", {"std": s})] for s in (0.0, 0.1, 0.3)],
        [[("obs_delay", {"steps": k})] for k in (0, 2, 5)],
        [
            [
                (
                    "drift",
                    {
                        "parameters": {
                            "pole_half_length": {"schedule": "ramp", "end": e, "duration": 4.0}
                        }
                    },
                )
            ]
            for e in (0.5, 1.0, 2.0)
        ],
        [
            [("push", {"force": f, "rate": 1.0}), ("sensor_noise", {"std": 0.05})]
            for f in (0, 5, 20)
        ],
    ],
    ids=["noise", "delay", "drift", "push+noise"],
)
def test_levels_side_by_side_equal_levels_one_by_one(lqr, stacks):
    together = evaluate_levels(lqr, partial(make_envs, ENV), stacks, episodes=8, seed=11)
    for stack, rows in zip(stacks, together, strict=True):
        alone = evaluate(lqr, partial(make_envs, ENV, perturbations=stack), episodes=8, seed=11)
        pd.testing.assert_frame_equal(rows, alone)


def test_stacks_of_different_structure_are_refused(lqr):
    with pytest.raises(PerturbationError):
        evaluate_levels(
            lqr,
            partial(make_envs, ENV),
            [[("sensor_noise", {"std": 0.1})], [("obs_delay", {"steps": 1})]],
            episodes=4,
            seed=0,
        )


# -- chunked evaluation: bounded memory, the same rows --------------------------------------


def test_batches_cover_every_episode_once():
    from robustlab.study.evaluate import batches

    assert list(batches(10, 4)) == [(0, 4), (4, 4), (8, 2)]
    assert list(batches(3, 10_000)) == [(0, 3)]
    with pytest.raises(ValueError, match="max_batch: expected >= 1, got 0"):
        list(batches(3, 0))


@pytest.mark.parametrize(
    "stack",
    [
        [],
        [("sensor_noise", {"std": 0.1}), ("obs_delay", {"steps": 3, "jitter": 2})],
        [("dropout", {"probability": 0.05, "duration": 4}), ("push", {"force": 20, "rate": 1.0})],
    ],
    ids=["nominal", "noise+delay", "dropout+push"],
)
def test_rows_are_the_same_whatever_the_batch_size(lqr, stack):
    make = partial(make_envs, ENV, perturbations=stack)
    small = evaluate(lqr, make, episodes=30, seed=4, max_batch=7)
    large = evaluate(lqr, make, episodes=30, seed=4, max_batch=10_000)
    pd.testing.assert_frame_equal(small, large)
    assert small["episode"].tolist() == list(range(30))


def test_a_learned_policy_gives_the_same_rows_in_batches():
    entry = ALGORITHMS["reinforce"]
    policy = entry.train(entry.make_config({"episodes": 3}), None, seed=0, env_id=ENV.id).policy
    make = partial(make_envs, ENV, perturbations=[("sensor_noise", {"std": 0.05})])
    pd.testing.assert_frame_equal(
        evaluate(policy, make, 40, 9, max_batch=7), evaluate(policy, make, 40, 9, max_batch=40)
    )


def test_iter_evaluate_yields_batches_numbered_by_episode(lqr):
    from robustlab.study.evaluate import iter_evaluate

    sizes = []
    for rows in iter_evaluate(lqr, partial(make_envs, ENV), 10, 0, max_batch=4):
        sizes.append(len(rows))
        assert rows["episode"].is_monotonic_increasing
    assert sizes == [4, 4, 2]


def test_plant_timing_counts_only_the_slots_that_report_while_they_run():
    from robustlab.study.evaluate import _PlantTiming

    timing = _PlantTiming(3)
    active = np.array([True, True, False])  # slot 2 has ended: its autoreset info is ignored
    timing.add(
        {
            "latency_s": np.array([0.01, 0.0, 0.5]),
            "_latency_s": np.array([True, False, True]),
            "missed_deadline": np.array([True, False, True]),
            "_missed_deadline": np.array([True, False, True]),
        },
        active,
    )
    timing.add({"latency_s": np.array([0.03, 0.02, 0.0])}, np.array([True, True, True]))
    columns = timing.columns()
    np.testing.assert_array_equal(columns["deadline_misses"], [1, 0, 0])
    np.testing.assert_allclose(columns["latency_mean_s"], [0.02, 0.02, 0.0])
    np.testing.assert_allclose(columns["latency_max_s"], [0.03, 0.02, 0.0])
    empty = _PlantTiming(2).columns()
    assert np.isnan(empty["latency_mean_s"]).all() and (empty["deadline_misses"] == 0).all()
