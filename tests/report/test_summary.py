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
