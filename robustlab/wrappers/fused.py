"""A stack of perturbation wrappers on the batched cart-pole, stepped in one compiled call.

When every (non-identity) layer of a stack of batched perturbation wrappers has a compiled
stage and the env below is :class:`~robustlab.envs.vector.CartPoleVectorEnv` with gymnasium's
``NEXT_STEP`` autoreset, the outermost wrapper's ``step`` runs the whole stack instead of the
layers one by one, in one compiled call (:func:`fused_step`) and no per-layer Python:
the drift schedules write this step's plant parameters and every layer counts the step
(:func:`before_physics`), the batched physics steps, its autoresets' episode keys and
initial states included (:func:`robustlab.envs.compiled.vector_step`), then every layer
restarts the slots that autoreset and the observation stages (Gaussian noise, the delay ring
buffer, in the stack's order) write each layer's observations, one pass over the batch per
stage (:func:`after_physics`), and ``info`` is built once. Every layer's state (keys, step counts,
delay line, last noise, drift values, pending resets, last observation) is left exactly as its
own ``step`` would leave it, so resets and any later unfused step go on from it.

Stages (one of each at most; anything else falls back to the wrappers, unchanged):

- ``sensor_noise`` (:class:`~robustlab.wrappers.sensor.GaussianObservationNoiseKernel`):
  :func:`~robustlab.wrappers.sensor.add_noise`;
- ``obs_delay`` (:class:`~robustlab.wrappers.latency.DelayObservationKernel`), jitter included:
  :func:`~robustlab.wrappers.latency.delay_rows`;
- ``drift`` (:class:`~robustlab.wrappers.plant.DriftParametersKernel`) with constant, step,
  ramp and sine schedules whose values stay physically valid (no ``invalid_parameter``
  endings): :func:`~robustlab.wrappers.plant.schedule_values`.

Each stage is the one implementation of its perturbation's maths: a compiled pass over the
batch in the perturbation's own module, which the layer calls when it steps alone and the fused
step calls between its own loops (DESIGN decision 1; one call per stage and step, not one per
slot, which would pay numba's reference counts of the array arguments each time); the draws are
:mod:`robustlab.streams`'s scalar functions. What stays here is the bookkeeping of a step
(counting, key chains, restarts of autoreset slots), and ``tests/wrappers/test_fused.py``
holds the fused and the layered steps equal bit for bit (observations, rewards, dones, infos
and every layer's state). The sine schedule's ``math.sin`` (numba: the C library's) gave the
same bits as numpy's ``np.sin`` on every argument tried on this platform
(``tests/wrappers/test_plant.py``), so a sine drift gives the values it gave in numpy.
``use_fused(False)`` (or ``ROBUSTLAB_FUSED=0``) turns the fused path off; the compiled and
uncompiled switch of :mod:`robustlab.envs.compiled` applies to it too. Serial: no threads.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from robustlab import streams
from robustlab.envs import compiled
from robustlab.envs.cartpole import bad_discrete_action, checked_actions
from robustlab.envs.compiled import first_bad_discrete, vector_step
from robustlab.envs.vector import CartPoleVectorEnv
from robustlab.streams import GOLDEN, NORMAL_TABLE, splitmix
from robustlab.wrappers import latency, plant, sensor
from robustlab.wrappers.latency import DelayObservationKernel, delay_rows
from robustlab.wrappers.plant import DriftParametersKernel, schedule_values
from robustlab.wrappers.sensor import GaussianObservationNoiseKernel, add_noise
from robustlab.wrappers.views import BatchView

ENV_VARIABLE = "ROBUSTLAB_FUSED"
"""Set to ``0`` (or ``false``, ``no``, ``off``) to step every layer on its own."""

NOISE, DELAY = 1, 2
"""Observation stage kinds."""

_OFF = ("0", "false", "no", "off")
_active = {"fused": os.environ.get(ENV_VARIABLE, "1").strip().lower() not in _OFF}


def use_fused(on: bool) -> None:
    """Step fusable stacks in one compiled call (True, the default) or layer by layer."""
    _active["fused"] = bool(on)


def is_fused() -> bool:
    """Whether fusable stacks run fused now."""
    return _active["fused"]


# --- the compiled pass ---------------------------------------------------------------------------


@compiled.compiled
def before_physics(
    actions,
    discrete,
    resetting,
    drift_elapsed,
    drift_kinds,
    drift_relative,
    drift_fields,
    drift_base,
    drift_targets,
    drift_time_step,
    noise_elapsed,
    delay_elapsed,
):
    """The layers' part of a step before the physics: every layer counts the step of the
    slots that do not autoreset, and the drift writes their schedules' values into the
    plant's parameters (``drift_targets``, ``P`` arrays of ``(N,)``; ``P = 0``: no drift).
    Returns ``-1 - i`` for a bad discrete action ``i``, having changed nothing, else 0."""
    if discrete:
        bad = first_bad_discrete(actions)
        if bad >= 0:
            return -1 - bad
    n = resetting.shape[0]
    if drift_elapsed.shape[0] == n:
        t = np.empty(n)
        for i in range(n):
            if not resetting[i]:
                drift_elapsed[i] += 1
            t[i] = np.float64(drift_elapsed[i] - 1) * drift_time_step[i]
        values = np.empty(n)
        for p in range(drift_kinds.shape[0]):
            schedule_values(
                drift_kinds[p], drift_relative[p], drift_fields, p, t, drift_base[p], values
            )
            target = drift_targets[p]
            for i in range(n):
                if not resetting[i]:
                    target[i] = values[i]
    for elapsed in (noise_elapsed, delay_elapsed):
        if elapsed.shape[0] == n:
            for i in range(n):
                if not resetting[i]:
                    elapsed[i] += 1
    return 0


@compiled.compiled
def after_physics(
    resetting,
    rows,
    obs,
    drift_keys,
    drift_elapsed,
    drift_base,
    drift_nominal,
    drift_targets,
    drift_values,
    stages,
    noise_keys,
    noise_elapsed,
    noise_active,
    noise_std,
    noise_out,
    noise_obs,
    table,
    delay_keys,
    delay_elapsed,
    delay_buffer,
    delay_head,
    delay_steps,
    delay_spread,
    delay_fixed,
    delay_jittered,
    delay_previous,
    delay_out,
    delay_obs,
):
    """The layers' part of a step after the physics, on its float32 observations ``obs``
    (``rows``: every slot's index).

    In the slots that autoreset every layer's key moves one step along its chain and its step
    count restarts at 0, and the drift puts back the nominal parameters; ``drift_values``
    ``(P, N)`` receives the parameters in force. Then the observation stages run in the
    order of ``stages`` (innermost first), each writing its layer's observations into its
    own ``(N, D)`` array, one pass over the batch each: noise
    (:func:`~robustlab.wrappers.sensor.add_noise`; ``noise_out``: the noise added) and the
    delay line (:func:`~robustlab.wrappers.latency.delay_rows`: its ``(L, N, D)`` buffer
    written at ``delay_head``; ``delay_out``: the delay in force), whose autoreset slots then
    restart from their first observation."""
    n = resetting.shape[0]
    dims = obs.shape[1]
    if drift_keys.shape[0] == n:
        for i in range(n):
            if resetting[i]:
                drift_keys[i] = splitmix(drift_keys[i] + GOLDEN)
                drift_elapsed[i] = 0
        for p in range(drift_values.shape[0]):
            base, nominal, target = drift_base[p], drift_nominal[p], drift_targets[p]
            for i in range(n):
                if resetting[i]:
                    base[i] = nominal[i]
                    target[i] = base[i]
                drift_values[p, i] = target[i]
    below = obs
    for s in range(stages.shape[0]):
        if stages[s] == NOISE:
            for i in range(n):
                if resetting[i]:
                    noise_keys[i] = splitmix(noise_keys[i] + GOLDEN)
                    noise_elapsed[i] = 0
            add_noise(
                noise_keys, noise_elapsed, rows, noise_active, noise_std, below, noise_out,
                noise_obs, table,
            )  # fmt: skip
            below = noise_obs
        else:
            delay_rows(
                delay_keys, delay_elapsed, delay_steps, delay_spread, delay_previous, delay_out,
                delay_fixed, delay_jittered, delay_buffer, delay_head, below, delay_obs,
            )  # fmt: skip
            for i in range(n):
                if resetting[i]:  # a new episode: every stored sample is its first
                    delay_keys[i] = splitmix(delay_keys[i] + GOLDEN)
                    delay_elapsed[i] = 0
                    delay_out[i] = 0
                    for h in range(delay_buffer.shape[0]):
                        for d in range(dims):
                            delay_buffer[h, i, d] = below[i, d]
                    for d in range(dims):
                        delay_obs[i, d] = below[i, d]
            below = delay_obs


@compiled.compiled
def fused_step(before, env_args, outputs, after):
    """One step of a fused stack in one call: :func:`before_physics` (its arguments in
    ``before``), :func:`~robustlab.envs.compiled.vector_step` (``env_args``, ``outputs``),
    :func:`after_physics` (``after``). Returns ``vector_step``'s count of failed envs, or
    ``-1 - i`` for a bad discrete action ``i``, having changed nothing."""
    bad = before_physics(*before)
    if bad < 0:
        return bad
    failed = vector_step(*env_args, *outputs)
    after_physics(*after)
    return failed


compiled.refresh_caches(globals(), streams, compiled, sensor, latency, plant)
PLAIN = compiled.plain_twins(globals())
"""The same functions, uncompiled (each runs its ``py_func``)."""
COMPILED = type(PLAIN)(**{name: globals()[name] for name in vars(PLAIN)})
"""The compiled functions by name."""


# --- the plan of a stack -------------------------------------------------------------------------

_NO_KEYS = np.zeros(0, dtype=np.uint64)
_NO_STEPS = np.zeros(0, dtype=np.int64)
_NOTHING = np.zeros(0)
_NO_DRIFT = (
    _NO_KEYS,
    _NO_STEPS,
    _NO_STEPS,
    np.zeros(0, dtype=np.bool_),
    np.zeros((0, 4, 0)),
    (_NOTHING,),
    (_NOTHING,),
    (_NOTHING,),
    _NOTHING,
    np.zeros((0, 0)),
)
"""The drift arguments of a stack without drift (no parameters)."""


def _fusable(kernel: Any) -> bool:
    """Whether this kernel has a compiled stage here (see the module's docstring)."""
    if isinstance(kernel, GaussianObservationNoiseKernel | DelayObservationKernel):
        return kernel.view.observation_space.dtype == np.float32
    if isinstance(kernel, DriftParametersKernel):
        return (
            isinstance(kernel.view, BatchView)
            and kernel.always_valid
            and not kernel.walks
            and not kernel.set_below
            and all(name in kernel.kinds for name in kernel.names)
        )
    return False


def plan(wrapper: Any) -> FusedStack | None:
    """The fused form of ``wrapper`` and the perturbation wrappers below it, or None where
    some layer (or the env below) cannot fuse."""
    from robustlab.wrappers.adapter import PerturbationVectorWrapper

    layers = []
    env = wrapper
    while isinstance(env, PerturbationVectorWrapper):
        if not env.identity:
            layers.append(env)
        env = env.env
    if type(env) is not CartPoleVectorEnv or env.autoreset_mode is not AutoresetMode.NEXT_STEP:
        return None
    layers.reverse()  # innermost first
    kinds = [type(layer.kernel) for layer in layers]
    if not layers or len(set(kinds)) != len(kinds):
        return None
    if not all(_fusable(layer.kernel) for layer in layers):
        return None
    return FusedStack(env, layers)


class FusedStack:
    """The layers of a fusable stack (innermost first) on their batched cart-pole."""

    def __init__(self, env: CartPoleVectorEnv, layers: list[Any]):
        self.env = env
        self.layers = layers
        self.n = env.num_envs
        self.rows = np.arange(self.n)
        self.noise = self.delay = self.drift = None
        stages = []
        for layer in layers:
            kernel = layer.kernel
            if isinstance(kernel, GaussianObservationNoiseKernel):
                self.noise = layer
                self.noise_active = np.asarray(kernel.active, dtype=np.int64)
                stages.append(NOISE)
            elif isinstance(kernel, DelayObservationKernel):
                self.delay = layer
                stages.append(DELAY)
            else:
                self.drift = layer
        self.stages = np.array(stages, dtype=np.int64)
        self.top = layers[-1]
        if self.drift is not None:
            kernel = self.drift.kernel
            names = kernel.names
            self.drift_names = names
            self.drift_kinds = np.array([kernel.kinds[name] for name in names], dtype=np.int64)
            self.drift_relative = np.array(
                [bool(kernel.schedules[name].relative) for name in names], dtype=np.bool_
            )
            self.drift_fields = kernel.packed
        # The layer whose output each layer returns: the stage at or below it (obs of the env
        # when none); which output is the stack's.
        self.outputs_of = []
        last = None
        for layer in layers:
            if layer is self.noise:
                last = "noise"
            elif layer is self.delay:
                last = "delay"
            self.outputs_of.append(last)

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One step of the whole stack (what the outermost layer's ``step`` returns)."""
        from robustlab.wrappers.adapter import check_actions

        env, n = self.env, self.n
        actions = check_actions(actions, env.single_action_space, n)
        a = checked_actions(actions, env.action_mode, n)
        resetting, any_resetting = env.step_resetting()
        outputs = env.step_outputs()
        env_args = env.step_arguments(a, resetting)
        physics = compiled.kernels()
        kernels = COMPILED if physics is compiled.COMPILED else PLAIN

        drift = self.drift.kernel if self.drift is not None else None
        if drift is not None:
            names = self.drift_names
            drift_args = (
                drift.keys,
                drift.elapsed,
                self.drift_kinds,
                self.drift_relative,
                self.drift_fields,
                tuple([drift.base[name] for name in names]),
                tuple([drift.nominal[name] for name in names]),
                tuple([getattr(env.params, name) for name in names]),
                drift.time_step,
                np.empty((len(names), n)),
            )
        else:
            drift_args = _NO_DRIFT
        obs_shape = outputs[1].shape
        if self.noise is not None:
            noise = self.noise.kernel
            noise_out = np.empty(obs_shape, dtype=np.float32)
            noise_obs = np.empty(obs_shape, dtype=np.float32)
            noise_args = (
                noise.keys,
                noise.elapsed,
                self.noise_active,
                noise.std,
                noise_out,
                noise_obs,
            )
        else:
            unused = np.zeros((0, obs_shape[1]), dtype=np.float32)
            noise_args = (_NO_KEYS, _NO_STEPS, _NO_STEPS, unused, unused, unused)
        if self.delay is not None:
            delay = self.delay.kernel
            line = delay.line
            head = (line.head + 1) % line.length
            delay_out = np.empty(n, dtype=np.int64)
            delay_obs = np.empty(obs_shape, dtype=np.float32)
            delay_args = (
                delay.keys,
                delay.elapsed,
                line.buffer,
                head,
                delay.delay_steps,
                delay.spread,
                -1 if delay.fixed is None else int(delay.fixed),
                bool(delay.jittered),
                delay.delay,
                delay_out,
                delay_obs,
            )
        else:
            buffer = np.zeros((1, 0, obs_shape[1]), dtype=np.float32)
            delay_args = (
                _NO_KEYS,
                _NO_STEPS,
                buffer,
                0,
                _NO_STEPS,
                _NO_KEYS,
                -1,
                False,
                _NO_STEPS,
                _NO_STEPS,
                buffer[0],
            )
        d_keys, d_elapsed, kinds, relative, fields, base, nominal, targets, d_step, values = (
            drift_args
        )
        n_elapsed, l_elapsed = noise_args[1], delay_args[1]
        failed = compiled.call(
            kernels.fused_step,
            (a, env_args[2], resetting, d_elapsed, kinds, relative, fields, base, targets,
             d_step, n_elapsed, l_elapsed),
            env_args,
            outputs,
            (resetting, self.rows, outputs[1], d_keys, d_elapsed, base, nominal, targets, values,
             self.stages, *noise_args, NORMAL_TABLE, *delay_args),
        )  # fmt: skip
        if failed < 0:  # nothing has changed
            raise bad_discrete_action(a[-1 - failed])
        obs, reward, terminated, truncated, info = env.finish_step(
            a, outputs, failed, resetting, any_resetting, physics
        )
        live = ~resetting if any_resetting else self.top._all
        recorded = np.ones(n, dtype=bool)  # noise and delay: every slot, stepped or reset
        results = {None: obs}
        if self.noise is not None:
            noise.noise = noise_out
            results["noise"] = noise_obs
        if self.delay is not None:
            line.head = head
            delay.delay = delay_out
            results["delay"] = delay_obs
        done = outputs[6]
        out = results[self.outputs_of[-1]]
        returned = out.copy()  # what the layers that return ``out`` keep as their last obs
        for layer, which in zip(self.layers, self.outputs_of, strict=True):
            name = layer.kernel.name
            if layer is self.drift:
                drift.values = {name: drift_args[-1][p] for p, name in enumerate(names)}
                drift.invalid = drift._no_failure
                if not any_resetting or live.any():
                    values = {**drift.values, **{f"_{k}": live for k in names}}
                    info[name], info[f"_{name}"] = values, live
            elif layer is self.noise:
                info[name], info[f"_{name}"] = noise_out, recorded
            else:
                info[name], info[f"_{name}"] = delay_out, recorded
            layer._pending = done.copy()
            layer._ended_here = np.zeros(n, dtype=bool)
            layer._last_obs = returned if which == self.outputs_of[-1] else results[which]
        return out, reward, terminated, truncated, info
