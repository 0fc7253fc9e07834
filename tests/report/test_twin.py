"""The twin section's statistics on hand-made episode rows with known answers."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from robustlab.report.twin import (
    breaking_points,
    gap_closed,
    ladder,
    reality_gap,
    reference_plant,
    twin_tables,
)

PLANTS = {
    "twin_real": {"id": "robustlab/LabCartPoleTwinReal-v0", "params": {}},
    "twin_ideal": {"id": "robustlab/LabCartPoleTwin-v0", "params": {}},
    "twin_real_coulomb_2N": {
        "id": "robustlab/LabCartPoleTwinReal-v0",
        "params": {"coulomb_friction": 2.0},
    },
}


def _rows(agent, seeds, returns, success=None):
    """Episodes of ``agent``: ``returns`` maps condition -> return of every episode."""
    out = []
    for seed in seeds:
        for condition, value in returns.items():
            for episode in range(4):
                ok = True if success is None else success.get(condition, True)
                out.append(
                    {
                        "agent": agent,
                        "train_seed": seed,
                        "condition": condition,
                        "episode": episode,
                        "return": float(value(seed) if callable(value) else value),
                        "success": ok,
                    }
                )
    return out


def _episodes():
    rows = _rows("ppo-datasheet", [0, 1, 2], {"nominal": 500, "twin_real": 100})
    rows += _rows("ppo-identified", [0, 1, 2], {"nominal": 500, "twin_real": 300})
    rows += _rows("lqr-datasheet", [0], {"nominal": 500, "twin_real": 400})
    rows += _rows("lqr-identified", [0], {"nominal": 480, "twin_real": 500})
    return pd.DataFrame(rows)


def test_reality_gap_and_gap_closed_have_their_closed_form_values():
    episodes = _episodes()
    gap = reality_gap(episodes, "twin_real").set_index("agent")
    assert gap.loc["ppo-datasheet", "gap"] == pytest.approx(400.0)
    assert gap.loc["lqr-identified", "gap"] == pytest.approx(-20.0)
    closed = gap_closed(episodes, "twin_real").set_index("identified")
    # (300 − 100) / (500 − 100) = 0.5 on every seed; (500 − 400) / (500 − 400) = 1
    assert closed.loc["ppo-identified", "gap_closed"] == pytest.approx(0.5)
    assert (closed.loc["ppo-identified", "low"], closed.loc["ppo-identified", "high"]) == (
        pytest.approx(0.5),
        pytest.approx(0.5),
    )
    assert closed.loc["lqr-identified", "gap_closed"] == pytest.approx(1.0)


def test_the_ladder_brackets_the_breaking_friction_per_seed():
    assert reference_plant(PLANTS) == "twin_real" and reference_plant({}) is None
    rungs = ladder(PLANTS, "twin_real")
    assert rungs == [("twin_real", 0.5), ("twin_real_coulomb_2N", 2.0)]
    rows = _rows(
        "a",
        [0],
        {"twin_real": 500, "twin_real_coulomb_2N": 10},
        success={"twin_real": True, "twin_real_coulomb_2N": False},
    )
    out = breaking_points(pd.DataFrame(rows), rungs)
    assert out.to_dict("records") == [
        {"agent": "a", "train_seed": 0, "holds_N": 0.5, "breaks_N": 2.0}
    ]
    tables = twin_tables(_episodes(), PLANTS, reps=100)
    assert set(tables) == {"reality_gap", "gap_closed", "twin_breaking_points", "twin_below_gate"}
    assert np.isnan(tables["twin_breaking_points"]["breaks_N"]).all()  # nothing broke


def test_seeds_below_the_competence_gate_are_left_out_and_shown_apart():
    rows = _rows("ppo-datasheet", [0, 1, 2], {"nominal": 500, "twin_real": 100})
    rows += _rows("ppo-identified", [0, 1], {"nominal": 500, "twin_real": 300})
    # seed 2 of the identified agent did not learn: its 0 on the plant would drag the mean
    rows += _rows("ppo-identified", [2], {"nominal": 20, "twin_real": 0})
    episodes = pd.DataFrame(rows)
    judged = pd.DataFrame(
        {
            "agent": ["ppo-datasheet"] * 3 + ["ppo-identified"] * 3,
            "_seed": [0, 1, 2, 0, 1, 2],
            "competent": [True, True, True, True, True, False],
        }
    )
    everything = twin_tables(episodes, PLANTS, reps=200)
    gated = twin_tables(episodes, PLANTS, reps=200, judged=judged)
    closed = gated["gap_closed"].set_index("identified").loc["ppo-identified"]
    # seeds 0 and 1 paired: (300 − 100) / (500 − 100) on each
    assert closed["gap_closed"] == pytest.approx(0.5) and closed["n"] == 2
    all_closed = everything["gap_closed"].set_index("identified").loc["ppo-identified"]
    assert all_closed["gap_closed"] == pytest.approx((0.5 + 0.5 - 0.25) / 3)
    gap = gated["reality_gap"].set_index("agent")
    assert gap.loc["ppo-identified", "n_seeds"] == 2
    assert gap.loc["ppo-identified", "R_real"] == pytest.approx(300.0)
    below = gated["twin_below_gate"]
    assert below.to_dict("records") == [
        {"agent": "ppo-identified", "train_seed": 2, "R_sim": 20.0, "R_real": 0.0}
    ]
    assert set(gated["twin_breaking_points"]["train_seed"][
        gated["twin_breaking_points"]["agent"] == "ppo-identified"]) == {0, 1}  # fmt: skip
    assert everything["twin_below_gate"].empty
