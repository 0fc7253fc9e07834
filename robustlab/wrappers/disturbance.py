"""Disturbances: external impulses on the cart, in newtons, at random or at fixed times.

A push goes through the env's external force input, set just before the step and put back
after it, so it composes with any wrapper that transforms actions and with drifting
``force_max``. That input is added by the physics to the actuator's force and never clipped by
its saturation:

- robustlab's cart-poles: their ``external_force`` (N);
- MuJoCo envs with a cart, a slide joint that an actuator drives (``InvertedPendulum-v5``,
  ``InvertedDoublePendulum-v5``): ``data.qfrc_applied`` on that joint's dof, a force along the
  rail in N, integrated by MuJoCo with every other force (RK4 included).

Envs without such an input are refused with the reason. ``Pendulum-v1`` is one: its only input
is the agent's torque, clipped to ±2 N·m inside its step, so a torque "push" there would be an
actuator perturbation (``action_noise``), not an external disturbance.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator

from robustlab import streams
from robustlab.envs import compiled
from robustlab.streams import bits32_at
from robustlab.wrappers.config import PerturbationConfig, PerturbationError, scalar_or_list
from robustlab.wrappers.kernel import BoolArray, EnvView, Kernel, StepBatch

_HALF = np.uint64(2**31)
"""A uniform uint32 below this is a push to the right (a random direction's even odds)."""


@compiled.compiled
def push_forces(
    keys, elapsed, live, threshold, start_steps, random_sign, fixed_sign, duration, force,
    remaining, sign, push,
):  # fmt: skip
    """One step of pushes on every slot, in one pass; returns whether any slot is pushed.

    Slot ``i`` draws two uint32 uniforms, draw ``elapsed[i]`` of its key ``keys[i]``. A push
    starts where the slot is ``live``, no push of its own is under way (``remaining[i]`` 0)
    and either the first is below ``threshold[i]`` (the Poisson rate's chance in one step) or
    ``elapsed[i]`` is one of the fixed start steps ``start_steps[i]`` (``(N, K)``, -1 pads; K
    may be 0). Its direction is the second draw's (right below 2³¹) where ``random_sign[i]``,
    else ``fixed_sign[i]`` (±1); it lasts ``duration[i]`` steps. ``sign`` and ``remaining``
    are updated in place, and ``push[i]`` receives this step's external force, N: ``sign[i] ·
    force[i]`` on a pushed slot, 0 elsewhere. The only form of this maths: the layer calls it
    once a step, compiled or as its uncompiled source.
    """
    pushed = False
    for i in range(keys.shape[0]):
        draw = np.uint64(elapsed[i])
        start = bits32_at(keys[i], draw, 2, 0) < threshold[i]
        for k in range(start_steps.shape[1]):
            if elapsed[i] == start_steps[i, k]:
                start = True
        if start and live[i] and remaining[i] == 0:
            if random_sign[i]:
                sign[i] = 1.0 if bits32_at(keys[i], draw, 2, 1) < _HALF else -1.0
            else:
                sign[i] = fixed_sign[i]
            remaining[i] = duration[i]
        if remaining[i] > 0 and live[i]:
            remaining[i] -= 1
            push[i] = sign[i] * force[i]
            pushed = True
        else:
            push[i] = 0.0
    return pushed


# This module's compiled functions (COMPILED), their uncompiled source (PLAIN, each its
# ``py_func``) and kernels(): the one of the two the compiled switch selects now.
PLAIN, COMPILED, kernels = compiled.module_kernels(globals(), streams, compiled)


class _MujocoCartView(EnvView):
    """The cart of N MuJoCo envs (a single env, or the copies in a ``SyncVectorEnv``) as an
    external force input: ``qfrc_applied`` of the slide joint an actuator drives, N. Everything
    else is the view it wraps; its only parameter is ``time_step`` (the env's ``dt``, s)."""

    def __init__(self, view: EnvView, envs: list[Any], dofs: list[int]):
        super().__init__(view.env)
        self.base, self.envs, self.dofs = view, envs, dofs
        self.num_envs = view.num_envs
        self.observation_space, self.action_space = view.observation_space, view.action_space

    @classmethod
    def of(cls, view: EnvView) -> EnvView:
        """``view`` itself, or the cart view of its MuJoCo envs; raises
        :class:`PerturbationError` with the reason where the env has no force input."""
        if view.has_params or hasattr(view.unwrapped, "external_force"):
            return view  # robustlab's cart-poles
        base = view.unwrapped
        singles = [e.unwrapped for e in getattr(base, "envs", [base])]
        from gymnasium.envs.classic_control.pendulum import PendulumEnv

        if isinstance(singles[0], PendulumEnv):
            raise PerturbationError(
                "push: Pendulum-v1 has no external force input: its only input is the agent's "
                "torque, clipped to ±2 N·m inside its step, so a push there would be an "
                "actuator perturbation (use action_noise)"
            )
        model = getattr(singles[0], "model", None)
        if type(model).__name__ != "MjModel" or not all(hasattr(e, "data") for e in singles):
            raise PerturbationError(
                "push: needs an env with an external force input (robustlab's cart-poles, or "
                "a MuJoCo env in this process with an actuated slide joint), got "
                f"{type(singles[0]).__name__}"
            )
        dof = _actuated_slide_dof(model)
        if dof is None:
            raise PerturbationError(
                f"push: {type(singles[0]).__name__} has no cart to push: none of its actuators "
                "drives a slide joint (push acts along a rail, in N)"
            )
        return cls(view, singles, [dof] * len(singles))

    @property
    def has_params(self) -> bool:
        return True

    def param(self, name: str) -> np.ndarray:
        if name != "time_step":
            raise KeyError(name)
        return np.array([float(e.dt) for e in self.envs], dtype=np.float64)

    def state(self) -> np.ndarray | None:
        return self.base.state()

    def external_force(self) -> np.ndarray:
        return np.array(
            [e.data.qfrc_applied[d] for e, d in zip(self.envs, self.dofs, strict=True)],
            dtype=np.float64,
        )

    def set_external_force(self, values: np.ndarray) -> None:
        for e, d, v in zip(self.envs, self.dofs, values, strict=True):
            e.data.qfrc_applied[d] = v


def _actuated_slide_dof(model: Any) -> int | None:
    """The dof of the first slide joint that one of the model's actuators drives, or None."""
    import mujoco

    for a in range(model.nu):
        if int(model.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT):
            continue
        joint = int(model.actuator_trnid[a, 0])
        if int(model.jnt_type[joint]) == int(mujoco.mjtJoint.mjJNT_SLIDE):
            return int(model.jnt_dofadr[joint])
    return None


class PushCartConfig(PerturbationConfig):
    """Arguments of ``push``."""

    force: float = Field(0.0, ge=0.0)
    """Magnitude of each push, N."""
    duration: float = Field(0.1, gt=0.0)
    """How long a push lasts, s (rounded to whole steps, at least one)."""
    rate: float = Field(0.0, ge=0.0)
    """Mean number of pushes per second at random (Poisson) times."""
    times: tuple[float, ...] = ()
    """Fixed push times, s after the reset (in addition to random ones)."""
    direction: Literal["random", "right", "left"] = "random"
    """Direction of each push; "random" draws left or right with equal odds."""

    @field_validator("times", mode="before")
    @classmethod
    def _check_times(cls, v: Any) -> tuple[float, ...]:
        if isinstance(v, list | tuple) and not v:
            return ()
        return scalar_or_list("times", list(v) if isinstance(v, list | tuple) else [v], 0.0)

    def is_identity(self) -> bool:
        return self.force == 0.0 or (self.rate == 0.0 and not self.times)


class PushCartKernel(Kernel[PushCartConfig]):
    """External pushes on the cart (``push``).

    Args:
        force: N. duration: s. rate: pushes per second (Poisson). times: fixed start times, s.
        direction: "random", "right" or "left".

    Step ``n`` covers ``t = (n − 1)·dt … n·dt``; a push starting at ``t`` acts on that step and
    the following ``duration/dt − 1``. ``info["push"]`` holds the external force, N, and
    ``info["force"]`` keeps meaning the actuator's force. Needs an env with an external force
    input: robustlab's cart-poles (``external_force``), or a MuJoCo env whose actuator drives a
    slide joint (``qfrc_applied`` on it: the push is along the rail, N; on
    ``InvertedPendulum-v5`` a push of F N for T s changes the cart-and-pole's momentum by
    F·T N·s). It may sit anywhere in a stack.

    Example:
        >>> import gymnasium as gym, numpy as np, robustlab
        >>> from robustlab.wrappers import PushCart
        >>> env = PushCart(gym.make("robustlab/ContinuousCartPole-v1"), force=5.0, times=[0.0],
        ...                direction="right")
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(np.ones(1, np.float32))
        >>> float(info["push"])  # N, on the first step
        5.0
    """

    name = "push"
    family = "disturbance"
    summary = "external pushes on the cart: force in N, duration, rate or fixed times"
    config_class = PushCartConfig
    needs_params = True

    def __init__(self, config: PushCartConfig, view: EnvView):
        view = _MujocoCartView.of(view)
        super().__init__(config, view)
        if not isinstance(view, _MujocoCartView) and not hasattr(view.unwrapped, "external_force"):
            raise PerturbationError(
                f"push: needs an env with an external_force input (robustlab's cart-pole), "
                f"got {type(view.unwrapped).__name__}"
            )
        dt = float(view.param("time_step")[0])
        configs = self.configs
        self.force = self.per_slot([c.force for c in configs])
        self.duration = self.per_slot([max(1, round(c.duration / dt)) for c in configs], np.int64)
        self.threshold = self.per_slot(
            [streams.probability_threshold(1.0 - math.exp(-c.rate * dt)) for c in configs],
            np.uint64,
        )
        starts = [sorted({round(t / dt) + 1 for t in c.times}) for c in configs]
        width = max(len(t) for t in starts)
        self.start_steps = self.per_slot([t + [-1] * (width - len(t)) for t in starts], np.int64)
        """``(N, K)`` steps at which fixed-time pushes start (-1 pads; K = 0 without any)."""
        self.random_sign = self.per_slot([c.direction == "random" for c in configs], np.bool_)
        self.fixed_sign = self.per_slot([-1.0 if c.direction == "left" else 1.0 for c in configs])
        self.remaining = np.zeros(self.num_envs, dtype=np.int64)
        self.sign = np.ones(self.num_envs)
        self.push = np.zeros(self.num_envs)
        self.saved: np.ndarray | None = None

    def reset(self, mask: BoolArray) -> None:
        self.remaining[mask] = 0
        self.push[mask] = 0.0

    def before_step(self, live: BoolArray) -> None:
        self.push = np.empty(self.num_envs)  # a new array per step: infos are kept by users
        pushed = compiled.call(
            kernels().push_forces,
            self.keys,
            self.elapsed,
            np.asarray(live, dtype=np.bool_),
            self.threshold,
            self.start_steps,
            self.random_sign,
            self.fixed_sign,
            self.duration,
            self.force,
            self.remaining,
            self.sign,
            self.push,
        )
        self.saved = None
        if pushed:
            # Added to (and later restored) what is there, so stacked pushes add up.
            self.saved = self.view.external_force()
            self.view.set_external_force(self.saved + self.push)

    def after_step(self, batch: StepBatch, live: BoolArray) -> None:
        if self.saved is not None:
            self.view.set_external_force(self.saved)
            self.saved = None
        batch.record(self.name, self.push)
