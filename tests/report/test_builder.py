"""The builder end to end on synthetic run folders: files, plots, tables, summary."""

from __future__ import annotations

import errno
import re
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest

from robustlab.report import build_report, builder
from robustlab.study.errors import RunFault, StudyError

from .conftest import SWEEPS, write_run_folder


def test_report_files_exist(report_dir: Path):
    assert (report_dir / "index.html").stat().st_size > 10_000
    assert (report_dir / "report.md").stat().st_size > 2_000
    names = {p.name for p in (report_dir / "figures").glob("*.png")}
    for expected in [
        "learning_ppo.png",
        "robustness_obs_delay.png",
        "retained_sensor_noise.png",
        "heatmap_noise_x_delay_mean.png",
        "breaking_points.png",
        "behaviour_nominal.png",
    ]:
        assert expected in names
    assert not any("lqr" in n and "learning" in n for n in names)  # no curves for LQR


def test_pngs_are_non_empty_plots(report_dir: Path):
    for path in sorted((report_dir / "figures").glob("*.png")):
        img = mpimg.imread(path)
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100, path.name
        flat = img[..., :3].reshape(-1, 3)
        assert flat.std(axis=0).max() > 0.05, f"{path.name} is a single colour"
        assert len(np.unique(flat[::13], axis=0)) > 20, f"{path.name} has almost no content"


def test_html_is_self_contained(report_dir: Path):
    page = (report_dir / "index.html").read_text()
    sources = re.findall(r'<img src="([^"]+)"', page)
    assert len(sources) == len(list((report_dir / "figures").glob("*.png")))
    assert all(s.startswith("data:image/png;base64,") for s in sources)
    assert not re.search(r'(src|href)="(https?:)?//', page), "external resource"
    assert "<script" not in page
    assert "Summary" in page and "n = 1–3 seeds × 20 episodes" in page  # LQR: one design


def test_markdown_links_are_relative_and_resolve(report_dir: Path):
    text = (report_dir / "report.md").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert links and all(not Path(link).is_absolute() for link in links)
    assert all((report_dir / link).exists() for link in links)
    assert "| agent |" in text and "|---|" in text
    assert text.startswith("# robustlab report: synthetic")


def test_tables_state_n(report_dir: Path):
    csvs = sorted((report_dir / "tables").glob("*.csv"))
    assert len(csvs) >= 10
    for path in csvs:
        frame = pd.read_csv(path)
        assert any(c.startswith("n_") for c in frame.columns), path.name
    md = (report_dir / "report.md").read_text()
    for table in re.findall(r"(?:^\|.*\|\n)+", md, flags=re.M):
        header = table.splitlines()[0]
        assert re.search(r"\bn\b|n episodes|n seeds|n \(", header), header


def test_summary_is_generated_from_the_numbers(report_dir: Path):
    md = (report_dir / "report.md").read_text()
    summary = md.split("## Summary", 1)[1].split("\n## ", 1)[0]
    assert "reinforce_b50 did not learn the task" in summary  # the synthetic b50 fails the gate
    overview = pd.read_csv(report_dir / "tables" / "overview.csv")
    delay = overview[overview["condition"] == "obs_delay"].sort_values("kept")
    top, low = delay.iloc[-1], delay.iloc[0]
    assert f"{top['agent']} keeps the most of its nominal return" in summary
    assert f"{low['agent']} keeps the least" in summary
    assert re.search(r"Breaking points under combined.*holds at (nominal|easy|medium)", summary)
    assert re.search(r"Breaking points under obs_delay.*holds at \d+, breaks at \d+", summary)
    assert "never down to" not in summary and "never up to" not in summary
    assert "Reproduction of 3 single-run reference values" in summary


def test_single_seed_build_is_deterministic_and_defaults_to_reports(tmp_path, monkeypatch):
    run = write_run_folder(tmp_path / "runs", "tiny", n_seeds=1, n_episodes=6, sweeps=SWEEPS[1:2])
    monkeypatch.chdir(tmp_path)
    first = build_report(run, reps=100)
    assert first == Path("reports") / "tiny"
    md1 = (first / "report.md").read_text()
    cells1 = (first / "tables" / "cells.csv").read_text()
    second = build_report(run, tmp_path / "again", reps=100)
    assert (second / "report.md").read_text() == md1
    assert (second / "tables" / "cells.csv").read_text() == cells1
    assert "One seed only (the one trained" in md1
    cells = pd.read_csv(first / "tables" / "cells.csv")
    assert set(cells.loc[cells["agent"] == "lqr", "ci_over"]) == {"episodes"}  # one design


def test_not_a_run_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="no manifest.json"):
        build_report(tmp_path)


def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


@pytest.fixture
def small_run(tmp_path) -> Path:
    return write_run_folder(tmp_path / "runs", "tiny", n_seeds=2, n_episodes=6, sweeps=SWEEPS[1:2])


@pytest.mark.parametrize(
    "failure",
    [OSError(errno.ENOSPC, "No space left on device"), ValueError("a bug in a figure")],
    ids=["full disk", "error"],
)
def test_a_build_failing_midway_leaves_the_previous_report_byte_for_byte(
    small_run, tmp_path, monkeypatch, failure
):
    out = tmp_path / "reports" / "tiny"
    build_report(small_run, out, reps=50)
    before = _tree(out)
    assert "index.html" in before and any(k.startswith("figures/") for k in before)

    def broken(*args, **kwargs):
        raise failure

    # the figures and tables of the earlier sections are written by then
    monkeypatch.setattr(builder.fig, "brackets_figure", broken)
    expected = RunFault if isinstance(failure, OSError) else ValueError
    with pytest.raises(expected) as raised:
        build_report(small_run, out, reps=50)
    if expected is RunFault:
        assert str(raised.value).startswith(
            f"cannot write the report {out}: no space left on the device; "
        )
    assert _tree(out) == before
    assert sorted(p.name for p in out.parent.iterdir()) == ["tiny"], "no temporary folder left"


def test_a_first_build_that_fails_leaves_no_report(small_run, tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(builder, "_render", broken)
    with pytest.raises(RunFault):
        build_report(small_run, tmp_path / "reports" / "tiny", reps=50)
    assert list((tmp_path / "reports").iterdir()) == []


def test_a_rebuild_replaces_the_whole_report(small_run, tmp_path):
    out = tmp_path / "reports" / "tiny"
    build_report(small_run, out, reps=50)
    stale = out / "figures" / "from_an_older_sweep.png"
    stale.write_bytes(b"old")
    build_report(small_run, out, reps=50)
    assert not stale.exists() and (out / "index.html").exists()
    assert oct(out.stat().st_mode & 0o777) == "0o755"


def test_a_folder_that_is_no_report_is_never_replaced(small_run, tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "index.html").write_text("my homepage")
    (out / "thesis.tex").write_text("years of work")
    with pytest.raises(StudyError) as error:
        build_report(small_run, out, reps=50)
    assert str(error.value) == (
        f"{out}: holds files that are not part of a robustlab report (thesis.tex); refusing to "
        "replace it: choose another reports folder"
    )
    assert (out / "index.html").read_text() == "my homepage"
