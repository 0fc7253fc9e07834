"""What perturbations cost: the batched cart-pole with noise, delay and drift on, against the same
batched env unperturbed and against a single-env ``gym.make`` loop with the same wrappers.

Run ``python benchmarks/perturbed_env.py`` (``--quick`` for a tiny smoke run). Prints one JSON
line per comparison: name, rates (env-steps per second), ratio, goal, met; the third,
``perturbed_vs_gymnasium_vector``, sets the perturbed batch against gymnasium's own numpy
``CartPoleVectorEnv`` unperturbed (discrete actions: the sign of the same policy's). All
variants run in one process, interleaved, after a warm-up; each rate is the median of the
repeats. Only ``env.step`` is timed; actions come from a fixed linear state feedback that
balances the pole (``policy="feedback"``, long episodes as in an evaluation) or uniformly at
random (``policy="random"``, ~20-step episodes: autoresets in ~5% of the slots at every step).
The three layers of the perturbed batch run as one fused stack (:mod:`robustlab.wrappers.fused`);
``ROBUSTLAB_FUSED=0`` in the environment measures them layer by layer instead.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv as GymCartPoleVectorEnv

import robustlab  # noqa: F401  (registers the env ids)
from robustlab.wrappers import apply_perturbations

ENV_ID = "robustlab/ContinuousCartPole-v1"
PERTURBATIONS = [
    ("sensor_noise", {"std": [0.01, 0.05, 0.005, 0.05]}),
    ("obs_delay", {"steps": 3}),
    (
        "drift",
        {
            "parameters": {
                "pole_half_length": {"schedule": "ramp", "start": 1.0, "end": 1.5, "duration": 5.0}
            }
        },
    ),
]
GAINS = np.array([0.1, 0.3, 3.0, 0.5], dtype=np.float32)
"""A state feedback ``a = K·obs`` (action units) that keeps the nominal pole up for a while."""


def _actions(obs: np.ndarray, policy: str, rng: np.random.Generator) -> np.ndarray:
    if policy == "random":
        return rng.uniform(-1, 1, (len(obs), 1)).astype(np.float32)
    return np.clip(obs @ GAINS, -1, 1).astype(np.float32)[:, None]


def batched_rate(envs: gym.vector.VectorEnv, steps: int, policy: str, seed: int) -> float:
    """Env-steps per second of a batched env (only ``step`` is timed)."""
    rng = np.random.default_rng(seed)
    obs, _ = envs.reset(seed=seed)
    elapsed = 0.0
    for _ in range(steps):
        actions = _actions(obs, policy, rng)
        start = time.perf_counter()
        obs, *_ = envs.step(actions)
        elapsed += time.perf_counter() - start
    return steps * envs.num_envs / elapsed


def gymnasium_vector_rate(envs: GymCartPoleVectorEnv, steps: int, policy: str, seed: int) -> float:
    """Env-steps per second of gymnasium's numpy vector env, pushing right where the policy's
    continuous action is positive (only ``step`` is timed)."""
    rng = np.random.default_rng(seed)
    obs, _ = envs.reset(seed=seed)
    elapsed = 0.0
    for _ in range(steps):
        actions = (_actions(obs.astype(np.float32), policy, rng)[:, 0] > 0).astype(np.int64)
        start = time.perf_counter()
        obs, *_ = envs.step(actions)
        elapsed += time.perf_counter() - start
    return steps * envs.num_envs / elapsed


def single_rate(env: gym.Env, steps: int, policy: str, seed: int) -> float:
    """Env-steps per second of a single env stepped in a Python loop (resets included)."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    elapsed = 0.0
    for _ in range(steps):
        action = _actions(obs[None], policy, rng)[0]
        start = time.perf_counter()
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
        elapsed += time.perf_counter() - start
    return steps / elapsed


def measure(
    num_envs: int, batch_steps: int, single_steps: int, repeats: int, policy: str
) -> dict[str, float]:
    """Median rates of the three variants, interleaved repeat by repeat."""
    variants: dict[str, Callable[[int], float]] = {}
    base = gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point")
    perturbed = apply_perturbations(
        gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point"),
        PERTURBATIONS,
    )
    single = apply_perturbations(gym.make(ENV_ID), PERTURBATIONS)
    theirs = GymCartPoleVectorEnv(num_envs=num_envs)
    variants["batched_unperturbed"] = lambda s: batched_rate(base, batch_steps, policy, s)
    variants["batched_perturbed"] = lambda s: batched_rate(perturbed, batch_steps, policy, s)
    variants["single_perturbed"] = lambda s: single_rate(single, single_steps, policy, s)
    variants["gymnasium_vector_unperturbed"] = lambda s: gymnasium_vector_rate(
        theirs, batch_steps, policy, s
    )
    for run in variants.values():  # warm-up
        run(0)
    rates: dict[str, list[float]] = {name: [] for name in variants}
    for r in range(repeats):
        for name, run in variants.items():
            rates[name].append(run(r + 1))
    return {name: statistics.median(values) for name, values in rates.items()}


def report(rates: dict[str, float], policy: str, num_envs: int) -> list[dict]:
    """The three comparisons, with their goals."""
    cost = rates["batched_perturbed"] / rates["batched_unperturbed"]
    speedup = rates["batched_perturbed"] / rates["single_perturbed"]
    versus = rates["batched_perturbed"] / rates["gymnasium_vector_unperturbed"]
    common = {"policy": policy, "num_envs": num_envs}
    return [
        {
            "name": "perturbation_cost",
            **common,
            "rates": {k: rates[k] for k in ("batched_perturbed", "batched_unperturbed")},
            "ratio": cost,
            "goal": ">= 0.75",
            "met": cost >= 0.75,
        },
        {
            "name": "batched_vs_single",
            **common,
            "rates": {k: rates[k] for k in ("batched_perturbed", "single_perturbed")},
            "ratio": speedup,
            "goal": ">= 50",
            "met": speedup >= 50,
        },
        {
            "name": "perturbed_vs_gymnasium_vector",
            **common,
            "robustlab_rate": round(rates["batched_perturbed"], 1),
            "baseline_rate": round(rates["gymnasium_vector_unperturbed"], 1),
            "unit": "env-steps/s",
            "rates": {k: rates[k] for k in ("batched_perturbed", "gymnasium_vector_unperturbed")},
            "ratio": versus,
            "goal": 1.0,
            "met": versus >= 1.0,
        },
    ]


def main(argv: Sequence[str] | None = None) -> list[dict]:
    """Run the benchmark and print one JSON line per comparison."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes, for tests")
    parser.add_argument("--num-envs", type=int, default=4096)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--policy", choices=["feedback", "random", "both"], default="both")
    args = parser.parse_args(argv)
    num_envs, batch_steps, single_steps, repeats = args.num_envs, 200, 2000, args.repeats
    if args.quick:
        num_envs, batch_steps, single_steps, repeats = 16, 5, 20, 1
    policies = ["feedback", "random"] if args.policy == "both" else [args.policy]
    lines = []
    for policy in policies:
        rates = measure(num_envs, batch_steps, single_steps, repeats, policy)
        for line in report(rates, policy, num_envs):
            print(json.dumps(line))
            lines.append(line)
    return lines


if __name__ == "__main__":
    main()
