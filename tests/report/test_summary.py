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
