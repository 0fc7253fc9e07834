"""Plug-ins: a third-party package's perturbation and algorithm, registered through entry points,
loaded when first looked up, listed with their package, and usable in a study."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from robustlab import run_study
from robustlab.agents import ALGORITHMS
from robustlab.cli import main
from robustlab.plugins import PluginError, PluginRegistry, PluginWarning
from robustlab.wrappers import PERTURBATIONS
from tests.plugins.conftest import FIXTURE_PKG, PACKAGE, write_dist_info

STUDY = """
name = "plugged"
seeds = [0]

[[agents]]
name = "lqr"
algo = "lqr"

[[agents]]
name = "still"
algo = "constant"

[eval]
episodes = 3

[[sweeps]]
perturbation = "obs_gain"
factor = "gain"
levels = [1.0, 0.5]
"""


def test_plugins_are_listed_by_name_but_imported_only_when_looked_up(installed_plugin):
    assert "obs_gain" in PERTURBATIONS and "constant" in ALGORITHMS
    assert "obs_gain" in list(PERTURBATIONS) and "constant" in list(ALGORITHMS)
    assert f"{PACKAGE}.gain" not in sys.modules and f"{PACKAGE}.constant" not in sys.modules
    origin = PERTURBATIONS.origin("obs_gain")
    assert (origin.package, origin.version) == ("robustlab-fixture-plugin", "0.1.0")
    assert PERTURBATIONS["obs_gain"].family == "sensor"
    assert f"{PACKAGE}.gain" in sys.modules
    assert ALGORITHMS["constant"].deterministic_in_seed
    assert PERTURBATIONS.origin("sensor_noise") is None, "robustlab's own"


def test_robustlab_list_shows_them_with_their_package(installed_plugin, capsys):
    assert main(["list", "perturbations"]) == 0
    out = capsys.readouterr().out
    assert (
        "  obs_gain       [sensor] every reading multiplied by a gain (a mis-scaled sensor) "
        "(plug-in from robustlab-fixture-plugin 0.1.0)\n"
    ) in out
    assert main(["list", "agents"]) == 0
    out = capsys.readouterr().out
    assert (
        "  constant   always the same action (plug-in fixture) (plug-in from "
        "robustlab-fixture-plugin 0.1.0)\n"
    ) in out


def test_the_robustlab_command_lists_them_in_a_fresh_process(installed_plugin):
    command = Path(sys.executable).parent / "robustlab"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(installed_plugin)}
    done = subprocess.run(
        [str(command), "list", "agents"], capture_output=True, text=True, env=env, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert "constant   always the same action (plug-in fixture) (plug-in from " in done.stdout


@pytest.mark.filterwarnings("ignore::robustlab.study.competence.CompetenceWarning")
def test_a_study_sweeps_a_plugin_perturbation_with_a_plugin_agent(installed_plugin, tmp_path):
    study = tmp_path / "plugged.toml"
    study.write_text(STUDY)
    runs = tmp_path / "runs"
    run_dir = run_study(study, runs_root=runs, reports_root=None, workers=1, quiet=True)
    episodes = pd.read_parquet(run_dir / "episodes.parquet")
    assert set(episodes.algorithm) == {"lqr", "constant"}
    lqr = episodes[episodes.agent == "lqr"]
    nominal = lqr[lqr.condition == "nominal"]["return"].to_numpy()
    calibrated = lqr[(lqr.condition == "obs_gain") & (lqr.level == 1.0)]["return"].to_numpy()
    np.testing.assert_array_equal(calibrated, nominal)  # gain 1 changes nothing (same draws)


def test_a_bad_plugin_is_one_clear_error_naming_its_package(tmp_path):
    site = write_dist_info(tmp_path / "site")
    points = next(site.glob("*.dist-info")) / "entry_points.txt"
    points.write_text("[robustlab.test]\nbroken = robustlab_fixture_plugin.absent:X\n")
    sys.path.insert(0, str(site))
    try:
        registry = PluginRegistry("robustlab.test", {}, lambda name, obj: obj)
        assert list(registry) == ["broken"]
        with pytest.raises(PluginError) as error:
            registry["broken"]
        with pytest.warns(PluginWarning, match="failed to load: .*; left out"):
            assert registry.items() == [], "one broken package does not stop robustlab"
    finally:
        sys.path.remove(str(site))
    assert str(error.value) == (
        "robustlab.test: plug-in 'broken' of package 'robustlab-fixture-plugin' "
        "(robustlab_fixture_plugin.absent:X) failed to load: ModuleNotFoundError: No module "
        "named 'robustlab_fixture_plugin'"
    )


def test_a_plugin_may_not_take_a_builtin_name(tmp_path):
    site = write_dist_info(tmp_path / "site")
    points = next(site.glob("*.dist-info")) / "entry_points.txt"
    points.write_text("[robustlab.test]\nlqr = robustlab_fixture_plugin.constant:ALGORITHM\n")
    sys.path.insert(0, str(site))
    try:
        registry = PluginRegistry("robustlab.test", {"lqr": "ours"}, lambda name, obj: obj)
        with pytest.warns(PluginWarning, match="plug-in 'lqr' of package 'robustlab-fixture-"):
            assert list(registry) == ["lqr"]
        assert registry["lqr"] == "ours"
    finally:
        sys.path.remove(str(site))


@pytest.mark.slow
def test_pip_installs_the_fixture_package_and_its_entry_points(tmp_path):
    import shutil

    source = shutil.copytree(FIXTURE_PKG, tmp_path / "source")  # the build writes beside it
    target = tmp_path / "target"
    done = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
         "--no-index", "--target", str(target), str(source)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    env = {**os.environ, "PYTHONPATH": str(target)}
    command = Path(sys.executable).parent / "robustlab"
    listed = subprocess.run(
        [str(command), "list", "perturbations"], capture_output=True, text=True, env=env
    )
    assert "obs_gain" in listed.stdout and "plug-in from robustlab-fixture-plugin" in listed.stdout
