"""Budgets in one currency: every agent's training budget and use in environment steps.

A comparison of learned agents means little when one trained on 25 times the experience of
another (REVIEW finding 11). This module states each agent's budget as its study file sets it
and as an environment-step cap, the steps each seed used (read from its learning curve), which
settings the study changed from the algorithm's defaults, and the tuning effort the study file
states (an agent's ``tuning`` table: settings tried, and where they are recorded).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from robustlab.agents import ALGORITHMS
from robustlab.envs.registration import MAX_EPISODE_STEPS
from robustlab.report.intervals import fmt_value
from robustlab.study import spec

BUDGET_FIELDS = {"timesteps": "timesteps", "episode": "episodes"}
"""Learning-curve axis (:attr:`Algorithm.curve_axis`) -> the config field that sets the budget."""
NOT_TUNING = {"timesteps", "episodes", "stop_at"}
"""Config fields that set how long an agent trains, reported as its budget, not as tuning."""
TUNING_NOT_STATED = "tuning effort not stated in the study file"
"""What the report says of an agent that keeps its algorithm's default settings."""
AGENT_COMMON = spec.AGENT_COMMON
"""Agent-table keys that are not the algorithm's settings (an old manifest's flat tables)."""

COLUMNS = [
    "agent",
    "algorithm",
    "budget",
    "budget_steps",
    "n_seeds",
    "steps_min",
    "steps_median",
    "steps_max",
    "episodes_median",
    "changed_settings",
    "settings_tried",
    "tuning_record",
    "tuning",
]
"""The columns of ``tables/budgets.csv``, in order."""


def agent_settings(agent: Mapping[str, Any]) -> dict[str, Any]:
    """The algorithm's own fields of one agent table of a manifest's resolved spec.

    A resolved spec keeps them under ``settings``; an older manifest's tables hold them flat.
    """
    if "settings" in agent:
        return dict(agent.get("settings") or {})
    return {k: v for k, v in agent.items() if k not in AGENT_COMMON}


def _flatten(value: Any, prefix: str) -> dict[str, Any]:
    if isinstance(value, Mapping):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: value}


def changed_settings(algo: str, settings: Mapping[str, Any]) -> list[str]:
    """``"key = value"`` for every setting that differs from ``algo``'s defaults.

    Nested tables are compared key by key (``hyperparams.n_steps = 64``); the budget fields
    (:data:`NOT_TUNING`) are left out. An algorithm robustlab does not know, or settings that do
    not validate, give the settings as written.
    """
    entry = ALGORITHMS.get(algo)
    if entry is not None and entry.external:
        return []  # where the policy comes from (a file, an entry point) is not tuning
    try:
        ours = entry.make_config(dict(settings)).model_dump(mode="json")
        default = entry.make_config({}).model_dump(mode="json")
    except (AttributeError, ValueError, TypeError):
        ours, default = dict(settings), {}
    mine, base = _flatten(ours, ""), _flatten(default, "")
    out = []
    for key, value in mine.items():
        if key.split(".")[0] in NOT_TUNING:
            continue
        if key not in base or base[key] != value:
            out.append(f"{key} = {value}")
    out += [
        f"{key} removed" for key in base if key not in mine and key.split(".")[0] not in NOT_TUNING
    ]
    return out


def budget_of(
    algo: str, settings: Mapping[str, Any], max_episode_steps: int = MAX_EPISODE_STEPS
) -> tuple[str, float]:
    """``(as the study sets it, environment-step cap)`` of one agent.

    A budget in ``timesteps`` is its own cap; a budget in ``episodes`` is capped at ``episodes ×
    max_episode_steps`` (every episode reaching the time limit); an agent that learns nothing
    (a classical design) has 0; an unknown algorithm, NaN.
    """
    entry = ALGORITHMS.get(algo)
    if entry is None:
        return "unknown algorithm", float("nan")
    if entry.external:
        return "trained elsewhere: its environment steps are not known here", float("nan")
    if entry.curve_axis is None:
        return "designed on the model: no environment steps", 0.0
    field = BUDGET_FIELDS[entry.curve_axis]
    config = entry.make_config(dict(settings))
    value = int(getattr(config, field))
    stop = " (stops early at stop_at)" if getattr(config, "stop_at", None) is not None else ""
    if field == "timesteps":
        return f"{value:,} steps{stop}", float(value)
    cap = value * int(max_episode_steps)
    return f"{value:,} episodes ≤ {cap:,} steps at {max_episode_steps} per episode{stop}", float(
        cap
    )


def steps_used(curves: pd.DataFrame) -> pd.Series:
    """Environment steps each seed used: the last ``timesteps`` of its curve (by episode)."""
    if curves.empty:
        return pd.Series(dtype=float)
    last = curves.sort_values("episode").groupby("train_seed")["timesteps"].last()
    return last.astype(float)


def has_steps_axis(curves: pd.DataFrame) -> bool:
    """Whether every seed's curve counts environment steps (non-decreasing, ending above 0)."""
    if curves.empty:
        return False
    for _, one in curves.sort_values("episode").groupby(["agent", "train_seed"]):
        steps = one["timesteps"].to_numpy(dtype=float)
        if not np.isfinite(steps).all() or steps[-1] <= 0 or (np.diff(steps) < 0).any():
            return False
    return True


def budget_table(
    curves: pd.DataFrame,
    agents: Sequence[Mapping[str, Any]],
    study_env: Mapping[str, Any] | None = None,
    trained_steps: Mapping[tuple[str, int], int] | None = None,
) -> pd.DataFrame:
    """One row per declared agent: budget, step cap, steps used per seed, changed settings.

    ``curves``: the run's learning curves; ``agents``: the spec's agent tables; ``study_env``:
    the spec's ``env`` (an agent's own ``env`` wins) for the episode length that caps an episode
    budget. ``steps_*``: min, median and max over seeds of the steps trained, as training
    recorded them (``trained_steps``: (agent, seed) -> steps) where it did, else
    :func:`steps_used` (NaN without a
    curve); ``tuning``: :data:`TUNING_NOT_STATED`, or the settings changed from the defaults.
    """
    rows = []
    for agent in agents:
        name, algo = str(agent["name"]), str(agent.get("algo", ""))
        settings = agent_settings(agent)
        env = dict(agent.get("env") or study_env or {})
        steps_cap = int(env.get("max_episode_steps") or MAX_EPISODE_STEPS)
        budget, cap = budget_of(algo, settings, steps_cap)
        mine = curves[curves["agent"] == name] if not curves.empty else curves
        used = steps_used(mine)
        recorded = {s: v for (a, s), v in (trained_steps or {}).items() if a == name}
        if recorded:  # training's own count: exact where a rollout ends mid-episode
            used = pd.Series(recorded, dtype=float).sort_index()
        episodes = mine.groupby("train_seed").size() if not mine.empty else pd.Series(dtype=int)
        changed = changed_settings(algo, settings)
        stated = dict(agent.get("tuning") or {})
        tuning = tuning_text(stated, changed)
        rows.append(
            {
                "agent": name,
                "algorithm": algo,
                "budget": budget,
                "budget_steps": cap,
                "n_seeds": int(used.size),
                "steps_min": float(used.min()) if used.size else float("nan"),
                "steps_median": float(used.median()) if used.size else float("nan"),
                "steps_max": float(used.max()) if used.size else float("nan"),
                "episodes_median": float(episodes.median()) if episodes.size else float("nan"),
                "changed_settings": "; ".join(changed),
                "settings_tried": stated.get("settings_tried"),
                "tuning_record": stated.get("record", ""),
                "tuning": tuning,
            }
        )
    return pd.DataFrame(rows, columns=COLUMNS)


def tuning_text(stated: Mapping[str, Any], changed: Sequence[str]) -> str:
    """The budget table's ``tuning`` cell: the study file's statement (``settings_tried``,
    ``record``) if it makes one, else :data:`TUNING_NOT_STATED`; then the changed settings."""
    if stated.get("settings_tried"):
        n = int(stated["settings_tried"])
        text = f"{n} setting{'s' if n != 1 else ''} tried"
        text += f" (record: {stated['record']})" if stated.get("record") else ""
    else:
        text = TUNING_NOT_STATED
    if changed:
        text += "; settings changed from the defaults: " + ", ".join(changed)
    return text


def _is_learned(algo: str) -> bool:
    """True unless ``algo`` is a design the seed does not change (LQR, LQG)."""
    entry = ALGORITHMS.get(algo)
    return entry is None or not entry.deterministic_in_seed


def tuning_line(table: pd.DataFrame) -> str:
    """Whether the learned agents had equal tuning effort, as their study file states it.

    Equal effort can be claimed only when every learned agent states ``settings_tried`` and
    they all state the same number; otherwise the sentence says which agents differ or are
    silent. The designs (LQR, LQG) are left out: their seed does not change them.
    """
    learned = table[[_is_learned(str(a)) for a in table["algorithm"]]]
    if learned.empty:
        return ""
    tried = pd.to_numeric(learned["settings_tried"], errors="coerce")
    silent = list(learned.loc[tried.isna(), "agent"])
    counts = ", ".join(
        f"{agent} {int(n)}" for agent, n in zip(learned["agent"], tried, strict=True) if pd.notna(n)
    )
    if silent:
        text = "Equal tuning effort cannot be judged: the study file does not state it for " + (
            ", ".join(silent) + "."
        )
        return text + (f" Settings tried, where stated: {counts}." if counts else "")
    if tried.nunique() == 1:
        n = int(tried.iloc[0])
        return "Equal tuning effort, as the study file states it: " + (
            "no learned agent was tuned on this task (each keeps the one setting it was given)."
            if n == 1
            else f"every learned agent's settings were chosen from {n} settings tried on this task."
        )
    return (
        "Unequal tuning effort, as the study file states it (settings tried per agent: "
        f"{counts}): a difference between these agents may be one of tuning."
    )


def _steps(v: float) -> str:
    if not np.isfinite(v):
        return "n/a"
    return f"{v / 1e6:.2f}M" if v >= 1e6 else (f"{v / 1e3:.0f}k" if v >= 1e4 else f"{v:.0f}")


def budget_display(table: pd.DataFrame) -> pd.DataFrame:
    """The budget table as the report prints it."""
    used = [
        "n/a (no learning curve)"
        if not np.isfinite(r.steps_median)
        else (f"{_steps(r.steps_median)} (min {_steps(r.steps_min)}, max {_steps(r.steps_max)})")
        for r in table.itertuples()
    ]
    return pd.DataFrame(
        {
            "agent": table["agent"],
            "budget (study file)": table["budget"],
            "step cap": [_steps(v) for v in table["budget_steps"]],
            "env steps used: median over seeds": used,
            "n seeds": table["n_seeds"],
            "tuning": table["tuning"],
        }
    )


def budget_lines(table: pd.DataFrame) -> list[str]:
    """Sentences on the budgets: how far apart the learners' steps are, and tuning effort."""
    learned = table[table["steps_median"].notna() & (table["steps_median"] > 0)]
    out = []
    if len(learned) >= 2:
        lo = learned.loc[learned["steps_median"].idxmin()]
        hi = learned.loc[learned["steps_median"].idxmax()]
        ratio = hi["steps_median"] / lo["steps_median"]
        if ratio >= 1.5:
            out.append(
                f"Budgets differ: the learned agents used from {_steps(lo['steps_median'])} "
                f"({lo['agent']}) to {_steps(hi['steps_median'])} ({hi['agent']}) environment "
                f"steps (medians over seeds), {fmt_value(round(ratio, 1))}× apart; compare them "
                "on the common steps axis of the figure below."
            )
        else:
            out.append(
                "The learned agents used similar budgets: medians over seeds from "
                f"{_steps(lo['steps_median'])} to {_steps(hi['steps_median'])} environment steps."
            )
    stated = (
        "settings_tried" in table
        and pd.to_numeric(table["settings_tried"], errors="coerce").notna().any()
    )
    if stated:
        out.append(tuning_line(table))
        return out
    default = list(table.loc[table["changed_settings"] == "", "agent"])
    changed = table[table["changed_settings"] != ""]
    text = "Equal tuning effort cannot be judged: the study file does not state it."
    if default:
        text += f" Agents on their algorithm's default settings: {', '.join(default)}."
    if not changed.empty:
        text += " Agents with settings changed from the defaults: " + "; ".join(
            f"{r.agent} ({r.changed_settings.replace('; ', ', ')})" for r in changed.itertuples()
        )
        text += "."
    out.append(text)
    return out
