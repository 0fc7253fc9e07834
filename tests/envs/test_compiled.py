"""The compiled path is the uncompiled source, compiled: the same numbers, bit for bit.

``sin``/``cos`` are the one place where a compiled build may call another implementation (numba
uses Intel's SVML where it is installed); they are held to :data:`SIN_COS_ULPS`, everything
else, given the same sines and cosines, to the last bit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from robustlab.envs import CartPoleParams, CartPoleVectorEnv, compiled
from robustlab.envs.params import ParamBatch

SIN_COS_ULPS = 1
"""How far (units in the last place) compiled sin/cos may be from the C library's."""

C, P = compiled.COMPILED, compiled.PLAIN
RNG = np.random.default_rng(18)
SPECIAL = [0.0, -0.0, 1e-300, -1e-300, 1e300, -1e300, math.inf, -math.inf, math.nan, 3.4e38, 3.5e38]


def _values(n: int, scale: float) -> np.ndarray:
    return np.concatenate([RNG.normal(0.0, scale, n), SPECIAL])


def _same_bits(a, b) -> bool:
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    both_nan = np.isnan(a) & np.isnan(b)
    return bool(np.all(both_nan | ((a == b) & (np.signbit(a) == np.signbit(b)))))


def _ulps(a: float, b: float) -> float:
    if (math.isnan(a) and math.isnan(b)) or a == b:
        return 0.0
    return abs(a - b) / np.spacing(max(abs(a), abs(b)))


def test_the_plain_twins_are_the_compiled_functions_source():
    assert set(vars(P)) == set(vars(C))
    for name, twin in vars(P).items():
        assert twin.__code__ is getattr(C, name).py_func.__code__, name
        assert not hasattr(twin, "py_func"), f"{name}'s twin is itself compiled"
    # calls between the functions stay uncompiled: the twin's namespace holds twins
    assert P.euler_step.__globals__["accelerations"] is P.accelerations


def test_sin_cos_within_the_stated_ulps_and_nan_for_non_finite_angles():
    for theta in _values(2000, 1.0):
        (s, c), (ps, pc) = C.sin_cos(theta), P.sin_cos(theta)
        assert _ulps(s, ps) <= SIN_COS_ULPS and _ulps(c, pc) <= SIN_COS_ULPS, theta
    assert all(math.isnan(v) for v in P.sin_cos(math.inf) + C.sin_cos(-math.inf))


@pytest.mark.parametrize("friction", [0.0, 0.3])
def test_scalar_step_is_bit_for_bit_the_source(friction):
    n = 300
    states = [_values(n, s) for s in (1.0, 2.0, 0.2, 3.0)]
    force = _values(n, 10.0)
    for i in range(len(force)):
        x, x_dot, theta, theta_dot = (s[i] for s in states)
        sin_cos = P.sin_cos(theta)  # the same sines for both: the rest must match exactly
        args = (x, x_dot, theta, *sin_cos, theta_dot, force[i], 9.8, 1.0, 0.1, 0.5, 0.02)
        fr = (friction, friction / 10)
        with np.errstate(all="ignore"):
            assert _same_bits(C.euler_step(*args, *fr), P.euler_step(*args, *fr)), i
            assert C.failure_code(x, x_dot, theta, theta_dot, 2.4, 0.21) == P.failure_code(
                x, x_dot, theta, theta_dot, 2.4, 0.21
            )
            assert _same_bits(C.observed(x), P.observed(x))
        for action in (force[i], 0, 1, True):
            for discrete in (False, True):
                assert _same_bits(
                    C.action_force(action, discrete, 10.0), P.action_force(action, discrete, 10.0)
                )


def test_observed_reads_zero_where_float32_cannot_hold_the_state():
    with np.errstate(over="ignore"):
        assert P.observed(1e39) == 0.0
    assert C.observed(1e39) == 0.0
    assert C.observed(math.nan) == 0.0
    assert C.observed(3.4028235e38) == np.float32(3.4028235e38)  # rounds to float32's max


def _run(envs: CartPoleVectorEnv, on: bool, actions) -> list:
    before = compiled.is_compiled()
    compiled.use_compiled(on)
    try:
        return [envs.step(a) for a in actions]
    finally:
        compiled.use_compiled(before)


@pytest.mark.parametrize("action_mode", ["continuous", "discrete"])
def test_batched_trajectories_with_autoresets_are_bit_for_bit_the_source(action_mode):
    probe = RNG.uniform(-0.5, 0.5, 1000)
    if any(C.sin_cos(t) != P.sin_cos(t) for t in probe):
        pytest.skip("this build's sin/cos differ from the C library's (see SIN_COS_ULPS)")
    n = 16
    plants = [
        CartPoleParams(cart_friction=0.1 * (i % 3), pole_mass=0.1 + 0.05 * i) for i in range(n)
    ]
    both = [CartPoleVectorEnv(n, plants, action_mode, max_episode_steps=40) for _ in range(2)]
    for envs in both:
        envs.reset(seed=3)
        envs.external_force[::4] = 2.5
    if action_mode == "discrete":
        actions = [RNG.integers(2, size=n) for _ in range(120)]
    else:
        actions = [RNG.uniform(-1.5, 1.5, (n, 1)).astype(np.float32) for _ in range(120)]
    fast, slow = _run(both[0], True, actions), _run(both[1], False, actions)
    ends = 0
    for t, (mine, ref) in enumerate(zip(fast, slow, strict=True)):
        for a, b in zip(mine[:4], ref[:4], strict=True):
            np.testing.assert_array_equal(a, b, err_msg=f"step {t}")
            assert a.dtype == b.dtype
        assert mine[4].keys() == ref[4].keys()
        for key in mine[4]:
            np.testing.assert_array_equal(mine[4][key], ref[4][key], err_msg=f"{t}: {key}")
        ends += int(mine[2].sum() + mine[3].sum())
    assert _same_bits(both[0].state, both[1].state)
    assert ends > 10, "the rollout should cross several autoresets"


def test_batch_functions_equal_their_source_on_non_finite_states():
    rows = np.stack([_values(50, s) for s in (1.0, 2.0, 0.2, 3.0)])
    rows[:, :3] = [[0.0, 0.0, 3.0], [0.0, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 0.0]]
    n = rows.shape[1]
    params = ParamBatch(CartPoleParams(), n)
    p = params
    out_c, out_p = np.empty_like(rows), np.empty_like(rows)
    force = _values(n - len(SPECIAL), 5.0)
    args = (p.gravity, p.cart_mass, p.pole_mass, p.pole_half_length, p.time_step)
    fr = (p.cart_friction, p.pole_friction)
    with np.errstate(all="ignore"):
        C.step_rows(rows, force, *args, *fr, out_c)
        P.step_rows(rows, force, *args, *fr, out_p)
        codes_c, codes_p = np.empty(n, np.int8), np.empty(n, np.int8)
        assert C.failure_codes(rows, p.position_limit, p.angle_limit, codes_c) == P.failure_codes(
            rows, p.position_limit, p.angle_limit, codes_p
        )
    assert _same_bits(out_c, out_p)
    np.testing.assert_array_equal(codes_c, codes_p)
    assert set(codes_c.tolist()) == {0, 1, 2, 3}


def test_the_environment_variable_switches_the_compiled_path_off(monkeypatch):
    for value, on in (("0", False), ("off", False), ("false", False), ("1", True), ("", True)):
        monkeypatch.setenv(compiled.ENV_VARIABLE, value)
        assert compiled.enabled_by_environment() is on, value
    monkeypatch.delenv(compiled.ENV_VARIABLE)
    assert compiled.enabled_by_environment()
    before = compiled.is_compiled()
    try:
        compiled.use_compiled(False)
        assert compiled.kernels() is compiled.PLAIN
        compiled.use_compiled(True)
        assert compiled.kernels() is compiled.COMPILED
    finally:
        compiled.use_compiled(before)
