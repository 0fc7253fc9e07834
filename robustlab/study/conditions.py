"""The factors of every condition a run evaluated: ``runs/<study>/conditions.parquet``.

An episode names its condition by ``condition_id``; this table holds one row per condition and
factor (perturbation, factor, value), so conditions of any number of factors (crossed sweeps,
worst-case candidates) are read by a join, while one-factor conditions keep ``factor``/``level``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from robustlab.paths import path_inside
from robustlab.results import CONDITION_COLUMNS
from robustlab.study import store
from robustlab.study.plan import EvalCell, plan_study
from robustlab.study.spec import StudySpec

CONDITIONS = store.CONDITIONS


def result_cells(spec: StudySpec, run_dir: Path) -> list[EvalCell]:
    """The cells whose episodes a run's ``episodes.parquet`` can hold: the plan's eval cells,
    the probes ``searches.parquet`` lists and the candidates ``worst_cases.parquet`` lists
    (where those are written and intact)."""
    cells = list(plan_study(spec).eval)
    path = path_inside(run_dir, store.SEARCHES)
    if spec.searches and store.parquet_problem(path) is None:
        from robustlab.study.searches import fixed_of, plan_searches

        plans = {p.name: p for p in plan_searches(spec)}
        for record in pd.read_parquet(path).to_dict("records"):
            plan = plans.get(record["search"])
            if plan is None:
                continue
            fixed, seed = fixed_of(record.get("fixed", "{}")), int(record["design_seed"])
            for level, _ in json.loads(record["probes"]):
                cells.append(plan.cell(record["agent"], seed, level, fixed))
    path = path_inside(run_dir, store.WORST_CASES)
    if spec.worst_case and store.parquet_problem(path) is None:
        from robustlab.study.worst_cases import plan_worst_cases

        plans = {p.name: p for p in plan_worst_cases(spec)}
        for record in pd.read_parquet(path).to_dict("records"):
            plan = plans.get(record["worst_case"])
            if plan is None:
                continue
            for values, _ in json.loads(record["candidates"]):
                point = tuple(float(v) for v in values)
                cells.append(plan.cell(record["agent"], int(record["design_seed"]), point))
    return cells


def conditions_frame(cells: list[EvalCell]) -> pd.DataFrame:
    """``conditions.parquet``'s table for ``cells``: one row per distinct condition and factor,
    sorted by kind, condition, condition id and position."""
    rows, seen = [], set()
    for cell in cells:
        if cell.condition_id in seen:
            continue
        seen.add(cell.condition_id)
        for position, (perturbation, factor, value) in enumerate(cell.factors):
            rows.append(
                {
                    "condition_id": cell.condition_id,
                    "kind": cell.kind,
                    "condition": cell.condition,
                    "position": position,
                    "perturbation": perturbation,
                    "factor": factor,
                    "value": float(value),
                }
            )
    frame = store.typed(pd.DataFrame(rows, columns=list(CONDITION_COLUMNS)), CONDITION_COLUMNS)
    keys = ["kind", "condition", "condition_id", "position"]
    return frame.sort_values(keys, kind="stable").reset_index(drop=True)


def write_conditions(spec: StudySpec, run_dir: Path) -> Path:
    """Write ``conditions.parquet`` for the run's result cells; returns its path."""
    target = path_inside(run_dir, CONDITIONS)
    store.atomic_write_parquet(target, conditions_frame(result_cells(spec, run_dir)))
    return target


def upgrade_cells(spec: StudySpec, run_dir: Path) -> int:
    """Give the result cells written before episodes had ``condition_id`` that column (from the
    cell, so the same value a fresh cell has), rewriting each atomically with its checksum;
    returns how many were rewritten. Other cells are not read (only their schema is)."""
    import pyarrow.parquet as pq

    from robustlab.results import EPISODE_COLUMNS

    count = 0
    for cell in result_cells(spec, run_dir):
        path = path_inside(run_dir, "cells", f"{cell.cell_id}.parquet")
        if not path.exists() or store.parquet_problem(path) is not None:
            continue
        if "condition_id" in pq.read_schema(path).names:
            continue
        rows = pd.read_parquet(path).assign(condition_id=cell.condition_id)
        store.atomic_write_parquet(path, store.typed(rows, EPISODE_COLUMNS))
        count += 1
    return count
