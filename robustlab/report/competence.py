"""The competence gate in the report: which seeds solved the nominal task, and only those ranked.

A study's ``[competence]`` gate (DESIGN decision 8; default: nominal success rate >= 0.9) says
what solving the nominal task means. A seed below it "did not learn the task": it is shown
apart and left out of every ranking, share of nominal kept, breaking point and comparison. A
deterministic design (``Algorithm.deterministic_in_seed``: LQR, LQG) is one row with no seed.
"""

from __future__ import annotations

from typing import Any

import pandas as pd

from robustlab.agents import ALGORITHMS
from robustlab.results import NOMINAL

DEFAULT_GATE: dict[str, Any] = {"enabled": True, "metric": "success", "threshold": 0.9}
"""The gate of a run folder whose manifest records none (runs made before the gate existed)."""

COMPETENCE_COLUMNS: tuple[str, ...] = (
    "agent", "algorithm", "train_seed", "nominal_success", "nominal_return", "competent",
    "train_steps", "metric", "threshold", "n_episodes",
)  # fmt: skip
"""Columns of ``tables/competence.csv``, in order."""

DID_NOT_LEARN = "did not learn the task"
"""How a report names a seed below the gate."""


def is_one_design(algorithm: str) -> bool:
    """Whether ``algorithm`` ignores the training seed (one design, evaluated once)."""
    entry = ALGORITHMS.get(str(algorithm))
    return bool(entry is not None and entry.deterministic_in_seed)


def gate_of(manifest: dict[str, Any]) -> dict[str, Any]:
    """The gate a run was made with: ``manifest["competence"]``, else the resolved spec's
    ``competence`` table, else :data:`DEFAULT_GATE`. A success gate without a threshold takes
    the default 0.9; a return gate without one is an error naming the field."""
    spec = manifest.get("spec") or {}
    recorded = dict(manifest.get("competence") or spec.get("competence") or {})
    gate = {**DEFAULT_GATE, "threshold": None, **recorded}
    if gate.get("threshold") is None:
        if gate["metric"] != "success":
            raise ValueError(
                "manifest.json: competence.threshold: required with metric = 'return' "
                "(the mean nominal return a competent seed reaches), got none"
            )
        gate["threshold"] = DEFAULT_GATE["threshold"]
    if gate["metric"] not in ("success", "return"):
        raise ValueError(
            f"manifest.json: competence.metric: expected 'success' or 'return', got "
            f"{gate['metric']!r}"
        )
    return {"enabled": bool(gate["enabled"]), "metric": gate["metric"],
            "threshold": float(gate["threshold"])}  # fmt: skip


def one_design(episodes: pd.DataFrame) -> pd.DataFrame:
    """``episodes`` with each deterministic agent reduced to its first training seed.

    Old run folders evaluated LQR and LQG once per seed: identical copies of one design, which
    would otherwise pass for independent seeds (REVIEW finding 4).
    """
    first = episodes.groupby("agent", sort=False)["train_seed"].transform("min")
    copy = episodes["algorithm"].map(is_one_design).astype(bool) & (episodes["train_seed"] != first)
    return episodes[~copy]


def competence_table(
    episodes: pd.DataFrame,
    gate: dict[str, Any],
    curves: pd.DataFrame | None = None,
    trained_steps: dict[tuple[str, int], int] | None = None,
) -> pd.DataFrame:
    """One row per agent and training seed (one per deterministic design, ``train_seed`` NA):
    its nominal success rate and mean return, whether it passes ``gate``, and the training
    steps it used (:func:`robustlab.study.competence.competence_table`), in the study file's
    agent order, with the gate's ``metric`` and ``threshold`` and ``_seed`` (the seed its rows
    carry, a design's too) for joining.

    ``episodes``: sweep-kind rows, deterministic copies already dropped (:func:`one_design`).
    An agent without nominal episodes cannot be judged and is an error.
    """
    from robustlab.study.competence import competence_table as judge

    nominal = episodes[episodes["condition"] == NOMINAL]
    order = list(dict.fromkeys(episodes["agent"].astype(str)))
    for agent in order:
        if not (nominal["agent"] == agent).any():
            raise ValueError(
                f"episodes.parquet: agent {agent!r} has no nominal episodes, so the competence "
                "gate cannot judge it; evaluate with eval.nominal = true"
            )
    table = judge(nominal, gate, curves=curves, trained_steps=trained_steps).rename(
        columns={"episodes": "n_episodes"}
    )
    first = nominal.groupby("agent")["train_seed"].min()
    table["_seed"] = table["train_seed"].fillna(table["agent"].map(first)).astype("int64")
    table = table.assign(metric=gate["metric"], threshold=float(gate["threshold"]))
    rank = {agent: i for i, agent in enumerate(order)}
    table = table.sort_values(["agent", "_seed"], key=lambda c: c.map(rank) if c.name == "agent"
                              else c, kind="stable")  # fmt: skip
    return table[[*COMPETENCE_COLUMNS, "_seed"]].reset_index(drop=True)


def competent_episodes(episodes: pd.DataFrame, competence: pd.DataFrame) -> pd.DataFrame:
    """The rows of the competent (agent, seed) pairs of ``competence`` only."""
    keep = competence.loc[competence["competent"], ["agent", "_seed"]]
    keys = pd.MultiIndex.from_frame(keep.rename(columns={"_seed": "train_seed"}))
    mine = pd.MultiIndex.from_frame(episodes[["agent", "train_seed"]].astype({"agent": str}))
    return episodes[mine.isin(keys)]


def not_competent_agents(competence: pd.DataFrame) -> list[str]:
    """Agents with no competent seed, in order: named in the summary, never ranked."""
    ok = competence.groupby("agent", sort=False)["competent"].any()
    return [str(a) for a, v in ok.items() if not v]


def public(competence: pd.DataFrame) -> pd.DataFrame:
    """The table as ``tables/competence.csv`` holds it."""
    return competence[list(COMPETENCE_COLUMNS)]
