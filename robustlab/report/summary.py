"""The findings at the top of a report, written from the numbers of the tables and nothing else.

Each function returns plain sentences (no markup); a finding that the data cannot support (no
sweep, no classical controller, no reference values) is simply left out.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from robustlab.agents import is_classical, is_external
from robustlab.report.reproduction import reproduction_finding, setting_finding
from robustlab.results import NOMINAL


def fmt(value: float, digits: int = 3) -> str:
    """A number with ``digits`` significant digits, without trailing noise (``500``, ``0.0692``)."""
    if value is None or not np.isfinite(value):
        return "n/a"
    if abs(value) >= 10 ** (digits - 1):
        return f"{value:.0f}"
    return f"{value:.{digits}g}"


def interval(low: float, high: float) -> str:
    return f"[{fmt(low)}, {fmt(high)}]"


def n_text(n_seeds: int, n_episodes: int) -> str:
    """``"3 seeds × 20 episodes"`` from a cell's seed count and total episode count."""
    per = round(n_episodes / max(n_seeds, 1))
    return f"{n_seeds} seed{'s' if n_seeds != 1 else ''} × {per} episodes"


def level_text(level: float, labels: dict[str, str] | None = None) -> str:
    """A level as written in the report: its profile name for categorical sweeps."""
    if labels and float(level).is_integer() and str(int(level)) in labels:
        return labels[str(int(level))]
    return fmt(level)


def _pair_rows(improvement: pd.DataFrame, condition: str, a: str, b: str) -> list[str]:
    """Each comparison of ``a`` with ``b`` in ``condition``, as ``"P(a > b) over runs = 0.83
    [0.5, 1] (p_holm 0.04)"``, turned round where the table stores ``(b, a)``."""
    if improvement.empty:
        return []
    rows = improvement[improvement["condition"] == condition]
    out = []
    for x, y, flip in [(a, b, False), (b, a, True)]:
        for _, r in rows[(rows["x"] == x) & (rows["y"] == y)].iterrows():
            statistic = str(r["statistic"])
            est, lo, hi = r["estimate"], r["low"], r["high"]
            if statistic.startswith("mean difference"):
                continue
            if flip:
                est, lo, hi = 1 - est, 1 - hi, 1 - lo
            what = "over runs" if "run level" in statistic else "on the same episode"
            out.append(
                f"P({a} > {b}) {what} = {est:.2f} [{lo:.2f}, {hi:.2f}] "
                f"(Holm-corrected p = {r['p_holm']:.2g})"
            )
    return out


def nominal_finding(summary: pd.DataFrame, improvement: pd.DataFrame) -> list[str]:
    """Who is best on the unperturbed plant over its competent seeds, and whether the runner-up
    is distinguishable (both probabilities of improvement, Holm-corrected)."""
    nominal = summary[summary["condition"] == NOMINAL].sort_values("mean", ascending=False)
    if nominal.empty:
        return []
    best = nominal.iloc[0]
    tied = nominal[np.isclose(nominal["mean"], best["mean"])]
    n = n_text(int(best["n_seeds"]), int(best["n_episodes"]))
    if len(tied) > 1:
        names = ", ".join(tied["agent"])
        return [f"At nominal, {names} tie for the highest mean return ({fmt(best['mean'])})."]
    text = f"At nominal, {best['agent']} has the highest mean return: {best['mean_text']} ({n})."
    if len(nominal) > 1:
        second = nominal.iloc[1]
        pairs = _pair_rows(improvement, NOMINAL, str(best["agent"]), str(second["agent"]))
        if pairs:
            sig = improvement[
                (improvement["condition"] == NOMINAL)
                & improvement["x"].isin([best["agent"], second["agent"]])
                & improvement["y"].isin([best["agent"], second["agent"]])
            ]["significant"].any()
            verdict = "a difference after Holm correction" if sig else "not distinguishable"
            text += (
                f" Against the runner-up {second['agent']} ({fmt(second['mean'])}): "
                + "; ".join(pairs)
                + f": {verdict}."
            )
    return [text]


def competence_findings(competence: pd.DataFrame) -> list[str]:
    """Which agents, and which seeds, did not learn the task, and what the gate was."""
    if competence.empty:
        return []
    metric = str(competence["metric"].iloc[0])
    threshold = float(competence["threshold"].iloc[0])
    gate = (
        f"nominal success below {100 * threshold:.0f}%"
        if metric == "success"
        else f"mean nominal return below {fmt(threshold)}"
    )
    out = []
    for agent, rows in competence.groupby("agent", sort=False):
        bad = rows[~rows["competent"]]
        if bad.empty:
            continue
        if len(bad) == len(rows):
            what = (
                "its only design"
                if rows["train_seed"].isna().all()
                else (f"all {len(rows)} seeds" if len(rows) > 1 else "its only seed")
            )
            out.append(
                f"{agent} did not learn the task ({gate}: {what}); it is shown apart and "
                "ranked nowhere."
            )
        else:
            seeds = ", ".join(str(int(s)) for s in bad["train_seed"])
            out.append(
                f"{agent}: {len(bad)} of {len(rows)} seeds did not learn the task ({gate}; "
                f"seed{'s' if len(bad) > 1 else ''} {seeds}); its results use the other "
                f"{len(rows) - len(bad)}."
            )
    return out


def _sweep_span(top: pd.Series, labels: dict[str, str] | None) -> str:
    if labels:
        names = [labels[k] for k in sorted(labels, key=int)]
        return f"profiles {', '.join(names)}"
    lo, hi = level_text(float(top["level_min"])), level_text(float(top["level_max"]))
    return f"{top['factor']} {lo}–{hi}"


def share_text(row: pd.Series, prefix: str = "kept") -> str:
    """A share as a sentence prints it: ``"72% [66%, 78%]"`` for an interval, the value first
    and the label after it otherwise (``"55% (below 5 seeds: the seed range [50%, 59%])"``)."""
    text = str(row[f"{prefix}_text"])
    if row.get(f"{prefix}_kind", "interval") == "interval" or text.startswith("all "):
        return text
    return f"{100 * float(row[prefix]):.0f}% ({text})"


def share_has_meaning(row: pd.Series) -> bool:
    """Whether a share of the nominal return means "kept": only where the nominal return
    (``return_over_levels / kept``) is positive. With costs as rewards (Pendulum-v1's returns are
    negative) a worse return gives a larger "share", so the return itself is printed instead."""
    kept, over = float(row["kept"]), float(row["return_over_levels"])
    return not (np.isfinite(kept) and kept != 0 and over / kept <= 0)


def kept_or_return_text(row: pd.Series) -> str:
    """``"keeps 72% [66%, 78%]"``, or where a share has no meaning (:func:`share_has_meaning`)
    the mean return over the levels with its interval."""
    if share_has_meaning(row):
        return f"keeps {share_text(row)}"
    return f"mean return over the levels {row['return_over_levels_text']}"


def degradation_findings(
    overview: pd.DataFrame, level_labels: dict[str, dict[str, str]] | None = None
) -> list[str]:
    """Per sweep: who keeps the most and the least of its nominal return (plain mean over the
    levels), and each agent's breaking point as a median bracket over its competent seeds."""
    level_labels = level_labels or {}
    out = []
    for condition, rows in overview.groupby("condition", sort=False):
        labels = level_labels.get(str(condition))
        rows = rows.sort_values("kept", ascending=False, kind="stable")
        top, low = rows.iloc[0], rows.iloc[-1]
        span = _sweep_span(top, labels)
        shares = rows["kept"].mul(100).round()
        head = f"Under {condition} ({span}, mean over the levels, each weighing the same)"
        if not all(share_has_meaning(r) for _, r in rows.iterrows()):  # negative returns
            rows = rows.sort_values("return_over_levels", ascending=False, kind="stable")
            parts = [f"{r['agent']} {kept_or_return_text(r)}" for _, r in rows.iterrows()]
            out.append(f"{head}, highest first: " + "; ".join(parts) + ".")
        elif len(rows) == 1:
            out.append(f"{head}, {top['agent']} keeps {share_text(top)} of its nominal return.")
        elif shares.nunique() == 1:
            out.append(
                f"{head}, every agent keeps the same share of its nominal return "
                f"({shares.iloc[0]:.0f}%)."
            )
        else:
            out.append(
                f"{head}, {top['agent']} keeps the most of its nominal return: "
                f"{share_text(top)}; {low['agent']} keeps the least: {share_text(low)}."
            )
        parts = [f"{r['agent']} {r['bracket']}" for _, r in rows.iterrows() if r["bracket"]]
        if parts:
            out.append(
                f"Breaking points under {condition} (success below 50%): " + "; ".join(parts) + "."
            )
    return out


def _classical(frame: pd.DataFrame) -> pd.Series:
    """Per row: whether its algorithm is a classical reference (``Algorithm.classical``)."""
    return frame["algorithm"].astype(str).map(is_classical).astype(bool)


def _external(frame: pd.DataFrame) -> pd.Series:
    """Per row: whether its policy was made elsewhere (``Algorithm.external``): neither learned
    here nor a classical reference."""
    return frame["algorithm"].astype(str).map(is_external).astype(bool)


def classical_gap_findings(overview: pd.DataFrame) -> list[str]:
    """Per sweep: the best learned agent against the BEST classical agent of that sweep."""
    lines = (_classical_gap(c, rows) for c, rows in overview.groupby("condition", sort=False))
    return [line for line in lines if line]


def _classical_gap(condition: object, rows: pd.DataFrame) -> str:
    classical, learned = rows[_classical(rows)], rows[~_classical(rows) & ~_external(rows)]
    if classical.empty or learned.empty:
        return ""
    best = learned.sort_values("return_over_levels", ascending=False).iloc[0]
    ref = classical.sort_values("return_over_levels", ascending=False).iloc[0]
    ratio = best["return_over_levels"] / ref["return_over_levels"]
    which = "the best classical agent here" if len(classical) > 1 else "the classical agent"
    share = f" ({100 * ratio:.0f}% of it)" if np.isfinite(ratio) and ratio > 0 else ""
    return (
        f"Under {condition}, the best learned agent ({best['agent']}) has a mean return over "
        f"the levels of {fmt(best['return_over_levels'])} against "
        f"{fmt(ref['return_over_levels'])} for {ref['agent']}, {which}{share}."
    )


def pairwise_findings(improvement: pd.DataFrame) -> list[str]:
    """How many comparisons are significant after Holm's correction; the list is a table."""
    if improvement.empty:
        return []
    sig = improvement[improvement["significant"]]
    total = len(improvement)
    alpha = float(improvement["alpha"].iloc[0])
    if sig.empty:
        return [
            f"No comparison is significant after Holm's correction (α = {alpha:g}, {total} "
            "tests, corrected = holm)."
        ]
    return [
        f"{len(sig)} of {total} comparisons are significant after Holm's correction (α = "
        f"{alpha:g}, corrected = holm); all of them are listed in the table 'Significant "
        "differences'."
    ]


def caveats(summary: pd.DataFrame) -> list[str]:
    """Warnings about the sample itself (a single seed, fewer seeds than an interval needs)."""
    learned = summary[~_classical(summary)]
    single = sorted(learned.loc[learned["n_seeds"] == 1, "agent"].unique())
    out = []
    if single:
        out.append(
            "One seed only (the one trained, or the only one of several that passed the "
            "competence gate): " + ", ".join(single) + ". Their numbers say nothing about how "
            "another training run would do, and they carry no interval."
        )
    few = sorted(learned.loc[learned["n_seeds"].between(2, 4), "agent"].unique())
    if few:
        out.append(
            "Fewer than 5 competent seeds: " + ", ".join(few) + ". Their cells print the seeds' "
            "range instead of an interval (a 95% interval from so few seeds does not keep its "
            "coverage; see Methods)."
        )
    return out


def findings(
    summary: pd.DataFrame,
    overview: pd.DataFrame,
    improvement: pd.DataFrame,
    reproduction: pd.DataFrame,
    level_labels: dict[str, dict[str, str]] | None = None,
    competence: pd.DataFrame | None = None,
    settings: pd.DataFrame | None = None,
) -> list[str]:
    """All summary findings, most important first. ``summary``: competent cells;
    ``overview``: :func:`robustlab.report.tables.overview_table`; ``settings``:
    :func:`robustlab.report.reproduction.setting_table`."""
    # A study whose references name settings asks which setting reproduces them: that leads.
    lead = setting_finding(settings) if settings is not None else []
    lead += reproduction_finding(reproduction) if lead else []
    out = lead + (competence_findings(competence) if competence is not None else [])
    out += nominal_finding(summary, improvement)
    out += [] if lead else reproduction_finding(reproduction)  # the verdicts against single runs
    if not overview.empty:
        for condition, rows in overview.groupby("condition", sort=False):
            out += degradation_findings(rows, level_labels)
            gap = _classical_gap(condition, rows)
            out += [gap] if gap else []
    out += pairwise_findings(improvement)
    out += caveats(summary)
    return out
