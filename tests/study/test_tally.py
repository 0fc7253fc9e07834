"""The rollout's compiled sums equal numpy's masked sums bit for bit, on both paths."""

from __future__ import annotations

import numpy as np
import pytest

from robustlab.study import tally


def numpy_sums(active, rewards, force, state, returns, lengths, effort_sq, state_sq):
    """The sums as the rollout computed them with numpy before the compiled pass."""
    returns += np.where(active, rewards, 0.0)
    lengths += active
    effort_sq += np.where(active, np.square(force), 0.0)
    if state.shape[0] == len(active):
        state_sq += np.where(active[:, None], np.square(state), 0.0)


def inputs(rng, n, reward_dtype, state_dtype, state_rows_first):
    active = rng.random(n) < 0.7
    rewards = rng.normal(size=n).astype(reward_dtype)
    force = rng.normal(scale=10.0, size=n)
    force[::3] = np.nan  # a NaN force makes a live slot's sum NaN and leaves a finished one's
    state = rng.normal(size=(4, n)).astype(state_dtype)
    state = state.T if state_rows_first else np.ascontiguousarray(state.T)
    sums = (rng.random(n), rng.integers(0, 9, n), rng.random(n), rng.random((n, 4)))
    return active, rewards, force, state, sums


@pytest.mark.parametrize("path", ["COMPILED", "PLAIN"])
@pytest.mark.parametrize("reward_dtype", [np.float64, np.float32, np.int64])
@pytest.mark.parametrize("state_dtype", [np.float64, np.float32])
@pytest.mark.parametrize("state_rows_first", [True, False])
def test_add_step_equals_numpy_masked_sums(path, reward_dtype, state_dtype, state_rows_first):
    rng = np.random.default_rng(7)
    add_step = getattr(tally, path).add_step
    for n in (1, 5, 257):
        active, rewards, force, state, sums = inputs(
            rng, n, reward_dtype, state_dtype, state_rows_first
        )
        ours = [s.copy() for s in sums]
        theirs = [s.copy() for s in sums]
        for _ in range(3):
            with np.errstate(all="ignore"):
                add_step(active, rewards, force, state, *ours)
            numpy_sums(active, rewards, force, state, *theirs)
        for mine, expected in zip(ours, theirs, strict=True):
            assert mine.dtype == expected.dtype
            np.testing.assert_array_equal(mine, expected, strict=True)


def test_add_step_without_a_state_leaves_the_state_sums_alone():
    rng = np.random.default_rng(1)
    active, rewards, force, _, sums = inputs(rng, 9, np.float64, np.float64, True)
    lengths, state_sq = sums[1].copy(), sums[3].copy()
    tally.COMPILED.add_step(active, rewards, force, np.zeros((0, 4)), *sums)
    np.testing.assert_array_equal(sums[3], state_sq)
    np.testing.assert_array_equal(sums[1], lengths + active)  # the other sums gained the step
