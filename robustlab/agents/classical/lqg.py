"""LQG: the LQR gain applied to a Kalman filter's estimate, for thousands of envs at once.

The covariance and gain recursion of a Kalman filter does not depend on the measurements, so
every env with the same time since reset uses the same gain. One filterpy ``KalmanFilter``
computes that gain sequence (until it reaches its steady state) and numpy applies the update to
the whole batch of estimates; a test proves this equals one filterpy filter per env.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from filterpy.kalman import KalmanFilter

from robustlab.agents.classical.config import ActionMode, LqgConfig
from robustlab.agents.classical.linear_model import LinearModel, discretise, linearise
from robustlab.agents.classical.lqr import LqrController, design_on_model, make_lqr
from robustlab.agents.classical.margins import lqg_margins, policy_margins
from robustlab.agents.protocol import write_policy_file
from robustlab.agents.registry import MakeEnvs, TrainResult
from robustlab.envs.dynamics import STATE_NAMES
from robustlab.envs.params import CartPoleParams

FloatArray = npt.NDArray[np.float64]


def kalman_gains(
    F: FloatArray,
    H: FloatArray,
    Q: FloatArray,
    R: FloatArray,
    P0: FloatArray,
    initial_estimate: str = "zero",
    rtol: float = 1e-12,
    max_steps: int = 5000,
) -> FloatArray:
    """The Kalman gains of steps 0, 1, 2, ... after a reset, until they stop changing.

    Returns ``(T, 4, m)``: row ``t`` is filterpy's ``K`` at step ``t`` (row 0 is zero when the
    first measurement is taken as the estimate); steps past ``T − 1`` use the last row, the
    steady state (reached when a step changes no entry by more than ``rtol`` of the largest).
    """
    dim_x, dim_z = H.shape[1], H.shape[0]
    kf = KalmanFilter(dim_x=dim_x, dim_z=dim_z)
    kf.F, kf.H, kf.Q, kf.R, kf.P = F, H, Q, R, P0.copy()
    zero = np.zeros((dim_z, 1))
    if initial_estimate == "zero":
        kf.update(zero)
        gains = [kf.K.copy()]
    else:
        gains = [np.zeros((dim_x, dim_z))]
    for _ in range(max_steps):
        kf.predict()
        kf.update(zero)
        gains.append(kf.K.copy())
        change = np.abs(gains[-1] - gains[-2]).max()
        if len(gains) > 2 and change <= rtol * np.abs(gains[-1]).max():
            break
    return np.asarray(gains)


class LqgController:
    """LQR on Kalman-filtered estimates, batched: one estimate per env.

    Args:
        lqr: the state-feedback controller (gain, actuator scaling, action mode).
        F, G: the discrete model ``x[k+1] = F x[k] + G u[k]`` (``(4, 4)``, ``(4, 1)``), u in N.
        measured: indices of the measured state components (C selects them).
        Q, R, P0: process, measurement and initial covariances.
        initial_estimate: ``"zero"`` or ``"measurement"`` (see :class:`LqgConfig`).
        compensate_delay: known observation delay, steps.
        info: JSON-able facts saved with the controller, taken as given; by default the
            LQR's (config, model, ``A``, ``B``) with ``margins`` this loop's own
            (:meth:`loop_margins`, where ``A``, ``B`` and ``model_params`` are known) and the
            LQR's alone as ``state_feedback_margins``.

    The batch size is fixed by the first ``act`` (a different size starts every env afresh).
    ``reset(mask)`` starts new episodes for the masked envs: their estimates restart from the
    next observation and their remembered forces are cleared. The forces the controller applied
    are its own outputs (converted as the model's actuator would), kept internally.
    :attr:`filtered` is the filter's estimate (of the state ``compensate_delay`` steps ago),
    :attr:`estimate` the state estimate the LQR acts on.
    """

    algo = "lqg"

    def __init__(
        self,
        lqr: LqrController,
        F: npt.ArrayLike,
        G: npt.ArrayLike,
        measured: list[int],
        Q: npt.ArrayLike,
        R: npt.ArrayLike,
        P0: npt.ArrayLike,
        initial_estimate: str = "zero",
        compensate_delay: int = 0,
        info: dict[str, Any] | None = None,
    ):
        self.lqr = lqr
        self.F = np.asarray(F, dtype=np.float64)
        self.G = np.asarray(G, dtype=np.float64).reshape(4)
        self.measured = [int(i) for i in measured]
        self.C = np.eye(4)[self.measured]
        self.Q, self.R, self.P0 = (np.asarray(a, dtype=np.float64) for a in (Q, R, P0))
        self.initial_estimate = initial_estimate
        self.compensate_delay = int(compensate_delay)
        self.gains = kalman_gains(self.F, self.C, self.Q, self.R, self.P0, initial_estimate)
        self._pinv_c = np.linalg.pinv(self.C)
        self._allocate(0)
        if info is None:  # a new design: this loop's margins, the LQR's kept beside them
            self.info = {**lqr.info, "state_feedback_margins": lqr.margins, "margins": None}
            if all(key in self.info for key in ("A", "B", "model_params")):
                self.info["margins"] = self.loop_margins()
        else:
            self.info = dict(info)

    @property
    def margins(self) -> dict[str, Any] | None:
        """This loop's margins, with the estimator (not the LQR's alone: ``lqr.margins``)."""
        return self.info.get("margins")

    def loop_margins(self) -> dict[str, Any]:
        """Margins of this controller in steady state on the model ``info["A"], info["B"]``
        sampled every ``model_params.time_step`` s, as the env steps."""
        model = LinearModel(np.asarray(self.info["A"]), np.asarray(self.info["B"]))
        dt = float(self.info["model_params"]["time_step"])
        K, gain, delay = self.lqr.K, self.gains[-1], self.compensate_delay
        return lqg_margins(K, self.F, self.G, self.C, gain, model, dt, delay)

    def _allocate(self, n: int) -> None:
        self.filtered = np.zeros((n, 4))
        self.estimate = np.zeros((n, 4))
        self.steps = np.zeros(n, dtype=np.int64)
        """Steps since each env's reset."""
        self.forces = np.zeros((n, self.compensate_delay + 1))
        """Applied forces, N: column j is the force of j + 1 steps ago."""

    def act(self, obs: npt.NDArray[np.floating], deterministic: bool = True) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != 4:
            raise ValueError(f"obs: expected shape (N, 4), got {obs.shape}")
        if obs.shape[0] != len(self.steps):
            self._allocate(obs.shape[0])
        z = obs[:, self.measured]
        k = self.compensate_delay
        new = self.steps == 0
        any_new = bool(new.any())
        if any_new:
            start = (
                np.zeros((new.sum(), 4))
                if self.initial_estimate == "zero"
                else z[new] @ self._pinv_c.T
            )
            innovation = z[new] - start @ self.C.T
            self.filtered[new] = start + innovation @ self.gains[0].T
        # with every slot past its first step, a slice: the same sums without a masked gather
        old = ~new if any_new else slice(None)
        if not any_new or old.any():
            prior = self.filtered[old] @ self.F.T + self.forces[old, k][:, None] * self.G
            gain = self.gains[np.minimum(self.steps[old], len(self.gains) - 1)]
            innovation = z[old] - prior @ self.C.T
            self.filtered[old] = prior + np.einsum("nij,nj->ni", gain, innovation)
        x = self.filtered
        for j in range(k):  # forward through the forces of k, k-1, ..., 1 steps ago
            x = x @ self.F.T + self.forces[:, k - 1 - j][:, None] * self.G
        self.estimate = x.copy()
        u = self.lqr.force(x)
        self.forces[:, 1:] = self.forces[:, :-1]
        self.forces[:, 0] = self.lqr.applied_force(u)
        self.steps += 1
        return self.lqr.to_action(u)

    def reset(self, mask: npt.NDArray[np.bool_] | None = None) -> None:
        if mask is None:
            self._allocate(0)
            return
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != self.steps.shape:
            self._allocate(len(mask))
            return
        self.steps[mask] = 0
        self.forces[mask] = 0.0
        self.filtered[mask] = 0.0
        self.estimate[mask] = 0.0

    def seed(self, seed: int) -> None:
        """Deterministic: nothing to seed."""

    def save(self, directory: str | Path) -> None:
        write_policy_file(
            directory,
            self.algo,
            K=self.lqr.K.tolist(),
            force_max=self.lqr.force_max,
            action_mode=self.lqr.action_mode,
            F=self.F.tolist(),
            G=self.G.tolist(),
            measured=self.measured,
            Q_noise=self.Q.tolist(),
            R_noise=self.R.tolist(),
            P0=self.P0.tolist(),
            initial_estimate=self.initial_estimate,
            compensate_delay=self.compensate_delay,
            **self.info,
        )


_SAVED = ("algo", "K", "force_max", "action_mode", "F", "G", "measured", "Q_noise", "R_noise")
_SAVED += ("P0", "initial_estimate", "compensate_delay")


def load_lqg(directory: Path, meta: dict[str, Any]) -> LqgController:
    """Loader for :func:`~robustlab.agents.load_policy` (gains and margins recomputed, same
    maths: a file saved with LQR's margins loads with this loop's own)."""
    info = {k: v for k, v in meta.items() if k not in _SAVED}
    info["margins"] = policy_margins(meta)
    state_feedback = {**meta, "algo": "lqr", "margins": meta.get("state_feedback_margins")}
    info["state_feedback_margins"] = policy_margins(state_feedback)
    lqr_info = {k: v for k, v in info.items() if k != "state_feedback_margins"}
    lqr_info["margins"] = info["state_feedback_margins"]
    lqr = LqrController(meta["K"], meta["force_max"], meta["action_mode"], lqr_info)
    return LqgController(
        lqr,
        meta["F"],
        meta["G"],
        meta["measured"],
        meta["Q_noise"],
        meta["R_noise"],
        meta["P0"],
        meta["initial_estimate"],
        meta["compensate_delay"],
        info,
    )


def make_lqg(
    config: LqgConfig, params: CartPoleParams, action_mode: ActionMode = "continuous"
) -> LqgController:
    """The LQG of ``config`` designed on the model ``params``."""
    lqr = make_lqr(config, params, action_mode)
    disc = discretise(linearise(params), params.time_step, config.discretisation)
    Q, R, P0 = config.covariances()
    measured = [STATE_NAMES.index(name) for name in config.measured]
    return LqgController(
        lqr, disc.A, disc.B, measured, Q, R, P0, config.initial_estimate, config.compensate_delay
    )


def train_lqg(
    config: LqgConfig,
    make_envs: MakeEnvs | None = None,
    seed: int = 0,
    *,
    env_id: str | None = None,
    model_params: CartPoleParams | None = None,
) -> TrainResult:
    """Design the LQG on the model
    (:func:`~robustlab.agents.classical.lqr.design_on_model`); ``seed`` is unused."""
    return design_on_model(make_lqg, config, make_envs, env_id, model_params)
