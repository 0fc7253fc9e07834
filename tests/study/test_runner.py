"""The runner end to end: command line, results, determinism, resume after SIGKILL, Ray."""

import json
import signal
import subprocess
from pathlib import Path

import pandas as pd
import pytest

from robustlab import run_study
from robustlab.cli import main
from robustlab.results import CURVE_COLUMNS, EPISODE_COLUMNS
from robustlab.study import StudyError
from tests.processes import HAS_PROC, all_stopped, children
from tests.study.conftest import eval_in_a_process


def _episodes(run_dir: Path) -> pd.DataFrame:
    return pd.read_parquet(run_dir / "episodes.parquet")


def test_tiny_study_end_to_end_through_the_command_line(tiny_study, tmp_path, capsys):
    runs, reports = tmp_path / "runs", tmp_path / "reports"
    status = main(
        ["run", str(tiny_study), "--runs", str(runs), "--reports", str(reports), "--quiet",
         "--workers", "1"]
    )  # fmt: skip
    assert status == 0
    run_dir = runs / "tiny"
    episodes = _episodes(run_dir)
    assert list(episodes.columns) == list(EPISODE_COLUMNS)
    # policies (LQR one design, REINFORCE two seeds) × (nominal + 6 levels) × episodes
    assert len(episodes) == 3 * 7 * 8
    assert set(episodes.loc[episodes.agent == "lqr", "train_seed"]) == {0}
    assert (episodes["kind"] == "sweep").all()
    lqr = episodes[(episodes.agent == "lqr") & (episodes.condition == "nominal")]
    assert lqr["return"].eq(500).all() and lqr["success"].all(), "LQR balances the nominal plant"
    assert (lqr["failure"] == "").all()
    delayed = episodes[(episodes.condition == "obs_delay") & (episodes.level == 6)]
    assert delayed["return"].mean() < 500, "a long observation delay hurts"
    noisy = episodes[(episodes.agent == "lqr") & (episodes.condition == "sensor_noise")]
    by_level = noisy.groupby("level")["rms_theta"].mean()
    assert by_level.loc[0.4] > by_level.loc[0.0], "sensor noise shakes the pole"
    assert episodes.loc[~episodes.success, "failure"].isin(["angle", "position"]).all()

    curves = pd.read_parquet(run_dir / "curves.parquet")
    assert list(curves.columns) == list(CURVE_COLUMNS)
    assert set(curves.agent) == {"reinforce"} and len(curves) == 2 * 30

    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["spec_hash"] and manifest["versions"]["gymnasium"]
    assert set(manifest["models"]) == {"lqr", "reinforce"}
    assert manifest["models"]["lqr"] == {"0": "models/lqr/seed_0"}, "one design"
    design = {"one_design": True, "seeds": [0], "declared_seeds": [0, 1]}
    assert manifest["designs"]["lqr"] == design
    assert manifest["competence"]["metric"] == "success"
    assert manifest["competence"]["threshold"] == 0.9
    for agent, seeds in manifest["models"].items():
        for relative in seeds.values():
            assert (run_dir / relative / "policy.json").exists(), agent
    assert {"train_s", "eval_s", "report_s"} <= set(manifest["timings"])
    assert (reports / "tiny" / "index.html").exists()
    assert (reports / "tiny" / "report.md").exists()
    assert "report:" in capsys.readouterr().out


def test_same_study_twice_gives_the_same_table_and_reuses_models(tiny_study, tmp_path):
    first = run_study(
        tiny_study, runs_root=tmp_path / "a", reports_root=None, workers=1, quiet=True
    )
    second = run_study(
        tiny_study, runs_root=tmp_path / "b", reports_root=None, workers=2, quiet=True
    )
    pd.testing.assert_frame_equal(_episodes(first), _episodes(second))
    # a rerun in the same place finds everything done and changes nothing
    before = (first / "episodes.parquet").read_bytes()
    cached = sorted((tmp_path / "a" / ".cache" / "models").iterdir())
    run_study(tiny_study, runs_root=tmp_path / "a", reports_root=None, workers=1, quiet=True)
    assert sorted((tmp_path / "a" / ".cache" / "models").iterdir()) == cached
    pd.testing.assert_frame_equal(pd.read_parquet(first / "episodes.parquet"), _episodes(first))
    assert len(before) > 0


def test_a_changed_spec_is_detected_not_mixed_in(tiny_study, tmp_path):
    runs = tmp_path / "runs"
    run_study(tiny_study, runs_root=runs, reports_root=None, workers=1, quiet=True)
    tiny_study.write_text(tiny_study.read_text().replace("episodes = 8", "episodes = 9"))
    with pytest.raises(StudyError, match="holds results of a different version of this study"):
        run_study(tiny_study, runs_root=runs, reports_root=None, workers=1, quiet=True)
    assert main(["eval", str(tiny_study), "--runs", str(runs), "--quiet"]) == 2
    run_study(tiny_study, runs_root=runs, reports_root=None, workers=1, quiet=True, restart=True)
    assert len(_episodes(runs / "tiny")) == 3 * 7 * 9


def test_sigkill_mid_run_then_resume_keeps_finished_cells(tiny_study, tmp_path):
    # the process shares the trained models, so that the kill lands in the evaluation stage
    reference, runs, process, cells = eval_in_a_process(
        tiny_study, tmp_path, "tiny", "*.parquet", at_least=3
    )
    process.send_signal(signal.SIGKILL)
    process.wait()
    finished = sorted(p.name for p in cells.glob("*.parquet"))
    total = 3 * 7
    assert 3 <= len(finished) < total, "the kill must land mid-evaluation"
    stamps = {name: (cells / name).stat().st_mtime_ns for name in finished}

    run_study(tiny_study, runs_root=runs, reports_root=None, workers=1, quiet=True)
    for name, stamp in stamps.items():
        assert (cells / name).stat().st_mtime_ns == stamp, "finished cells are kept"
    assert len(list(cells.glob("*.parquet"))) == total
    pd.testing.assert_frame_equal(_episodes(runs / "tiny"), _episodes(reference))


@pytest.mark.skipif(not HAS_PROC, reason="reads /proc")
def test_sigterm_mid_run_stops_the_workers_says_so_and_resumes(tiny_study, tmp_path):
    reference, runs, process, cells = eval_in_a_process(
        tiny_study, tmp_path, "tiny", "*.parquet", at_least=3, workers=2, stderr=subprocess.PIPE
    )
    workers = children(process.pid)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130
    assert stderr.strip().splitlines()[-1] == (
        "robustlab: error: interrupted: every finished cell and trained model is kept, and the "
        "same command resumes from them"
    )
    assert "Traceback" not in stderr
    assert len(workers) >= 2, "the pool was running (its 2 workers, and a resource tracker)"
    assert all_stopped(workers, 10), "workers stopped with the run"
    finished = len(list(cells.glob("*.parquet")))
    assert 3 <= finished < 3 * 7, "the signal must land mid-evaluation"
    run_study(tiny_study, runs_root=runs, reports_root=None, workers=1, quiet=True)
    pd.testing.assert_frame_equal(_episodes(runs / "tiny"), _episodes(reference))


@pytest.mark.ray
def test_ray_executor_gives_the_same_table_as_the_local_pool(tiny_study, tmp_path):
    pytest.importorskip("ray")
    local = run_study(
        tiny_study, runs_root=tmp_path / "local", reports_root=None, workers=2, quiet=True
    )
    remote = run_study(
        tiny_study,
        runs_root=tmp_path / "ray",
        reports_root=None,
        executor="ray",
        workers=2,
        quiet=True,
    )
    pd.testing.assert_frame_equal(_episodes(local), _episodes(remote))
