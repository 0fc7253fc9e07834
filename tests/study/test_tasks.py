"""Eval tasks: cells streamed to their files in batches, identical whatever ``max_batch``, and a
cell that runs out of memory named without stopping the others."""

import tomllib
from functools import partial

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from robustlab.study import parse_study, store, tasks
from robustlab.study.runner import open_study

STUDY = """
name = "chunks"
seeds = [0]

[[agents]]
name = "lqr"
algo = "lqr"

[eval]
episodes = 23
max_batch = {max_batch}

[[sweeps]]
perturbation = "obs_delay"
factor = "steps"
levels = [0, 4]

[[sweeps]]
perturbation = "sensor_noise"
factor = "std"
levels = [0.0, 0.2, 0.5]
"""


def _run(tmp_path, max_batch: int, name: str):
    spec = parse_study(tomllib.loads(STUDY.format(max_batch=max_batch)))
    run = open_study(spec, runs_root=tmp_path / name, workers=1, quiet=True)
    run.train()
    run.evaluate()
    run.collect()
    return run.run_dir


def test_tables_are_identical_at_max_batch_7_and_10000(tmp_path):
    small, large = _run(tmp_path, 7, "small"), _run(tmp_path, 10_000, "large")
    a, b = pd.read_parquet(small / "episodes.parquet"), pd.read_parquet(large / "episodes.parquet")
    pd.testing.assert_frame_equal(a, b)
    assert len(a) == 6 * 23
    # The cell files themselves are byte for byte the same (their row groups do not depend on
    # the batches), so their checksums agree too.
    for path in sorted((large / "cells").glob("*.parquet")):
        assert (small / "cells" / path.name).read_bytes() == path.read_bytes(), path.name
        assert store.parquet_problem(small / "cells" / path.name) is None


def test_a_cell_larger_than_a_row_group_is_written_in_row_groups(tmp_path, monkeypatch):
    monkeypatch.setattr(tasks, "ROW_GROUP_ROWS", 10)
    run_dir = _run(tmp_path, 4, "groups")
    path = next((run_dir / "cells").glob("lqr__seed0__nominal__*.parquet"))
    meta = pq.ParquetFile(path).metadata
    assert [meta.row_group(i).num_rows for i in range(meta.num_row_groups)] == [10, 10, 3]
    rows = pd.read_parquet(path)
    assert rows["episode"].tolist() == list(range(23))
    assert store.parquet_problem(path) is None


def test_a_cell_out_of_memory_is_named_and_the_others_are_written(tmp_path, monkeypatch):
    real = tasks.iter_evaluate

    def loud_noise_runs_out(policy, make, *args, **kwargs):
        if make.keywords["perturbations"] == [("sensor_noise", {"std": 0.5})]:
            np.empty(2**50, dtype=np.uint8)  # numpy's own MemoryError: "Unable to allocate ..."
        return real(policy, make, *args, **kwargs)

    monkeypatch.setattr(tasks, "iter_evaluate", loud_noise_runs_out)
    spec = parse_study(tomllib.loads(STUDY.format(max_batch=10)))
    run = open_study(spec, runs_root=tmp_path, workers=1, quiet=True)
    run.train()
    noise = [c for c in run.plan.eval if c.condition == "sensor_noise"]
    task = tasks.EvalTask(
        spec, "lqr", 0, str(run._path("models", "lqr", "seed_0")), tuple(noise),
        str(run._path("cells")),
    )  # fmt: skip
    with pytest.raises(tasks.CellsOutOfMemory) as caught:
        tasks.run_eval_task(task)
    loud = next(c for c in noise if c.level == 0.5)
    assert list(caught.value.failed) == [loud.cell_id]
    assert caught.value.failed[loud.cell_id].startswith("Unable to allocate 1.00 PiB")
    written = sorted(p.name for p in run._path("cells").glob("*.parquet"))
    assert written == sorted(f"{c.cell_id}.parquet" for c in noise if c is not loud)
    assert not list(run._path("cells").glob(".*.tmp")), "nothing half-written"


def test_out_of_memory_survives_pickling():
    import pickle

    error = pickle.loads(pickle.dumps(tasks.CellsOutOfMemory({"a": "Unable to allocate 8 GiB"})))
    assert isinstance(error, MemoryError) and error.failed == {"a": "Unable to allocate 8 GiB"}
    assert tasks.memory_reason(MemoryError()) == "out of memory"


PROFILES = """
name = "profiles"
seeds = [0]

[[agents]]
name = "lqr"
algo = "lqr"

[eval]
episodes = 5
nominal = false

[competence]
enabled = false

[[sweeps]]
profiles = ["sensor", "actuator"]
"""


def _eval_task(tmp_path, text: str, condition: str):
    """One sweep's levels as one eval task, as the runner groups them."""
    spec = parse_study(tomllib.loads(text))
    run = open_study(spec, runs_root=tmp_path, workers=1, quiet=True)
    run.train()
    cells = tuple(c for c in run.plan.eval if c.condition == condition)
    task = tasks.EvalTask(
        spec, "lqr", 0, str(run._path("models", "lqr", "seed_0")), cells, str(run._path("cells"))
    )
    return run, task


def test_a_perturbation_error_of_the_grouped_build_is_not_taken_for_a_structure(
    tmp_path, monkeypatch
):
    from robustlab.wrappers import PerturbationError

    def broken(*args, **kwargs):
        raise PerturbationError("sensor_noise: a real bug, not a structure")

    monkeypatch.setattr(tasks, "evaluate_groups", broken)
    run, task = _eval_task(tmp_path, STUDY.format(max_batch=10_000), "sensor_noise")
    with pytest.raises(PerturbationError, match="a real bug"):
        tasks.run_eval_task(task)
    assert not list(run._path("cells").glob(".*.tmp")), "nothing half-written"


def test_profiles_whose_stacks_differ_run_level_by_level_with_the_same_rows(tmp_path, monkeypatch):
    from robustlab.agents import load_policy
    from robustlab.study.evaluate import evaluate

    def never(*args, **kwargs):
        raise AssertionError("stacks of different structure must not be grouped")

    monkeypatch.setattr(tasks, "evaluate_groups", never)
    run, task = _eval_task(tmp_path, PROFILES, "profiles")
    assert [len(c.perturbations) for c in task.cells] == [0, 4, 2]  # nominal, sensor, actuator
    assert tasks.run_eval_task(task) == [c.cell_id for c in task.cells]
    policy = load_policy(task.model_dir)
    for cell in task.cells:
        rows = pd.read_parquet(run._path("cells", f"{cell.cell_id}.parquet"))
        make = partial(tasks.make_envs, run.spec.env, perturbations=cell.perturbations)
        alone = evaluate(policy, make, 5, run.spec.eval.seed, run.spec.eval.deterministic)
        columns = list(alone.columns)
        pd.testing.assert_frame_equal(
            rows[columns].reset_index(drop=True), alone, check_dtype=False
        )
