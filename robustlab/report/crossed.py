"""The report's crossed sweeps: sweeps whose ``space`` crosses several perturbations' factors.

A crossed condition's factors come from ``conditions.parquet`` (joined on ``condition_id``).
Per agent and condition: the success rate and mean return over competent seeds' episodes
(``tables/crossed_<sweep>.csv``); per pair of factors, one heatmap per agent, each cell the
mean over the other factors' levels (so every pair of a three-factor sweep is drawn).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from pathlib import Path

import pandas as pd
import seaborn as sns
from matplotlib.figure import Figure

from robustlab.report.render import Section, Table
from robustlab.results import CONDITION_COLUMNS, SWEEP

TABLE = "conditions.parquet"
"""The run folder's table this module reads."""


def crossed_names(sweeps: Sequence[Mapping]) -> list[str]:
    """Names of the crossed sweeps (those with a ``space``) among a resolved spec's sweeps."""
    return [str(s["name"]) for s in sweeps if s.get("space")]


def read_conditions(run_dir: str | Path) -> pd.DataFrame:
    """``conditions.parquet`` of a run folder, typed; empty where it is not written."""
    path = Path(run_dir) / TABLE
    if not path.exists():
        return pd.DataFrame({c: pd.Series(dtype=t) for c, t in CONDITION_COLUMNS.items()})
    frame = pd.read_parquet(path)
    missing = [c for c in CONDITION_COLUMNS if c not in frame.columns]
    if missing:
        raise ValueError(f"{path}: lacks columns {missing}")
    return frame.astype(CONDITION_COLUMNS)


def factor_labels(conditions: pd.DataFrame, name: str) -> list[str]:
    """The factors of crossed sweep ``name`` as ``<perturbation>.<factor>``, in space order."""
    rows = conditions[(conditions["condition"] == name) & (conditions["kind"] == SWEEP)]
    rows = rows.drop_duplicates("position").sort_values("position")
    return [f"{p}.{f}" for p, f in zip(rows["perturbation"], rows["factor"], strict=True)]


def crossed_cells(episodes: pd.DataFrame, conditions: pd.DataFrame, name: str) -> pd.DataFrame:
    """Per agent and condition of crossed sweep ``name``: one column per factor (its value),
    ``success_rate`` and ``mean_return`` over the episodes given (a report passes competent
    seeds only), ``n_seeds`` and ``n_episodes``. Rows by agent, then the factors' values."""
    labels = factor_labels(conditions, name)
    rows = conditions[(conditions["condition"] == name) & (conditions["kind"] == SWEEP)]
    wide = rows.assign(label=rows["perturbation"] + "." + rows["factor"]).pivot(
        index="condition_id", columns="label", values="value"
    )[labels]
    mine = episodes[(episodes["condition"] == name) & (episodes["kind"] == SWEEP)]
    if mine.empty or not labels:
        return pd.DataFrame(columns=["agent", *labels, "success_rate", "mean_return"])
    grouped = mine.groupby(["agent", "condition_id"], sort=False)
    cells = grouped.agg(
        success_rate=("success", "mean"),
        mean_return=("return", "mean"),
        n_seeds=("train_seed", "nunique"),
        n_episodes=("episode", "size"),
    ).reset_index()
    cells = cells.join(wide, on="condition_id")
    cells["success_rate"] = cells["success_rate"].astype(float)
    order = ["agent", *labels]
    columns = [*order, "success_rate", "mean_return", "n_seeds", "n_episodes"]
    return cells.sort_values(order, kind="stable")[columns].reset_index(drop=True)


def pair_heatmap_figure(
    cells: pd.DataFrame, name: str, first: str, second: str, value: str = "success_rate"
) -> Figure:
    """One heatmap of ``value`` per agent over factors ``first`` (x) and ``second`` (y) of a
    crossed sweep, each cell the mean over the other factors' levels; returns the figure."""
    from robustlab.report.figures import _new_figure

    agents = list(dict.fromkeys(cells["agent"]))
    vmax = 1.0 if value == "success_rate" else float(cells[value].max())
    others = [c for c in cells.columns[1:-4] if c not in (first, second)]
    with sns.axes_style("white"):
        fig, axes = _new_figure(ncols=len(agents), width=3.6, height=3.4)
        for ax, agent in zip(axes[0], agents, strict=True):
            grid = cells[cells["agent"] == agent].pivot_table(
                index=second, columns=first, values=value, aggfunc="mean"
            )
            sns.heatmap(
                grid.sort_index(ascending=False), ax=ax, annot=True, fmt=".0f" if vmax > 5 else
                ".2f", vmin=0, vmax=vmax, cmap="viridis", cbar=ax is axes[0, -1],
                annot_kws={"fontsize": 8},
            )  # fmt: skip
            ax.set(title=agent, xlabel=first, ylabel=second)
        over = f", mean over {', '.join(others)}" if others else ""
        fig.suptitle(f"{name}: {value.replace('_', ' ')}\n{over.lstrip(', ')}", fontsize=9)
    return fig


def crossed_sections(w, run_dir, episodes: pd.DataFrame, sweeps: Sequence[Mapping]) -> list:
    """One report section per crossed sweep: a heatmap of the success rate for every pair of
    its factors and the per-condition table (``tables/crossed_<sweep>.csv``), written through
    the report's writer ``w``. ``episodes``: the competent seeds' rows."""
    names = crossed_names(sweeps)
    if not names:
        return []
    conditions = read_conditions(run_dir)
    out = []
    for name in names:
        cells = crossed_cells(episodes, conditions, name)
        if cells.empty:
            continue
        labels = factor_labels(conditions, name)
        count = len(cells) // cells["agent"].nunique()
        sec = Section(
            f"Crossed sweep: {name}",
            [
                f"Every combination of {', '.join(labels)} ({count} conditions), over "
                "competent seeds; each heatmap shows one pair of factors, a "
                "cell the mean over the other factors' levels. Crossed sweeps enter no "
                "robustness curve, area table or breaking point."
            ],
            anchor=f"crossed-{name}",
        )
        for first, second in itertools.combinations(labels, 2):
            sec.figures.append(
                w.figure(
                    pair_heatmap_figure(cells, name, first, second),
                    f"crossed_{name}_{first}_{second}".replace(".", "-"),
                    f"{name}: success rate over {first} × {second} per agent (competent seeds).",
                )
            )
        shown = cells.copy()
        for label in labels:
            shown[label] = shown[label].map(lambda v: f"{v:g}")
        shown["success_rate"] = shown["success_rate"].map(lambda v: f"{v:.0%}")
        shown["mean_return"] = shown["mean_return"].map(lambda v: f"{v:.1f}")
        shown = shown.astype(str)
        sec.tables.append(
            Table(
                "Per condition",
                shown,
                "Success rate and mean return over the competent seeds' episodes.",
                w.csv(cells, f"crossed_{name}"),
                collapsed=True,
            )
        )
        out.append(sec)
    return out
