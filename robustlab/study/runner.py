"""Runs a study: plan, train what is not trained, evaluate what is not evaluated, collect.

Each stage skips the cells whose results already exist and pass their checksums, so a rerun
after a crash or a kill resumes where the last run stopped, and a damaged file is quarantined and
recomputed; a run folder made by a different spec is never mixed in. Every path written is built
by :func:`robustlab.paths.path_inside`, so nothing lands outside the run folder and the cache.
"""

from __future__ import annotations

import functools
import platform
import shutil
import subprocess
import time
import warnings
from collections import defaultdict
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm.auto import tqdm

from robustlab.agents import ALGORITHMS
from robustlab.paths import check_name, path_inside
from robustlab.results import (
    CURVE_COLUMNS,
    EPISODE_COLUMNS,
    NOMINAL,
    SEARCH,
    SEARCH_RESULT_COLUMNS,
    WORST_CASE,
    WORST_CASE_RESULT_COLUMNS,
)
from robustlab.study import incremental, store
from robustlab.study.errors import RunFault, StudyError, os_faults
from robustlab.study.executors import make_executor
from robustlab.study.plan import (
    Plan,
    design_seeds,
    is_one_design,
    level_labels,
    plan_study,
    stable_hash,
    trains_in_lockstep,
)
from robustlab.study.plants import (
    IDENTIFIED,
    identify_plant,
    plant_spec,
    with_identified,
    without_identified,
)
from robustlab.study.spec import StudySpec, load_study
from robustlab.study.tasks import (
    EvalTask,
    TrainTask,
    memory_reason,
    read_curve,
    run_eval_task,
    run_train_task,
)

_PACKAGES = (
    "robustlab", "numpy", "scipy", "torch", "gymnasium", "stable-baselines3", "control",
    "filterpy", "pandas", "pyarrow", "seaborn", "matplotlib", "cma", "optuna",
)  # fmt: skip


def spec_hash(spec: StudySpec) -> str:
    """The hash that identifies a study's resolved spec (a study without worst cases, crossed
    sweeps, ``[eval] plants``, agents' ``tuning`` or references' ``setting`` hashes as before
    they existed, so its run folders stay valid)."""
    resolved = without_identified(spec).resolved()  # as written: identified values apart
    if not resolved.get("worst_case"):
        resolved.pop("worst_case", None)
    if not resolved["eval"].get("plants"):  # nor one without [eval] plants or [identify]
        resolved["eval"].pop("plants", None)
    if resolved.get("identify") is None:
        resolved.pop("identify", None)
    for table in [*(resolved.get("sweeps") or []), *(resolved.get("searches") or [])]:
        if not table.get("space"):
            table.pop("space", None)
    for table in resolved.get("searches") or []:
        if table.get("split") == "even":
            table.pop("split", None)
    for agent in resolved["agents"]:  # nor an agent without a tuning or a reference setting
        if agent.get("tuning") is None:
            agent.pop("tuning", None)
        if agent.get("reference") and agent["reference"].get("setting") is None:
            agent["reference"].pop("setting", None)
    return stable_hash(resolved, 20)


def _versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": platform.python_version()}
    for package in _PACKAGES:
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = None
    return out


def _git_revision() -> str | None:
    try:
        done = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() or None


@dataclass(frozen=True)
class OutOfMemory:
    """What a task that ran out of memory returns instead of its result."""

    reason: str
    failed: dict[str, str]
    """Cell id -> reason, where the task knows which of its cells failed (else empty: all of
    its cells that are not written)."""


def guard_memory(fn, task):
    """``fn(task)``, or :class:`OutOfMemory` where it raised a MemoryError (in the worker, so
    that the pool carries on with the other tasks and no traceback crosses processes)."""
    try:
        return fn(task)
    except MemoryError as error:
        return OutOfMemory(memory_reason(error), dict(getattr(error, "failed", {})))


def _memory_faults(stage):
    """A stage that turns a MemoryError met in this process into a :class:`RunFault`."""

    @functools.wraps(stage)
    def guarded(self, *args, **kwargs):
        try:
            return stage(self, *args, **kwargs)
        except MemoryError as error:
            raise self.out_of_memory(stage.__name__, error) from None

    return guarded


@dataclass(frozen=True)
class Finding:
    """Something a rerun would (re)compute: a missing or damaged file, and what it would do."""

    kind: str
    """``"model"``, ``"model copy"``, ``"cell"``, ``"curve"``, ``"table"`` or ``"manifest"``."""
    path: Path
    problem: str
    """``"missing"`` or what is wrong with the file."""
    action: str
    """What a rerun does about it."""

    @property
    def damaged(self) -> bool:
        return self.problem != "missing"


class StudyRun:
    """One study's run folder and the stages that fill it.

    ``train_missing=False`` never trains: a model that is not in the cache, or is damaged there,
    is an error (:class:`RunFault`) instead of being (re)trained.
    """

    def __init__(
        self,
        spec: StudySpec,
        source: str,
        runs_root: str | Path = "runs",
        executor: str = "local",
        workers: int | None = None,
        address: str | None = None,
        quiet: bool = False,
        restart: bool = False,
        train_missing: bool = True,
        inspect_only: bool = False,
    ):
        self.spec = spec
        self.source = source
        self.runs_root = Path(runs_root)
        self.run_dir = path_inside(self.runs_root, check_name(spec.name))
        # The model cache is its own root (it may be a link to a cache shared across disks):
        # every entry written in it is checked to lie inside it.
        self.cache_dir = self.runs_root / ".cache" / "models"
        # params_from = "identify": the envs take [identify]'s result once it is there
        self.spec = spec = with_identified(spec, self._path(IDENTIFIED))
        try:
            self.plan: Plan = plan_study(spec)  # resolves external policies' files
        except StudyError as error:
            raise StudyError(source, error.field, error.expected) from None
        self.hash = spec_hash(spec)
        self.quiet = quiet
        self.train_missing = train_missing
        self._executor_args = (executor, workers, address)
        self._executor = None
        if not inspect_only:
            self._check_existing(restart)
            if self.cache_dir.is_dir():
                incremental.check_cache_schema(self.cache_dir, source)

    def _path(self, *parts: str) -> Path:
        return path_inside(self.run_dir, *parts)

    def _check_existing(self, restart: bool) -> None:
        try:
            manifest = store.read_manifest(self.run_dir)
        except store.DamagedManifest as error:
            if not restart:
                raise StudyError(
                    self.source,
                    "",
                    f"{error}; robustlab cannot tell which version of the study made the results "
                    "in this folder; rerun with --restart to discard them (the damaged manifest "
                    "goes to quarantine/, and only robustlab's own files are deleted)",
                ) from None
            store.quarantine(self.run_dir, self._path(store.MANIFEST), store.MANIFEST, str(error))
            self._discard()
            return
        if manifest is None:
            if restart and self.run_dir.is_dir() and any(self.run_dir.iterdir()):
                raise StudyError(
                    self.source,
                    "",
                    f"{self.run_dir} holds no robustlab manifest ({store.MANIFEST}), so --restart "
                    "deletes nothing in it; move the folder away or give the study another name",
                )
            return
        if not restart:
            incremental.check_run_schema(manifest, self.run_dir, self.source)
        elif manifest.get("schema_version", 1) != incremental.RUN_SCHEMA_VERSION:
            self._discard()
            return
        if manifest.get("spec_hash") == self.hash:
            return
        if restart:
            self._discard()
            return
        conflict = incremental.folder_conflict(self.spec, self.plan, manifest)
        if conflict is None:
            return  # the changed study reuses every cell it shares with the folder
        raise StudyError(
            self.source,
            "",
            f"{self.run_dir} holds results of a different version of this study "
            f"(spec hash {manifest.get('spec_hash')}, now {self.hash}): {conflict}; rerun "
            "with --restart to discard them, or give the study another name",
        )

    def _discard(self) -> None:
        """Delete robustlab's own files of the run folder (``--restart``); keep anything else.

        The quarantine is kept too: it holds what was found damaged, as evidence.
        """
        own = [self._path(store.MANIFEST)]
        for name in (
            store.EPISODES, store.CURVES, store.SEARCHES, store.WORST_CASES, store.CONDITIONS
        ):  # fmt: skip
            own += [self._path(name), store.sidecar(self._path(name))]
        for folder in ("cells", "curves"):
            for pattern in ("*.parquet", f"*.parquet{store.SIDECAR}", ".*.tmp"):
                own += sorted(self._path(folder).glob(pattern))
        copies = [
            seed.parent for seed in sorted(self._path("models").glob(f"*/seed_*/{store.CACHE_KEY}"))
        ]
        with os_faults("delete the old results in", self.run_dir):
            for path in own:
                path_inside(self.run_dir, str(path.relative_to(self.run_dir))).unlink(
                    missing_ok=True
                )
            for copy in copies:
                shutil.rmtree(path_inside(self.run_dir, str(copy.relative_to(self.run_dir))))
            for folder in ("cells", "curves", *(f"models/{p.name}" for p in copies), "models"):
                _remove_if_empty(self._path(*folder.split("/")))
        left = sorted(
            str(p.relative_to(self.run_dir))
            for p in self.run_dir.rglob("*")
            if p.is_file() and store.QUARANTINE not in p.relative_to(self.run_dir).parts
        )
        if left:
            warnings.warn(
                f"--restart kept {len(left)} file(s) in {self.run_dir} that robustlab did not "
                f"write: {', '.join(left[:5])}{' …' if len(left) > 5 else ''}",
                store.IntegrityWarning,
                stacklevel=3,
            )

    @property
    def executor(self):
        if self._executor is None:
            self._executor = make_executor(*self._executor_args)
        return self._executor

    def close(self) -> None:
        if self._executor is not None:
            self._executor.close()
            self._executor = None

    # -- manifest ---------------------------------------------------------------------------

    def record(self, **updates: Any) -> dict[str, Any]:
        """Write ``manifest.json`` with ``updates`` (``timings`` merged, other keys replaced)."""
        manifest = store.read_manifest(self.run_dir) or {
            "study": self.spec.name,
            "source": self.source,
            "spec": self.spec.resolved(),
            "spec_hash": self.hash,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "timings": {},
        }
        # An incremental run replaces the spec it extends; the reuse record keeps what every
        # cell in the folder was computed with.
        manifest["spec"] = self.spec.resolved()
        manifest["spec_hash"] = self.hash
        manifest["schema_version"] = incremental.RUN_SCHEMA_VERSION
        manifest["reuse"] = incremental.merge_reuse(
            manifest.get("reuse"), incremental.reuse_record(self.spec, self.plan)
        )
        manifest["versions"] = _versions()
        manifest["git_revision"] = _git_revision()
        manifest["level_labels"] = level_labels(self.spec)
        manifest["models"] = {
            agent.name: {
                str(s): f"models/{agent.name}/seed_{s}" for s in design_seeds(self.spec, agent)
            }
            for agent in self.spec.agents
        }
        manifest["designs"] = {
            agent.name: {
                "one_design": is_one_design(agent.algo),
                "seeds": list(design_seeds(self.spec, agent)),
                "declared_seeds": list(self.spec.seeds_of(agent)),
            }
            for agent in self.spec.agents
        }
        manifest["competence"] = {
            **self.spec.competence.model_dump(mode="json"),
            **{k: v for k, v in (manifest.get("competence") or {}).items() if k == "below"},
        }
        manifest["environments"] = {
            agent.name: self.spec.env_of(agent).id for agent in self.spec.agents
        }
        manifest["cells"] = {
            "train": len(self.plan.train),
            "eval": len(self.plan.eval),
            "search_tasks": len(self.spec.searches) * len(self.plan.train),
            "worst_case_tasks": len(self.spec.worst_case) * len(self.plan.train),
        }
        for key, value in updates.items():
            if key == "timings":
                manifest["timings"].update(value)
            else:
                manifest[key] = value
        store.atomic_write_json(self._path(store.MANIFEST), manifest)
        return manifest

    # -- out of memory ----------------------------------------------------------------------

    def _record_failures(self, stage: str, failed: dict[str, str]) -> None:
        """Keep ``failed`` (cell -> reason) in the manifest under ``failed.<stage>``."""
        manifest = store.read_manifest(self.run_dir) or {}
        self.record(failed={**manifest.get("failed", {}), stage: failed})

    def out_of_memory(self, stage: str, error: MemoryError) -> RunFault:
        """The :class:`RunFault` for a MemoryError met in this process during ``stage``."""
        return self._memory_fault(stage, {"": memory_reason(error)}, 0)

    def _memory_fault(self, stage: str, failed: dict[str, str], total: int) -> RunFault:
        first, reason = next(iter(failed.items()))
        if total:
            unit = "models" if stage == "train" else "cells"
            what = f"{len(failed)} of {total} {unit} ran out of memory ({first}: {reason})"
            what += f"; {store.MANIFEST} lists them under failed.{stage}"
        else:
            what = f"out of memory while {stage.rstrip('e')}ing ({reason})"
        advice = (
            f"lower [eval] max_batch (now {self.spec.eval.max_batch}), run fewer --workers or "
            "free memory, then rerun (finished cells are kept and a rerun resumes)"
        )
        return RunFault(str(self.run_dir), "finish the run in", what, advice)

    # -- stages -----------------------------------------------------------------------------

    @_memory_faults
    def train(self) -> None:
        """Train every cell whose model is not in the cache; copy models into the run folder.

        A damaged cached model is quarantined and retrained (or refused when training is off).
        """
        self.record()
        incremental.check_cache_schema(self.cache_dir, self.source)
        if self.spec.identify is not None:
            identify_plant(self.spec, self._path(IDENTIFIED))  # once: kept on reruns
            self.spec = with_identified(self.spec, self._path(IDENTIFIED))
            self.plan = plan_study(self.spec)  # model keys of the identified values
        start = time.perf_counter()
        missing = []
        for cell, finding in zip(self.plan.train, self._model_findings(), strict=True):
            if finding is None:
                continue
            if not self.train_missing:
                raise RunFault(
                    str(finding.path),
                    f"use the model of {cell.agent} (seed {cell.seed}) at",
                    "it is not trained yet" if not finding.damaged else finding.problem,
                    "training is off (--no-train): rerun without --no-train to "
                    + ("train it" if not finding.damaged else "quarantine and retrain it"),
                )
            if finding.damaged:
                store.quarantine(self.run_dir, finding.path, f"cache/{cell.key}", finding.problem)
            missing.append(cell)
        tasks = self._train_tasks(missing)
        failed: dict[str, str] = {}

        def done(task, result) -> None:
            if isinstance(result, OutOfMemory):
                for c in task.cells:
                    failed[f"{c.agent}__seed{c.seed}"] = result.failed.get(c.key, result.reason)
            bar.update(len(task.cells))

        with tqdm(
            total=len(missing), desc="train", unit="model", disable=self.quiet, smoothing=0
        ) as bar:
            self.executor.map(functools.partial(guard_memory, run_train_task), tasks, done)
        self._record_failures("train", failed)
        for cell in self.plan.train:
            if f"{cell.agent}__seed{cell.seed}" not in failed:
                self._publish_model(cell)
        if failed:
            raise self._memory_fault("train", failed, len(self.plan.train))
        self.record(timings={"train_s": round(time.perf_counter() - start, 2)})

    def _train_tasks(self, cells) -> list[TrainTask]:
        # Lockstep algorithms train all of an agent's seeds in one task, whatever the number of
        # workers, so that the stacked tensors (and so the models) never depend on the machine.
        by_agent = defaultdict(list)
        for cell in cells:
            by_agent[cell.agent].append(cell)
        tasks = []
        for agent, agent_cells in by_agent.items():
            if trains_in_lockstep(agent_cells[0].algo):
                agent_cells = [c for c in self.plan.train if c.agent == agent]
                chunks = [tuple(agent_cells)]
            else:
                chunks = [(cell,) for cell in agent_cells]
            tasks.extend(TrainTask(self.spec, agent, c, str(self.cache_dir)) for c in chunks)
        tasks.sort(key=lambda t: ALGORITHMS[t.cells[0].algo].cost_rank)  # costliest first
        return tasks

    def _model_findings(self) -> list[Finding | None]:
        """Per train cell: None where its cached model is intact, else what is wrong."""
        out: list[Finding | None] = []
        for cell in self.plan.train:
            entry = path_inside(self.cache_dir, cell.key)
            problem = store.model_problem(entry) if entry.exists() else "missing"
            action = "retrain" if problem == "missing" else "quarantine and retrain"
            out.append(None if problem is None else Finding("model", entry, problem, action))
        return out

    def _model_copy(self, cell) -> Path:
        return self._path("models", cell.agent, f"seed_{cell.seed}")

    def _copy_problem(self, cell) -> str | None:
        target = self._model_copy(cell)
        if store.copied_key(target) != cell.key:
            return "missing"
        return store.model_problem(target)

    def _publish_model(self, cell) -> None:
        source = path_inside(self.cache_dir, cell.key)
        target = self._model_copy(cell)
        problem = self._copy_problem(cell)
        if problem is not None:
            if problem != "missing":
                store.quarantine(
                    self.run_dir, target, f"models/{cell.agent}/seed_{cell.seed}", problem
                )
            store.atomic_copy_tree(source, target, marker=cell.key)
        curve = read_curve(source)
        curve.insert(0, "study", self.spec.name)
        curve.insert(1, "agent", cell.agent)
        curve.insert(2, "algorithm", cell.algo)
        curve.insert(3, "train_seed", cell.seed)
        store.atomic_write_parquet(
            self._path("curves", f"{cell.agent}__seed{cell.seed}.parquet"), curve
        )

    @_memory_faults
    def evaluate(self) -> None:
        """Evaluate every cell whose result is not written yet."""
        start = time.perf_counter()
        cells_dir = self._path("cells")
        missing = self._missing_cells()
        groups = defaultdict(list)
        for cell in missing:
            groups[(cell.agent, cell.seed, cell.condition)].append(cell)
        tasks = [
            EvalTask(
                plant_spec(self.spec, condition),  # an [eval] plants condition: on its plant
                agent,
                seed,
                str(self._path("models", agent, f"seed_{seed}")),
                tuple(cells),
                str(cells_dir),
            )
            for (agent, seed, condition), cells in groups.items()
        ]
        episodes = self.spec.eval.episodes
        failed: dict[str, str] = {}

        def done(task, result) -> None:
            if isinstance(result, OutOfMemory):
                for c in task.cells:
                    if not (cells_dir / f"{c.cell_id}.parquet").exists():
                        failed[c.cell_id] = result.failed.get(c.cell_id, result.reason)
            bar.update(len(task.cells) * episodes)

        with tqdm(
            total=len(missing) * episodes,
            desc="eval",
            unit="episode",
            disable=self.quiet,
            smoothing=0,
        ) as bar:
            self.executor.map(functools.partial(guard_memory, run_eval_task), tasks, done)
        self._record_failures("evaluate", failed)
        if failed:
            self.collect()  # the finished cells, merged, so that they can be looked at
            raise self._memory_fault("evaluate", failed, len(self.plan.eval))
        self.record(timings={"eval_s": round(time.perf_counter() - start, 2)})
        self.check_competence()

    def check_competence(self) -> list[dict[str, Any]]:
        """Warn (:class:`CompetenceWarning`) naming the seeds whose nominal evaluation falls
        below the study's ``[competence]`` gate, and record them in the manifest under
        ``competence.below``; returns them (``agent``, ``train_seed``, the metric's value)."""
        from robustlab.study.competence import CompetenceWarning, gate_metric, passes_gate

        gate = self.spec.competence
        if not gate.enabled:
            return []
        below = []
        for cell in self.plan.eval:
            path = self._path("cells", f"{cell.cell_id}.parquet")
            if cell.condition != NOMINAL or not path.exists():
                continue
            success, mean_return = store.column_means(path, ["success", "return"])
            if passes_gate(gate, success, mean_return):
                continue
            one = is_one_design(self.spec.agent(cell.agent).algo)
            below.append(
                {
                    "agent": cell.agent,
                    "train_seed": None if one else cell.seed,
                    "value": gate_metric(gate, success, mean_return),
                }
            )
        self.record(competence={**gate.model_dump(mode="json"), "below": below})
        if below:
            names = ", ".join(
                f"{b['agent']}"
                + ("" if b["train_seed"] is None else f" seed {b['train_seed']}")
                + f" ({gate.metric} {b['value']:.3g})"
                for b in below
            )
            warnings.warn(
                f"{len(below)} polic{'y' if len(below) == 1 else 'ies'} below the competence gate "
                f"({gate.metric} >= {gate.threshold:g} on the nominal task): {names}; they did "
                "not learn the task and are left out of rankings",
                CompetenceWarning,
                stacklevel=2,
            )
        return below

    @_memory_faults
    def search(self) -> None:
        """Run every ``[[searches]]`` on every policy (agent × design seed) and write
        ``searches.parquet``; finished probes are kept and not evaluated again. Per env, the
        searches in as many tasks as the executor has workers, each running its searches in
        lockstep: a round's probes of all of them and all policies side by side."""
        from robustlab.study.searches import run_search_task, search_frame, search_tasks

        policies = [self._policy(cell) for cell in self.plan.train]
        workers = getattr(self.executor, "workers", 1)
        tasks = search_tasks(self.spec, policies, str(self.run_dir), groups=max(1, int(workers)))
        self._run_policy_tasks(
            "search", tasks, run_search_task, lambda t: "+".join(t.searches), search_frame,
            store.SEARCHES,
        )  # fmt: skip

    @_memory_faults
    def worst_case(self) -> None:
        """Run every ``[[worst_case]]`` on every policy (agent × design seed), by its method
        and by the random search beside it, and write ``worst_cases.parquet``; finished
        candidates are read, not evaluated again."""
        from robustlab.study.worst_cases import (
            WorstCaseTask,
            run_worst_case_task,
            worst_case_frame,
        )

        tasks = [
            WorstCaseTask(self.spec, case.name, *self._policy(cell), str(self.run_dir))
            for case in self.spec.worst_case
            for cell in self.plan.train
        ]
        self._run_policy_tasks(
            "worst_case",
            tasks,
            run_worst_case_task,
            lambda t: t.worst_case,
            worst_case_frame,
            store.WORST_CASES,
        )

    def _policy(self, cell) -> tuple[str, int, str]:
        """(agent, design seed, model folder) of a train cell, as the policy tasks take them."""
        return cell.agent, cell.seed, str(self._path("models", cell.agent, f"seed_{cell.seed}"))

    def _run_policy_tasks(self, stage: str, tasks, run_task, name_of, frame, target) -> None:
        """Run one task per (table, policy) through the executor; write their rows in task order.

        A task out of memory is recorded under ``failed.<stage>`` and the stage raises after the
        others finish; ``<stage>_s`` is recorded in the manifest's timings.
        """
        if not tasks:
            return
        start = time.perf_counter()
        rows: dict[int, list] = {}
        failed: dict[str, str] = {}
        index = {id(t): i for i, t in enumerate(tasks)}

        def done(task, result) -> None:
            if isinstance(result, OutOfMemory):
                where = getattr(task, "label", None) or (
                    f"{task.agent}__seed{task.seed}__{name_of(task)}"
                )
                failed[where] = next(iter(result.failed.values()), result.reason)
            else:
                rows[index[id(task)]] = result
            bar.update(1)

        desc = stage.replace("_", " ")
        with tqdm(total=len(tasks), desc=desc, unit="task", disable=self.quiet) as bar:
            self.executor.map(functools.partial(guard_memory, run_task), tasks, done)
        self._record_failures(stage, failed)
        if failed:
            raise self._memory_fault(stage, failed, len(tasks))
        merged = [row for i in sorted(rows) for row in rows[i]]
        store.atomic_write_parquet(self._path(target), frame(merged))
        self.record(timings={f"{stage}_s": round(time.perf_counter() - start, 2)})

    def _cell_findings(self) -> list[Finding | None]:
        """Per eval cell: None where its result file is intact, else what is wrong."""
        out: list[Finding | None] = []
        for cell in self.plan.eval:
            path = self._path("cells", f"{cell.cell_id}.parquet")
            problem = store.parquet_problem(path, EPISODE_COLUMNS)
            action = "compute" if problem == "missing" else "quarantine and recompute"
            out.append(None if problem is None else Finding("cell", path, problem, action))
        return out

    def _missing_cells(self) -> list:
        """The eval cells to compute; damaged result files go to quarantine first."""
        missing = []
        for cell, finding in zip(self.plan.eval, self._cell_findings(), strict=True):
            if finding is None:
                continue
            if finding.damaged:
                store.quarantine(
                    self.run_dir, finding.path, f"cells/{finding.path.name}", finding.problem
                )
            missing.append(cell)
        return missing

    def inspect(self) -> list[Finding]:
        """Everything a rerun would (re)compute, found without changing anything."""
        found = [f for f in self._model_findings() if f is not None]
        for cell in self.plan.train:
            problem = self._copy_problem(cell)
            if problem is not None:
                action = "copy from the cache" if problem == "missing" else "quarantine and copy"
                found.append(Finding("model copy", self._model_copy(cell), problem, action))
            path = self._path("curves", f"{cell.agent}__seed{cell.seed}.parquet")
            problem = store.parquet_problem(path, CURVE_COLUMNS)
            if problem is not None:
                found.append(Finding("curve", path, problem, "rewrite from the cache"))
        found += [f for f in self._cell_findings() if f is not None]
        if self.spec.searches:
            path = self._path(store.SEARCHES)
            problem = store.parquet_problem(path, SEARCH_RESULT_COLUMNS)
            if problem is not None:
                found.append(Finding("table", path, problem, "search again (finished probes kept)"))
            else:
                for cell_id in self.result_cell_ids()[len(self.plan.eval) :]:
                    cell = self._path("cells", f"{cell_id}.parquet")
                    problem = store.parquet_problem(cell, EPISODE_COLUMNS)
                    if problem is not None:
                        action = "compute" if problem == "missing" else "quarantine and recompute"
                        found.append(Finding("cell", cell, problem, action))
        if self.spec.worst_case:
            path = self._path(store.WORST_CASES)
            problem = store.parquet_problem(path, WORST_CASE_RESULT_COLUMNS)
            if problem is not None:
                found.append(
                    Finding("table", path, problem, "search again (finished candidates kept)")
                )
        for name, columns in ((store.EPISODES, EPISODE_COLUMNS), (store.CURVES, CURVE_COLUMNS)):
            path = self._path(name)
            problem = store.parquet_problem(path, columns)
            if problem is None and name == store.EPISODES:
                problem = self._stale_rows(path)
            if problem is not None:
                found.append(Finding("table", path, problem, "rebuild from the cells"))
        return found

    def _stale_rows(self, path: Path) -> str | None:
        """What ``episodes.parquet`` holds beyond the plan (rows of an earlier plan's policies
        or conditions, e.g. a deterministic design's other seeds), or None."""
        planned = {(c.agent, c.seed, c.kind, c.condition) for c in self.plan.eval}
        planned |= {(c.agent, c.seed, SEARCH, str(s.name)) for s in self.spec.searches
                    for c in self.plan.train}  # fmt: skip
        planned |= {(c.agent, c.seed, WORST_CASE, s.name) for s in self.spec.worst_case
                    for c in self.plan.train}  # fmt: skip
        try:
            found = store.table_keys(path, ["agent", "train_seed", "kind", "condition"])
        except (ValueError, KeyError, OSError) as error:
            return f"cannot be read back ({str(error).splitlines()[0]})"
        stale = sorted(found - planned, key=str)
        if not stale:
            return None
        shown = ", ".join(f"{a} seed {s} {c}" for a, s, _, c in stale[:3])
        return (
            f"holds rows of {len(stale)} cell group(s) outside the study's plan ({shown}"
            f"{' …' if len(stale) > 3 else ''})"
        )

    def result_cell_ids(self) -> list[str]:
        """The cells ``episodes.parquet`` is merged from: the plan's eval cells, then the
        probes that ``searches.parquet`` lists (where the search stage has written it)."""
        from robustlab.study.searches import probe_ids

        ids = [c.cell_id for c in self.plan.eval]
        path = self._path(store.SEARCHES)
        if self.spec.searches and store.parquet_problem(path) is None:
            ids += probe_ids(pd.read_parquet(path))
        path = self._path(store.WORST_CASES)
        if self.spec.worst_case and store.parquet_problem(path) is None:
            from robustlab.study.worst_cases import candidate_ids

            ids += candidate_ids(self.spec, pd.read_parquet(path))
        return ids

    @_memory_faults
    def collect(self) -> None:
        """Merge the plan's cells into ``episodes.parquet``, and ``curves.parquet``; write
        ``conditions.parquet`` (every condition's factors, by ``condition_id``)."""
        from robustlab.study.conditions import upgrade_cells, write_conditions
        from robustlab.study.plants import upgrade_plant_columns

        upgrade_plant_columns(self.spec, self.run_dir)  # written before deadline_misses, ...
        upgrade_cells(self.spec, self.run_dir)  # cells written before condition_id existed
        store.write_results(self.run_dir, self.result_cell_ids())
        write_conditions(self.spec, self.run_dir)


def open_study(study: str | Path | StudySpec, **options: Any) -> StudyRun:
    """A :class:`StudyRun` for a study file (validated) or an already parsed spec."""
    if isinstance(study, StudySpec):
        return StudyRun(study, f"<{study.name}>", **options)
    return StudyRun(load_study(study), str(study), **options)


def _remove_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:
        pass  # absent, or holds files robustlab did not write


_REFUSED = "a rerun refuses the folder; --restart discards it and recomputes everything"


def verify_run(run_dir: str | Path) -> list[Finding]:
    """Check a run folder and its models; returns what a rerun would (re)compute, changing nothing.

    Raises :class:`StudyError` where ``run_dir`` is no run folder; a damaged manifest is itself a
    finding (a rerun refuses it without ``--restart``).
    """
    run_dir = Path(run_dir)
    manifest_path = run_dir / store.MANIFEST
    try:
        manifest = store.read_manifest(run_dir)
    except store.DamagedManifest as error:
        problem = str(error).split(": ", 1)[1]
        return [Finding("manifest", manifest_path, problem, _REFUSED)]
    if manifest is None:
        raise StudyError(str(run_dir), "", f"not a run folder (no {store.MANIFEST})")
    try:
        spec = StudySpec.model_validate(manifest.get("spec") or {})
    except ValueError as error:
        problem = f"its spec no longer validates ({str(error).splitlines()[0]})"
        return [Finding("manifest", manifest_path, problem, _REFUSED)]
    if run_dir.name != spec.name:
        raise StudyError(str(run_dir), "", f"holds the run of study {spec.name!r}")
    run = StudyRun(spec, str(manifest_path), runs_root=run_dir.parent, inspect_only=True)
    found = []
    schema = manifest.get("schema_version", 1)
    if schema != incremental.RUN_SCHEMA_VERSION:
        problem = (
            f"written with run-folder schema {schema}; this robustlab writes "
            f"{incremental.RUN_SCHEMA_VERSION}"
        )
        found.append(Finding("manifest", manifest_path, problem, _REFUSED))
    if manifest["spec_hash"] != run.hash:
        problem = f"spec hash {manifest['spec_hash']} differs from this robustlab's {run.hash}"
        found.append(Finding("manifest", manifest_path, problem, _REFUSED))
    return found + run.inspect()
