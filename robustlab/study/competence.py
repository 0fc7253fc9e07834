"""The competence gate (DESIGN decision 8): which policies solve the nominal task.

A study's ``[competence]`` says what solving means (the nominal success rate, or the mean
nominal return, at or above a threshold). These pure functions read it off the nominal
evaluation episodes; the runner warns about the policies below the gate and the report shows
them apart, never ranked. A deterministic design (LQR, LQG) is one policy: one row, with an
empty ``train_seed``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import pandas as pd

from robustlab.results import NOMINAL, SWEEP

COMPETENCE_COLUMNS: dict[str, str] = {
    "agent": "string",
    "algorithm": "string",
    "train_seed": "Int64",  # <NA> for a deterministic design (one design, one row)
    "episodes": "int64",  # nominal evaluation episodes the row is computed from
    "nominal_success": "float64",  # share of nominal episodes that succeed (NaN: none defined)
    "nominal_return": "float64",  # mean nominal return
    "competent": "bool",  # the gate's metric >= its threshold
    "train_steps": "Int64",  # env steps trained (the curve's last ``timesteps``; <NA>: none)
}
"""Column name -> dtype of :func:`competence_table` (``tables/competence.csv``)."""


class CompetenceWarning(UserWarning):
    """Some policies fall below the study's competence gate on the nominal task."""


def _gate(gate: Any) -> tuple[bool, str, float]:
    """``(enabled, metric, threshold)`` of a :class:`CompetenceSpec` or its manifest dict."""
    if isinstance(gate, Mapping):
        enabled, metric, threshold = gate.get("enabled", True), gate["metric"], gate["threshold"]
    else:
        enabled, metric, threshold = gate.enabled, gate.metric, gate.threshold
    if metric not in ("success", "return"):
        raise ValueError(f"competence metric: expected 'success' or 'return', got {metric!r}")
    if threshold is None:
        raise ValueError("competence threshold: expected a number, got None")
    return bool(enabled), str(metric), float(threshold)


def undefined_metric(metric: str, env: Any) -> str | None:
    """Why ``metric`` ("success" or "return") cannot judge episodes of ``env`` (a study's env
    spec), or None where it can: every env defines a return; only some define success."""
    if metric != "success":
        return None
    from robustlab.study.environments import success_rule

    if success_rule(env) is not None:
        return None
    return (
        f"{env.id!r} defines no success; declare one in the env table "
        "(success = { return_at_least = ... } or { reached_truncation = true }), or give "
        'metric = "return" with a threshold in return units'
    )


def gate_metric(gate: Any, success: float, mean_return: float) -> float:
    """The gate's metric of a policy: its nominal success rate or its mean nominal return."""
    _, metric, _ = _gate(gate)
    return success if metric == "success" else mean_return


def passes_gate(gate: Any, success: float, mean_return: float) -> bool:
    """Whether a policy with this nominal success rate and mean return is competent (always,
    where the gate is off)."""
    enabled, _, threshold = _gate(gate)
    return (not enabled) or gate_metric(gate, success, mean_return) >= threshold


def _one_design(algorithm: str, algorithms: Mapping[str, Any] | None) -> bool:
    if algorithms is None:
        from robustlab.agents import ALGORITHMS

        algorithms = ALGORITHMS
    entry = algorithms.get(algorithm)
    if isinstance(entry, bool):
        return entry
    return bool(getattr(entry, "deterministic_in_seed", False))


def competence_table(
    episodes: pd.DataFrame,
    gate: Any,
    algorithms: Mapping[str, Any] | None = None,
    curves: pd.DataFrame | None = None,
    trained_steps: Mapping[tuple[str, int], int] | None = None,
) -> pd.DataFrame:
    """One row per policy (agent × training seed; one per deterministic design) with its
    nominal success rate, nominal mean return, whether it passes ``gate``, and its training
    budget used.

    ``episodes``: rows of ``episodes.parquet`` (the nominal sweep rows are used; a table
    without ``kind`` counts as sweeps). ``gate``: the study's :class:`CompetenceSpec` or the
    manifest's ``competence`` dict (``metric``, ``threshold``, ``enabled``; a disabled gate
    marks every policy competent). ``algorithms``: algorithm name -> registry entry (or a bool,
    "one design"), default :data:`robustlab.agents.ALGORITHMS`. ``curves``: rows of
    ``curves.parquet``; ``train_steps`` is ``trained_steps[(agent, seed)]`` where given (what
    training recorded), else each seed's last curve ``timesteps`` (<NA> without one, e.g. LQR).
    Columns: :data:`COMPETENCE_COLUMNS`, ordered by agent then seed.
    """
    _gate(gate)  # a malformed gate is an error even for an empty table
    rows = episodes[episodes["condition"] == NOMINAL]
    if "kind" in rows.columns:
        rows = rows[rows["kind"] == SWEEP]
    steps: dict[tuple[str, int], int] = {}
    if curves is not None and len(curves):
        last = curves.sort_values("timesteps").groupby(["agent", "train_seed"])["timesteps"]
        steps = {(str(a), int(s)): int(v) for (a, s), v in last.last().items()}
    steps.update(trained_steps or {})
    out = []
    for (agent, seed), group in rows.groupby(["agent", "train_seed"], sort=True):
        algorithm = str(group["algorithm"].iloc[0])
        success = float(group["success"].astype(float).mean())
        mean_return = float(group["return"].mean())
        one = _one_design(algorithm, algorithms)
        out.append(
            {
                "agent": agent,
                "algorithm": algorithm,
                "train_seed": pd.NA if one else int(seed),
                "episodes": len(group),
                "nominal_success": success,
                "nominal_return": mean_return,
                "competent": passes_gate(gate, success, mean_return),
                "train_steps": steps.get((str(agent), int(seed)), pd.NA),
            }
        )
    frame = pd.DataFrame(out, columns=list(COMPETENCE_COLUMNS))
    return frame.astype(COMPETENCE_COLUMNS).reset_index(drop=True)


def below_gate(
    episodes: pd.DataFrame, gate: Any, algorithms: Mapping[str, Any] | None = None
) -> list[dict[str, Any]]:
    """The policies of ``episodes`` that fail ``gate``: ``agent``, ``train_seed`` (None for a
    deterministic design) and ``value`` (the gate's metric), in table order."""
    _, metric, _ = _gate(gate)
    table = competence_table(episodes, gate, algorithms)
    column = "nominal_success" if metric == "success" else "nominal_return"
    return [
        {
            "agent": str(r["agent"]),
            "train_seed": None if pd.isna(r["train_seed"]) else int(r["train_seed"]),
            "value": float(r[column]),
        }
        for r in table[~table["competent"]].to_dict("records")
    ]
