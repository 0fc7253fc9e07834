"""Least-squares fit of the sim's parameters to excitation data, by multiple shooting.

Every episode is cut into segments of ``horizon`` observations. Each segment's initial state is
a free parameter beside the physical ones, and the model (robustlab's own Euler step) predicts
the segment's observations from it and the recorded actions. This is the output-error
estimate: measurement noise sits only in the residuals, never in a regressor, so noisy sensors
do not bias it (a one-step fit on noisy states would), and the unstable open loop never runs
longer than one segment. An observation delay of ``delay`` steps is part of the model: the
observation at step ``k`` is the state at ``k - delay``.

Intervals come from the Jacobian at the optimum: the covariance of the physical parameters is
the block of ``s² (JᵀJ)⁻¹`` that belongs to them (solved on the sparse normal matrix, so the
segments' states are profiled out exactly), with residuals weighted by each channel's own
noise level, estimated from a first fit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import sparse
from scipy.optimize import least_squares
from scipy.sparse.linalg import splu

from robustlab.envs.dynamics import euler_step_rows
from robustlab.envs.params import PARAM_NAMES, CartPoleParams, ParamBatch
from robustlab.sysid.excitation import Episode

FloatArray = npt.NDArray[np.float64]
Z95 = 1.959963984540054
"""The standard normal's 97.5% quantile: a 95% two-sided interval is ±this many sd."""
_SCALE = {"cart_friction": 1.0, "pole_friction": 0.01}
"""Typical sizes of fields whose model value may be 0 (the parameter's unit step)."""


@dataclass(frozen=True)
class Segments:
    """The data laid out for the fit: ``S`` segments of at most ``H`` states.

    ``observations`` ``(S, H, 4)``; ``actions`` ``(S, H - 1)``; ``valid`` ``(S, H)`` marks
    the observations that exist (short episodes leave padding).
    """

    observations: FloatArray
    actions: FloatArray
    valid: npt.NDArray[np.bool_]


def segment(episodes: Sequence[Episode], horizon: int, delay: int) -> Segments:
    """Cut ``episodes`` into segments of ``horizon`` states, observations shifted by ``delay``."""
    if horizon < 2:
        raise ValueError(f"horizon: expected >= 2, got {horizon}")
    obs_out, act_out, valid_out = [], [], []
    for ep in episodes:
        # state j is observed at observation j + delay; action j acts on state j
        states_obs = ep.observations[delay:]
        actions = ep.actions[: len(states_obs) - 1]
        for start in range(0, len(states_obs) - 1, horizon):
            o = states_obs[start : start + horizon]
            if len(o) < 2:
                continue
            a = actions[start : start + horizon - 1]
            pad = horizon - len(o)
            obs_out.append(np.concatenate([o, np.zeros((pad, 4))]))
            act_out.append(np.concatenate([a, np.zeros(horizon - 1 - len(a))]))
            valid_out.append(np.arange(horizon) < len(o))
    if not obs_out:
        raise ValueError("the episodes are too short to fit: collect longer ones")
    return Segments(np.array(obs_out), np.array(act_out), np.array(valid_out))


def simulate(
    initial: FloatArray, actions: FloatArray, model: CartPoleParams, values: dict[str, float]
) -> FloatArray:
    """Predicted states ``(S, H, 4)`` of segments from ``initial`` ``(S, 4)`` under ``actions``."""
    s = initial.shape[0]
    batch = ParamBatch(model, s)
    for name, value in values.items():
        getattr(batch, name)[:] = value
    rows = initial.T.copy()
    out = np.empty((s, actions.shape[1] + 1, 4))
    out[:, 0] = initial
    with np.errstate(all="ignore"):
        for k in range(actions.shape[1]):
            force = np.clip(actions[:, k], -1.0, 1.0) * batch.force_max
            rows = euler_step_rows(rows, force, batch)
            out[:, k + 1] = rows.T
    return out


@dataclass(frozen=True)
class Fit:
    """A fit's outcome: the fitted values, their standard deviations and the residuals."""

    values: dict[str, float]
    std: dict[str, float]
    residual_rms: FloatArray
    """RMS of the residuals per observation channel, in its units (m, m/s, rad, rad/s)."""
    cost: float
    """Mean squared weighted residual (about 1 when the model explains all but noise)."""
    count: int
    """Number of residuals."""


def fit(
    segments: Segments,
    model: CartPoleParams,
    fields: Sequence[str],
    weights: FloatArray | None = None,
) -> Fit:
    """Fit ``fields`` of ``model`` (and every segment's initial state) to ``segments``.

    ``weights`` are the per-channel noise levels (4 values, observation units) dividing the
    residuals; None estimates them from a first fit and refits.
    """
    unknown = sorted(set(fields) - set(PARAM_NAMES))
    if unknown:
        raise ValueError(f"fields: unknown parameter(s) {unknown}; known: {', '.join(PARAM_NAMES)}")
    if weights is None:
        first = _fit(segments, model, fields, initial_weights(segments))
        weights = np.maximum(first.residual_rms, 1e-9)
        model = model.replace(**first.values)
    return _fit(segments, model, fields, np.asarray(weights, dtype=np.float64))


def initial_weights(segments: Segments) -> FloatArray:
    """Per channel, the spread of successive observations' differences: a scale, not a noise."""
    d = np.diff(segments.observations, axis=1)[segments.valid[:, 1:] & segments.valid[:, :-1]]
    return np.maximum(d.std(axis=0), 1e-9)


def _fit(
    segments: Segments, model: CartPoleParams, fields: Sequence[str], weights: FloatArray
) -> Fit:
    s, h = segments.valid.shape
    p = len(fields)
    scale = np.array([getattr(model, f) or _SCALE.get(f, 1.0) for f in fields])
    valid = segments.valid[..., None].repeat(4, axis=2)

    def unpack(z: FloatArray) -> tuple[dict[str, float], FloatArray]:
        values = {f: float(z[i] * scale[i]) for i, f in enumerate(fields)}
        return values, z[p:].reshape(s, 4)

    def residuals(z: FloatArray) -> FloatArray:
        values, initial = unpack(z)
        predicted = simulate(initial, segments.actions, model, values)
        r = (predicted - segments.observations) / weights
        r = np.where(valid, r, 0.0)
        return np.nan_to_num(r, nan=1e6, posinf=1e6, neginf=-1e6).ravel()

    z0 = np.concatenate([np.ones(p), segments.observations[:, 0].ravel()])
    lower = np.concatenate([np.full(p, 1e-6), np.full(4 * s, -np.inf)])
    # Every residual of segment i depends on its 4 states and on all physical parameters.
    rows = np.arange(s * h * 4)
    seg_of_row = rows // (h * 4)
    cols_state = p + seg_of_row[:, None] * 4 + np.arange(4)[None, :]
    sparsity = sparse.lil_matrix((s * h * 4, p + 4 * s), dtype=np.int8)
    sparsity[:, :p] = 1
    sparsity[rows[:, None], cols_state] = 1
    result = least_squares(
        residuals,
        z0,
        jac_sparsity=sparsity.tocsr(),
        bounds=(lower, np.inf),
        x_scale="jac",
        method="trf",
        tr_solver="lsmr",
        xtol=1e-10,
        ftol=1e-10,
    )
    values, _ = unpack(result.x)
    n = int(valid.sum())
    dof = max(n - len(result.x), 1)
    sigma2 = float(2 * result.cost / dof)
    std = _parameter_std(result.jac, p, sigma2) * scale
    raw = result.fun.reshape(s, h, 4) * weights
    rms = np.sqrt((raw**2).sum(axis=(0, 1)) / segments.valid.sum())
    return Fit(
        values=values,
        std={f: float(std[i]) for i, f in enumerate(fields)},
        residual_rms=rms,
        cost=float(2 * result.cost / n),
        count=n,
    )


def _parameter_std(jac: sparse.spmatrix, p: int, sigma2: float) -> FloatArray:
    """Standard deviations of the first ``p`` parameters from ``sigma2 (JᵀJ)⁻¹`` (sparse)."""
    j = sparse.csc_matrix(jac)
    normal = (j.T @ j).tocsc()
    # A tiny ridge keeps the states of a segment that saw no excitation invertible.
    normal = (
        normal + sparse.identity(normal.shape[0], format="csc") * 1e-12 * normal.diagonal().max()
    )
    lu = splu(normal)
    rhs = np.zeros((normal.shape[0], p))
    rhs[np.arange(p), np.arange(p)] = 1.0
    block = lu.solve(rhs)[:p]
    return np.sqrt(np.maximum(np.diag(block), 0.0) * sigma2)
