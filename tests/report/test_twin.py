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


FIVE = [0, 1, 2, 3, 4]


def _episodes():
    rows = _rows("ppo-datasheet", FIVE, {"nominal": 500, "twin_real": 100})
    rows += _rows("ppo-identified", FIVE, {"nominal": 500, "twin_real": 300})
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
    ppo = closed.loc["ppo-identified"]
    assert ppo["gap_closed"] == pytest.approx(0.5) and ppo["verdict"] == ""
    assert (ppo["low"], ppo["high"]) == (pytest.approx(0.5), pytest.approx(0.5))
    assert (ppo["gain"], ppo["gap"], ppo["n_reference"], ppo["n_identified"]) == (200, 400, 5, 5)
    assert closed.loc["lqr-identified", "gap_closed"] == pytest.approx(1.0)
    assert closed.loc["lqr-identified", "n_identified"] == 1


def test_the_gap_closed_is_a_ratio_of_means_over_independent_seeds():
    # Seed i of the identified agent is another training run than seed i of the datasheet
    # agent: nothing pairs them. The datasheet agent's gap is 0 on seeds 0-3 and 400 on seed 4,
    # where a per-seed ratio would drop four seeds and divide by one.
    real = {0: 500, 1: 500, 2: 500, 3: 500, 4: 100}
    rows = _rows("ppo-datasheet", FIVE, {"nominal": 500, "twin_real": lambda s: real[s]})
    rows += _rows("ppo-identified", FIVE, {"nominal": 500, "twin_real": lambda s: 460 + 10 * s})
    closed = gap_closed(pd.DataFrame(rows), "twin_real", reps=400).iloc[0]
    # means: identified 480 on the plant, datasheet 420; datasheet gap 500 − 420 = 80
    assert closed["gap_closed"] == pytest.approx((480 - 420) / 80)
    assert closed["n_reference"] == closed["n_identified"] == 5
    assert closed["gap_low"] == 0, "a resample without seed 4 has no gap"
    assert closed["verdict"] == "gap not distinguishable from 0"
    assert np.isfinite(closed["gain_low"]) and closed["gain_low"] < closed["gain_high"]

    flat = _rows("sac-datasheet", FIVE, {"nominal": 500, "twin_real": 500})
    flat += _rows("sac-identified", FIVE, {"nominal": 500, "twin_real": 490})
    none = gap_closed(pd.DataFrame(flat), "twin_real", reps=100).iloc[0]
    assert none["verdict"] == "no gap to close" and np.isnan(none["gap_closed"])
    assert none["gain"] == pytest.approx(-10.0)

    few = _rows("sac-datasheet", [0, 1, 2], {"nominal": 500, "twin_real": 100})
    few += _rows("sac-identified", [0, 1, 2], {"nominal": 500, "twin_real": 300})
    three = gap_closed(pd.DataFrame(few), "twin_real", reps=100).iloc[0]
    assert three["gap_closed"] == pytest.approx(0.5) and np.isnan(three["low"])
    assert three["verdict"] == "fewer than 5 seeds: no interval"
    gap = reality_gap(pd.DataFrame(few), "twin_real").set_index("agent").loc["sac-datasheet"]
    assert gap["gap"] == pytest.approx(400.0) and np.isnan(gap["gap_low"])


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
    # the identified agent's competent seeds 0 and 1: (300 − 100) / (500 − 100)
    assert closed["gap_closed"] == pytest.approx(0.5) and closed["n_identified"] == 2
    all_closed = everything["gap_closed"].set_index("identified").loc["ppo-identified"]
    assert all_closed["gap_closed"] == pytest.approx((200 - 100) / (500 - 100))  # mean 200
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
