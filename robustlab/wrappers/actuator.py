"""Actuator perturbations: the force the plant gets is not the one the agent asked for.

On the cart-pole, arguments are in newtons and converted to action units with the plant's
``force_max`` (read every step, so a drifting ``force_max`` is followed); on any other env with
a 1-D Box action space they are in the action's own units.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from robustlab import streams
from robustlab.envs import compiled
from robustlab.streams import NORMAL_TABLE, normal_at
from robustlab.wrappers.config import PerturbationConfig, PerturbationError
from robustlab.wrappers.kernel import BoolArray, EnvView, Kernel, StepBatch


@compiled.compiled
def add_action_noise(keys, elapsed, action, std, per_unit, quiet, round32, table, noise, out):
    """Gaussian noise on every slot's commanded force, in one call.

    Slot ``i`` draws ``action.shape[1]`` standard normals (float32), draw ``elapsed[i]`` of its
    key ``keys[i]``, times ``std[i]`` (float32, N) into ``noise[i]``; ``out[i]`` receives
    ``action[i] + noise[i] / per_unit[i]`` (float64 maths; ``per_unit``: N per action unit),
    rounded to float32 where ``round32`` (a float32 action space), or ``action[i]`` itself
    where ``quiet[i]`` (a slot at std 0: the nominal command, bit for bit; ``out`` is then
    float64). The only form of this maths: the layer calls it once a step, compiled or as its
    uncompiled source.

    With one action dimension (the cart-pole's force) the draws go into ``noise`` first, then
    a second loop computes ``out`` with a select where a slot is quiet, not a branch: LLVM
    vectorises it, divisions included (same operations, same bits; at N = 2400 in a fused step,
    8 µs against 17 µs for the loop below).
    """
    dims = action.shape[1]
    n = action.shape[0]
    if dims == 1:
        for i in range(n):
            noise[i, 0] = normal_at(keys[i], np.uint64(elapsed[i]), 1, 0, table) * std[i]
        for i in range(n):
            v = action[i, 0] + np.float64(noise[i, 0]) / per_unit[i]
            if round32:  # the same for every slot: LLVM moves it out of the loop
                v = np.float64(np.float32(v))
            out[i, 0] = action[i, 0] if quiet[i] else v
        return
    for i in range(n):
        draw = np.uint64(elapsed[i])
        for k in range(dims):
            z = normal_at(keys[i], draw, dims, k, table) * std[i]
            noise[i, k] = z
            if quiet[i]:
                out[i, k] = action[i, k]
            elif round32:
                out[i, k] = np.float32(action[i, k] + np.float64(z) / per_unit[i])
            else:
                out[i, k] = action[i, k] + np.float64(z) / per_unit[i]


# This module's compiled functions (COMPILED), their uncompiled source (PLAIN, each its
# ``py_func``) and kernels(): the one of the two the compiled switch selects now.
PLAIN, COMPILED, kernels = compiled.module_kernels(globals(), streams, compiled)


class _Actuator(Kernel):
    needs_box_action = True
    transforms_action = True

    def __init__(self, config: PerturbationConfig, view: EnvView):
        super().__init__(config, view)
        mode = view.action_mode()
        if mode is not None and mode != "continuous":
            raise PerturbationError(f"{self.name}: needs continuous actions, got {mode!r}")
        self.in_newtons = mode == "continuous"
        self.dtype = view.action_space.dtype

    def newtons_per_unit(self) -> np.ndarray | float:
        """``(N, 1)`` force per unit of action (``force_max``) on the cart-pole, else 1."""
        return self.view.param("force_max")[:, None] if self.in_newtons else 1.0


class GaussianActionNoiseConfig(PerturbationConfig):
    """Arguments of ``action_noise``."""

    std: float = Field(0.0, ge=0.0)
    """Standard deviation of the Gaussian noise on the commanded force, N (action units on
    envs without cart-pole parameters)."""

    def is_identity(self) -> bool:
        return self.std == 0.0


class GaussianActionNoiseKernel(_Actuator):
    """White Gaussian noise on the commanded force (``action_noise``).

    Args:
        std: standard deviation, N on the cart-pole (``std / force_max`` in action units),
            action units elsewhere.

    The noisy command still goes through the env's own clipping (±``force_max``), in the
    action space's dtype; a slot at ``std = 0`` passes the agent's action down untouched, so it
    is the nominal condition bit for bit. ``info["action_noise"]`` holds the noise added, in
    the units of ``std``.

    Example:
        >>> import gymnasium as gym, numpy as np, robustlab
        >>> from robustlab.wrappers import GaussianActionNoise
        >>> env = GaussianActionNoise(gym.make("robustlab/ContinuousCartPole-v1"), std=1.0)  # 1 N
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        >>> abs(info["force"] - float(info["action_noise"][0])) < 1e-5  # 0 N asked: noise alone
        True
    """

    name = "action_noise"
    family = "actuator"
    summary = "Gaussian noise on the force (std in N)"
    config_class = GaussianActionNoiseConfig
    neutral_action_untouched = True

    def __init__(self, config: GaussianActionNoiseConfig, view: EnvView):
        super().__init__(config, view)
        # float32, as the draws: what ``z * std`` gives for a Python float ``std``
        self.std = self.per_slot([c.std for c in self.configs], np.float32)
        self.quiet = self.std == 0
        """Slots at std 0, whose action passes untouched: the nominal condition, bit for bit."""
        self.round32 = self.dtype == np.float32
        self.out_dtype = np.float32 if self.round32 and not self.quiet.any() else np.float64
        """float64 where some slot passes its action untouched, else the action space's."""
        self.ones = np.ones(self.num_envs)

    def action(self, action: np.ndarray, live: BoolArray) -> np.ndarray:
        action = np.asarray(action, dtype=np.float64).reshape(self.num_envs, -1)
        self.noise = np.empty(action.shape, dtype=np.float32)
        out = np.empty(action.shape, dtype=self.out_dtype)
        per_unit = self.view.param("force_max") if self.in_newtons else self.ones
        compiled.call(
            kernels().add_action_noise,
            self.keys,
            self.elapsed,
            action,
            self.std,
            per_unit,
            self.quiet,
            self.round32,
            NORMAL_TABLE,
            self.noise,
            out,
        )
        if self.round32 or self.dtype == np.float64:
            return out
        rounded = out.astype(self.dtype)  # another action dtype: rounded as numpy rounds it
        if not self.quiet.any():
            return rounded
        return np.where(self.quiet[:, None], out, rounded.astype(np.float64))

    def after_step(self, batch: StepBatch, live: BoolArray) -> None:
        batch.record(self.name, self.noise)


class SaturateActionConfig(PerturbationConfig):
    """Arguments of ``saturation``."""

    force_limit: float = Field(math.inf, gt=0.0, allow_inf_nan=True)
    """Largest force the weaker actuator delivers, N (action units on envs without cart-pole
    parameters); ``inf`` is no limit."""

    def is_identity(self) -> bool:
        return math.isinf(self.force_limit)


class SaturateActionKernel(_Actuator):
    """A weaker actuator: the commanded force is clipped to ±``force_limit`` (``saturation``).

    Args:
        force_limit: N on the cart-pole, action units elsewhere.

    ``info["saturation"]`` holds the force cut off (commanded − delivered), units of
    ``force_limit``.

    Example:
        >>> import gymnasium as gym, numpy as np, robustlab
        >>> from robustlab.wrappers import SaturateAction
        >>> env = SaturateAction(gym.make("robustlab/ContinuousCartPole-v1"), force_limit=5.0)
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(np.ones(1, np.float32))
        >>> info["force"], float(info["saturation"][0])  # 10 N asked, 5 N delivered
        (5.0, 5.0)
    """

    name = "saturation"
    family = "actuator"
    summary = "a weaker actuator: force clipped to a limit in N"
    config_class = SaturateActionConfig

    def __init__(self, config: SaturateActionConfig, view: EnvView):
        super().__init__(config, view)
        self.force_limit = self.per_slot([c.force_limit for c in self.configs])[:, None]

    def action(self, action: np.ndarray, live: BoolArray) -> np.ndarray:
        action = np.asarray(action, dtype=np.float64).reshape(self.num_envs, -1)
        scale = self.newtons_per_unit()
        with np.errstate(divide="ignore", invalid="ignore"):
            limit = self.force_limit / scale
        clipped = np.clip(action, -limit, limit)
        self.cut = (action - clipped) * scale
        return clipped.astype(self.dtype)

    def after_step(self, batch: StepBatch, live: BoolArray) -> None:
        batch.record(self.name, self.cut)
