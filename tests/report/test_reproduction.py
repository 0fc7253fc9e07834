"""Reproduction against a single run (issue 13 item 7, REVIEW finding 3)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from robustlab.report import reproduction as repro
from robustlab.results import EPISODE_COLUMNS, NOMINAL

LAB_B50 = [304.82, 500.0, 430.18, 106.25, 500.0]
"""Per-seed test means of REINFORCE b = 50 in a 5-seed run of the lab study (5 seeds × 100
episodes, 2026-12-13, before the run that ships today's ``reports/lab_reproduction``)."""
LAB_B20 = [289.87, 190.07, 153.37, 271.32, 163.27]
"""Per-seed test means of REINFORCE b = 20 in the same 5-seed run."""
CARTPOLE = (0.0, 500.0)


def _episodes(agent: str, algo: str, seed_means, n_episodes: int = 4) -> pd.DataFrame:
    """Nominal rows whose per-seed mean return is exactly ``seed_means`` (spread ±1 per episode)."""
    rows = []
    spread = np.linspace(-1, 1, n_episodes) if n_episodes > 1 else np.zeros(1)
    for seed, mean in enumerate(seed_means):
        clip = min(mean, 500.0 - mean, 1.0)
        for e, d in enumerate(spread):
            ret = mean + clip * d
            rows.append(
                {"study": "s", "agent": agent, "algorithm": algo, "train_seed": seed,
                 "kind": "sweep", "condition": NOMINAL, "factor": "", "level": np.nan,
                 "factor_2": "", "level_2": np.nan, "episode": e, "return": ret,
                 "length": round(ret), "success": ret >= 500,
                 "failure": "" if ret >= 500 else "angle",
                 "rms_x": 0.1, "rms_x_dot": 0.1, "rms_theta": 0.01, "rms_theta_dot": 0.1,
                 "effort": 1.0}
            )  # fmt: skip
    frame = pd.DataFrame(rows)
    return frame[[c for c in EPISODE_COLUMNS if c in frame]].astype(
        {c: t for c, t in EPISODE_COLUMNS.items() if c in frame}
    )


def _agent(name: str, algo: str, ref: float, **extra) -> dict:
    return {"name": name, "algo": algo, "reference": {"return_mean": ref, "source": "lab", **extra}}


def test_lab_b50_and_b20_against_the_lab_single_runs_are_uninformative():
    """The lab's REINFORCE b = 50 scored 500 and b = 20 scored 284.85, one run each.

    b = 50: five seed means of that run (304.82, 500, 430.18, 106.25, 500) have s = 166.7, so the
    t prediction interval for one new run, 368.25 ± 2.776 · 166.7 · sqrt(1.2) = [-139, 876],
    clipped to the return range, is all of [0, 500]: whatever one run scores lies in it. The
    reference 500 lies inside, and 2 of 5 seeds reach it, but the verdict is "uninformative":
    five seeds this far apart cannot tell a typical run from a lucky one.
    b = 20: s = 63.0 gives [22.05, 405.1], 383 wide, 77% of the 0-500 range: again
    "uninformative", with the reference inside and 1 of 5 seeds (289.87) above it. Neither is
    "not reproduced", which is what the old test (a single run against the interval of a mean:
    [224.7, 486] for b = 50) said.
    """
    b50 = repro.prediction_interval(LAB_B50, CARTPOLE)
    assert b50["kind"] == "interval"
    assert (b50["low"], b50["high"], b50["width"]) == (0.0, 500.0, 500.0)
    assert repro.verdict(500.0, b50, CARTPOLE)[0] == "uninformative"
    b20 = repro.prediction_interval(LAB_B20, CARTPOLE)
    assert b20["low"] == pytest.approx(22.0467, abs=1e-3)
    assert b20["high"] == pytest.approx(405.1133, abs=1e-3)
    assert b20["width"] == pytest.approx(383.0665, abs=1e-3)
    word, reason = repro.verdict(284.85, b20, CARTPOLE)
    assert word == "uninformative"
    assert reason == (
        "the prediction interval [22.05, 405.1] covers 77% of the metric's range [0, 500] (more "
        "than 50%): one new run could score almost anything; the reference 284.85 lies inside it"
    )
    episodes = pd.concat(
        [_episodes("b50", "reinforce", LAB_B50), _episodes("b20", "reinforce", LAB_B20)]
    )
    agents = [_agent("b50", "reinforce", 500.0), _agent("b20", "reinforce", 284.85)]
    table = repro.reproduction_table(episodes, agents, {"id": "robustlab/CartPoleLab-v0"})
    table = table.set_index("agent")
    assert list(table["verdict"]) == ["uninformative", "uninformative"]
    assert table.loc["b50", "seed_means"] == "304.8; 500; 430.2; 106.2; 500"
    assert table.loc["b50", "share_at_or_above"] == pytest.approx(2 / 5)
    assert table.loc["b20", "share_at_or_above"] == pytest.approx(1 / 5)
    assert bool(table.loc["b50", "reference_inside"]) and bool(table.loc["b20", "reference_inside"])
    assert list(table.reset_index().columns) == repro.COLUMNS


def test_consistent_and_inconsistent_when_the_interval_is_narrow():
    tight = [480.0, 490.0, 500.0, 495.0, 485.0]
    pi = repro.prediction_interval(tight, CARTPOLE)
    assert pi["width"] < 0.5 * 500
    assert repro.verdict(490.0, pi, CARTPOLE)[0] == "consistent"
    word, reason = repro.verdict(300.0, pi, CARTPOLE)
    assert word == "inconsistent"
    assert reason == "the reference 300 lies below the prediction interval for one new run"


def test_below_five_seeds_the_seed_range_is_printed_instead():
    pi = repro.prediction_interval([100.0, 300.0, 200.0], CARTPOLE)
    assert pi["kind"] == "seed range" and np.isnan(pi["low"])
    assert pi["text"] == (
        "below 5 seeds: the seed range [100, 300] (3 seeds; a new run falls inside with "
        "probability 50% if runs are exchangeable)"
    )
    assert repro.verdict(200.0, pi, CARTPOLE) == ("uninformative", pi["text"])


def test_prediction_interval_rejects_bad_input():
    with pytest.raises(ValueError, match="seed_means must be a non-empty 1-d array of finite"):
        repro.prediction_interval([], CARTPOLE)
    with pytest.raises(ValueError, match="seed_means must be a non-empty 1-d array of finite"):
        repro.prediction_interval([1.0, np.nan], CARTPOLE)


def test_review_3_a_range_over_seeds_is_the_min_and_max_of_seed_means():
    """REVIEW 3: "b = 50 ranges from about 225 to 486 across seeds" quoted the interval of the
    mean as if it were a range over seeds. The only range printed is min/max of seed means."""
    episodes = _episodes("b50", "reinforce", LAB_B50)
    table = repro.reproduction_table(episodes, [_agent("b50", "reinforce", 500.0)])
    text = " ".join(repro.reproduction_lines(table))
    text += " " + repro.reproduction_display(table).to_string()
    assert "range 106.2 to 500" in text
    for quoted in ("224.7", "225", "486"):
        assert quoted not in text
    row = table.iloc[0]
    assert (row["seed_min"], row["seed_max"]) == (pytest.approx(106.25), pytest.approx(500.0))


def test_every_declared_agent_is_reported_competent_or_not():
    failing = _episodes("weak", "reinforce", [20.0, 30.0, 25.0, 22.0, 28.0])
    table = repro.reproduction_table(failing, [_agent("weak", "reinforce", 68.64)])
    assert list(table["agent"]) == ["weak"]
    assert table["verdict"].iloc[0] == "inconsistent"  # 68.64 above [12.46, 37.54]


def test_a_deterministic_design_is_predicted_over_episodes():
    ep = _episodes("lqr", "lqr", [400.0] * 3, n_episodes=50)
    table = repro.reproduction_table(ep, [_agent("lqr", "lqr", 400.1, episodes=100)])
    row = table.iloc[0]
    assert row["pi_method"].startswith("95% t prediction interval for a new 100-episode test")
    assert row["verdict"] == "consistent" and row["pi_width"] < 0.5


def test_return_range_from_the_env():
    assert repro.return_range({"id": "robustlab/CartPole-v1"}) == (0.0, 500.0)
    assert repro.return_range({"id": "robustlab/CartPoleLab-v0", "max_episode_steps": 200}) == (
        0.0,
        200.0,
    )
    assert repro.return_range({"id": "Pendulum-v1"}) is None
    pi = repro.prediction_interval([-900.0, -200.0, -500.0, -150.0, -300.0], None)
    assert pi["low"] < -900 and repro.verdict(-400.0, pi, None)[0] == "consistent"


def test_reproduction_csv_and_summary_in_the_report(report_dir):
    table = pd.read_csv(report_dir / "tables" / "reproduction.csv")
    assert list(table.columns) == repro.COLUMNS
    assert set(table["verdict"]) <= set(repro.VERDICTS)
    text = (report_dir / "report.md").read_text()
    assert "95% prediction interval for one new run" in text
    assert "Reproduction of 3 single-run reference values" in text


TIGHT = [100.0, 102.0, 98.0, 101.0, 99.0]
"""Seed means with mean 100 and s = 1.581: the 95% prediction interval for one new run is
100 ± 2.776 · 1.581 · sqrt(1.2) = [95.19, 104.81]; at 99% (Bonferroni for 5) ± 4.604 · … =
[92.03, 107.97]."""


def _setting(setting: str, refs: list[float], means: list[list[float]]):
    agents = [
        _agent(f"{setting}-{i}", "reinforce", ref, setting=setting) for i, ref in enumerate(refs)
    ]
    episodes = pd.concat(
        [_episodes(a["name"], "reinforce", m) for a, m in zip(agents, means, strict=True)]
    )
    return agents, episodes


def test_a_setting_gets_one_joint_verdict_at_the_bonferroni_level():
    """Five references per setting. In "faithful" every reference lies inside its interval, one
    of them (106) only at the Bonferroni level 99%: alone at 95% it would be "inconsistent",
    which a faithful setting of five suffers with probability up to 23%. In "off" one reference
    (150) lies outside even the 99% interval, so the setting is inconsistent, naming it. In
    "vague" one agent's seeds cover the return range and none is outside: uninformative."""
    refs = [106.0, 100.0, 101.0, 99.0, 100.0]
    a1, e1 = _setting("faithful", refs, [TIGHT] * 5)
    a2, e2 = _setting("off", [150.0, *refs[1:]], [TIGHT] * 5)
    a3, e3 = _setting("vague", refs, [LAB_B50, *[TIGHT] * 4])
    agents, episodes = a1 + a2 + a3, pd.concat([e1, e2, e3])
    env = {"id": "robustlab/CartPoleLab-v0"}

    alone = repro.reproduction_table(episodes, agents, env).set_index("agent")
    assert alone.loc["faithful-0", "verdict"] == "inconsistent"  # 106 > 104.81 at 95%
    assert alone.loc["faithful-0", "setting"] == "faithful"

    table = repro.setting_table(episodes, agents, env).set_index("setting")
    assert list(table.columns) == repro.SETTING_COLUMNS[1:]
    assert list(table.index) == ["faithful", "off", "vague"]
    assert table["member_confidence"].tolist() == pytest.approx([0.99] * 3)
    assert table.loc["faithful", "n_consistent"] == 5
    assert table.loc["faithful", "joint_verdict"] == "consistent"
    assert "faithful-0 [92.03, 108] (width 15.95)" in table.loc["faithful", "member_intervals"]
    assert table.loc["off", "joint_verdict"] == "inconsistent"
    assert table.loc["off", "inconsistent"] == "off-0"
    assert (table.loc["vague", "joint_verdict"], table.loc["vague", "uninformative"]) == (
        "uninformative",
        "vague-0",
    )
    (finding,) = repro.setting_finding(table.reset_index())
    assert "consistent: faithful; inconsistent: off; uninformative: vague" in finding


def test_joint_verdict_rules():
    assert repro.joint_verdict(["consistent"] * 3) == "consistent"
    assert repro.joint_verdict(["consistent", "uninformative"]) == "uninformative"
    assert repro.joint_verdict(["uninformative", "inconsistent"]) == "inconsistent"
    with pytest.raises(ValueError, match="at least one"):
        repro.joint_verdict([])


def test_references_without_a_setting_give_no_setting_table():
    episodes = _episodes("b50", "reinforce", LAB_B50)
    table = repro.setting_table(episodes, [_agent("b50", "reinforce", 500.0)])
    assert table.empty and list(table.columns) == repro.SETTING_COLUMNS
    assert repro.setting_finding(table) == []


def test_the_report_carries_the_joint_verdict_per_setting(run_dir, tmp_path):
    import json
    import shutil

    from robustlab.report import build_report

    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    manifest = json.loads((run / "manifest.json").read_text())
    for agent in manifest["spec"]["agents"]:
        if agent["reference"]:
            agent["reference"]["setting"] = "lab-protocol"
    (run / "manifest.json").write_text(json.dumps(manifest))
    out = build_report(run, tmp_path / "report", reps=50)
    table = pd.read_csv(out / "tables" / "reproduction_settings.csv")
    assert list(table.columns) == repro.SETTING_COLUMNS
    assert table["setting"].tolist() == ["lab-protocol"]
    assert table["n_references"].tolist() == [3]
    text = (out / "report.md").read_text()
    assert "One joint verdict per setting" in text
    summary = text.split("## Summary")[1].split("## ")[0]
    first = summary.strip().splitlines()[0]  # the settings' verdicts lead the summary
    assert first.startswith("- One joint verdict per setting (1 setting;")
    assert "each judged at the Bonferroni level for 95% over the setting" in first
