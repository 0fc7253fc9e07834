"""The kernel side of a perturbation: its maths and per-slot state on N slots at once.

A :class:`Kernel` edits a :class:`StepBatch` of ``(N, ...)`` arrays; the adapters in
:mod:`robustlab.wrappers.adapter` turn it into a gymnasium ``Wrapper`` and ``VectorWrapper``.

Naming rule, for one perturbation: the kernel is ``<Wrapper>Kernel`` (internal), its config
``<Wrapper>Config`` (or a shared, documented one such as ``DelayConfig``), the public classes
``<Wrapper>`` and ``<Wrapper>Vector`` (built by the registry from the kernel), and the TOML name
is :attr:`Kernel.name`. So ``grep -rn DelayObservation robustlab`` finds the maths, its
docstring (with the example) and its config. Adding a perturbation is two edits: the config
and kernel in a family module, and one line in :data:`robustlab.wrappers.registry.KERNELS`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Generic

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import VectorEnv

from robustlab.wrappers.config import ConfigT, PerturbationError
from robustlab.wrappers.views import BoolArray, EnvView

__all__ = [
    "BoolArray",
    "EnvView",
    "GroupStructureError",
    "Kernel",
    "StepBatch",
    "per_dimension",
    "require_box",
    "rows",
]


class GroupStructureError(PerturbationError):
    """The groups of a sweep cannot share one batched env (their stacks differ in structure:
    see :mod:`robustlab.wrappers.groups`); evaluating level by level gives the same rows."""


@dataclass
class StepBatch:
    """One step's (or reset's) outputs of N slots, which kernels edit in place."""

    obs: np.ndarray
    reward: np.ndarray | None = None
    terminated: np.ndarray | None = None
    truncated: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)
    records: dict[str, Any] = field(default_factory=dict)
    """What kernels recorded while editing the step's outputs (the slots that stepped)."""
    reset_records: dict[str, Any] = field(default_factory=dict)
    """What kernels recorded while editing first observations (the slots being reset)."""
    resetting: bool = False
    """Kernels are editing first observations (:meth:`Kernel.reset_observation`)."""
    failures: list[tuple[np.ndarray, str]] = field(default_factory=list)
    ended_here: np.ndarray | None = None
    """Slots whose episode a kernel ended while the env below carries on."""

    def record(self, key: str, value: Any) -> None:
        """Put what a perturbation injected into ``info[key]`` (arrays of N rows, or a dict)."""
        (self.reset_records if self.resetting else self.records)[key] = value

    def begin_reset(self, keep_step_records: bool = True) -> None:
        """Kernels now edit first observations. ``keep_step_records``: copy the step's records
        first (a kernel may edit the array it recorded in place for the slots being reset,
        which under SAME_STEP also finished a step)."""
        if keep_step_records:
            self.records = {key: _copy_record(value) for key, value in self.records.items()}
        self.resetting = True

    def fail(self, mask: np.ndarray, reason: str) -> None:
        """End the episodes of the slots in ``mask`` with ``info["failure"] = reason``."""
        if self.terminated is None or not mask.any():
            return
        newly = mask & ~(self.terminated | self.truncated)
        self.ended_here = newly if self.ended_here is None else self.ended_here | newly
        self.terminated[mask] = True
        self.truncated[mask] = False
        self.failures.append((mask.copy(), reason))


def _copy_record(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _copy_record(v) for k, v in value.items()}
    return value.copy() if isinstance(value, np.ndarray) else value


class Kernel(Generic[ConfigT]):
    """A perturbation's maths on N slots. Subclasses override the hooks they need.

    Per-slot state lives in arrays of N rows. ``keys`` are the slots' stream keys for the current
    episode and ``elapsed`` the steps since its reset (0 during the reset, then 1, 2, ...): a
    draw for step ``elapsed`` of key ``keys`` is the same in a single env and in any slot of a
    batch. ``live`` masks are the slots whose action really reaches the plant in this step.

    A kernel may serve several *groups* of slots with different argument values (the levels
    of a sweep side by side, see :mod:`robustlab.wrappers.groups`): ``config`` is then a tuple
    of one config per group, slots ``[g·E, (g+1)·E)`` following ``configs[g]``. Kernels read
    argument values through :meth:`per_slot`, never from ``self.config`` (which is the first
    group's, for what all groups share by construction: the structure). A kernel whose groups
    must share more than the names says so in :meth:`can_group`, with the rule its
    ``__init__`` enforces.
    """

    name: ClassVar[str] = ""
    """The registry name (also the name of the random stream and of the ``info`` key)."""
    family: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    config_class: ClassVar[type]
    needs_box_observation: ClassVar[bool] = False
    needs_box_action: ClassVar[bool] = False
    needs_params: ClassVar[bool] = False
    transforms_action: ClassVar[bool] = False
    """The action passed down differs from the agent's."""
    neutral_action_untouched: ClassVar[bool] = False
    """A kernel that rewrites the action passes it down exactly (dtype too) at a slot whose
    arguments are the identity, so the slot is the nominal condition bit for bit."""

    def __init__(self, config: ConfigT | Sequence[ConfigT], view: EnvView):
        self.configs: tuple[ConfigT, ...] = (
            tuple(config) if isinstance(config, list | tuple) else (config,)
        )
        self.config = self.configs[0]
        self.view = view
        self.num_envs = view.num_envs
        if not self.configs or self.num_envs % len(self.configs):
            raise GroupStructureError(
                f"{self.name}: {self.num_envs} slots cannot be split into "
                f"{len(self.configs)} equal groups"
            )
        self.group_size = self.num_envs // len(self.configs)
        """Slots per group (all N slots when there is one group)."""
        self.keys = np.zeros(self.num_envs, dtype=np.uint64)
        self.elapsed = np.zeros(self.num_envs, dtype=np.int64)
        """``(N,)`` steps since each slot's reset: 0 during the reset, then 1, 2, …"""
        if self.needs_box_observation:
            require_box(self.name, "observation", view.observation_space)
        if self.needs_box_action:
            require_box(self.name, "action", view.action_space)
        if self.needs_params and not view.has_params:
            raise PerturbationError(
                f"{self.name}: needs an env whose unwrapped env exposes replaceable cart-pole "
                f"parameters (CartPoleParams or ParamBatch), got {type(view.unwrapped).__name__}"
            )

    def per_slot(self, values: Sequence[Any], dtype: Any = np.float64) -> np.ndarray:
        """One value per group (a number or an array) as an ``(N, ...)`` array: row ``g·E + i``
        holds ``values[g]``. Elementwise maths on it gives, bit for bit, what the same maths
        gives with that group's value as a scalar of the same dtype."""
        stacked = np.stack([np.asarray(v, dtype=dtype) for v in values])
        return np.repeat(stacked, self.group_size, axis=0)

    def shared(self, name: str, values: Sequence[Any]) -> Any:
        """A structural value that every group must share (raises :class:`GroupStructureError`)."""
        problem = _unshared(name, values)
        if problem is not None:
            raise GroupStructureError(f"{self.name}: {problem}")
        return values[0]

    @classmethod
    def can_group(cls, configs: Sequence[Any]) -> bool:
        """Whether these validated configs (one per group) can share one kernel: False where
        ``__init__`` would raise :class:`GroupStructureError`. It may say False where grouping
        would work (a cost in speed only, never in results)."""
        return True

    @classmethod
    def check_stack(cls, env: gym.Env | VectorEnv) -> None:
        """Refuse to wrap ``env`` if the wrappers already on it conflict with this one."""

    def observation_space(self, space: spaces.Space) -> spaces.Space:
        """The space of one observation after this perturbation."""
        return space

    def reset(self, mask: BoolArray) -> None:
        """Start new episodes in the slots of ``mask`` (``keys``/``elapsed`` are already set)."""

    def reset_observation(self, batch: StepBatch, mask: BoolArray) -> None:
        """Edit the first observations of the slots in ``mask``."""

    def action(self, action: np.ndarray, live: BoolArray) -> np.ndarray:
        """The ``(N, ...)`` actions passed down to the env."""
        return action

    def before_step(self, live: BoolArray) -> None:
        """Called just before the env below steps (plants write this step's parameters)."""

    def after_step(self, batch: StepBatch, live: BoolArray) -> None:
        """Edit the step's outputs (every row may be edited).

        Rows that are not ``live`` hold the first observation of an autoreset episode: the
        wrapper puts their observation and reward back, then calls :meth:`reset` and
        :meth:`reset_observation` for them, so per-slot state written there is discarded.
        Failures must only be recorded for live rows.
        """


def _unshared(name: str, values: Sequence[Any]) -> str | None:
    """Why ``values`` (one per group) are not one shared value, or None where they are."""
    first = values[0]
    for v in values[1:]:
        if v != first:
            return (
                f"{name} must be the same in every group of one batched env, "
                f"got {first!r} and {v!r}"
            )
    return None


def rows(mask: BoolArray) -> slice | np.ndarray:
    """``mask`` as an index: a plain slice when it selects every row, else the row numbers
    (for the few rows an autoreset touches, integer indexing is several times cheaper)."""
    return slice(None) if mask.all() else np.flatnonzero(mask)


def require_box(name: str, what: str, space: spaces.Space) -> None:
    """Raise unless ``space`` is a 1-D Box (what sensor, latency and actuator wrappers need)."""
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        raise PerturbationError(f"{name}: needs a 1-D Box {what} space, got {space}")


def per_dimension(name: str, argument: str, value: Any, dims: int) -> np.ndarray:
    """A scalar or per-dimension config value as a float64 array of ``dims`` values."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim == 0:
        return np.full(dims, float(array))
    if array.shape != (dims,):
        raise PerturbationError(
            f"{name}: {argument} has {array.size} values but the space has {dims} dimensions"
        )
    return array
