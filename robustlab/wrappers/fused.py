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
The Python around the compiled call is kept small: whether any slot autoresets is counted in
the compiled pass, and the arrays that never leave the stack (the env's observations under an
observation stage, a stage's output read by the stage above, the layers' pending resets and
kept observations) are allocated once per stack, not per step; what the user receives is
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
    actions,
    discrete,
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
    drift). Returns ``-1 - i`` for a bad discrete action ``i``, having changed nothing, else 0.
    Every loop is over ``range(N)`` with a select, not a branch, where a slot autoresets: LLVM
    compiles each to straight-line code."""
    if discrete:
        bad = first_bad_discrete(actions)
        if bad >= 0:
            return -1 - bad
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
    return 0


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
    ``-1 - i`` for a bad discrete action ``i``, having changed nothing; and whether any slot
    autoresets."""
    any_resetting = count_set(resetting) > 0
    bad = before_physics(resetting, any_resetting, *before)
    if bad < 0:
        return bad, any_resetting
    failed = vector_step(*env_args, *outputs)
    after_physics(resetting, any_resetting, *after)
    return failed, any_resetting


# This module's compiled functions (COMPILED), their uncompiled source (PLAIN, each its
# ``py_func``) and kernels(): the one of the two the compiled switch selects now.
PLAIN, COMPILED, kernels = compiled.module_kernels(
    globals(), streams, compiled, sensor, latency, plant, actuator, disturbance
)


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
        self.output = self.outputs_of[-1]
        dims = env.single_observation_space.shape[0]
        inner = {which for which in (None, "noise", "delay") if which != self.output}
        self._inner = {which: np.zeros((n, dims), dtype=np.float32) for which in inner}
        """The outputs that never leave the stack, one array each for every step."""
        self._kept = np.zeros((n, dims), dtype=np.float32)
        """The copy of the stack's observations that the layers returning them keep."""
        self._pending = np.zeros((len(layers), n), dtype=bool)
        """Each layer's ``_pending`` after a fused step (row ``l``: layer ``l``)."""
        self._not_ended = np.zeros((len(layers), n), dtype=bool)
        """Each layer's ``_ended_here`` after a fused step (no fusable layer ends episodes)."""
        self._records = [
            (layer, layer.kernel.name, f"_{layer.kernel.name}", which, self._pending[index],
             self._not_ended[index]) for index, (layer, which) in
            enumerate(zip(layers, self.outputs_of, strict=True))
        ]  # fmt: skip
        """Per layer: itself, its info's key and mask key, the output it returns, and its rows
        of ``_pending`` and ``_not_ended`` (views made once: a step only hands them over)."""
        from robustlab.wrappers.adapter import check_actions

        self._check_actions = check_actions
        self._action_space = env.single_action_space
        self._env_obs = self._inner.get(None)
        """The env's observations where a stage reads them, else None (fresh each step)."""
        if self.drift is not None:
            self._drift_masks = [f"_{name}" for name in self.drift_names]
        self._no_noise = (_NO_KEYS, _NO_STEPS, _NO_STEPS, *[np.zeros((0, dims), np.float32)] * 3)
        line = np.zeros((1, 0, dims), dtype=np.float32)
        self._no_delay = (_NO_KEYS, _NO_STEPS, line, 0, _NO_STEPS, _NO_KEYS, -1, False,
                          _NO_STEPS, _NO_STEPS, line[0])  # fmt: skip

    def _drift_arguments(self) -> tuple:
        """The drift's arrays, in :func:`after_physics`'s order, and this step's values."""
        if self.drift is None:
            return _NO_DRIFT
        drift, names, params = self.drift.kernel, self.drift_names, self.env.params
        base = tuple([drift.base[name] for name in names])
        nominal = tuple([drift.nominal[name] for name in names])
        targets = tuple([getattr(params, name) for name in names])
        return (drift.keys, drift.elapsed, self.drift_kinds, self.drift_relative,
                self.drift_fields, base, nominal, targets, drift.time_step,
                np.empty((len(names), self.n)))  # fmt: skip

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
        env, n, inner = self.env, self.n, self._inner
        a = self._check_actions(actions, self._action_space, n).reshape(n)  # as checked_actions
        resetting = env.pending_resets()
        outputs = env.step_outputs(self._env_obs)
        acting, pushing = self._actuator_arguments(a), self._push_arguments()
        env_args = env.step_arguments(
            a if acting is None else acting[-1].reshape(n),  # the noisy actions
            resetting,
            None if pushing is None else self._applied,
        )
        physics, stages = compiled.kernels(), kernels()
        obs_shape = outputs[1].shape

        drift_args = self._drift_arguments()
        if self.noise is not None:
            noise = self.noise.kernel
            noise_out = np.empty(obs_shape, dtype=np.float32)
            noise_obs = inner["noise"] if "noise" in inner else np.empty_like(noise_out)
            noise_args = (noise.keys, noise.elapsed, self.noise_active, noise.std, noise_out,
                          noise_obs, NORMAL_TABLE, noise.words)  # fmt: skip
        else:
            noise_args = (*self._no_noise, NORMAL_TABLE, _NO_KEYS)
        if self.delay is not None:
            delay = self.delay.kernel
            line = delay.line
            head = (line.head + 1) % line.length
            delay_out = np.empty(n, dtype=np.int64)
            delay_obs = inner["delay"] if "delay" in inner else np.empty(obs_shape, np.float32)
            delay_args = (delay.keys, delay.elapsed, line.buffer, head, delay.delay_steps,
                          delay.spread, -1 if delay.fixed is None else int(delay.fixed),
                          bool(delay.jittered), delay.delay, delay_out, delay_obs)  # fmt: skip
        else:
            delay_args = self._no_delay
        d_keys, d_elapsed, kinds, relative, fields, base, nominal, targets, d_step, values = (
            drift_args
        )
        failed, any_resetting = compiled.call(
            stages.fused_step,
            resetting,
            (a, env_args[2], d_elapsed, kinds, relative, fields, base, targets, d_step,
             noise_args[1], delay_args[1], acting, self.act_first, pushing),
            env_args,
            outputs,
            (self.every_slot, outputs[1], d_keys, d_elapsed, base,
             nominal, targets, values, self.stages, *noise_args, *delay_args, self._kept,
             outputs[6], self._pending),
        )  # fmt: skip
        if failed < 0:  # nothing has changed
            raise bad_discrete_action(a[-1 - failed])
        obs, reward, terminated, truncated, info = env.finish_step(
            a, outputs, failed, resetting, any_resetting, physics
        )
        results = {None: obs}
        if self.noise is not None:
            noise.noise = noise_out
            results["noise"] = noise_obs
        if self.delay is not None:
            line.head = head
            delay.delay = delay_out
            results["delay"] = delay_obs
        if acting is not None:
            self.actuator.kernel.noise = acting[-2]
        if pushing is not None:
            self.pusher.kernel.push = pushing[0][-1]
            self.pusher.kernel.saved = None
        self._record(info, drift_args, results, resetting, any_resetting)
        return results[self.output], reward, terminated, truncated, info

    def _record(
        self,
        info: dict[str, Any],
        drift_args: tuple,
        results: dict[str | None, np.ndarray],
        resetting: np.ndarray,
        any_resetting: bool,
    ) -> None:
        """Every layer's info and the state its own step would leave (last observations, the
        drift's values; the compiled pass has written their pending resets)."""
        live = ~resetting if any_resetting else self.top._all
        recorded = None  # noise and delay: every slot, stepped or reset
        for layer, key, mask_key, which, pending, not_ended in self._records:
            if layer is self.drift:
                drift, values = layer.kernel, drift_args[-1]
                drift.values = {name: values[p] for p, name in enumerate(self.drift_names)}
                drift.invalid = drift._no_failure
                if not any_resetting or live.any():
                    masks = dict.fromkeys(self._drift_masks, live)
                    info[key], info[mask_key] = {**drift.values, **masks}, live
            elif layer is self.actuator or layer is self.pusher:
                if not any_resetting or live.any():  # the slots that stepped
                    kernel = layer.kernel
                    info[key] = kernel.noise if layer is self.actuator else kernel.push
                    info[mask_key] = live
            else:
                if recorded is None:
                    recorded = self.every_slot.copy()
                kernel = layer.kernel
                info[key] = kernel.noise if layer is self.noise else kernel.delay
                info[mask_key] = recorded
            layer._pending = pending
            layer._ended_here = not_ended
            layer._last_obs = self._kept if which == self.output else results[which]
