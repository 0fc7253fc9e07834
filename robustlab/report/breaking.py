"""Breaking points as brackets in the report: per seed from grid sweeps and from searches.

Every breaking point a report prints is a pair of evaluated levels, the last that holds and the
first that breaks, per agent, training seed and side of nominal (:func:`robustlab.search.
bracket_levels`), aggregated over competent seeds with :func:`robustlab.search.
aggregate_brackets`. Nothing is interpolated (DESIGN decision 10).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from robustlab.results import NOMINAL, SEARCH
from robustlab.search import aggregate_brackets, bracket_levels, format_bracket, format_levels
from robustlab.study.errors import StudyError
from robustlab.study.searches import factor_nominal

SWEEP_THRESHOLD = 0.5
"""A grid sweep's level holds when its per-seed success rate is at least this."""

BREAKING_COLUMNS: tuple[str, ...] = (
    "agent", "algorithm", "search", "source", "side", "train_seed", "nominal", "holds", "breaks",
    "status", "holds_again", "probes", "n_episodes", "metric", "threshold", "competent",
)  # fmt: skip
"""Columns of ``tables/breaking_points.csv``; ``search`` names the sweep or the search and
``source`` says which (``"sweep"`` | ``"search"``); ``probes``: levels evaluated on the side's
way out of nominal (nominal included); ``n_episodes``: episodes per evaluated level."""


def sweep_nominal(sweep: dict[str, Any], levels: list[float], categorical: bool) -> float | None:
    """The level of ``sweep`` that leaves the plant as it is, from the perturbation's identity:
    0 for noise, delay and pushes, 1.0 for relative plant factors; level 0 of a profile sweep.

    A sweep whose perturbation the registry does not know (an old run) falls back to 0 or 1.0
    when that level was swept; None when no nominal level can be named (no bracket then), as
    for saturation, whose ``force_limit`` leaves the env as it is only at infinity.
    """
    if categorical:
        return 0.0
    try:
        return factor_nominal(
            str(sweep.get("perturbation", "")),
            str(sweep.get("factor", "")),
            dict(sweep.get("arguments") or {}),
        )
    except StudyError:  # a known perturbation with no identity level (saturation's limit)
        return None
    except (KeyError, ValueError, TypeError):
        for candidate in (0.0, 1.0):
            if any(math.isclose(float(v), candidate) for v in levels):
                return candidate
        return None


def sweep_brackets(
    episodes: pd.DataFrame,
    sweeps: list[dict[str, Any]],
    level_labels: dict[str, dict[str, str]] | None = None,
) -> pd.DataFrame:
    """Per-seed brackets of every one-factor sweep (columns :data:`BREAKING_COLUMNS` less
    ``competent``). ``episodes``: sweep-kind rows of the seeds to bracket; ``sweeps``: the
    one-factor sweeps (``name, perturbation, factor, levels``). The nominal condition's rows
    stand at the nominal level where the sweep did not evaluate it."""
    level_labels = level_labels or {}
    out = []
    for sweep in sweeps:
        name = sweep["name"]
        rows = episodes[episodes["condition"] == name]
        if rows.empty:
            continue
        levels = [float(v) for v in sweep["levels"]]
        nominal = sweep_nominal(sweep, levels, name in level_labels)
        if nominal is None:
            continue
        per_seed = rows.groupby(["agent", "train_seed", "level"], sort=False)["success"].mean()
        frame = per_seed.rename("value").reset_index()
        if not any(math.isclose(v, nominal) for v in levels):
            at_nominal = episodes[episodes["condition"] == NOMINAL]
            base = at_nominal.groupby(["agent", "train_seed"], sort=False)["success"].mean()
            base = base.rename("value").reset_index().assign(level=nominal)
            base = base.merge(frame[["agent", "train_seed"]].drop_duplicates())
            frame = pd.concat([base, frame], ignore_index=True)
        integer = all(float(v).is_integer() for v in frame["level"])
        if integer:
            frame["level"] = frame["level"].round().astype("int64")
        table = bracket_levels(
            frame, nominal=int(nominal) if integer else nominal, threshold=SWEEP_THRESHOLD
        )
        probes = frame.groupby(["agent", "train_seed"], sort=False).size().rename("probes")
        table = table.join(probes, on=["agent", "train_seed"])
        per_level = rows.groupby(["agent", "train_seed", "level"]).size()
        table = table.join(
            per_level.groupby(["agent", "train_seed"]).min().rename("n_episodes"),
            on=["agent", "train_seed"],
        )
        algos = rows.groupby("agent")["algorithm"].first()
        table["algorithm"] = table["agent"].map(algos)
        table = table.assign(
            search=name, source="sweep", nominal=nominal, metric="success",
            threshold=SWEEP_THRESHOLD,
        )  # fmt: skip
        for column in ("holds", "breaks", "holds_again"):
            table[column] = table[column].astype("float64")
        out.append(table)
    columns = [c for c in BREAKING_COLUMNS if c != "competent"]
    if not out:
        return pd.DataFrame(columns=columns)
    return pd.concat(out, ignore_index=True)[columns]


def search_brackets(searches: pd.DataFrame, episodes: pd.DataFrame | None = None) -> pd.DataFrame:
    """Rows of ``searches.parquet`` in the columns of :data:`BREAKING_COLUMNS` (less
    ``competent``); ``probes`` is the number of levels probed on the side; ``n_episodes`` the
    episodes per probe, from the search-kind rows of ``episodes`` (NA without them)."""
    columns = [c for c in BREAKING_COLUMNS if c != "competent"]
    if searches is None or searches.empty:
        return pd.DataFrame(columns=columns)
    frame = searches.copy()
    frame["n_episodes"] = pd.NA
    if episodes is not None and (episodes["kind"] == SEARCH).any():
        probes = episodes[episodes["kind"] == SEARCH]
        sizes = probes.groupby(["agent", "train_seed", "condition", "level"]).size()
        per_seed = sizes.groupby(["agent", "train_seed", "condition"]).min().rename("n_episodes")
        seeds = frame["design_seed"] if "design_seed" in frame else frame["train_seed"]
        keys = list(zip(frame["agent"], seeds, frame["search"], strict=True))
        frame["n_episodes"] = [per_seed.get(k, pd.NA) for k in keys]
    frame["probes"] = (
        frame["n_probes"]
        if "n_probes" in frame
        else frame["probes"].map(
            lambda text: len(json.loads(text)) if isinstance(text, str) else np.nan
        )
    )
    frame = frame.assign(source="search")
    if "fixed" in frame:  # a crossed search: one bracket per combination of held levels
        frame["search"] = [
            name if not fixed or fixed == "{}" else f"{name} @ {_held(fixed)}"
            for name, fixed in zip(frame["search"], frame["fixed"], strict=True)
        ]
    for column in ("holds_again", "nominal", "metric", "threshold", "algorithm"):
        if column not in frame:
            frame[column] = np.nan
    return frame[columns]


def _held(fixed: str) -> str:
    """A crossed search's held levels as ``obs_delay.steps = 2, sensor_noise.std = 0.05``."""
    return ", ".join(f"{label} = {value:g}" for label, value in json.loads(fixed).items())


def with_competence(brackets: pd.DataFrame, competence: pd.DataFrame) -> pd.DataFrame:
    """``brackets`` with a ``competent`` column from the competence table (a deterministic
    design's single row stands for its one seed, whatever seed its brackets carry)."""
    judged = competence.set_index(["agent", "_seed"])["competent"]
    one = competence[competence["train_seed"].isna()].set_index("agent")["competent"]
    seeds = pd.to_numeric(brackets["train_seed"], errors="coerce")
    keys = list(zip(brackets["agent"].astype(str), seeds, strict=True))
    flags = []
    for agent, seed in keys:
        if agent in one.index:
            flags.append(bool(one[agent]))
        else:
            flags.append(bool(judged.get((agent, int(seed)), False)) if pd.notna(seed) else False)
    seed_column = (
        brackets["train_seed"].astype("Int64").where(~brackets["agent"].astype(str).isin(one.index))
    )  # a deterministic design has no seed (as in competence.csv)
    out = brackets.assign(competent=flags, train_seed=seed_column.astype("Int64"))
    return out[list(BREAKING_COLUMNS)]


def median_brackets(brackets: pd.DataFrame) -> pd.DataFrame:
    """The median bracket over competent seeds per agent, sweep or search, and side."""
    mine = brackets[brackets["competent"]]
    if mine.empty:
        return pd.DataFrame()
    return aggregate_brackets(mine, by=["agent", "search", "side"])


def _level_names(values: list[float], labels: dict[str, str] | None) -> list[str]:
    if labels:
        return [
            labels.get(str(int(v)), f"{v:g}") if math.isfinite(v) and float(v).is_integer() else ""
            for v in values
        ]
    return format_levels(values)


def bracket_text(
    holds: float, breaks: float, labels: dict[str, str] | None = None, holds_again=math.nan
) -> str:
    """``"holds at 6, breaks at 7"`` (:func:`robustlab.search.format_bracket`); a profile
    sweep names its profiles (``"holds at easy, breaks at medium"``)."""
    h, b = (math.nan if pd.isna(x) else float(x) for x in (holds, breaks))
    if not labels:
        return format_bracket(h, b, math.nan if pd.isna(holds_again) else float(holds_again))
    h_s, b_s = _level_names([h, b], labels)
    if math.isnan(b):
        return f"holds at {h_s}, the last profile"
    if math.isnan(h):
        return f"breaks at {b_s}, the nominal level"
    return f"holds at {h_s}, breaks at {b_s}"


def median_text(row: pd.Series, labels: dict[str, str] | None = None) -> str:
    """One aggregated side in words: the median bracket over the competent seeds, with the
    number of seeds and, where they disagree, the seeds' range of ``breaks``."""
    if pd.isna(row["holds"]) and pd.isna(row["breaks"]):
        return "no level evaluated"
    text = bracket_text(row["holds"], row["breaks"], labels)
    n = int(row["n_seeds"])
    if n == 1:
        return text
    lo, hi = row["breaks_low"], row["breaks_high"]
    spread = ""
    if not (pd.isna(lo) and pd.isna(hi)) and not (pd.notna(lo) and pd.notna(hi) and lo == hi):
        ends = _level_names([math.nan if pd.isna(v) else float(v) for v in (lo, hi)], labels)
        ends = [e if e and e != "nan" else "beyond" for e in ends]
        spread = f"; breaks [{ends[0]}, {ends[1]}], {row['interval']}"
    return f"{text} (median of {n} seeds{spread})"


def median_display(medians: pd.DataFrame, labels: dict | None = None) -> pd.DataFrame:
    """The median brackets (:func:`median_brackets`) as the report prints them: one row per
    agent, sweep or search and side, the bracket in words with the seeds' interval."""
    columns = ["agent", "sweep or search", "side", "n seeds", "median bracket over competent seeds"]
    if medians is None or medians.empty:
        return pd.DataFrame(columns=columns)
    rows = []
    for _, row in medians.iterrows():
        search = str(row["search"])
        mine = (labels or {}).get(search.split(" @ ")[0])
        rows.append(
            [
                str(row["agent"]),
                search,
                "below nominal" if row["side"] == "low" else "above nominal",
                str(int(row["n_seeds"])),
                median_text(row, mine),
            ]
        )
    return pd.DataFrame(rows, columns=columns).sort_values(
        ["sweep or search", "side", "agent"], kind="stable"
    )


def search_findings(medians: pd.DataFrame, searches: Sequence[str]) -> list[str]:
    """One summary sentence per breaking-point search: each agent's median bracket over its
    competent seeds (:func:`median_text`), the most robust agent first, per side of nominal."""
    out = []
    if medians is None or medians.empty:
        return out
    for name in searches:
        mine = medians[medians["search"].astype(str) == name]
        for side, rows in mine.groupby("side", sort=True):
            rows = rows.assign(_key=rows["holds"].astype(float) * (1 if side == "high" else -1))
            rows = rows.sort_values("_key", ascending=False, kind="stable")
            parts = [f"{r['agent']} {median_text(r)}" for _, r in rows.iterrows()]
            where = (
                ""
                if len(mine["side"].unique()) == 1
                else (" above nominal" if side == "high" else " below nominal")
            )
            out.append(f"Search {name}{where}: " + "; ".join(parts) + ".")
    return out
