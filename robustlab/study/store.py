"""The run folder ``runs/<study>/``: manifest, models, per-cell results, and the merged tables.

Every file is written to a temporary name in the same folder and renamed into place, so a crash
or a kill leaves either the finished file or nothing. Every Parquet file gets a checksum sidecar
(``<file>.sha256``, written just before the file) and every model folder a ``SHA256SUMS``, both
in ``sha256sum`` format; a file that fails its checksum or its format is moved to
``quarantine/`` and recomputed. OS errors while writing become :class:`RunFault` s.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import tempfile
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pandas as pd

from robustlab.paths import PathEscapeError, path_inside
from robustlab.results import CURVE_COLUMNS, EPISODE_COLUMNS
from robustlab.study.errors import os_faults

MANIFEST = "manifest.json"
EPISODES = "episodes.parquet"
CURVES = "curves.parquet"
SEARCHES = "searches.parquet"
"""Breaking-point brackets of the study's searches, one row per policy, search and side."""
WORST_CASES = "worst_cases.parquet"
CONDITIONS = "conditions.parquet"
"""Every evaluated condition's factors, one row per condition and factor (``condition_id``)."""
"""Worst cases and distances to failure, one row per policy, worst case and method."""
QUARANTINE = "quarantine"
"""Where damaged files are moved (``runs/<study>/quarantine/``), never deleted."""
SIDECAR = ".sha256"
"""Suffix of a Parquet file's checksum sidecar."""
SUMS = "SHA256SUMS"
"""A model folder's checksums of all its files."""
CACHE_KEY = ".cache_key"
"""Marks a model folder in a run as a copy of the cache entry it names."""
POLICY = "policy.json"


class IntegrityWarning(UserWarning):
    """A damaged file was found and moved to quarantine, to be recomputed."""


class DamagedManifest(ValueError):
    """``manifest.json`` exists but is not a readable robustlab manifest."""


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see all of it or none of it."""
    with os_faults("write", path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as handle:
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


def atomic_write_json(path: Path, data: Any) -> None:
    """Write JSON atomically (sorted keys, indented)."""
    atomic_write_bytes(path, json.dumps(data, indent=2, sort_keys=True, default=str).encode())


def atomic_write_parquet(path: Path, frame: pd.DataFrame) -> None:
    """Write a Parquet file and its checksum sidecar, each atomically.

    The sidecar goes first, so a file never exists without its checksum: a kill between the two
    leaves a sidecar alone, and the file counts as not written.
    """
    buffer = io.BytesIO()
    frame.to_parquet(buffer, index=False)
    data = buffer.getvalue()
    digest = hashlib.sha256(data).hexdigest()
    atomic_write_bytes(sidecar(path), f"{digest}  {path.name}\n".encode())
    atomic_write_bytes(path, data)


def atomic_copy_tree(source: Path, target: Path, marker: str | None = None) -> None:
    """Copy a folder so that ``target`` appears complete or not at all.

    With ``marker``, the copy holds a :data:`CACHE_KEY` file with that text from the moment it
    appears; a ``target`` that another run put in place meanwhile with the same marker is kept.
    """
    with os_faults("copy a model folder to", target):
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}."))
        try:
            shutil.copytree(source, tmp, dirs_exist_ok=True)
            if marker is not None:
                (tmp / CACHE_KEY).write_text(marker)
            try:
                os.rename(tmp, target)  # fails where target is a non-empty folder
            except OSError:
                if not target.exists():
                    raise
                if marker is not None and copied_key(target) == marker:
                    shutil.rmtree(tmp)  # a concurrent run copied the same model
                    return
                aside = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.old-"))
                os.replace(target, aside / "old")
                os.rename(tmp, target)
                shutil.rmtree(aside, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


def copied_key(folder: Path) -> str | None:
    """The cache key a model copy names in its :data:`CACHE_KEY` file, or None."""
    try:
        return (folder / CACHE_KEY).read_text().strip()
    except (OSError, UnicodeDecodeError):
        return None


# -- checksums ------------------------------------------------------------------------------


def sha256_file(path: Path) -> str:
    """The SHA-256 hex digest of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def sidecar(path: Path) -> Path:
    """The checksum sidecar of ``path`` (``<name>.sha256``)."""
    return path.with_name(path.name + SIDECAR)


def _read_sums(path: Path) -> dict[str, str]:
    """``{relative name: digest}`` from a ``sha256sum``-format file (ValueError if garbled)."""
    sums = {}
    for line in path.read_text().splitlines():
        digest, sep, name = line.partition("  ")
        if not sep or len(digest) != 64 or not name:
            raise ValueError(f"not a checksum line: {line[:60]!r}")
        int(digest, 16)
        sums[name] = digest
    if not sums:
        raise ValueError("no checksums in it")
    return sums


def _mismatch(path: Path, recorded: str) -> str | None:
    found = sha256_file(path)
    if found == recorded:
        return None
    return f"checksum mismatch (recorded {recorded[:12]}…, the file has {found[:12]}…)"


def parquet_problem(path: Path, columns: dict[str, str] | None = None) -> str | None:
    """What is wrong with a Parquet file robustlab wrote, or None where it is intact.

    With a sidecar the checksum decides; a file without one (written by an older robustlab) must
    read as Parquet with ``columns``.
    """
    record = sidecar(path)
    try:
        if record.exists():
            try:
                recorded = _read_sums(record).get(path.name)
            except (ValueError, UnicodeDecodeError) as error:
                return f"its checksum record {record.name} is unreadable ({error})"
            if recorded is None:
                return f"its checksum record {record.name} names another file"
            return _mismatch(path, recorded)
        return _format_problem(path, columns)
    except FileNotFoundError:
        return "missing"


def _format_problem(path: Path, columns: dict[str, str] | None) -> str | None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        names = pq.read_table(path).column_names
    except (pa.ArrowException, OSError) as error:
        if isinstance(error, FileNotFoundError):
            raise
        return f"not a readable Parquet file ({str(error).splitlines()[0]})"
    missing = [c for c in columns or {} if c not in names]
    return f"lacks columns {missing}" if missing else None


def write_model_sums(folder: Path) -> None:
    """Record the checksum of every file of a model folder in its ``SHA256SUMS``."""
    lines = [
        f"{sha256_file(p)}  {p.relative_to(folder).as_posix()}"
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name not in (SUMS, CACHE_KEY) and not p.name.endswith(".tmp")
    ]
    atomic_write_bytes(folder / SUMS, ("\n".join(lines) + "\n").encode())


def model_problem(folder: Path) -> str | None:
    """What is wrong with a saved model folder, or None where it is intact.

    With ``SHA256SUMS`` every listed file must match; without (an older robustlab's cache),
    ``policy.json`` must read as JSON naming an algorithm.
    """
    record = folder / SUMS
    if record.exists():
        try:
            sums = _read_sums(record)
        except (ValueError, UnicodeDecodeError) as error:
            return f"its {SUMS} is unreadable ({error})"
        for name, digest in sums.items():
            try:
                problem = _mismatch(path_inside(folder, name), digest)
            except FileNotFoundError:
                problem = "missing"
            except PathEscapeError:
                problem = "lies outside the model folder"
            if problem is not None:
                return f"{name}: {problem}"
        return None
    try:
        meta = json.loads((folder / POLICY).read_text())
    except FileNotFoundError:
        return f"{POLICY}: missing"
    except (ValueError, UnicodeDecodeError) as error:
        return f"{POLICY}: not valid JSON ({error})"
    if not isinstance(meta, dict) or not meta.get("algo"):
        return f"{POLICY}: names no algorithm"
    return None


def quarantine(run_dir: Path, path: Path, relative: str, problem: str) -> Path | None:
    """Move a damaged file or folder (and its sidecar) to ``run_dir/quarantine/<relative>``.

    Warns (:class:`IntegrityWarning`) naming the file and what is wrong with it; returns where it
    went, or None where another run moved it first. Nothing is deleted.
    """
    target = path_inside(run_dir, QUARANTINE, *relative.split("/"))
    stem, n = target, 1
    while target.exists() or sidecar(target).exists():
        target, n = stem.with_name(f"{stem.name}.{n}"), n + 1
    with os_faults("move a damaged file to", target):
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            shutil.move(path, target)
        except FileNotFoundError:
            return None
        if sidecar(path).exists():
            shutil.move(sidecar(path), sidecar(target))
    warnings.warn(
        f"{path} is damaged ({problem}); moved it to {target} and recomputing it",
        IntegrityWarning,
        stacklevel=2,
    )
    return target


def typed(frame: pd.DataFrame, columns: dict[str, str]) -> pd.DataFrame:
    """``frame`` with exactly ``columns``, in order, with their dtypes."""
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise ValueError(f"result table lacks columns {missing}")
    return frame[list(columns)].astype(columns).reset_index(drop=True)


def merge_tables(
    paths: Iterable[Path], columns: dict[str, str], sort_by: list[str], target: Path
) -> int:
    """Merge per-cell Parquet files into one typed table at ``target``; returns its row count.

    ``target`` holds what ``typed(pd.concat(files), columns).sort_values(sort_by,
    kind="stable")`` would (ties in the order of the sorted paths), and gets its checksum
    sidecar just before it appears, atomically. Memory is bounded by :data:`MERGE_ROWS` rows
    whatever the number of files or rows: a file whose ``sort_by[:-1]`` is one value throughout
    and whose ``sort_by[-1]`` never decreases (a cell file: one agent, seed, condition and
    level, episodes in order) is streamed, in key order. Only the exceptions cost memory: a
    file that is not one key in order is held, sorted, from when it is read until written, and
    files that share a key are read and sorted together when that key is written.
    """
    import pyarrow as pa

    schema = pa.Table.from_pandas(_empty_table(columns), preserve_index=False).schema
    groups: dict[tuple, list[Path | pd.DataFrame]] = {}
    for path in sorted(paths):
        for key, part in _key_segments(path, columns, sort_by, schema):
            groups.setdefault(key, []).append(part)

    def tables() -> Iterable[pa.Table]:
        for key in sorted(groups):
            parts = groups.pop(key)  # an in-memory group is freed once written
            if len(parts) == 1 and isinstance(parts[0], Path):
                yield from _arrow_batches(parts[0], columns, schema)
                continue
            frames = [p if isinstance(p, pd.DataFrame) else _read_typed(p, columns) for p in parts]
            merged = pd.concat(frames, ignore_index=True).sort_values(sort_by, kind="stable")
            del frames, parts
            for start in range(0, len(merged), MERGE_ROWS):
                yield _to_arrow(merged.iloc[start : start + MERGE_ROWS], schema)

    return _write_parquet_stream(target, schema, tables())


MERGE_ROWS = 16_384
"""Rows per batch read and per row group written by :func:`merge_tables`: what bounds its
memory (a few hundred bytes a row, held a few times over), whatever the number of episodes."""


def _empty_table(columns: dict[str, str]) -> pd.DataFrame:
    return typed(pd.DataFrame({c: pd.Series(dtype=t) for c, t in columns.items()}), columns)


def _to_arrow(frame: pd.DataFrame, schema: Any) -> Any:
    import pyarrow as pa

    return pa.Table.from_pandas(frame, schema=schema, preserve_index=False, nthreads=1)


def _sort_key(values: Iterable[Any]) -> tuple:
    """A tuple that orders as ``DataFrame.sort_values`` orders rows: missing values last."""
    return tuple((1, 0) if pd.isna(value) else (0, value) for value in values)


def _open_cells(path: Path, columns: dict[str, str], schema: Any) -> tuple[Any, bool]:
    """``(ParquetFile, whether its columns have the Arrow types of schema)`` for ``path``.

    Raises ``ValueError`` naming the file where it is not Parquet or lacks one of ``columns``.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    with os_faults("read", path):
        try:
            handle = pq.ParquetFile(path)
        except pa.ArrowException as error:
            if isinstance(error, OSError):
                raise
            raise _unreadable(path, error) from None
    found = handle.schema_arrow
    missing = [c for c in columns if c not in found.names]
    if missing:
        handle.close()
        raise ValueError(f"{path}: result table lacks columns {missing}; expected {list(columns)}")
    same = all(c in schema.names and found.field(c).type == schema.field(c).type for c in columns)
    return handle, same


def _unreadable(path: Path, error: Exception) -> ValueError:
    return ValueError(f"{path}: not a readable Parquet file ({str(error).splitlines()[0]})")


def _batches(path: Path, handle: Any, names: list[str]) -> Iterable[Any]:
    """``handle``'s columns ``names`` as Arrow tables of at most :data:`MERGE_ROWS` rows.

    Read a row group at a time (``iter_batches`` reads ahead, holding several), so memory
    is bounded by the file's largest row group.
    """
    import pyarrow as pa

    with handle, os_faults("read", path):
        for group in range(handle.num_row_groups):
            try:
                table = handle.read_row_group(group, columns=names, use_threads=False)
            except pa.ArrowException as error:
                if isinstance(error, OSError):
                    raise
                raise _unreadable(path, error) from None
            for start in range(0, len(table), MERGE_ROWS):
                yield table.slice(start, MERGE_ROWS)
            del table


def _arrow_batches(path: Path, columns: dict[str, str], schema: Any) -> Iterable[Any]:
    """``path``'s rows as Arrow tables of ``schema``, at most :data:`MERGE_ROWS` rows each:
    as read where the file has the schema's types and no missing values where pandas' dtypes
    allow none, else through :func:`typed`."""
    handle, same = _open_cells(path, columns, schema)
    strict = [c for c, dtype in columns.items() if not dtype.startswith(("string", "float"))]
    for batch in _batches(path, handle, list(columns)):
        if same and not any(batch.column(c).null_count for c in strict):
            yield batch.cast(schema)
        else:
            yield _to_arrow(typed(batch.to_pandas(), columns), schema)


def _read_typed(path: Path, columns: dict[str, str]) -> pd.DataFrame:
    """The whole of ``path`` as a :func:`typed` frame."""
    import pyarrow as pa

    handle, _ = _open_cells(path, columns, pa.schema([]))
    frames = [typed(batch.to_pandas(), columns) for batch in _batches(path, handle, list(columns))]
    return pd.concat(frames, ignore_index=True) if frames else _empty_table(columns)


def _key_segments(
    path: Path, columns: dict[str, str], sort_by: list[str], schema: Any
) -> Iterable[tuple[tuple, Path | pd.DataFrame]]:
    """``(key, rows)`` for each key (``sort_by[:-1]``, as :func:`_sort_key`) in ``path``.

    A file of one key in ``sort_by`` order is one segment whose rows are the path itself, read
    again when written; any other file is read whole, sorted and split into frames by key.
    """
    key = _single_key(path, columns, sort_by, schema)
    if key == ():
        return
    if key is not None:
        yield key, path
        return
    rows = _read_typed(path, columns).sort_values(sort_by, kind="stable")
    for values, part in rows.groupby(sort_by[:-1], sort=False, dropna=False):
        yield _sort_key(values), part


def _single_key(
    path: Path, columns: dict[str, str], sort_by: list[str], schema: Any
) -> tuple | None:
    """The key of ``path`` where all its rows have one key and ``sort_by[-1]`` never
    decreases; ``()`` where it has no rows; None otherwise. Reads only ``sort_by``, a batch at
    a time (in Arrow where the file has the schema's types, else through pandas' dtypes)."""
    import pyarrow.compute as pc

    keys, last = sort_by[:-1], sort_by[-1]
    handle, same = _open_cells(path, columns, schema)
    key = previous = None
    for batch in _batches(path, handle, sort_by):
        if not batch.num_rows:
            continue
        if same:
            one = all(pc.count_distinct(batch.column(c), mode="all").as_py() == 1 for c in keys)
            first = _sort_key(batch.column(c)[0].as_py() for c in keys)
            order = batch.column(last)
            rising = order.null_count == 0 and (
                len(order) < 2
                or pc.all(pc.greater_equal(order.slice(1), order.slice(0, len(order) - 1))).as_py()
            )
            low, high = order[0].as_py(), order[-1].as_py()
        else:
            frame = batch.to_pandas().astype({c: columns[c] for c in sort_by})
            one = len(frame[keys].drop_duplicates()) == 1
            first = _sort_key(frame[keys].iloc[0])
            rising = frame[last].is_monotonic_increasing and not frame[last].isna().any()
            low, high = frame[last].iloc[0], frame[last].iloc[-1]
        falls = previous is not None and low < previous
        if falls or not (one and rising and key in (None, first)):
            return None
        key, previous = first, high
    return () if key is None else key


def _write_parquet_stream(path: Path, schema: Any, tables: Iterable[Any]) -> int:
    """Write Arrow ``tables`` of ``schema`` to ``path`` in row groups of :data:`MERGE_ROWS`
    rows, atomically, its checksum sidecar just before it (as :func:`atomic_write_parquet`);
    returns the row count."""
    import contextlib

    import pyarrow as pa
    import pyarrow.parquet as pq

    with os_faults("write", path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.close(fd)
    writer = None
    held: list[pa.Table] = []
    count = rows = 0

    def flush(n: int) -> None:
        nonlocal held, count
        merged = pa.concat_tables(held)
        with os_faults("write", path):
            writer.write_table(merged.slice(0, n), row_group_size=MERGE_ROWS)
        held = [merged.slice(n)] if len(merged) > n else []
        count = len(merged) - n

    try:
        with os_faults("write", path):
            writer = pq.ParquetWriter(tmp, schema)
        for table in tables:
            held.append(table)
            count += len(table)
            rows += len(table)
            while count >= MERGE_ROWS:
                flush(MERGE_ROWS)
        if count:
            flush(count)
        with os_faults("write", path):
            writer.close()
            writer = None
            with open(tmp, "rb+") as handle:
                os.fsync(handle.fileno())
            digest = sha256_file(Path(tmp))
            atomic_write_bytes(sidecar(path), f"{digest}  {path.name}\n".encode())
            os.replace(tmp, path)
    except BaseException:
        if writer is not None:
            with contextlib.suppress(Exception):  # the first error is the one to report
                writer.close()
        Path(tmp).unlink(missing_ok=True)
        raise
    return rows


EPISODE_SORT = [
    "agent", "train_seed", "kind", "condition", "level", "level_2", "condition_id", "episode"
]  # fmt: skip
CURVE_SORT = ["agent", "train_seed", "episode"]


def write_results(run_dir: Path, cell_ids: Iterable[str] | None = None) -> tuple[Path, Path]:
    """Merge the finished cells into ``episodes.parquet`` and ``curves.parquet``; returns
    their paths.

    ``cell_ids``: the cells of the current plan (eval cells and the probes its searches used);
    only those of them that are written enter ``episodes.parquet``, so the cells of an earlier
    plan left in ``cells/`` (a deterministic design's other seeds, say) never do. None merges
    every cell file. The merge streams (:func:`merge_tables`), so its memory does not grow
    with the number of episodes; read the tables with ``pd.read_parquet`` where they fit in
    memory.
    """
    episodes = path_inside(run_dir, EPISODES)
    curves = path_inside(run_dir, CURVES)
    cells = sorted((run_dir / "cells").glob("*.parquet"))
    if cell_ids is not None:
        wanted = set(cell_ids)
        cells = [path for path in cells if path.name[: -len(".parquet")] in wanted]
    merge_tables(cells, EPISODE_COLUMNS, EPISODE_SORT, episodes)
    merge_tables((run_dir / "curves").glob("*.parquet"), CURVE_COLUMNS, CURVE_SORT, curves)
    return episodes, curves


def column_means(path: Path, columns: list[str]) -> list[float]:
    """The mean of each of ``columns`` of a Parquet table over its non-missing values, read a
    row group at a time (a boolean column's mean is its share of True). NaN for a column with
    no value: an empty table, or ``success`` on an env that defines none (all null)."""
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    sums, counts = [0.0] * len(columns), [0] * len(columns)
    with os_faults("read", path):
        handle = pq.ParquetFile(path)
        with handle:
            for group in range(handle.num_row_groups):
                table = handle.read_row_group(group, columns=columns, use_threads=False)
                for i, c in enumerate(columns):
                    column = table.column(c)
                    if column.type == "bool":
                        column = pc.cast(column, "int64")
                    sums[i] += float(pc.sum(column).as_py() or 0)  # nulls skipped
                    counts[i] += len(column) - column.null_count
    return [total / n if n else float("nan") for total, n in zip(sums, counts, strict=True)]


def table_keys(path: Path, columns: list[str]) -> set[tuple]:
    """The distinct values of ``columns`` in a Parquet table (read a row group at a time)."""
    import pyarrow.parquet as pq

    found: set[tuple] = set()
    with os_faults("read", path):
        handle = pq.ParquetFile(path)
        with handle:
            for group in range(handle.num_row_groups):
                table = handle.read_row_group(group, columns=columns, use_threads=False)
                found.update(zip(*(table.column(c).to_pylist() for c in columns), strict=True))
    return found


def read_manifest(run_dir: Path) -> dict[str, Any] | None:
    """The run's manifest, or None where there is none yet.

    Raises :class:`DamagedManifest` where ``manifest.json`` is not a readable robustlab manifest
    (a JSON object with the study's name and spec hash).
    """
    path = run_dir / MANIFEST
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None
    except UnicodeDecodeError as error:
        raise DamagedManifest(f"{path}: not text ({error})") from None
    try:
        manifest = json.loads(text)
    except ValueError as error:
        raise DamagedManifest(f"{path}: not valid JSON ({error})") from None
    if not isinstance(manifest, dict) or not {"study", "spec_hash"} <= set(manifest):
        raise DamagedManifest(f"{path}: not a robustlab manifest (no study and spec_hash)")
    return manifest
