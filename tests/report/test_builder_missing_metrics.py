"""Reports of runs missing a metric: an env that defines no success (Pendulum-v1), a study in
which no seed passes the competence gate. Each renders, says so, and prints no success rate."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from robustlab.report import build_report
from robustlab.results import EPISODE_DEFAULTS
from tests.report import conftest
from tests.report.conftest import SWEEPS

SMALL = [s for s in SWEEPS if s["name"] in ("sensor_noise", "pole_length")]


def write_run_folder(*args, **kwargs) -> Path:
    """The shared synthetic run; columns with a default on reading (``EPISODE_DEFAULTS``) are
    left out where the generator does not write them yet."""
    try:
        return conftest.write_run_folder(*args, **kwargs)
    except KeyError:
        columns = {k: v for k, v in conftest.EPISODE_COLUMNS.items() if k not in EPISODE_DEFAULTS}
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(conftest, "EPISODE_COLUMNS", columns)
            return conftest.write_run_folder(*args, **kwargs)


def _edit_run(run: Path, gate: dict, success_missing: bool) -> Path:
    manifest = json.loads((run / "manifest.json").read_text())
    manifest["spec"]["env"] = {"id": "Pendulum-v1"}
    manifest["spec"]["competence"] = gate
    (run / "manifest.json").write_text(json.dumps(manifest))
    episodes = pd.read_parquet(run / "episodes.parquet")
    if success_missing:
        episodes["success"] = pd.array([pd.NA] * len(episodes), dtype="boolean")
        episodes["failure"] = ""
    episodes.to_parquet(run / "episodes.parquet")
    return run


@pytest.fixture(scope="module")
def no_success(tmp_path_factory) -> Path:
    run = write_run_folder(tmp_path_factory.mktemp("runs"), "pendulum", 3, 8, sweeps=SMALL)
    _edit_run(run, {"enabled": True, "metric": "return", "threshold": 0.0}, True)
    return build_report(run, tmp_path_factory.mktemp("reports") / "pendulum", reps=100)


def test_an_env_without_success_says_so_and_prints_no_rate(no_success: Path):
    text = (no_success / "report.md").read_text()
    assert "Pendulum-v1 defines no success" in text
    assert "success rate [95% CI]" not in text
    assert "nan%" not in text and "| nominal success |" not in text
    assert "### Return at nominal" in text
    assert (no_success / "index.html").exists()


def test_an_env_without_success_has_no_breaking_points(no_success: Path):
    brackets = pd.read_csv(no_success / "tables" / "breaking_points.csv")
    assert brackets.empty
    text = (no_success / "report.md").read_text()
    assert "breaking point (success < 50%)" not in text


def test_no_competent_seed_still_renders(tmp_path):
    run = write_run_folder(tmp_path / "runs", "hopeless", 2, 6, sweeps=SMALL)
    _edit_run(run, {"enabled": True, "metric": "return", "threshold": 1e9}, True)
    out = build_report(run, tmp_path / "reports" / "hopeless", reps=50)
    text = (out / "report.md").read_text()
    assert "No competent seed to summarise." in text
    assert "did not learn the task" in text
    assert not list((tmp_path / "reports").glob(".hopeless.*"))  # no staging folder left
