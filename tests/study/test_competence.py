"""The competence gate: validation, the table the report shows, the run's warning."""

import tomllib

import pandas as pd
import pytest

from robustlab.cli import main
from robustlab.study import StudyError, parse_study
from robustlab.study.competence import COMPETENCE_COLUMNS, competence_table
from robustlab.study.spec import CompetenceSpec
from tests.study.conftest import TINY_STUDY


def _episodes(rows):
    frame = pd.DataFrame(
        rows, columns=["agent", "algorithm", "train_seed", "condition", "success", "return"]
    )
    return frame


def test_the_table_has_one_row_per_policy_and_one_per_deterministic_design():
    episodes = _episodes(
        [("lqr", "lqr", 0, "nominal", True, 500.0)] * 4
        + [("ppo", "ppo", 0, "nominal", True, 500.0)] * 3
        + [("ppo", "ppo", 0, "nominal", False, 100.0)]
        + [("ppo", "ppo", 1, "nominal", True, 500.0)] * 4
        + [("ppo", "ppo", 1, "sensor_noise", False, 1.0)] * 4  # not nominal: ignored
    )
    curves = pd.DataFrame(
        {"agent": ["ppo"] * 3, "train_seed": [0, 0, 1], "timesteps": [100, 3000, 2500]}
    )
    table = competence_table(episodes, CompetenceSpec(threshold=0.9), curves=curves)
    assert list(table.columns) == list(COMPETENCE_COLUMNS)
    assert table["agent"].tolist() == ["lqr", "ppo", "ppo"]
    assert pd.isna(table["train_seed"].iloc[0]), "a deterministic design has no training seed"
    assert table["train_seed"].iloc[1:].tolist() == [0, 1]
    assert table["nominal_success"].tolist() == [1.0, 0.75, 1.0]
    assert table["nominal_return"].tolist() == [500.0, 400.0, 500.0]
    assert table["competent"].tolist() == [True, False, True]
    assert pd.isna(table["train_steps"].iloc[0]) and table["train_steps"].iloc[1:].tolist() == [
        3000,
        2500,
    ]


def test_a_return_gate_and_a_disabled_gate():
    episodes = _episodes([("ppo", "ppo", 0, "nominal", False, -150.0)])
    gate = {"metric": "return", "threshold": -200.0}
    assert competence_table(episodes, gate)["competent"].tolist() == [True]
    gate = {"metric": "return", "threshold": -100.0}
    assert competence_table(episodes, gate)["competent"].tolist() == [False]
    off = {"metric": "success", "threshold": 0.9, "enabled": False}
    assert competence_table(episodes, off)["competent"].tolist() == [True]


def test_search_probes_never_count_as_nominal():
    episodes = _episodes([("ppo", "ppo", 0, "nominal", True, 500.0)] * 2)
    episodes["kind"] = "sweep"
    probe = episodes.assign(kind="search", success=False)
    table = competence_table(pd.concat([episodes, probe]), CompetenceSpec(threshold=0.9))
    assert table["nominal_success"].tolist() == [1.0] and table["episodes"].tolist() == [2]


def _parse(extra: str, replace: tuple[str, str] | None = None):
    text = TINY_STUDY if replace is None else TINY_STUDY.replace(*replace)
    return parse_study(tomllib.loads(text + extra))


def test_the_default_gate_is_success_at_90_percent():
    spec = _parse("")
    assert spec.competence == CompetenceSpec(enabled=True, metric="success", threshold=0.9)
    assert spec.resolved()["competence"]["threshold"] == 0.9


@pytest.mark.parametrize(
    ("extra", "replace", "field", "message"),
    [
        (
            '\n[competence]\nmetric = "return"\n',
            None,
            "competence.threshold",
            'required with metric = "return": the mean nominal return a competent seed '
            "reaches, in return units",
        ),
        (
            "\n[competence]\nthreshold = 1.5\n",
            None,
            "competence.threshold",
            'expected a success rate in [0, 1] for metric = "success", got 1.5',
        ),
        (
            "",
            ("episodes = 8", "episodes = 8\nnominal = false"),
            "eval.nominal",
            "the competence gate needs the nominal evaluation; set eval.nominal = true, or "
            "turn the gate off with [competence] enabled = false",
        ),
        (
            '\n[competence]\nmetric = "accuracy"\n',
            None,
            "competence.metric",
            "",
        ),
    ],
)
def test_a_bad_gate_is_one_clear_error(extra, replace, field, message):
    with pytest.raises(StudyError) as error:
        _parse(extra, replace)
    assert error.value.field == field
    if message:
        assert error.value.expected == message


def test_an_env_without_a_time_limit_has_no_success():
    from robustlab.study.spec import _check_competence

    spec = _parse("")
    endless = spec.model_copy(
        update={"env": spec.env.model_copy(update={"max_episode_steps": None})}
    )
    import gymnasium as gym

    env_id = spec.env.id  # a cart-pole: success is reaching the time limit
    limit = gym.spec(env_id).max_episode_steps
    try:
        gym.registry[env_id].max_episode_steps = None
        with pytest.raises(StudyError, match="has no time limit, so it defines no success"):
            _check_competence(endless, "s.toml")
    finally:
        gym.registry[env_id].max_episode_steps = limit


def test_an_env_that_declares_no_success_cannot_gate_on_it():
    from robustlab.study.spec import _check_competence

    spec = _parse("")
    pendulum = spec.model_copy(update={"env": spec.env.model_copy(update={"id": "Pendulum-v1"})})
    with pytest.raises(StudyError) as error:
        _check_competence(pendulum, "s.toml")
    assert str(error.value) == (
        "s.toml: competence.metric: 'Pendulum-v1' defines no success; declare one in the env "
        "table (success = { return_at_least = ... } or { reached_truncation = true }), or give "
        'metric = "return" with a threshold in return units'
    )


def test_the_run_warns_about_the_seeds_below_the_gate(tiny_study, tmp_path, capsys):
    # 30 REINFORCE episodes do not learn to balance: both seeds are below the gate, LQR is not
    status = main(
        ["eval", str(tiny_study), "--runs", str(tmp_path / "runs"), "--quiet", "--workers", "1"]
    )
    assert status == 0
    err = capsys.readouterr().err
    assert "robustlab: warning: 2 policies below the competence gate (success >= 0.9" in err
    assert "reinforce seed 0 (success " in err and "reinforce seed 1 (success " in err
    assert "lqr" not in err.split("competence gate")[1]
    import json

    manifest = json.loads((tmp_path / "runs" / "tiny" / "manifest.json").read_text())
    below = manifest["competence"]["below"]
    assert [(b["agent"], b["train_seed"]) for b in below] == [("reinforce", 0), ("reinforce", 1)]
