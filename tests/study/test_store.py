"""The results store: atomic writes with checksums, the checks, quarantine, the manifest, and
the streamed merge of the cells into the run's tables."""

import errno
import json
import os
import pickle
import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from robustlab.results import CURVE_COLUMNS, EPISODE_COLUMNS, with_episode_defaults
from robustlab.study import store
from robustlab.study.errors import RunFault, fault_from_os_error


def _frame() -> pd.DataFrame:
    return pd.DataFrame({"a": [1, 2, 3], "b": ["x", "y", "z"]})


def test_a_parquet_file_comes_with_its_checksum(tmp_path):
    path = tmp_path / "cells" / "c.parquet"
    store.atomic_write_parquet(path, _frame())
    pd.testing.assert_frame_equal(pd.read_parquet(path), _frame())
    digest, name = store.sidecar(path).read_text().split()
    assert name == "c.parquet" and digest == store.sha256_file(path)
    assert store.parquet_problem(path, {"a": "int64"}) is None
    assert sorted(p.name for p in path.parent.iterdir()) == ["c.parquet", "c.parquet.sha256"]


def test_the_checksum_is_written_before_the_file(tmp_path, monkeypatch):
    path = tmp_path / "c.parquet"
    real = store.atomic_write_bytes

    def killed_before_the_data(target, data):
        if target == path:
            raise KeyboardInterrupt  # stands for a kill between the two writes
        real(target, data)

    monkeypatch.setattr(store, "atomic_write_bytes", killed_before_the_data)
    with pytest.raises(KeyboardInterrupt):
        store.atomic_write_parquet(path, _frame())
    assert store.sidecar(path).exists() and not path.exists()
    assert store.parquet_problem(path) == "missing", "a cell without its file is not done"


def test_parquet_problems_are_named(tmp_path):
    path = tmp_path / "c.parquet"
    store.atomic_write_parquet(path, _frame())
    path.write_bytes(path.read_bytes()[:100])
    assert store.parquet_problem(path).startswith("checksum mismatch (recorded ")
    store.sidecar(path).write_text("garbage")
    assert store.parquet_problem(path).startswith(
        "its checksum record c.parquet.sha256 is unreadable (not a checksum line: 'garbage')"
    )
    store.sidecar(path).write_text(f"{'0' * 64}  other.parquet\n")
    assert store.parquet_problem(path) == "its checksum record c.parquet.sha256 names another file"
    store.sidecar(path).unlink()
    assert store.parquet_problem(path).startswith("not a readable Parquet file (")
    _frame().to_parquet(path)  # as an older robustlab wrote it: no sidecar
    assert store.parquet_problem(path, {"a": "int64"}) is None
    assert store.parquet_problem(path, {"a": "int64", "c": "float64"}) == "lacks columns ['c']"
    assert store.parquet_problem(tmp_path / "absent.parquet") == "missing"


def _model(folder):
    folder.mkdir()
    (folder / "policy.json").write_text(json.dumps({"algo": "lqr", "K": [1, 2]}))
    (folder / "weights").mkdir()
    (folder / "weights" / "w.bin").write_bytes(b"\1\2\3")
    store.write_model_sums(folder)
    return folder


def test_a_model_folder_is_checked_against_its_sums(tmp_path):
    folder = _model(tmp_path / "m")
    assert (folder / "SHA256SUMS").read_text().splitlines()[1].endswith("  weights/w.bin")
    assert store.model_problem(folder) is None
    (folder / store.CACHE_KEY).write_text("key")  # a copy's marker is not checksummed
    assert store.model_problem(folder) is None
    (folder / "weights" / "w.bin").write_bytes(b"\1\2")
    assert store.model_problem(folder).startswith("weights/w.bin: checksum mismatch (recorded ")
    (folder / "weights" / "w.bin").unlink()
    assert store.model_problem(folder) == "weights/w.bin: missing"
    (folder / "SHA256SUMS").write_text(f"{'0' * 64}  ../../etc/passwd\n")
    assert store.model_problem(folder) == "../../etc/passwd: lies outside the model folder"
    (folder / "SHA256SUMS").write_text("{broken")
    assert store.model_problem(folder).startswith("its SHA256SUMS is unreadable (")


def test_a_model_folder_without_sums_is_judged_by_its_policy_file(tmp_path):
    folder = _model(tmp_path / "m")
    (folder / "SHA256SUMS").unlink()
    assert store.model_problem(folder) is None
    (folder / "policy.json").write_text("{broken")
    assert store.model_problem(folder).startswith("policy.json: not valid JSON (")
    (folder / "policy.json").write_text("[]")
    assert store.model_problem(folder) == "policy.json: names no algorithm"
    (folder / "policy.json").unlink()
    assert store.model_problem(folder) == "policy.json: missing"


def test_quarantine_moves_never_deletes_and_warns(tmp_path):
    run_dir = tmp_path / "runs" / "s"
    path = run_dir / "cells" / "c.parquet"
    store.atomic_write_parquet(path, _frame())
    with pytest.warns(store.IntegrityWarning) as warned:
        target = store.quarantine(run_dir, path, "cells/c.parquet", "checksum mismatch")
    assert target == run_dir / "quarantine" / "cells" / "c.parquet"
    assert str(warned[0].message) == (
        f"{path} is damaged (checksum mismatch); moved it to {target} and recomputing it"
    )
    assert not path.exists() and target.exists() and store.sidecar(target).exists()
    store.atomic_write_parquet(path, _frame())
    with pytest.warns(store.IntegrityWarning):
        again = store.quarantine(run_dir, path, "cells/c.parquet", "checksum mismatch")
    assert again == run_dir / "quarantine" / "cells" / "c.parquet.1"
    assert store.quarantine(run_dir, path, "cells/c.parquet", "gone") is None


def test_read_manifest(tmp_path):
    assert store.read_manifest(tmp_path) is None
    (tmp_path / "manifest.json").write_text("{")
    with pytest.raises(store.DamagedManifest, match="manifest.json: not valid JSON"):
        store.read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text('{"name": "web app"}')
    with pytest.raises(store.DamagedManifest, match="not a robustlab manifest"):
        store.read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text('{"study": "s", "spec_hash": "h"}')
    assert store.read_manifest(tmp_path) == {"study": "s", "spec_hash": "h"}


def test_a_full_disk_is_a_run_fault_naming_the_target(tmp_path, monkeypatch):
    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    target = tmp_path / "out" / "manifest.json"
    with pytest.raises(RunFault) as fault:
        store.atomic_write_bytes(target, b"{}")
    assert str(fault.value) == (
        f"cannot write {target}: no space left on the device; free some space or choose "
        "another folder, then rerun (finished cells are kept and a rerun resumes)"
    )
    assert list(target.parent.iterdir()) == [], "the temporary file is removed"


def test_a_run_fault_survives_pickling_and_unknown_errors_keep_their_text():
    fault = fault_from_os_error(OSError(errno.EIO, "Input/output error", "/x"), "read")
    assert str(fault) == (
        "cannot read /x: Input/output error; fix the cause (--debug shows the traceback), then "
        "rerun (finished cells are kept and a rerun resumes)"
    )
    copy = pickle.loads(pickle.dumps(fault))
    assert type(copy) is RunFault and str(copy) == str(fault) and copy.path == "/x"


def test_an_atomic_write_that_fails_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "out" / "manifest.json"
    store.atomic_write_json(path, {"a": 1})

    def fails(*args, **kwargs):
        raise KeyboardInterrupt  # a kill mid-write, after the temporary file was filled

    monkeypatch.setattr(store.os, "replace", fails)
    with pytest.raises(KeyboardInterrupt):
        store.atomic_write_json(path, {"a": 2})
    monkeypatch.undo()
    assert json.loads(path.read_text()) == {"a": 1}
    assert sorted(p.name for p in path.parent.iterdir()) == ["manifest.json"]


def test_a_parquet_frame_that_cannot_be_written_leaves_nothing(tmp_path):
    path = tmp_path / "cells" / "x.parquet"
    with pytest.raises(ValueError):
        store.atomic_write_parquet(path, pd.DataFrame({"a": [object()]}))
    assert not path.parent.exists() or not list(path.parent.iterdir()), "nothing written"


def test_atomic_copy_tree_replaces_a_folder_and_keeps_a_concurrent_copy(tmp_path):
    source = tmp_path / "source"
    source.mkdir()
    (source / "model.bin").write_bytes(b"new")
    target = tmp_path / "models" / "ppo"
    target.mkdir(parents=True)
    (target / "model.bin").write_bytes(b"old")
    (target / "stale.txt").write_text("left from an older copy")
    store.atomic_copy_tree(source, target, marker="key-1")
    assert sorted(p.name for p in target.iterdir()) == [store.CACHE_KEY, "model.bin"]
    assert (target / "model.bin").read_bytes() == b"new"
    assert store.copied_key(target) == "key-1"
    (source / "model.bin").write_bytes(b"newer")
    store.atomic_copy_tree(source, target, marker="key-1")  # the same key: kept as it is
    assert (target / "model.bin").read_bytes() == b"new"
    assert sorted(p.name for p in target.parent.iterdir()) == ["ppo"], "no temporaries"
    assert store.copied_key(tmp_path / "absent") is None


def test_typed_orders_and_casts_the_columns_and_names_missing_ones():
    columns = {"b": "string", "a": "float64"}
    out = store.typed(pd.DataFrame({"a": [1, 2], "b": ["x", "y"], "extra": [0, 0]}), columns)
    assert list(out.columns) == ["b", "a"]
    assert [str(t) for t in out.dtypes] == ["string", "float64"]
    with pytest.raises(ValueError, match=r"^result table lacks columns \['b'\]$"):
        store.typed(pd.DataFrame({"a": [1]}), columns)


# -- the merge into episodes.parquet and curves.parquet ---------------------------------------


def _merged_in_memory(paths, columns, sort_by) -> pd.DataFrame:
    """The merge as robustlab did it before it streamed: everything in memory, then sorted."""
    frames = [pd.read_parquet(p) for p in sorted(paths)]
    merged = store.typed(pd.concat(frames, ignore_index=True), columns)
    return merged.sort_values(sort_by, kind="stable").reset_index(drop=True)


def _cell(agent, seed, condition, level=np.nan, level_2=np.nan, episodes=10, rng=None):
    """One cell's rows as the evaluation writes them (one agent, seed, condition and point)."""
    rng = rng or np.random.default_rng(0)
    frame = pd.DataFrame(
        {
            "study": "s",
            "agent": agent,
            "algorithm": "lqr",
            "train_seed": seed,
            "kind": "sweep",
            "condition": condition,
            "condition_id": f"{condition}__{level}_{level_2}",
            "factor": "" if condition == "nominal" else "std",
            "level": level,
            "factor_2": "" if np.isnan(level_2) else "walk_std",
            "level_2": level_2,
            "episode": np.arange(episodes),
            "return": rng.normal(100.0, 30.0, episodes),
            "length": rng.integers(1, 500, episodes),
            "success": rng.random(episodes) < 0.5,
            "failure": rng.choice(["", "angle", "position"], episodes),
            "rms_x": rng.random(episodes),
            "rms_x_dot": rng.random(episodes),
            "rms_theta": rng.random(episodes),
            "rms_theta_dot": rng.random(episodes),
            "effort": rng.random(episodes),
        }
    )
    return store.typed(with_episode_defaults(frame), EPISODE_COLUMNS)


def _write(path, frame, row_group_rows=7) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    table = pa.Table.from_pandas(frame, preserve_index=False)
    pq.write_table(table, path, row_group_size=row_group_rows)


def _curve(agent, seed, episodes, rng) -> pd.DataFrame:
    frame = pd.DataFrame(
        {
            "study": "s",
            "agent": agent,
            "algorithm": "reinforce",
            "train_seed": seed,
            "episode": np.arange(episodes),
            "timesteps": np.cumsum(rng.integers(10, 500, episodes)),
            "return": rng.normal(100.0, 30.0, episodes),
        }
    )
    return store.typed(frame, CURVE_COLUMNS)


# Agents, seeds and points whose file names sort differently from their values ("Zeta" before
# "lqr", seed 10 before 2, level 0.4 before -0.5), and NaN levels: the nominal condition's, and
# NaN beside numbers in one condition (pandas puts NaN last).
AGENTS = ["ppo", "lqr", "Zeta"]
SEEDS = [0, 2, 10]
POINTS = [
    ("nominal", np.nan, np.nan),
    *(("sensor_noise", level, np.nan) for level in (0.4, np.nan, 0.0, 0.1, -0.5)),
    *(("grid", a, b) for a, b in ((0.1, 0.0), (0.1, np.nan), (0.0, 0.01), (0.0, 0.0))),
]


def _synthetic_run(run_dir, rng) -> None:
    for agent in AGENTS:
        for seed in SEEDS:
            for i, (condition, level, level_2) in enumerate(POINTS):
                rows = _cell(agent, seed, condition, level, level_2, int(rng.integers(1, 40)), rng)
                _write(run_dir / "cells" / f"{agent}__seed{seed}__{condition}__{i}.parquet", rows)
            curve = _curve(agent, seed, int(rng.integers(1, 60)), rng)
            _write(run_dir / "curves" / f"{agent}__seed{seed}.parquet", curve)


def _assert_merged_as_in_memory(run_dir) -> None:
    for name, folder, columns, sort_by in (
        (store.EPISODES, "cells", EPISODE_COLUMNS, store.EPISODE_SORT),
        (store.CURVES, "curves", CURVE_COLUMNS, store.CURVE_SORT),
    ):
        merged = pd.read_parquet(run_dir / name)
        expected = _merged_in_memory((run_dir / folder).glob("*.parquet"), columns, sort_by)
        pd.testing.assert_frame_equal(merged, expected)
        assert {c: str(t) for c, t in merged.dtypes.items()} == columns
        assert store.parquet_problem(run_dir / name, columns) is None, "its checksum matches"


def test_the_streamed_merge_equals_the_in_memory_one(tmp_path, monkeypatch):
    monkeypatch.setattr(store, "MERGE_ROWS", 16)  # many batches and row groups
    run_dir = tmp_path / "run"
    _synthetic_run(run_dir, np.random.default_rng(1))
    episodes, curves = store.write_results(run_dir)
    assert (episodes, curves) == (run_dir / store.EPISODES, run_dir / store.CURVES)
    _assert_merged_as_in_memory(run_dir)
    meta = pq.ParquetFile(episodes).metadata
    rows = [meta.row_group(i).num_rows for i in range(meta.num_row_groups)]
    assert rows[:-1] == [16] * (len(rows) - 1) and 0 < rows[-1] <= 16, "full row groups"
    assert sum(rows) == len(pd.read_parquet(episodes))
    assert sorted(p.name for p in run_dir.iterdir()) == [
        "cells",
        "curves",
        "curves.parquet",
        "curves.parquet.sha256",
        "episodes.parquet",
        "episodes.parquet.sha256",
    ], "no temporary file is left"


def test_a_real_run_has_sorted_cells_and_merges_as_before(tmp_path):
    import tomllib

    from robustlab import run_study
    from robustlab.study import parse_study

    spec = parse_study(
        tomllib.loads(
            textwrap.dedent(
                """
                name = "merge"
                seeds = [0, 1]
                env = { id = "robustlab/ContinuousCartPole-v1", max_episode_steps = 30 }
                agents = [{ name = "lqr", algo = "lqr" }]
                eval = { episodes = 5, max_batch = 3 }

                [[sweeps]]
                perturbation = "sensor_noise"
                factor = "std"
                levels = [0.2, 0.0]

                [[sweeps]]
                perturbation = "obs_bias"
                name = "grid"
                factor = "offset"
                levels = [0.1, 0.0]
                factor_2 = "walk_std"
                levels_2 = [0.01, 0.0]
                """
            )
        )
    )
    run_dir = run_study(spec, runs_root=tmp_path / "runs", reports_root=None, quiet=True, workers=1)
    cells = sorted((run_dir / "cells").glob("*.parquet"))
    assert len(cells) == 1 * (1 + 2 + 4)  # LQR is one design: one seed whatever the study's
    for path in cells:  # the layout the streamed merge relies on
        rows = pd.read_parquet(path)
        assert len(rows[store.EPISODE_SORT[:-1]].drop_duplicates()) == 1, path.name
        assert rows["episode"].is_monotonic_increasing, path.name
    _assert_merged_as_in_memory(run_dir)
    assert pd.read_parquet(run_dir / store.EPISODES)["level"].isna().sum() == 1 * 5, "nominal"


def test_unsorted_mixed_and_shared_cell_files_merge_as_in_memory(tmp_path, monkeypatch):
    monkeypatch.setattr(store, "MERGE_ROWS", 8)
    rng = np.random.default_rng(2)
    run_dir = tmp_path / "run"
    cells = run_dir / "cells"
    shuffled = _cell("lqr", 0, "sensor_noise", 0.1, episodes=30, rng=rng)
    _write(cells / "a_shuffled.parquet", shuffled.sample(frac=1.0, random_state=3))
    mixed = pd.concat(  # two points interleaved in one file
        [_cell("lqr", 0, "sensor_noise", 0.0, episodes=9, rng=rng), _cell("lqr", 0, "nominal")]
    )
    _write(cells / "b_mixed.parquet", mixed.sample(frac=1.0, random_state=4))
    for name in ("c_twin.parquet", "d_twin.parquet"):  # one key in two files: ties by path
        _write(cells / name, _cell("ppo", 1, "grid", 0.1, 0.0, episodes=12, rng=rng))
    _write(cells / "e_nominal.parquet", _cell("ppo", 1, "nominal", episodes=20, rng=rng))
    _write(cells / "f_empty.parquet", _cell("ppo", 1, "nominal", episodes=0, rng=rng))
    older = {"train_seed": "int32", "length": "int32", "study": object, "agent": object}
    # Other Arrow types, as an older writer gave: read through pandas' dtypes.
    _write(cells / "g_older.parquet", _cell("Zeta", 3, "grid", 0.1, 0.01, 11, rng).astype(older))
    unsorted = _cell("Zeta", 3, "grid", 0.0, 0.01, 11, rng).astype(older).iloc[::-1]
    _write(cells / "h_older_unsorted.parquet", unsorted)
    _write(run_dir / "curves" / "c.parquet", _curve("ppo", 1, 25, rng).iloc[::-1])
    store.write_results(run_dir)
    _assert_merged_as_in_memory(run_dir)


def test_merging_no_cells_writes_empty_typed_tables(tmp_path):
    (tmp_path / "cells").mkdir()
    store.write_results(tmp_path)
    episodes = pd.read_parquet(tmp_path / store.EPISODES)
    assert episodes.empty and {c: str(t) for c, t in episodes.dtypes.items()} == EPISODE_COLUMNS
    assert pd.read_parquet(tmp_path / store.CURVES).columns.tolist() == list(CURVE_COLUMNS)
    assert store.parquet_problem(tmp_path / store.EPISODES) is None


def _table_state(run_dir):
    return {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}


def test_a_bad_cell_file_is_named_and_the_tables_stay_as_they_were(tmp_path):
    run_dir = tmp_path / "run"
    _write(run_dir / "cells" / "a.parquet", _cell("lqr", 0, "nominal"))
    store.write_results(run_dir)
    before = _table_state(run_dir)
    bad = run_dir / "cells" / "b.parquet"
    _write(bad, _cell("lqr", 1, "nominal").drop(columns=["effort", "rms_x"]))
    with pytest.raises(ValueError) as error:
        store.write_results(run_dir)
    assert str(error.value) == (
        f"{bad}: result table lacks columns ['rms_x', 'effort']; expected {list(EPISODE_COLUMNS)}"
    )
    bad.write_bytes(b"PAR1 but not really")
    with pytest.raises(ValueError, match=r"b\.parquet: not a readable Parquet file \("):
        store.write_results(run_dir)
    assert _table_state(run_dir) == before, "the tables are untouched, no temporary file left"


def test_an_interrupted_merge_leaves_the_previous_table(tmp_path, monkeypatch):
    monkeypatch.setattr(store, "MERGE_ROWS", 4)
    run_dir = tmp_path / "run"
    for seed in range(3):
        _write(run_dir / "cells" / f"c{seed}.parquet", _cell("lqr", seed, "nominal"))
    store.write_results(run_dir)
    before = _table_state(run_dir)
    real = store._arrow_batches

    def killed_midway(path, columns, schema):
        if path.name == "c2.parquet":
            raise KeyboardInterrupt  # stands for a kill while the merged table is being written
        yield from real(path, columns, schema)

    monkeypatch.setattr(store, "_arrow_batches", killed_midway)
    _write(run_dir / "cells" / "c1.parquet", _cell("lqr", 1, "nominal", episodes=30))
    with pytest.raises(KeyboardInterrupt):
        store.write_results(run_dir)
    assert _table_state(run_dir) == before
    assert store.parquet_problem(run_dir / store.EPISODES) is None


MEASURE_MERGE = textwrap.dedent(
    """
    import json, sys
    from pathlib import Path

    import pyarrow as pa
    import pyarrow.parquet as pq

    from robustlab.results import EPISODE_COLUMNS
    from robustlab.study import store
    from tests.study.test_store import _cell, _merged_in_memory

    def status(field):
        with open("/proc/self/status") as lines:
            return next(int(l.split()[1]) * 1024 for l in lines if l.startswith(field))

    def write_cells(run_dir, cells, rows):
        (run_dir / "cells").mkdir(parents=True)
        table = pa.Table.from_pandas(_cell("agent", 0, "sensor_noise", 0.0, episodes=rows))
        for i in range(cells):  # one agent, seed and level per cell, as the evaluation writes
            for name, value in (("agent", f"agent{i % 3}"), ("train_seed", i // 3), ("level", i)):
                field = table.schema.field(name)
                column = pa.array([value] * rows, field.type)
                table = table.set_column(table.schema.get_field_index(name), field, column)
            pq.write_table(table, run_dir / "cells" / f"c{i}.parquet", row_group_size=4096)

    def in_memory(run_dir):
        cells = (run_dir / "cells").glob("*.parquet")
        merged = _merged_in_memory(cells, EPISODE_COLUMNS, store.EPISODE_SORT)
        store.atomic_write_parquet(run_dir / store.EPISODES, merged)

    root, rows, store.MERGE_ROWS = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    write_cells(root / "warm", 3, store.MERGE_ROWS)
    store.write_results(root / "warm")  # loads what the merge loads lazily
    in_memory(root / "warm")
    peaks = {}
    for cells in map(int, sys.argv[4:]):
        write_cells(root / str(cells), cells, rows)
        for name, merge in (("streamed", store.write_results), ("in_memory", in_memory)):
            with open("/proc/self/clear_refs", "w") as reset:
                reset.write("5")  # restarts VmHWM, the peak resident set, from now
            start = status("VmRSS:")
            merge(root / str(cells))
            peaks[f"{name}_{cells}"] = status("VmHWM:") - start
    print(json.dumps(peaks))
    """
)


def _merge_peaks(root, rows, merge_rows, *cells) -> dict[str, int]:
    """Peak extra resident memory (bytes) of merging each number of ``cells`` cells of
    ``rows`` rows, streamed and in memory, measured in a fresh process."""
    if not os.access("/proc/self/clear_refs", os.W_OK):
        pytest.skip("needs Linux's /proc/self/clear_refs to restart the peak resident set")
    command = [sys.executable, "-c", MEASURE_MERGE, str(root), str(rows), str(merge_rows)]
    done = subprocess.run(
        [*command, *map(str, cells)],
        capture_output=True,
        text=True,
        cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))),
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_the_merge_memory_does_not_grow_with_the_number_of_cells(tmp_path):
    peaks = _merge_peaks(tmp_path, 500, 2048, 20, 200)  # 10,000 and 100,000 rows
    streamed = peaks["streamed_200"] - peaks["streamed_20"]
    in_memory = peaks["in_memory_200"] - peaks["in_memory_20"]
    assert in_memory > 20 * 2**20, f"the measurement sees the rows: {peaks}"
    assert streamed < 4 * 2**20, f"streamed, the extra 90,000 rows take no memory: {peaks}"


@pytest.mark.slow
def test_a_million_episodes_merge_in_a_few_tens_of_megabytes(tmp_path):
    peaks = _merge_peaks(tmp_path, 10_000, store.MERGE_ROWS, 100)
    assert peaks["streamed_100"] < 64 * 2**20, peaks  # in memory: about 490 MB


def test_column_means_skip_missing_values_and_give_nan_where_none(tmp_path):
    path = tmp_path / "cell.parquet"
    table = pa.table(
        {
            "success": pa.array([True, None, False, None], type=pa.bool_()),
            "none": pa.array([None, None, None, None], type=pa.bool_()),
            "return": pa.array([1.0, 2.0, 3.0, 6.0]),
        }
    )
    pq.write_table(table, path, row_group_size=2)  # the means span row groups
    success, none, mean_return = store.column_means(path, ["success", "none", "return"])
    assert success == 0.5  # 1 of the 2 judged episodes, not 1 of 4
    assert np.isnan(none)  # an env without success: no rate, not 0
    assert mean_return == 3.0
