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
from robustlab.wrappers.config import PerturbationConfig, PerturbationError
from robustlab.wrappers.kernel import BoolArray, EnvView, Kernel, StepBatch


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
        self.std = self.per_slot([c.std for c in self.configs], np.float32)[:, None]
        self.quiet = self.std[:, 0] == 0
        """Slots at std 0, whose action passes untouched: the nominal condition, bit for bit."""

    def action(self, action: np.ndarray, live: BoolArray) -> np.ndarray:
        action = np.asarray(action, dtype=np.float64).reshape(self.num_envs, -1)
        self.noise = streams.normal(self.keys, self.elapsed, action.shape[1])
        self.noise *= self.std
        noisy = (action + self.noise / self.newtons_per_unit()).astype(self.dtype)
        if not self.quiet.any():
            return noisy
        out = noisy.astype(np.float64)  # the noisy slots' values stay those of ``self.dtype``
        out[self.quiet] = action[self.quiet]
        return out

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
