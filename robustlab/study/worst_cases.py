"""A study's ``[[worst_case]]``: validated, planned per (agent, design seed), run as tasks.

Each worst case searches a box of factors (several perturbations combined into one stack per
candidate) with :func:`robustlab.search.worst_case.search_worst_case` for the worst condition
and the distance to failure, by the chosen method and, beside it, by a random search with the
same budget. A task searches one policy: each batch of candidates runs side by side in one
batched env (``evaluate_cells``, common random numbers) and is written as an atomic,
checksummed cell of kind ``"worst_case"`` before the next batch is asked for; a rerun reads the
finished cells instead of evaluating them, and since the optimisers are seeded explicitly it
retraces the same candidates and gives the same result.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import pandas as pd

from robustlab.results import WORST_CASE, WORST_CASE_RESULT_COLUMNS
from robustlab.search.worst_case import REFINE_ROUNDS, Dimension
from robustlab.study.errors import StudyError
from robustlab.study.levels import Perturbations, as_level_value
from robustlab.study.plan import EvalCell, design_seeds, is_one_design, stable_hash
from robustlab.study.searches import (
    _check_search_horizons,
    _with_factor,
    check_factor_range,
    check_threshold,
    factor_is_integer,
    factor_nominal,
)
from robustlab.study.spec import StudySpec, WorstCaseSpec, condition_name

CARRY_SHARE = 0.1
"""A factor *carries* the distance when its share of ``distance**2`` is at least this."""


# -- validation -------------------------------------------------------------------------------


def check_worst_cases(spec: StudySpec, source: str) -> tuple[WorstCaseSpec, ...]:
    """Validate ``spec.worst_case``; returns it unchanged where it is valid.

    One :class:`StudyError` for the first problem: a name that the nominal condition, a sweep,
    a search or another worst case has; an unknown perturbation or factor; a factor given
    twice; a range that does not hold the factor's nominal value or has fractional ends for a
    whole factor; a threshold outside [0, 1] for a success rate; or a budget too small for
    its batches.
    """
    from robustlab.results import NOMINAL
    from robustlab.wrappers import PERTURBATIONS

    taken = {condition_name(s) for s in spec.sweeps} | {str(s.name) for s in spec.searches}
    taken.add(NOMINAL)
    for i, case in enumerate(spec.worst_case):
        where = f"worst_case[{i}]"
        if case.name in taken:
            what = (
                "the nominal condition"
                if case.name == NOMINAL
                else "a sweep, a search or another worst case"
            )
            raise StudyError(
                source,
                f"{where}.name",
                f"duplicate name {case.name!r}: {what} has it; give the worst case its own name",
            )
        taken.add(case.name)
        seen: set[str] = set()
        for j, entry in enumerate(case.space):
            at = f"{where}.space[{j}]"
            if entry.perturbation not in PERTURBATIONS:
                raise StudyError(
                    source,
                    f"{at}.perturbation",
                    f"unknown perturbation {entry.perturbation!r}; known: "
                    f"{', '.join(sorted(PERTURBATIONS))} (worst cases take registry perturbations)",
                )
            label = f"{entry.perturbation}.{entry.factor}"
            if label in seen:
                raise StudyError(
                    source, f"{at}.factor", f"{label} is already in the space; give each once"
                )
            seen.add(label)
            check_factor_range(entry, source, at, "distances are measured from it")
            _check_search_horizons(spec, entry, source, at)  # type: ignore[arg-type]
        check_threshold(case, source, where)
        least = min_budget(case.batch)
        if case.budget < least:
            raise StudyError(
                source,
                f"{where}.budget",
                f"expected at least {least} conditions for batch = {case.batch} (two phases, "
                f"{REFINE_ROUNDS} refining batches), got {case.budget}",
            )
    return tuple(spec.worst_case)


def min_budget(batch: int) -> int:
    """The smallest budget a worst case with ``batch`` candidates a round can run on: half for
    the worst case, half for the distance, of which :data:`REFINE_ROUNDS` batches refine."""
    return 2 * (REFINE_ROUNDS + 1) * batch


# -- planning ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class WorstCasePlan:
    """One validated worst case with its box's dimensions."""

    spec: WorstCaseSpec
    dimensions: tuple[Dimension, ...]

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def labels(self) -> list[str]:
        """The factors as ``<perturbation>.<factor>``, in ``space`` order."""
        return [d.name for d in self.dimensions]

    def perturbations(self, point: tuple[float, ...]) -> Perturbations:
        """The stack that realises ``point``: one layer per perturbation (in order of first
        appearance in ``space``), its fixed arguments with its factors set."""
        layers: dict[str, dict[str, Any]] = {}
        for entry, dim, value in zip(self.spec.space, self.dimensions, point, strict=True):
            base = layers.get(entry.perturbation, dict(entry.arguments))
            level = int(value) if dim.integer else as_level_value(value)
            layers[entry.perturbation] = _with_factor(
                {**entry.arguments, **base}, entry.factor, level
            )
        return list(layers.items())

    def cell(self, agent: str, seed: int, point: tuple[float, ...]) -> EvalCell:
        """The candidate ``point`` as an eval cell of kind ``"worst_case"`` (its first two
        factors in ``factor``/``level`` and ``factor_2``/``level_2``)."""
        labels = self.labels
        return EvalCell(
            agent,
            seed,
            self.name,
            labels[0],
            float(point[0]),
            labels[1] if len(labels) > 1 else "",
            float(point[1]) if len(labels) > 1 else math.nan,
            self.perturbations(point),
            kind=WORST_CASE,
            factors=tuple(
                (entry.perturbation, entry.factor, float(value))
                for entry, value in zip(self.spec.space, point, strict=True)
            ),
        )


def plan_worst_cases(spec: StudySpec) -> list[WorstCasePlan]:
    """Every worst case of the study, with its dimensions (nominal values, whole or not)."""
    from robustlab.wrappers import PERTURBATIONS

    plans = []
    for case in spec.worst_case:
        dims = tuple(
            Dimension(
                f"{e.perturbation}.{e.factor}",
                float(e.range[0]),
                float(e.range[1]),
                factor_nominal(e.perturbation, e.factor, dict(e.arguments)),
                factor_is_integer(PERTURBATIONS[e.perturbation].config, e.factor),
            )
            for e in case.space
        )
        plans.append(WorstCasePlan(case, dims))
    return plans


def worst_case_keys(spec: StudySpec) -> list[tuple[str, int]]:
    """``(agent, design seed)`` of every policy a worst case runs on."""
    return [(a.name, seed) for a in spec.agents for seed in design_seeds(spec, a)]


def candidate_bound(spec: StudySpec) -> int:
    """Most candidates all the study's worst cases evaluate: per worst case and policy, the
    method's budget and the random search's (one budget where the method is random)."""
    per_policy = sum(c.budget * (1 if c.method == "random" else 2) for c in spec.worst_case)
    return per_policy * len(worst_case_keys(spec))


def optimiser_seed(name: str, agent: str, design_seed: int) -> int:
    """The explicit seed of a worst case's optimiser on one policy (the random search beside
    it takes this + 1000)."""
    return int(stable_hash([name, agent, design_seed], 8), 16) % 2**31


# -- the task ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class WorstCaseTask:
    """Run one worst case on the policy in ``model_dir`` (one agent, one design seed)."""

    spec: StudySpec
    worst_case: str
    agent: str
    seed: int
    model_dir: str
    run_dir: str


def _metric(rows: pd.DataFrame, metric: str) -> float:
    return float(rows["success"].mean() if metric == "success" else rows["return"].mean())


def run_worst_case_task(task: WorstCaseTask) -> list[dict[str, Any]]:
    """Search one policy by the method and by random search; returns the result rows (one per
    method, as in ``worst_cases.parquet``).

    Candidates whose cell is already written and intact are read, not evaluated (a damaged
    cell is quarantined and evaluated again); the rest of each batch runs side by side.
    """
    from pathlib import Path

    from robustlab.agents import load_policy
    from robustlab.paths import path_inside
    from robustlab.results import EPISODE_COLUMNS
    from robustlab.search.worst_case import search_worst_case
    from robustlab.study import store
    from robustlab.study.tasks import CellsOutOfMemory, evaluate_cells, limit_threads

    limit_threads()
    plan = next(p for p in plan_worst_cases(task.spec) if p.name == task.worst_case)
    case = plan.spec
    run_dir = Path(task.run_dir)
    cells_dir = path_inside(run_dir, "cells")
    policy = None

    def evaluate(points: list[tuple[float, ...]]) -> list[float]:
        nonlocal policy
        cells = [plan.cell(task.agent, task.seed, p) for p in points]
        missing = []
        for cell in cells:
            path = path_inside(cells_dir, f"{cell.cell_id}.parquet")
            problem = store.parquet_problem(path, EPISODE_COLUMNS)
            if problem is not None:
                if problem != "missing":
                    store.quarantine(run_dir, path, f"cells/{path.name}", problem)
                missing.append(cell)
        if missing:
            if policy is None:
                policy = load_policy(task.model_dir)
            _, failed = evaluate_cells(
                task.spec, task.agent, policy, tuple(missing), str(cells_dir)
            )
            if failed:
                raise CellsOutOfMemory(failed)
        values = []
        for cell in cells:
            rows = pd.read_parquet(
                path_inside(cells_dir, f"{cell.cell_id}.parquet"), columns=["success", "return"]
            )
            values.append(_metric(rows, case.metric))
        return values

    seed = optimiser_seed(plan.name, task.agent, task.seed)
    methods = [(case.method, seed)]
    if case.method != "random":
        methods.append(("random", seed + 1000))
    outcomes = [
        (
            search_worst_case(
                plan.dimensions,
                evaluate,
                threshold=case.threshold,
                budget=case.budget,
                method=method,
                seed=s,
                batch=case.batch,
            ),
            s,
        )
        for method, s in methods
    ]
    agent = task.spec.agent(task.agent)
    random_outcome = outcomes[-1][0]
    rows = []
    for outcome, s in outcomes:
        versus = outcome is not random_outcome
        rows.append(
            {
                "study": task.spec.name,
                "agent": task.agent,
                "algorithm": agent.algo,
                "worst_case": plan.name,
                "method": outcome.method,
                "train_seed": None if is_one_design(agent.algo) else task.seed,
                "design_seed": task.seed,
                "optimiser_seed": s,
                "factors": json.dumps(plan.labels),
                "metric": case.metric,
                "threshold": float(case.threshold),
                "budget": case.budget,
                "n_evaluated": len(outcome.candidates),
                "nominal_metric": outcome.nominal_metric,
                "worst_metric": outcome.worst_metric,
                "worst": _named(plan.labels, outcome.worst),
                "distance": outcome.distance,
                "distance_status": outcome.status,
                "nearest": _named(plan.labels, outcome.nearest),
                "direction": _named(plan.labels, outcome.direction),
                "carried_by": carried_by(plan.labels, outcome.direction),
                "beats_random": compare(outcome.distance, random_outcome.distance)
                if versus
                else "",
                "beats_random_worst": (
                    compare(outcome.worst_metric, random_outcome.worst_metric) if versus else ""
                ),
                "candidates": json.dumps(
                    [[[_number(v) for v in p], float(m)] for p, m in outcome.candidates]
                ),
            }
        )
    return rows


def _named(labels: list[str], values: tuple[float, ...]) -> str:
    return json.dumps({k: _number(v) for k, v in zip(labels, values, strict=False)})


def _number(value: float) -> int | float:
    return int(value) if float(value).is_integer() else float(value)


def carried_by(labels: list[str], direction: tuple[float, ...]) -> str:
    """The factors that carry a distance: those with at least :data:`CARRY_SHARE` of
    ``distance**2``, largest first, with their shares (``"obs_delay.steps 81%, ..."``);
    ``""`` for a zero or missing distance.

    >>> carried_by(["a", "b", "c"], (0.9, -0.3, 0.05))
    'a 90%, b 10%'
    """
    total = sum(x * x for x in direction)
    if not direction or total == 0:
        return ""
    shares = sorted(
        ((x * x / total, k) for k, x in zip(labels, direction, strict=True)), reverse=True
    )
    return ", ".join(f"{k} {share:.0%}" for share, k in shares if share >= CARRY_SHARE)


def compare(method: float, random: float) -> str:
    """``"yes"`` where the method's value (a distance, a worst metric) is lower than the
    random search's, ``"tie"`` where they are equal (or neither found one), else ``"no"``; a
    distance found beats none found."""
    m, r = (math.inf if math.isnan(x) else x for x in (method, random))
    if math.isclose(m, r, rel_tol=1e-9, abs_tol=1e-12) or m == r:
        return "tie"
    return "yes" if m < r else "no"


def worst_case_frame(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """``worst_cases.parquet``'s table from task rows, typed and in a stable order."""
    from robustlab.study.store import typed

    frame = pd.DataFrame(rows, columns=list(WORST_CASE_RESULT_COLUMNS))
    frame = typed(frame, WORST_CASE_RESULT_COLUMNS)
    return frame.sort_values(
        ["worst_case", "agent", "design_seed", "method"], kind="stable"
    ).reset_index(drop=True)


def candidate_ids(spec: StudySpec, table: pd.DataFrame) -> list[str]:
    """The cell ids of every candidate a ``worst_cases.parquet`` table lists."""
    plans = {p.name: p for p in plan_worst_cases(spec)}
    out = []
    for record in table.to_dict("records"):
        plan = plans.get(record["worst_case"])
        if plan is None:
            continue
        for values, _ in json.loads(record["candidates"]):
            point = tuple(float(v) for v in values)
            out.append(plan.cell(record["agent"], int(record["design_seed"]), point).cell_id)
    return list(dict.fromkeys(out))
