"""Plant parameters of gymnasium envs that are not robustlab's, read and written per env, so
that the ``drift`` and ``randomize`` perturbations can change them.

- gymnasium's ``Pendulum-v1``: ``g`` (gravity, m/s²), ``m`` (mass, kg), ``l`` (length, m),
  the attributes its dynamics read at every step.
- any MuJoCo env (``InvertedPendulum-v5`` and the others of ``gymnasium[mujoco]``): entries of
  mujoco's model arrays, named after the model's own objects: ``<body>_mass`` (``body_mass``,
  kg; the body's inertia is scaled with it, as for the same shape with its density changed),
  ``<joint>_damping`` (``dof_damping`` of a hinge or slide joint, N·m·s/rad or N·s/m) and
  ``<actuator>_gear`` (``actuator_gear[:, 0]``, the actuator's force per unit of control).
  ``InvertedPendulum-v5`` has ``cart_mass``, ``pole_mass``, ``slider_damping``,
  ``hinge_damping`` and ``slide_gear``.

mujoco is imported only where a MuJoCo env is met (``gymnasium[mujoco]`` is an optional extra).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

__all__ = [
    "PENDULUM_PARAMETERS",
    "ExternalParams",
    "Parameter",
    "could_be_parameter",
    "env_parameters",
    "external_params",
]


@dataclass(frozen=True)
class Parameter:
    """One plant parameter of an external env."""

    name: str
    unit: str
    """SI unit of its values."""
    doc: str
    lower: float
    """Lower bound of its physical range."""
    strict: bool
    """The bound itself is outside the range (``value > lower``) rather than inside."""


PENDULUM_PARAMETERS: dict[str, Parameter] = {
    "g": Parameter("g", "m/s²", "gravity", 0.0, False),
    "m": Parameter("m", "kg", "the pendulum's mass", 0.0, True),
    "l": Parameter("l", "m", "the pendulum's length", 0.0, True),
}
"""``Pendulum-v1``'s parameters (``PendulumEnv.g``, ``.m``, ``.l``)."""

_MUJOCO_NAME = re.compile(r"\w+_(mass|damping|gear)")


def could_be_parameter(name: str) -> bool:
    """Whether ``name`` can name a parameter of some external env (what a perturbation's config
    accepts before it knows its env; the env checks the name when wrapped)."""
    return name in PENDULUM_PARAMETERS or _MUJOCO_NAME.fullmatch(name) is not None


class _Adapter:
    """How one kind of env stores its parameters."""

    def parameters(self, env: gym.Env) -> dict[str, Parameter]:
        raise NotImplementedError

    def read(self, env: gym.Env, name: str) -> float:
        raise NotImplementedError

    def write(self, env: gym.Env, name: str, value: float) -> None:
        raise NotImplementedError


class _Pendulum(_Adapter):
    def parameters(self, env: gym.Env) -> dict[str, Parameter]:
        return PENDULUM_PARAMETERS

    def read(self, env: gym.Env, name: str) -> float:
        return float(getattr(env, name))

    def write(self, env: gym.Env, name: str, value: float) -> None:
        setattr(env, name, float(value))


class _Mujoco(_Adapter):
    """Names to ``(array, index)`` of the model, computed once per model."""

    def _table(self, env: gym.Env) -> dict[str, tuple[str, int]]:
        table = getattr(env, "_robustlab_parameters", None)
        if table is not None:
            return table
        import mujoco

        model = env.model
        table = {}
        for i in range(1, model.nbody):  # body 0 is the world
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i)
            if name and model.body_mass[i] > 0:
                table[f"{name}_mass"] = ("body_mass", i)
        one_dof = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        for j in range(model.njnt):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            if name and int(model.jnt_type[j]) in one_dof:
                table[f"{name}_damping"] = ("dof_damping", int(model.jnt_dofadr[j]))
        for a in range(model.nu):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
            if name:
                table[f"{name}_gear"] = ("actuator_gear", a)
        env._robustlab_parameters = table
        return table

    def parameters(self, env: gym.Env) -> dict[str, Parameter]:
        out = {}
        for name, (array, _) in self._table(env).items():
            if array == "body_mass":
                out[name] = Parameter(name, "kg", "a body's mass (inertia scaled with it)", 0, True)
            elif array == "dof_damping":
                out[name] = Parameter(name, "N·s/m or N·m·s/rad", "a joint's damping", 0, False)
            else:
                out[name] = Parameter(name, "N (or N·m) per unit control", "gear", -np.inf, False)
        return out

    def read(self, env: gym.Env, name: str) -> float:
        array, i = self._table(env)[name]
        values = getattr(env.model, array)
        return float(values[i, 0] if array == "actuator_gear" else values[i])

    def write(self, env: gym.Env, name: str, value: float) -> None:
        array, i = self._table(env)[name]
        model = env.model
        if array == "actuator_gear":
            model.actuator_gear[i, 0] = value
        elif array == "body_mass":
            # Same shape, other density: the rotational inertia scales with the mass (the
            # current mass is > 0: a plant perturbation never writes an invalid value).
            model.body_inertia[i] *= value / model.body_mass[i]
            model.body_mass[i] = value
        else:
            model.dof_damping[i] = value


def _adapter(env: gym.Env) -> _Adapter | None:
    """The adapter of an unwrapped single env, or None if robustlab cannot change its plant."""
    from gymnasium.envs.classic_control.pendulum import PendulumEnv

    if isinstance(env, PendulumEnv):
        return _Pendulum()
    model = getattr(env, "model", None)
    if type(model).__name__ == "MjModel" and type(model).__module__.startswith("mujoco"):
        return _Mujoco()
    return None


def _time_step(env: gym.Env) -> float:
    """One control step of the env, s (``dt``: MuJoCo's ``timestep · frame_skip``)."""
    return float(env.dt)


class ExternalParams:
    """The plant parameters of N envs (one env, or the copies in a ``SyncVectorEnv``) as
    ``(N,)`` arrays, read and written in each env's own storage."""

    def __init__(self, envs: Sequence[gym.Env], adapter: _Adapter):
        self.envs = list(envs)
        self.num_envs = len(self.envs)
        self.adapter = adapter
        self.parameters: dict[str, Parameter] = dict(adapter.parameters(self.envs[0]))
        """The parameters by name (with their units and ranges)."""
        self.env_id = (
            getattr(getattr(self.envs[0], "spec", None), "id", None) or type(self.envs[0]).__name__
        )

    @property
    def bounds(self) -> dict[str, tuple[float, bool]]:
        """Per parameter ``(lower bound, strict)``, as ``plant.LOWER_BOUNDS`` for cart-poles."""
        return {name: (p.lower, p.strict) for name, p in self.parameters.items()}

    def unknown(self, names: Sequence[str]) -> str | None:
        """Why some of ``names`` cannot be changed on these envs, or None."""
        unknown = [name for name in names if name not in self.parameters]
        if not unknown:
            return None
        return (
            f"unknown parameter(s) {unknown} of {self.env_id}; known: {', '.join(self.parameters)}"
        )

    def param(self, name: str) -> np.ndarray:
        """``(N,)`` float64 values of one parameter now (a copy); ``time_step`` in s."""
        if name == "time_step":
            return np.array([_time_step(e) for e in self.envs], dtype=np.float64)
        return np.array([self.adapter.read(e, name) for e in self.envs], dtype=np.float64)

    def write(self, values: Mapping[str, np.ndarray], mask: np.ndarray | None) -> None:
        """Give the envs in ``mask`` (all if None) these valid ``(N,)`` values."""
        index = range(self.num_envs) if mask is None else np.flatnonzero(mask)
        for i in index:
            for name, v in values.items():
                self.adapter.write(self.envs[i], name, float(v[i]))


def external_params(env: Any) -> ExternalParams | None:
    """The parameters of a single env or a ``SyncVectorEnv`` (wrapped or not) whose plant
    robustlab can change, or None (robustlab's cart-poles have their own, and an env in
    another process cannot be reached)."""
    base = env.unwrapped
    envs = getattr(base, "envs", None)
    singles = [e.unwrapped for e in envs] if isinstance(base, gym.vector.VectorEnv) else [base]
    if envs is None and isinstance(base, gym.vector.VectorEnv):
        return None
    adapter = _adapter(singles[0]) if singles else None
    return None if adapter is None else ExternalParams(singles, adapter)


def env_parameters(env_id: str, **kwargs: Any) -> dict[str, Parameter]:
    """The plant parameters robustlab can change on gymnasium id ``env_id`` (empty if none)."""
    env = gym.make(env_id, **kwargs)
    try:
        params = external_params(env)
        return {} if params is None else params.parameters
    finally:
        env.close()
