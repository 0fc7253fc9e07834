"""One test per REVIEW.md finding the report side fixes, on small synthetic run folders.

The run below is built so that each finding would show if it came back: SAC never solves the
task (finding 2), LQG and LQR were evaluated once per seed as identical copies (4), PPO's seeds
break at different delays, {100, 100, 0}% at 4 steps (5, 10), LQG sorts before the better LQR
(9), and a profile sweep and integer delays must print as names and integers (12).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from robustlab.report import build_report, competence, tables
from robustlab.report.load import read_run
from robustlab.results import EPISODE_COLUMNS, NOMINAL, with_episode_defaults

N_EPISODES = 10
DELAYS = [0, 1, 2, 4, 8]
PROFILES = {"0": "nominal", "1": "easy", "2": "medium", "3": "hard"}

# per agent: (algorithm, seeds, success rate at nominal, success per delay per seed, per profile)
AGENTS = {
    "ppo": ("ppo", [0, 1, 2], 1.0,
            {0: [1, 1, 1, 1, 0], 1: [1, 1, 1, 1, 0], 2: [1, 1, 1, 0, 0]}, [1, 1, 0, 0]),
    "sac": ("sac", [0, 1, 2], 0.0, None, [0, 0, 0, 0]),
    "lqg": ("lqg", [0, 1, 2], 1.0, [1, 1, 0.6, 0, 0], [1, 0.6, 0, 0]),
    "lqr": ("lqr", [0, 1, 2], 1.0, [1, 1, 1, 1, 0.8], [1, 1, 0.6, 0]),
}  # fmt: skip


def _cell(agent, algo, seed, condition, factor, level, rate, offset):
    wins = np.arange(N_EPISODES) < round(rate * N_EPISODES)
    returns = np.where(wins, 500.0, 40.0 + 7.0 * np.arange(N_EPISODES) + offset)
    return pd.DataFrame(
        {
            "study": "review", "agent": agent, "algorithm": algo, "train_seed": seed,
            "kind": "sweep", "condition": condition, "condition_id": f"{condition}__{level}",
            "factor": factor, "level": level,
            "factor_2": "", "level_2": np.nan, "episode": np.arange(N_EPISODES),
            "return": returns, "length": returns.astype(int), "success": wins,
            "failure": np.where(wins, "", "angle"), "rms_x": 0.1, "rms_x_dot": 0.1,
            "rms_theta": 0.01, "rms_theta_dot": 0.1, "effort": 2.0,
        }
    )  # fmt: skip


def write_review_run(root: Path, gate: dict | None = None) -> Path:
    """A run folder as an old robustlab wrote it: no ``kind`` gate in the manifest unless
    ``gate``, deterministic agents evaluated once per seed (identical copies)."""
    run = root / "review"
    run.mkdir(parents=True)
    chunks = []
    for agent, (algo, seeds, nominal, delay, profile) in AGENTS.items():
        for seed in seeds:
            offset = 0.0 if algo in ("lqr", "lqg") else 3.0 * seed  # designs: exact copies
            chunks.append(_cell(agent, algo, seed, NOMINAL, "", np.nan, nominal, offset))
            rates = delay.get(seed) if isinstance(delay, dict) else delay
            for level, rate in zip(DELAYS, rates or [0] * len(DELAYS), strict=True):
                chunks.append(
                    _cell(agent, algo, seed, "obs_delay", "steps", float(level), rate, offset)
                )
            for level, rate in enumerate(profile):
                chunks.append(
                    _cell(agent, algo, seed, "combined", "profile", float(level), rate, offset)
                )
    episodes = with_episode_defaults(pd.concat(chunks, ignore_index=True))[list(EPISODE_COLUMNS)]
    episodes.astype(EPISODE_COLUMNS).to_parquet(run / "episodes.parquet")
    spec = {
        "name": "review",
        "seeds": [0, 1, 2],
        "env": {"id": "robustlab/CartPoleLab-v0"},
        "agents": [{"name": a, "algo": v[0]} for a, v in AGENTS.items()],
        "eval": {"episodes": N_EPISODES},
        "sweeps": [
            {"name": "obs_delay", "perturbation": "obs_delay", "factor": "steps",
             "levels": [float(v) for v in DELAYS], "factor_2": None, "levels_2": None},
            {"name": "combined", "perturbation": "", "factor": "profile",
             "levels": [0.0, 1.0, 2.0, 3.0], "factor_2": None, "levels_2": None},
        ],
    }  # fmt: skip
    if gate is not None:
        spec["competence"] = gate
    manifest = {"study": "review", "spec": spec, "level_labels": {"combined": PROFILES}}
    (run / "manifest.json").write_text(json.dumps(manifest))
    return run


@pytest.fixture(scope="module")
def review(tmp_path_factory):
    root = tmp_path_factory.mktemp("review")
    run = write_review_run(root / "runs")
    out = build_report(run, root / "report", reps=100)
    md = (out / "report.md").read_text()
    summary = md.split("## Summary", 1)[1].split("\n## ", 1)[0]
    return out, md, summary


def csv(out: Path, name: str) -> pd.DataFrame:
    return pd.read_csv(out / "tables" / f"{name}.csv")


def test_review_2_every_report_has_a_competence_table_with_the_default_gate(review):
    out, md, _ = review
    table = csv(out, "competence")
    assert list(table.columns[:6]) == [
        "agent", "algorithm", "train_seed", "nominal_success", "nominal_return", "competent",
    ]  # fmt: skip
    assert "train_steps" in table.columns
    assert (table["threshold"] == 0.9).all() and (table["metric"] == "success").all()
    sac = table[table["agent"] == "sac"]
    assert len(sac) == 3 and not sac["competent"].any()
    # a deterministic design is a single row with an empty seed
    for design in ("lqr", "lqg"):
        rows = table[table["agent"] == design]
        assert len(rows) == 1 and rows["train_seed"].isna().all()
    assert "did not learn the task" in md


def test_review_2_a_failing_agent_is_not_ranked(review):
    out, _md, summary = review
    assert "sac did not learn the task" in summary
    ranked = [line for line in summary.splitlines() if "keeps" in line or "Breaking" in line]
    assert ranked and not any("sac" in line for line in ranked)
    for name in ("cells", "overview", "robustness", "retained", "improvement"):
        frame = csv(out, name)
        agents = set(frame["agent"]) if "agent" in frame else set(frame["x"]) | set(frame["y"])
        assert "sac" not in agents, name
    brackets = csv(out, "breaking_points")
    assert not brackets.loc[brackets["agent"] == "sac", "competent"].any()  # shown apart
    assert "sac" in csv(out, "competence")["agent"].to_list()


def test_review_2_a_gate_on_return_and_a_gate_switched_off(tmp_path):
    run = write_review_run(tmp_path / "a", gate={"enabled": False})
    out = build_report(run, tmp_path / "ra", reps=50)
    assert csv(out, "competence")["competent"].all()
    with pytest.raises(ValueError, match="competence.threshold: required with metric = 'return'"):
        competence.gate_of({"spec": {"competence": {"metric": "return"}}})
    gate = competence.gate_of({"spec": {"competence": {"metric": "return", "threshold": 300}}})
    episodes = competence.one_design(read_run(run).sweep_episodes)
    judged = competence.competence_table(episodes, gate)
    assert not judged.loc[judged["agent"] == "sac", "competent"].any()


def test_review_4_a_deterministic_design_is_one_design_with_intervals_over_episodes(review):
    out, _, _ = review
    cells = csv(out, "cells")
    lqg = cells[cells["agent"] == "lqg"]
    assert (lqg["n_seeds"] == 1).all() and (lqg["ci_over"] == "episodes").all()
    varied = lqg[(lqg["condition"] == "obs_delay") & (lqg["level"] == 2)].iloc[0]
    assert (
        varied["mean_text"].endswith("over episodes") and varied["mean_low"] < varied["mean_high"]
    )
    comparisons = csv(out, "improvement")
    designs = comparisons[(comparisons["x"] == "lqg") & (comparisons["y"] == "lqr")]
    assert (designs["ci_over"] == "episodes").all()  # two designs: paired episodes, no seeds
    learned = comparisons[(comparisons["x"] == "ppo") & (comparisons["y"] == "lqg")]
    assert set(learned["ci_over"]) == {"learned seeds, then paired episodes"}


def test_review_5_breaking_points_are_brackets_of_evaluated_levels(review):
    out, _md, summary = review
    brackets = csv(out, "breaking_points")
    ppo = brackets[(brackets["agent"] == "ppo") & (brackets["search"] == "obs_delay")]
    ppo = ppo.set_index("train_seed")
    assert (ppo.loc[0, "holds"], ppo.loc[0, "breaks"]) == (4, 8)
    assert (ppo.loc[2, "holds"], ppo.loc[2, "breaks"]) == (2, 4)  # no seed's answer is "4.5"
    assert set(brackets["holds"].dropna()) | set(brackets["breaks"].dropna()) <= {0, 1, 2, 3, 4, 8}
    assert {"agent", "search", "side", "train_seed", "holds", "breaks", "status", "probes"} <= set(
        brackets.columns
    )
    lqr = brackets[(brackets["agent"] == "lqr") & (brackets["search"] == "obs_delay")]
    assert lqr["status"].tolist() == ["holds_everywhere"]
    assert "ppo holds at 4, breaks at 8 (median of 3 seeds; breaks [4, 8]" in summary
    assert "lqr holds at 8, the end of the range" in summary
    assert not re.search(r"\b\d+\.5\b", summary)


def test_review_9_the_classical_reference_is_the_best_classical_agent(review):
    _, _, summary = review
    line = next(s for s in summary.splitlines() if s.startswith("- Under obs_delay, the best"))
    assert "for lqr, the best classical agent here" in line  # lqg sorts first, lqr is better


def test_review_10_three_seeds_print_their_range_not_a_95_interval(review):
    out, _, _ = review
    cells = csv(out, "cells")
    ppo = cells[(cells["agent"] == "ppo") & (cells["condition"] == "obs_delay")]
    at_4 = ppo[ppo["level"] == 4].iloc[0]
    assert at_4["mean_text"].startswith("below 5 seeds: the seed range")
    # success rates combine per-seed rates {100, 100, 0}%: no pooled Wilson [61, 72]
    assert at_4["success_text"] == "below 5 seeds: the seed range [0%, 100%] (3 seeds)"
    assert (at_4["success_low"], at_4["success_high"]) == (0.0, 1.0)


def test_review_10_both_probabilities_of_improvement_are_labelled_and_holm_corrected(review):
    out, md, _ = review
    comparisons = csv(out, "improvement")
    statistics = set(comparisons["statistic"])
    assert "P(X > Y) over runs (rliable, run level)" not in statistics  # one learned agent left
    assert "P(learned > deterministic on the same episode)" in statistics
    assert (comparisons["corrected"] == "holm").all()
    assert "corrected = holm" in md


def test_review_12_significance_lists_are_printed_in_full(tmp_path):
    many = pd.DataFrame(
        {
            "condition": "nominal", "x": [f"a{i}" for i in range(9)], "y": "b",
            "statistic": "P(X > Y) on the same episode (paired per episode)",
            "estimate": 0.9, "low": 0.8, "high": 1.0, "p_value": 0.001, "p_from": "bootstrap",
            "ci_over": "seeds", "n_seeds_x": 5, "n_seeds_y": 5, "n_episodes": 10, "n_levels": 1,
        }
    )  # fmt: skip
    from robustlab.report import intervals, render, summary

    table = intervals.holm_table(many)
    shown = render.significant_display(table)
    assert len(shown) == 9 and (shown["corrected"] == "holm").all()
    text = " ".join(summary.pairwise_findings(table))
    assert "more" not in text and "corrected = holm" in text


def test_review_12_levels_print_as_profile_names_and_integers(review):
    _, md, summary = review
    assert "combined: profiles compared as levels (nominal, easy, medium, hard)" in md
    assert "∈ []" not in md
    assert "obs_delay steps ∈ {0, 1, 2, 4, 8}" in md
    assert re.search(r"combined \(success below 50%\): .*holds at (easy|medium)", summary)
    assert "| 4.0 |" not in md and "| 2.0 |" not in md


def test_review_12_no_vacuous_or_self_contradictory_sentences(review):
    _, md, summary = review
    assert "never down to" not in md and "never up to" not in md
    assert "keeps the least (100%)" not in md
    assert "on average over the levels" not in md
    assert "mean over the levels, each weighing the same" in summary
    assert "and 3 more" not in md


def test_review_12_every_report_opens_with_agents_by_sweeps(review):
    out, md, _ = review
    body = md.split("## Summary", 1)[1]
    first_section = re.findall(r"^## (.+)$", body, flags=re.M)[0]
    assert first_section == "Overview: agents × sweeps"
    overview = csv(out, "overview")
    assert set(overview["condition"]) == {"obs_delay", "combined"}
    assert set(overview["agent"]) == {"ppo", "lqg", "lqr"}
    assert overview["bracket"].str.contains("holds at|breaks at").all()
    assert (out / "figures" / "overview.png").stat().st_size > 5_000


def test_review_12_old_episode_tables_without_kind_are_all_sweeps(tmp_path):
    run = write_review_run(tmp_path / "runs")
    frame = pd.read_parquet(run / "episodes.parquet").drop(columns="kind")
    frame.to_parquet(run / "episodes.parquet")
    data = read_run(run)
    assert (data.episodes["kind"] == "sweep").all()
    cells = tables.cell_summary(competence.one_design(data.sweep_episodes), reps=50)
    assert set(cells.loc[cells["agent"] == "lqr", "n_seeds"]) == {1}


def test_review_5_searches_join_the_breaking_points_table(tmp_path):
    from robustlab.results import SEARCH_RESULT_COLUMNS

    run = write_review_run(tmp_path / "runs")
    rows = [
        {"agent": "ppo", "algorithm": "ppo", "train_seed": s, "design_seed": s, "holds": h,
         "breaks": h + 1, "status": "bracketed", "n_probes": 6}
        for s, h in [(0, 6), (1, 5), (2, 6)]
    ] + [
        {"agent": "lqr", "algorithm": "lqr", "train_seed": pd.NA, "design_seed": 0, "holds": 6,
         "breaks": 7, "status": "bracketed", "n_probes": 6},
        {"agent": "sac", "algorithm": "sac", "train_seed": 0, "design_seed": 0,
         "holds": np.nan, "breaks": 0, "status": "breaks_at_nominal", "n_probes": 1},
    ]  # fmt: skip
    common = {
        "study": "review", "search": "delay_limit", "perturbation": "obs_delay",
        "factor": "steps", "fixed": "{}", "side": "high", "nominal": 0.0, "holds_again": np.nan,
        "integer": True, "metric": "success", "threshold": 0.5, "resolution": 1.0, "rounds": 4,
        "probes": "[]",
    }  # fmt: skip
    frame = pd.DataFrame([{**common, **r} for r in rows])[list(SEARCH_RESULT_COLUMNS)]
    frame.astype(SEARCH_RESULT_COLUMNS).to_parquet(run / "searches.parquet")
    out = build_report(run, tmp_path / "report", reps=50)
    table = csv(out, "breaking_points")
    found = table[table["source"] == "search"].set_index("agent")
    assert found.loc["lqr", "holds"] == 6 and pd.isna(found.loc["lqr", "train_seed"])
    assert not found.loc["sac", "competent"]  # listed, never ranked
    assert (found.loc["ppo", "breaks"] - found.loc["ppo", "holds"] == 1).all()
    md = (out / "report.md").read_text()
    assert "delay_limit (search)" in md
