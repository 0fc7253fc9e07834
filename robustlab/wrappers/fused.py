"""A stack of perturbation wrappers on the batched cart-pole, stepped in one compiled call.

When every (non-identity) layer of a stack of batched perturbation wrappers has a compiled
stage and the env below is :class:`~robustlab.envs.vector.CartPoleVectorEnv` with gymnasium's
``NEXT_STEP`` autoreset, the outermost wrapper's ``step`` runs the whole stack instead of the
layers one by one, in one compiled call (:func:`fused_step`) and no per-layer Python:
every layer counts the step, the drift schedules write this step's plant parameters, the
action noise draws the actions the physics gets and the pushes its external force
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
  endings): :func:`~robustlab.wrappers.plant.schedule_value`, in one loop per schedule kind
  (:func:`drift_slots`);
- ``action_noise`` (:class:`~robustlab.wrappers.actuator.GaussianActionNoiseKernel`) on the
  cart-pole's continuous action: :func:`~robustlab.wrappers.actuator.add_action_noise`, in
  the layers' order around the drift (it reads ``force_max``);
- ``push`` (:class:`~robustlab.wrappers.disturbance.PushCartKernel`):
  :func:`~robustlab.wrappers.disturbance.push_forces`, added to the env's external force for
  the step only, as the layer sets it and puts it back.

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
The Python around the compiled call is kept small: how many slots autoreset is counted in
the compiled pass, and the arrays that never leave the stack (the env's observations under an
observation stage, a stage's output read by the stage above, the layers' pending resets and
kept observations) are allocated once per stack, not per step, and the arguments that stay
the same arrays from step to step are bound once, and again after a reset has given the
layers' kernels copies of their arrays (:meth:`FusedStack._bind`); what the user receives is
fresh each step. ``use_fused(False)`` (or ``ROBUSTLAB_FUSED=0``) turns the fused path off;
the compiled and uncompiled switch of :mod:`robustlab.envs.compiled` applies to it too.
Serial: no threads.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from robustlab import streams
from robustlab.envs import compiled
from robustlab.envs.cartpole import bad_discrete_action
from robustlab.envs.compiled import first_bad_discrete, vector_step
from robustlab.envs.vector import CartPoleVectorEnv
from robustlab.streams import GOLDEN, NORMAL_TABLE, splitmix
from robustlab.wrappers import actuator, disturbance, latency, plant, sensor
from robustlab.wrappers.actuator import GaussianActionNoiseKernel, add_action_noise
from robustlab.wrappers.disturbance import PushCartKernel, push_forces
from robustlab.wrappers.latency import DelayObservationKernel, delay_rows
from robustlab.wrappers.plant import (
    CONSTANT,
    RAMP,
    SINE,
    STEP,
    DriftParametersKernel,
    schedule_value,
)
from robustlab.wrappers.sensor import GaussianObservationNoiseKernel, add_noise
from robustlab.wrappers.views import BatchView

ENV_VARIABLE = "ROBUSTLAB_FUSED"
"""Set to ``0`` (or ``false``, ``no``, ``off``) to step every layer on its own."""

ENV_OBS, NOISE, DELAY = 0, 1, 2
"""Observation stage kinds (``NOISE``, ``DELAY``), and which observations a layer returns."""

_OFF = ("0", "false", "no", "off")
_active = {"fused": os.environ.get(ENV_VARIABLE, "1").strip().lower() not in _OFF}


def use_fused(on: bool) -> None:
    """Step fusable stacks in one compiled call (True, the default) or layer by layer."""
    _active["fused"] = bool(on)


def is_fused() -> bool:
    """Whether fusable stacks run fused now."""
    return _active["fused"]


# --- the compiled pass ---------------------------------------------------------------------------


@compiled.inlined
def drift_slots(
    kind, relative, fields, p, elapsed, time_step, resetting, any_resetting, base, target
):
    """Drift schedule ``p`` of kind ``kind`` into ``target``, the plant's parameter, in the
    slots that do not autoreset (``resetting``; ``any_resetting``: whether any does): its
    value (:func:`~robustlab.wrappers.plant.schedule_value` at ``t = (count − 1) · time_step``
    s), times ``base`` where ``relative``."""
    if any_resetting:
        for i in range(target.shape[0]):
            v = schedule_value(kind, fields, p, i, np.float64(elapsed[i] - 1) * time_step[i])
            if relative:
                v = base[i] * v
            target[i] = target[i] if resetting[i] else v
    else:
        for i in range(target.shape[0]):
            v = schedule_value(kind, fields, p, i, np.float64(elapsed[i] - 1) * time_step[i])
            target[i] = base[i] * v if relative else v


@compiled.compiled
def count_set(mask):
    """How many entries of the bool ``mask`` are set (a sum LLVM vectorises)."""
    count = 0
    for i in range(mask.shape[0]):
        count += np.int64(mask[i])
    return count


@compiled.compiled
def restart_keys(resetting, keys, elapsed):
    """The slots that autoreset: each key moves one step along its chain, the count restarts."""
    for i in range(resetting.shape[0]):
        if resetting[i]:
            keys[i] = splitmix(keys[i] + GOLDEN)
            elapsed[i] = 0


@compiled.compiled
def count_step(elapsed, resetting, any_resetting):
    """A layer's step counts ``elapsed`` grow by one in the slots that do not autoreset."""
    if any_resetting:
        for i in range(resetting.shape[0]):
            elapsed[i] += np.int64(not resetting[i])
    else:
        for i in range(resetting.shape[0]):
            elapsed[i] += 1


@compiled.compiled
def before_physics(
    resetting,
    any_resetting,
    drift_elapsed,
    drift_kinds,
    drift_relative,
    drift_fields,
    drift_base,
    drift_targets,
    drift_time_step,
    noise_elapsed,
    delay_elapsed,
    acting,
    act_first,
    pushing,
):
    """The layers' part of a step before the physics: every layer counts the step of the
    slots that do not autoreset (``any_resetting``: whether any does), the drift writes
    their schedules' values (:func:`~robustlab.wrappers.plant.schedule_value` at
    ``t = (count − 1) · time_step`` s) into the plant's parameters (``drift_targets``, ``P``
    arrays of ``(N,)``; ``P = 0``: no drift), the action noise turns the actions into those the
    physics gets (``acting``: the arguments of
    :func:`~robustlab.wrappers.actuator.add_action_noise`, or None; before the drift where
    ``act_first``, its layer being above the drift's, so that it reads the ``force_max`` of the
    step before, as its own step would) and the pushes give this step's external force
    (``pushing``: the arguments of :func:`~robustlab.wrappers.disturbance.push_forces`, the
    env's external force and the array that receives it with the pushes added, N; or None).
    Those two layers are then done with this step's draws, and their slots that autoreset
    restart (keys, counts, pushes under way), as their own resets after the physics would. An
    absent stage passes None, which the compiler prunes, or empty arrays (noise, delay,
    drift). The actions reach it only inside ``acting``, as float64, and :func:`fused_step`
    checks discrete ones, so that another dtype of a policy's actions does not compile it
    again. Every loop is over ``range(N)`` with a select, not a branch, where a slot
    autoresets: LLVM compiles each to straight-line code."""
    n = resetting.shape[0]
    for elapsed in (drift_elapsed, noise_elapsed, delay_elapsed):
        if elapsed.shape[0] == n:
            count_step(elapsed, resetting, any_resetting)
    if acting is not None:
        count_step(acting[1], resetting, any_resetting)
        if act_first:
            add_action_noise(*acting)
    if pushing is not None:
        count_step(pushing[0][1], resetting, any_resetting)
    if drift_elapsed.shape[0] == n:
        for p in range(drift_kinds.shape[0]):
            kind, relative = drift_kinds[p], drift_relative[p]
            base, target = drift_base[p], drift_targets[p]
            # One loop per kind, each with its kind a constant: the compiler drops the other
            # kinds' branches from the loop and vectorises what is left.
            if kind == CONSTANT:
                drift_slots(CONSTANT, relative, drift_fields, p, drift_elapsed, drift_time_step,
                            resetting, any_resetting, base, target)  # fmt: skip
            elif kind == STEP:
                drift_slots(STEP, relative, drift_fields, p, drift_elapsed, drift_time_step,
                            resetting, any_resetting, base, target)  # fmt: skip
            elif kind == RAMP:
                drift_slots(RAMP, relative, drift_fields, p, drift_elapsed, drift_time_step,
                            resetting, any_resetting, base, target)  # fmt: skip
            else:
                drift_slots(SINE, relative, drift_fields, p, drift_elapsed, drift_time_step,
                            resetting, any_resetting, base, target)  # fmt: skip
    if acting is not None:
        if not act_first:
            add_action_noise(*acting)
        if any_resetting:
            restart_keys(resetting, acting[0], acting[1])
    if pushing is not None:
        arguments, external, applied = pushing
        live = arguments[2]
        for i in range(n):
            live[i] = not resetting[i]
        pushed = push_forces(*arguments)
        push = arguments[-1]
        for i in range(n):  # what the layer's own step sets, and puts back after the physics
            applied[i] = external[i] + push[i] if pushed else external[i]
        if any_resetting:  # the layer's reset (their push is already 0: they did not step)
            restart_keys(resetting, arguments[0], arguments[1])
            remaining = arguments[9]
            for i in range(n):
                if resetting[i]:
                    remaining[i] = 0


@compiled.compiled
def after_physics(
    resetting,
    any_resetting,
    every_slot,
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
    noise_words,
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
    kept,
    done,
    pending,
):
    """The layers' part of a step after the physics, on its float32 observations ``obs``
    (``every_slot``: an all-true mask; ``any_resetting``: whether any slot autoresets).

    In the slots that autoreset every layer's key moves one step along its chain and its step
    count restarts at 0, and the drift puts back the nominal parameters; ``drift_values``
    ``(P, N)`` receives the parameters in force. Then the observation stages run in the
    order of ``stages`` (innermost first), each writing its layer's observations into its
    own ``(N, D)`` array, one pass over the batch each: noise
    (:func:`~robustlab.wrappers.sensor.add_noise`; ``noise_out``: the noise added) and the
    delay line (:func:`~robustlab.wrappers.latency.delay_rows`: its ``(L, N, D)`` buffer
    written at ``delay_head``; ``delay_out``: the delay in force), whose autoreset slots then
    restart from their first observation. Last, the stack's observations are copied into
    ``kept`` (``(N, D)``), what its layers keep as their last ones, and the step's ``done``
    into each row of ``pending`` (``(layers, N)``), each layer's resets to come."""
    n = resetting.shape[0]
    dims = obs.shape[1]
    if drift_keys.shape[0] == n:
        if any_resetting:
            restart_keys(resetting, drift_keys, drift_elapsed)
        for p in range(drift_values.shape[0]):
            base, nominal, target = drift_base[p], drift_nominal[p], drift_targets[p]
            if any_resetting:
                for i in range(n):
                    if resetting[i]:
                        base[i] = nominal[i]
                        target[i] = base[i]
            for i in range(n):
                drift_values[p, i] = target[i]
    below = obs
    for s in range(stages.shape[0]):
        if stages[s] == NOISE:
            if any_resetting:
                restart_keys(resetting, noise_keys, noise_elapsed)
            add_noise(
                noise_keys, noise_elapsed, every_slot, True, noise_active, noise_std, below,
                noise_out, noise_obs, table, noise_words,
            )  # fmt: skip
            below = noise_obs
        else:
            delay_rows(
                delay_keys, delay_elapsed, delay_steps, delay_spread, delay_previous, delay_out,
                delay_fixed, delay_jittered, delay_buffer, delay_head, below, delay_obs,
            )  # fmt: skip
            if any_resetting:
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
    source, target = below.reshape(-1), kept.reshape(-1)
    for k in range(target.shape[0]):
        target[k] = source[k]
    for layer in range(pending.shape[0]):
        for i in range(n):
            pending[layer, i] = done[i]


@compiled.compiled
def fused_step(resetting, before, env_args, outputs, after):
    """One step of a fused stack in one call, ``resetting`` the slots that autoreset in it:
    :func:`before_physics` (its other arguments in ``before``),
    :func:`~robustlab.envs.compiled.vector_step` (``env_args``, ``outputs``),
    :func:`after_physics` (``after``). Returns ``vector_step``'s count of failed envs, or
    ``-1 - i`` for a bad discrete action ``i``, having changed nothing; and how many slots
    autoreset."""
    resets = count_set(resetting)
    any_resetting = resets > 0
    if env_args[2]:  # discrete actions: refuse a bad one before any layer has changed
        bad = first_bad_discrete(env_args[1])
        if bad >= 0:
            return -1 - bad, resets
    before_physics(resetting, any_resetting, *before)
    failed = vector_step(*env_args, *outputs)
    after_physics(resetting, any_resetting, *after)
    return failed, resets


# This module's compiled functions (COMPILED), their uncompiled source (PLAIN, each its
# ``py_func``) and kernels(): the one of the two the compiled switch selects now.
PLAIN, COMPILED, kernels = compiled.module_kernels(
    globals(), streams, compiled, sensor, latency, plant, actuator, disturbance
)


# --- the plan of a stack -------------------------------------------------------------------------

_NO_KEYS = np.zeros(0, dtype=np.uint64)
_NO_STEPS = np.zeros(0, dtype=np.int64)
_NOTHING = np.zeros(0)
_NO_TARGETS = (_NOTHING,)
"""The drift's parameters (base, nominal, in force) in a stack without drift: one empty array,
so that the compiled pass's tuple of parameters keeps its type."""
_NO_VALUES = np.zeros((0, 0))
"""The drift's values in a stack without drift (no parameters)."""


def _fusable(kernel: Any) -> bool:
    """Whether this kernel has a compiled stage here (see the module's docstring)."""
    if isinstance(kernel, GaussianObservationNoiseKernel | DelayObservationKernel):
        return kernel.view.observation_space.dtype == np.float32
    if isinstance(kernel, GaussianActionNoiseKernel):
        return (
            isinstance(kernel.view, BatchView)
            and kernel.in_newtons
            and kernel.view.action_space.shape == (1,)
            and kernel.dtype in (np.float32, np.float64)
        )
    if isinstance(kernel, PushCartKernel):
        return isinstance(kernel.view, BatchView)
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
    """The layers of a fusable stack (innermost first) on their batched cart-pole.

    What a step hands to the user (observations, rewards, dones, infos) is a fresh array each
    step, as the layers' own steps give; what stays inside the stack (the env's observations
    under an observation stage, a stage's output that a stage above reads, the copy of the
    stack's observations its layers keep) is written into arrays allocated once, here.
    """

    def __init__(self, env: CartPoleVectorEnv, layers: list[Any]):
        self.env = env
        self.layers = layers
        self.n = n = env.num_envs
        self.every_slot = np.ones(n, dtype=np.bool_)
        self.noise = self.delay = self.drift = self.actuator = self.pusher = None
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
            elif isinstance(kernel, GaussianActionNoiseKernel):
                self.actuator = layer
            elif isinstance(kernel, PushCartKernel):
                self.pusher = layer
            else:
                self.drift = layer
        self.stages = np.array(stages, dtype=np.int64)
        # The layers step outermost first: action noise above the drift reads force_max
        # before the drift writes this step's value.
        self.act_first = self.drift is None or (
            self.actuator is not None and layers.index(self.actuator) > layers.index(self.drift)
        )
        self._live = np.empty(n, dtype=np.bool_)
        """The slots that step, for the pushes (written in the compiled pass)."""
        self._applied = np.empty(n)
        """The external force the physics adds in a pushed step, N."""
        self.top = layers[-1]
        if self.drift is not None:
            kernel = self.drift.kernel
            names = kernel.names
            self.drift_names = names
            self.drift_kinds = np.array([kernel.kinds[name] for name in names], dtype=np.int64)
            self.drift_relative = np.array(
                [bool(kernel.schedules[name].relative) for name in names], dtype=np.bool_
            )
        else:
            self.drift_names = ()
        # The observations each layer returns, as an index into a step's (env's, noise's,
        # delay's): the stage at or below it (the env's when none); which of them the stack's.
        self.outputs_of = []
        last = ENV_OBS
        for layer in layers:
            if layer is self.noise:
                last = NOISE
            elif layer is self.delay:
                last = DELAY
            self.outputs_of.append(last)
        self.output = self.outputs_of[-1]
        dims = env.single_observation_space.shape[0]
        inner = [np.zeros((n, dims), np.float32) if i != self.output else None for i in range(3)]
        self._env_obs, self._noise_obs, self._delay_obs = inner
        """The observations that never leave the stack (the env's under an observation stage, a
        stage's that a stage above reads), one array each for every step; None: fresh each
        step (the stack's own, and a stage's observations that the stack has no such stage)."""
        self._kept = np.zeros((n, dims), dtype=np.float32)
        """The copy of the stack's observations that the layers returning them keep."""
        self._pending = np.zeros((len(layers), n), dtype=bool)
        """Each layer's ``_pending`` after a fused step (row ``l``: layer ``l``)."""
        self._not_ended = np.zeros((len(layers), n), dtype=bool)
        """Each layer's ``_ended_here`` after a fused step (no fusable layer ends episodes)."""
        stage_of = {id(self.noise): NOISE, id(self.delay): DELAY}
        self._records = [
            (layer, layer.kernel, layer.kernel.name, f"_{layer.kernel.name}",
             stage_of.get(id(layer)), returns, self._pending[index], self._not_ended[index])
            for index, (layer, returns) in enumerate(zip(layers, self.outputs_of, strict=True))
        ]  # fmt: skip
        """Per layer: itself, its kernel, its info's key and mask key, its observation stage
        (None: none), the observations it returns, and its rows of ``_pending`` and
        ``_not_ended`` (views made once: a step only hands them over)."""
        self._drift_kernel = None if self.drift is None else self.drift.kernel
        self._actuator_kernel = None if self.actuator is None else self.actuator.kernel
        from robustlab.wrappers.adapter import check_actions

        self._check_actions = check_actions
        self._action_space = env.single_action_space
        self._drift_masks = [f"_{name}" for name in self.drift_names]
        self._no_obs = np.zeros((0, dims), np.float32)
        """The observations of an absent stage."""
        self._bind()

    def _bind(self) -> None:
        """Bind the arguments of the compiled pass that stay the same arrays from one step to the
        next: each layer's keys, step counts and settings, the delay line, the drift's schedules
        and its base and nominal parameters, and the placeholders of absent stages. A reset gives
        each of its layers' kernels copies of their arrays (``adapter._detach``: what an earlier
        step returned stays as it was), their step counts among them, so :meth:`step` binds
        again when a layer's ``elapsed`` is no longer the array bound here. What a step replaces
        (the delay in force, the delay line's head, the env's parameters and external force)
        is read at every step."""
        self._watched = [(layer.kernel, layer.kernel.elapsed) for layer in self.layers]
        dims = self._kept.shape[1]
        if self.noise is not None:
            k = self.noise.kernel
            self._noise_in = (k.keys, k.elapsed, self.noise_active, k.std)
            self._noise_words = k.words
        else:
            self._noise_in = (_NO_KEYS, _NO_STEPS, _NO_STEPS, self._no_obs)
            self._noise_words = _NO_KEYS
        if self.delay is not None:
            k = self.delay.kernel
            fixed = -1 if k.fixed is None else int(k.fixed)
            self._delay_in = (k.keys, k.elapsed, k.line.buffer)
            self._delay_settings = (k.delay_steps, k.spread, fixed, bool(k.jittered))
        else:
            self._delay_in = (_NO_KEYS, _NO_STEPS, np.zeros((1, 0, dims), np.float32))
            self._delay_settings = (_NO_STEPS, _NO_KEYS, -1, False)
        if self.drift is not None:
            k, names = self.drift.kernel, self.drift_names
            base = tuple([k.base[name] for name in names])
            nominal = tuple([k.nominal[name] for name in names])
            self._drift_before = (k.elapsed, self.drift_kinds, self.drift_relative, k.packed, base)
            self._drift_after = (k.keys, k.elapsed, base, nominal)
            self._drift_time_step = k.time_step
        else:
            self._drift_before = (_NO_STEPS, _NO_STEPS, np.zeros(0, np.bool_),
                                  np.zeros((0, 4, 0)), _NO_TARGETS)  # fmt: skip
            self._drift_after = (_NO_KEYS, _NO_STEPS, _NO_TARGETS, _NO_TARGETS)
            self._drift_time_step = _NOTHING
        self._counts = (self._noise_in[1], self._delay_in[1])  # their step counts

    def _stale(self) -> bool:
        """Whether a reset has replaced a layer's arrays since :meth:`_bind`."""
        for kernel, elapsed in self._watched:
            if kernel.elapsed is not elapsed:
                return True
        return False

    def _actuator_arguments(self, a: np.ndarray) -> tuple | None:
        """The action noise's arguments (:func:`~robustlab.wrappers.actuator.add_action_noise`)
        for the checked ``(N,)`` actions ``a``; its output is what the physics gets. None
        without action noise."""
        if self.actuator is None:
            return None
        k, n = self.actuator.kernel, self.n
        noise, out = np.empty((n, 1), dtype=np.float32), np.empty((n, 1), dtype=k.out_dtype)
        commanded = np.asarray(a, dtype=np.float64).reshape(n, 1)
        return (k.keys, k.elapsed, commanded, k.std, self.env.params.force_max, k.quiet,
                k.round32, NORMAL_TABLE, noise, out)  # fmt: skip

    def _push_arguments(self) -> tuple | None:
        """The pushes' arguments (:func:`~robustlab.wrappers.disturbance.push_forces`), the
        env's external force and the array the pushed one goes into; None without pushes."""
        if self.pusher is None:
            return None
        k = self.pusher.kernel
        push = np.empty(self.n)  # a new array per step, as the layer's: infos are kept by users
        arguments = (k.keys, k.elapsed, self._live, k.threshold, k.start_steps, k.random_sign,
                     k.fixed_sign, k.duration, k.force, k.remaining, k.sign, push)  # fmt: skip
        return arguments, self.env.external_force, self._applied

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One step of the whole stack (what the outermost layer's ``step`` returns)."""
        env, n = self.env, self.n
        a = self._check_actions(actions, self._action_space, n).reshape(n)  # as checked_actions
        if self._stale():
            self._bind()
        resetting = env.pending_resets()
        outputs = env.step_outputs(self._env_obs)
        obs_shape = outputs[1].shape
        acting, pushing = self._actuator_arguments(a), self._push_arguments()
        env_args = env.step_arguments(
            a if acting is None else acting[-1].reshape(n),  # the noisy actions
            resetting,
            None if pushing is None else self._applied,
        )
        if self.drift is not None:
            params = env.params  # the env's arrays now: a user may have replaced them
            targets = tuple([getattr(params, name) for name in self.drift_names])
            values = np.empty((len(targets), n))
        else:
            targets, values = _NO_TARGETS, _NO_VALUES
        if self.noise is not None:
            noise_out = np.empty(obs_shape, dtype=np.float32)
            noise_obs = self._noise_obs
            if noise_obs is None:
                noise_obs = np.empty_like(noise_out)
        else:
            noise_out = noise_obs = self._no_obs
        if self.delay is not None:
            delay, line = self.delay.kernel, self.delay.kernel.line
            head = (line.head + 1) % line.length
            previous, delay_out = delay.delay, np.empty(n, dtype=np.int64)
            delay_obs = self._delay_obs
            if delay_obs is None:
                delay_obs = np.empty_like(outputs[1])
        else:
            head, previous, delay_out, delay_obs = 0, _NO_STEPS, _NO_STEPS, self._no_obs
        failed, resets = compiled.call(
            kernels().fused_step,
            resetting,
            (*self._drift_before, targets, self._drift_time_step, *self._counts,
             acting, self.act_first, pushing),
            env_args,
            outputs,
            (self.every_slot, outputs[1], *self._drift_after, targets, values, self.stages,
             *self._noise_in, noise_out, noise_obs, NORMAL_TABLE, self._noise_words,
             *self._delay_in, head, *self._delay_settings, previous, delay_out, delay_obs,
             self._kept, outputs[6], self._pending),
        )  # fmt: skip
        if failed < 0:  # nothing has changed
            raise bad_discrete_action(a[-1 - failed])
        any_resetting = resets > 0
        obs, reward, terminated, truncated, info = env.finish_step(
            a, outputs, failed, resetting, any_resetting, compiled.kernels()
        )
        if self.noise is not None:
            self.noise.kernel.noise = noise_out
        if self.delay is not None:
            line.head = head
            delay.delay = delay_out
        if acting is not None:
            self.actuator.kernel.noise = acting[-2]
        if pushing is not None:
            self.pusher.kernel.push = pushing[0][-1]
            self.pusher.kernel.saved = None
        self._record(info, values, (obs, noise_obs, delay_obs), resetting, resets)
        return (obs, noise_obs, delay_obs)[self.output], reward, terminated, truncated, info

    def _record(
        self,
        info: dict[str, Any],
        values: np.ndarray,
        observations: tuple[np.ndarray, np.ndarray, np.ndarray],
        resetting: np.ndarray,
        resets: int,
    ) -> None:
        """Every layer's info and the state its own step would leave (last observations, the
        drift's ``(P, N)`` values; the compiled pass has written their pending resets).
        ``observations``: the env's, the noise's and the delay's of this step; ``resets``: how
        many slots autoreset in it."""
        live = ~resetting if resets else self.top._all
        some_live = resets < self.n  # gymnasium leaves out a key that no slot has
        # noise and delay: every slot, stepped or reset
        recorded = self.every_slot.copy() if self.stages.shape[0] else None
        kept, output = self._kept, self.output
        for layer, kernel, key, mask_key, stage, returns, pending, not_ended in self._records:
            if stage is None:  # drift, action noise, pushes: the slots that stepped
                if kernel is self._drift_kernel:
                    kernel.values = {name: values[p] for p, name in enumerate(self.drift_names)}
                    kernel.invalid = kernel._no_failure
                    if some_live:
                        masks = dict.fromkeys(self._drift_masks, live)
                        info[key], info[mask_key] = {**kernel.values, **masks}, live
                elif some_live:
                    info[key] = kernel.noise if kernel is self._actuator_kernel else kernel.push
                    info[mask_key] = live
            else:
                info[key] = kernel.noise if stage == NOISE else kernel.delay
                info[mask_key] = recorded
            layer._pending = pending
            layer._ended_here = not_ended
            layer._last_obs = kept if returns == output else observations[returns]
