"""A tiny study, fast enough to run end to end many times."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

TINY_STUDY = textwrap.dedent(
    """
    name = "tiny"
    description = "two agents, one sweep, for the tests"
    seeds = [0, 1]
    env = { id = "robustlab/ContinuousCartPole-v1" }

    [[agents]]
    name = "lqr"
    algo = "lqr"

    [[agents]]
    name = "reinforce"
    algo = "reinforce"
    episodes = 30
    baseline = { kind = "constant", value = 20 }

    [eval]
    episodes = 8

    [[sweeps]]
    perturbation = "sensor_noise"
    factor = "std"
    levels = [0.0, 0.1, 0.4]

    [[sweeps]]
    perturbation = "obs_delay"
    factor = "steps"
    levels = [0, 2, 6]
    """
)


@pytest.fixture
def tiny_study(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_STUDY)
    return path


def eval_in_a_process(
    study: Path,
    tmp_path: Path,
    name: str,
    pattern: str,
    at_least: int,
    workers: int = 1,
    stderr: int = subprocess.DEVNULL,
) -> tuple[Path, Path, subprocess.Popen, Path]:
    """Run ``study`` once uninterrupted (``tmp_path/ref``), then start ``robustlab eval`` of it
    in a process that shares those models (so that it only evaluates) and return once
    ``at_least`` cells matching ``pattern`` are written, or after 120 s. Returns ``(reference
    run folder, runs root of the process, the process, its cells folder)``; ``stderr`` is the
    process's (``subprocess.PIPE`` gives text)."""
    from robustlab import run_study

    reference = run_study(study, runs_root=tmp_path / "ref", reports_root=None, workers=1,
                          quiet=True)  # fmt: skip
    runs = tmp_path / "runs"
    (runs / ".cache").mkdir(parents=True)
    os.symlink(tmp_path / "ref" / ".cache" / "models", runs / ".cache" / "models")
    process = subprocess.Popen(
        [sys.executable, "-m", "robustlab.cli", "eval", str(study), "--runs", str(runs),
         "--quiet", "--workers", str(workers)],
        cwd=Path(__file__).resolve().parents[2],
        stdout=subprocess.DEVNULL,
        stderr=stderr,
        text=True,
    )  # fmt: skip
    cells = runs / name / "cells"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if cells.exists() and len(list(cells.glob(pattern))) >= at_least:
            break
        time.sleep(0.005)
    return reference, runs, process, cells


def kill_mid_eval_and_resume(
    study: Path, tmp_path: Path, name: str, pattern: str, at_least: int, unmerged: str
):
    """Run ``study`` once uninterrupted (``tmp_path/ref``), then ``robustlab eval`` it in a
    process killed with SIGKILL once ``at_least`` cells matching ``pattern`` are written, then
    resume it in this process. Returns ``(reference run folder, resumed run folder, {finished
    cell: mtime before the resume}, cells the uninterrupted run wrote)``; asserts the kill landed
    mid-run, before the results table ``unmerged`` was written."""
    from robustlab import run_study

    reference, runs, process, cells = eval_in_a_process(study, tmp_path, name, pattern, at_least)
    process.send_signal(signal.SIGKILL)
    process.wait()
    finished = sorted(p.name for p in cells.glob(pattern))
    total = len(list((reference / "cells").glob(pattern)))
    assert at_least <= len(finished) < total, "the kill must land mid-search"
    assert not (runs / name / unmerged).exists()
    stamps = {n: (cells / n).stat().st_mtime_ns for n in finished}
    run_study(study, runs_root=runs, reports_root=None, workers=1, quiet=True)
    return reference, runs / name, stamps, total
