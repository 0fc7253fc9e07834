"""Budgets in one currency (issue 13 item 8, REVIEW findings 11 and 12)."""

from __future__ import annotations

import pandas as pd
import pytest

from robustlab.report import budgets, figures
from robustlab.report.load import read_run
from robustlab.results import CURVE_COLUMNS


def _curve(agent: str, algo: str, seeds: int, steps_per_episode: int, episodes: int = 10):
    rows = [
        ("s", agent, algo, seed, e, (e + 1) * steps_per_episode * (seed + 1), float(e))
        for seed in range(seeds)
        for e in range(episodes)
    ]
    return pd.DataFrame(rows, columns=list(CURVE_COLUMNS)).astype(CURVE_COLUMNS)


AGENTS = [
    {"name": "ppo", "algo": "ppo", "settings": {"timesteps": 50_000,
     "hyperparams": {"n_steps": 64, "learning_rate": 0.001}}},
    {"name": "sac", "algo": "sac", "settings": {"timesteps": 30_000}},
    {"name": "reinforce", "algo": "reinforce", "settings": {"episodes": 2000,
     "baseline": {"kind": "constant", "value": 50}}},
    {"name": "lqr", "algo": "lqr", "settings": {}},
]  # fmt: skip


def test_every_learning_curve_counts_environment_steps(run_dir):
    """REINFORCE's curve too has ``timesteps``: every agent can share one steps axis."""
    curves = read_run(run_dir).curves
    assert set(curves["algorithm"]) == {"reinforce", "ppo", "sac"}
    for _, mine in curves.groupby("agent"):
        assert budgets.has_steps_axis(mine)
    broken = curves.assign(timesteps=0)
    assert not budgets.has_steps_axis(broken)


def test_budget_table_states_budgets_steps_used_and_changed_settings():
    curves = pd.concat([_curve("ppo", "ppo", 3, 100), _curve("reinforce", "reinforce", 3, 50)])
    table = budgets.budget_table(curves, AGENTS, {"id": "robustlab/ContinuousCartPole-v1"})
    table = table.set_index("agent")
    assert list(table.reset_index().columns) == budgets.COLUMNS
    assert table.loc["ppo", "budget"] == "50,000 steps"
    assert table.loc["ppo", "budget_steps"] == 50_000
    assert table.loc["reinforce", "budget"] == "2,000 episodes ≤ 1,000,000 steps at 500 per episode"
    assert table.loc["reinforce", "budget_steps"] == 1_000_000
    assert table.loc["lqr", "budget"] == "designed on the model: no environment steps"
    # steps used: the last point of each seed's curve (1000, 2000, 3000 for ppo)
    ppo = table.loc["ppo"]
    assert (ppo["steps_min"], ppo["steps_median"], ppo["steps_max"]) == (1000, 2000, 3000)
    assert table.loc["reinforce", "steps_median"] == 1000
    assert pd.isna(table.loc["sac", "steps_median"]) and table.loc["sac", "n_seeds"] == 0
    assert table.loc["sac", "tuning"] == "tuning effort not stated in the study file"
    assert table.loc["ppo", "tuning"] == (
        "tuning effort not stated in the study file; settings changed from the defaults: "
        "hyperparams.n_steps = 64, hyperparams.learning_rate = 0.001"
    )
    assert (
        table.loc["reinforce", "changed_settings"]
        == "baseline.kind = constant; baseline.value = 50.0"
    )


def test_episode_budget_uses_the_agents_episode_length():
    agent = [{"name": "r", "algo": "reinforce", "settings": {"episodes": 10},
              "env": {"id": "robustlab/CartPole-v1", "max_episode_steps": 200}}]  # fmt: skip
    table = budgets.budget_table(pd.DataFrame(columns=list(CURVE_COLUMNS)), agent)
    assert table["budget_steps"].iloc[0] == 2000


def test_review_11_budget_lines_say_how_far_apart_budgets_are():
    curves = pd.concat([_curve("ppo", "ppo", 3, 100), _curve("reinforce", "reinforce", 3, 2000)])
    lines = budgets.budget_lines(budgets.budget_table(curves, AGENTS))
    assert lines[0] == (
        "Budgets differ: the learned agents used from 2000 (ppo) to 40k (reinforce) environment "
        "steps (medians over seeds), 20× apart; compare them on the common steps axis of the "
        "figure below."
    )
    assert lines[1].startswith("Equal tuning effort cannot be judged: the study file does not")
    assert "on their algorithm's default settings: sac, lqr." in lines[1]
    assert "ppo (hyperparams.n_steps = 64, hyperparams.learning_rate = 0.001)" in lines[1]


def test_review_12_learning_curves_share_one_steps_axis_without_episode_counts(run_dir):
    curves = read_run(run_dir).curves
    fig = figures.learning_curve_figure(curves)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "environment steps"
    assert ax.get_title() == "Learning curves of 3 agents against environment steps (3 seeds each)"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["reinforce_b50", "ppo", "sac"]
    one = figures.learning_curve_figure(curves[curves["agent"] == "ppo"])
    assert one.axes[0].get_title() == "ppo: learning curves (3 seeds)"
    assert "episodes each" not in one.axes[0].get_title()
    labels = [t.get_text() for t in one.axes[0].get_legend().get_texts()]
    assert labels == ["mean over seeds", "range over 3 seeds"]


def test_learning_band_is_a_t_interval_from_five_seeds():
    import numpy as np

    grid = np.vstack([np.full(4, v) for v in [1.0, 2.0, 3.0, 4.0, 5.0]])
    lo, hi, what = figures._seed_band(grid)
    assert hi[0] - 3 == pytest.approx(3 - lo[0])
    assert what == "95% t-interval over seeds"
    assert lo[0] == pytest.approx(3 - 2.776445 * np.sqrt(2.5) / np.sqrt(5), abs=1e-5)
    assert figures._seed_band(grid[:3])[2] == "range over 3 seeds"


def test_budgets_in_the_report(report_dir):
    table = pd.read_csv(report_dir / "tables" / "budgets.csv")
    assert list(table["agent"]) == ["reinforce_b50", "ppo", "sac", "lqr"]
    text = (report_dir / "report.md").read_text()
    assert "Training budget and environment steps used" in text
    assert "figures/learning_all.png" in text
    assert "≥" not in text.split("## Learning curves")[-1].split("## ")[0]


def test_an_external_policy_has_no_budget_and_no_tuning_here():
    agent = [{"name": "mine", "algo": "sb3", "settings": {"path": "/x/m.zip", "class": "PPO"}}]
    row = budgets.budget_table(pd.DataFrame(columns=list(CURVE_COLUMNS)), agent).iloc[0]
    assert row["budget"] == "trained elsewhere: its environment steps are not known here"
    assert pd.isna(row["budget_steps"])
    assert row["changed_settings"] == ""  # path and class say where it comes from, not tuning


def test_competence_counts_the_steps_training_recorded_not_the_last_finished_episode(tmp_path):
    import json

    from robustlab.report.load import read_trained_steps

    seed_dir = tmp_path / "models" / "ppo" / "seed_0"
    seed_dir.mkdir(parents=True)
    (seed_dir / "policy.json").write_text(json.dumps({"training": {"train_steps": 10240}}))
    models = {"ppo": {"0": "models/ppo/seed_0"}, "lqr": {"0": "models/lqr/seed_0"}}
    trained = read_trained_steps(tmp_path, models)
    assert trained == {("ppo", 0): 10240}  # LQR records nothing and has no folder here
    from robustlab.study.competence import competence_table

    episodes = pd.DataFrame(
        {"agent": "ppo", "algorithm": "ppo", "train_seed": 0, "condition": "nominal",
         "kind": "sweep", "success": [True] * 10, "return": 500.0}
    )  # fmt: skip
    curve = _curve("ppo", "ppo", 1, 987)  # its last finished episode ends at 9870 steps
    gate = {"metric": "success", "threshold": 0.9}
    assert competence_table(episodes, gate, curves=curve)["train_steps"].iloc[0] == 9870
    table = competence_table(episodes, gate, curves=curve, trained_steps=trained)
    assert table["train_steps"].iloc[0] == 10240


def test_steps_used_are_what_training_recorded_where_it_did():
    curves = _curve("ppo", "ppo", 2, 100)  # last finished episodes at 1000 and 2000 steps
    table = budgets.budget_table(
        curves, AGENTS[:1], trained_steps={("ppo", 0): 1024, ("ppo", 1): 2048}
    )
    row = table.iloc[0]
    assert (row["steps_min"], row["steps_max"]) == (1024, 2048)


def _tuned(name: str, algo: str, tried: int | None) -> dict:
    agent = {"name": name, "algo": algo, "settings": {}}
    if tried is not None:
        agent["tuning"] = {"settings_tried": tried, "record": "study file, tuning record"}
    return agent


def _tuning_table(*agents: dict) -> pd.DataFrame:
    return budgets.budget_table(pd.DataFrame(columns=list(CURVE_COLUMNS)), list(agents))


def test_equal_tuning_effort_is_claimed_only_when_every_learned_agent_states_the_same():
    equal = _tuning_table(
        _tuned("ppo", "ppo", 3), _tuned("sac", "sac", 3), _tuned("lqr", "lqr", None)
    )
    assert equal.set_index("agent").loc["ppo", "tuning"] == (
        "3 settings tried (record: study file, tuning record)"
    )
    assert budgets.budget_lines(equal)[-1] == (
        "Equal tuning effort, as the study file states it: every learned agent's settings were "
        "chosen from 3 settings tried on this task."
    )  # LQR, a design, states nothing and is not judged
    unequal = _tuning_table(_tuned("ppo", "ppo", 3), _tuned("sac", "sac", 1))
    assert budgets.budget_lines(unequal)[-1] == (
        "Unequal tuning effort, as the study file states it (settings tried per agent: ppo 3, "
        "sac 1): a difference between these agents may be one of tuning."
    )
    untuned = _tuning_table(_tuned("ppo", "ppo", 1), _tuned("sac", "sac", 1))
    assert budgets.budget_lines(untuned)[-1] == (
        "Equal tuning effort, as the study file states it: no learned agent was tuned on this "
        "task (each keeps the one setting it was given)."
    )
    silent = _tuning_table(_tuned("ppo", "ppo", 3), _tuned("sac", "sac", None))
    assert budgets.budget_lines(silent)[-1] == (
        "Equal tuning effort cannot be judged: the study file does not state it for sac. "
        "Settings tried, where stated: ppo 3."
    )
    assert silent.set_index("agent").loc["sac", "tuning"] == budgets.TUNING_NOT_STATED
