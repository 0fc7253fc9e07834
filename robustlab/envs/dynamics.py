"""The cart-pole equations of motion for N plants at a time, on the compiled path.

The model is gymnasium's (Barto, Sutton & Anderson 1983; Florian 2007) with optional viscous
friction on the cart and at the pivot. The maths is written once, per plant, in
:mod:`robustlab.envs.compiled`; these functions run it over a batch. With both frictions at zero
every operation is the one gymnasium performs, in the same order, so trajectories agree to the
last bit.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from robustlab.envs import compiled
from robustlab.envs.compiled import FLOAT32_MAX
from robustlab.envs.params import ParamBatch

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "FAILURE_NAMES",
    "FLOAT32_MAX",
    "STATE_NAMES",
    "accelerations",
    "euler_step_rows",
    "failure_codes_all",
    "failure_codes_rows",
    "failure_reasons",
    "outside_limits",
    "outside_limits_rows",
    "step_dynamics",
]

STATE_NAMES = ("x", "x_dot", "theta", "theta_dot")
"""The state's components: cart position (m), velocity (m/s), pole angle (rad), rate (rad/s)."""

FAILURE_NAMES = np.array(["", "non_finite", "angle", "position"])
"""What each failure code means (0: none; "non_finite": a component is NaN, infinite or beyond
:data:`FLOAT32_MAX`)."""


def _floats(values: npt.ArrayLike, n: int) -> FloatArray:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(values, dtype=np.float64), (n,)))


def accelerations(
    state: FloatArray, force: FloatArray, params: ParamBatch
) -> tuple[FloatArray, FloatArray]:
    """Cart acceleration (m/s²) and pole angular acceleration (rad/s²) of N plants.

    Args:
        state: ``(N, 4)`` array ``[x, x_dot, theta, theta_dot]`` in m, m/s, rad, rad/s;
            ``theta`` is 0 upright and positive when the pole leans right.
        force: ``(N,)`` horizontal force on the cart, N, positive to the right.
        params: the N plants.
    """
    state = np.ascontiguousarray(state, dtype=np.float64)
    p = params
    return compiled.call(
        compiled.kernels().accelerations_batch,
        state,
        _floats(force, len(state)),
        p.gravity,
        p.cart_mass,
        p.pole_mass,
        p.pole_half_length,
        p.cart_friction,
        p.pole_friction,
    )


def euler_step_rows(rows: FloatArray, force: FloatArray, params: ParamBatch) -> FloatArray:
    """One Euler step on states laid out as rows: ``(4, N)``, one row per state component.

    The batched env keeps its states this way (each component contiguous, as gymnasium's own
    vector env does); :func:`step_dynamics` is the same step on the ``(N, 4)`` layout.
    """
    out = np.empty((4, rows.shape[1]))
    p = params
    compiled.call(
        compiled.kernels().step_rows,
        np.asarray(rows, dtype=np.float64),
        _floats(force, rows.shape[1]),
        p.gravity,
        p.cart_mass,
        p.pole_mass,
        p.pole_half_length,
        p.time_step,
        p.cart_friction,
        p.pole_friction,
        out,
    )
    return out


def step_dynamics(state: FloatArray, force: FloatArray, params: ParamBatch) -> FloatArray:
    """Advance N states by one explicit Euler step of ``params.time_step`` seconds.

    Arguments as :func:`accelerations`; returns the next ``(N, 4)`` states (a new array).
    """
    return np.ascontiguousarray(euler_step_rows(np.asarray(state).T, force, params).T)


def failure_codes_all(rows: FloatArray, params: ParamBatch) -> npt.NDArray[np.int8]:
    """Per env of ``(4, N)`` states its failure code (index into :data:`FAILURE_NAMES`)."""
    codes = np.empty(rows.shape[1], dtype=np.int8)
    compiled.call(
        compiled.kernels().failure_codes,
        np.asarray(rows, dtype=np.float64),
        params.position_limit,
        params.angle_limit,
        codes,
    )
    return codes


def outside_limits(state: FloatArray, params: ParamBatch) -> npt.NDArray[np.bool_]:
    """Per env: the cart or the pole is past its limit, or the state is no longer finite (a
    component is NaN, infinite, or beyond :data:`FLOAT32_MAX`, which the float32 observation
    cannot hold)."""
    return outside_limits_rows(np.asarray(state).T, params)


def outside_limits_rows(rows: FloatArray, params: ParamBatch) -> npt.NDArray[np.bool_]:
    """:func:`outside_limits` for states laid out as ``(4, N)`` rows."""
    return failure_codes_all(rows, params) != 0


def failure_codes_rows(rows: FloatArray, params: ParamBatch, outside: npt.NDArray[np.bool_]):
    """Per env a failure code (index into :data:`FAILURE_NAMES`) for ``(4, N)`` states.

    ``outside`` is :func:`outside_limits_rows` of the same states; the others get 0.
    """
    codes = failure_codes_all(rows, params)
    codes[~np.asarray(outside, dtype=bool)] = 0
    return codes


def failure_reasons(
    state: FloatArray, params: ParamBatch, outside: npt.NDArray[np.bool_] | None = None
) -> npt.NDArray[np.str_]:
    """Per env, why it is outside the limits: "non_finite", "angle", "position" or "".

    ``outside`` (the result of :func:`outside_limits`, if the caller has it) restricts the
    answer to those envs.
    """
    rows = np.asarray(state).T
    codes = failure_codes_all(rows, params)
    if outside is not None:
        codes[~np.asarray(outside, dtype=bool)] = 0
    return FAILURE_NAMES[codes]
