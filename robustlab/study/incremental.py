"""Incremental studies: what a run folder can reuse when its study file changes, and versions.

Result cells are named by what determines them apart from the policy (agent, seed, condition
and the perturbations' content), and models by everything that determines them (the model
cache key). So a changed or added level, sweep or seed is only new cells and new models: the
rest is reused. What a cell's name does not say is recorded in the manifest under ``reuse``
and compared when the study changes (:func:`reuse_conflict`): the model key behind each policy's
cells, the evaluation protocol (episodes, seed, greedy or sampled actions), and what each
search probes. Where one of those changed, the cells that depend on it cannot be reused and
the run refuses the folder, naming what changed (the changed-spec guard).

Run folders carry :data:`RUN_SCHEMA_VERSION` in their manifest and the model cache
:data:`CACHE_SCHEMA_VERSION` in a file beside it (:func:`cache_schema_file`, so that the cache
folder holds only model entries); a folder or cache of another version is refused with both
versions and what to do, never mixed in.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from robustlab._version import __version__
from robustlab.study.errors import StudyError
from robustlab.study.plan import Plan, stable_hash, trains_in_lockstep
from robustlab.study.spec import StudySpec

RUN_SCHEMA_VERSION = 2
"""The run folder's layout, in ``manifest.json`` as ``schema_version``. 1: before versions
were recorded (no ``reuse`` record, so cells could not be told apart from a changed agent's);
2: the manifest records what its cells were computed with (``reuse``)."""

CACHE_SCHEMA_VERSION = 1
"""The model cache's layout (``<key>/`` folders with ``policy.json``, ``curve.parquet`` and
``SHA256SUMS``), in :func:`cache_schema_file`; a cache without that file has this layout."""

CACHE_SCHEMA_SUFFIX = ".schema.json"
"""``runs/.cache/models.schema.json``: ``{"schema_version": ..., "robustlab": ...}``."""


def cache_schema_file(cache_dir: Path) -> Path:
    """The schema record of the model cache ``cache_dir``: a file beside it."""
    return cache_dir.with_name(cache_dir.name + CACHE_SCHEMA_SUFFIX)


def policy_name(agent: str, seed: int) -> str:
    """``<agent>__seed<s>``, as the cells of that policy start."""
    return f"{agent}__seed{seed}"


def reuse_record(spec: StudySpec, plan: Plan) -> dict[str, Any]:
    """What the run's cells were computed with, beyond their names: ``eval`` (the hash of the
    evaluation protocol), ``policies`` (policy -> model key) and ``searches`` (search -> the
    hash of what its probes evaluate)."""
    return {
        "eval": stable_hash([spec.eval.episodes, spec.eval.seed, spec.eval.deterministic], 12),
        "policies": {policy_name(c.agent, c.seed): c.key for c in plan.train},
        "searches": {
            str(s.name): stable_hash([s.perturbation, s.factor, s.arguments], 12)
            for s in spec.searches
        },
    }


def merge_reuse(old: dict[str, Any] | None, new: dict[str, Any]) -> dict[str, Any]:
    """The record to keep: ``new``, plus the policies and searches of ``old`` that the study no
    longer has (their cells are still in the folder, so a policy dropped and brought back
    changed is still caught)."""
    old = old or {}
    return {
        "eval": new["eval"],
        "policies": {**old.get("policies", {}), **new["policies"]},
        "searches": {**old.get("searches", {}), **new["searches"]},
    }


def reuse_conflict(old: dict[str, Any], new: dict[str, Any], lockstep: set[str]) -> str | None:
    """Why the cells recorded in ``old`` cannot be reused by a study whose record is ``new``,
    or None where every cell they share is still valid. ``lockstep``: the agents whose seeds
    train together (their model keys name all their seeds)."""
    if old.get("eval") != new["eval"]:
        return (
            "its [eval] episodes, seed or deterministic changed, so none of its cells can be reused"
        )
    for name, key in new["policies"].items():
        before = old.get("policies", {}).get(name)
        if before is not None and before != key:
            agent, _, seed = name.partition("__seed")
            hint = (
                " (its seeds train in lockstep, so adding or removing a seed makes new models "
                "for all of them)"
                if agent in lockstep
                else ""
            )
            return (
                f"agent {agent!r} seed {seed} is not the same policy any more (model key "
                f"{before}, now {key}){hint}, so its cells cannot be reused; give the changed "
                "agent another name to keep both"
            )
    for name, probe in new["searches"].items():
        before = old.get("searches", {}).get(name)
        if before is not None and before != probe:
            return (
                f"search {name!r} now probes another perturbation, factor or arguments, so its "
                "probes cannot be reused; give it another name to keep both"
            )
    return None


def folder_conflict(spec: StudySpec, plan: Plan, manifest: dict[str, Any]) -> str | None:
    """Why the cells of a run folder (its ``manifest``) cannot be reused by ``spec`` (planned
    as ``plan``), or None where every cell they share is still valid: :func:`reuse_conflict`
    of the folder's record and this study's."""
    lockstep = {a.name for a in spec.agents if trains_in_lockstep(a.algo)}
    return reuse_conflict(manifest.get("reuse") or {}, reuse_record(spec, plan), lockstep)


def check_run_schema(manifest: dict[str, Any], run_dir: Path, source: str) -> None:
    """Refuse a run folder written with another :data:`RUN_SCHEMA_VERSION` (a
    :class:`StudyError` naming both versions and what to do)."""
    found = manifest.get("schema_version", 1)
    if found == RUN_SCHEMA_VERSION:
        return
    by = (manifest.get("versions") or {}).get("robustlab") or "an older robustlab"
    if not isinstance(found, int) or found < RUN_SCHEMA_VERSION:
        advice = (
            "rerun with --restart to discard its results and recompute them (trained models "
            "in the cache are kept where they are still valid), or finish it with robustlab "
            f"{by}"
        )
    else:
        advice = f"use robustlab {by} or newer for this folder, or give the study another name"
    raise StudyError(
        source,
        "",
        f"{run_dir} was written by robustlab {by} with run-folder schema {found}; this "
        f"robustlab ({__version__}) writes schema {RUN_SCHEMA_VERSION} and does not mix the "
        f"two: {advice}",
    )


def check_cache_schema(cache_dir: Path, source: str) -> None:
    """Refuse a model cache of another :data:`CACHE_SCHEMA_VERSION`; stamp an unmarked one
    (written before caches were versioned, with this layout) or a new one."""
    from robustlab.study import store

    marker = cache_schema_file(cache_dir)
    try:
        recorded = json.loads(marker.read_text())
    except FileNotFoundError:
        store.atomic_write_json(
            marker, {"schema_version": CACHE_SCHEMA_VERSION, "robustlab": __version__}
        )
        return
    except (OSError, ValueError) as error:
        raise StudyError(
            source, "", f"{marker} is damaged ({error}); move the model cache {cache_dir} away"
        ) from None
    found = recorded.get("schema_version") if isinstance(recorded, dict) else None
    if found == CACHE_SCHEMA_VERSION:
        return
    by = (recorded.get("robustlab") if isinstance(recorded, dict) else None) or "another version"
    raise StudyError(
        source,
        "",
        f"the model cache {cache_dir} was written by robustlab {by} with cache schema {found}; "
        f"this robustlab ({__version__}) reads schema {CACHE_SCHEMA_VERSION}: move the cache "
        "away (or delete it) to retrain into a fresh one, or use robustlab "
        f"{by} with it",
    )
