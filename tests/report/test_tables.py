"""Report tables: sample sizes, hand-checked cells, and the synthetic run's frames."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from robustlab.report import tables
from robustlab.report.load import read_run
from robustlab.results import EPISODE_COLUMNS, NOMINAL, with_episode_defaults


def tiny_episodes(returns: np.ndarray, agent: str = "a", condition: str = NOMINAL, level=np.nan):
    """Episode rows of one cell from a ``(n_seeds, n_episodes)`` array of returns."""
    n_seeds, n_eps = returns.shape
    seeds, eps = np.meshgrid(np.arange(n_seeds), np.arange(n_eps), indexing="ij")
    frame = pd.DataFrame(
        {
            "study": "t", "agent": agent, "algorithm": "ppo", "train_seed": seeds.ravel(),
            "kind": "sweep", "condition": condition, "condition_id": f"{condition}__{level}",
            "factor": "" if condition == NOMINAL else "std",
            "level": level, "factor_2": "", "level_2": np.nan, "episode": eps.ravel(),
            "return": returns.ravel().astype(float), "length": returns.ravel().astype(int),
            "success": returns.ravel() >= 500,
            "failure": np.where(returns.ravel() >= 500, "", "angle"),
            "rms_x": 0.1, "rms_x_dot": 0.2, "rms_theta": 0.01, "rms_theta_dot": 0.1, "effort": 3.0,
        }
    )  # fmt: skip
    return with_episode_defaults(frame).astype(EPISODE_COLUMNS)


@pytest.fixture(scope="module")
def run(run_dir):
    return read_run(run_dir)


def test_cell_summary_hand_computed_cell():
    episodes = tiny_episodes(np.array([[100, 500], [500, 500]]))
    row = tables.cell_summary(episodes, reps=500).iloc[0]
    assert row["mean"] == pytest.approx(400.0)
    assert row["std"] == pytest.approx(np.std([100, 500, 500, 500]))
    assert row["iqm"] == pytest.approx(500.0)  # trims 100 and one 500
    assert (row["n_seeds"], row["n_episodes"]) == (2, 4)
    assert row["success_rate"] == pytest.approx(0.75)
    # two seeds: below 5, so the seeds' range is printed, labelled, and is the table's bounds
    assert row["mean_text"] == "below 5 seeds: the seed range [300, 500] (2 seeds)"
    assert (row["mean_low"], row["mean_high"], row["mean_kind"]) == (300.0, 500.0, "label")
    assert row["ci_over"] == "seeds"


def test_cell_summary_uses_the_t_interval_on_seed_means_from_five_seeds():
    rng = np.random.default_rng(3)
    returns = rng.normal(300, 40, (6, 1)) + rng.normal(0, 20, (6, 10))
    row = tables.cell_summary(tiny_episodes(returns), reps=200).iloc[0]
    low, high = sps.t.interval(0.95, 5, loc=returns.mean(), scale=sps.sem(returns.mean(axis=1)))
    assert (row["mean_low"], row["mean_high"]) == (pytest.approx(low), pytest.approx(high))
    assert row["mean_kind"] == "interval" and row["mean_reason"].startswith("95% t-interval")


def test_cell_summary_is_reproducible_and_independent_of_other_cells():
    a = tiny_episodes(np.random.default_rng(0).uniform(0, 500, (6, 10)))
    b = tiny_episodes(np.random.default_rng(1).uniform(0, 500, (6, 10)), agent="b")
    alone = tables.cell_summary(a, reps=300, seed=5)
    together = tables.cell_summary(pd.concat([b, a], ignore_index=True), reps=300, seed=5)
    pd.testing.assert_frame_equal(alone, together[together["agent"] == "a"].reset_index(drop=True))


def test_cell_summary_of_the_run_states_n_for_every_cell(run):
    cells = tables.cell_summary(run.episodes, reps=200)
    n_conditions = 1 + 5 + 5 + 5 + 9 + 5 + 4
    assert len(cells) == 4 * n_conditions
    learned = cells[cells["agent"] != "lqr"]
    assert (learned["n_seeds"] == 3).all() and (learned["n_episodes"] == 60).all()
    p, lo, hi = cells["success_rate"], cells["success_low"], cells["success_high"]
    assert ((lo <= p + 1e-12) & (p <= hi + 1e-12)).all()
    assert cells["mean_text"].map(bool).all() and cells["success_text"].map(bool).all()


def sweep_frame(values: dict[float, float], n_seeds: int = 2, algorithm: str = "ppo"):
    rows = [tiny_episodes(np.full((n_seeds, 4), v), condition="s", level=lv)
            for lv, v in values.items()]  # fmt: skip
    nominal = tiny_episodes(np.full((n_seeds, 4), 500.0))
    return pd.concat([nominal, *rows], ignore_index=True).assign(algorithm=algorithm)


def test_sweep_analysis_means_over_the_levels_are_plain_means():
    curves, rob = tables.sweep_analysis(sweep_frame({0.0: 500.0, 1.0: 300.0, 4.0: 100.0}))
    r = rob.iloc[0]
    assert r["return_over_levels"] == pytest.approx(300.0)  # each level weighs the same
    assert r["kept"] == pytest.approx(0.6)
    assert r["kept_text"] == "all 2 seeds at 60%"
    np.testing.assert_allclose(curves["retained"], [1.0, 0.6, 0.2])
    assert not {"auc_return", "break_low", "break_high"} & set(rob.columns)


def test_sweep_analysis_of_a_deterministic_design_is_over_episodes():
    frame = sweep_frame({0.0: 500.0, 1.0: 300.0}, n_seeds=1, algorithm="lqr")
    frame.loc[frame["episode"] == 0, "return"] = 200.0
    _, rob = tables.sweep_analysis(frame)
    assert (rob["ci_over"] == "episodes").all()
    assert rob["kept_text"].iloc[0].endswith("over episodes")


def test_improvement_table_labels_both_statistics_and_corrects_with_holm(run):
    poi = tables.improvement_table(run.episodes, reps=300)
    assert set(poi["condition"]) == {
        NOMINAL, "sensor_noise", "obs_delay", "actuator_gain", "pole_length", "combined",
    }  # fmt: skip
    learned = poi[(poi["x"] == "ppo") & (poi["y"] == "sac")]
    assert set(learned["statistic"]) == {
        "P(X > Y) over runs (rliable, run level)",
        "P(X > Y) on the same episode (paired per episode)",
    }
    against = poi[(poi["x"] == "ppo") & (poi["y"] == "lqr")]
    assert set(against["ci_over"]) == {"learned seeds, then paired episodes"}
    assert (
        (poi["low"] <= poi["estimate"] + 1e-12) & (poi["estimate"] <= poi["high"] + 1e-12)
    ).all()
    assert (poi["corrected"] == "holm").all() and (poi["p_holm"] >= poi["p_value"] - 1e-12).all()
    assert (poi["significant"] == (poi["p_holm"] < 0.05)).all()
    nominal = poi[(poi["condition"] == NOMINAL) & (poi["x"] == "ppo") & (poi["y"] == "sac")]
    assert nominal["estimate"].to_list() == [pytest.approx(0.5)] * 2  # both survive: all ties


def test_a_deterministic_design_as_x_is_turned_round():
    lqr = sweep_frame({0.0: 400.0}, n_seeds=1, algorithm="lqr").assign(agent="lqr")
    ppo = sweep_frame({0.0: 300.0}, n_seeds=3).assign(agent="ppo")
    poi = tables.improvement_table(pd.concat([lqr, ppo], ignore_index=True), reps=200)
    rows = poi[poi["condition"] == "s"].set_index("statistic")
    assert rows.loc["mean difference (deterministic - learned)", "estimate"] == pytest.approx(100)
    assert rows.loc["P(deterministic > learned on the same episode)", "estimate"] == 1.0


def test_margins_failures_and_behaviour(run):
    margins = tables.margins_table(run.margins)
    assert list(margins["agent"]) == ["lqr"]
    assert margins["delay_margin_steps"].iloc[0] == pytest.approx(2.6)
    fail = tables.failure_table(run.episodes)
    shares = fail.drop(columns=["agent", "n_episodes"]).sum(axis=1)
    np.testing.assert_allclose(shares, 1.0)
    beh = tables.behaviour_table(run.episodes, reps=100)
    assert len(beh) == 4 * len(tables.BEHAVIOUR)
    assert ((beh["low"] <= beh["mean"] + 1e-12) & (beh["mean"] <= beh["high"] + 1e-12)).all()


@pytest.mark.parametrize("kind", ["float", "int", "bool"])
@pytest.mark.parametrize("shape", ["complete", "missing", "repeated", "nan", "one_row"])
def test_seed_episode_matrix_equals_the_pivot_table(kind, shape):
    rng = np.random.default_rng([len(kind), len(shape)])
    seeds, episodes = rng.permutation(5) * 7, rng.permutation(6) + 3
    frame = pd.DataFrame(
        [(s, e) for s in seeds for e in episodes], columns=["train_seed", "episode"]
    ).sample(frac=1.0, random_state=1)
    values = {
        "float": rng.normal(100, 50, len(frame)),
        "int": rng.integers(0, 500, len(frame)),
        "bool": rng.random(len(frame)) < 0.5,
    }[kind]
    frame["v"] = values
    if shape == "missing":
        frame = frame.drop(frame.index[[0, 5, 9]])
    elif shape == "repeated":
        frame = pd.concat([frame, frame.iloc[:4].assign(v=frame["v"].iloc[4:8].to_numpy())])
    elif shape == "nan" and kind == "float":
        frame.loc[frame.index[[2, 3]], "v"] = np.nan
    elif shape == "one_row":
        frame = frame.iloc[:1]
    expected = tables._pivot_matrix(frame, "v")
    got = tables.seed_episode_matrix(frame, "v")
    assert got.dtype == expected.dtype == np.float64
    np.testing.assert_array_equal(got, expected)  # NaN-free, so bit for bit
    # the same layout too: a row mean of a column-major copy sums in another order
    assert got.flags["C_CONTIGUOUS"]
    assert got.mean(axis=1).tobytes() == expected.mean(axis=1).tobytes()
    has_nan = shape == "nan" and kind == "float"
    numpy_path = shape != "repeated" and not has_nan
    assert (tables._unique_pairs_matrix(frame, "v") is not None) == numpy_path


def test_seed_episode_matrix_of_a_runner_cell_takes_the_numpy_path(run):
    episodes = run.episodes
    cell = episodes[(episodes["condition"] == NOMINAL)]
    cell = cell[cell["agent"] == cell["agent"].iloc[0]]
    matrix = tables._unique_pairs_matrix(cell, "return")
    assert matrix is not None
    np.testing.assert_array_equal(matrix, tables._pivot_matrix(cell, "return"))
    assert matrix.flags["C_CONTIGUOUS"]
