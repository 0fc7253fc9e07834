"""The cart-pole's maths, written once as scalar functions and batch loops, compiled by numba.

Every function here is plain Python that numba compiles (``cache=True``: the machine code is kept
on disk beside this module, so only the first import on a machine pays the compile). The same
source also runs uncompiled: :func:`plain_twins` rebinds a module's compiled functions to their
``py_func`` (calls between them included), which is the reference the tests compare against,
and ``ROBUSTLAB_COMPILED=0`` in the environment makes the envs run it (for debugging with
``pdb`` or prints; much slower). Nothing here starts threads: the loops are serial
(no ``parallel=True``), so a process uses the one core it is given.

With both frictions at zero every operation is gymnasium's ``CartPole-v1`` step, in its order;
``math.sin``/``math.cos`` are the C library's, the functions numpy calls on this platform.
"""

from __future__ import annotations

import hashlib
import math
import os
import sys
import types
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

from robustlab import streams
from robustlab.streams import GOLDEN, splitmix, unit_at

ENV_VARIABLE = "ROBUSTLAB_COMPILED"
"""Set to ``0`` (or ``false``, ``no``, ``off``) to run the uncompiled source instead."""

FLOAT32_MAX = float(np.finfo(np.float32).max)
"""The largest magnitude a component may reach and still be observed (observations are float32):
a state finite in float64 but beyond this is treated as non-finite."""

RESET_BOUND = 0.05
"""Initial states are uniform in ±this, in the state's units (m, m/s, rad, rad/s)."""

NONE, NON_FINITE, ANGLE, POSITION = 0, 1, 2, 3
"""Failure codes (indices into :data:`robustlab.envs.dynamics.FAILURE_NAMES`)."""


def compiled(function: Callable) -> Any:
    """numba's ``njit`` as robustlab uses it: cached on disk, serial, numpy's error model
    (a division by zero gives inf or NaN, as numpy arrays do, instead of raising)."""
    return numba.njit(cache=True, error_model="numpy")(function)


def inlined(function: Callable) -> Any:
    """:func:`compiled`, and inlined by numba into every compiled caller (``inline="always"``):
    a function called once per slot inside a loop pays neither a call nor the reference counts
    of its array arguments (without it, about 80 ns a call here). From Python it runs compiled."""
    return numba.njit(cache=True, error_model="numpy", inline="always")(function)


def refresh_caches(namespace: dict[str, Any], *dependencies: types.ModuleType) -> None:
    """Drop a module's cached machine code when a module it calls into has changed.

    numba keys its disk cache on each function's own bytecode and its own file, not on the
    compiled functions it calls from other modules: after an edit of, say,
    :mod:`robustlab.streams`, a caller's cached code would still hold the old draws. This keeps
    a hash of the ``dependencies``' sources beside the module's cache and empties the cache
    index of each of the module's compiled functions when the hash changes (call it at the
    end of the module, before any of its functions runs).
    """
    own = [
        v
        for v in namespace.values()
        if isinstance(v, numba.core.registry.CPUDispatcher)
        and v.py_func.__module__ == namespace["__name__"]
    ]
    caches = [d._cache for d in own if getattr(d, "_cache", None) is not None]
    if not caches or not hasattr(caches[0], "cache_path"):
        return
    digest = hashlib.sha256()
    for module in dependencies:
        with open(module.__file__, "rb") as source:
            digest.update(source.read())
    stamp = os.path.join(caches[0].cache_path, f"{namespace['__name__']}.dependencies")
    try:
        with open(stamp) as f:
            if f.read() == digest.hexdigest():
                return
    except OSError:
        pass
    for cache in caches:
        cache.flush()
    try:
        with open(stamp, "w") as f:
            f.write(digest.hexdigest())
    except OSError:  # a read-only cache: numba then compiles in memory
        pass


def plain_twins(namespace: dict[str, Any]) -> types.SimpleNamespace:
    """The uncompiled twins of the compiled functions of a module (pass its ``globals()``).

    Each twin runs its function's own source (``py_func``) in a copy of the module's namespace
    where every compiled function is replaced by its twin, so a loop's calls into the scalar
    maths are uncompiled too. A compiled function imported from another module is replaced by
    that module's own twin (its ``PLAIN`` namespace, as :mod:`robustlab.streams` has).
    Returns the twins by name.
    """
    twins: dict[str, Any] = {}
    scope = dict(namespace)
    for name, value in namespace.items():
        if isinstance(value, numba.core.registry.CPUDispatcher):
            f = value.py_func
            if f.__module__ != namespace.get("__name__"):
                twins[name] = getattr(sys.modules[f.__module__].PLAIN, f.__name__)
                continue
            twins[name] = types.FunctionType(
                f.__code__, scope, f.__name__, f.__defaults__, f.__closure__
            )
    scope.update(twins)
    return types.SimpleNamespace(**twins)


def module_kernels(
    namespace: dict[str, Any], *dependencies: types.ModuleType
) -> tuple[types.SimpleNamespace, types.SimpleNamespace, Callable[[], types.SimpleNamespace]]:
    """A module's compiled functions as it publishes them: ``(PLAIN, COMPILED, kernels)``.

    Call it at the end of the module (pass its ``globals()`` and the modules its compiled
    functions call into), before any of its functions runs: it refreshes the module's disk
    cache against ``dependencies`` (:func:`refresh_caches`), builds the uncompiled twins
    (:func:`plain_twins`) and the compiled functions by name, and gives ``kernels()``, which
    returns the compiled ones, or the twins where this module's switch is set to the
    uncompiled source (:func:`use_compiled`).
    """
    refresh_caches(namespace, *dependencies)
    plain = plain_twins(namespace)
    fast = types.SimpleNamespace(**{name: namespace[name] for name in vars(plain)})

    def kernels() -> types.SimpleNamespace:
        return fast if is_compiled() else plain

    return plain, fast, kernels


def enabled_by_environment() -> bool:
    """Whether ``ROBUSTLAB_COMPILED`` leaves the compiled path on (the default)."""
    value = os.environ.get(ENV_VARIABLE, "1").strip().lower()
    return value not in ("0", "false", "no", "off")


# --- the scalar maths ----------------------------------------------------------------------------


@compiled
def sin_cos(theta):
    """``(sin θ, cos θ)``; NaN for a non-finite angle (plain Python's ``math`` would raise)."""
    if math.isfinite(theta):
        return math.sin(theta), math.cos(theta)
    return math.nan, math.nan


@compiled
def accelerations(
    x_dot,
    sintheta,
    costheta,
    theta_dot,
    force,
    gravity,
    cart_mass,
    pole_mass,
    pole_half_length,
    cart_friction,
    pole_friction,
):
    """Cart acceleration (m/s²) and pole angular acceleration (rad/s²) of one plant.

    Units as :class:`~robustlab.envs.params.CartPoleParams`; ``force`` in N on the cart;
    ``sintheta``, ``costheta`` of the pole angle (:func:`sin_cos`: the loops take them in a pass
    of their own, which leaves the arithmetic free of calls, so the compiler can use SIMD).
    """
    total_mass = pole_mass + cart_mass
    polemass_length = pole_mass * pole_half_length
    # temp = (force + m l θ̇² sin θ − cart_friction ẋ) / total_mass, in gymnasium's order. A zero
    # friction term is skipped, not subtracted: 0 · inf would turn an infinite rate into NaN.
    temp = polemass_length * (theta_dot * theta_dot) * sintheta + force
    if cart_friction != 0.0:
        temp = temp - cart_friction * x_dot
    temp = temp / total_mass
    # θ̈ = (g sin θ − cos θ · temp − pole_friction θ̇ / (m l)) / (l (4/3 − m cos² θ / total_mass))
    numerator = gravity * sintheta - costheta * temp
    if pole_friction != 0.0:
        numerator = numerator - pole_friction * theta_dot / polemass_length
    thetaacc = numerator / (
        pole_half_length * (4.0 / 3.0 - pole_mass * (costheta * costheta) / total_mass)
    )
    xacc = temp - polemass_length * thetaacc * costheta / total_mass
    return xacc, thetaacc


@compiled
def euler_step(
    x,
    x_dot,
    theta,
    sintheta,
    costheta,
    theta_dot,
    force,
    gravity,
    cart_mass,
    pole_mass,
    pole_half_length,
    time_step,
    cart_friction,
    pole_friction,
):
    """One explicit Euler step of ``time_step`` s: the next ``(x, ẋ, θ, θ̇)``."""
    xacc, thetaacc = accelerations(
        x_dot,
        sintheta,
        costheta,
        theta_dot,
        force,
        gravity,
        cart_mass,
        pole_mass,
        pole_half_length,
        cart_friction,
        pole_friction,
    )
    return (
        x + time_step * x_dot,
        x_dot + time_step * xacc,
        theta + time_step * theta_dot,
        theta_dot + time_step * thetaacc,
    )


@compiled
def failure_code(x, x_dot, theta, theta_dot, position_limit, angle_limit):
    """0 inside the limits; else why not: 1 a component is NaN, infinite or beyond
    :data:`FLOAT32_MAX`, 2 the angle, 3 the position (written so that NaN is outside)."""
    if not (
        abs(x) <= FLOAT32_MAX
        and abs(x_dot) <= FLOAT32_MAX
        and abs(theta) <= FLOAT32_MAX
        and abs(theta_dot) <= FLOAT32_MAX
    ):
        return NON_FINITE
    if not (abs(theta) <= angle_limit):
        return ANGLE
    if not (abs(x) <= position_limit):
        return POSITION
    return NONE


@compiled
def observed(value):
    """A state component as the float32 the agent reads; 0 where float32 cannot hold it."""
    reading = np.float32(value)
    if math.isfinite(reading):
        return reading
    return np.float32(0.0)


@compiled
def action_force(action, discrete, force_max):
    """The actuator's force, N: a continuous action clipped to [-1, 1] times ``force_max``
    (NaN stays NaN), or ±``force_max`` for discrete action 1 / 0."""
    if discrete:
        return force_max if action == 1 else -force_max
    a = np.float64(action)
    if a < -1.0:
        a = -1.0
    elif a > 1.0:
        a = 1.0
    return a * force_max


@compiled
def initial_value(key, j):
    """Component ``j`` (0-3) of the initial state drawn from episode key ``key``: uniform in
    ±:data:`RESET_BOUND`, from output ``j + 1`` of the key's stream."""
    return unit_at(key, np.uint64(j + 1)) * (2 * RESET_BOUND) - RESET_BOUND


# --- loops over a batch --------------------------------------------------------------------------


@compiled
def accelerations_batch(
    state, force, gravity, cart_mass, pole_mass, pole_half_length, cart_friction, pole_friction
):
    """:func:`accelerations` of ``(N, 4)`` states: two ``(N,)`` arrays."""
    n = state.shape[0]
    xacc = np.empty(n)
    thetaacc = np.empty(n)
    for i in range(n):
        sintheta, costheta = sin_cos(state[i, 2])
        xacc[i], thetaacc[i] = accelerations(
            state[i, 1],
            sintheta,
            costheta,
            state[i, 3],
            force[i],
            gravity[i],
            cart_mass[i],
            pole_mass[i],
            pole_half_length[i],
            cart_friction[i],
            pole_friction[i],
        )
    return xacc, thetaacc


@compiled
def step_rows(
    rows,
    force,
    gravity,
    cart_mass,
    pole_mass,
    pole_half_length,
    time_step,
    cart_friction,
    pole_friction,
    out,
):
    """:func:`euler_step` of states laid out as ``(4, N)`` rows, written into ``out``."""
    n = rows.shape[1]
    sines, cosines = np.empty(n), np.empty(n)
    for i in range(n):
        sines[i], cosines[i] = sin_cos(rows[2, i])
    for i in range(n):
        out[0, i], out[1, i], out[2, i], out[3, i] = euler_step(
            rows[0, i],
            rows[1, i],
            rows[2, i],
            sines[i],
            cosines[i],
            rows[3, i],
            force[i],
            gravity[i],
            cart_mass[i],
            pole_mass[i],
            pole_half_length[i],
            time_step[i],
            cart_friction[i],
            pole_friction[i],
        )


@compiled
def failure_codes(rows, position_limit, angle_limit, codes):
    """:func:`failure_code` of ``(4, N)`` rows into the int8 ``codes``; returns how many fail."""
    failed = 0
    for i in range(rows.shape[1]):
        code = failure_code(rows[0, i], rows[1, i], rows[2, i], rows[3, i],
                            position_limit[i], angle_limit[i])  # fmt: skip
        codes[i] = code
        if code != NONE:
            failed += 1
    return failed


@compiled
def observe_rows(rows, obs):
    """:func:`observed` of ``(4, N)`` rows into the ``(N, 4)`` float32 ``obs``."""
    for i in range(rows.shape[1]):
        for j in range(4):
            obs[i, j] = observed(rows[j, i])


@compiled
def action_forces(actions, discrete, force_max, out):
    """:func:`action_force` of N actions into ``out`` (N)."""
    for i in range(actions.shape[0]):
        out[i] = action_force(actions[i], discrete, force_max[i])


@compiled
def initial_states_into(keys, out):
    """:func:`initial_value` of every key into ``out`` ``(N, 4)``."""
    for i in range(keys.shape[0]):
        for j in range(4):
            out[i, j] = initial_value(keys[i], j)


@compiled
def first_bad_discrete(actions):
    """Index of the first discrete action that is neither 0 nor 1, or -1."""
    for i in range(actions.shape[0]):
        if not (actions[i] == 0 or actions[i] == 1):
            return i
    return -1


@compiled
def vector_step(
    rows,
    actions,
    discrete,
    external_force,
    gravity,
    cart_mass,
    pole_mass,
    pole_half_length,
    force_max,
    time_step,
    cart_friction,
    pole_friction,
    position_limit,
    angle_limit,
    resetting,
    episode_keys,
    elapsed,
    max_episode_steps,
    out_rows,
    obs,
    force,
    reward,
    terminated,
    truncated,
    done,
    codes,
):
    """One step of the batched cart-pole, in one compiled call over its N plants.

    Per env: the actuator's force from its action (plus ``external_force``), the Euler step
    into ``out_rows`` (``(4, N)``), the failure code, the float32 observation, reward 1, the
    step count and ``done`` (terminated or truncated). An env in ``resetting`` (NEXT_STEP's
    autoreset) instead moves its ``episode_keys`` entry one step along its chain and starts
    from the initial state of the new key (:func:`initial_value`), with force 0, reward 0 and
    count 0. Returns how many envs fail;
    for discrete actions that are not all 0 or 1, ``-1 - i`` with ``i`` the first bad one,
    having changed nothing.
    """
    n = rows.shape[1]
    if discrete:
        bad = first_bad_discrete(actions)
        if bad >= 0:
            return -1 - bad
    sines, cosines = np.empty(n), np.empty(n)
    for i in range(n):
        sines[i], cosines[i] = sin_cos(rows[2, i])
    for i in range(n):
        f = action_force(actions[i], discrete, force_max[i])
        force[i] = f
        push = external_force[i]
        if push != 0.0:
            f = f + push
        out_rows[0, i], out_rows[1, i], out_rows[2, i], out_rows[3, i] = euler_step(
            rows[0, i],
            rows[1, i],
            rows[2, i],
            sines[i],
            cosines[i],
            rows[3, i],
            f,
            gravity[i],
            cart_mass[i],
            pole_mass[i],
            pole_half_length[i],
            time_step[i],
            cart_friction[i],
            pole_friction[i],
        )
    failed = 0
    for i in range(n):
        if resetting[i]:
            key = splitmix(episode_keys[i] + GOLDEN)
            episode_keys[i] = key
            for j in range(4):
                out_rows[j, i] = initial_value(key, j)
            force[i] = 0.0
            reward[i] = 0.0
            elapsed[i] = 0
            terminated[i] = False
            truncated[i] = False
            done[i] = False
            codes[i] = NONE
        else:
            code = failure_code(out_rows[0, i], out_rows[1, i], out_rows[2, i], out_rows[3, i],
                                position_limit[i], angle_limit[i])  # fmt: skip
            codes[i] = code
            terminated[i] = code != NONE
            if code != NONE:
                failed += 1
            reward[i] = 1.0
            elapsed[i] += 1
            truncated[i] = elapsed[i] >= max_episode_steps
            done[i] = terminated[i] or truncated[i]
        for j in range(4):
            obs[i, j] = observed(out_rows[j, i])
    return failed


@compiled
def failure_names(codes, table, out):
    """The failure names of ``codes`` as the words of a unicode array: row ``i`` of ``out``
    (``(N, width)``, zeros: the empty name) becomes row ``codes[i]`` of ``table``
    (``(4, width)``) where that code is not 0."""
    for i in range(codes.shape[0]):
        code = codes[i]
        if code != NONE:
            for j in range(table.shape[1]):
                out[i, j] = table[code, j]


refresh_caches(globals(), streams)
PLAIN = plain_twins(globals())
"""The same functions, uncompiled (each runs its ``py_func``)."""
COMPILED = types.SimpleNamespace(**{name: globals()[name] for name in vars(PLAIN)})
"""The compiled functions by name."""

_active = {"compiled": enabled_by_environment()}


def call(kernel: Any, *args: Any) -> Any:
    """``kernel(*args)``; the uncompiled source runs with numpy's floating-point warnings off
    (numpy scalars warn on overflow and NaN, where compiled code and numpy arrays are silent)."""
    if isinstance(kernel, numba.core.registry.CPUDispatcher):
        return kernel(*args)
    with np.errstate(all="ignore"):
        return kernel(*args)


def use_compiled(on: bool) -> None:
    """Run the envs on the compiled path (True) or on the uncompiled source (False)."""
    _active["compiled"] = bool(on)


def is_compiled() -> bool:
    """Whether the envs run the compiled path now."""
    return _active["compiled"]


def kernels() -> types.SimpleNamespace:
    """The functions the envs call now: :data:`COMPILED`, or :data:`PLAIN` after
    ``use_compiled(False)`` or with ``ROBUSTLAB_COMPILED=0``."""
    return COMPILED if _active["compiled"] else PLAIN
