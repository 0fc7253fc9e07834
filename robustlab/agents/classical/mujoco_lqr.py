"""LQR on a MuJoCo env: the model linearised by finite differences of ``mj_step``, the gain
designed with python-control's ``dlqr``.

mujoco's own ``mjd_transitionFD`` refuses the RK4 integrator that ``InvertedPendulum-v5``
uses, so the linearisation here differences one whole control step (``frame_skip`` calls of
``mj_step``, what ``env.step`` runs) on a private ``MjData``, with central differences. The
state is ``x = [qpos, qvel]`` (models with ``nq == nv``: no free or ball joints), which is
exactly ``InvertedPendulum-v5``'s observation; the controller acts on observations of that
form. Like the cart-pole's LQR, it is designed on the *nominal* model: plant perturbations
change the env, not the design.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from pydantic import Field

from robustlab.agents.protocol import write_policy_file
from robustlab.config import StrictConfig

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class MujocoLinearModel:
    """``x[k+1] ≈ f0 + A (x[k] − x0) + B (u[k] − u0)`` over one control step of ``dt`` s."""

    A: Array
    """``(n, n)``, n = nq + nv."""
    B: Array
    """``(n, m)``, m = nu (per unit of the env's action)."""
    x0: Array
    """``(n,)`` the operating point's state ``[qpos, qvel]``."""
    u0: Array
    """``(m,)`` the operating point's control."""
    f0: Array
    """``(n,)`` the state one step after the operating point: ``x0`` where it is an equilibrium
    (``InvertedPendulum-v5``'s ``qpos0`` is not quite one: its pole leans 1 mm off the axis)."""
    dt: float
    """One control step, s (``model.opt.timestep · frame_skip``)."""


def _unwrapped(env: Any) -> Any:
    base = env.unwrapped
    if not hasattr(base, "model") or not hasattr(base, "frame_skip"):
        raise TypeError(f"expected a MuJoCo env (with model and frame_skip), got {type(base)}")
    return base


def linearise_mujoco(
    env: Any,
    qpos: npt.ArrayLike | None = None,
    qvel: npt.ArrayLike | None = None,
    ctrl: npt.ArrayLike | None = None,
    eps: float = 1e-6,
) -> MujocoLinearModel:
    """The discrete-time linear model of a MuJoCo env's control step around an operating point.

    Args:
        env: a MuJoCo gymnasium env (wrapped or not); its ``model`` is read, never changed, and
            its own ``data`` is not touched.
        qpos, qvel, ctrl: the operating point (default: the model's ``qpos0``, zero velocity
            and zero control: the upright equilibrium of ``InvertedPendulum-v5``).
        eps: the finite-difference step, in the state's and the control's units.
    """
    import mujoco

    base = _unwrapped(env)
    model = base.model
    if model.nq != model.nv:
        raise ValueError(
            f"linearise_mujoco: needs nq == nv (no free or ball joints), got nq={model.nq}, "
            f"nv={model.nv}"
        )
    nq, nv, nu = model.nq, model.nv, model.nu
    q0 = np.array(model.qpos0 if qpos is None else qpos, dtype=np.float64)
    v0 = np.zeros(nv) if qvel is None else np.asarray(qvel, dtype=np.float64)
    u0 = np.zeros(nu) if ctrl is None else np.asarray(ctrl, dtype=np.float64)
    data = mujoco.MjData(model)
    steps = int(base.frame_skip)

    def step(x: Array, u: Array) -> Array:
        mujoco.mj_resetData(model, data)
        data.qpos[:], data.qvel[:], data.ctrl[:] = x[:nq], x[nq:], u
        for _ in range(steps):
            mujoco.mj_step(model, data)
        return np.concatenate([data.qpos, data.qvel])

    x0 = np.concatenate([q0, v0])
    n = nq + nv
    A, B = np.zeros((n, n)), np.zeros((n, nu))
    for i in range(n):
        dx = np.zeros(n)
        dx[i] = eps
        A[:, i] = (step(x0 + dx, u0) - step(x0 - dx, u0)) / (2 * eps)
    for j in range(nu):
        du = np.zeros(nu)
        du[j] = eps
        B[:, j] = (step(x0, u0 + du) - step(x0, u0 - du)) / (2 * eps)
    return MujocoLinearModel(A, B, x0, u0, step(x0, u0), float(model.opt.timestep) * steps)


def mujoco_lqr_gain(
    linear: MujocoLinearModel, Q: npt.ArrayLike | None = None, R: npt.ArrayLike | None = None
) -> Array:
    """The ``(m, n)`` gain K of ``control.dlqr`` on ``linear`` (``u − u0 = −K (x − x0)``).

    ``Q`` (``(n, n)``, default identity) weighs the state, ``R`` (``(m, m)``, default
    identity) the control, per unit of the env's action.
    """
    import control

    n, m = linear.B.shape
    Q = np.eye(n) if Q is None else np.asarray(Q, dtype=np.float64)
    R = np.eye(m) if R is None else np.atleast_2d(np.asarray(R, dtype=np.float64))
    K, _, _ = control.dlqr(linear.A, linear.B, Q, R)
    return np.asarray(K, dtype=np.float64).reshape(m, n)


class MujocoLqrController:
    """``u = clip(u0 − K (obs − x0), low, high)`` on a batch of ``[qpos, qvel]`` observations.

    Args:
        K: ``(m, n)`` gain per unit of state. x0, u0: the operating point.
        low, high: the env's action bounds (``(m,)``).
        info: JSON-able facts saved with the controller.
    """

    algo = "mujoco_lqr"

    def __init__(
        self,
        K: npt.ArrayLike,
        x0: npt.ArrayLike,
        u0: npt.ArrayLike,
        low: npt.ArrayLike,
        high: npt.ArrayLike,
        info: dict[str, Any] | None = None,
    ):
        self.K = np.atleast_2d(np.asarray(K, dtype=np.float64))
        self.x0 = np.asarray(x0, dtype=np.float64)
        self.u0 = np.asarray(u0, dtype=np.float64)
        self.low, self.high = np.asarray(low, np.float64), np.asarray(high, np.float64)
        self.info = dict(info or {})

    def act(self, obs: npt.NDArray[np.floating], deterministic: bool = True) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float64).reshape(len(obs), -1)
        if x.shape[1] != self.x0.size:
            raise ValueError(
                f"obs: expected {self.x0.size} values ([qpos, qvel]) per row, got {x.shape[1]}"
            )
        u = self.u0 - (x - self.x0) @ self.K.T
        return np.clip(u, self.low, self.high).astype(np.float32)

    def reset(self, mask: npt.NDArray[np.bool_] | None = None) -> None:
        """Stateless: nothing to reset."""

    def seed(self, seed: int) -> None:
        """Deterministic: nothing to seed."""

    def save(self, directory: str | Path) -> None:
        write_policy_file(
            directory,
            self.algo,
            K=self.K.tolist(),
            x0=self.x0.tolist(),
            u0=self.u0.tolist(),
            low=self.low.tolist(),
            high=self.high.tolist(),
            info=self.info,
        )

    @classmethod
    def from_meta(cls, meta: dict[str, Any]) -> MujocoLqrController:
        """The controller a ``policy.json`` written by :meth:`save` describes."""
        return cls(meta["K"], meta["x0"], meta["u0"], meta["low"], meta["high"], meta["info"])


def design_mujoco_lqr(
    env: Any, Q: npt.ArrayLike | None = None, R: npt.ArrayLike | None = None
) -> MujocoLqrController:
    """LQR for a MuJoCo env, designed on its model as it is now (the nominal one, before any
    plant perturbation runs) around its upright equilibrium (``qpos0``, at rest, no control).

    Example (needs ``gymnasium[mujoco]``):
        >>> import gymnasium as gym, numpy as np                      # doctest: +SKIP
        >>> env = gym.make("InvertedPendulum-v5")                     # doctest: +SKIP
        >>> policy = design_mujoco_lqr(env)                           # doctest: +SKIP
        >>> obs, _ = env.reset(seed=0)                                # doctest: +SKIP
        >>> action = policy.act(obs[None])[0]                         # doctest: +SKIP
    """
    linear = linearise_mujoco(env)
    K = mujoco_lqr_gain(linear, Q, R)
    space = env.action_space
    closed = np.abs(np.linalg.eigvals(linear.A - linear.B @ K))
    info = {"dt": linear.dt, "closed_loop_spectral_radius": float(closed.max())}
    return MujocoLqrController(K, linear.x0, linear.u0, space.low, space.high, info)


class MujocoLqrConfig(StrictConfig):
    """LQR on a MuJoCo env's linearised control step (``algo = "mujoco_lqr"``)."""

    Q: tuple[float, ...] | None = None
    """Diagonal state weights, one per entry of ``[qpos, qvel]``; default all 1."""
    R: float = Field(1.0, gt=0.0)
    """Weight on each control squared, per unit of the env's action squared."""

    @staticmethod
    def env_problem(env_id: str) -> str | None:
        """Why this design cannot run on gymnasium id ``env_id`` (it needs a MuJoCo model), or
        None; read from the id's registration, without making the env."""
        import gymnasium as gym

        entry = str(gym.spec(env_id).entry_point)
        if ".mujoco" in entry or entry.startswith("mujoco"):
            return None
        return f"mujoco_lqr needs a MuJoCo env (gymnasium[mujoco]), not {env_id!r}"


def train_mujoco_lqr(
    config: MujocoLqrConfig,
    make_envs: Any = None,
    seed: int = 0,
    *,
    env_id: str | None = None,
    model_params: Any = None,
) -> Any:
    """Design the LQR on one nominal copy of the env (``make_envs(1)``, else ``env_id``);
    ``seed`` and ``model_params`` (a cart-pole's) are unused. The curve is empty."""
    import gymnasium as gym

    from robustlab.agents.registry import TrainResult, empty_curve

    if make_envs is not None:
        envs = make_envs(1)
        env = envs.envs[0] if hasattr(envs, "envs") else envs
    elif env_id is not None:
        envs = env = gym.make(env_id)
    else:
        raise ValueError("train_mujoco_lqr: needs make_envs= or env_id=")
    try:
        Q = None if config.Q is None else np.diag(config.Q)
        n = 2 * _unwrapped(env).model.nq
        if Q is not None and Q.shape != (n, n):
            raise ValueError(f"Q: expected {n} weights ([qpos, qvel]), got {len(config.Q)}")
        nu = _unwrapped(env).model.nu
        policy = design_mujoco_lqr(env, Q, config.R * np.eye(nu))
    finally:
        envs.close()
    return TrainResult(policy, empty_curve())


def load_mujoco_lqr(
    directory: str | Path, meta: dict[str, Any] | None = None
) -> MujocoLqrController:
    """The controller saved in ``directory`` (``meta``: its ``policy.json``, read if None)."""
    from robustlab.agents.protocol import read_policy_file

    return MujocoLqrController.from_meta(meta if meta is not None else read_policy_file(directory))
