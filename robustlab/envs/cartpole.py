"""Single cart-pole environments (gymnasium ``Env``): a view of the batched physics with N = 1.

Three action conventions share one class: ``"continuous"`` (a Box action in [-1, 1] times
``force_max``), the lab's (the same, with ``force_max`` = 1 N) and ``"discrete"`` (two actions of
∓``force_max``, gymnasium's ``CartPole-v1``).
"""

from __future__ import annotations

from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from robustlab import streams
from robustlab.envs import compiled
from robustlab.envs.dynamics import failure_reasons, outside_limits, step_dynamics
from robustlab.envs.params import CartPoleParams, ParamBatch

ActionMode = Literal["continuous", "discrete"]
RESET_BOUND = compiled.RESET_BOUND
"""Initial states are uniform in ±this, in the state's units (m, m/s, rad, rad/s)."""


def observation_space(params: CartPoleParams) -> spaces.Box:
    """Gymnasium's bounds: twice the limits on x and θ, unbounded rates (limits beyond
    float32's range read as unbounded)."""
    with np.errstate(over="ignore"):
        high = np.array(
            [params.position_limit * 2, np.inf, params.angle_limit * 2, np.inf], dtype=np.float32
        )
    return spaces.Box(-high, high, dtype=np.float32)


def action_space(action_mode: ActionMode) -> spaces.Space:
    """``Box([-1], [1])`` for continuous actions, ``Discrete(2)`` for discrete ones."""
    if action_mode == "continuous":
        return spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
    if action_mode == "discrete":
        return spaces.Discrete(2)
    raise ValueError(f"action_mode: expected 'continuous' or 'discrete', got {action_mode!r}")


def checked_actions(action: np.ndarray, action_mode: ActionMode, n: int) -> np.ndarray:
    """A batch of N actions as an ``(N,)`` array, its shape and dtype checked.

    The batch must have shape ``(N,)`` or ``(N, 1)`` (any one-element shape when N = 1) and
    real numbers; anything else raises: an ``(2N, 1)`` or ``(N, k)`` array is not silently
    reshaped. Discrete actions are checked to be 0 or 1 where they are turned into forces.
    """
    a = np.asarray(action)
    if a.shape != (n,) and a.shape != (n, 1) and not (n == 1 and a.size == 1):
        shapes = f"({n}, 1) or ({n},)" if action_mode == "continuous" else f"({n},) or ({n}, 1)"
        raise ValueError(
            f"actions: expected shape {shapes} for {n} {action_mode} cart-pole(s), got {a.shape}"
        )
    if a.dtype.kind not in "biuf":
        raise TypeError(f"actions: expected real numbers, got dtype {a.dtype}")
    return a.reshape(n)


def bad_discrete_action(value: Any) -> ValueError:
    """The error for a discrete action that is neither 0 nor 1 (a numpy scalar shown as its
    Python value: ``2``, not ``np.int64(2)``)."""
    value = value.item() if isinstance(value, np.generic) else value
    return ValueError(f"actions: expected 0 or 1 for the discrete cart-pole, got {value!r}")


def check_discrete(actions: np.ndarray) -> None:
    """Raise unless every discrete action of the ``(N,)`` batch is 0 or 1."""
    bad = compiled.kernels().first_bad_discrete(actions)
    if bad >= 0:
        raise bad_discrete_action(actions[bad])


def action_to_force(
    action: np.ndarray, action_mode: ActionMode, force_max: np.ndarray
) -> np.ndarray:
    """Force on the cart, N, for a batch of N actions.

    Continuous actions are clipped to [-1, 1] and scaled by ``force_max``; discrete action 1
    pushes right with ``force_max`` and 0 pushes left. The batch must have shape ``(N,)`` or
    ``(N, 1)`` (any one-element shape when N = 1) and real numbers; discrete actions must be 0
    or 1. Anything else raises: an ``(2N, 1)`` or ``(N, k)`` array is not silently reshaped.
    """
    a = checked_actions(action, action_mode, len(force_max))
    discrete = action_mode == "discrete"
    if discrete:
        check_discrete(a)
    force = np.empty(len(a))
    compiled.call(compiled.kernels().action_forces, a, discrete, force_max, force)
    return force


def observe(rows: np.ndarray, non_finite: bool = True) -> np.ndarray:
    """The ``(N, 4)`` float32 observations of states laid out as ``(4, N)`` rows.

    A component that float32 cannot hold (see :data:`~robustlab.envs.dynamics.FLOAT32_MAX`)
    reads as 0. ``non_finite`` is kept for callers that know no state is (False: a plain cast).
    """
    if not non_finite:
        return np.ascontiguousarray(rows.T, dtype=np.float32)
    obs = np.empty((rows.shape[1], 4), dtype=np.float32)
    compiled.call(compiled.kernels().observe_rows, np.asarray(rows, dtype=np.float64), obs)
    return obs


def initial_states(keys: np.ndarray) -> np.ndarray:
    """``(N, 4)`` initial states, uniform in ±``RESET_BOUND``, one from each episode key
    (:func:`robustlab.envs.compiled.initial_value`)."""
    keys = np.ascontiguousarray(keys, dtype=np.uint64).reshape(-1)
    out = np.empty((len(keys), 4))
    compiled.call(compiled.kernels().initial_states_into, keys, out)
    return out


def episode_start(
    key: np.ndarray | None,
    seed: int | None,
    np_random: np.random.Generator,
    options: dict[str, Any] | None,
) -> tuple[np.ndarray, np.ndarray]:
    """A single env's next episode: its key (``(1,)``: from ``seed``, else the next of the
    chain, else one drawn from the env's own ``np_random`` on a first unseeded reset) and its
    ``(1, 4)`` initial state (``options["state"]`` where given, else :func:`initial_states`)."""
    if seed is not None:
        key = streams.keys_from_seed(seed, 1)
    elif key is None:
        key = streams.keys_from_seed(int(np_random.integers(2**62)), 1)
    else:
        key = streams.next_keys(key)
    if options and "state" in options:
        state = np.asarray(options["state"], dtype=np.float64)
        if state.size != 4:
            raise ValueError(f"options['state']: expected 4 values, got shape {state.shape}")
        return key, state.reshape(1, 4)
    return key, initial_states(key)


class CartPoleEnv(gym.Env[np.ndarray, Any]):
    """Cart-pole with gymnasium's physics and replaceable plant parameters.

    Observation ``[x, x_dot, theta, theta_dot]`` (float32, m, m/s, rad, rad/s); reward +1 per
    step (a Python float, float64); terminated when |x| > ``position_limit`` or
    |θ| > ``angle_limit``, or when the state stops being finite or representable in float32
    (``"non_finite"``, observed as zeros), recorded as ``info["failure"]``; truncation is the
    ``TimeLimit`` of the registered ids (500 steps). ``reset`` returns
    ``info["episode_key"]``, the episode's key as an ``np.uint64``.

    ``env.unwrapped.params`` may be replaced between steps (drift wrappers do); the next step uses
    the new plant. ``info["force"]`` is the force applied, N.

    Example:
        >>> import gymnasium as gym, robustlab
        >>> env = gym.make("robustlab/ContinuousCartPole-v1")
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, env.unwrapped.params.force_max
        ((4,), 10.0)
    """

    metadata = {"render_modes": [], "render_fps": 50}

    def __init__(
        self,
        params: CartPoleParams | None = None,
        action_mode: ActionMode = "continuous",
        **param_overrides: float,
    ):
        base = params if params is not None else CartPoleParams()
        self._params = base.replace(**param_overrides) if param_overrides else base
        self.action_mode = action_mode
        self.action_space = action_space(action_mode)
        self.observation_space = observation_space(self._params)
        self._batch = ParamBatch(self._params, 1)
        self._state: np.ndarray | None = None
        self.external_force = 0.0
        """Force on the cart from outside (a push), N, added to the actuator's in every step;
        ``info["force"]`` stays the actuator's own."""
        self._key: np.ndarray | None = None
        self.episode_key: np.uint64 | None = None
        """The 64-bit key of the current episode (see :mod:`robustlab.streams`), an
        ``np.uint64``: gymnasium's vector envs batch it into a uint64 array (a Python int above
        2**63 would overflow their int64 one)."""

    @property
    def params(self) -> CartPoleParams:
        """The plant's parameters now; assign a new ``CartPoleParams`` to change the plant."""
        return self._params

    @params.setter
    def params(self, value: CartPoleParams) -> None:
        if not isinstance(value, CartPoleParams):
            raise TypeError(f"params: expected CartPoleParams, got {type(value).__name__}")
        self._params = value
        self._batch.set(0, value)

    @property
    def state(self) -> np.ndarray | None:
        """The full float64 state ``[x, x_dot, theta, theta_dot]``, or None before reset."""
        return None if self._state is None else self._state[0].copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``options={"state": [x, x_dot, theta, theta_dot]}`` sets the state."""
        super().reset(seed=seed)
        self._key, state = episode_start(self._key, seed, self.np_random, options)
        self.episode_key = self._key[0]
        self._state = state
        obs = observe(state.T, bool(outside_limits(state, self._batch)[0]))
        return obs[0], {"episode_key": self.episode_key}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise RuntimeError("CartPoleEnv.step called before reset")
        force = action_to_force(np.asarray(action), self.action_mode, self._batch.force_max)
        # A zero push is not added (as in the batched env): -0.0 + 0.0 would flip a zero's sign.
        applied = force + self.external_force if self.external_force != 0.0 else force
        self._state = step_dynamics(self._state, applied, self._batch)
        terminated = bool(outside_limits(self._state, self._batch)[0])
        info: dict[str, Any] = {"force": float(force[0])}
        if terminated:
            info["failure"] = str(failure_reasons(self._state, self._batch)[0])
        obs = observe(self._state.T, info.get("failure") == "non_finite")
        return obs[0], 1.0, terminated, False, info
