"""The summary's sentences: who is compared with whom."""

from __future__ import annotations

import pandas as pd

from robustlab.report import summary


def _overview(rows):
    return pd.DataFrame(rows, columns=["condition", "agent", "algorithm", "return_over_levels"])


def test_the_best_learned_agent_is_compared_with_the_best_classical_agent():
    overview = _overview(
        [
            ("obs_delay", "ppo", "ppo", 300.0),
            ("obs_delay", "sac", "sac", 200.0),
            ("obs_delay", "lqr", "lqr", 400.0),
            ("obs_delay", "lqg", "lqg", 450.0),
        ]
    )
    (line,) = summary.classical_gap_findings(overview)
    assert line == (
        "Under obs_delay, the best learned agent (ppo) has a mean return over the levels of 300 "
        "against 450 for lqg, the best classical agent here (67% of it)."
    )


def test_a_policy_made_elsewhere_is_not_called_learned():
    overview = _overview(
        [
            ("obs_delay", "mine", "sb3", 490.0),
            ("obs_delay", "ppo", "ppo", 300.0),
            ("obs_delay", "lqr", "lqr", 400.0),
        ]
    )
    (line,) = summary.classical_gap_findings(overview)
    assert "best learned agent (ppo)" in line
    only_external = overview[overview["agent"] != "ppo"]
    assert summary.classical_gap_findings(only_external) == []


def test_each_search_gets_one_sentence_per_side_most_robust_first():
    from robustlab.report import breaking

    medians = pd.DataFrame(
        {
            "agent": ["lqr", "ppo", "ppo"],
            "search": ["delay", "delay", "other"],
            "side": "high",
            "n_seeds": [1, 10, 10],
            "holds": [6.0, 4.0, 1.0],
            "breaks": [7.0, 5.0, 2.0],
            "breaks_low": [7.0, 2.0, 2.0],
            "breaks_high": [7.0, 6.0, 2.0],
            "interval": ["seeds' range", "order statistics 2 and 9 of 10", "x"],
        }
    )
    (line,) = breaking.search_findings(medians, ["delay"])
    assert line.startswith("Search delay: lqr holds at 6, breaks at 7; ppo holds at 4, breaks at 5")
    assert breaking.search_findings(medians.iloc[:0], ["delay"]) == []


def test_a_share_of_a_negative_nominal_return_is_never_printed():
    rows = pd.DataFrame(
        {
            "condition": "delay", "agent": ["sac", "ppo"], "algorithm": ["sac", "ppo"],
            "factor": "steps", "level_min": 0.0, "level_max": 4.0,
            "kept": [2.84, 2.57], "kept_text": ["284% [216%, 353%]", "257% [215%, 298%]"],
            "kept_kind": "interval", "return_over_levels": [-428.4, -433.3],
            "return_over_levels_text": ["-428.4 [-536.7, -320]", "-433.3 [-507.7, -359]"],
            "bracket": "",
        }
    )  # fmt: skip
    (line,) = summary.degradation_findings(rows)
    assert "%" not in line
    assert line.endswith(
        "highest first: sac mean return over the levels -428.4 [-536.7, -320]; ppo mean return "
        "over the levels -433.3 [-507.7, -359]."
    )
    positive = rows.assign(return_over_levels=[400.0, 300.0])
    assert "keeps the most of its nominal return: 284%" in summary.degradation_findings(positive)[0]


def test_a_saturation_sweep_has_no_nominal_level_and_so_no_bracket():
    from robustlab.report.breaking import sweep_nominal

    saturation = {"perturbation": "saturation", "factor": "force_limit", "arguments": {}}
    assert sweep_nominal(saturation, [2.0, 1.5, 1.0, 0.75], categorical=False) is None
    delay = {"perturbation": "obs_delay", "factor": "steps", "arguments": {}}
    assert sweep_nominal(delay, [0, 1, 2], categorical=False) == 0.0
    unknown = {"perturbation": "gone_from_the_registry", "factor": "x", "arguments": {}}
    assert sweep_nominal(unknown, [0.0, 0.5], categorical=False) == 0.0  # an old run's sweep
