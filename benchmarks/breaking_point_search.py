"""Breaking-point search against the batched grid that gives the same brackets (issue 14 item 7).

Every agent × seed of ``studies/limits.toml``'s kind is searched on three float factors (sensor
noise std, action noise std, push force) over the lattice of the range at resolution range / 100:
LQR and LQG (one design each) and ``--learned-seeds`` seeds of a learned agent of
``studies/limits.toml`` (``--learned-agent``, default REINFORCE, trained with the study's agent
table, ``stop_at`` included, before the timing; each seed's nominal success is printed).
``search``: robustlab's engine as ``robustlab run`` runs ``[[searches]]`` in one task (this
benchmark runs in one process, as a run on one worker): the three searches in lockstep
(:func:`robustlab.search.search_in_lockstep`, ``points_per_round`` levels a round), round ``r`` of
all of them one evaluation, split by :func:`robustlab.study.searches.lockstep_batches` into batched
envs where every policy drives its own slots (:func:`robustlab.study.evaluate.evaluate_groups`): the
three searches share one env, each probe carrying the other searches' layers at their nominal (which
leave a slot exactly as it is; action noise at std 0 passes the action down untouched). ``grid``:
all 101 levels of the lattice, evaluated as the runner evaluates a sweep (one task per policy and
sweep, its levels side by side, ``max_batch`` slots at a time; the runner batches no levels across
sweeps or policies), its brackets read by the same bracket function. Both run in this process, timed
alternately; the brackets (``holds``, ``breaks``) must agree (``same_brackets``) for the row to
count. Where the grid also sees a level beyond ``breaks`` that holds again (``non_monotone``),
which a search that does not probe there cannot see, the row lists it under
``status_differences``. Rates are brackets per minute; the ratio is the grid's wall time over the
search's. Results are not written to disk by either.

A second row, ``breaking_point_search (classical only)``, times LQR and LQG alone (no goal): two
policies whose ``act`` costs little per slot, so the per-step Python of the env, the rollout and
the policies weighs most there.
"""

from __future__ import annotations

import argparse
import time
from functools import partial
from pathlib import Path

import pandas as pd

import robustlab  # noqa: F401
from benchmarks.competent_seed import EVAL_EPISODES, agent_table, nominal_envs, trained_seeds
from benchmarks.harness import compare, emit, machine_info, result
from robustlab.search import bracket_sides, search_in_lockstep, search_rounds
from robustlab.search.bisection import SPLITS
from robustlab.study.environments import make_envs
from robustlab.study.evaluate import DEFAULT_MAX_BATCH, evaluate_groups, evaluate_levels
from robustlab.study.searches import lockstep_batches, padding_layer
from robustlab.study.spec import EnvSpec

ENV = EnvSpec(id="robustlab/ContinuousCartPole-v1")
LIMITS = Path(__file__).resolve().parents[1] / "studies" / "limits.toml"
"""The study whose learned agent tables the benchmark trains."""
STEPS = 100
"""Lattice intervals per range: the resolution is range / 100, as the issue asks."""
THRESHOLD = 0.5
"""A level holds where at least half its episodes succeed."""
SEED = 10_000
"""The evaluation seed (``[eval] seed``'s default): episode i is reset with SEED + i."""

FACTORS = {
    "sensor_noise.std": ("sensor_noise", "std", (0.0, 0.5), {}),
    "action_noise.std": ("action_noise", "std", (0.0, 20.0), {}),
    "push.force": ("push", "force", (0.0, 200.0), {"rate": 2.0}),
}
"""Search name -> (perturbation, factor, range, fixed arguments); nominal: the range's low end."""


def _stack(search: str, index: int) -> list:
    name, factor, (low, high), fixed = FACTORS[search]
    return [(name, {**fixed, factor: low + (high - low) * index / STEPS})]


def success_rates(policy, search: str, indices, episodes: int) -> list[float]:
    """Each lattice level's success rate, the levels side by side in batched envs of at most
    ``DEFAULT_MAX_BATCH`` slots (as the runner groups a sweep's or a round's cells)."""
    per_batch = max(1, DEFAULT_MAX_BATCH // episodes)
    indices = list(indices)
    rates: list[float] = []
    for start in range(0, len(indices), per_batch):
        stacks = [_stack(search, i) for i in indices[start : start + per_batch]]
        rows = evaluate_levels(policy, partial(make_envs, ENV), stacks, episodes, SEED)
        rates += [float(r["success"].mean()) for r in rows]
    return rates


def group_success_rates(groups: list, episodes: int) -> list[float]:
    """Each ``(policy, stack)``'s success rate, side by side in batched envs of at most
    ``DEFAULT_MAX_BATCH`` slots (as ``evaluate_policy_cells`` runs a batch of a round)."""
    per_batch = max(1, DEFAULT_MAX_BATCH // episodes)
    rates: list[float] = []
    for start in range(0, len(groups), per_batch):
        rows = evaluate_groups(
            groups[start : start + per_batch], partial(make_envs, ENV), episodes, SEED
        )
        rates += [float(r["success"].mean()) for r in rows]
    return rates


def round_success_rates(policies: dict, wanted, episodes: int) -> list[float]:
    """Each ``(search, agent, level)`` point's success rate: one lockstep round of every
    search, split into batches as the runner splits it (:func:`lockstep_batches`)."""
    wanted = list(wanted)
    neutral = {search: padding_layer(*_stack(search, 0)[0]) for search in FACTORS}
    probes = [(search, _stack(search, i)) for search, _, i in wanted]
    rates = [0.0] * len(wanted)
    for indices, stacks in lockstep_batches(probes, neutral):
        agents = [_agent(wanted[i][1]) for i in indices]
        groups = [(policies[a], stack) for a, stack in zip(agents, stacks, strict=True)]
        for i, rate in zip(indices, group_success_rates(groups, episodes), strict=True):
            rates[i] = rate
    return rates


def _agent(key) -> str:
    """The agent of an engine key (a one-element tuple, or the bare name)."""
    return key[0] if isinstance(key, tuple) else key


def search_brackets(
    policies: dict, searches, episodes: int, points: int, split: str = "even"
) -> dict:
    """``{(agent, search): (holds, breaks, status, probes, rounds)}`` by the search engine, all
    agents and searches in lockstep (one task, as the runner runs them on one worker)."""
    rounds = {
        search: search_rounds(
            list(policies),
            low=0,
            high=STEPS,
            nominal=0,
            threshold=THRESHOLD,
            integer=True,
            resolution=1,
            points_per_round=points,
            key_names=["agent"],
            split=split,
        )
        for search in searches
    }
    found = search_in_lockstep(
        rounds, lambda wanted: round_success_rates(policies, wanted, episodes)
    )
    out = {}
    for search in searches:
        for row in found[search].itertuples():
            out[row.agent, search] = (
                _level(row.holds),
                _level(row.breaks),
                row.status,
                int(row.n_probes),
                int(row.rounds),
            )
    return out


def grid_brackets(policies: dict, searches, episodes: int) -> dict:
    """``{(agent, search): (holds, breaks, status, levels)}`` from the full lattice."""
    out = {}
    levels = list(range(STEPS + 1))
    for search in searches:
        for agent, policy in policies.items():
            rates = success_rates(policy, search, levels, episodes)
            b = bracket_sides(levels, rates, nominal=0, threshold=THRESHOLD)[0]
            out[agent, search] = (_level(b.holds), _level(b.breaks), b.status, len(levels))
    return out


def _level(value) -> int | None:
    """A lattice index, or None where the bracket has no such end."""
    return None if pd.isna(value) else int(value)


def learned_policies(agent: str, seeds: int, study: Path = LIMITS) -> tuple[dict, list[dict]]:
    """``{"agent/seed": policy}`` for seeds 0 … ``seeds − 1`` of ``study``'s agent table
    ``agent`` (trained as the study trains it, ``stop_at`` included:
    :func:`benchmarks.competent_seed.trained_seeds`), and each seed's nominal check (steps
    used, success over the evaluation episodes)."""
    from robustlab.agents.competence import run_check

    if seeds <= 0:
        return {}, []
    algo, settings, eval_seed = agent_table(study, agent)
    nominal = nominal_envs()
    episodes = [eval_seed + i for i in range(EVAL_EPISODES)]
    policies, checks = {}, []
    for seed, trained, _ in trained_seeds(algo, settings, range(seeds)):
        check = run_check(trained.policy, nominal, episodes)
        policies[f"{agent}/{seed}"] = trained.policy
        checks.append(
            {"agent": agent, "seed": seed, "train_steps": int(trained.train_steps),
             "nominal_success": check.success}
        )  # fmt: skip
    return policies, checks


def classical_policies() -> dict:
    """LQR and LQG designed on the nominal model (deterministic in the seed: one design each)."""
    from robustlab.agents import ALGORITHMS

    out = {}
    for algo in ("lqr", "lqg"):
        entry = ALGORITHMS[algo]
        out[algo] = entry.train(entry.make_config({}), None, seed=0, env_id=ENV.id).policy
    return out


def timed_row(
    name: str, policies: dict, searches, episodes: int, args, repeats: int, warmup: int,
    goal: float | None, **extra,
) -> dict:  # fmt: skip
    """One row: the search and the grid of ``policies``, timed alternately."""
    found: dict[str, dict] = {}

    def timed(which, fn):
        def work() -> int:
            found[which] = fn()
            return 60 * len(found[which])  # brackets a minute, once divided by the seconds

        return work

    start = time.perf_counter()
    ours, base = compare(
        timed(
            "search",
            lambda: search_brackets(policies, searches, episodes, args.points, args.split),
        ),
        timed("grid", lambda: grid_brackets(policies, searches, episodes)),
        repeats,
        warmup=warmup,
    )
    search, grid = found["search"], found["grid"]
    same = {k: v[:2] for k, v in search.items()} == {k: v[:2] for k, v in grid.items()}
    differences = [
        dict(agent=a, search=s, search_status=search[a, s][2], grid_status=grid[a, s][2])
        for (a, s) in search
        if (a, s) in grid and search[a, s][2] != grid[a, s][2]
    ]
    row = result(
        name,
        ours,
        base,
        5.0 if goal is None else goal,
        "brackets/min",
        search_s=round(60 * len(search) / ours, 2),
        grid_s=round(60 * len(grid) / base, 2),
        same_brackets=same,
        status_differences=differences,
        brackets=[
            dict(agent=a, search=s, holds=h, breaks=b, status=st, probes=n, rounds=r)
            for (a, s), (h, b, st, n, r) in search.items()
        ],
        search_rounds=max(r for *_, r in search.values()),
        probes=sum(n for *_, n, _ in search.values()),
        grid_levels=STEPS + 1,
        episodes=episodes,
        points_per_round=args.points,
        split=args.split,
        policies=list(policies),
        wall_s=round(time.perf_counter() - start, 1),
        **extra,
    )
    if goal is None:
        row["goal"], row["met"] = None, None
    else:
        row["met"] = bool(row["met"] and same)
    return row


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="tiny sizes, for the test suite")
    parser.add_argument(
        "--points",
        type=int,
        default=3,
        help="search levels per round (default 3, as studies/limits.toml's searches)",
    )
    parser.add_argument(
        "--episodes", type=int, default=100, help="episodes per level (default 100, as studies)"
    )
    parser.add_argument(
        "--split", choices=SPLITS, default="even", help="how rounds split a bracket (default even)"
    )
    parser.add_argument(
        "--learned-agent",
        default="reinforce",
        help="the agent table of studies/limits.toml to train seeds of (default reinforce)",
    )
    parser.add_argument(
        "--learned-seeds",
        type=int,
        default=3,
        help="seeds of the learned agent (default 3; 0: LQR and LQG only)",
    )
    args = parser.parse_args(argv)
    episodes = 10 if args.quick else args.episodes
    searches = list(FACTORS)[:1] if args.quick else list(FACTORS)
    repeats, warmup = (1, 0) if args.quick else (3, 1)
    seeds = 0 if args.quick else args.learned_seeds
    classical = classical_policies()
    learned, checks = learned_policies(args.learned_agent, seeds)
    everyone = {**classical, **learned}
    row = timed_row(
        "breaking_point_search", everyone, searches, episodes, args, repeats, warmup, 5.0,
        learned_seeds=checks,
    )  # fmt: skip
    rows = [emit(row)]
    if learned:
        row = timed_row(
            "breaking_point_search (classical only)", classical, searches, episodes, args,
            repeats, warmup, None,
        )  # fmt: skip
        rows.append(emit(row))
    return rows


if __name__ == "__main__":
    emit({"machine": machine_info()})
    main()
