"""A reward-shaping report answers its question (issue 13 item 6), and behaviour never crashes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from robustlab.report import behaviour, build_report, tables
from robustlab.results import EPISODE_COLUMNS, NOMINAL, with_episode_defaults

HYPER = {"timesteps": 1000}
SHAPING_AGENTS = [
    {"name": "lqr", "algo": "lqr", "settings": {}},
    {"name": "ppo-survival", "algo": "ppo", "settings": HYPER},
    {"name": "ppo-position", "algo": "ppo", "settings": HYPER, "reward": {"x": 0.1}},
    {"name": "ppo-angle", "algo": "ppo", "settings": HYPER, "reward": {"theta": 5.0}},
    {"name": "reinforce-survival", "algo": "reinforce", "settings": {"episodes": 10}},
    {"name": "reinforce-quadratic", "algo": "reinforce", "settings": {"episodes": 10},
     "reward": {"x": 0.05, "theta": 2.0}},
]  # fmt: skip
RMS_X = {"ppo-survival": 0.4, "ppo-position": 0.05, "ppo-angle": 0.45, "lqr": 0.04,
         "reinforce-survival": 0.3, "reinforce-quadratic": 0.31}  # fmt: skip
"""Mean RMS cart position (m) of each agent: only ppo-position removes the drift."""


def _shaping_episodes(seeds: int, episodes: int, rms_x=RMS_X, nan_metrics: bool = False):
    rng = np.random.default_rng(0)
    crn = rng.normal(0, 1, episodes)  # common random numbers: one draw per episode
    theta = {a["name"]: 0.01 if "angle" in a["name"] else 0.02 for a in SHAPING_AGENTS}
    rows = []
    for i, agent in enumerate(SHAPING_AGENTS):
        name, algo = agent["name"], agent["algo"]
        for seed in range(1 if algo == "lqr" else seeds):
            # seed effects differ between agents but average to 0 over seeds
            seed_effect = 0.0 if algo == "lqr" else 0.002 * (i + 1) * (seed - (seeds - 1) / 2)
            for e in range(episodes):
                x = rms_x[name] + seed_effect + 0.005 * crn[e]
                fail = name == "ppo-angle" and e % 4 == 0
                rows.append(
                    {"study": "shaping", "agent": name, "algorithm": algo, "train_seed": seed,
                     "kind": "sweep", "condition": NOMINAL, "condition_id": NOMINAL,
                     "factor": "", "level": np.nan,
                     "factor_2": "", "level_2": np.nan, "episode": e,
                     "return": 200.0 if fail else 500.0, "length": 200 if fail else 500,
                     "success": not fail, "failure": "position" if fail else "",
                     "rms_x": np.nan if nan_metrics else x,
                     "rms_x_dot": np.nan if nan_metrics else 0.1,
                     "rms_theta": np.nan if nan_metrics else theta[name],
                     "rms_theta_dot": np.nan if nan_metrics else 0.1,
                     "effort": np.nan if nan_metrics else 2.0}
                )  # fmt: skip
    return with_episode_defaults(pd.DataFrame(rows))[list(EPISODE_COLUMNS)].astype(EPISODE_COLUMNS)


def _write_run(root: Path, episodes: pd.DataFrame, agents: list[dict]) -> Path:
    run = root / "shaping"
    run.mkdir(parents=True)
    manifest = {
        "study": "shaping",
        "spec": {"name": "shaping", "seeds": sorted(set(episodes["train_seed"])),
                 "env": {"id": "robustlab/ContinuousCartPole-v1"}, "agents": agents,
                 "eval": {"episodes": int(episodes["episode"].max()) + 1}, "sweeps": []},
    }  # fmt: skip
    (run / "manifest.json").write_text(json.dumps(manifest))
    episodes.to_parquet(run / "episodes.parquet")
    return run


def test_shaping_pairs_each_variant_with_the_unshaped_agent_of_its_algorithm():
    assert behaviour.shaping_pairs(SHAPING_AGENTS) == [
        ("ppo-position", "ppo-survival"),
        ("ppo-angle", "ppo-survival"),
        ("reinforce-quadratic", "reinforce-survival"),
    ]
    assert behaviour.shaping_pairs(SHAPING_AGENTS[:1] + SHAPING_AGENTS[2:3]) == []


def test_shaping_table_pairs_seeds_and_episodes():
    table = behaviour.shaping_table(_shaping_episodes(5, 20), SHAPING_AGENTS)
    assert list(table.columns) == behaviour.COLUMNS
    row = table[(table["variant"] == "ppo-position") & (table["metric"] == "rms_x")].iloc[0]
    # the episode draws cancel in the pairs and the seed effects average to 0
    assert row["diff"] == pytest.approx(0.05 - 0.4)
    assert row["diff_kind"] == "interval" and row["change"] == "lower"
    assert (row["n_seeds"], row["n_episodes"]) == (5, 100)
    angle = table[(table["variant"] == "ppo-angle") & (table["metric"] == "success")].iloc[0]
    assert angle["diff"] == pytest.approx(-0.25) and angle["diff_text"] == "all 5 seeds at -25%"
    assert angle["change"] == "lower on every seed"
    assert angle["variant_failures"] == "success 75%, position 25%"
    quad = table[(table["variant"] == "reinforce-quadratic") & (table["metric"] == "rms_x")]
    assert quad["change"].iloc[0] == "higher"  # 0.31 against 0.30


def test_below_five_seeds_the_change_is_read_from_every_seed():
    table = behaviour.shaping_table(_shaping_episodes(3, 10), SHAPING_AGENTS)
    row = table[(table["variant"] == "ppo-position") & (table["metric"] == "rms_x")].iloc[0]
    assert row["diff_kind"] == "label" and row["diff_text"].startswith("below 5 seeds")
    assert row["change"] == "lower on every seed"


def test_shaping_findings_answer_whether_the_oscillation_was_removed():
    table = behaviour.shaping_table(_shaping_episodes(5, 20), SHAPING_AGENTS)
    lines = behaviour.shaping_findings(table)
    assert lines[0].startswith(
        "Did reward shaping remove the oscillation the lab report worried about? No: no shaped "
        "variant has RMS cart position and RMS pole angle lower than its unshaped baseline."
    )
    assert "RMS cart position lower than the unshaped baseline for 1 of 3: ppo-position" in lines[0]
    assert lines[1] == "Survival fell with shaping (nominal success): ppo-angle (100% → 75%)."
    # computed from the table, not written down: a variant lowering both says yes
    both = dict(RMS_X, **{"ppo-angle": 0.1})
    table = behaviour.shaping_table(_shaping_episodes(5, 20, both), SHAPING_AGENTS)
    assert behaviour.shaping_findings(table)[0].startswith(
        "Did reward shaping remove the oscillation the lab report worried about? Yes for "
        "ppo-angle: RMS cart position and RMS pole angle lower than the unshaped baseline."
    )


def test_competence_leaves_failing_seeds_out_of_the_pairs():
    episodes = _shaping_episodes(5, 20)
    competent = {(a["name"], s) for a in SHAPING_AGENTS for s in range(5)} - {
        ("ppo-position", 0),
        ("ppo-position", 1),
    }
    table = behaviour.shaping_table(episodes, SHAPING_AGENTS, competent)
    row = table[(table["variant"] == "ppo-position") & (table["metric"] == "rms_x")].iloc[0]
    assert row["n_seeds"] == 3 and row["variant_competent"] == 3 and row["variant_seeds"] == 5
    none = {p for p in competent if p[0] != "ppo-position"}
    table = behaviour.shaping_table(episodes, SHAPING_AGENTS, none)
    row = table[(table["variant"] == "ppo-position") & (table["metric"] == "rms_x")].iloc[0]
    assert row["change"] == "no paired seeds"


def test_behaviour_table_without_state_metrics_or_with_one_agent():
    """REVIEW: ``need at least one item to resample, got n=0`` crashed ``_behaviour_section``."""
    nan = _shaping_episodes(3, 10, nan_metrics=True)
    table = tables.behaviour_table(nan)
    assert (table["kind"] == "not recorded").all() and table["mean"].isna().all()
    one = _shaping_episodes(3, 10)
    one = one[one["agent"] == "ppo-survival"]
    one.loc[one["episode"] == 3, "rms_x"] = np.nan  # a missing episode, not a zero
    table = tables.behaviour_table(one).set_index("metric")
    assert table.loc["rms_x", "n_episodes"] == 27
    assert table.loc["rms_x", "text"].startswith("below 5 seeds: the seed range")
    lqr = tables.behaviour_table(_shaping_episodes(3, 10)).set_index(["agent", "metric"])
    assert lqr.loc[("lqr", "rms_x"), "ci_over"] == "episodes"


def test_tradeoff_figure_has_a_point_per_agent_and_arrows():
    episodes = _shaping_episodes(5, 20)
    table = behaviour.shaping_table(episodes, SHAPING_AGENTS)
    order = behaviour.shaping_order(table, episodes)
    assert order[-1] == "lqr"
    points = behaviour.tradeoff_points(episodes, order)
    assert set(points["bar"]) == {"95% t over seeds", "95% t over episodes"}
    pairs = list(dict.fromkeys(zip(table["variant"], table["baseline"], strict=True)))
    fig = behaviour.tradeoff_figure(points, pairs)
    assert [ax.get_xlabel() for ax in fig.axes] == ["RMS cart position (m)", "RMS pole angle (rad)"]
    assert len(fig.axes[0].texts) == 3  # one arrow per pair


def test_a_shaping_report_leads_with_behaviour_against_survival(tmp_path):
    run = _write_run(tmp_path / "runs", _shaping_episodes(5, 20), SHAPING_AGENTS)
    out = build_report(run, tmp_path / "report", reps=50)
    text = (out / "report.md").read_text()
    findings = text.split("## ")[1]
    assert "Did reward shaping remove the oscillation" in findings.split("\n- ")[1]
    shaping = pd.read_csv(out / "tables" / "shaping.csv")
    assert set(shaping["variant"]) == {"ppo-position", "ppo-angle", "reinforce-quadratic"}
    assert (out / "figures" / "shaping_tradeoff.png").exists()
    # ppo-angle fails the gate (75% success): kept out of the behaviour pairs, not out of survival
    assert "for want of a competent seed paired with a competent baseline seed: ppo-angle." in text
    assert "Survival fell with shaping (nominal success): ppo-angle (100% → 75%)." in text


def test_review_behaviour_section_survives_one_agent_and_nan_metrics(tmp_path):
    episodes = _shaping_episodes(3, 10, nan_metrics=True)
    episodes = episodes[episodes["agent"] == "ppo-survival"]
    run = _write_run(tmp_path / "runs", episodes, SHAPING_AGENTS[1:2])
    out = build_report(run, tmp_path / "report", reps=50)
    assert "This env records no behaviour metrics" in (out / "report.md").read_text()


def test_review_behaviour_section_survives_one_agent_with_one_seed(tmp_path):
    episodes = _shaping_episodes(1, 10)
    episodes = episodes[episodes["agent"] == "ppo-survival"]
    run = _write_run(tmp_path / "runs", episodes, SHAPING_AGENTS[1:2])
    out = build_report(run, tmp_path / "report", reps=50)
    table = pd.read_csv(out / "tables" / "behaviour_nominal.csv")
    assert (table["n_seeds"] == 1).all() and table["mean"].notna().all()
    assert (out / "figures" / "behaviour_nominal.png").exists()


def test_a_lower_success_the_seeds_cannot_separate_is_still_said():
    """One of 3 seeds fails: the mean falls, the seed range holds 0, and the summary says both."""
    episodes = _shaping_episodes(3, 10)
    angle = episodes["agent"] == "ppo-angle"
    episodes.loc[angle, "success"] = True
    episodes.loc[angle & (episodes["train_seed"] == 2), "success"] = False
    table = behaviour.shaping_table(episodes, SHAPING_AGENTS)
    lines = behaviour.shaping_findings(table)
    assert "No shaped variant's nominal success is clearly lower than its baseline's" in lines[1]
    assert lines[2].startswith(
        "Lower nominal success, but not clearly with these seeds: ppo-angle 67% against 100% "
        "(paired difference per seed: below 5 seeds: the seed range"
    )
