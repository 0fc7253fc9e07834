"""Batched cart-pole steps per second against gymnasium's CartPole-v1 loop and its vector env.

Prints one JSON line per comparison: ``env_step`` (N = 16384 against a ``gym.make`` loop),
``env_step_vs_compiled_loop`` (the same N = 16384 batch against a numba loop over gymnasium's
equations, the ceiling: goal within 2×), ``env_vs_gymnasium_vector`` (N = 4096 against
gymnasium's numpy ``CartPoleVectorEnv``) and the scaling rows for N = 1, 64, 1024, 16384.
"""

from __future__ import annotations

import argparse
import math

import gymnasium as gym
import numba
import numpy as np
from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv as GymCartPoleVectorEnv

import robustlab  # noqa: F401
from benchmarks.harness import compare, emit, machine_info, result
from robustlab.envs import CartPoleVectorEnv


def batched_steps(num_envs: int, steps: int, discrete: bool = False) -> callable:
    """A callable stepping our batched env ``steps`` times with random actions."""
    envs = CartPoleVectorEnv(
        num_envs=num_envs, action_mode="discrete" if discrete else "continuous"
    )
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    if discrete:
        actions = [rng.integers(2, size=num_envs) for _ in range(16)]
    else:
        actions = [
            rng.choice([-1.0, 1.0], size=(num_envs, 1)).astype(np.float32) for _ in range(16)
        ]

    def work() -> int:
        for t in range(steps):
            envs.step(actions[t % 16])
        return steps * num_envs

    return work


def gymnasium_vector_steps(num_envs: int, steps: int) -> callable:
    """A callable stepping gymnasium's own numpy CartPoleVectorEnv ``steps`` times."""
    envs = GymCartPoleVectorEnv(num_envs=num_envs)
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = [rng.integers(2, size=num_envs) for _ in range(16)]

    def work() -> int:
        for t in range(steps):
            envs.step(actions[t % 16])
        return steps * num_envs

    return work


def gymnasium_loop_steps(steps: int) -> callable:
    """A callable stepping ``gym.make("CartPole-v1")`` in a Python loop, resetting when done."""
    env = gym.make("CartPole-v1")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.integers(2, size=steps).tolist()

    def work() -> int:
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        return steps

    return work


@numba.njit(cache=True)
def _compiled_loop(state, actions, steps, obs, done):
    """gymnasium's CartPole-v1 equations as a C programmer would write them: scalar constants,
    one serial loop, no failure codes, no info; a fallen pole restarts at a fixed state."""
    gravity, masspole, total_mass, length, tau = 9.8, 0.1, 1.1, 0.5, 0.02
    polemass_length, force_mag = 0.05, 10.0
    theta_limit, x_limit = 12 * 2 * math.pi / 360, 2.4
    n = state.shape[1]
    for t in range(steps):
        a = actions[t % actions.shape[0]]
        for i in range(n):
            x, x_dot, theta, theta_dot = state[0, i], state[1, i], state[2, i], state[3, i]
            force = force_mag if a[i] > 0 else -force_mag
            costheta, sintheta = math.cos(theta), math.sin(theta)
            temp = (force + polemass_length * theta_dot * theta_dot * sintheta) / total_mass
            thetaacc = (gravity * sintheta - costheta * temp) / (
                length * (4.0 / 3.0 - masspole * costheta * costheta / total_mass)
            )
            xacc = temp - polemass_length * thetaacc * costheta / total_mass
            x, x_dot = x + tau * x_dot, x_dot + tau * xacc
            theta, theta_dot = theta + tau * theta_dot, theta_dot + tau * thetaacc
            fell = x < -x_limit or x > x_limit or theta < -theta_limit or theta > theta_limit
            done[i] = fell
            if fell:
                x, x_dot, theta, theta_dot = 0.01, 0.0, -0.01, 0.0
            state[0, i], state[1, i], state[2, i], state[3, i] = x, x_dot, theta, theta_dot
            obs[i, 0], obs[i, 1], obs[i, 2], obs[i, 3] = x, x_dot, theta, theta_dot


def compiled_loop_steps(num_envs: int, steps: int) -> callable:
    """A callable stepping :func:`_compiled_loop` over ``num_envs`` cart-poles ``steps`` times
    with the random ±1 actions of :func:`batched_steps`."""
    rng = np.random.default_rng(0)
    actions = np.stack(
        [rng.choice([-1.0, 1.0], size=num_envs).astype(np.float32) for _ in range(16)]
    )
    state = rng.uniform(-0.05, 0.05, (4, num_envs))
    obs = np.zeros((num_envs, 4), dtype=np.float32)
    done = np.zeros(num_envs, dtype=bool)
    _compiled_loop(state, actions, 1, obs, done)  # compile (or load from the cache) first

    def work() -> int:
        _compiled_loop(state, actions, steps, obs, done)
        return steps * num_envs

    return work


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="tiny sizes, for the test suite")
    args = parser.parse_args(argv)
    loop_steps = 2000 if args.quick else 20000
    repeats = 2 if args.quick else 5
    rows = []
    big, mid = (256, 128) if args.quick else (16384, 4096)
    ours, base = compare(
        batched_steps(big, 20 if args.quick else 200), gymnasium_loop_steps(loop_steps), repeats
    )
    rows.append(emit(result("env_step", ours, base, 100.0, "env-steps/s", num_envs=big)))
    big_steps = 20 if args.quick else 200
    ours, base = compare(
        batched_steps(big, big_steps), compiled_loop_steps(big, big_steps), repeats
    )
    rows.append(
        emit(result("env_step_vs_compiled_loop", ours, base, 0.5, "env-steps/s", num_envs=big))
    )
    ours, base = compare(
        batched_steps(mid, 20 if args.quick else 300, discrete=True),
        gymnasium_vector_steps(mid, 20 if args.quick else 300),
        repeats,
    )
    rows.append(
        emit(result("env_vs_gymnasium_vector", ours, base, 1.5, "env-steps/s", num_envs=mid))
    )
    for n in (1, 64, 1024) if args.quick else (1, 64, 1024, 16384):
        steps = max(20, (200_000 if not args.quick else 5_000) // n)
        ours, base = compare(batched_steps(n, steps), gymnasium_loop_steps(loop_steps), repeats)
        rows.append(emit(result(f"env_step_n{n}", ours, base, 0.0, "env-steps/s", num_envs=n)))
    return rows


if __name__ == "__main__":
    emit({"machine": machine_info()})
    main()
