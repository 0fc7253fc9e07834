"""Sensor perturbations: what the agent reads differs from the true state.

Additive Gaussian noise, a constant or drifting bias, ADC-style quantisation and lost readings,
on any 1-D Box observation, in the observation's own units (m, m/s, rad, rad/s on the cart-pole).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Literal

import numpy as np
from gymnasium import spaces
from pydantic import Field, field_validator

from robustlab import streams
from robustlab.envs import compiled
from robustlab.streams import NORMAL_TABLE, draw_word, normal_of
from robustlab.wrappers.config import PerturbationConfig, scalar_or_list
from robustlab.wrappers.horizon import HorizonIssue, warn_beyond_episode
from robustlab.wrappers.kernel import (
    BoolArray,
    EnvView,
    GroupStructureError,
    Kernel,
    StepBatch,
    per_dimension,
    rows,
)

PerDimension = float | tuple[float, ...]

LITTLE_ENDIAN = sys.byteorder == "little"
"""Whether a uint64 read as four uint16 gives its 16-bit quarters lowest first
(:func:`add_noise`)."""


def _shared_draw(masks: Sequence[np.ndarray], words: int) -> str | None:
    """Why groups perturbing the dimensions of ``masks`` cannot share one draw, or None.

    A group's own kernel draws only its dimensions, the ``k``-th draw going to its ``k``-th
    dimension; the groups can share one draw only where every group's dimensions are the first
    ones of the union and need as many words (``words`` values per 64-bit word).
    """
    union = np.flatnonzero(np.any(masks, axis=0))
    for mask in masks:
        own = np.flatnonzero(mask)
        if len(own) and (
            not np.array_equal(own, union[: len(own)])
            or -(-len(own) // words) != -(-len(union) // words)
        ):
            return f"got {own.tolist()} and {union.tolist()}"
    return None


def _drawn_dims(kernel: Kernel, argument: str, masks: list[np.ndarray], words: int) -> np.ndarray:
    """The dimensions that get a draw: those any group uses (see :func:`_shared_draw`)."""
    problem = _shared_draw(masks, words)
    if problem is not None:
        raise GroupStructureError(
            f"{kernel.name}: the groups of one batched env must perturb the same dimensions "
            f"with {argument}, {problem}"
        )
    return np.flatnonzero(np.any(masks, axis=0))


def _can_share_draw(values: Sequence[PerDimension], words: int) -> bool:
    """:func:`_shared_draw` from the configs alone: the dimension count is the length of the
    lists given (a scalar covers every dimension, and then any count gives the same answer)."""
    lengths = {len(v) for v in values if isinstance(v, tuple)}
    if len(lengths) > 1:
        return False
    dims = lengths.pop() if lengths else 1
    masks = [np.broadcast_to(np.asarray(v, dtype=np.float64), (dims,)) > 0 for v in values]
    return _shared_draw(masks, words) is None


def _widen(space: spaces.Space, dims: np.ndarray) -> spaces.Space:
    """The Box with unbounded limits on ``dims`` (where noise or bias can go anywhere)."""
    if not len(dims):
        return space
    low, high = space.low.copy(), space.high.copy()
    low[dims], high[dims] = -np.inf, np.inf
    return spaces.Box(low, high, dtype=space.dtype)


@compiled.compiled
def add_noise(keys, elapsed, mask, every, active, std, below, noise, out, table, words):
    """The Gaussian noise stage of the slots where ``mask`` (bool, ``(N,)``) is set
    (``every``: whether it is set everywhere): for slot ``i``, draw
    ``elapsed[i]`` of its key ``keys[i]`` gives one standard normal per dimension of
    ``active`` (the ``k``-th to ``active[k]``), times ``std[i, k]``; ``noise[i]`` receives
    the noise (0 elsewhere) and ``out[i]`` is ``below[i] + noise[i]`` (``out`` may be
    ``below``; ``noise`` is neither). The only form of this maths: the layer runs it, and so
    does the fused step (:mod:`robustlab.wrappers.fused`), one call a step each.

    With noise on every one of 4 dimensions and every slot, the draws' words go into the
    ``(N,)`` uint64 scratch ``words`` first; their 16-bit quarters, read as a uint16 array,
    are then the table's indices in the order of the flat ``(N·4,)`` arrays, so the rest is
    flat loops (same operations, same bits; measured at N = 4096 about two thirds of the time
    of the loop over slots): the table's values into ``noise``, then the products and sums,
    apart, so that the second loop vectorises (in the fused step at N = 4096, 3 µs less a step
    than one loop). Elsewhere ``words`` is not used."""
    n_active = active.shape[0]
    dims = below.shape[1]
    n_words = np.uint64((n_active + 3) // 4)
    if every and n_active == 4 and dims == 4 and LITTLE_ENDIAN:
        for i in range(words.shape[0]):
            words[i] = draw_word(keys[i], np.uint64(elapsed[i]), n_words, 0)
        quarters = words.view(np.uint16)  # little-endian: bits 16q… of word i at 4i + q
        s, b = std.reshape(-1), below.reshape(-1)
        z, o = noise.reshape(-1), out.reshape(-1)
        for k in range(quarters.shape[0]):  # the table's reads (scalar loads)
            z[k] = table[quarters[k]]
        for k in range(z.shape[0]):  # and the maths, which LLVM vectorises apart from them
            v = z[k] * s[k]
            z[k] = v
            o[k] = b[k] + v
        return
    if n_active == 4 and dims == 4:  # every dimension, one word: a loop LLVM unrolls
        for i in range(mask.shape[0]):
            if mask[i]:
                w = draw_word(keys[i], np.uint64(elapsed[i]), n_words, 0)
                for q in range(4):
                    z = normal_of(w, q, table) * std[i, q]
                    noise[i, q] = z
                    out[i, q] = below[i, q] + z
        return
    for i in range(mask.shape[0]):
        if not mask[i]:
            continue
        key, draw = keys[i], np.uint64(elapsed[i])
        for d in range(dims):
            noise[i, d] = 0
        for j in range((n_active + 3) // 4):
            w = draw_word(key, draw, n_words, j)
            for q in range(min(4, n_active - 4 * j)):
                k = 4 * j + q
                noise[i, active[k]] = normal_of(w, q, table) * std[i, k]
        for d in range(dims):
            out[i, d] = below[i, d] + noise[i, d]


# This module's compiled functions (COMPILED), their uncompiled source (PLAIN, each its
# ``py_func``) and kernels(): the one of the two the compiled switch selects now.
PLAIN, COMPILED, kernels = compiled.module_kernels(globals(), streams, compiled)


class GaussianObservationNoiseConfig(PerturbationConfig):
    """Arguments of ``sensor_noise``."""

    std: PerDimension = 0.0
    """Standard deviation of the additive white Gaussian noise, in the observation's units;
    one number for every dimension or a list with one per dimension."""

    @field_validator("std", mode="before")
    @classmethod
    def _check(cls, v: object) -> PerDimension:
        return scalar_or_list("std", v, minimum=0.0)

    def is_identity(self) -> bool:
        return not np.any(np.asarray(self.std))


class GaussianObservationNoiseKernel(Kernel[GaussianObservationNoiseConfig]):
    """Additive white Gaussian noise on the observation (``sensor_noise``).

    Args:
        std: standard deviation, observation units (scalar or one per dimension).

    Each step draws fresh noise from the episode's key; ``info["sensor_noise"]`` holds the
    noise added. Dimensions with noise get unbounded limits in the observation space.

    Example:
        >>> import gymnasium as gym, robustlab
        >>> from robustlab.wrappers import GaussianObservationNoise
        >>> env = GaussianObservationNoise(gym.make("robustlab/ContinuousCartPole-v1"),
        ...                                std=[0.01, 0, 0.002, 0])
        >>> obs, info = env.reset(seed=0)
        >>> info["sensor_noise"].shape  # the noise added to the first reading
        (4,)
    """

    name = "sensor_noise"
    family = "sensor"
    summary = "additive Gaussian noise on the observation"
    config_class = GaussianObservationNoiseConfig
    needs_box_observation = True

    @classmethod
    def can_group(cls, configs: Sequence[GaussianObservationNoiseConfig]) -> bool:
        return _can_share_draw([c.std for c in configs], 4)

    def __init__(self, config: GaussianObservationNoiseConfig, view: EnvView):
        super().__init__(config, view)
        space = view.observation_space
        stds = [per_dimension(self.name, "std", c.std, space.shape[0]) for c in self.configs]
        self.active = _drawn_dims(self, "std", [s > 0 for s in stds], 4)
        self.std = self.per_slot([s[self.active] for s in stds], space.dtype)
        """``(N, active)`` standard deviations."""
        self.noise = np.zeros((self.num_envs, space.shape[0]), dtype=space.dtype)
        self.words = np.zeros(self.num_envs, dtype=np.uint64)
        """``(N,)`` scratch of :func:`add_noise`."""
        self._every_slot = np.ones(self.num_envs, dtype=np.bool_)

    def observation_space(self, space: spaces.Space) -> spaces.Space:
        return _widen(space, self.active)

    def _add_noise(self, obs: np.ndarray, mask: BoolArray | None) -> None:
        """:func:`add_noise` of the slots ``mask`` of ``obs``, in place (None: every slot)."""
        compiled.call(
            kernels().add_noise,
            self.keys,
            self.elapsed,
            self._every_slot if mask is None else mask,
            mask is None,
            self.active,
            self.std,
            obs,
            self.noise,
            obs,
            NORMAL_TABLE,
            self.words,
        )

    def reset_observation(self, batch: StepBatch, mask: BoolArray) -> None:
        self._add_noise(batch.obs, np.asarray(mask, dtype=np.bool_))
        batch.record(self.name, self.noise)

    def after_step(self, batch: StepBatch, live: BoolArray) -> None:
        self.noise = np.empty_like(self.noise)  # a new array per step: infos are kept by users
        self._add_noise(batch.obs, None)
        batch.record(self.name, self.noise)


class BiasObservationConfig(PerturbationConfig):
    """Arguments of ``obs_bias``."""

    offset: PerDimension = 0.0
    """Constant offset added to the reading, observation units (scalar or per dimension)."""
    walk_std: PerDimension = 0.0
    """Standard deviation of the bias random walk's increment per step, observation units
    (scalar or per dimension); the walk starts at 0 at each reset."""

    @field_validator("offset", mode="before")
    @classmethod
    def _check_offset(cls, v: object) -> PerDimension:
        return scalar_or_list("offset", v, minimum=None)

    @field_validator("walk_std", mode="before")
    @classmethod
    def _check_walk(cls, v: object) -> PerDimension:
        return scalar_or_list("walk_std", v, minimum=0.0)

    def is_identity(self) -> bool:
        return not np.any(np.asarray(self.offset)) and not np.any(np.asarray(self.walk_std))


class BiasObservationKernel(Kernel[BiasObservationConfig]):
    """A sensor offset: constant, plus a random walk that drifts within the episode (``obs_bias``).

    Args:
        offset: constant bias, observation units (scalar or per dimension).
        walk_std: per-step increment std of the drifting part, observation units.

    The reading at step ``t`` is ``obs + offset + w_t`` with ``w_0 = 0`` and
    ``w_t = w_{t-1} + walk_std · z_t``; ``info["obs_bias"]`` holds ``offset + w_t``.

    Example:
        >>> import gymnasium as gym, robustlab
        >>> from robustlab.wrappers import BiasObservation
        >>> env = BiasObservation(gym.make("robustlab/ContinuousCartPole-v1"),
        ...                       offset=[0, 0, 0.01, 0])
        >>> obs, info = env.reset(seed=0)
        >>> info["obs_bias"].tolist()
        [0.0, 0.0, 0.01, 0.0]
    """

    name = "obs_bias"
    family = "sensor"
    summary = "constant sensor offset plus a bias that drifts as a random walk"
    config_class = BiasObservationConfig
    needs_box_observation = True

    @classmethod
    def can_group(cls, configs: Sequence[BiasObservationConfig]) -> bool:
        return _can_share_draw([c.walk_std for c in configs], 4)

    def __init__(self, config: BiasObservationConfig, view: EnvView):
        super().__init__(config, view)
        dims = view.observation_space.shape[0]
        offsets = [per_dimension(self.name, "offset", c.offset, dims) for c in self.configs]
        walk_stds = [per_dimension(self.name, "walk_std", c.walk_std, dims) for c in self.configs]
        self.walking = _drawn_dims(self, "walk_std", [w > 0 for w in walk_stds], 4)
        self.offset = self.per_slot(offsets)
        """``(N, dims)`` constant offsets."""
        self.offset_dims = np.any(np.asarray(offsets) != 0, axis=0)
        self.walk_std = self.per_slot([w[self.walking] for w in walk_stds])
        self.walk = np.zeros((self.num_envs, len(self.walking)))
        self.bias = self.offset.copy()
        self.dtype = view.observation_space.dtype

    def observation_space(self, space: spaces.Space) -> spaces.Space:
        return _widen(space, np.flatnonzero(self.offset_dims | self._walk_mask(space)))

    def _walk_mask(self, space: spaces.Space) -> np.ndarray:
        mask = np.zeros(space.shape[0], dtype=bool)
        mask[self.walking] = True
        return mask

    def reset(self, mask: BoolArray) -> None:
        index = rows(mask)
        self.walk[index] = 0.0
        self.bias[index] = self.offset[index]

    def reset_observation(self, batch: StepBatch, mask: BoolArray) -> None:
        index = rows(mask)
        batch.obs[index] += self.bias[index].astype(self.dtype)
        batch.record(self.name, self.bias)

    def after_step(self, batch: StepBatch, live: BoolArray) -> None:
        self.bias = self.bias.copy()  # a new array per step: infos are kept by users
        if len(self.walking):
            z = streams.normal(self.keys, self.elapsed, len(self.walking))
            self.walk += z * self.walk_std
            self.bias[:, self.walking] = self.offset[:, self.walking] + self.walk
        batch.obs += self.bias.astype(self.dtype)
        batch.record(self.name, self.bias)


class QuantizeObservationConfig(PerturbationConfig):
    """Arguments of ``quantize``."""

    resolution: PerDimension = 0.0
    """Quantisation step (one least-significant bit), observation units, scalar or per
    dimension; 0 leaves that dimension unquantised."""

    @field_validator("resolution", mode="before")
    @classmethod
    def _check(cls, v: object) -> PerDimension:
        return scalar_or_list("resolution", v, minimum=0.0)

    def is_identity(self) -> bool:
        return not np.any(np.asarray(self.resolution))


class QuantizeObservationKernel(Kernel[QuantizeObservationConfig]):
    """ADC-style quantisation: each reading is rounded to the nearest multiple of its resolution.

    Args:
        resolution: quantisation step, observation units (scalar or per dimension, 0 = off).

    ``info["quantize"]`` holds the quantisation error (quantised − true reading).

    Example:
        >>> import gymnasium as gym, robustlab
        >>> from robustlab.wrappers import QuantizeObservation
        >>> env = QuantizeObservation(gym.make("robustlab/ContinuousCartPole-v1"), resolution=0.001)
        >>> obs, info = env.reset(seed=0)
        >>> bool(abs(info["quantize"]).max() <= 0.0005)  # at most half a step off
        True
    """

    name = "quantize"
    family = "sensor"
    summary = "ADC-style quantisation of the observation"
    config_class = QuantizeObservationConfig
    needs_box_observation = True

    def __init__(self, config: QuantizeObservationConfig, view: EnvView):
        super().__init__(config, view)
        space = view.observation_space
        dims = space.shape[0]
        res = [per_dimension(self.name, "resolution", c.resolution, dims) for c in self.configs]
        self.active = np.flatnonzero(np.any(np.asarray(res) > 0, axis=0))
        self.resolution = self.per_slot([r[self.active] for r in res])
        """``(N, active)`` quantisation steps (0: that slot leaves that dimension alone)."""
        self.some_off = bool((self.resolution == 0).any())
        self.error = np.zeros((self.num_envs, space.shape[0]), dtype=space.dtype)

    def _quantize(self, batch: StepBatch, index: slice | BoolArray) -> None:
        obs = batch.obs
        raw = obs[index][:, self.active]
        resolution = self.resolution[index]
        with np.errstate(divide="ignore", invalid="ignore"):
            q = np.round(raw / resolution) * resolution
        if self.some_off:
            q = np.where(resolution > 0, q, raw)
        quantised = q.astype(obs.dtype)
        block = obs[index]
        block[:, self.active] = quantised
        obs[index] = block
        err = np.zeros_like(block)
        err[:, self.active] = quantised - raw
        self.error = self.error.copy()  # a new array per step: infos are kept by users
        self.error[index] = err
        batch.record(self.name, self.error)

    def reset_observation(self, batch: StepBatch, mask: BoolArray) -> None:
        self._quantize(batch, rows(mask))

    def after_step(self, batch: StepBatch, live: BoolArray) -> None:
        self._quantize(batch, slice(None))


class DropObservationConfig(PerturbationConfig):
    """Arguments of ``dropout``."""

    probability: float = Field(0.0, ge=0.0, le=1.0)
    """Probability per step that a reading (each dimension on its own) starts being lost."""
    duration: int = Field(1, ge=1)
    """How long a loss lasts, steps."""
    mode: Literal["hold", "zero"] = "hold"
    """What the agent reads meanwhile: the last delivered value ("hold") or 0 ("zero")."""
    independent: bool = True
    """Lose each dimension on its own (True) or the whole observation at once (False)."""

    def is_identity(self) -> bool:
        return self.probability == 0.0

    def horizon_issues(self, episode_steps: int, time_step: float | None) -> list[HorizonIssue]:
        """A loss longer than the episode is an error: ``duration = episode_steps`` already
        means "lost for the rest of the episode"."""
        if self.duration <= episode_steps:
            return []
        return [
            HorizonIssue(
                "duration",
                f"a loss of {self.duration} steps is longer than the episode "
                f"({episode_steps} steps); expected at most {episode_steps} "
                "(a reading lost for the rest of the episode)",
                error=True,
            )
        ]


class DropObservationKernel(Kernel[DropObservationConfig]):
    """Readings lost for a while (``dropout``): held at the last value, or read as zero.

    Args:
        probability: per step and dimension, chance that a loss starts (none on the first
            observation of an episode).
        duration: steps a loss lasts.
        mode: "hold" (the agent reads the last delivered value) or "zero".
        independent: per dimension (True) or whole observation (False).

    ``info["dropout"]`` is the ``(N, dims)`` mask of lost readings. With duration ``d`` the
    long-run fraction of lost readings is ``p·d / (p·d + 1 − p)``.

    Example:
        >>> import gymnasium as gym, robustlab
        >>> from robustlab.wrappers import DropObservation
        >>> env = DropObservation(gym.make("robustlab/ContinuousCartPole-v1"), probability=0.01)
        >>> obs, info = env.reset(seed=0)
        >>> info["dropout"].tolist()  # nothing is lost on the first observation
        [False, False, False, False]
    """

    name = "dropout"
    family = "sensor"
    summary = "readings lost for a while (hold the last value, or zero)"
    config_class = DropObservationConfig
    needs_box_observation = True

    @classmethod
    def can_group(cls, configs: Sequence[DropObservationConfig]) -> bool:
        return len(set(_independent(configs))) == 1

    def __init__(self, config: DropObservationConfig, view: EnvView):
        super().__init__(config, view)
        warn_beyond_episode(self.name, self.configs, view.env)
        space = view.observation_space
        dims = space.shape[0]
        independent = self.shared("independent", _independent(self.configs))
        self.draw_dims = dims if independent else 1
        self.threshold = self.per_slot(
            [streams.probability_threshold(c.probability) for c in self.configs], np.uint64
        )[:, None]
        self.duration = self.per_slot([c.duration for c in self.configs], np.int64)[:, None]
        hold = [c.mode == "hold" for c in self.configs]
        self.hold = None if all(hold) or not any(hold) else self.per_slot(hold, bool)[:, None]
        self.all_hold = all(hold)
        self.remaining = np.zeros((self.num_envs, dims), dtype=np.int64)
        self.last = np.zeros((self.num_envs, dims), dtype=space.dtype)
        self.dropped = np.zeros((self.num_envs, dims), dtype=bool)

    def reset(self, mask: BoolArray) -> None:
        index = rows(mask)
        self.remaining[index] = 0
        self.dropped[index] = False

    def reset_observation(self, batch: StepBatch, mask: BoolArray) -> None:
        index = rows(mask)
        self.last[index] = batch.obs[index]
        batch.record(self.name, self.dropped)

    def after_step(self, batch: StepBatch, live: BoolArray) -> None:
        bits = streams.uniform_bits(self.keys, self.elapsed, self.draw_dims)
        starts = (self.remaining == 0) & (bits < self.threshold)
        self.remaining = np.where(starts, self.duration, self.remaining)
        dropped = self.remaining > 0
        self.remaining -= dropped
        if self.hold is not None:
            held = np.where(self.hold, self.last, np.zeros_like(self.last))
        else:
            held = self.last if self.all_hold else np.zeros_like(self.last)
        obs = np.where(dropped, held, batch.obs)
        batch.obs[...] = obs
        self.last[...] = obs
        self.dropped = dropped
        batch.record(self.name, self.dropped)


def _independent(configs: Sequence[DropObservationConfig]) -> list[bool]:
    """``independent`` of the groups that lose readings (it decides what is drawn; a
    zero-level group draws nothing that matters, so it may differ)."""
    on = [c for c in configs if not c.is_identity()] or list(configs)
    return [c.independent for c in on]
