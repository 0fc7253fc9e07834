"""A reward-shaping ablation answered: behaviour against survival, each variant against its base.

An agent trained with ``reward`` shaping (the spec's ``agents[].reward``) is paired with the
unshaped agent of the same algorithm, seed by seed and episode by episode (common random
numbers), on what the shaping was meant to change: RMS cart position and pole angle, control
effort, and how episodes end, next to survival (nominal success). The summary line says whether
shaping removed the oscillation, computed from these pairs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
import seaborn as sns
from matplotlib.figure import Figure
from scipy import stats as sps

from robustlab.agents import is_classical
from robustlab.report import intervals as iv
from robustlab.report.competence import is_one_design
from robustlab.report.tables import agent_order, cell_rng
from robustlab.results import NOMINAL, SWEEP

SHAPING_METRICS: dict[str, tuple[str, str]] = {
    "success": ("nominal success", ""),
    "return": ("return", ""),
    "rms_x": ("RMS cart position", "m"),
    "rms_theta": ("RMS pole angle", "rad"),
    "effort": ("RMS force", "N"),
}
"""Metric column -> (what a report calls it, unit), in the order the shaping table lists them."""
EVERY_SEED = ("success",)
"""Metrics compared over every seed, competent or not: survival is what the competence gate
itself measures, so leaving the seeds that failed it out would hide what shaping cost."""
OSCILLATION = ("rms_x", "rms_theta")
"""The metrics that measure the oscillation about x = 0 that the lab report worried about."""

COLUMNS = [
    "variant", "baseline", "algorithm", "reward", "metric", "variant_mean", "baseline_mean",
    "diff", "diff_low", "diff_high", "diff_text", "diff_kind", "seed_diffs", "change",
    "n_seeds", "n_episodes", "variant_seeds", "variant_competent", "variant_failures",
    "baseline_failures",
]  # fmt: skip
"""The columns of ``tables/shaping.csv``."""


def shaping_pairs(agents: Sequence[Mapping[str, Any]]) -> list[tuple[str, str]]:
    """``(shaped variant, unshaped baseline)`` for every agent trained with ``reward`` shaping.

    The baseline is an agent of the same algorithm without shaping and with the same training
    perturbations and env; among several, the one whose other settings equal the variant's,
    else the first declared. A variant without such a baseline is left out.
    """

    def same_setup(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
        keys = ("algo", "train_perturbations", "env")
        return all((a.get(k) or None) == (b.get(k) or None) for k in keys)

    out = []
    for agent in agents:
        if not agent.get("reward"):
            continue
        bases = [b for b in agents if not b.get("reward") and same_setup(agent, b)]
        if not bases:
            continue
        equal = [b for b in bases if b.get("settings") == agent.get("settings")]
        out.append((str(agent["name"]), str((equal or bases)[0]["name"])))
    return out


def _rows(episodes: pd.DataFrame, condition: str, competent: set | None) -> pd.DataFrame:
    frame = episodes[episodes["condition"] == condition]
    if "kind" in frame.columns:
        frame = frame[frame["kind"] == SWEEP]
    if competent is not None:
        pairs = zip(frame["agent"].astype(str), frame["train_seed"].astype(int), strict=True)
        frame = frame[[p in competent for p in pairs]]
    return frame.assign(success=frame["success"].astype(float))


def _wide(rows: pd.DataFrame, metric: str) -> pd.DataFrame:
    return rows.pivot_table(
        index="train_seed", columns="episode", values=metric, aggfunc="mean", dropna=False
    )


def _failures(rows: pd.DataFrame) -> str:
    reasons = rows["failure"].replace("", "success").value_counts(normalize=True)
    return ", ".join(f"{k} {100 * v:.0f}%" for k, v in reasons.items())


def _change(res: Mapping[str, Any], seed_diffs: np.ndarray) -> str:
    """ "lower", "higher" or "no clear change" of a paired difference (variant - baseline)."""
    if res["kind"] == "interval":
        if res["high"] < 0:
            return "lower"
        if res["low"] > 0:
            return "higher"
        return "no clear change"
    if seed_diffs.size and (seed_diffs < 0).all():
        return "lower on every seed"
    if seed_diffs.size and (seed_diffs > 0).all():
        return "higher on every seed"
    return "no clear change"


def shaping_table(
    episodes: pd.DataFrame,
    agents: Sequence[Mapping[str, Any]],
    competent: set[tuple[str, int]] | None = None,
    condition: str = NOMINAL,
    seed: int = 0,
) -> pd.DataFrame:
    """Each shaped variant against its unshaped baseline (:func:`shaping_pairs`), per metric.

    ``episodes``: the run's rows; ``agents``: the spec's agent tables; ``competent``: the
    (agent, train_seed) pairs that pass the competence gate (None: every seed). Pairs are the
    training seeds both agents have (competent on both sides, except for the metrics of
    :data:`EVERY_SEED` and the failure reasons, over every seed) and, within a seed, the same
    common-random-numbers episodes; ``diff`` is the mean over seeds of the per-seed mean of
    (variant - baseline) over paired episodes, with :func:`intervals.seed_interval` on it (a
    t-interval over seeds, or a label such as the seeds' range below 5 seeds); ``change`` reads
    it: "lower"/"higher" when the interval excludes 0, "lower/higher on every seed" when a
    label's seeds all agree, else "no clear change"; "not recorded" where the env records no
    such metric. Metrics: :data:`SHAPING_METRICS` (success as a rate in [0, 1]).
    """
    rows_all = _rows(episodes, condition, None)
    rows = _rows(episodes, condition, competent)
    by_name = {str(a["name"]): a for a in agents}
    out = []
    for variant, baseline in shaping_pairs(agents):
        v, b = rows[rows["agent"] == variant], rows[rows["agent"] == baseline]
        v_all, b_all = (
            rows_all[rows_all["agent"] == variant],
            rows_all[rows_all["agent"] == baseline],
        )
        every = sorted(set(v_all["train_seed"]) & set(b_all["train_seed"]))
        base = {
            "variant": variant,
            "baseline": baseline,
            "algorithm": str(by_name[variant].get("algo", "")),
            "reward": ", ".join(f"{k} = {w:g}" for k, w in by_name[variant]["reward"].items()),
            "variant_seeds": int(v_all["train_seed"].nunique()),
            "variant_competent": int(v["train_seed"].nunique()),
            "variant_failures": _failures(v_all[v_all["train_seed"].isin(every)]) if every else "",
            "baseline_failures": _failures(b_all[b_all["train_seed"].isin(every)]) if every else "",
        }
        for metric in SHAPING_METRICS:
            sv, sb = (v_all, b_all) if metric in EVERY_SEED else (v, b)
            seeds = sorted(set(sv["train_seed"]) & set(sb["train_seed"]))
            wv = _wide(sv, metric).reindex(index=seeds)
            wb = _wide(sb, metric).reindex(index=seeds, columns=wv.columns)
            diff = (wv - wb).to_numpy(dtype=float)
            keep = ~np.isnan(diff).all(axis=1)
            diff = diff[keep]
            row = dict(base, metric=metric)
            if diff.size == 0 or np.isnan(diff).all():
                recorded = bool(
                    rows_all.loc[rows_all["agent"].isin([variant, baseline]), metric].notna().any()
                )
                row.update(
                    variant_mean=np.nan, baseline_mean=np.nan, diff=np.nan, diff_low=np.nan,
                    diff_high=np.nan, diff_kind="not recorded", seed_diffs="", n_seeds=0,
                    n_episodes=0, diff_text="no paired seeds" if recorded else "not recorded",
                    change="no paired seeds" if recorded else "not recorded",
                )  # fmt: skip
                out.append(row)
                continue
            seed_diffs = np.nanmean(diff, axis=1)
            rng = cell_rng(seed, "shaping", condition, variant, baseline, metric)
            fmt = iv.fmt_percent if metric == "success" else iv.fmt_value
            if diff.shape[0] >= 2:
                res = iv.seed_interval(diff, rng, fmt=fmt)
            else:
                res = {"kind": "label", "low": np.nan, "high": np.nan,
                       "text": f"one paired seed: {fmt(float(seed_diffs[0]))}"}  # fmt: skip
            row.update(
                variant_mean=float(np.nanmean(wv.to_numpy(dtype=float)[keep], axis=1).mean()),
                baseline_mean=float(np.nanmean(wb.to_numpy(dtype=float)[keep], axis=1).mean()),
                diff=float(seed_diffs.mean()),
                diff_low=float(res["low"]),
                diff_high=float(res["high"]),
                diff_text=str(res["text"]),
                diff_kind=str(res["kind"]),
                seed_diffs="; ".join(fmt(float(d)) for d in seed_diffs),
                change=_change(res, seed_diffs),
                n_seeds=int(diff.shape[0]),
                n_episodes=int(np.isfinite(diff).sum()),
            )
            out.append(row)
    return pd.DataFrame(out, columns=COLUMNS)


def _value(metric: str, v: float) -> str:
    if not np.isfinite(v):
        return "n/a"
    if metric == "success":
        return iv.fmt_percent(v)
    unit = SHAPING_METRICS[metric][1]
    return f"{v:.3g}" + (f" {unit}" if unit else "")


def shaping_display(table: pd.DataFrame) -> pd.DataFrame:
    """The shaping table as the report prints it: one row per variant, one column per metric."""
    out = []
    for (variant, baseline), rows in table.groupby(["variant", "baseline"], sort=False):
        first = rows.iloc[0]
        row = {
            "variant": variant,
            "shaping": first["reward"],
            "against": baseline,
            "competent seeds": f"{first['variant_competent']} of {first['variant_seeds']}",
        }
        for r in rows.itertuples():
            name = SHAPING_METRICS[r.metric][0]
            if r.diff_kind == "not recorded":
                row[name] = r.diff_text
                continue
            row[name] = (
                f"{_value(r.metric, r.baseline_mean)} → {_value(r.metric, r.variant_mean)}; "
                f"difference {r.diff_text} ({r.change})"
            )
        row["how episodes end (variant | baseline)"] = (
            f"{first['variant_failures']} | {first['baseline_failures']}"
        )
        paired = rows[~rows["metric"].isin(EVERY_SEED)]
        n_seeds, n_eps = int(paired["n_seeds"].max()), int(paired["n_episodes"].max())
        survival = rows[rows["metric"].isin(EVERY_SEED)]
        row["n (paired)"] = (
            f"{n_seeds} seeds × {round(n_eps / max(n_seeds, 1))} episodes (survival: "
            f"{int(survival['n_seeds'].max())} seeds)"
        )
        out.append(row)
    return pd.DataFrame(out)


def _names(table: pd.DataFrame, metric: str, changes: tuple[str, ...]) -> list[str]:
    rows = table[(table["metric"] == metric) & table["change"].isin(changes)]
    return [
        f"{r.variant} ({_value(metric, r.baseline_mean)} → {_value(metric, r.variant_mean)})"
        for r in rows.itertuples()
    ]


LOWER = ("lower", "lower on every seed")
HIGHER = ("higher", "higher on every seed")


def shaping_findings(table: pd.DataFrame) -> list[str]:
    """The summary's lead for a reward-shaping study, computed from :func:`shaping_table`.

    Whether shaping removed the oscillation (RMS cart position / angle lower than the unshaped
    baseline's), and what it cost in survival (nominal success) and effort.
    """
    if table.empty:
        return []
    n = table["variant"].nunique()
    out = []
    recorded = [
        m
        for m in OSCILLATION
        if (table.loc[table["metric"] == m, "change"] != "not recorded").any()
    ]
    if not recorded:
        out.append(
            f"Reward shaping ({n} shaped variant{'s' if n != 1 else ''}): this env records no "
            "RMS cart position or pole angle, so whether shaping removed the oscillation cannot "
            "be told from this run."
        )
    else:
        parts = []
        for metric in recorded:
            name = SHAPING_METRICS[metric][0]
            lower = _names(table, metric, LOWER)
            higher = _names(table, metric, HIGHER)
            part = f"{name} lower than the unshaped baseline for {len(lower)} of {n}"
            part += f": {', '.join(lower)}" if lower else ""
            if higher:
                part += f"; higher for {', '.join(higher)}"
            parts.append(part)
        lowered = [
            set(table.loc[(table["metric"] == m) & table["change"].isin(LOWER), "variant"])
            for m in recorded
        ]
        removed = sorted(set.intersection(*lowered))
        what = " and ".join(SHAPING_METRICS[m][0] for m in recorded)
        if removed:
            verdict = f"Yes for {', '.join(removed)}: {what} lower than the unshaped baseline"
        else:
            verdict = f"No: no shaped variant has {what} lower than its unshaped baseline"
        out.append(
            "Did reward shaping remove the oscillation the lab report worried about? "
            f"{verdict}. " + "; ".join(parts) + " (nominal episodes, paired over seeds and "
            "common-random-numbers episodes)."
        )
    gated = (table["change"] == "no paired seeds") & ~table["metric"].isin(EVERY_SEED)
    unpaired = list(dict.fromkeys(table.loc[gated, "variant"]))
    if unpaired:
        out.append(
            "Not compared on behaviour, for want of a competent seed paired with a competent "
            f"baseline seed: {', '.join(unpaired)}."
        )
    lost = _names(table, "success", LOWER)
    if lost:
        out.append("Survival fell with shaping (nominal success): " + ", ".join(lost) + ".")
    else:
        out.append(
            f"No shaped variant's nominal success is clearly lower than its baseline's "
            f"({n} variant{'s' if n != 1 else ''}, paired over seeds)."
        )
    # A lower mean that the seeds cannot separate from no change is still said, never hidden.
    success = table[table["metric"] == "success"]
    unclear = success[(success["diff"] < 0) & ~success["change"].isin(LOWER)]
    if not unclear.empty:
        out.append(
            "Lower nominal success, but not clearly with these seeds: "
            + "; ".join(
                f"{row.variant} {row.variant_mean:.0%} against {row.baseline_mean:.0%} "
                f"(paired difference per seed: {row.diff_text})"
                for row in unclear.itertuples()
            )
            + "."
        )
    return out


def _t_half(x: np.ndarray) -> float:
    """Half-width of the 95% t-interval of the mean of ``x`` (0 for fewer than 2 values)."""
    if x.size < 2:
        return 0.0
    return float(sps.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size))


def tradeoff_points(
    episodes: pd.DataFrame,
    agents: Sequence[str],
    competent: set[tuple[str, int]] | None = None,
    condition: str = NOMINAL,
    metrics: Sequence[str] = OSCILLATION,
) -> pd.DataFrame:
    """Per agent: each metric's and the nominal success's mean over seeds, with a bar.

    The bar is the 95% t-interval over seeds from 5 seeds, the seeds' range below (what
    :func:`intervals.seed_interval` would print), the t-interval over episodes for a
    deterministic design. Columns: ``agent, algorithm, metric, mean, low, high, bar``.
    """
    rows = _rows(episodes, condition, competent)
    out = []
    for agent in agents:
        mine = rows[rows["agent"] == agent]
        if mine.empty:
            continue
        algorithm = str(mine["algorithm"].iloc[0])
        for metric in [*metrics, "success"]:
            wide = _wide(mine, metric).dropna(axis=0, how="all").to_numpy(dtype=float)
            if wide.size == 0:
                out.append({"agent": agent, "algorithm": algorithm, "metric": metric,
                            "mean": np.nan, "low": np.nan, "high": np.nan, "bar": ""})  # fmt: skip
                continue
            if is_one_design(algorithm):
                x = wide[0][np.isfinite(wide[0])]
                mean = float(x.mean())
                half = _t_half(x)
                low, high, bar = mean - half, mean + half, "95% t over episodes"
            else:
                means = np.nanmean(wide, axis=1)
                mean = float(means.mean())
                if means.size >= iv.MIN_SEEDS:
                    half = _t_half(means)
                    low, high, bar = mean - half, mean + half, "95% t over seeds"
                else:
                    low, high, bar = float(means.min()), float(means.max()), "seed range"
            out.append({"agent": agent, "algorithm": algorithm, "metric": metric,
                        "mean": mean, "low": low, "high": high, "bar": bar})  # fmt: skip
    return pd.DataFrame(out, columns=["agent", "algorithm", "metric", "mean", "low", "high", "bar"])


def tradeoff_figure(
    points: pd.DataFrame, pairs: Sequence[tuple[str, str]], palette: Mapping | None = None
) -> Figure:
    """RMS cart position and RMS pole angle (x) against nominal success (y), one point per agent.

    ``points``: :func:`tradeoff_points`; ``pairs``: (variant, baseline), each drawn as an arrow
    from the baseline to the variant. Bars as ``points["bar"]`` says.
    """
    metrics = [m for m in OSCILLATION if points.loc[points["metric"] == m, "mean"].notna().any()]
    metrics = metrics or ["success"]
    agents = list(dict.fromkeys(points["agent"]))
    palette = dict(palette or {})
    colours = sns.color_palette("colorblind", max(len(agents), 1))
    with sns.axes_style("whitegrid"):
        fig = Figure(figsize=(5.5 * len(metrics), 4.5), layout="constrained")
        axes = np.atleast_1d(fig.subplots(1, len(metrics), squeeze=False)[0])
        succ = points[points["metric"] == "success"].set_index("agent")
        for ax, metric in zip(axes, metrics, strict=True):
            mine = points[points["metric"] == metric].set_index("agent")
            for i, agent in enumerate(agents):
                if agent not in mine.index or agent not in succ.index:
                    continue
                x, y = mine.loc[agent], succ.loc[agent]
                c = palette.get(agent, colours[i % len(colours)])
                ax.errorbar(
                    x["mean"], y["mean"], fmt="o", color=c, capsize=3, label=agent,
                    xerr=[[max(x["mean"] - x["low"], 0)], [max(x["high"] - x["mean"], 0)]],
                    yerr=[[max(y["mean"] - y["low"], 0)], [max(y["high"] - y["mean"], 0)]],
                )  # fmt: skip
            for variant, baseline in pairs:
                if {variant, baseline} <= set(mine.index) & set(succ.index):
                    ax.annotate(
                        "", xy=(mine.loc[variant, "mean"], succ.loc[variant, "mean"]),
                        xytext=(mine.loc[baseline, "mean"], succ.loc[baseline, "mean"]),
                        arrowprops={"arrowstyle": "->", "color": "gray", "alpha": 0.7},
                    )  # fmt: skip
            name, unit = SHAPING_METRICS[metric]
            ax.set(
                xlabel=f"{name} ({unit})" if unit else name,
                ylabel="nominal success rate",
                ylim=(-0.05, 1.05),
            )
        axes[-1].legend(fontsize=7, loc="best")
        bars = ", ".join(sorted({b for b in points["bar"] if b}))
        fig.suptitle(
            f"Behaviour against survival at nominal (arrows: unshaped baseline → shaped; bars: "
            f"{bars})",
            fontsize=10,
        )
    return fig


def shaping_order(table: pd.DataFrame, episodes: pd.DataFrame) -> list[str]:
    """The agents of the trade-off figure: baselines and variants, then classical references."""
    names = list(dict.fromkeys([*table["baseline"], *table["variant"]]))
    algos = episodes.drop_duplicates("agent").set_index("agent")["algorithm"].astype(str)
    classical = [a for a in agent_order(episodes) if is_classical(algos[a])]
    return [*names, *[a for a in classical if a not in names]]
