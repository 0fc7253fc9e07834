"""Breaking-point search against the batched grid that gives the same brackets (issue 14 item 7).

Every agent × design seed (LQR and LQG, one design each) is searched on three float factors (sensor
noise std, action noise std, push force) over the lattice of the range at resolution range / 100.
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
alternately; the brackets must agree (``same_brackets``) for the row to count. Rates are brackets
per minute; the ratio is the grid's wall time over the search's. Results are not written to disk by
either.
"""

from __future__ import annotations

import argparse
import time
from functools import partial

import pandas as pd

import robustlab  # noqa: F401
from benchmarks.harness import compare, emit, machine_info, result
from robustlab.search import bracket_sides, search_in_lockstep, search_rounds
from robustlab.search.bisection import SPLITS
from robustlab.study.environments import make_envs
from robustlab.study.evaluate import DEFAULT_MAX_BATCH, evaluate_groups, evaluate_levels
from robustlab.study.searches import lockstep_batches, padding_layer
from robustlab.study.spec import EnvSpec

ENV = EnvSpec(id="robustlab/ContinuousCartPole-v1")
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


def classical_policies() -> dict:
    """LQR and LQG designed on the nominal model (deterministic in the seed: one design each)."""
    from robustlab.agents import ALGORITHMS

    out = {}
    for algo in ("lqr", "lqg"):
        entry = ALGORITHMS[algo]
        out[algo] = entry.train(entry.make_config({}), None, seed=0, env_id=ENV.id).policy
    return out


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
    args = parser.parse_args(argv)
    episodes = 10 if args.quick else args.episodes
    searches = list(FACTORS)[:1] if args.quick else list(FACTORS)
    repeats = 1 if args.quick else 3
    policies = classical_policies()
    found: dict[str, dict] = {}

    def timed(name, fn):
        def work() -> int:
            found[name] = fn()
            return 60 * len(found[name])  # brackets a minute, once divided by the seconds

        return work

    start = time.perf_counter()
    ours, base = compare(
        timed(
            "search",
            lambda: search_brackets(policies, searches, episodes, args.points, args.split),
        ),
        timed("grid", lambda: grid_brackets(policies, searches, episodes)),
        repeats,
        warmup=0 if args.quick else 1,
    )
    same = {k: v[:3] for k, v in found["search"].items()} == {
        k: v[:3] for k, v in found["grid"].items()
    }
    row = result(
        "breaking_point_search",
        ours,
        base,
        5.0,
        "brackets/min",
        search_s=round(60 * len(found["search"]) / ours, 2),
        grid_s=round(60 * len(found["grid"]) / base, 2),
        same_brackets=same,
        brackets=[
            dict(agent=a, search=s, holds=h, breaks=b, status=st, probes=n, rounds=r)
            for (a, s), (h, b, st, n, r) in found["search"].items()
        ],
        search_rounds=max(r for *_, r in found["search"].values()),
        grid_levels=STEPS + 1,
        episodes=episodes,
        points_per_round=args.points,
        split=args.split,
        policies=list(policies),
        wall_s=round(time.perf_counter() - start, 1),
    )
    row["met"] = bool(row["met"] and same)
    return [emit(row)]


if __name__ == "__main__":
    emit({"machine": machine_info()})
    main()
