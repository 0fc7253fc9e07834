"""The batched cart-pole (gymnasium ``VectorEnv``): N plants stepped by one call of the physics.

A step is one call of the compiled :func:`robustlab.envs.compiled.vector_step` (actions to
forces, the Euler step, failure codes, observations and NEXT_STEP's autoresets, their episode
keys and initial states included, in one pass);
``ROBUSTLAB_COMPILED=0`` runs the same source uncompiled.

Env ``i`` of a batch reset with ``seed=s`` follows exactly the trajectory of a single
:class:`~robustlab.envs.cartpole.CartPoleEnv` reset with ``seed=s + i`` and given the same actions,
across autoresets too, because both draw their initial states from the same episode keys.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from robustlab import streams
from robustlab.envs import compiled
from robustlab.envs.cartpole import (
    ActionMode,
    action_space,
    bad_discrete_action,
    checked_actions,
    initial_states,
    observation_space,
    observe,
)
from robustlab.envs.dynamics import FAILURE_NAMES, outside_limits_rows
from robustlab.envs.params import CartPoleParams, ParamBatch

_NAME_WORDS = FAILURE_NAMES.view(np.uint64).reshape(len(FAILURE_NAMES), -1)
""":data:`FAILURE_NAMES` as 64-bit words (its 40-byte items are five), one row per code."""


def failure_names(codes: np.ndarray, kernels) -> np.ndarray:
    """``FAILURE_NAMES[codes]``: zeros (the empty name, and zero pages that cost nothing until
    read), then the names of the few failed envs written word by word by a compiled loop
    (numpy's indexing of a unicode array costs several times more)."""
    out = np.zeros((len(codes), _NAME_WORDS.shape[1]), dtype=np.uint64)
    kernels.failure_names(codes, _NAME_WORDS, out)
    return out.view(FAILURE_NAMES.dtype).reshape(len(codes))


def parse_autoreset_mode(mode: AutoresetMode | str) -> AutoresetMode:
    """``AutoresetMode`` from itself or a name such as ``"next_step"``, ``"SameStep"``."""
    if isinstance(mode, AutoresetMode):
        return mode
    wanted = str(mode).replace("_", "").lower()
    for member in AutoresetMode:
        if wanted in (member.value.lower(), member.name.replace("_", "").lower()):
            return member
    raise ValueError(
        f"autoreset_mode: expected one of next_step, same_step, disabled, got {mode!r}"
    )


class CartPoleVectorEnv(VectorEnv):
    """N cart-poles, each with its own (replaceable) parameters, stepped in one batch.

    Args:
        num_envs: number of cart-poles N.
        params: one ``CartPoleParams`` for all, or one per env.
        action_mode: ``"continuous"`` (Box [-1, 1] times ``force_max``) or ``"discrete"``.
        max_episode_steps: episodes are truncated after this many steps.
        autoreset_mode: gymnasium's ``NEXT_STEP`` (default) or ``SAME_STEP`` (the reset
            observation is returned at once and the last one is in ``info["final_obs"]``), or
            ``DISABLED`` (call ``reset(options={"reset_mask": ...})`` yourself).
        **param_overrides: fields of ``CartPoleParams`` to change for all envs.

    ``params`` is a :class:`ParamBatch`; its arrays may be changed between steps, and so may
    ``external_force`` (N, per env, added to the actuator's force).

    The info dicts follow gymnasium's vector contract: every key ``k`` comes with a boolean
    mask ``_k`` of the envs that have it. ``reset`` gives ``episode_key`` (uint64) for the
    envs it reset; the others keep their last observation. ``step`` gives ``force`` (the
    actuator's, N, float64) for the envs that stepped and ``failure`` ("angle", "position" or
    "non_finite") for those that terminated; under NEXT_STEP the envs it autoresets have
    ``episode_key`` instead. Under SAME_STEP the finished envs' step info is in
    ``info["final_info"]`` (mask ``_final_info``), their last observation in gymnasium's object
    array ``info["final_obs"]``, their true float64 state before the reset in
    ``info["final_state"]`` (``(N, 4)``, robustlab's addition) and the top level holds their
    reset info. Rewards are float64 (1 per step, 0 on a NEXT_STEP reset step), as gymnasium's
    own vector envs return them.

    Only the batched interface is offered: no per-env ``call``, ``get_attr``, ``set_attr``
    (the parameters are the :attr:`params` arrays) and no ``render``.

    Example:
        >>> import gymnasium as gym, numpy as np, robustlab
        >>> envs = gym.make_vec("robustlab/ContinuousCartPole-v1", num_envs=3,
        ...                     vectorization_mode="vector_entry_point")
        >>> obs, info = envs.reset(seed=0)
        >>> obs.shape
        (3, 4)
    """

    metadata = {"render_modes": [], "render_fps": 50, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        params: CartPoleParams | Sequence[CartPoleParams] | None = None,
        action_mode: ActionMode = "continuous",
        max_episode_steps: int = 500,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        **param_overrides: float,
    ):
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps: expected >= 1, got {max_episode_steps}")
        base = params if params is not None else CartPoleParams()
        if param_overrides:
            base = (
                base.replace(**param_overrides)
                if isinstance(base, CartPoleParams)
                else [p.replace(**param_overrides) for p in base]
            )
        self.num_envs = num_envs
        self.params = ParamBatch(base, num_envs)
        self.action_mode = action_mode
        self.max_episode_steps = max_episode_steps
        self.autoreset_mode = parse_autoreset_mode(autoreset_mode)
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        first = base if isinstance(base, CartPoleParams) else base[0]
        self.single_observation_space = observation_space(first)
        self.single_action_space = action_space(action_mode)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)

        self._rows = np.zeros((4, num_envs))
        self.external_force = np.zeros(num_envs)
        """Force on the cart from outside (pushes), N, added to the actuator's in every step;
        ``info["force"]`` stays the actuator's own."""
        self.episode_keys = np.zeros(num_envs, dtype=np.uint64)
        """The key of each env's current episode (see :mod:`robustlab.streams`)."""
        self.elapsed_steps = np.zeros(num_envs, dtype=np.int64)
        self._needs_reset = np.zeros(num_envs, dtype=bool)
        self._seeded = False
        self._no_reset = np.zeros(num_envs, dtype=bool)
        self._all = np.ones(num_envs, dtype=bool)

    @property
    def state(self) -> np.ndarray:
        """The float64 states ``(N, 4)`` (a writable view of the env's own arrays)."""
        return self._rows.T

    @state.setter
    def state(self, value: np.ndarray) -> None:
        self._rows = np.array(np.asarray(value, dtype=np.float64).reshape(self.num_envs, 4).T)

    def reset(
        self,
        *,
        seed: int | Sequence[int] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all envs, or those in ``options["reset_mask"]``.

        ``seed`` is an int (env ``i`` gets ``seed + i``) or one int per env. Without a seed each
        env moves on to the next key of its own chain. ``options["state"]`` sets the ``(N, 4)``
        initial states.
        """
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        mask = np.ones(self.num_envs, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if mask.shape != (self.num_envs,):
            raise ValueError(f"reset_mask: expected shape ({self.num_envs},), got {mask.shape}")
        if seed is not None:
            super().reset(seed=int(np.asarray(seed).ravel()[0]))
            keys = streams.keys_from_seed(seed, self.num_envs)
            # The first reset gives every slot a key, so that slots reset later by a mask
            # follow their own chains (never a shared one from the zero key).
            if self._seeded:
                self.episode_keys[mask] = keys[mask]
            else:
                self.episode_keys[:] = keys
            self._seeded = True
        elif not self._seeded:
            super().reset(seed=None)
            start = int(self.np_random.integers(2**62))
            self.episode_keys[:] = streams.keys_from_seed(start, self.num_envs)
            self._seeded = True
        else:
            self.episode_keys[mask] = streams.next_keys(self.episode_keys[mask])
        if "state" in options:
            self.state[mask] = self._option_states(options["state"])[mask]
        else:
            self.state[mask] = initial_states(self.episode_keys[mask])
        self.elapsed_steps[mask] = 0
        self._needs_reset[mask] = False
        info = {"episode_key": self.episode_keys.copy(), "_episode_key": mask.copy()}
        # Envs outside the mask keep their last observation, which is their state as float32
        # (zeros where it stopped being representable).
        non_finite = bool(outside_limits_rows(self._rows, self.params).any())
        return observe(self._rows, non_finite), info

    def _option_states(self, value: Any) -> np.ndarray:
        """``options["state"]``: one state ``(4,)`` for every env, or ``(N, 4)``."""
        states = np.asarray(value, dtype=np.float64)
        if states.shape == (4,) or states.shape == (1, 4):
            return np.tile(states.reshape(1, 4), (self.num_envs, 1))
        if states.shape != (self.num_envs, 4):
            raise ValueError(
                f"options['state']: expected shape (4,) or ({self.num_envs}, 4), got {states.shape}"
            )
        return states

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        a = checked_actions(actions, self.action_mode, self.num_envs)
        resetting, any_resetting = self.step_resetting()
        outputs = self.step_outputs()
        kernels = compiled.kernels()
        failed = compiled.call(kernels.vector_step, *self.step_arguments(a, resetting), *outputs)
        return self.finish_step(a, outputs, failed, resetting, any_resetting, kernels)

    # The pieces of a step, which robustlab.wrappers.fused calls around its own compiled pass.

    def step_resetting(self) -> tuple[np.ndarray, bool]:
        """The ``(N,)`` mask of the envs that NEXT_STEP autoresets in this step (a zero mask
        when none does), and whether any does."""
        resetting = self._needs_reset
        any_resetting = self.autoreset_mode is AutoresetMode.NEXT_STEP and bool(resetting.any())
        return (resetting, True) if any_resetting else (self._no_reset, False)

    def pending_resets(self) -> np.ndarray:
        """The ``(N,)`` mask of the envs that NEXT_STEP autoresets in the next step (all unset
        when none does), without the check of whether any does that :meth:`step_resetting`
        makes (the fused step counts them in its compiled pass)."""
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            return self._needs_reset
        return self._no_reset

    def step_outputs(self, obs: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        """Fresh output arrays of one step: rows ``(4, N)``, float32 obs ``(N, 4)`` (``obs``
        where given: a caller that keeps the observations to itself may reuse one array),
        force, rewards, terminated, truncated, done and the int8 failure codes."""
        n, empty = self.num_envs, np.empty  # one array each: unpacking rows of one costs more
        return (
            empty((4, n)),
            empty((n, 4), dtype=np.float32) if obs is None else obs,
            empty(n),
            empty(n),
            empty(n, dtype=bool),
            empty(n, dtype=bool),
            empty(n, dtype=bool),
            empty(n, dtype=np.int8),
        )

    def step_arguments(
        self, actions: np.ndarray, resetting: np.ndarray, external_force: np.ndarray | None = None
    ) -> tuple:
        """The inputs of :func:`robustlab.envs.compiled.vector_step`, in its order
        (``external_force``: the force the physics adds, N, where not this env's own)."""
        p = self.params
        return (
            self._rows,
            actions,
            self.action_mode == "discrete",
            self.external_force if external_force is None else external_force,
            p.gravity,
            p.cart_mass,
            p.pole_mass,
            p.pole_half_length,
            p.force_max,
            p.time_step,
            p.cart_friction,
            p.pole_friction,
            p.position_limit,
            p.angle_limit,
            resetting,
            self.episode_keys,
            self.elapsed_steps,
            self.max_episode_steps,
        )

    def finish_step(
        self,
        a: np.ndarray,
        outputs: tuple[np.ndarray, ...],
        failed: int,
        resetting: np.ndarray,
        any_resetting: bool,
        kernels: Any,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """The step's results and info from the compiled pass's outputs."""
        rows, obs, force, rewards, terminated, truncated, done, codes = outputs
        if failed < 0:  # nothing has changed
            raise bad_discrete_action(a[-1 - failed])
        self._rows = rows

        info: dict[str, Any]
        if any_resetting:
            stepped = ~resetting  # a new array: the info's own
            # gymnasium leaves out a key that no env has (every env reset in this step)
            info = {"force": force, "_force": stepped} if stepped.any() else {}
            info["episode_key"] = self.episode_keys.copy()
            info["_episode_key"] = resetting.copy()
        else:
            info = {"force": force, "_force": self._all.copy()}
        if failed:
            # As gymnasium's TimeLimit: an episode may end both ways on its last allowed step.
            info["failure"] = failure_names(codes, kernels)
            info["_failure"] = terminated.copy()
        if self.autoreset_mode is AutoresetMode.SAME_STEP and done.any():
            info = self._final_info(info, obs, done)
            self.episode_keys[done] = streams.next_keys(self.episode_keys[done])
            self._rows[:, done] = initial_states(self.episode_keys[done]).T
            self.elapsed_steps[done] = 0
            obs[done] = self._rows[:, done].T.astype(np.float32)
            info["episode_key"] = self.episode_keys.copy()
            info["_episode_key"] = done.copy()
        elif self.autoreset_mode is AutoresetMode.NEXT_STEP:
            self._needs_reset = done
        return obs, rewards, terminated, truncated, info

    def _final_info(self, info: dict[str, Any], obs: np.ndarray, done: np.ndarray) -> dict:
        """SAME_STEP: the finished envs' step info moves into ``final_info``, their last
        observation into gymnasium's object array ``final_obs``."""
        final_obs = np.full(self.num_envs, None, dtype=object)
        last = obs[done].copy()
        for j, i in enumerate(np.flatnonzero(done)):
            final_obs[i] = last[j]
        final_info = {"force": info["force"], "_force": done.copy()}
        top = {"force": info["force"], "_force": ~done} if not done.all() else {}
        if "failure" in info:  # only finished envs fail
            final_info["failure"] = info["failure"]
            final_info["_failure"] = info["_failure"]
        return {
            **top,
            "final_obs": final_obs,
            "_final_obs": done.copy(),
            "final_info": final_info,
            "_final_info": done.copy(),
            "final_state": self._rows.T.copy(),
            "_final_state": done.copy(),
        }
