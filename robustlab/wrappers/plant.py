"""Plant perturbations: the physics itself changes, within an episode (drift) or per episode
(domain randomisation). They act on the unwrapped env's replaceable ``params`` and record the
true values the plant ran with, so a study can show what really happened.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorWrapper

from robustlab import streams
from robustlab.envs import compiled
from robustlab.envs.external import external_params
from robustlab.envs.params import PARAM_NAMES, CartPoleParams
from robustlab.wrappers.config import PerturbationConfig, PerturbationError
from robustlab.wrappers.horizon import warn_beyond_episode
from robustlab.wrappers.kernel import (
    BoolArray,
    EnvView,
    GroupStructureError,
    Kernel,
    StepBatch,
    rows,
)
from robustlab.wrappers.schedules import (
    ConstantSchedule,
    DriftConfig,
    LogUniformRange,
    RampSchedule,
    RandomizeConfig,
    RandomWalkSchedule,
    ScheduleBase,
    SineSchedule,
    StepSchedule,
    UniformRange,
)

INVALID_PARAMETER = "invalid_parameter"
"""``info["failure"]`` of an episode ended because a parameter left its physical range."""


CONSTANT, STEP, RAMP, SINE = 0, 1, 2, 3
"""Kinds of the schedules :func:`schedule_value` computes; their numbers are packed as
``(value)``, ``(start, end, time)``, ``(start, end − start, time, duration)`` and
``(mean, amplitude, period, phase)``."""


@compiled.inlined
def schedule_value(kind, fields, p, i, t):
    """Schedule ``p``'s value at ``t`` s for slot ``i`` (``fields``: ``(P, 4, N)``, packed as
    :data:`CONSTANT` … :data:`SINE` say). The only form of this maths: the drift layer runs it
    (:func:`schedule_values`), and so does the fused step (:mod:`robustlab.wrappers.fused`)."""
    if kind == CONSTANT:
        return fields[p, 0, i]
    if kind == STEP:
        return fields[p, 1, i] if t >= fields[p, 2, i] - 1e-9 else fields[p, 0, i]
    if kind == SINE:
        phase = 2 * np.pi * t / fields[p, 2, i] + fields[p, 3, i]
        return fields[p, 0, i] + fields[p, 1, i] * math.sin(phase)
    x = (t - fields[p, 2, i]) / fields[p, 3, i]
    if x < 0.0:
        x = 0.0
    elif x > 1.0:
        x = 1.0
    x = x * fields[p, 1, i]
    return x + fields[p, 0, i]


@compiled.compiled
def schedule_values(kind, relative, fields, p, t, base, out):
    """:func:`schedule_value` of every slot ``i`` at ``t[i]`` s into ``out``, times
    ``base[i]`` where the schedule is ``relative``: the parameter's value."""
    for i in range(out.shape[0]):
        v = schedule_value(kind, fields, p, i, t[i])
        out[i] = base[i] * v if relative else v


# This module's compiled functions (COMPILED), their uncompiled source (PLAIN, each its
# ``py_func``) and kernels(): the one of the two the compiled switch selects now.
PLAIN, COMPILED, kernels = compiled.module_kernels(globals(), streams, compiled)


def _lower_bounds() -> dict[str, tuple[float, bool]]:
    """Per parameter ``(bound, strict)``, probed once from ``CartPoleParams``'s own checks."""
    bounds = {}
    for name in PARAM_NAMES:
        try:
            CartPoleParams().replace(**{name: 0.0})
        except ValueError:
            bounds[name] = (0.0, True)
            continue
        try:
            CartPoleParams().replace(**{name: -1e-9})
        except ValueError:
            bounds[name] = (0.0, False)
            continue
        bounds[name] = (-math.inf, False)
    return bounds


LOWER_BOUNDS = _lower_bounds()


def valid_values(
    name: str, values: np.ndarray, bounds: dict[str, tuple[float, bool]] = LOWER_BOUNDS
) -> np.ndarray:
    """Per slot: ``values`` is finite and inside parameter ``name``'s physical range
    (``bounds``: the cart-pole's, or an external env's)."""
    bound, strict = bounds[name]
    with np.errstate(invalid="ignore"):
        inside = values > bound if strict else values >= bound
    return np.isfinite(values) & inside


class _Plant(Kernel):
    """Shared by drift and randomize: nominal values, validity, failure on invalid values."""

    needs_params = True

    def __init__(self, config: PerturbationConfig, view: EnvView):
        view = _ExternalView.of(view)  # Pendulum-v1, MuJoCo: robustlab.envs.external
        super().__init__(config, view)
        self.bounds = view.bounds if isinstance(view, _ExternalView) else LOWER_BOUNDS
        self.names = tuple(self._controlled())
        if isinstance(view, _ExternalView):
            problem = view.params.unknown(self.names)
            if problem is not None:
                raise PerturbationError(f"{self.name}: parameters: {problem}")
        self.nominal = {name: view.param(name).copy() for name in self.names}
        self.time_step = view.param("time_step").copy()
        self.invalid = np.zeros(self.num_envs, dtype=bool)
        self.values = {name: self.nominal[name].copy() for name in self.names}

    def _controlled(self) -> list[str]:
        return list(self.config.parameters)

    def _per_parameter(self, what: str) -> dict[str, list[Any]]:
        """Per controlled parameter, its table in each group; the tables must be of one kind
        (raises :class:`GroupStructureError`, see :func:`_unshared_parameters`)."""
        problem = _unshared_parameters(self.configs, what)
        if problem is not None:
            raise GroupStructureError(f"{self.name}: {problem}")
        return {
            name: [c.parameters.get(name) for c in self.configs] for name in self.config.parameters
        }

    @classmethod
    def can_group(cls, configs: Sequence[Any]) -> bool:
        return _unshared_parameters(configs, "") is None

    def _write(self, values: dict[str, np.ndarray], mask: BoolArray) -> BoolArray:
        """Write the valid values of the slots in ``mask``; return the slots with invalid ones."""
        ok = np.ones(self.num_envs, dtype=bool)
        for name, v in values.items():
            ok &= valid_values(name, v, self.bounds)
        target = mask & ok
        if target.all():
            self.view.write_params(values, None)
        elif target.any():
            self.view.write_params(values, target)
        return mask & ~ok


class _ExternalView(EnvView):
    """A view whose plant parameters are an external env's (:mod:`robustlab.envs.external`),
    read and written in that env's own storage; everything else is the view it wraps."""

    def __init__(self, view: EnvView, params: Any):
        super().__init__(view.env)
        self.base, self.params = view, params
        self.num_envs = view.num_envs
        self.observation_space, self.action_space = view.observation_space, view.action_space
        self.bounds = params.bounds

    @classmethod
    def of(cls, view: EnvView) -> EnvView:
        """``view`` itself where it has cart-pole parameters or none robustlab can change."""
        if view.has_params:
            return view
        params = external_params(view.env)
        return view if params is None else cls(view, params)

    @property
    def has_params(self) -> bool:
        return True

    def param(self, name: str) -> np.ndarray:
        return self.params.param(name)

    def write_params(self, values: Any, mask: BoolArray | None) -> None:
        self.params.write(values, mask)

    def state(self) -> np.ndarray | None:
        return self.base.state()


def _unshared_parameters(configs: Sequence[Any], what: str) -> str | None:
    """Why these configs (one per group) cannot share one plant kernel, or None: every group
    must control the same parameters, each with the same kind of table (schedule or
    distribution), ``relative`` and ``coupled`` parameters."""
    first = configs[0].parameters
    for c in configs:
        if set(c.parameters) != set(first):
            return (
                "every group of one batched env must control the same "
                f"parameters, got {sorted(first)} and {sorted(c.parameters)}"
            )
    for name in first:
        kinds = {
            (type(t), getattr(t, "relative", None), getattr(t, "coupled", ()))
            for t in (c.parameters[name] for c in configs)
        }
        if len(kinds) > 1:
            return (
                "every group of one batched env must give "
                f"parameters.{name} the same {what}, relative and coupled parameters"
            )
    return None


def _names_set_below(env: Any) -> set[str]:
    """The parameters that plant wrappers already on ``env`` control."""
    names: set[str] = set()
    while isinstance(env, gym.Wrapper | VectorWrapper):
        kernel = getattr(env, "kernel", None)
        if isinstance(kernel, _Plant):
            names.update(kernel.names)
        env = env.env
    return names


class DriftParametersKernel(_Plant):
    """Parameters that change **within** an episode by a schedule (``drift``).

    Args:
        parameters: table of cart-pole parameter name → schedule (see :class:`DriftConfig`);
            times in seconds after the reset (step ``n`` runs at ``t = (n − 1) · time_step``
            with the nominal time step), random-walk increments per step.

    Relative schedules scale the value a parameter has when the episode starts (the nominal,
    or what an inner ``randomize`` drew). A value that is not finite or leaves the physical
    range ends the episode with ``info["failure"] = "invalid_parameter"`` (that step runs with
    the last valid value). ``info["drift"]`` maps each parameter to the true value used.

    Example:
        >>> import gymnasium as gym, numpy as np, robustlab
        >>> from robustlab.wrappers import DriftParameters
        >>> ramp = {"schedule": "ramp", "start": 1.0, "end": 1.5, "duration": 0.1}
        >>> env = DriftParameters(gym.make("robustlab/ContinuousCartPole-v1"),
        ...                       parameters={"pole_half_length": ramp})
        >>> obs, info = env.reset(seed=0)
        >>> for _ in range(6):  # step 6 runs at t = 0.1 s: the pole is 1.5 times as long
        ...     obs, reward, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        >>> round(float(env.unwrapped.params.pole_half_length), 3)
        0.75
    """

    name = "drift"
    family = "plant"
    summary = "parameters change within an episode (constant, step, ramp, sine, random walk)"
    config_class = DriftConfig

    def __init__(self, config: DriftConfig, view: EnvView):
        super().__init__(config, view)
        warn_beyond_episode(self.name, self.configs, view.env)
        self.schedules = dict(self.config.parameters)
        tables = self._per_parameter("schedule")
        self.fields = {
            name: {
                field: self.per_slot([getattr(t, field) for t in group])
                for field in _SCHEDULE_FIELDS[type(group[0])]
            }
            for name, group in tables.items()
        }
        """Per parameter, its schedule's numbers as ``(N,)`` arrays (one value per group)."""
        for name, f in self.fields.items():
            if "end" in f:
                f["change"] = self.per_slot([t.end - t.start for t in tables[name]])
        self.kinds = {n: _KINDS[type(s)] for n, s in self.schedules.items() if type(s) in _KINDS}
        """Per parameter with a closed-form schedule, its kind (:data:`CONSTANT` …)."""
        self.packed = np.zeros((len(self.names), 4, self.num_envs))
        """Those schedules' numbers, ``(P, 4, N)`` in the order of ``names``, as
        :func:`schedule_value` reads them."""
        for p, name in enumerate(self.names):
            for j, field in enumerate(_PACKED.get(self.kinds.get(name), ())):
                self.packed[p, j] = self.fields[name][field]
        self.base = {name: self.nominal[name].copy() for name in self.names}
        self.walks = [n for n, s in self.schedules.items() if isinstance(s, RandomWalkSchedule)]
        self.walk = {n: self.fields[n]["start"].copy() for n in self.walks}
        for name in self.walks:  # float32, as the draws: what ``std * z`` gives for a float
            self.fields[name]["std"] = self.fields[name]["std"].astype(np.float32)
        self.always_valid = all(
            _stays_valid(name, s, self.bounds) for name, group in tables.items() for s in group
        )
        self._no_failure = np.zeros(self.num_envs, dtype=bool)
        self.set_below = _names_set_below(view.env)

    def reset(self, mask: BoolArray) -> None:
        # A new episode starts from the nominal, or from what a plant wrapper below has just
        # drawn for it (its reset runs first, whatever the autoreset mode).
        index = rows(mask)
        for name in self.names:
            source = self.view.param(name) if name in self.set_below else self.nominal[name]
            self.base[name][index] = source[index]
            self.values[name][index] = source[index]
        self.view.write_params(self.base, mask)
        for name in self.walks:
            self.walk[name][index] = self.fields[name]["start"][index]
        self.invalid[index] = False

    def _value(self, name: str, t: np.ndarray, live: BoolArray) -> np.ndarray:
        s, f = self.schedules[name], self.fields[name]
        if name in self.kinds:
            v = np.empty(self.num_envs)
            p = self.names.index(name)
            if t.shape != v.shape:  # an external env's one control step
                t = np.ascontiguousarray(np.broadcast_to(t, v.shape), dtype=np.float64)
            compiled.call(
                kernels().schedule_values,
                self.kinds[name],
                bool(s.relative),
                self.packed,
                p,
                t,
                self.base[name],
                v,
            )
            return v
        else:
            index = self.walks.index(name)
            moving = live & (self.elapsed > 1)
            z = streams.normal(self.keys, self.elapsed - 1, len(self.walks))[:, index]
            walk = self.walk[name]
            walk[moving] = np.clip(
                walk[moving] + f["std"][moving] * z[moving], f["low"][moving], f["high"][moving]
            )
            v = walk
        with np.errstate(all="ignore"):
            return self.base[name] * v if s.relative else np.asarray(v, dtype=np.float64)

    def before_step(self, live: BoolArray) -> None:
        t = (self.elapsed - 1) * self.time_step
        values = {name: self._value(name, t, live) for name in self.names}
        if self.always_valid:
            # The schedules' ranges cannot leave the physical ones: write without checks.
            everyone = live.all()
            self.view.write_params(values, None if everyone else live)
            self.invalid = self._no_failure
            if everyone:
                self.values = values
                return
        else:
            self.invalid = self._write(values, live)
        for name in self.names:
            self.values[name] = self.view.param(name).copy()

    def after_step(self, batch: StepBatch, live: BoolArray) -> None:
        if self.invalid.any():
            batch.fail(self.invalid, INVALID_PARAMETER)
        batch.record(self.name, self.values)


_KINDS = {ConstantSchedule: CONSTANT, StepSchedule: STEP, RampSchedule: RAMP, SineSchedule: SINE}
_PACKED = {
    CONSTANT: ("value",),
    STEP: ("start", "end", "time"),
    RAMP: ("start", "change", "time", "duration"),
    SINE: ("mean", "amplitude", "period", "phase"),
}
_SCHEDULE_FIELDS = {
    ConstantSchedule: ("value",),
    StepSchedule: ("start", "end", "time"),
    RampSchedule: ("start", "end", "time", "duration"),
    SineSchedule: ("mean", "amplitude", "period", "phase"),
    RandomWalkSchedule: ("start", "std", "low", "high"),
}


def _schedule_range(s: ScheduleBase) -> tuple[float, float]:
    if isinstance(s, ConstantSchedule):
        return s.value, s.value
    if isinstance(s, StepSchedule | RampSchedule):
        return min(s.start, s.end), max(s.start, s.end)
    if isinstance(s, SineSchedule):
        return s.mean - abs(s.amplitude), s.mean + abs(s.amplitude)
    return s.low, s.high


def _stays_valid(
    name: str, s: ScheduleBase, bounds: dict[str, tuple[float, bool]] = LOWER_BOUNDS
) -> bool:
    """The schedule cannot produce an invalid value from a valid starting one."""
    low, high = _schedule_range(s)
    bound, strict = bounds[name]
    if s.relative:  # a valid base is >= 0 (> 0 if strict); a positive factor keeps it so
        return 0.0 < low and high < 1e100
    return (low > bound if strict else low >= bound) and high < 1e100


class RandomizeParametersKernel(_Plant):
    """Domain randomisation: parameters drawn at each reset (``randomize``).

    Args:
        parameters: table of cart-pole parameter name → distribution (see
            :class:`RandomizeConfig`).

    The draw is a function of the episode's key only. A drawn value outside the physical range
    leaves the nominal in place and ends the episode at its first step with
    ``info["failure"] = "invalid_parameter"``. ``info["randomize"]`` maps each parameter to the
    episode's true value.

    Example:
        >>> import gymnasium as gym, robustlab
        >>> from robustlab.wrappers import RandomizeParameters
        >>> length = {"distribution": "uniform", "low": 0.9, "high": 1.1, "coupled": ["pole_mass"]}
        >>> env = RandomizeParameters(gym.make("robustlab/ContinuousCartPole-v1"),
        ...                           parameters={"pole_half_length": length})
        >>> obs, info = env.reset(seed=0)
        >>> length = env.unwrapped.params.pole_half_length  # nominal 0.5 m
        >>> bool(0.45 <= length <= 0.55)
        True
    """

    name = "randomize"
    family = "plant"
    summary = "parameters drawn at each reset (domain randomisation)"
    config_class = RandomizeConfig

    def __init__(self, config: RandomizeConfig, view: EnvView):
        super().__init__(config, view)
        self.ranges = dict(self.config.parameters)
        tables = self._per_parameter("distribution")
        self.low, self.span = {}, {}
        """Per parameter ``(N,)`` arrays: uniform ``low + span·u``, log-uniform
        ``exp(low + span·u)`` (logs), normal ``mean + std·z``."""
        for name, group in tables.items():
            if isinstance(group[0], LogUniformRange):
                low = [np.log(d.low) for d in group]
                span = [np.log(d.high) - np.log(d.low) for d in group]
            elif isinstance(group[0], UniformRange):
                low, span = [d.low for d in group], [d.high - d.low for d in group]
            else:
                low, span = [d.mean for d in group], [d.std for d in group]
            self.low[name], self.span[name] = self.per_slot(low), self.per_slot(span)

    @classmethod
    def check_stack(cls, env: Any) -> None:
        # A drift below would overwrite the drawn values at every step; drift relative to the
        # drawn values is what the other order (randomize first, then drift) gives.
        while isinstance(env, gym.Wrapper | VectorWrapper):
            kernel = getattr(env, "kernel", None)
            if isinstance(kernel, DriftParametersKernel):
                raise PerturbationError(
                    "randomize: must be applied before (inside) drift, which would overwrite "
                    "the drawn parameters; apply randomize first"
                )
            env = env.env

    def _controlled(self) -> list[str]:
        names = list(self.config.parameters)
        for d in self.config.parameters.values():
            names += [c for c in d.coupled if c not in names]
        return names

    def reset(self, mask: BoolArray) -> None:
        self.values = {name: v.copy() for name, v in self.values.items()}  # infos keep these
        keys, n = self.keys[mask], len(self.ranges)
        uniforms = streams.uniform(keys, 0, n)
        normals = streams.normal(keys, 1, n).astype(np.float64)
        values = {name: self.nominal[name].copy() for name in self.names}
        for j, (name, d) in enumerate(self.ranges.items()):
            low, span = self.low[name][mask], self.span[name][mask]
            if isinstance(d, LogUniformRange):
                x = np.exp(low + span * uniforms[:, j])
            elif isinstance(d, UniformRange):
                x = low + span * uniforms[:, j]
            else:
                x = low + span * normals[:, j]
            values[name][mask] = self.nominal[name][mask] * x if d.relative else x
            for other in d.coupled:
                values[other][mask] = self.nominal[other][mask] * x
        self.view.write_params(self.nominal, mask)
        invalid = self._write(values, mask)
        self.invalid[mask] = invalid[mask]
        for name in self.names:
            self.values[name][mask] = self.view.param(name)[mask]

    def after_step(self, batch: StepBatch, live: BoolArray) -> None:
        failing = self.invalid & live
        if failing.any():
            batch.fail(failing, INVALID_PARAMETER)
            self.invalid &= ~failing
        batch.record(self.name, self.values)
