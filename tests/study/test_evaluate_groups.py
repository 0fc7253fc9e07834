"""Several policies side by side in one batched env (a search round's probes of every agent and
seed): each group's rows equal that policy's evaluation alone."""

from functools import partial

import numpy as np
import pandas as pd
import pytest

from robustlab.agents import ALGORITHMS
from robustlab.study.environments import make_envs
from robustlab.study.evaluate import PolicyGroups, evaluate_groups, evaluate_levels
from robustlab.study.spec import EnvSpec

ENV = EnvSpec(id="robustlab/ContinuousCartPole-v1")


def _design(algo: str):
    entry = ALGORITHMS[algo]
    return entry.train(entry.make_config({}), None, seed=0, env_id=ENV.id).policy


@pytest.fixture(scope="module")
def policies():
    return {"lqr": _design("lqr"), "lqg": _design("lqg")}  # LQG is stateful (its filter)


def _noise(std: float):
    return [("sensor_noise", {"std": std})]


def test_grouped_policies_give_each_policys_rows_alone(policies):
    lqr, lqg = policies["lqr"], policies["lqg"]
    groups = [(lqr, _noise(0.05)), (lqg, _noise(0.15)), (lqr, _noise(0.15)), (lqg, _noise(0.3))]
    together = evaluate_groups(groups, partial(make_envs, ENV), episodes=6, seed=11)
    make = partial(make_envs, ENV)
    alone_lqr = evaluate_levels(lqr, make, [_noise(0.05), _noise(0.15)], episodes=6, seed=11)
    alone_lqg = evaluate_levels(lqg, make, [_noise(0.15), _noise(0.3)], episodes=6, seed=11)
    for got, expected in zip(
        together, [alone_lqr[0], alone_lqg[0], alone_lqr[1], alone_lqg[1]], strict=True
    ):
        pd.testing.assert_frame_equal(got, expected)
    assert together[0]["success"].mean() > together[3]["success"].mean()  # not all the same


def test_one_policy_in_groups_equals_evaluate_levels(policies):
    stacks = [_noise(0.0), _noise(0.2)]
    make = partial(make_envs, ENV)
    grouped = evaluate_groups([(policies["lqr"], s) for s in stacks], make, episodes=5, seed=3)
    levels = evaluate_levels(policies["lqr"], make, stacks, episodes=5, seed=3)
    for a, b in zip(grouped, levels, strict=True):
        pd.testing.assert_frame_equal(a, b)


class _Echo:
    """A policy that returns its observation's first column and records its calls."""

    algo = "echo"

    def __init__(self, scale: float):
        self.scale, self.resets, self.seen = scale, [], []

    def act(self, obs, deterministic=True):
        self.seen.append(obs.shape[0])
        return self.scale * obs[:, :1]

    def reset(self, mask=None):
        self.resets.append(None if mask is None else mask.copy())

    def seed(self, seed):
        pass


def test_policy_groups_route_each_policy_its_slots():
    a, b = _Echo(1.0), _Echo(-1.0)
    acting = PolicyGroups([a, b], [np.array([0, 1, 4]), np.array([2, 3])])
    obs = np.arange(10, dtype=float).reshape(5, 2)
    actions = acting.act(obs)
    np.testing.assert_array_equal(actions[:, 0], [0.0, 2.0, -4.0, -6.0, 8.0])
    acting.reset(np.array([True, False, True, False, True]))
    np.testing.assert_array_equal(a.resets[-1], [True, False, True])
    np.testing.assert_array_equal(b.resets[-1], [True, False])
    assert (a.seen, b.seen) == ([3], [2])
    with pytest.raises(TypeError, match="save each"):
        acting.save("/nowhere")


class _Keep(_Echo):
    """An echo policy that keeps the observations it was given."""

    def act(self, obs, deterministic=True):
        self.given = obs
        return super().act(obs, deterministic)


def test_policy_groups_pass_a_run_of_slots_as_a_view_and_others_as_a_copy():
    run, scattered = _Keep(1.0), _Keep(-1.0)
    acting = PolicyGroups([run, scattered], [np.array([1, 2, 3]), np.array([0, 4])])
    obs = np.arange(10, dtype=float).reshape(5, 2)
    actions = acting.act(obs)
    np.testing.assert_array_equal(actions[:, 0], [-0.0, 2.0, 4.0, 6.0, -8.0])
    assert np.shares_memory(run.given, obs) and not np.shares_memory(scattered.given, obs)


def test_interleaved_groups_run_each_policys_groups_side_by_side(policies, monkeypatch):
    from robustlab.study import evaluate

    seen = []
    monkeypatch.setattr(evaluate, "PolicyGroups", lambda p, s: seen.append(s) or PolicyGroups(p, s))
    lqr, lqg = policies["lqr"], policies["lqg"]
    groups = [(lqr, _noise(0.05)), (lqg, _noise(0.15)), (lqr, _noise(0.15))]
    evaluate.evaluate_groups(groups, partial(make_envs, ENV), episodes=3, seed=11)
    [slots] = seen
    np.testing.assert_array_equal(slots[0], np.arange(6))  # lqr's two groups, one run
    np.testing.assert_array_equal(slots[1], np.arange(6, 9))
