"""Where a perturbed step's time goes, against what ``perturbed_env``'s goal allows.

Run ``python -m benchmarks perturbation_floor`` (``--quick`` for a tiny smoke run). On the stack
of :mod:`benchmarks.perturbed_env` (sensor noise, a 3-step delay and a ramp drift, fused), at
N = 4096 with its feedback policy, one process times, all in µs a step:

- ``bare_step`` and ``perturbed_step``: ``env.step`` in the benchmark's loop, the median of the
  steps in which no slot resets or fails (so both envs do the same work apart from the layers);
- ``vector_step`` and ``fused_step``: the env's compiled pass and the stack's, re-run on one
  such step's arguments (copies; caches warm);
- ``stages``: each layer's compiled maths alone on the same state (copies): the noise
  (:func:`~robustlab.wrappers.sensor.add_noise`), the delay line
  (:func:`~robustlab.wrappers.latency.delay_rows`), the drift's ramp
  (:func:`~robustlab.wrappers.fused.drift_slots`, the stack's schedule kind) and the layers'
  step counts (:func:`~robustlab.wrappers.fused.count_step`, once per layer the one timed).

Compiled calls are timed less a no-op compiled function called with the same arguments
(numba's dispatch). Derived: ``layers`` = perturbed − bare step; ``compiled_layers`` = fused −
vector step; ``bookkeeping`` = compiled layers − stages (keys, restarts, copies kept for the
layers, pending resets); ``python_and_dispatch`` = layers − compiled layers; ``budget`` = what
0.75× allows the layers (bare step / 0.75 − bare step); ``bound``: the ratio if the layers
cost their stages' maths and nothing else. No goal: a diagnostic of the ``perturbed_env`` row.
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import gymnasium as gym
import numba
import numpy as np

from benchmarks.perturbed_env import ENV_ID, PERTURBATIONS, _actions
from robustlab.envs import compiled
from robustlab.streams import NORMAL_TABLE
from robustlab.wrappers import apply_perturbations, fused, latency, sensor


@numba.njit
def _no_op(*args):
    """Takes any arguments and does nothing: what numba's dispatch alone costs."""
    return 0


def _compiled_us(function: Callable, args: tuple, calls: int) -> float:
    """µs a call of ``function(*args)`` less the dispatch of the same arguments."""
    start = time.perf_counter()
    for _ in range(calls):
        function(*args)
    middle = time.perf_counter()
    for _ in range(calls):
        _no_op(*args)
    end = time.perf_counter()
    return ((middle - start) - (end - middle)) / calls * 1e6


def _quiet_steps_us(envs: gym.vector.VectorEnv, steps: int, seed: int) -> list[float]:
    """µs of each ``envs.step`` in which no slot resets or fails (the benchmark's loop)."""
    rng = np.random.default_rng(seed)
    obs, _ = envs.reset(seed=seed)
    times = []
    for _ in range(steps):
        actions = _actions(obs, "feedback", rng)
        resets = bool(envs.unwrapped.pending_resets().any())
        start = time.perf_counter()
        obs, _, terminated, truncated, _ = envs.step(actions)
        elapsed = time.perf_counter() - start
        if not resets and not (terminated.any() or truncated.any()):
            times.append(elapsed * 1e6)
    return times


@contextmanager
def _captured_call(name: str) -> Iterator[dict[str, tuple]]:
    """The arguments of the compiled kernel ``name`` when ``compiled.call`` runs it."""
    seen: dict[str, tuple] = {}
    call = compiled.call

    def spy(kernel: Any, *args: Any) -> Any:
        if getattr(kernel, "__name__", "") == name:
            seen[name] = copy.deepcopy(args)  # before the call changes them
        return call(kernel, *args)

    compiled.call = spy
    try:
        yield seen
    finally:
        compiled.call = call


def _quiet_step_arguments(envs: gym.vector.VectorEnv, seed: int) -> tuple:
    """Copies of ``fused_step``'s arguments in the fourth step after a reset (the caller checks
    that no slot resets in it)."""
    rng = np.random.default_rng(seed)
    obs, _ = envs.reset(seed=seed)
    for _ in range(3):
        obs, *_ = envs.step(_actions(obs, "feedback", rng))
    with _captured_call("fused_step") as seen:
        envs.step(_actions(obs, "feedback", rng))
    return seen["fused_step"]


def _stage_calls(stack: fused.FusedStack) -> dict[str, tuple[Callable, tuple]]:
    """Each layer's compiled maths and copies of its arguments, from the layers' state."""
    n = stack.n
    noise, delay, drift = stack.noise.kernel, stack.delay.kernel, stack.drift.kernel
    below = np.zeros((n, 4), np.float32)
    resetting, every = np.zeros(n, bool), np.ones(n, bool)
    line = delay.line
    name = drift.names[0]
    return {
        "noise": (
            sensor.kernels().add_noise,
            (noise.keys.copy(), noise.elapsed.copy(), every, True,
             np.asarray(noise.active, np.int64), noise.std.copy(), below,
             np.empty_like(below), np.empty_like(below), NORMAL_TABLE, noise.words.copy()),
        ),
        "delay": (
            latency.kernels().delay_rows,
            (delay.keys.copy(), delay.elapsed.copy(), delay.delay_steps, delay.spread,
             delay.delay.copy(), np.empty(n, np.int64), int(delay.fixed), bool(delay.jittered),
             line.buffer.copy(), (line.head + 1) % line.length, below, np.empty_like(below)),
        ),
        "drift": (
            fused.kernels().drift_slots,
            (drift.kinds[name], bool(drift.schedules[name].relative), drift.packed, 0,
             drift.elapsed.copy(),
             drift.time_step, resetting, False, drift.base[name].copy(), np.empty(n)),
        ),
        "step_count": (fused.kernels().count_step, (drift.elapsed.copy(), resetting, False)),
    }  # fmt: skip


def measure(num_envs: int, steps: int, calls: int, repeats: int) -> dict[str, Any]:
    """The row: medians over ``repeats`` interleaved rounds."""
    base = gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point")
    perturbed = apply_perturbations(
        gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point"),
        PERTURBATIONS,
    )
    stack = fused.plan(perturbed)
    resetting, before, env_args, outputs, after = _quiet_step_arguments(perturbed, seed=0)
    if resetting.any():
        raise RuntimeError("the step captured for the compiled passes resets slots")
    stages = _stage_calls(stack)
    passes = {
        "vector_step": (compiled.kernels().vector_step, (*env_args, *outputs)),
        "fused_step": (fused.kernels().fused_step, (resetting, before, env_args, outputs, after)),
    }
    for function, args in [*passes.values(), *stages.values()]:  # warm-up
        _compiled_us(function, args, 2)
    for envs in (base, perturbed):
        _quiet_steps_us(envs, steps, 0)
    samples: dict[str, list[float]] = {}
    for r in range(repeats):
        quiet = {
            "bare_step": _quiet_steps_us(base, steps, r + 1),
            "perturbed_step": _quiet_steps_us(perturbed, steps, r + 1),
        }
        for key, times in quiet.items():
            samples.setdefault(key, []).extend(times)
        for key, (function, args) in [*passes.items(), *stages.items()]:
            samples.setdefault(key, []).append(_compiled_us(function, args, calls))
    us = {key: statistics.median(values) for key, values in samples.items()}
    stage_us = {key: us[key] for key in stages}
    stage_us["step_count"] *= len(stack.layers)  # every layer counts its steps
    stage_total = sum(stage_us.values())
    bare, layers = us["bare_step"], us["perturbed_step"] - us["bare_step"]
    compiled_layers = us["fused_step"] - us["vector_step"]
    return {
        "name": "perturbation_floor",
        "policy": "feedback",
        "num_envs": num_envs,
        "unit": "µs a step",
        "quiet_steps": {key: len(samples[key]) for key in ("bare_step", "perturbed_step")},
        **{key: round(us[key], 1) for key in ("bare_step", "perturbed_step")},
        **{key: round(us[key], 1) for key in passes},
        "stages": {key: round(value, 1) for key, value in stage_us.items()},
        "stages_total": round(stage_total, 1),
        "layers": round(layers, 1),
        "compiled_layers": round(compiled_layers, 1),
        "bookkeeping": round(compiled_layers - stage_total, 1),
        "python_and_dispatch": round(layers - compiled_layers, 1),
        "budget": round(bare / 0.75 - bare, 1),
        "ratio": round(bare / us["perturbed_step"], 3),
        "bound": round(bare / (bare + stage_total), 3),
        "goal": None,
        "met": None,
    }


def main(argv: Sequence[str] | None = None) -> list[dict]:
    """Run the diagnostic and print its JSON line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes, for tests")
    parser.add_argument("--num-envs", type=int, default=4096)
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args(argv)
    num_envs, steps, calls, repeats = args.num_envs, 300, 100, args.repeats
    if args.quick:
        num_envs, steps, calls, repeats = 16, 20, 5, 1
    row = measure(num_envs, steps, calls, repeats)
    print(json.dumps(row))
    return [row]


if __name__ == "__main__":
    main()
