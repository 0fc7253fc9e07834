"""``algo = "policy"``: a user's ``module:make_policy``, a Policy object or a plain callable,
swept like a trained agent."""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd
import pytest

from robustlab import run_study
from robustlab.agents import load_policy
from robustlab.agents.external.entry import EntryPolicy, build_entry_policy
from robustlab.agents.external.files import ExternalPolicyError
from robustlab.cli import main
from robustlab.study import StudyError, load_study
from robustlab.study.plan import model_key, plan_study
from tests.agents.external.conftest import study_text

AGENT = '[[agents]]\nname = "{name}"\nalgo = "policy"\nentry = "{entry}"\n\n'


def _study(tmp_path, agents):
    path = tmp_path / "study.toml"
    path.write_text(study_text(agents))
    return path


def test_a_plain_callable_and_a_policy_object_act_alike_on_the_same_draws(policy_module, tmp_path):
    agents = AGENT.format(name="plain", entry=f"{policy_module}:make_plain") + AGENT.format(
        name="protocol", entry=f"{policy_module}:make_protocol"
    )
    run_dir = run_study(
        _study(tmp_path, agents),
        runs_root=tmp_path / "runs",
        reports_root=tmp_path / "reports",
        workers=1,
        quiet=True,
    )
    episodes = pd.read_parquet(run_dir / "episodes.parquet")
    assert len(episodes) == 2 * 3 * 4 and set(episodes.train_seed) == {0}, "one design each"
    plain = episodes[episodes.agent == "plain"].reset_index(drop=True)
    protocol = episodes[episodes.agent == "protocol"].reset_index(drop=True)
    np.testing.assert_array_equal(plain["return"], protocol["return"])
    assert (tmp_path / "reports" / "mine" / "index.html").exists()
    policy = load_policy(run_dir / "models" / "plain" / "seed_0")
    assert isinstance(policy, EntryPolicy) and policy.adapted
    assert policy.act(np.zeros((5, 4))).shape == (5, 1)


def test_the_command_line_sweeps_a_policy_entry(policy_module, tmp_path):
    study = _study(tmp_path, AGENT.format(name="pd", entry=f"{policy_module}:make_protocol"))
    runs = tmp_path / "runs"
    argv = ["run", str(study), "--runs", str(runs), "--no-report", "--quiet", "--workers", "1"]
    assert main(argv) == 0
    episodes = pd.read_parquet(runs / "mine" / "episodes.parquet")
    assert set(episodes.agent) == {"pd"} and set(episodes.algorithm) == {"policy"}


def test_an_edited_module_is_a_new_policy_and_a_stale_cache_is_refused(policy_module, tmp_path):
    agents = AGENT.format(name="pd", entry=f"{policy_module}:make_plain")
    spec = load_study(_study(tmp_path, agents))
    before = model_key(spec, spec.agents[0], 0)
    policy = build_entry_policy(f"{policy_module}:make_plain")
    policy.save(tmp_path / "saved")
    source = sys.modules[policy_module].__file__
    with open(source, "a") as handle:
        handle.write("\nGAINS = GAINS * 2\n")
    assert model_key(spec, spec.agents[0], 0) != before
    with pytest.raises(ExternalPolicyError, match="its module changed since the study was planned"):
        load_policy(tmp_path / "saved")


def test_entries_that_cannot_be_used_are_clear_errors(policy_module, tmp_path, capsys):
    spec = load_study(_study(tmp_path, AGENT.format(name="x", entry="no_such_module:make")))
    with pytest.raises(StudyError) as error:
        plan_study(spec)
    assert str(error.value) == (
        "study 'mine': agents[0].entry: module 'no_such_module' not found; install its package "
        "or put its folder on PYTHONPATH"
    )
    with pytest.raises(ExternalPolicyError) as error:
        build_entry_policy(f"{policy_module}:make_wrong")
    assert str(error.value) == (
        f"{policy_module}:make_wrong returned int; expected an object with the Policy protocol "
        "(act, reset, seed) or a callable act(observations) -> actions"
    )
    with pytest.raises(ExternalPolicyError, match="cannot be imported .AttributeError"):
        build_entry_policy(f"{policy_module}:absent")
