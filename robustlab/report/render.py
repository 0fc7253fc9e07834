"""Turn result frames into display tables (strings) and render them as HTML or Markdown.

The numbers are formatted once, here, so the HTML page and the Markdown file always agree.
"""

from __future__ import annotations

import html
from dataclasses import dataclass, field

import pandas as pd

from robustlab.report.breaking import bracket_text
from robustlab.report.competence import DID_NOT_LEARN
from robustlab.report.summary import (
    fmt,
    interval,
    kept_or_return_text,
    level_text,
    n_text,
)
from robustlab.results import NOMINAL

NO_SUCCESS = "not defined"
"""What a report prints for a success rate where the env defines no success."""


@dataclass
class Table:
    """A display table: string cells, a title and the note that states its sample size."""

    title: str
    frame: pd.DataFrame
    note: str = ""
    csv: str = ""
    """The file under ``tables/`` holding the full-precision numbers."""
    collapsed: bool = False
    """Folded away in the HTML page (long per-level tables)."""

    @property
    def html(self) -> str:
        return html_table(self.frame)

    @property
    def md(self) -> str:
        return pipe_table(self.frame)


@dataclass
class FigureRef:
    file: str
    caption: str
    data_uri: str = ""


@dataclass
class Section:
    title: str
    paragraphs: list[str] = field(default_factory=list)
    figures: list[FigureRef] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    anchor: str = ""


def pipe_table(frame: pd.DataFrame) -> str:
    """A GitHub-flavoured Markdown pipe table of string cells."""

    def cell(v: object) -> str:
        return str(v).replace("|", "\\|").replace("\n", " ")

    head = "| " + " | ".join(cell(c) for c in frame.columns) + " |"
    rule = "|" + "|".join("---" for _ in frame.columns) + "|"
    body = ["| " + " | ".join(cell(v) for v in row) + " |" for row in frame.itertuples(False)]
    return "\n".join([head, rule, *body])


def html_table(frame: pd.DataFrame) -> str:
    """A plain HTML table of string cells, escaped."""
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in frame.columns)
    rows = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(v))}</td>" for v in row) + "</tr>"
        for row in frame.itertuples(False)
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>"


def _level(v: float, labels: dict[str, str] | None = None) -> str:
    """A level as printed: a profile's name, an integer as an integer, else 3 digits."""
    if pd.isna(v):
        return "—"
    return level_text(float(v), labels)


def cells_display(summary: pd.DataFrame, labels: dict[str, str] | None = None) -> pd.DataFrame:
    """Mean return and success rate as the report prints them (interval or label), IQM."""
    out = pd.DataFrame(
        {
            "agent": summary["agent"],
            "level": summary["level"].map(lambda v: _level(v, labels)),
            "n": [n_text(s, e) for s, e in summary[["n_seeds", "n_episodes"]].to_numpy()],
            "mean return [95% CI]": summary["mean_text"],
            "success rate [95% CI]": summary["success_text"],
            "IQM [bootstrap 95%]": [
                f"{fmt(m)} {interval(lo, hi)}"
                for m, lo, hi in summary[["iqm", "iqm_low", "iqm_high"]].to_numpy()
            ],
            "CI over": summary["ci_over"],
        }
    )
    if summary["level_2"].notna().any():
        out.insert(2, "level 2", summary["level_2"].map(_level))
    if summary["level"].isna().all():
        out = out.drop(columns="level")
    undefined = summary["success_rate"].isna() & (summary["success_kind"] == NO_SUCCESS)
    if len(summary) and undefined.all():
        out = out.drop(columns="success rate [95% CI]")  # the env defines no success
    return out


def robustness_display(robustness: pd.DataFrame, labels: dict[str, str] | None = None):
    """Per agent: mean return over the levels, share of nominal kept, the median bracket
    (dropped where no seed has one: an env without success has no breaking points)."""
    out = pd.DataFrame(
        {
            "agent": robustness["agent"],
            "n (per level)": [
                n_text(s, e)
                for s, e in zip(robustness["n_seeds"], robustness["n_episodes"], strict=True)
            ],
            "mean return over the levels [95% CI]": robustness["return_over_levels_text"],
            "share of nominal kept [95% CI]": robustness["kept_text"],
            "breaking point (success < 50%)": robustness["bracket"],
            "CI over": robustness["ci_over"],
        }
    )
    if len(out) and not _has_text(robustness["bracket"]).any():
        out = out.drop(columns="breaking point (success < 50%)")
    return out


def _has_text(values: pd.Series) -> pd.Series:
    return values.map(lambda v: isinstance(v, str) and v.strip() not in ("", "—"))


def overview_display(overview: pd.DataFrame) -> pd.DataFrame:
    """Agents x sweeps: each cell the breaking point and the share of nominal kept."""
    brackets = _has_text(overview["bracket"])
    cells = overview.assign(
        cell=[
            f"{r['bracket']}; {kept_or_return_text(r)}" if has else kept_or_return_text(r)
            for has, (_, r) in zip(brackets, overview.iterrows(), strict=True)
        ]
    )
    wide = cells.pivot(index="agent", columns="condition", values="cell")
    wide = wide.reindex(index=list(dict.fromkeys(overview["agent"])),
                        columns=list(dict.fromkeys(overview["condition"])))  # fmt: skip
    first = overview.groupby("agent", sort=False).first()
    n = [n_text(int(r["n_seeds"]), int(r["n_episodes"]))
         for _, r in first.reindex(wide.index).iterrows()]  # fmt: skip
    out = wide.fillna("—").reset_index()
    out.insert(1, "n (per level)", n)
    return out


def improvement_display(improvement: pd.DataFrame) -> pd.DataFrame:
    """Every comparison, labelled by its statistic, with raw and Holm-corrected p-values."""
    return pd.DataFrame(
        {
            "X": improvement["x"],
            "Y": improvement["y"],
            "statistic": improvement["statistic"],
            "estimate [95% CI]": [
                f"{fmt(r.estimate)} [{fmt(r.low)}, {fmt(r.high)}]" for r in improvement.itertuples()
            ],
            "p (how)": [f"{r.p_value:.2g} ({r.p_from})" for r in improvement.itertuples()],
            "p, Holm": [f"{r.p_holm:.2g}" for r in improvement.itertuples()],
            "significant": ["yes" if v else "no" for v in improvement["significant"]],
            "n": [
                f"{r.n_seeds_x}×{r.n_seeds_y} seeds × {r.n_episodes} episodes"
                + (f" × {r.n_levels} levels" if r.n_levels > 1 else "")
                for r in improvement.itertuples()
            ],
            "CI over": improvement["ci_over"],
        }
    )


def significant_display(improvement: pd.DataFrame) -> pd.DataFrame:
    """The significant comparisons IN FULL, each with its condition and correction."""
    sig = improvement[improvement["significant"]]
    out = improvement_display(sig).drop(columns="significant")
    out.insert(0, "condition", sig["condition"].to_numpy())
    out["corrected"] = sig["corrected"].to_numpy()
    return out


def competence_display(competence: pd.DataFrame) -> pd.DataFrame:
    """The gate's verdict per agent and seed (no success column where the env defines none)."""
    out = pd.DataFrame(
        {
            "agent": competence["agent"],
            "seed": ["one design" if pd.isna(s) else str(int(s)) for s in competence["train_seed"]],
            "n episodes": competence["n_episodes"],
            "nominal success": competence["nominal_success"].map(lambda v: f"{100 * v:.0f}%"),
            "nominal return": competence["nominal_return"].map(fmt),
            "competent": ["yes" if v else DID_NOT_LEARN for v in competence["competent"]],
            "training steps": [
                "—" if pd.isna(v) else f"{int(v):,}" for v in competence["train_steps"]
            ],
        }
    )
    if len(out) and competence["nominal_success"].isna().all():
        out = out.drop(columns="nominal success")
    return out


def brackets_display(brackets: pd.DataFrame, labels: dict[str, dict[str, str]]) -> pd.DataFrame:
    """Per seed: the bracket in words, its status and how many levels it was read from."""
    texts = [
        bracket_text(r.holds, r.breaks, labels.get(str(r.search)), r.holds_again)
        if not (pd.isna(r.holds) and pd.isna(r.breaks))
        else "no level evaluated"
        for r in brackets.itertuples()
    ]
    return pd.DataFrame(
        {
            "agent": brackets["agent"],
            "sweep or search": [
                f"{n} ({src})" for n, src in zip(brackets["search"], brackets["source"],
                                                  strict=True)
            ],
            "side": brackets["side"].map({"low": "below nominal", "high": "above nominal"}),
            "seed": ["one design" if pd.isna(s) else str(int(s)) for s in brackets["train_seed"]],
            "bracket": texts,
            "status": brackets["status"],
            "levels": brackets["probes"],
            "n episodes (per level)": [
                "—" if pd.isna(v) else str(int(v)) for v in brackets["n_episodes"]
            ],
            "competent": ["yes" if v else DID_NOT_LEARN for v in brackets["competent"]],
        }
    )  # fmt: skip


def margins_display(margins: pd.DataFrame) -> pd.DataFrame:
    labels = {
        "gain_margin": "gain margin",
        "gain_margin_db": "gain margin (dB)",
        "lower_gain_margin": "lower gain margin",
        "phase_margin_deg": "phase margin (deg)",
        "crossover_rad_s": "crossover (rad/s)",
        "delay_margin_s": "delay margin (s)",
        "delay_margin_steps": "delay margin (steps)",
        "input_delay_holds_steps": "action delay: stable to (steps)",
        "measurement_delay_holds_steps": "obs delay: stable to (steps)",
    }
    out = pd.DataFrame({"agent": margins["agent"], "n seeds": margins["n_seeds"]})
    for key, label in labels.items():
        if key in margins:
            out[label] = margins[key].map(lambda v: fmt(float(v)) if pd.notna(v) else "n/a")
    return out


def nominal_cells(summary: pd.DataFrame) -> pd.DataFrame:
    return summary[summary["condition"] == NOMINAL]
