"""Latency: dead time in the loop, on the observation path and on the action path.

A delay is given in control steps (``steps``) or in seconds (``seconds``), converted with the
env's control step when the wrapper is built: a time that is not a whole number of steps is an
error, never rounded. An optional random jitter adds up to ``jitter`` steps (or
``jitter_seconds``), but what is delivered never gets older than what was delivered the step
before (a FIFO never reorders). No sample is ever older than the episode, so a delay line holds
``min(steps + jitter, episode length) + 1`` samples per slot. Delays in ``info`` are in steps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorEnv
from pydantic import Field, model_validator

from robustlab import streams
from robustlab.envs import compiled
from robustlab.streams import bits32_at
from robustlab.wrappers.config import PerturbationConfig, PerturbationError
from robustlab.wrappers.horizon import HorizonIssue, control_step, warn_beyond_episode
from robustlab.wrappers.kernel import (
    BoolArray,
    EnvView,
    Kernel,
    StepBatch,
    require_box,
    rows,
)

WHOLE_STEP_TOLERANCE = 1e-9
"""Relative tolerance of "a whole number of steps": 0.06 s / 0.02 s is 2.9999999999999996 in
binary floating point, and is 3 steps; 0.03 s / 0.02 s = 1.5 is not a number of steps."""

_UNITS = (("steps", "seconds"), ("jitter", "jitter_seconds"))
"""Each quantity of a delay as (in steps, in seconds): at most one of the two is given."""


class StepConversionError(ValueError):
    """A time in seconds that is not a whole number of the env's control steps, or an env
    without a control step; ``field`` is the argument, ``message`` what is wrong with it."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


def _steps_text(n: int, time_step: float) -> str:
    return f"{n * time_step:g} s ({n} step{'' if n == 1 else 's'})"


def whole_steps(field: str, seconds: float, time_step: float) -> int:
    """``seconds`` as a whole number of control steps of ``time_step`` s.

    Raises :class:`StepConversionError` naming ``field``, the value, the step and the nearest
    whole-step values where it is not one (within :data:`WHOLE_STEP_TOLERANCE`): no rounding.

    >>> whole_steps("seconds", 0.06, 0.02)
    3
    >>> try:
    ...     whole_steps("seconds", 0.03, 0.02)
    ... except StepConversionError as error:
    ...     print(error.message)  # doctest: +NORMALIZE_WHITESPACE
    0.03 s is not a whole number of control steps of 0.02 s (1.5 steps); expected a multiple
    of 0.02 s, such as 0.02 s (1 step) or 0.04 s (2 steps)
    """
    ratio = seconds / time_step
    nearest = round(ratio)
    if abs(ratio - nearest) <= WHOLE_STEP_TOLERANCE * max(1.0, abs(ratio)):
        return int(nearest)
    below, above = math.floor(ratio), math.ceil(ratio)
    raise StepConversionError(
        field,
        f"{seconds:g} s is not a whole number of control steps of {time_step:g} s "
        f"({ratio:.10g} steps); expected a multiple of {time_step:g} s, such as "
        f"{_steps_text(below, time_step)} or {_steps_text(above, time_step)}",
    )


class DelayConfig(PerturbationConfig):
    """Arguments of ``obs_delay`` and ``action_delay``.

    The delay is ``steps`` or ``seconds`` (not both; neither: no delay), the jitter ``jitter``
    or ``jitter_seconds``. Seconds become steps with the env's control step when the wrapper is
    built (:meth:`in_steps`): the cart-pole's ``time_step`` (0.02 s), gymnasium's
    ``unwrapped.dt`` for other envs.
    """

    steps: int | None = Field(None, ge=0)
    """Delay, control steps (one step is 0.02 s on the cart-pole); or give ``seconds``
    (neither: no delay)."""
    seconds: float | None = Field(None, ge=0.0)
    """Delay, s; a whole number of the env's control steps (0.06 is 3 steps of 0.02 s, 0.03 an
    error): it is never rounded."""
    jitter: int | None = Field(None, ge=0)
    """Maximum extra delay, steps: each step adds a uniform random 0…jitter, except that the
    delivered sample never gets older than the one delivered before; or give
    ``jitter_seconds`` (neither: no jitter)."""
    jitter_seconds: float | None = Field(None, ge=0.0)
    """Maximum extra delay, s; a whole number of control steps, like ``seconds``."""

    @model_validator(mode="after")
    def _one_unit_each(self) -> DelayConfig:
        for in_steps, in_seconds in _UNITS:
            steps, seconds = getattr(self, in_steps), getattr(self, in_seconds)
            if steps is not None and seconds is not None:
                raise ValueError(
                    f"give {in_steps} or {in_seconds}, not both "
                    f"(got {in_steps} = {steps}, {in_seconds} = {seconds:g})"
                )
        return self

    def is_identity(self) -> bool:
        return not (self.steps or self.seconds or self.jitter or self.jitter_seconds)

    def uses_seconds(self) -> bool:
        """A delay or jitter is given in seconds (and is not zero)."""
        return bool(self.seconds or self.jitter_seconds)

    def in_steps(self, time_step: float | None, env_name: str = "this env") -> tuple[int, int]:
        """``(delay, jitter)`` in control steps of ``time_step`` s.

        Raises :class:`StepConversionError` for a time in seconds that is not a whole number of
        steps, or for one given where the env has no control step (``time_step`` None; a zero
        time needs none).
        """
        out = []
        for in_steps, in_seconds in _UNITS:
            steps, seconds = getattr(self, in_steps), getattr(self, in_seconds)
            if steps is not None:
                out.append(steps)
            elif not seconds:
                out.append(0)
            elif time_step is None:
                raise StepConversionError(
                    in_seconds,
                    "a time in seconds needs the env's control step (the cart-pole's "
                    f"time_step, or gymnasium's unwrapped.dt), and {env_name} has neither; "
                    f"give {in_steps} instead",
                )
            else:
                out.append(whole_steps(in_seconds, seconds, time_step))
        return out[0], out[1]

    def horizon_issues(self, episode_steps: int, time_step: float | None) -> list[HorizonIssue]:
        """A time in seconds that is not a whole number of steps of ``time_step`` is an error,
        and so is a delay longer than the episode (``steps + jitter > episode_steps``): the
        agent (or the plant) would never receive anything newer than the first sample. Without
        a known ``time_step``, times in seconds are checked when the wrapper is built."""
        if time_step is None and self.uses_seconds():
            return []
        try:
            steps, jitter = self.in_steps(time_step)
        except StepConversionError as error:
            return [HorizonIssue(error.field, error.message, error=True)]
        longest = steps + jitter
        if longest <= episode_steps:
            return []
        field = (
            _field_name(self, 0)
            if not jitter
            else f"{_field_name(self, 0)} + {_field_name(self, 1)}"
        )
        return [
            HorizonIssue(
                field,
                f"a delay of {longest} steps is longer than the episode "
                f"({episode_steps} steps); expected at most {episode_steps}",
                error=True,
            )
        ]


def _field_name(config: DelayConfig, which: int) -> str:
    in_steps, in_seconds = _UNITS[which]
    return in_seconds if getattr(config, in_seconds) is not None else in_steps


def resolve_delays(
    name: str, configs: Sequence[DelayConfig], env: gym.Env | VectorEnv
) -> list[tuple[int, int]]:
    """``(delay, jitter)`` in steps of each config on ``env`` (raises
    :class:`~robustlab.wrappers.config.PerturbationError` naming perturbation ``name``)."""
    try:
        time_step = control_step(env)
    except ValueError as error:
        if any(c.uses_seconds() for c in configs):
            raise PerturbationError(f"{name}: {error}") from None
        time_step = None
    env_name = type(env.unwrapped).__name__
    try:
        return [c.in_steps(time_step, env_name) for c in configs]
    except StepConversionError as error:
        raise PerturbationError(f"{name}: {error}") from None


@compiled.compiled
def delay_rows(
    keys, elapsed, steps, spread, previous, delay, fixed, jittered, buffer, head, below, out
):
    """One step of the delay of every slot ``i``: store ``below[i]`` at row ``head`` of the
    ``(L, N, D)`` ring ``buffer`` and read into ``out[i]`` the sample ``age`` rows back
    (modulo ``L``); ``delay[i]`` receives the delay in force, steps (``previous``: the last
    step's; it may be ``delay``). With jitter the age is ``steps[i]`` plus a uniform
    ``0 … spread[i] − 1`` (32 bits of draw ``elapsed[i]`` of ``keys[i]``, scaled without a
    division), never more than ``previous[i] + 1``: what is delivered never gets older. Without,
    the line is read ``fixed`` back (``steps[i]`` where ``fixed < 0``) and the delay in force
    is ``min(elapsed, steps)``: before the episode has ``steps`` samples the line still holds
    the first. The only form of this maths: the layers run it, and so does the fused step
    (:mod:`robustlab.wrappers.fused`)."""
    length = buffer.shape[0]
    dims = below.shape[1]
    if not jittered and fixed >= 0:
        # One age for every slot: flat copies of whole rows, which LLVM turns into vector
        # loads and stores (measured at N = 4096: about a third of the time of a loop over
        # slots and dimensions).
        newest, source, target = buffer[head].reshape(-1), below.reshape(-1), out.reshape(-1)
        for k in range(source.shape[0]):
            newest[k] = source[k]
        oldest = buffer[(head - fixed) % length].reshape(-1)
        for k in range(target.shape[0]):
            target[k] = oldest[k]
        for i in range(keys.shape[0]):
            delay[i] = min(elapsed[i], steps[i])
        return
    for i in range(keys.shape[0]):
        for d in range(dims):
            buffer[head, i, d] = below[i, d]
        if jittered:
            bits = bits32_at(keys[i], np.uint64(elapsed[i]), 1, 0)
            extra = (bits * spread[i]) >> np.uint64(32)
            age = min(steps[i] + np.int64(extra), previous[i] + 1)
            delay[i] = age
        else:
            delay[i] = min(elapsed[i], steps[i])
            age = steps[i] if fixed < 0 else fixed
        row = head - age  # (head − age) mod length, without a division
        if row < 0:
            row += length
            if row < 0:
                row %= length
        for d in range(dims):
            out[i, d] = buffer[row, i, d]


# This module's compiled functions (COMPILED), their uncompiled source (PLAIN, each its
# ``py_func``) and kernels(): the one of the two the compiled switch selects now.
PLAIN, COMPILED, kernels = compiled.module_kernels(globals(), streams, compiled)


class DelayLine:
    """N ring buffers of the last ``length`` samples, all written at one shared position.

    Stored as ``(length, N, width)`` so that writing and reading one step is contiguous.
    """

    def __init__(self, num_envs: int, length: int, width: int, dtype: np.dtype):
        self.buffer = np.zeros((length, num_envs, width), dtype=dtype)
        self.length = length
        self.head = 0

    def fill(self, index: slice | np.ndarray, values: np.ndarray | float) -> None:
        """Make every stored sample of the slots ``index`` equal ``values`` (``(M, width)``)."""
        self.buffer[:, index] = np.asarray(values, dtype=self.buffer.dtype)

    def step(self, kernel: _Delay, values: np.ndarray) -> np.ndarray:
        """Store the newest ``(N, width)`` samples and return those each slot reads now, at
        the delay of this step (``kernel.delay`` receives it): :func:`delay_rows`."""
        self.head = (self.head + 1) % self.length
        values = np.asarray(values, dtype=self.buffer.dtype)
        out = np.empty_like(values)
        compiled.call(
            kernels().delay_rows,
            kernel.keys,
            kernel.elapsed,
            kernel.delay_steps,
            kernel.spread,
            kernel.delay,
            kernel.delay,
            -1 if kernel.fixed is None else int(kernel.fixed),
            bool(kernel.jittered),
            self.buffer,
            self.head,
            values,
            out,
        )
        return out


class _Delay(Kernel[DelayConfig]):
    """Shared maths of both delays: the per-slot delay of each step, jitter included.

    Delays given in seconds are turned into steps here, with the control step of the env below
    (:func:`resolve_delays`); everything after works in steps.

    With several groups the line holds the longest delay and each slot reads at its own age;
    without jitter a slot's age is ``min(steps, t)``, which ``min(steps, previous + 1)`` (the
    jitter rule with no jitter) gives as well, so groups with and without jitter mix exactly.

    The age at step ``t`` of an episode never exceeds ``t``, hence never the episode's length
    ``T``: the line holds ``min(steps + jitter, T) + 1`` samples (``(that, N, width)`` values of
    the space's dtype) and a longer delay reads ``T`` back, which is the same sample. A delay
    beyond the episode is warned about (:class:`~robustlab.wrappers.horizon.HorizonWarning`).
    """

    def __init__(self, config: DelayConfig, view: EnvView, width: int, dtype: np.dtype):
        super().__init__(config, view)
        resolved = resolve_delays(self.name, self.configs, view.env)
        horizon = warn_beyond_episode(self.name, self.configs, view.env)
        cap = np.iinfo(np.int64).max if horizon is None else horizon
        steps = [min(s, cap) for s, _ in resolved]
        jitter = [j for _, j in resolved]
        length = min(max(s + j for s, j in zip(steps, jitter, strict=True)), cap) + 1
        self.line = DelayLine(self.num_envs, length, width, dtype)
        self.delay = np.zeros(self.num_envs, dtype=np.int64)
        self.jittered = any(jitter)
        self.fixed = steps[0] if len(set(steps)) == 1 else None
        """The one delay of every slot (no jitter anywhere, same steps), else None."""
        self.delay_steps = self.per_slot(steps, np.int64)
        self.spread = self.per_slot([j + 1 for j in jitter], np.uint64)

    def reset(self, mask: BoolArray) -> None:
        self.delay[rows(mask)] = 0


class DelayObservationKernel(_Delay):
    """The agent sees an older observation (``obs_delay``).

    Args:
        steps: delay, steps; or ``seconds``: delay, s (a whole number of control steps).
        jitter: maximum extra delay, steps; or ``jitter_seconds``, s (monotone: the age never
            goes backwards).

    Until an episode is ``steps`` long the agent sees its first observation.
    ``info["obs_delay"]`` is the delay in force, steps.

    Example:
        >>> import gymnasium as gym, robustlab
        >>> from robustlab.wrappers import DelayObservation
        >>> env = DelayObservation(gym.make("robustlab/ContinuousCartPole-v1"), steps=3, jitter=1)
        >>> obs, info = env.reset(seed=0)
        >>> int(info["obs_delay"])  # no sample is older than the episode
        0
        >>> env = DelayObservation(gym.make("robustlab/ContinuousCartPole-v1"), seconds=0.06)
        >>> int(env.kernel.delay_steps[0])  # 0.06 s at the cart-pole's 0.02 s step
        3
    """

    name = "obs_delay"
    family = "latency"
    summary = "the agent sees an older observation (fixed delay plus monotone jitter)"
    config_class = DelayConfig
    needs_box_observation = True

    def __init__(self, config: DelayConfig, view: EnvView):
        space = view.observation_space
        require_box(self.name, "observation", space)
        super().__init__(config, view, space.shape[0], space.dtype)

    def reset_observation(self, batch: StepBatch, mask: BoolArray) -> None:
        index = rows(mask)
        self.line.fill(index, batch.obs[index])
        batch.record(self.name, self.delay)

    def after_step(self, batch: StepBatch, live: BoolArray) -> None:
        self.delay = self.delay.copy()  # a new array per step: infos are kept by users
        batch.obs[...] = self.line.step(self, batch.obs)
        batch.record(self.name, self.delay)


class DelayActionKernel(_Delay):
    """The plant applies an older action (``action_delay``).

    Args:
        steps: delay, steps; or ``seconds``: delay, s (a whole number of control steps).
        jitter: maximum extra delay, steps; or ``jitter_seconds``, s (monotone: the age never
            goes backwards).

    Before the first delayed action arrives the plant applies the action 0 (no force on the
    cart-pole). ``info["action_delay"]`` is the delay in force, steps.

    Example:
        >>> import gymnasium as gym, numpy as np, robustlab
        >>> from robustlab.wrappers import DelayAction
        >>> env = DelayAction(gym.make("robustlab/ContinuousCartPole-v1"), steps=3)
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(np.ones(1, np.float32))
        >>> info["force"]  # the first delayed action is 0
        0.0
    """

    name = "action_delay"
    family = "latency"
    summary = "the plant applies an older action (initial action 0)"
    config_class = DelayConfig
    needs_box_action = True
    transforms_action = True

    def __init__(self, config: DelayConfig, view: EnvView):
        space = view.action_space
        require_box(self.name, "action", space)
        super().__init__(config, view, space.shape[0], space.dtype)

    def reset(self, mask: BoolArray) -> None:
        super().reset(mask)
        self.line.fill(rows(mask), 0.0)

    def action(self, action: np.ndarray, live: BoolArray) -> np.ndarray:
        self.delay = self.delay.copy()  # a new array per step: infos are kept by users
        return self.line.step(self, np.asarray(action).reshape(self.num_envs, -1))

    def after_step(self, batch: StepBatch, live: BoolArray) -> None:
        batch.record(self.name, self.delay)
