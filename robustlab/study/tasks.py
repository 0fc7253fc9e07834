"""The work a worker does: train a group of cells, or evaluate one policy on a list of cells.

Tasks take and return plain, picklable data and write their results themselves, atomically, so
the same functions run in-process, in a process pool or as Ray tasks with the same results.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import pandas as pd

from robustlab.paths import path_inside
from robustlab.results import EPISODE_COLUMNS
from robustlab.study import store
from robustlab.study.environments import judge_success, make_envs, nominal_params
from robustlab.study.errors import os_faults
from robustlab.study.evaluate import evaluate_groups, iter_evaluate
from robustlab.study.plan import EvalCell, TrainCell, training_perturbations
from robustlab.study.spec import StudySpec, algorithm_config

CURVE_FILE = "curve.parquet"


@dataclass(frozen=True)
class TrainTask:
    """Train ``cells`` (one agent, several seeds; in lockstep where the algorithm can)."""

    spec: StudySpec
    agent: str
    cells: tuple[TrainCell, ...]
    cache_dir: str


@dataclass(frozen=True)
class EvalTask:
    """Evaluate the policy in ``model_dir`` on ``cells``, one result file per cell."""

    spec: StudySpec
    agent: str
    seed: int
    model_dir: str
    cells: tuple[EvalCell, ...]
    cells_dir: str


def limit_threads() -> None:
    """One torch thread per worker: on small networks more threads only contend for cores."""
    import torch

    torch.set_num_threads(1)


def run_train_task(task: TrainTask) -> list[str]:
    """Train the task's cells and store each model in the cache; returns the cache keys."""
    from robustlab.agents import ALGORITHMS

    limit_threads()
    agent = task.spec.agent(task.agent)
    env = task.spec.env_of(agent)
    algorithm = ALGORITHMS[agent.algo]
    config = algorithm_config(agent)
    make = partial(make_envs, env, perturbations=training_perturbations(agent))
    results = algorithm.train_many(
        [config] * len(task.cells),
        make,
        [cell.seed for cell in task.cells],
        env_id=env.id,
        model_params=nominal_params(env),
        check_envs=partial(make_envs, env),  # stop_at's checks: the nominal plant
    )
    cache = Path(task.cache_dir)
    for cell, result in zip(task.cells, results, strict=True):
        target = path_inside(cache, cell.key)
        with os_faults("save the trained model to", target):
            # Saved whole with its checksums in a staging folder, then renamed into place.
            staging = Path(tempfile.mkdtemp(dir=_ensure(cache), prefix=f".{cell.key}."))
            try:
                result.policy.save(staging)
                result.curve.to_parquet(staging / CURVE_FILE, index=False)
                store.write_model_sums(staging)
                try:
                    staging.rename(target)
                except OSError:
                    # Another run trained the same model meanwhile: same key, same model.
                    if not target.exists():
                        raise
                    shutil.rmtree(staging)
            except BaseException:
                shutil.rmtree(staging, ignore_errors=True)
                raise
    return [cell.key for cell in task.cells]


def _ensure(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    return path


class CellsOutOfMemory(MemoryError):
    """Cells of an eval task that ran out of memory; the task's other cells were written."""

    def __init__(self, failed: dict[str, str]):
        self.failed = dict(failed)
        """Cell id -> the reason (the MemoryError's message)."""
        super().__init__(f"{len(failed)} cell(s) ran out of memory")

    def __reduce__(self):  # picklable across process pools and Ray
        return (type(self), (self.failed,))


def memory_reason(error: MemoryError) -> str:
    """A MemoryError as one line (numpy's says how much it could not allocate)."""
    return " ".join(str(error).split()) or "out of memory"


def run_eval_task(task: EvalTask) -> list[str]:
    """Evaluate one policy on each cell; returns the ids of the cells written.

    The task's cells (one sweep's levels) run side by side in one batched env where their
    perturbations share a structure and ``len(cells) · episodes <= [eval] max_batch``; a cell
    with more episodes runs alone, ``max_batch`` episodes at a time, its rows streamed to its
    file batch by batch. The rows are the same either way. A cell that runs out of memory does
    not stop the others: they are written, then :class:`CellsOutOfMemory` names it.
    """
    from robustlab.agents import load_policy

    limit_threads()
    policy = load_policy(task.model_dir)
    done, failed = evaluate_cells(task.spec, task.agent, policy, task.cells, task.cells_dir)
    if failed:
        raise CellsOutOfMemory(failed)
    return done


def evaluate_cells(
    spec: StudySpec, agent_name: str, policy, cells: tuple[EvalCell, ...], cells_dir: str
) -> tuple[list[str], dict[str, str]]:
    """Evaluate ``policy`` on ``cells`` and write each cell's file; returns the ids written and
    ``{cell id: reason}`` of those that ran out of memory (see :func:`run_eval_task`)."""
    return evaluate_policy_cells(spec, [(policy, cell) for cell in cells], cells_dir)


def evaluate_policy_cells(
    spec: StudySpec, entries, cells_dir: str
) -> tuple[list[str], dict[str, str]]:
    """Evaluate each ``(policy, cell)`` of ``entries`` (the cell names its agent) and write
    each cell's file; returns the ids written and ``{cell id: reason}`` of those that ran out
    of memory. Entries run side by side in one batched env, ``[eval] max_batch`` slots at a
    time, where their perturbations share a structure and their agents one env, whatever
    policy each drives (``evaluate_groups``: the probes of every agent and seed of a search
    round); the rows are the same as each cell's alone."""
    from robustlab.wrappers import can_share_env
    from robustlab.wrappers.horizon import HorizonWarning

    episodes, seed, deterministic = spec.eval.episodes, spec.eval.seed, spec.eval.deterministic
    per_batch = max(1, spec.eval.max_batch // episodes)
    done: list[str] = []
    failed: dict[str, str] = {}
    by_env: dict[str, list] = {}
    for policy, cell in entries:
        env = spec.env_of(spec.agent(cell.agent))
        by_env.setdefault(env.model_dump_json(), []).append((policy, cell))
    with warnings.catch_warnings():
        # The study's validation has reported what reaches beyond the episode, once.
        warnings.simplefilter("ignore", HorizonWarning)
        for mine in by_env.values():
            env = spec.env_of(spec.agent(mine[0][1].agent))
            for start in range(0, len(mine), per_batch):
                group = mine[start : start + per_batch]
                stacks = [c.perturbations for _, c in group]
                results = None  # None: cell by cell (a real perturbation error propagates)
                try:
                    if can_share_env(stacks):
                        results = evaluate_groups(
                            [(p, c.perturbations) for p, c in group],
                            partial(make_envs, env), episodes, seed, deterministic,
                        )  # fmt: skip
                except MemoryError as error:
                    failed.update({c.cell_id: memory_reason(error) for _, c in group})
                    continue
                for i, (policy, cell) in enumerate(group):
                    agent = spec.agent(cell.agent)
                    try:
                        if results is not None:
                            _write_cell(spec, cells_dir, agent, cell, [results[i]])
                        else:
                            make = partial(make_envs, env, perturbations=cell.perturbations)
                            batches = iter_evaluate(
                                policy, make, episodes, seed, deterministic, spec.eval.max_batch
                            )
                            _write_cell(spec, cells_dir, agent, cell, batches)
                    except MemoryError as error:
                        failed[cell.cell_id] = memory_reason(error)
                        continue
                    done.append(cell.cell_id)
    return done, failed


def _write_cell(
    spec: StudySpec, cells_dir: str, agent, cell: EvalCell, batches: Iterable[pd.DataFrame]
) -> None:
    """Write the cell's rows, given as batches, to its file (atomically, one row group per
    batch, so that only one batch of rows is in memory at a time)."""
    columns = [
        ("study", spec.name),
        ("agent", agent.name),
        ("algorithm", agent.algo),
        ("train_seed", cell.seed),
        ("kind", cell.kind),
        ("condition", cell.condition),
        ("condition_id", cell.condition_id),
        ("factor", cell.factor),
        ("level", cell.level),
        ("factor_2", cell.factor_2),
        ("level_2", cell.level_2),
    ]

    def tables() -> Iterator[pd.DataFrame]:
        for rows in batches:
            rows = judge_success(spec.env_of(agent), rows)  # the env's own success, or NA
            for position, (column, value) in enumerate(columns):
                rows.insert(position, column, value)
            yield store.typed(rows, EPISODE_COLUMNS)

    path = path_inside(cells_dir, f"{cell.cell_id}.parquet")
    _atomic_write_parquet_batches(path, tables())


ROW_GROUP_ROWS = 16_384
"""Rows per Parquet row group of a cell's file: what a worker buffers before writing. Fixed, so
that a cell's file is laid out the same whatever ``max_batch`` is."""


def _atomic_write_parquet_batches(path: Path, frames: Iterable[pd.DataFrame]) -> None:
    """Write ``frames`` (same columns and dtypes) as one Parquet file of row groups of
    :data:`ROW_GROUP_ROWS` rows.

    As ``store.atomic_write_parquet``, readers see the whole file or none of it, and its checksum
    sidecar is written just before it; but only one batch (as pandas) and at most one row group
    (as Arrow, about 0.2 kB a row) are held in memory.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    from robustlab.study.errors import os_faults

    with os_faults("write", path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.close(fd)
    writer = None
    held: list[pa.Table] = []
    count = 0

    def flush(rows: int) -> None:
        nonlocal held, count
        merged = pa.concat_tables(held)
        with os_faults("write", path):
            writer.write_table(merged.slice(0, rows), row_group_size=ROW_GROUP_ROWS)
        rest = merged.slice(rows)
        # A copy, so that the written rows' buffers are freed.
        held = [pa.Table.from_batches(rest.combine_chunks().to_batches())] if len(rest) else []
        count = len(rest)

    try:
        for frame in frames:
            if writer is None:
                table = pa.Table.from_pandas(frame, preserve_index=False)
                writer = pq.ParquetWriter(tmp, table.schema)
            else:
                table = pa.Table.from_pandas(frame, schema=writer.schema, preserve_index=False)
            held.append(table)
            count += len(table)
            while count >= ROW_GROUP_ROWS:
                flush(ROW_GROUP_ROWS)
        if writer is None:
            raise ValueError(f"{path}: no rows to write")
        if count:
            flush(count)
        with os_faults("write", path):
            writer.close()
            writer = None
            digest = store.sha256_file(Path(tmp))
            store.atomic_write_bytes(store.sidecar(path), f"{digest}  {path.name}\n".encode())
            os.replace(tmp, path)
    except BaseException:
        if writer is not None:
            with contextlib.suppress(Exception):  # the first error is the one to report
                writer.close()
        Path(tmp).unlink(missing_ok=True)
        raise


def read_curve(model_dir: Path) -> pd.DataFrame:
    """The learning curve stored with a cached model."""
    return pd.read_parquet(model_dir / CURVE_FILE)
