"""Every registry perturbation gives the same numbers on the compiled physics as on the same
source uncompiled: observations, rewards, dones and infos, bit for bit, across autoresets, in
every autoreset mode (sin/cos agree to the last bit here: see ``tests/envs/test_compiled.py``).
"""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from robustlab.envs import compiled
from robustlab.wrappers import PERTURBATIONS
from tests.conformance.cases import CASES, IDS, MODES, actions, applies, make_batched

N, STEPS, SEED = 4, 40, 5

PARAMS = [
    pytest.param(env_id, mode, case, id=f"{env_id.split('/')[1]}-{mode.value}-{case}")
    for env_id in IDS
    for mode in MODES
    for case in CASES
    if applies(env_id, case)
]


def _on(path: bool, call):
    before = compiled.is_compiled()
    compiled.use_compiled(path)
    try:
        return call()
    finally:
        compiled.use_compiled(before)


def _assert_same(mine, theirs, where: str) -> None:
    if isinstance(theirs, dict):
        assert mine.keys() == theirs.keys(), where
        for key in theirs:
            _assert_same(mine[key], theirs[key], f"{where}: {key}")
        return
    if isinstance(theirs, tuple):
        assert isinstance(mine, tuple) and len(mine) == len(theirs), where
        for i, (a, b) in enumerate(zip(mine, theirs, strict=True)):
            _assert_same(a, b, f"{where}[{i}]")
        return
    mine, theirs = np.asarray(mine), np.asarray(theirs)
    assert mine.dtype == theirs.dtype and mine.shape == theirs.shape, where
    if theirs.dtype == object:
        for a, b in zip(mine.tolist(), theirs.tolist(), strict=True):
            assert (a is None) == (b is None), where
            if b is not None:
                _assert_same(a, b, where)
        return
    np.testing.assert_array_equal(mine, theirs, err_msg=where)
    if theirs.dtype.kind == "f":
        assert (np.signbit(mine) == np.signbit(theirs)).all(), f"{where}: sign of zero"


def test_every_registry_perturbation_has_a_case():
    assert set(PERTURBATIONS) <= set(CASES)


@pytest.mark.parametrize(("env_id", "mode", "case"), PARAMS)
def test_compiled_equals_uncompiled(env_id, mode, case):
    fast, slow = make_batched(env_id, case, N, mode), make_batched(env_id, case, N, mode)
    _assert_same(
        _on(True, lambda: fast.reset(seed=SEED)), _on(False, lambda: slow.reset(seed=SEED)), "reset"
    )
    ends = 0
    for t, action in enumerate(actions(env_id, STEPS, N, seed=SEED)):
        mine = _on(True, lambda a=action: fast.step(a))
        theirs = _on(False, lambda a=action: slow.step(a))
        _assert_same(mine, theirs, f"step {t}")
        done = mine[2] | mine[3]
        ends += int(done.sum())
        if mode is AutoresetMode.DISABLED and done.any():
            mask = {"reset_mask": done}
            _assert_same(
                _on(True, lambda o=mask: fast.reset(options=o)),
                _on(False, lambda o=mask: slow.reset(options=o)),
                f"masked reset {t}",
            )
    assert ends > 0, "the rollout should end some episodes"
