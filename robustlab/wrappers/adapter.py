"""The adapter side of a perturbation: its kernel seen as a gymnasium Wrapper or VectorWrapper.

The two base classes only move arrays in and out, seed the kernel's keys and notice which slots
start a new episode (gymnasium's three autoreset modes); :func:`wrapper_classes` makes the public
pair of a kernel, which the registry names after it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper
from gymnasium.vector.utils import batch_space

from robustlab import streams
from robustlab.wrappers import fused
from robustlab.wrappers.config import PerturbationConfig, PerturbationError, parse_config
from robustlab.wrappers.info import info_rows, merge_info, split_same_step
from robustlab.wrappers.kernel import Kernel, StepBatch
from robustlab.wrappers.views import BatchView, BoolArray, SingleView

__all__ = [
    "PerturbationVectorWrapper",
    "PerturbationWrapper",
    "SlotKeys",
    "check_actions",
    "wrapper_classes",
]


def check_actions(actions: Any, space: spaces.Space, num_envs: int) -> np.ndarray:
    """A batch of actions as an array, checked against one env's action space before any
    kernel reads it (a refused batch changes nothing).

    Box: shape ``(N, *space.shape)`` (or ``(N,)`` for a space of one value) and real numbers,
    so a ``(2N, 1)`` or ``(N, k)`` batch is refused rather than reshaped. Discrete: shape
    ``(N,)`` (or ``(N, 1)``) of integers in the space. Other spaces pass unchecked.
    """
    a = np.asarray(actions)
    if isinstance(space, spaces.Box):
        shape = (num_envs, *space.shape)
        extra = (num_envs,) if space.shape == (1,) else None
    elif isinstance(space, spaces.Discrete):
        shape, extra = (num_envs,), (num_envs, 1)
    else:
        return a
    if a.shape != shape and a.shape != extra:
        alternative = "" if extra is None else f" or {extra}"
        raise ValueError(
            f"actions: expected shape {shape}{alternative} for {num_envs} env(s), got {a.shape}"
        )
    if a.dtype.kind not in "biuf":
        raise TypeError(f"actions: expected real numbers, got dtype {a.dtype}")
    if isinstance(space, spaces.Discrete):
        low, high = int(space.start), int(space.start + space.n)
        inside = (a >= low) & (a < high) & (a == np.floor(a))
        if not inside.all():
            raise ValueError(
                f"actions: expected integers in [{low}, {high}), got {a[~inside].ravel()[0]!r}"
            )
    return a


class SlotKeys:
    """Per-slot stream keys: seeded from the episode seed, advanced by ``next_keys`` at resets."""

    def __init__(self, stream: str, num_envs: int):
        self.stream = stream
        self.keys = np.zeros(num_envs, dtype=np.uint64)
        self._started = False

    def reset(self, seed: Any, mask: BoolArray) -> None:
        """Keys for a reset of the slots in ``mask`` with gymnasium's ``seed`` convention."""
        if seed is None and self._started:
            self.advance(mask)
            return
        if seed is None:  # never seeded: one fresh entropy draw, then a deterministic chain
            seed = int(np.random.default_rng().integers(2**62))
        fresh = streams.stream_keys(streams.keys_from_seed(seed, len(self.keys)), self.stream)
        if self._started:
            self.keys[mask] = fresh[mask]
        else:  # every slot gets a key: slots reset later by a mask follow their own chains
            self.keys[:] = fresh
        self._started = True

    def advance(self, mask: BoolArray) -> None:
        """The next episode's keys for the slots in ``mask``."""
        index = np.flatnonzero(mask)
        self.keys[index] = streams.next_keys(self.keys[index])


def _resolve_config(kernel_class: type[Kernel], config: Any, arguments: dict) -> Any:
    if config is not None and arguments:
        raise PerturbationError(f"{kernel_class.name}: give a config or arguments, not both")
    return parse_config(kernel_class.name, kernel_class.config_class, config or arguments)


def _detach(kernel: Kernel) -> None:
    """Give the kernel its own copies of its arrays, so that a reset cannot alter what an
    earlier step returned in ``info``."""
    for name, value in vars(kernel).items():
        if name == "keys":
            continue
        if isinstance(value, np.ndarray):
            setattr(kernel, name, value.copy())
        elif isinstance(value, dict) and all(isinstance(v, np.ndarray) for v in value.values()):
            setattr(kernel, name, {k: v.copy() for k, v in value.items()})


class PerturbationWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Base of the single-env wrappers: a kernel on a batch of one."""

    kernel_class: ClassVar[type[Kernel]]

    def __init__(
        self, env: gym.Env, config: Any = None, *, stream: str | None = None, **arguments: Any
    ):
        cfg = _resolve_config(self.kernel_class, config, arguments)
        self.kernel_class.check_stack(env)
        gym.utils.RecordConstructorArgs.__init__(self, stream=stream, **cfg.model_dump())
        gym.Wrapper.__init__(self, env)
        self.config = cfg
        self.kernel = self.kernel_class(cfg, SingleView(env))
        self.identity = cfg.is_identity()
        """At zero level the wrapper passes everything through untouched (and records nothing)."""
        self._keys = SlotKeys(stream or self.kernel_class.name, 1)
        self.kernel.keys = self._keys.keys
        self.observation_space = self.kernel.observation_space(env.observation_space)
        self._all = np.ones(1, dtype=bool)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        if self.identity:
            return self.env.reset(seed=seed, options=options)
        kernel = self.kernel
        _detach(kernel)
        obs, info = self.env.reset(seed=seed, options=options)
        self._keys.reset(seed, self._all)
        kernel.elapsed[:] = 0
        kernel.reset(self._all)
        batch = StepBatch(np.asarray(obs)[None], info=dict(info), resetting=True)
        kernel.reset_observation(batch, self._all)
        return batch.obs[0], _single_info(batch)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self.identity:
            return self.env.step(action)
        kernel, live = self.kernel, self._all
        batch_of_one = check_actions(np.asarray(action)[None], self.env.action_space, 1)
        kernel.elapsed += 1
        action = kernel.action(batch_of_one, live)[0]
        kernel.before_step(live)
        obs, reward, terminated, truncated, info = self.env.step(action)
        batch = StepBatch(
            np.asarray(obs)[None],
            np.array([reward], dtype=np.float64),
            np.array([terminated]),
            np.array([truncated]),
            dict(info),
        )
        kernel.after_step(batch, live)
        return (
            batch.obs[0],
            float(batch.reward[0]),
            bool(batch.terminated[0]),
            bool(batch.truncated[0]),
            _single_info(batch),
        )


def _row(value: Any) -> Any:
    return value[0].copy() if isinstance(value, np.ndarray) and value.ndim > 1 else value[0]


def _single_info(batch: StepBatch) -> dict[str, Any]:
    info = batch.info
    for key, value in {**batch.records, **batch.reset_records}.items():
        info[key] = (
            {k: _row(v) for k, v in value.items()} if isinstance(value, dict) else _row(value)
        )
    for _, reason in batch.failures:
        info["failure"] = reason
    return info


def _group_configs(
    kernel_class: type[Kernel], config: Any, groups: Sequence[Any] | None, arguments: dict
) -> tuple[tuple[PerturbationConfig, ...], dict[str, Any]]:
    """The validated configs, one per group (one group unless ``groups`` is given), and the
    constructor arguments gymnasium records to rebuild the wrapper."""
    if groups is None:
        cfg = _resolve_config(kernel_class, config, arguments)
        return (cfg,), cfg.model_dump()
    if config is not None or arguments:
        raise PerturbationError(
            f"{kernel_class.name}: give groups, or a config or arguments, not both"
        )
    configs = tuple(parse_config(kernel_class.name, kernel_class.config_class, g) for g in groups)
    return configs, {"groups": [c.model_dump() for c in configs]}


class PerturbationVectorWrapper(VectorWrapper, gym.utils.RecordConstructorArgs):
    """Base of the batched wrappers: a kernel on the N slots of a vector env.

    With gymnasium's default ``NEXT_STEP`` autoreset, the slots that ended in the previous step
    are reset by the env during this one; the wrapper resets their state and keys then, so every
    slot follows exactly what a single env reset by hand would. ``SAME_STEP`` (the first
    observation at once, the last in ``info["final_obs"]``, the finished step's info in
    ``info["final_info"]``) and ``DISABLED`` (resets through
    ``reset(options={"reset_mask": ...})``; the slots outside the mask keep their last
    observation) work too. ``info`` follows gymnasium's vector contract in every mode: each key
    ``k`` has a mask ``_k`` of the slots it belongs to, exactly as gymnasium's ``SyncVectorEnv``
    over the single-env wrapper gives it.
    """

    kernel_class: ClassVar[type[Kernel]]

    def __init__(
        self,
        env: VectorEnv,
        config: Any = None,
        *,
        stream: str | None = None,
        groups: Sequence[Any] | None = None,
        **arguments: Any,
    ):
        configs, recorded = _group_configs(self.kernel_class, config, groups, arguments)
        self.kernel_class.check_stack(env)
        gym.utils.RecordConstructorArgs.__init__(self, stream=stream, **recorded)
        VectorWrapper.__init__(self, env)
        mode = AutoresetMode(env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP))
        self._next_step = mode is AutoresetMode.NEXT_STEP
        self._same_step = mode is AutoresetMode.SAME_STEP
        self.config = configs[0] if configs else None
        self.configs = configs
        """One config per group of slots (one group unless built with ``groups``)."""
        self.kernel = self.kernel_class(
            configs if groups is not None else configs[0], BatchView(env)
        )
        self.identity = all(c.is_identity() for c in configs)
        n = env.num_envs
        self._keys = SlotKeys(stream or self.kernel_class.name, n)
        self.kernel.keys = self._keys.keys
        self.single_observation_space = self.kernel.observation_space(env.single_observation_space)
        self.observation_space = batch_space(self.single_observation_space, n)
        self._all = np.ones(n, dtype=bool)
        self._pending = np.zeros(n, dtype=bool)
        self._ended_here = np.zeros(n, dtype=bool)
        self._last_obs: np.ndarray | None = None
        """The observations last returned: a masked reset keeps them outside the mask."""
        self._fused: fused.FusedStack | bool | None = None
        """This wrapper and those below in one compiled call (:mod:`robustlab.wrappers.fused`),
        False where they cannot fuse; None until the first step."""

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if self.identity:
            return self.env.reset(seed=seed, options=options)
        kernel = self.kernel
        given = (options or {}).get("reset_mask")
        mask = self._all if given is None else np.asarray(given, dtype=bool)
        _detach(kernel)
        obs, info = self.env.reset(seed=seed, options=options)
        obs = np.array(obs, order="C")  # a copy: the rows outside the mask are put back
        if given is not None and self._last_obs is not None:
            np.copyto(obs, self._last_obs, where=~mask[:, None])
        self._keys.reset(seed, mask)
        kernel.elapsed[mask] = 0
        kernel.reset(mask)
        batch = StepBatch(obs, info=info, resetting=True)
        kernel.reset_observation(batch, mask)
        self._pending[mask] = False
        self._ended_here[mask] = False
        self._last_obs = batch.obs.copy()
        return batch.obs, merge_info(info, _records_info(batch.reset_records, mask))

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """A step under ``NEXT_STEP`` or ``DISABLED`` autoreset (``SAME_STEP``:
        :meth:`_step_same`)."""
        if self.identity:
            return self.env.step(actions)
        if fused.is_fused():
            if self._fused is None:
                self._fused = fused.plan(self) or False
            if self._fused:
                return self._fused.step(actions)
        actions = check_actions(actions, self.env.single_action_space, self.num_envs)
        if self._same_step:
            return self._step_same(actions)
        kernel = self.kernel
        resetting = self._pending
        any_reset = self._next_step and bool(resetting.any())
        live = ~resetting if any_reset else self._all
        if any_reset:
            kernel.elapsed += live
        else:
            kernel.elapsed += 1
        actions = kernel.action(actions, live)
        kernel.before_step(live)
        obs, reward, terminated, truncated, info = self.env.step(actions)
        # Row-wise work on a column-major (N, D) array is several times slower: copy once.
        obs = np.ascontiguousarray(obs)
        reward = np.asarray(reward, dtype=np.float64)
        if self._next_step and self._ended_here.any():
            info = self._restart_ended_here(obs, reward, terminated, truncated, info)
        # Otherwise the env below's info already holds step info for the live slots and reset
        # info for those it autoreset (gymnasium's masks say which).
        batch = StepBatch(obs, reward, terminated, truncated, info)
        if any_reset:
            # Kernels work on every row (boolean indexing of N rows costs more than the maths);
            # the rows that hold a first observation get it back before reset_observation.
            first = np.flatnonzero(resetting)
            first_obs, first_reward = obs[first], reward[first]
        kernel.after_step(batch, live)
        if any_reset:
            batch.obs[first] = first_obs
            batch.reward[first] = first_reward
            batch.begin_reset(keep_step_records=False)  # the slots of the two do not overlap
            self._keys.advance(resetting)
            kernel.elapsed[resetting] = 0
            kernel.reset(resetting)
            kernel.reset_observation(batch, resetting)
        self._ended_here = (
            batch.ended_here if batch.ended_here is not None else np.zeros_like(self._all)
        )
        if self._next_step:
            self._pending = batch.terminated | batch.truncated
        info = self._step_info(batch, live, resetting if any_reset else None)
        self._last_obs = batch.obs.copy()
        return batch.obs, batch.reward, batch.terminated, batch.truncated, info

    def _restart_ended_here(
        self,
        obs: np.ndarray,
        reward: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        info: dict[str, Any],
    ) -> dict[str, Any]:
        """Under ``NEXT_STEP``: the episodes this wrapper ended last step, which the env below
        did not see end, are reset now, so that they restart exactly as an autoreset would
        (reward 0, first observation, the reset's info in place of the env's step info).
        Edits the step's arrays in place; returns the step's info."""
        ended_here = self._ended_here
        first_obs, first_info = self.env.reset(options={"reset_mask": ended_here})
        obs[ended_here] = np.asarray(first_obs)[ended_here]
        reward[ended_here] = 0
        terminated[ended_here] = False
        truncated[ended_here] = False
        return merge_info(info_rows(info, ~ended_here), info_rows(first_info, ended_here))

    def _step_same(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """A step under ``SAME_STEP`` autoreset: finished slots come back already reset, their
        last observation in ``info["final_obs"]`` and their step's info in
        ``info["final_info"]``; the kernel sees that last observation and that info as the
        step's, then the first observation of the new episode."""
        kernel = self.kernel
        kernel.elapsed += 1
        actions = kernel.action(actions, self._all)
        kernel.before_step(self._all)
        obs, reward, terminated, truncated, info = self.env.step(actions)
        obs = np.array(obs, order="C")  # a copy: rows of finished slots are swapped below
        reward = np.asarray(reward, dtype=np.float64)
        finished = np.asarray(terminated | truncated, dtype=bool)
        done = np.flatnonzero(finished)
        first_obs = obs[done]
        reset_info: dict[str, Any] = {}
        if len(done):
            obs[done] = _rows_of(info["final_obs"], done)
            info, reset_info = split_same_step(info, finished)
        batch = StepBatch(obs, reward, terminated, truncated, info)
        kernel.after_step(batch, self._all)
        ended = batch.ended_here
        if ended is not None and ended.any():
            # Episodes a kernel ended, which the env below carries on: keep their true final
            # state (what reward shaping reads), then reset them here.
            state = kernel.view.state()
            if state is not None:
                final_state = {"final_state": np.array(state), "_final_state": ended.copy()}
                batch.info = merge_info(batch.info, final_state)
            reset_obs, more_info = self.env.reset(options={"reset_mask": ended})
            reset_info = merge_info(reset_info, info_rows(more_info, ended))
            more = np.flatnonzero(ended)
            done = np.concatenate([done, more])
            first_obs = np.concatenate([first_obs, np.asarray(reset_obs)[more]])
        resetting = np.zeros_like(self._all)
        if len(done):
            resetting[done] = True
            final = batch.obs.copy()
            batch.obs[done] = first_obs
            batch.begin_reset()
            self._keys.advance(resetting)
            kernel.elapsed[done] = 0
            kernel.reset(resetting)
            kernel.reset_observation(batch, resetting)
        info = self._step_info(batch, self._all)
        if len(done):
            info = self._same_step_info(info, reset_info, batch, resetting, final)
        self._last_obs = batch.obs.copy()
        return batch.obs, batch.reward, batch.terminated, batch.truncated, info

    def _same_step_info(
        self,
        info: dict[str, Any],
        reset_info: dict[str, Any],
        batch: StepBatch,
        resetting: BoolArray,
        final: np.ndarray,
    ) -> dict[str, Any]:
        """A SAME_STEP info for a step in which the slots of ``resetting`` finished: their
        step's info under ``final_info``, their last observation (rows of ``final``) under
        ``final_obs``, and the new episodes' reset info (the env's and the kernel's) at the top
        level, as gymnasium's vector envs give it."""
        final_state = {k: info.pop(k) for k in ("final_state", "_final_state") if k in info}
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in np.flatnonzero(resetting):
            final_obs[i] = final[i]
        reset_info = merge_info(reset_info, _records_info(batch.reset_records, resetting))
        return {
            **merge_info(info_rows(info, ~resetting), reset_info),
            "final_obs": final_obs,
            "_final_obs": resetting,
            "final_info": info_rows(info, resetting),
            "_final_info": resetting.copy(),
            **final_state,
        }

    def _step_info(
        self, batch: StepBatch, stepped: BoolArray, reset: BoolArray | None = None
    ) -> dict[str, Any]:
        """The step's info: the env below's, this kernel's records (for the slots that
        ``stepped``, and for those ``reset`` in the same step under NEXT_STEP) and the
        failures it declared."""
        if reset is None:
            records = _records_info(batch.records, stepped)
        else:
            # A kernel's record holds every slot's current value: a key recorded in both
            # phases is the reset one (an edited copy, or the same array edited in place).
            records = _records_info(batch.records, stepped, batch.reset_records, reset)
        info = merge_info(batch.info, records)
        for mask, reason in batch.failures:
            old = info.get("failure")
            failure = (
                np.full(self.num_envs, "", dtype=object) if old is None else old.astype(object)
            )
            failure[mask] = reason
            info["failure"] = failure.astype(str)
            info["_failure"] = info.get("_failure", np.zeros_like(mask)) | mask
        return info


def _records_info(
    records: dict[str, Any],
    mask: BoolArray,
    reset_records: dict[str, Any] | None = None,
    reset_mask: BoolArray | None = None,
) -> dict[str, Any]:
    """Kernel records as a vector info dict whose keys belong to the slots in ``mask`` (and,
    for ``reset_records``, to those in ``reset_mask``; a key in both has the union)."""
    masks = {key: mask for key in records} if mask.any() else {}
    values = {key: records[key] for key in masks}
    if reset_records and reset_mask is not None and reset_mask.any():
        for key, value in reset_records.items():
            masks[key] = masks[key] | reset_mask if key in masks else reset_mask
            values[key] = value
    info: dict[str, Any] = {}
    for key, value in values.items():
        m = masks[key]
        if isinstance(value, dict):
            value = {**value, **{f"_{k}": m for k in value}}
        info[key] = value
        info[f"_{key}"] = m
    return info


def _rows_of(final_obs: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Rows of ``info["final_obs"]``: an array, or gymnasium's object array of observations."""
    if final_obs.dtype == object:
        return np.stack([np.asarray(final_obs[i]) for i in index])
    return final_obs[index]


def wrapper_classes(
    kernel_class: type[Kernel],
) -> tuple[type[PerturbationWrapper], type[PerturbationVectorWrapper]]:
    """The public single-env and batched wrapper classes of a kernel: ``X`` and ``XVector`` for
    a kernel ``XKernel``, documented by the kernel's docstring (which holds the example).

    Both live in the ``robustlab.wrappers`` namespace (``__module__``), where the registry puts
    them, so gymnasium's ``env.spec.make()`` and pickling find them by name.
    """
    kernel_name = kernel_class.__name__
    if not kernel_name.endswith("Kernel") or kernel_name == "Kernel":
        raise TypeError(f"a kernel class's name must end in 'Kernel', got {kernel_name!r}")
    name = kernel_name.removesuffix("Kernel")
    doc = (kernel_class.__doc__ or "").rstrip()

    def make(class_name: str, base: type, doc: str) -> type:
        return type(
            class_name,
            (base,),
            {
                "kernel_class": kernel_class,
                "__module__": "robustlab.wrappers",
                "__qualname__": class_name,
                "__doc__": doc,
            },
        )

    single = make(name, PerturbationWrapper, f"{doc}\n")
    vector = make(
        f"{name}Vector",
        PerturbationVectorWrapper,
        f"Batched (``VectorWrapper``) twin of :class:`{name}`; slot ``i`` seeded ``s`` equals "
        f"a single env seeded ``s + i``.\n\n    {doc.lstrip()}\n",
    )
    return single, vector
