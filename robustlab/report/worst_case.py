"""The report's worst cases and distances to failure, from ``worst_cases.parquet``.

Per agent, seed, worst case and method: the worst condition found (one column per factor) and
the normalised distance to failure with the factors that carry it (``tables/worst_case.csv``);
the agents' distances compared over competent seeds with :func:`~robustlab.report.intervals.
seed_interval` (``tables/worst_case_distance.csv``); and, per worst case and agent, the
evaluated conditions in pairwise panels coloured by the metric.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from robustlab.report.intervals import fmt_value, seed_interval
from robustlab.report.render import Section, Table
from robustlab.results import WORST_CASE_RESULT_COLUMNS

TABLE = "worst_cases.parquet"
"""The run folder's table this module reads."""

CSV_COLUMNS = (
    "agent", "worst_case", "train_seed", "method", "distance", "worst_metric",
    "distance_status", "carried_by", "beats_random", "beats_random_worst", "nominal_metric",
    "metric", "threshold", "budget", "n_evaluated", "competent",
)  # fmt: skip
"""The first columns of ``tables/worst_case.csv``; ``worst <factor>`` columns (the worst
condition) and ``nearest <factor>`` columns (the nearest breaking one) follow."""


def read_worst_cases(run_dir) -> pd.DataFrame:
    """``worst_cases.parquet`` of a run folder, typed; empty where the study has none."""
    from pathlib import Path

    path = Path(run_dir) / TABLE
    if not path.exists():
        return pd.DataFrame(columns=list(WORST_CASE_RESULT_COLUMNS))
    frame = pd.read_parquet(path)
    missing = [c for c in WORST_CASE_RESULT_COLUMNS if c not in frame.columns]
    if missing:
        raise ValueError(f"{path}: lacks columns {missing}")
    return frame.astype(WORST_CASE_RESULT_COLUMNS)


def worst_case_table(results: pd.DataFrame, judged: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per agent, seed, worst case and method: :data:`CSV_COLUMNS`, then one
    ``worst <factor>`` and one ``nearest <factor>`` column per factor. ``competent`` is from
    ``judged`` (the competence table: ``agent``, ``_seed``, ``competent``; all True without)."""
    if results.empty:
        return pd.DataFrame(columns=list(CSV_COLUMNS))
    competent = _competent(judged)
    rows = []
    for r in results.to_dict("records"):
        row = {c: r.get(c) for c in CSV_COLUMNS if c != "competent"}
        row["competent"] = competent.get((r["agent"], int(r["design_seed"])), True)
        worst, nearest = json.loads(r["worst"]), json.loads(r["nearest"])
        for factor in json.loads(r["factors"]):
            row[f"worst {factor}"] = worst.get(factor, math.nan)
        for factor in json.loads(r["factors"]):
            row[f"nearest {factor}"] = nearest.get(factor, math.nan)
        rows.append(row)
    return pd.DataFrame(rows)


def _competent(judged: pd.DataFrame | None) -> dict[tuple[str, int], bool]:
    if judged is None or judged.empty:
        return {}
    return {
        (a, int(s)): bool(c)
        for a, s, c in zip(judged["agent"], judged["_seed"], judged["competent"], strict=True)
    }


def distance_comparison(table: pd.DataFrame, seed: int, reps: int) -> pd.DataFrame:
    """Per worst case, method and agent: the distance to failure over competent seeds, the
    mean with :func:`seed_interval` (a label such as one design's single value where an
    interval cannot be had), the median and how many seeds broke at all. A seed that never
    broke inside the box counts as ``> 1`` (beyond the box) and is reported, not averaged."""
    if table.empty:
        return pd.DataFrame()
    rng = np.random.default_rng(seed)
    rows = []
    good = table[table["competent"]]
    for (case, method, agent), group in good.groupby(["worst_case", "method", "agent"], sort=False):
        d = group["distance"].to_numpy(dtype=float)
        broke = d[np.isfinite(d)]
        interval: dict[str, Any] = (
            seed_interval(broke.reshape(-1, 1), rng, reps=reps, fmt=fmt_value)
            if broke.size
            else {"text": "—", "low": math.nan, "high": math.nan}
        )
        rows.append(
            {
                "worst_case": case,
                "method": method,
                "agent": agent,
                "n_seeds": len(group),
                "n_broke": int(broke.size),
                "mean_distance": float(broke.mean()) if broke.size else math.nan,
                "median_distance": float(np.median(broke)) if broke.size else math.nan,
                "low": interval.get("low", math.nan),
                "high": interval.get("high", math.nan),
                "interval": interval["text"],
                "mean_worst_metric": float(group["worst_metric"].mean()),
                "beats_random": _share(group["beats_random"]),
            }
        )
    return pd.DataFrame(rows)


def _share(column: pd.Series) -> str:
    """``"yes 3 / tie 1 / no 0"`` of a method's seeds against the random search; ``""`` for
    the random rows themselves."""
    values = [v for v in column.astype(str) if v]
    if not values:
        return ""
    return " / ".join(f"{k} {values.count(k)}" for k in ("yes", "tie", "no"))


def candidates_figure(results: pd.DataFrame, case: str, agent: str) -> Figure:
    """Every evaluated condition of one worst case and agent (all seeds, all methods) in
    pairwise panels of its factors, coloured by the metric; the worst condition of each seed
    and method is ringed, its nearest breaking condition marked ×."""
    rows = results[(results["worst_case"] == case) & (results["agent"] == agent)]
    factors = json.loads(rows["factors"].iloc[0])
    points, metrics = [], []
    for r in rows.to_dict("records"):
        for values, m in json.loads(r["candidates"]):
            points.append(values)
            metrics.append(m)
    x = np.asarray(points, dtype=float)
    y = np.asarray(metrics, dtype=float)
    k = len(factors)
    pairs = [(i, j) for i in range(k) for j in range(i + 1, k)] or [(0, None)]
    n = len(pairs)
    cols = min(3, n)
    grid = math.ceil(n / cols)
    figure = Figure(figsize=(4.2 * cols + 0.8, 3.6 * grid), layout="constrained")
    axes = figure.subplots(grid, cols, squeeze=False)
    metric = str(rows["metric"].iloc[0])
    threshold = float(rows["threshold"].iloc[0])
    order = np.argsort(-y)  # lowest metric drawn last, on top
    scatter = None
    for ax, (i, j) in zip(axes.flat, pairs, strict=False):
        yi = x[order, j] if j is not None else y[order]
        scatter = ax.scatter(
            x[order, i], yi, c=y[order], cmap="viridis", s=14, vmin=np.nanmin(y), vmax=np.nanmax(y)
        )
        for r in rows.to_dict("records"):
            worst, nearest = json.loads(r["worst"]), json.loads(r["nearest"])
            if j is not None:
                ax.scatter(
                    worst[factors[i]], worst[factors[j]], s=70, facecolors="none", edgecolors="red"
                )
                if nearest:
                    ax.scatter(nearest[factors[i]], nearest[factors[j]], s=50, marker="x", c="k")
        ax.set_xlabel(factors[i])
        ax.set_ylabel(factors[j] if j is not None else metric)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    if scatter is not None:
        bar = figure.colorbar(scatter, ax=axes, shrink=0.8)
        bar.set_label(f"{metric} (breaks below {threshold:g})")
    figure.suptitle(f"{case}: {agent}, every evaluated condition")
    return figure


def worst_case_section(w, run_dir, judged: pd.DataFrame, reps: int, seed: int) -> Section | None:
    """The report's "Worst case and distance to failure" section (None without worst cases):
    writes ``tables/worst_case.csv``, ``tables/worst_case_distance.csv`` and one figure per
    worst case and agent through the report's writer ``w``."""
    results = read_worst_cases(run_dir)
    if results.empty:
        return None
    table = worst_case_table(results, judged)
    comparison = distance_comparison(table, seed, reps)
    sec = Section(
        "Worst case and distance to failure",
        [
            "Per policy, the worst condition found in each worst case's box (lowest metric) and "
            "the distance to failure: the smallest normalised perturbation that breaks the "
            "policy (each factor's distance from nominal over the distance from nominal to the "
            "range's end on that side; Euclidean norm; 1 is a box edge). 'carried by' names "
            "the factors holding at least 10% of the squared distance. A random search with "
            "the same budget runs beside the method; 'beats random' counts seeds where the "
            "method found a smaller distance (yes), the same (tie) or a larger one (no). A "
            "distance is an upper bound: the nearest breaking condition the search evaluated.",
        ],
        anchor="worst-case",
    )
    for (case, agent), _ in results.groupby(["worst_case", "agent"], sort=False):
        sec.figures.append(
            w.figure(
                candidates_figure(results, case, agent),
                f"worst_case_{case}_{agent}",
                f"{case}, {agent}: every evaluated condition (all seeds and methods) in pairwise "
                "panels, coloured by the metric; red rings: each search's worst condition; "
                "×: its nearest breaking condition.",
            )
        )
    if not comparison.empty:
        shown = comparison[
            ["worst_case", "method", "agent", "n_seeds", "n_broke", "interval",
             "median_distance", "mean_worst_metric", "beats_random"]
        ].copy()  # fmt: skip
        shown["median_distance"] = shown["median_distance"].map(_fmt)
        shown["mean_worst_metric"] = shown["mean_worst_metric"].map(_fmt)
        sec.tables.append(
            Table(
                "Distance to failure by agent",
                shown.astype(str),
                "Competent seeds only; interval: mean over the seeds that broke inside the box "
                "with its interval over seeds (a label where there are too few seeds); n_broke: "
                "seeds with a breaking condition in the box.",
                w.csv(comparison, "worst_case_distance"),
            )
        )
    display = table.copy()
    for column in display.columns:
        if display[column].dtype.kind == "f":
            display[column] = display[column].map(_fmt)
    sec.tables.append(
        Table(
            "Per seed",
            display.astype(str),
            "One row per agent, seed, worst case and method; worst: the worst condition, "
            "nearest: the nearest breaking one.",
            w.csv(table, "worst_case"),
            collapsed=True,
        )
    )
    return sec


def _fmt(value: Any) -> str:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return str(value)
    return "—" if math.isnan(v) else fmt_value(v)


def worst_case_findings(run_dir, judged: pd.DataFrame, reps: int, seed: int) -> list[str]:
    """Per worst case and method other than random: each agent's distance to failure over its
    competent seeds (mean with its interval, or a label), and whether the method beat random."""
    results = read_worst_cases(run_dir)
    if results.empty:
        return []
    comparison = distance_comparison(worst_case_table(results, judged), seed, reps)
    if comparison.empty:
        return []
    out = []
    for (case, method), rows in comparison.groupby(["worst_case", "method"], sort=False):
        if method == "random":
            continue
        rows = rows.sort_values("mean_distance", ascending=False, kind="stable")
        parts = []
        for _, r in rows.iterrows():
            beat = str(r["beats_random"]).split(" / ")[0].removeprefix("yes ")
            if int(r["n_seeds"]) == 1:
                broke = "broke in the box" if int(r["n_broke"]) else "held in the whole box"
                parts.append(
                    f"{r['agent']} {_fmt(r['mean_distance'])} (one design, {broke}; {method} "
                    f"{'beat' if beat == '1' else 'did not beat'} random)"
                )
            else:
                parts.append(
                    f"{r['agent']} {r['interval']} (mean over seeds; {int(r['n_broke'])} of "
                    f"{int(r['n_seeds'])} seeds broke in the box; {method} beat random on {beat})"
                )
        out.append(
            f"Distance to failure in {case} ({method}; 1 is the box's edge, larger is more "
            "robust): " + "; ".join(parts) + "."
        )
    return out
