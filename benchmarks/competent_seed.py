"""CPU time per competent seed: PPO and SAC on the cart-pole with the shipped sweep settings.

For each algorithm, trains ``--seeds`` seeds one after the other in this process with the agent
table of ``--study`` (default ``studies/robustness_sweep.toml``, agents ``ppo`` and ``sac``),
``stop_at`` included, and measures the process CPU time of each training (one torch thread;
``time.process_time``, so other jobs on the machine do not count). Each trained policy then
acts deterministically on 100 nominal episodes seeded as a study's evaluation (``eval.seed + i``,
default 10000 + i); a seed is *competent* when at least 90% of them reach the time limit
(:data:`COMPETENT`, the default competence gate).

The row: total training CPU seconds ÷ competent seeds (failed seeds count in the time), the
competence rate, and each seed's steps used, CPU seconds and nominal success. Goals (issue 15):
PPO ≤ 60 s and SAC ≤ 180 s of one core per competent seed, at ≥ 8/10 competent.

It takes minutes (tens with SAC), so ``python -m benchmarks`` runs it only when named
(``python -m benchmarks competent_seed``). ``--set '{"timesteps": 20000}'`` overrides fields of
the agent table (the tuning runs recorded in the study files used it); ``--quick`` trains two
seeds for a few hundred steps, for the tests.
"""

from __future__ import annotations

import argparse
import json
import time
import tomllib
from collections.abc import Iterator, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch

import robustlab  # noqa: F401  (registers the env ids)
from robustlab.agents.competence import run_check
from robustlab.agents.registry import ALGORITHMS
from robustlab.study.spec import AGENT_COMMON

ENV_ID = "robustlab/ContinuousCartPole-v1"
STUDY = Path(__file__).resolve().parents[1] / "studies" / "robustness_sweep.toml"
COMPETENT = 0.9
"""Nominal success rate at or above which a seed is competent (the default competence gate)."""
EVAL_EPISODES = 100
GOALS_S = {"ppo": 60.0, "sac": 180.0}
"""CPU seconds of one core per competent seed (issue 15)."""
GOAL_RATE = 0.8


def agent_table(study: Path, agent: str) -> tuple[str, dict[str, Any], int]:
    """The algorithm, the algorithm's own fields and the evaluation seed of ``agent`` in
    ``study``."""
    data = tomllib.loads(study.read_text())
    for table in data.get("agents", []):
        if table.get("name") == agent:
            settings = {k: v for k, v in table.items() if k not in AGENT_COMMON}
            return table["algo"], settings, int(data.get("eval", {}).get("seed", 10_000))
    raise SystemExit(f"{study}: no agent named {agent!r}")


def nominal_envs() -> Any:
    """A factory of batched nominal cart-poles (``num_envs`` as its argument)."""
    return partial(gym.make_vec, ENV_ID, vectorization_mode="vector_entry_point")


def trained_seeds(
    algo: str, settings: dict[str, Any], seeds: Sequence[int]
) -> Iterator[tuple[int, Any, float]]:
    """``(seed, training result, CPU seconds)`` for each of ``seeds``, trained as a study
    would (``stop_at`` checks on the nominal plant included), each as it finishes.

    Seeds train one after the other, each timed on its own; an algorithm that trains in
    lockstep (REINFORCE) trains them all in one call, as a study's task does, and each seed is
    given an equal share of that call's CPU time."""
    algorithm = ALGORITHMS[algo]
    config = algorithm.make_config(settings)
    nominal = nominal_envs()
    if algorithm.lockstep:
        start = time.process_time()
        results = algorithm.train_many(
            [config] * len(seeds), None, list(seeds), env_id=ENV_ID, check_envs=nominal
        )
        share = (time.process_time() - start) / len(seeds)
        yield from ((seed, result, share) for seed, result in zip(seeds, results, strict=True))
        return
    for seed in seeds:
        start = time.process_time()
        result = algorithm.train(config, None, seed, env_id=ENV_ID, check_envs=nominal)
        yield seed, result, time.process_time() - start


def run_seeds(
    algo: str, settings: dict[str, Any], seeds: Sequence[int], eval_seed: int
) -> list[dict[str, Any]]:
    """Train ``seeds`` as a study would (:func:`trained_seeds`) and test each on the nominal
    plant: steps used, CPU seconds, nominal success."""
    nominal = nominal_envs()
    episodes = [eval_seed + i for i in range(EVAL_EPISODES)]
    rows: list[dict[str, Any]] = []
    for seed, result, cpu in trained_seeds(algo, settings, seeds):
        check = run_check(result.policy, nominal, episodes)
        rows.append(
            {
                "seed": seed,
                "train_steps": int(result.train_steps),
                "stopped": bool(result.stopped),
                "cpu_s": round(cpu, 1),
                "nominal_success": check.success,
                "nominal_return": round(check.mean_return, 1),
                "competent": check.success >= COMPETENT,
            }
        )
        print(json.dumps({"progress": algo, **rows[-1]}), flush=True)
    return rows


def measure(
    algo_agent: str, study: Path, seeds: Sequence[int], overrides: dict[str, Any]
) -> dict[str, Any]:
    """The ``competent_seed`` row of one agent of ``study``."""
    algo, settings, eval_seed = agent_table(study, algo_agent)
    settings = {**settings, **overrides}
    rows = run_seeds(algo, settings, seeds, eval_seed)
    competent = sum(r["competent"] for r in rows)
    total = sum(r["cpu_s"] for r in rows)
    per = total / competent if competent else float("inf")
    goal = GOALS_S.get(algo, float("inf"))
    rate = competent / len(rows)
    return {
        "name": "competent_seed",
        "algo": algo,
        "agent": algo_agent,
        "study": study.name,
        "settings": settings,
        "seeds": len(rows),
        "competent": competent,
        "competence_rate": round(rate, 2),
        "cpu_s_total": round(total, 1),
        "cpu_s_per_competent_seed": round(per, 1),
        "train_steps_mean": round(sum(r["train_steps"] for r in rows) / len(rows)),
        "goal": f"<= {goal:g} s per competent seed at >= {GOAL_RATE:.0%} competent",
        "met": per <= goal and rate >= GOAL_RATE,
        "per_seed": rows,
    }


def main(argv: Sequence[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", nargs="+", default=["ppo", "sac"])
    parser.add_argument("--study", type=Path, default=STUDY)
    parser.add_argument("--seeds", type=int, default=10, help="how many seeds")
    parser.add_argument("--first-seed", type=int, default=0, help="seeds first, first + 1, ...")
    parser.add_argument("--set", default="{}", help="JSON fields overriding the agent table")
    parser.add_argument("--quick", action="store_true", help="two seeds, a few hundred steps")
    args = parser.parse_args(argv)
    overrides = json.loads(args.set)
    if args.quick:
        args.seeds = 2
        overrides = {"stop_at": None, **overrides}
    torch.set_num_threads(1)
    rows = []
    for agent in args.agents:
        budget = {}
        if args.quick:  # a few hundred steps or a few episodes, whichever the agent counts
            algo = agent_table(args.study, agent)[0]
            episodes = ALGORITHMS[algo].curve_axis == "episode"
            budget = {"episodes": 3} if episodes else {"timesteps": 256}
        seeds = range(args.first_seed, args.first_seed + args.seeds)
        row = measure(agent, args.study, seeds, {**budget, **overrides})
        if args.quick:
            row["settings"] = {k: v for k, v in row["settings"].items() if v is not None}
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


if __name__ == "__main__":
    main()
