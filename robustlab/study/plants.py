"""Evaluation on other plants than the one an agent trained on (``[eval] plants``).

A sim-to-real study trains on a sim and tests on a plant (the hardware twin, or a rig behind
:mod:`robustlab.plant`). Each named plant is one more condition of every policy: level 0, no
perturbation, its episodes run on the plant's own env with the study's common random numbers
(episode ``i`` reset with ``[eval] seed + i``, as on the nominal plant). The nominal condition
stays on the training env, so ``R_sim − R_plant`` is a paired difference per policy.

``[identify]`` identifies a plant before training; an env with ``params_from = "identify"``
(an agent's, the study's or a plant's) takes the identified values of the fitted fields, so
LQR/LQG are designed on, and learned agents trained on, the identified model
(:func:`with_identified`).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from robustlab.results import SWEEP
from robustlab.study.errors import StudyError
from robustlab.study.plan import EvalCell, Plan, stable_hash
from robustlab.study.spec import EnvSpec, StudySpec

IDENTIFIED = "identified.toml"
"""The file ``[identify]`` writes in the run folder."""

PLANT_FACTOR = "plant"
"""The ``factor`` of a plant condition's rows (its ``level`` is 0)."""


def plant_cells(spec: StudySpec, plan: Plan) -> list[EvalCell]:
    """One cell per designed policy (train cell) and plant of ``[eval] plants``."""
    taken = {c.condition for c in plan.eval}
    for name in spec.eval.plants:
        if name in taken:
            raise StudyError(
                f"study {spec.name!r}", f"eval.plants.{name}", "a name no sweep or search uses"
            )
    # the plant's spec is part of the cell's id: a plant changed under its name (params,
    # success, identified values) is evaluated again, never read back stale
    plants = {
        name: stable_hash(env.model_dump(mode="json"), 12) for name, env in spec.eval.plants.items()
    }
    return [
        EvalCell(
            cell.agent, cell.seed, name, PLANT_FACTOR, 0.0, "", math.nan, [], SWEEP, plant=plant
        )
        for cell in plan.train
        for name, plant in plants.items()
    ]


def with_plant_cells(spec: StudySpec, plan: Plan) -> Plan:
    """``plan`` with the cells of ``[eval] plants`` appended."""
    if not spec.eval.plants:
        return plan
    return Plan(train=plan.train, eval=[*plan.eval, *plant_cells(spec, plan)])


def plant_spec(spec: StudySpec, condition: str) -> StudySpec:
    """The spec a condition's cells are evaluated with: for a plant, every agent's env is the
    plant's (the policy itself is the one trained on its own env); else ``spec``."""
    plant = spec.eval.plants.get(condition)
    if plant is None:
        return spec
    agents = tuple(a.model_copy(update={"env": plant}) for a in spec.agents)
    return spec.model_copy(update={"env": plant, "agents": agents})


def identify_plant(spec: StudySpec, path: Path) -> Path:
    """Run the study's ``[identify]`` and write its result to ``path`` (TOML), unless the same
    ``[identify]`` wrote it already (identification is the slowest part of a small study; a
    rerun keeps it). The file's ``source.identify`` records which table made it."""
    import gymnasium as gym

    from robustlab.envs import ENV_IDS, PARAM_NAMES, CartPoleParams
    from robustlab.sysid import identify, write_identified

    config = spec.identify
    assert config is not None
    made_by = stable_hash(config.model_dump(mode="json"), 12)
    if path.exists():
        from robustlab.sysid import load_identified

        # kept on reruns unless [identify] changed (a file without the record is kept too)
        if load_identified(path).source.get("identify", made_by) == made_by:
            return path
    model_id = config.model or spec.env.id
    if model_id not in ENV_IDS:
        raise StudyError(f"study {spec.name!r}", "identify.model", f"one of {', '.join(ENV_IDS)}")
    prior = CartPoleParams(**{k: v for k, v in ENV_IDS[model_id].items() if k in PARAM_NAMES})
    kwargs = dict(config.env.params)
    if config.env.max_episode_steps is not None:
        kwargs["max_episode_steps"] = config.env.max_episode_steps
    env = gym.make(config.env.id, **kwargs)
    try:
        result = identify(
            env, episodes=config.episodes, seed=config.seed, model=prior, fields=config.fields
        )
    except ValueError as error:
        raise StudyError(f"study {spec.name!r}", "identify", str(error)) from None
    finally:
        env.close()
    result = dataclasses.replace(result, source={**result.source, "identify": made_by})
    return write_identified(result, path)


def _env_places(spec: StudySpec) -> list[tuple[str, EnvSpec]]:
    """Every env of ``spec`` that may take identified parameters, with its field."""
    places = [("env", spec.env)]
    places += [(f"agents[{i}].env", a.env) for i, a in enumerate(spec.agents) if a.env]
    places += [(f"eval.plants.{name}", env) for name, env in spec.eval.plants.items()]
    return places


def needs_identified(spec: StudySpec) -> bool:
    """Whether an env of ``spec`` takes its parameters from ``[identify]``."""
    return any(env.params_from is not None for _, env in _env_places(spec))


def check_identified(spec: StudySpec, source: str) -> None:
    """Refuse ``params_from`` where it cannot be honoured (``load_study``'s check)."""
    from robustlab.envs import ENV_IDS

    if spec.identify is not None and spec.identify.env.params_from is not None:
        raise StudyError(
            source, "identify.env.params_from", "none: the plant identified is not a model of it"
        )
    for where, env in _env_places(spec):
        if env.params_from is None:
            continue
        if spec.identify is None:
            raise StudyError(
                source,
                f"{where}.params_from",
                'an [identify] table: params_from = "identify" takes the parameters it fits',
            )
        if env.id not in ENV_IDS:
            raise StudyError(
                source,
                f"{where}.id",
                f"a sim whose parameters are CartPoleParams ({', '.join(ENV_IDS)}) with "
                f'params_from = "identify", got {env.id!r}',
            )
        fitted = sorted(set(env.params) & set(spec.identify.fields))
        if fitted:
            raise StudyError(
                source,
                f"{where}.params",
                f"no field that [identify] fits ({', '.join(fitted)}): params_from = "
                '"identify" sets them; drop them from params, or from identify.fields',
            )


def with_identified(spec: StudySpec, path: Path) -> StudySpec:
    """``spec`` with every ``params_from = "identify"`` env's fitted fields set to the values
    identified in ``path`` (``identified.toml``); ``spec`` itself where none asks, or before
    the file exists. Idempotent: a resolved spec keeps ``params_from`` and takes the file's
    values again, so the model keys name the values trained on."""
    if not needs_identified(spec) or not path.exists():
        return spec
    from robustlab.sysid import load_identified

    try:
        result = load_identified(path)
    except ValueError as error:
        raise StudyError(str(path), "", str(error)) from None
    values = {name: float(getattr(result.params, name)) for name in result.intervals}

    def resolve(env: EnvSpec | None) -> Any:
        if env is None or env.params_from is None:
            return env
        return env.model_copy(update={"params": {**env.params, **values}})

    agents = tuple(a.model_copy(update={"env": resolve(a.env)}) for a in spec.agents)
    plants = {name: resolve(env) for name, env in spec.eval.plants.items()}
    return spec.model_copy(
        update={
            "env": resolve(spec.env),
            "agents": agents,
            "eval": spec.eval.model_copy(update={"plants": plants}),
        }
    )


def without_identified(spec: StudySpec) -> StudySpec:
    """``spec`` as written: the values :func:`with_identified` filled in taken out again (what
    the spec's hash is of, so a run folder's resolved manifest hashes as its study file)."""
    if not needs_identified(spec) or spec.identify is None:
        return spec
    fitted = set(spec.identify.fields)

    def strip(env: EnvSpec | None) -> Any:
        if env is None or env.params_from is None:
            return env
        return env.model_copy(
            update={"params": {k: v for k, v in env.params.items() if k not in fitted}}
        )

    agents = tuple(a.model_copy(update={"env": strip(a.env)}) for a in spec.agents)
    plants = {name: strip(env) for name, env in spec.eval.plants.items()}
    return spec.model_copy(
        update={
            "env": strip(spec.env),
            "agents": agents,
            "eval": spec.eval.model_copy(update={"plants": plants}),
        }
    )


PLANT_COLUMNS = ("deadline_misses", "latency_mean_s", "latency_max_s")
"""The episodes' columns a plant behind :mod:`robustlab.plant` measures (0 and NaN in sim)."""


def upgrade_plant_columns(spec: StudySpec, run_dir: Path) -> int:
    """Give the result cells written before episodes had :data:`PLANT_COLUMNS` those columns
    at their defaults (simulated episodes: no deadline missed, no latency measured),
    rewriting each atomically with its checksum; returns how many were rewritten. Other
    cells are not read (only their schema is)."""
    import pandas as pd
    import pyarrow.parquet as pq

    from robustlab.paths import path_inside
    from robustlab.results import EPISODE_COLUMNS, EPISODE_DEFAULTS
    from robustlab.study import store
    from robustlab.study.conditions import result_cells

    count = 0
    for cell in result_cells(spec, run_dir):
        path = path_inside(run_dir, "cells", f"{cell.cell_id}.parquet")
        if not path.exists() or store.parquet_problem(path) is not None:
            continue
        missing = [c for c in PLANT_COLUMNS if c not in pq.read_schema(path).names]
        if not missing:
            continue
        rows = pd.read_parquet(path)
        rows = rows.assign(**{c: EPISODE_DEFAULTS[c] for c in missing})
        store.atomic_write_parquet(path, rows.astype({c: EPISODE_COLUMNS[c] for c in missing}))
        count += 1
    return count
