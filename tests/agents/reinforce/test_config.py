"""The REINFORCE config: the lab's defaults, TOML shorthands, unknown keys and bounds rejected."""

from __future__ import annotations

import pytest

from robustlab.agents.reinforce.config import ReinforceConfig


def test_config_from_toml_and_errors():
    import tomllib

    text = 'episodes = 100\nstandardize = true\nbaseline = { kind = "constant", value = 20 }\n'
    config = ReinforceConfig.model_validate(tomllib.loads(text))
    assert config.baseline.kind == "constant" and config.baseline.value == 20
    assert ReinforceConfig.model_validate({"baseline": "average"}).baseline.kind == "average"
    defaults = ReinforceConfig()
    assert (defaults.hidden_sizes, defaults.lr, defaults.gamma, defaults.sigma2) == (
        (64,),
        5e-3,
        0.98,
        5.0,
    )
    assert (defaults.policy, defaults.log_prob, defaults.init, defaults.episodes) == (
        "gaussian_fixed",
        "unclipped",
        "normal",
        5000,
    )
    with pytest.raises(
        ValueError, match=r"unknown key 'sigma'; did you mean 'sigma2'\? known: policy, sigma2, "
    ):
        ReinforceConfig.model_validate({"sigma": 5})
    with pytest.raises(ValueError, match=r"unknown key 'b'; known: kind, value \["):
        ReinforceConfig.model_validate({"baseline": {"kind": "constant", "b": 20}})
    with pytest.raises(ValueError):
        ReinforceConfig(gamma=1.5)
    with pytest.raises(ValueError):
        defaults.model_copy().__setattr__("lr", 1.0)


def test_a_baseline_error_is_located_at_the_tables_key():
    # pydantic locates an error inside a tagged member as `baseline.constant.…`; the table has
    # no `constant` key, so the tag is left out, and only where it follows its union's field
    # (ConstantBaseline's own `value` field keeps its name).
    import tomllib

    from robustlab.agents import ALGORITHMS
    from robustlab.config import ConfigError
    from robustlab.study import StudyError, parse_study

    entry = ALGORITHMS["reinforce"]
    cases = {
        "vlue": (
            {"kind": "constant", "vlue": 20},
            "baseline: unknown key 'vlue'; did you mean 'value'? known: kind, value",
        ),
        "value": ({"kind": "constant", "value": "x"}, "baseline.value must be a number, got 'x'"),
        "missing": ({"kind": "constant"}, "baseline.value is required"),
        "critic": ({"kind": "value", "lr": 0}, "baseline.lr must be > 0.0, got 0"),
        "tag": ({"kind": "const"}, "baseline: unknown 'kind' 'const'; known: 'none', "),
    }
    for case, (baseline, start) in cases.items():
        with pytest.raises(ConfigError) as err:
            entry.make_config({"baseline": baseline})
        assert str(err.value).startswith(start), (case, str(err.value))
    study = """
name = "typo"
seeds = [0]
[[agents]]
name = "lqr"
algo = "lqr"
[[agents]]
name = "lqg"
algo = "lqg"
[[agents]]
name = "reinforce"
algo = "reinforce"
baseline = { kind = "constant", vlue = 20 }
"""
    with pytest.raises(StudyError) as err:
        parse_study(tomllib.loads(study))
    assert str(err.value).endswith(
        "agents[2].baseline: unknown key 'vlue'; did you mean 'value'? known: kind, value"
    ), str(err.value)


def test_the_lab_ablation_knobs_are_settable_and_checked():
    # The lab reproduction's open choices (issue 15): γ, σ² = 5 or σ = 5, mean or sum, optimiser.
    config = ReinforceConfig.model_validate(
        {"gamma": 0.99, "sigma2": 25.0, "loss_reduction": "sum", "optimizer": "rmsprop"}
    )
    assert (config.gamma, config.sigma2, config.loss_reduction, config.optimizer) == (
        0.99,
        25.0,
        "sum",
        "rmsprop",
    )
    assert ReinforceConfig().optimizer == "adam"
    with pytest.raises(ValueError, match="optimizer"):
        ReinforceConfig.model_validate({"optimizer": "sgd"})
