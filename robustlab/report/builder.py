"""Build ``reports/<study>/``: index.html, report.md, figures/*.png and tables/*.csv.

This is the only module of the report package that writes files. It reads a run folder,
computes every table once, draws every figure from those tables, and renders the same content
twice: a self-contained HTML page (figures embedded as data URIs) and a Markdown file that reads
well on a code-hosting site (relative image links, pipe tables). The report is built in a
temporary folder beside the target and swapped in when complete, so a failed build leaves the
previous report as it was.
"""

from __future__ import annotations

import base64
import dataclasses
import functools
import os
import re
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import jinja2
import pandas as pd
from matplotlib.figure import Figure

from robustlab.agents import curve_axis
from robustlab.paths import check_name, path_inside
from robustlab.report import (
    behaviour,
    breaking,
    budgets,
    competence,
    coverage,
    intervals,
    render,
    summary,
    tables,
    templates,
)
from robustlab.report import figures as fig
from robustlab.report import reproduction as repro
from robustlab.report.crossed import crossed_names, crossed_sections
from robustlab.report.load import RunData, read_run
from robustlab.report.render import FigureRef, Section, Table
from robustlab.report.stats import DEFAULT_REPS
from robustlab.report.twin import twin_section
from robustlab.report.worst_case import worst_case_findings, worst_case_section
from robustlab.results import NOMINAL
from robustlab.study.errors import StudyError, os_faults

METHODS = [
    "Unit of replication: the training seed. A cell's 95% interval is Student's t-interval on "
    "its seed means, chosen by a coverage study (`python -m robustlab.report.coverage`; "
    "{studies} simulated studies per row) over a t-interval, a hierarchical bootstrap and the "
    "percentile bootstrap, on (a) normal seeds, (b) the lab study's REINFORCE b = 50 and b = 20 "
    "seeds, and (c) a 10% failure mixture. What a report prints (the interval, or the seeds' "
    "range where a label replaces it) covers the true mean in {coverage_10} of the studies at "
    "10 seeds, {coverage_5} at 5 and {coverage_3} at 3.",
    "A cell prints a label instead of an interval when all its seeds are equal ('all 10 seeds "
    "at 500'), when it has fewer than 5 seeds ('below 5 seeds: the seed range [a, b]'), or when "
    "at least half its seeds tie at one value and the rest do not ('9 of 10 seeds at 500, the "
    "other one at 48.2: the seed range [48.2, 500]'); a labelled cell's bounds in the tables "
    "are the seeds' range. A learned agent with a single seed gets no interval at all.",
    "Deterministic designs (algorithms that ignore the training seed: {designs}) are one design "
    "each, evaluated once: their intervals are over episodes (t; Wilson for success rates) and "
    "say so ('over episodes'). Success rates combine per-seed rates the same way as returns "
    "(the t-interval on the seeds' rates, clipped to [0, 1]), never pooled episodes. IQM: the "
    "25%-trimmed mean of a cell's episodes, with a bootstrap over seeds ({reps} resamples, "
    "report seed {seed}).",
    "Competence: a seed is competent when its {gate}. Seeds below the gate 'did not learn the "
    "task': they are listed in the competence table and left out of every other table, figure "
    "and comparison (the reproduction table excepted); an agent without a competent seed is "
    "never ranked.",
    "The probability of improvement is reported twice, each labelled: run level (rliable: seed "
    "scores compared, ties one half, Mann–Whitney p-value) and paired per episode (common "
    "random numbers: episode i of every agent and level saw the same draws; bootstrap p-value). "
    "A deterministic agent is compared with a learned one over the learned agent's seeds, with "
    "episodes paired (hierarchical bootstrap). A sweep's levels weigh the same. Significant "
    "comparisons are Holm-corrected (α = 0.05) within each statistic over the whole report "
    "(corrected = holm), and every one is listed in the table of significant differences.",
    "Share of nominal kept: each competent seed's mean return over the sweep's levels (a plain "
    "mean, each level weighing the same) divided by its own nominal mean return, averaged over "
    "seeds, with the interval above. Breaking point: per seed and side of nominal (0 for noise, "
    "delay and pushes, 1 for relative plant factors, level 0 for profiles), the last evaluated "
    "level whose success rate is at least 50% with every level between it and nominal holding "
    "too, and the next level, the first below (robustlab.search.bracket_levels); the summary "
    "gives the median bracket over competent seeds with the seeds' range of the breaking "
    "level (robustlab.search.aggregate_brackets). Nothing is interpolated.",
    "Two-factor sweeps are shown as heatmaps of cell means and success rates; they enter no "
    "share kept, breaking point or comparison.",
]


def _methods(reps: int, seed: int, gate: dict) -> list[str]:
    """The Methods paragraphs with this report's settings and the measured coverage."""
    from robustlab.agents import ALGORITHMS

    table = _coverage()
    printed = table[table["method"] == intervals.CHOSEN_METHOD]
    printed = printed[printed["population"] != "c"]

    def at(n: int) -> str:
        rows = printed[printed["n_seeds"] == n].set_index("population")["coverage_printed"]
        return ", ".join(f"{100 * v:.1f}% ({k})" for k, v in rows.items())

    designs = ", ".join(name for name, a in ALGORITHMS.items() if a.deterministic_in_seed)
    what = (
        f"nominal success rate is at least {100 * gate['threshold']:.0f}%"
        if gate["metric"] == "success"
        else f"mean nominal return is at least {summary.fmt(gate['threshold'])}"
    )
    if not gate["enabled"]:
        what = "gate is off in this study, so every seed counts as competent"
    values = {
        "reps": reps, "seed": seed, "designs": designs or "none", "gate": what,
        "studies": int(table["n_studies"].iloc[0]), "coverage_10": at(10),
        "coverage_5": at(5), "coverage_3": at(3),
    }  # fmt: skip
    return [m.format(**values) for m in METHODS]


@functools.cache
def _coverage():
    """The coverage study of the chosen interval (4000 studies per row; about a second)."""
    return coverage.coverage_table(methods=(intervals.CHOSEN_METHOD,), n_studies=4000)


def slug(name: str) -> str:
    """A file- and anchor-safe version of a name."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", str(name)).strip("_") or "x"


class _Writer:
    """Collects figures and tables into the report folder."""

    def __init__(self, out_dir: Path, dpi: int):
        self.out_dir = out_dir
        self.dpi = dpi
        (out_dir / "figures").mkdir(parents=True, exist_ok=True)
        (out_dir / "tables").mkdir(parents=True, exist_ok=True)

    def figure(self, figure: Figure, name: str, caption: str) -> FigureRef:
        rel = f"figures/{slug(name)}.png"
        path = path_inside(self.out_dir, rel)
        figure.savefig(path, dpi=self.dpi, metadata={"Software": None})
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        return FigureRef(rel, caption, f"data:image/png;base64,{data}")

    def csv(self, frame: pd.DataFrame, name: str) -> str:
        rel = f"tables/{slug(name)}.csv"
        frame.to_csv(path_inside(self.out_dir, rel), index=False)
        return rel


def _n(frame: pd.DataFrame) -> str:
    return fig.sample_size(frame["n_seeds"], frame["n_episodes"])


def _setup_section(run: RunData, reps: int, seed: int) -> Section:
    spec = run.spec
    agents = ", ".join(f"{a['name']} ({a.get('algo', '?')})" for a in run.agents)
    sweeps = "; ".join(_sweep_text(s, run.level_labels.get(s["name"])) for s in run.sweeps)
    versions = ", ".join(f"{k} {v}" for k, v in (run.manifest.get("versions") or {}).items())
    paragraphs = [
        f"Environment {spec.get('env', {}).get('id', '?')}; agents: {agents or 'none listed'}; "
        f"training seeds {spec.get('seeds', '?')}; "
        f"{spec.get('eval', {}).get('episodes', '?')} evaluation episodes per seed and level.",
        f"Sweeps: {sweeps or 'none'}.",
        f"Spec hash {run.manifest.get('spec_hash', '?')}, git revision "
        f"{run.manifest.get('git_revision', '?')}; {versions}.",
        f"Statistics: {reps} bootstrap resamples, report seed {seed} (see Methods).",
    ]
    return Section("Study", paragraphs, anchor="study")


def _sweep_text(sweep: dict, labels: dict[str, str] | None) -> str:
    """A sweep in the Study section: its levels as printed (profiles by name, integers as
    integers)."""
    if labels:
        names = ", ".join(labels[k] for k in sorted(labels, key=int))
        return f"{sweep['name']}: profiles compared as levels ({names})"
    if sweep.get("space"):  # crossed: every combination of its factors' levels
        return f"{sweep['name']}: " + " × ".join(
            f"{f['perturbation']}.{f['factor']} ∈ {{"
            + ", ".join(summary.level_text(float(v)) for v in f["levels"])
            + "}"
            for f in sweep["space"]
        )
    levels = ", ".join(summary.level_text(float(v)) for v in sweep.get("levels") or [])
    text = f"{sweep['name']}: {sweep.get('perturbation', '')} {sweep['factor']} ∈ {{{levels}}}"
    if sweep.get("factor_2"):
        levels_2 = ", ".join(summary.level_text(float(v)) for v in sweep.get("levels_2") or [])
        text += f" × {sweep['factor_2']} ∈ {{{levels_2}}}"
    return text


def _nominal_section(
    w: _Writer,
    cells: pd.DataFrame,
    reproduction: pd.DataFrame,
    improvement: pd.DataFrame,
    no_success: str | None = None,
    settings: pd.DataFrame | None = None,
) -> Section:
    sec = Section("Nominal performance", anchor="nominal")
    if no_success:
        sec.paragraphs.append(no_success)
    nominal = cells[cells["condition"] == NOMINAL] if not cells.empty else cells
    if nominal.empty:
        sec.paragraphs.append(
            "No competent seed to summarise."
            if cells.empty
            else "The study has no nominal condition."
        )
        return sec
    sec.tables.append(
        Table(
            "Return at nominal" if no_success else "Return and success at nominal",
            render.cells_display(nominal),
            f"{_n(nominal)} per agent; intervals as in Methods.",
            w.csv(nominal, "nominal"),
        )
    )
    if not reproduction.empty:
        sec.tables.append(
            Table(
                "Reproduction of the declared reference values",
                repro.reproduction_display(reproduction),
                "Each reference is one run: it is compared with a 95% prediction interval for one "
                "new run of ours, from our per-seed test means (every declared agent, competent "
                "or not).",
                w.csv(reproduction, "reproduction"),
            )
        )
        sec.paragraphs += repro.reproduction_lines(reproduction)
    if settings is not None and not settings.empty:
        sec.tables.append(
            Table(
                "One joint verdict per setting",
                repro.setting_display(settings),
                "A setting is the group of references that name it. It is consistent when every "
                "reference is; each reference is judged against a prediction interval at "
                "1 − 5%/k for a setting of k references (Bonferroni), so a setting that "
                "reproduces all of them is called inconsistent with probability at most 5%.",
                w.csv(settings, "reproduction_settings"),
            )
        )
    pairs = improvement[improvement["condition"] == NOMINAL] if not improvement.empty else None
    if pairs is not None and not pairs.empty:
        sec.tables.append(
            Table(
                "Comparisons at nominal",
                render.improvement_display(pairs),
                "Competent seeds only. Each statistic is labelled; p-values Holm-corrected "
                "(corrected = holm) within each statistic over the whole report.",
                w.csv(pairs, "improvement_nominal"),
            )
        )
    return sec


def _learning_section(w: _Writer, run: RunData, palette: dict) -> Section:
    """Budgets in one currency (environment steps) and the learning curves on one steps axis."""
    sec = Section("Learning curves and budgets", anchor="learning")
    budget = budgets.budget_table(run.curves, run.agents, run.spec.get("env"), run.trained_steps)
    if not budget.empty:
        sec.paragraphs += budgets.budget_lines(budget)
        sec.tables.append(
            Table(
                "Training budget and environment steps used",
                budgets.budget_display(budget),
                "Budget as the study file sets it and as a cap in environment steps (an episode "
                "budget times the episode length); steps used: the last point of each seed's "
                "learning curve; tuning: the settings measured on the task, as the agent's "
                "tuning table states them (or that it states none), and the settings the study "
                "changed from the algorithm's defaults.",
                w.csv(budget, "budgets"),
            )
        )
    curves = run.curves
    if curves.empty:
        sec.paragraphs.append("No agent of this study records a learning curve.")
        return sec
    steps = budgets.has_steps_axis(curves)
    if steps and curves["agent"].nunique() > 1:
        sec.figures.append(
            w.figure(
                fig.learning_curve_figure(curves, x="timesteps", palette=palette),
                "learning_all",
                "Every agent's training return against environment steps, one axis for all: "
                "mean over seeds (trailing mean over 1% of episodes) with a 95% t-interval over "
                "seeds from 5 seeds, else the seeds' range.",
            )
        )
    for agent in tables.agent_order(curves):
        mine = curves[curves["agent"] == agent]
        x = "timesteps" if budgets.has_steps_axis(mine) else (
            curve_axis(str(mine["algorithm"].iloc[0])) or "timesteps"
        )  # fmt: skip
        n_seeds = mine["train_seed"].nunique()
        f = fig.learning_curve_figure(mine, x=x, colour=palette.get(agent))
        sec.figures.append(
            w.figure(
                f,
                f"learning_{agent}",
                f"{agent}: training return of each of {n_seeds} seeds against "
                f"{'environment steps' if x == 'timesteps' else 'training episodes'} (thin, "
                "trailing mean over 1% of episodes) and their mean, with a 95% t-interval over "
                "seeds from 5 seeds, else the seeds' range.",
            )
        )
    return sec


def _sweep_sections(
    w: _Writer,
    run: RunData,
    cells: pd.DataFrame,
    retained: pd.DataFrame,
    robustness: pd.DataFrame,
    improvement: pd.DataFrame,
    margins: pd.DataFrame,
    palette: dict,
) -> list[Section]:
    out = []
    known = {s["name"]: s for s in run.sweeps}
    conditions = [c for c in dict.fromkeys(cells["condition"]) if c != NOMINAL]
    for name in conditions:
        rows = cells[cells["condition"] == name]
        sweep = known.get(name) or {
            "name": name,
            "factor": str(rows["factor"].iloc[0]),
            "factor_2": str(rows["factor_2"].iloc[0]) or None,
        }
        sec = Section(f"Sweep: {name}", anchor=f"sweep-{slug(name)}")
        n = _n(rows)
        if rows["factor_2"].iloc[0]:
            for value, what in [("mean", "mean return"), ("success_rate", "success rate")]:
                f = fig.heatmap_figure(rows, sweep, value)
                sec.figures.append(
                    w.figure(f, f"heatmap_{name}_{value}", f"{name}: {what} per cell ({n}).")
                )
        else:
            labels = run.level_labels.get(name)
            f = fig.robustness_figure(rows, sweep, palette, margins, labels)
            sec.figures.append(
                w.figure(
                    f,
                    f"robustness_{name}",
                    f"{name}: mean return and success rate per level over competent seeds "
                    f"({n} per level), with the bounds the tables print (95% t-interval over "
                    "seeds, the seeds' range where a label replaces it, over episodes for a "
                    "deterministic design); classical controllers dashed, analytic margins "
                    "dotted where they apply.",
                )
            )
            mine = retained[retained["condition"] == name]
            if not mine.empty:
                f = fig.retained_figure(mine, sweep, palette, labels)
                sec.figures.append(
                    w.figure(
                        f,
                        f"retained_{name}",
                        f"{name}: each competent seed's mean return divided by its own nominal "
                        f"mean return, averaged over seeds; bands as in the tables ({_n(mine)} "
                        "per level).",
                    )
                )
            rob = robustness[robustness["condition"] == name]
            if not rob.empty:
                sec.tables.append(
                    Table(
                        "Share of nominal kept and breaking point",
                        render.robustness_display(rob, labels),
                        "Competent seeds only. Means over the levels are plain means (each "
                        "level weighs the same); breaking points are median brackets over seeds "
                        "(per seed: tables/breaking_points.csv).",
                        w.csv(rob, f"robustness_{name}"),
                    )
                )
            pairs = improvement[improvement["condition"] == name] if not improvement.empty else None
            if pairs is not None and not pairs.empty:
                sec.tables.append(
                    Table(
                        "Comparisons over the sweep",
                        render.improvement_display(pairs),
                        "Competent seeds only; every level weighs the same. p-values "
                        "Holm-corrected (corrected = holm) within each statistic.",
                        w.csv(pairs, f"improvement_{name}"),
                    )
                )
        sec.tables.append(
            Table(
                "Per level",
                render.cells_display(rows, run.level_labels.get(name)),
                f"{n} per level (competent seeds).",
                w.csv(rows, name),
                collapsed=True,
            )
        )
        out.append(sec)
    return out


def _behaviour_section(
    w: _Writer,
    run: RunData,
    episodes: pd.DataFrame,
    palette: dict,
    reps: int,
    seed: int,
    competent: set[tuple[str, int]] | None = None,
    no_success: bool = False,
) -> tuple[Section, list[str]]:
    """The behaviour section and, for a reward-shaping study, the summary's lead sentences.

    ``competent``: the (agent, train_seed) pairs that pass the competence gate; None keeps all.
    ``no_success``: the env defines no success, so an episode without a failure is not one.
    """
    sec = Section("Behaviour", anchor="behaviour")
    if not (episodes["condition"] == NOMINAL).any():
        sec.paragraphs.append("No nominal episodes to describe.")
        return sec, []
    over = "competent seeds" if competent is not None else "all seeds"
    shaping = behaviour.shaping_table(episodes, run.agents, competent, seed=seed)
    lead: list[str] = []
    if not shaping.empty:
        lead = behaviour.shaping_findings(shaping)
        sec.paragraphs += lead
        sec.tables.append(
            Table(
                "Reward shaping: behaviour against survival, each variant against its unshaped "
                "baseline",
                behaviour.shaping_display(shaping),
                "Nominal episodes; baseline → variant means; difference = variant − baseline, "
                "paired over training seeds and common-random-numbers episodes, with the "
                f"interval over seeds as in Methods (below 5 seeds, the seeds' range); {over}.",
                w.csv(shaping, "shaping"),
            )
        )
        pairs = list(dict.fromkeys(zip(shaping["variant"], shaping["baseline"], strict=True)))
        order = behaviour.shaping_order(shaping, episodes)
        points = behaviour.tradeoff_points(episodes, order, competent)
        sec.figures.append(
            w.figure(
                behaviour.tradeoff_figure(points, pairs, palette),
                "shaping_tradeoff",
                "The trade-off of each reward variant: RMS cart position and pole angle against "
                f"nominal success, per agent ({over}); arrows from each unshaped baseline to its "
                "shaped variant.",
            )
        )
    table = tables.behaviour_table(episodes, NOMINAL, reps, seed, competent)
    w.csv(table, "behaviour_nominal")
    recorded = table[table["kind"] != "not recorded"] if not table.empty else table
    rows = episodes
    if competent is not None:
        keys = zip(rows["agent"].astype(str), rows["train_seed"].astype(int), strict=True)
        rows = rows[[k in competent for k in keys]]
    failures = tables.failure_table(rows)
    if no_success:
        failures = failures.rename(columns={"success": "no failure"})
    if recorded.empty:
        sec.paragraphs.append(
            "This env records no behaviour metrics (RMS cart position, angle, force)."
        )
    else:
        sec.figures.append(
            w.figure(
                fig.behaviour_figure(recorded, failures, palette),
                "behaviour_nominal",
                "How each agent holds the pole at nominal: RMS cart position, velocity, pole "
                "angle and force (means with the intervals of Methods: over seeds, or over "
                f"episodes for a deterministic design) and how episodes end ({_n(recorded)}; "
                f"{over}).",
            )
        )
    shares = failures.copy()
    for col in shares.columns[2:]:
        shares[col] = shares[col].map(lambda v: f"{100 * v:.0f}%")
    sec.tables.append(
        Table(
            "How nominal episodes end",
            shares.rename(columns={"n_episodes": "n episodes"}),
            f"Share of episodes per agent ({over}).",
            w.csv(failures, "failures_nominal"),
        )
    )
    return sec, lead


def build_report(
    run_dir: str | Path,
    out_dir: str | Path | None = None,
    reps: int = DEFAULT_REPS,
    seed: int = 0,
    dpi: int = 100,
) -> Path:
    """Write the report of ``run_dir`` and return its folder (default ``reports/<study>/``).

    ``reps`` bootstrap resamples per interval; ``seed`` seeds every interval (reports of the same
    run with the same seed are identical).
    """
    run = read_run(run_dir)
    if out_dir is None:
        out = path_inside("reports", check_name(run.study))
    else:
        out = Path(out_dir)
    with _staged(out) as staging:
        _build(run, staging, reps, seed, dpi)
    return out


_REPORT_ENTRIES = ("index.html", "report.md", "figures", "tables")
"""What a report folder holds; a folder holding anything else is never replaced."""


@contextmanager
def _staged(out: Path) -> Iterator[Path]:
    """A temporary folder beside ``out`` to build in, swapped in for ``out`` when complete.

    On any failure the temporary folder is removed and ``out`` is left as it was.
    """
    if out.exists():
        foreign = sorted(p.name for p in out.iterdir()) if out.is_dir() else [out.name]
        foreign = [name for name in foreign if name not in _REPORT_ENTRIES]
        if foreign or not out.is_dir():
            raise StudyError(
                str(out),
                "",
                f"holds files that are not part of a robustlab report ({', '.join(foreign)}); "
                "refusing to replace it: choose another reports folder",
            )
    with os_faults("write the report", out):
        out.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.build-"))
        try:
            yield staging
            _swap_in(staging, out)
        finally:
            shutil.rmtree(staging, ignore_errors=True)


def _swap_in(built: Path, out: Path) -> None:
    """Replace ``out`` by ``built``: two renames, the old report kept until the new is in."""
    os.chmod(built, 0o755)  # mkdtemp makes it private; a report is as readable as any folder
    if not out.exists():
        os.replace(built, out)
        return
    old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
    try:
        os.replace(out, old / "report")
        try:
            os.replace(built, out)
        except BaseException:
            os.replace(old / "report", out)
            raise
    finally:
        shutil.rmtree(old, ignore_errors=True)


def _overview_section(w: _Writer, overview: pd.DataFrame, not_competent: list[str]) -> Section:
    """The report's opening: agents x sweeps over competent seeds, as a table and a heatmap."""
    sec = Section("Overview: agents × sweeps", anchor="overview")
    if not_competent:
        sec.paragraphs.append(
            f"Not ranked ({competence.DID_NOT_LEARN}, no competent seed): "
            + ", ".join(not_competent)
            + "."
        )
    if overview.empty:
        sec.paragraphs.append(
            "The study has no one-factor sweep with a competent agent; its breaking points, if "
            "it searched for them, are in 'Breaking points'."
        )
        return sec
    sec.tables.append(
        Table(
            "Breaking point and share of nominal kept, per agent and sweep",
            render.overview_display(overview),
            f"Competent seeds only ({_n(overview)} per level). Breaking point: median bracket "
            "over seeds of the success rate crossing 50%; share kept: each seed's mean return "
            "over the levels (a plain mean) over its nominal mean return, with its interval.",
            w.csv(overview, "overview"),
        )
    )
    sec.figures.append(
        w.figure(
            fig.overview_figure(overview),
            "overview",
            "Share of nominal return kept (colour and first line) and median breaking point, per "
            "agent and sweep, over competent seeds.",
        )
    )
    return sec


def _competence_section(w: _Writer, table: pd.DataFrame, gate: dict) -> Section:
    sec = Section("Competence", anchor="competence")
    what = (
        f"nominal success rate of at least {100 * gate['threshold']:.0f}%"
        if gate["metric"] == "success"
        else f"mean nominal return of at least {summary.fmt(gate['threshold'])}"
    )
    gate_text = f"the gate: {what}" if gate["enabled"] else "no gate (switched off)"
    bad = table[~table["competent"]]
    sec.paragraphs.append(
        f"A seed is compared only if it solved the nominal task ({gate_text}). "
        + (
            f"{len(bad)} of {len(table)} did not learn the task and are left out of every "
            "ranking, share kept, breaking point and comparison below."
            if len(bad)
            else "Every seed passes."
        )
    )
    sec.tables.append(
        Table(
            "Competence per agent and seed",
            render.competence_display(table),
            "A deterministic design is one row (no seed).",
            w.csv(competence.public(table), "competence"),
        )
    )
    return sec


def _breaking_section(
    w: _Writer, brackets: pd.DataFrame, palette: dict, labels: dict
) -> Section | None:
    w.csv(brackets, "breaking_points")
    if brackets.empty:
        return None
    sec = Section("Breaking points", anchor="breaking")
    good = brackets[brackets["competent"]]
    if not good.empty:
        sec.figures.append(
            w.figure(
                fig.brackets_figure(good, palette, labels),
                "breaking_points",
                "Each competent seed's bracket, per sweep or search and side of nominal: from "
                "the last evaluated level that holds (success at least the threshold, 50% for "
                "sweeps) to the first that breaks. No level is interpolated.",
            )
        )
    medians = breaking.median_brackets(brackets)
    if not medians.empty:
        sec.tables.append(
            Table(
                "Median over competent seeds",
                breaking.median_display(medians, labels),
                "The median seed's bracket (evaluated levels, never interpolated) with the "
                "order-statistic interval of breaks over seeds where they disagree.",
                w.csv(medians, "breaking_points_median"),
            )
        )
    sec.tables.append(
        Table(
            "Per seed",
            render.brackets_display(brackets, labels),
            "Grid sweeps and searches; seeds that did not learn the task are listed, not ranked.",
            "tables/breaking_points.csv",
            collapsed=True,
        )
    )
    return sec


def _comparisons_section(w: _Writer, improvement: pd.DataFrame) -> Section | None:
    if improvement.empty:
        return None
    sec = Section("Significant differences", anchor="significant")
    sig = improvement[improvement["significant"]]
    sec.paragraphs += summary.pairwise_findings(improvement)
    if not sig.empty:
        sec.tables.append(
            Table(
                "Significant differences (every one, Holm-corrected)",
                render.significant_display(improvement),
                f"corrected = holm, α = {float(improvement['alpha'].iloc[0]):g}, within each "
                "statistic over the whole report; the full list of tests is in the CSV.",
                w.csv(improvement, "improvement"),
            )
        )
    return sec


def _without_success(run: RunData) -> tuple[RunData, str | None]:
    """``run`` ready for the tables, and the sentence saying why it has no success rates
    (None where its env defines success).

    An env without a declared success (``[env] success``) records it as missing in every row;
    the tables are then computed with a placeholder and every success rate, success-based
    breaking point and success panel is blanked (:func:`_blank_success`), never printed.
    """
    if run.episodes["success"].notna().any():
        return run, None
    env = (run.spec.get("env") or {}).get("id", "the env")
    note = (
        f"{env} defines no success (the study's env table declares none, e.g. success = "
        "{ return_at_least = -200 }), so this report shows returns only: no success rates, "
        "and no breaking points, which are where the success rate crosses 50%."
    )
    episodes = run.episodes.assign(success=pd.array([False] * len(run.episodes), "boolean"))
    return dataclasses.replace(run, episodes=episodes), note


def _blank_success(cells: pd.DataFrame) -> pd.DataFrame:
    """``cells`` with every success rate missing and its text :data:`render.NO_SUCCESS`."""
    if cells.empty:
        return cells
    out = cells.copy()
    for column in ("success_rate", "success_low", "success_high"):
        if column in out.columns:
            out[column] = float("nan")
    for column in ("success_text", "success_kind", "success_reason"):
        if column in out.columns:
            out[column] = render.NO_SUCCESS
    return out


def _build(run: RunData, out: Path, reps: int, seed: int, dpi: int) -> None:
    """Compute every table and figure of ``run`` and write the report into ``out``."""
    w = _Writer(out, dpi)
    run, no_success = _without_success(run)
    all_seeds = competence.one_design(run.sweep_episodes)
    gate = competence.gate_of(run.manifest)
    judged = competence.competence_table(all_seeds, gate, run.curves, run.trained_steps)
    episodes = competence.competent_episodes(all_seeds, judged)
    not_competent = competence.not_competent_agents(judged)
    # crossed sweeps (several perturbations' factors) get their own sections, heatmaps only
    crossed = crossed_names(run.sweeps)
    crossed_episodes = episodes[episodes["condition"].isin(crossed)]
    episodes = episodes[~episodes["condition"].isin(crossed)]
    all_seeds = all_seeds[~all_seeds["condition"].isin(crossed)]
    plain_sweeps = [s for s in run.sweeps if s["name"] not in crossed]
    cells = tables.cell_summary(episodes, reps, seed)
    if cells.empty:  # no competent seed: the tables below are empty, with their columns
        cells = tables.cell_summary(all_seeds.head(1), 10, seed).iloc[0:0]
    if no_success:
        cells = _blank_success(cells)
        judged = judged.assign(nominal_success=float("nan"))
    retained, robustness = tables.sweep_analysis(
        episodes, plain_sweeps, reps, seed, run.level_labels
    )
    improvement = tables.improvement_table(episodes, reps, seed)
    reproduction = repro.reproduction_table(all_seeds, run.agents, run.spec.get("env"))  # exempt
    settings = repro.setting_table(all_seeds, run.agents, run.spec.get("env"))  # exempt too
    margins = tables.margins_table(run.margins)
    one_factor = tables._one_factor_sweeps(plain_sweeps, all_seeds)
    brackets = breaking.with_competence(
        pd.concat(
            [
                breaking.sweep_brackets(
                    all_seeds, [] if no_success else one_factor, run.level_labels
                ),
                breaking.search_brackets(run.searches, run.episodes),
            ],
            ignore_index=True,
        ),
        judged,
    )
    medians = breaking.median_brackets(brackets)
    overview = (
        tables.overview_table(robustness, medians, run.level_labels)
        if not robustness.empty
        else pd.DataFrame()
    )
    algos = dict(zip(all_seeds["agent"], all_seeds["algorithm"], strict=False))
    palette = fig.agent_palette(tables.agent_order(all_seeds), algos)

    w.csv(cells, "cells")
    w.csv(retained, "retained")
    w.csv(improvement, "improvement")
    sections: list[Section] = [
        _overview_section(w, overview, not_competent),
        _setup_section(run, reps, seed),
        _competence_section(w, judged, gate),
        _nominal_section(w, cells, reproduction, improvement, no_success, settings),
        _learning_section(w, run, palette),
        *_sweep_sections(w, run, cells, retained, overview, improvement, margins, palette),
        *crossed_sections(w, run.run_dir, crossed_episodes, run.sweeps),
    ]
    if not robustness.empty:
        w.csv(robustness, "robustness")
    bp = _breaking_section(w, brackets, palette, run.level_labels)
    sections += [bp] if bp is not None else []
    comparisons = _comparisons_section(w, improvement)
    sections += [comparisons] if comparisons is not None else []
    twin = twin_section(w, run, reps, seed, judged)  # [eval] plants: competent seeds only
    sections += [twin] if twin is not None else []
    passed = judged[judged["competent"]]
    competent = set(zip(passed["agent"], passed["_seed"].astype(int), strict=True))
    behaviour_section, shaping_lead = _behaviour_section(
        w, run, all_seeds, palette, reps, seed, competent, no_success is not None
    )
    sections.append(behaviour_section)
    if not margins.empty:
        sections.append(
            Section(
                "Stability margins",
                ["Analytic margins of the classical designs, computed on the nominal model."],
                tables=[
                    Table(
                        "Margins",
                        render.margins_display(margins),
                        f"Mean over {int(margins['n_seeds'].max())} seeds.",
                        w.csv(margins, "margins"),
                    )
                ],
                anchor="margins",
            )
        )
    sections += [s for s in [worst_case_section(w, run.run_dir, judged, reps, seed)] if s]
    sections.append(Section("Methods", _methods(reps, seed, gate), anchor="methods"))
    found = summary.findings(
        cells, overview, improvement, reproduction, run.level_labels, judged, settings
    )
    searched = [str(s.get("name")) for s in run.spec.get("searches") or []]
    limits = breaking.search_findings(medians, searched)
    limits += worst_case_findings(run.run_dir, judged, reps, seed)
    found = [*shaping_lead, *found[:1], *limits, *found[1:]]  # nominal first, then the limits
    _render(out, run, found, sections)


def _render(out: Path, run: RunData, findings: Sequence[str], sections: list[Section]) -> None:
    meta = (
        f"Study {run.study} · {run.episodes['agent'].nunique()} agents · "
        f"{run.episodes['condition'].nunique()} condition(s) · {len(run.episodes)} evaluation "
        f"episodes · spec {run.manifest.get('spec_hash', '?')}"
    )
    context = {"study": run.study, "meta": meta, "findings": findings, "sections": sections}
    html_env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined)
    md_env = jinja2.Environment(autoescape=False, undefined=jinja2.StrictUndefined)
    page = html_env.from_string(templates.HTML).render(css=templates.CSS, **context)
    path_inside(out, "index.html").write_text(page, encoding="utf-8")
    text = md_env.from_string(templates.MARKDOWN).render(**context)
    text = re.sub(r"\n{3,}", "\n\n", text)
    path_inside(out, "report.md").write_text(text, encoding="utf-8")
