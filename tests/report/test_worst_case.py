"""The report's worst-case tables and figure, from a hand-made ``worst_cases.parquet``."""

import json
import math

import pandas as pd
import pytest

from robustlab.report.worst_case import (
    CSV_COLUMNS,
    candidates_figure,
    distance_comparison,
    read_worst_cases,
    worst_case_table,
)
from robustlab.results import WORST_CASE_RESULT_COLUMNS
from robustlab.study.worst_cases import carried_by, compare, worst_case_frame

FACTORS = ["sensor_noise.std", "obs_delay.steps", "drift.parameters.pole_mass.end"]


def _row(agent, seed, method, distance, worst_metric, beats=""):
    nearest = {} if math.isnan(distance) else dict(zip(FACTORS, [0.1, 2, 1.5], strict=True))
    direction = (0.5, 0.3, 0.25)
    return {
        "study": "s", "agent": agent, "algorithm": "ppo", "worst_case": "wc", "method": method,
        "train_seed": seed, "design_seed": seed, "optimiser_seed": 1,
        "factors": json.dumps(FACTORS), "metric": "success", "threshold": 0.5, "budget": 80,
        "n_evaluated": 3, "nominal_metric": 1.0, "worst_metric": worst_metric,
        "worst": json.dumps(dict(zip(FACTORS, [0.2, 6, 3.0], strict=True))),
        "distance": distance,
        "distance_status": "holds_everywhere" if math.isnan(distance) else "breaks",
        "nearest": json.dumps(nearest),
        "direction": json.dumps(dict(zip(FACTORS, direction, strict=True))),
        "carried_by": carried_by(FACTORS, direction),
        "beats_random": beats, "beats_random_worst": beats,
        "candidates": json.dumps(
            [[[0.0, 0, 1.0], 1.0], [[0.1, 2, 1.5], 0.25], [[0.2, 6, 3.0], worst_metric]]
        ),
    }  # fmt: skip


@pytest.fixture
def results():
    rows = [
        _row("ppo", s, m, d, w, "yes" if m == "cma" else "")
        for s, (d, w) in enumerate([(0.4, 0.0), (0.5, 0.1), (0.6, 0.0), (math.nan, 0.9)])
        for m in ("cma", "random")
    ]
    return worst_case_frame(rows)


def test_the_csv_has_the_issue_columns_and_one_per_factor(results):
    table = worst_case_table(results)
    assert list(table.columns[: len(CSV_COLUMNS)]) == list(CSV_COLUMNS)
    for factor in FACTORS:
        assert f"worst {factor}" in table.columns and f"nearest {factor}" in table.columns
    assert table["worst obs_delay.steps"].eq(6).all()
    assert table["competent"].all()


def test_distances_are_compared_over_competent_seeds_only(results):
    judged = pd.DataFrame(
        {"agent": ["ppo"] * 4, "_seed": [0, 1, 2, 3], "competent": [True, True, False, True]}
    )
    comparison = distance_comparison(worst_case_table(results, judged), seed=0, reps=200)
    cma = comparison[comparison.method == "cma"].iloc[0]
    assert cma["n_seeds"] == 3 and cma["n_broke"] == 2, "seed 2 is not competent; 3 never broke"
    assert cma["mean_distance"] == pytest.approx(0.45)
    assert cma["median_distance"] == pytest.approx(0.45)
    assert cma["low"] <= cma["mean_distance"] <= cma["high"]
    assert cma["beats_random"] == "yes 3 / tie 0 / no 0"
    assert comparison[comparison.method == "random"].iloc[0]["beats_random"] == ""


def test_the_figure_has_a_panel_per_pair_of_factors(results):
    figure = candidates_figure(results, "wc", "ppo")
    visible = [ax for ax in figure.axes if ax.get_visible() and ax.get_label() != "<colorbar>"]
    assert len(visible) == 3  # three factors: three pairs


def test_a_run_without_worst_cases_reads_empty(tmp_path, results):
    assert read_worst_cases(tmp_path).empty
    results.to_parquet(tmp_path / "worst_cases.parquet", index=False)
    back = read_worst_cases(tmp_path)
    assert list(back.columns) == list(WORST_CASE_RESULT_COLUMNS) and len(back) == 8


def test_carried_by_and_compare():
    assert carried_by(["a", "b"], (0.0, 0.5)) == "b 100%"
    assert carried_by(["a", "b"], ()) == ""
    assert compare(0.3, 0.4) == "yes" and compare(0.4, 0.4) == "tie" and compare(0.5, 0.4) == "no"
    assert compare(0.9, math.nan) == "yes", "a distance found beats none found"
    assert compare(math.nan, math.nan) == "tie"


def test_the_summary_gives_each_agents_distance_and_whether_the_method_beat_random(
    tmp_path, results
):
    from robustlab.report.worst_case import worst_case_findings

    results.to_parquet(tmp_path / "worst_cases.parquet", index=False)
    judged = pd.DataFrame({"agent": ["ppo"] * 4, "_seed": [0, 1, 2, 3], "competent": True})
    (line,) = worst_case_findings(tmp_path, judged, reps=200, seed=0)  # random gets no line
    assert line.startswith("Distance to failure in wc (cma; 1 is the box's edge")
    assert "(mean over seeds; 3 of 4 seeds broke in the box; cma beat random on 4)" in line
    assert worst_case_findings(tmp_path / "none", judged, reps=200, seed=0) == []
