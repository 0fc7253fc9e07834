"""Incremental studies: a changed level and an added seed run only the new cells; what cannot be
reused is refused by name; run folders and the model cache carry a schema version."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from robustlab import run_study
from robustlab.cli import main
from robustlab.study import StudyError
from robustlab.study.incremental import RUN_SCHEMA_VERSION, cache_schema_file
from robustlab.study.runner import open_study

STUDY = """
name = "grow"
seeds = [0, 1]
env = {{ id = "robustlab/ContinuousCartPole-v1" }}

[[agents]]
name = "lqr"
algo = "lqr"

[[agents]]
name = "{ppo}"
algo = "ppo"
timesteps = {timesteps}
n_envs = 2
hyperparams = {{ n_steps = 64, batch_size = 64, n_epochs = 1 }}

[eval]
episodes = 2

[[sweeps]]
perturbation = "sensor_noise"
factor = "std"
levels = [0.0, 0.1, 0.4]
"""


def _write(path: Path, *, seeds="[0, 1]", levels="[0.0, 0.1, 0.4]", ppo="ppo", timesteps=128):
    text = STUDY.format(ppo=ppo, timesteps=timesteps)
    path.write_text(text.replace("[0, 1]", seeds, 1).replace("[0.0, 0.1, 0.4]", levels))
    return path


def _files(folder: Path) -> dict[str, tuple[int, int]]:
    """name -> (inode, mtime in ns): a file rewritten or replaced shows as changed."""
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in folder.glob("*.parquet")}


def _run(study: Path, runs: Path, **options) -> Path:
    return run_study(study, runs_root=runs, reports_root=None, workers=1, quiet=True, **options)


@pytest.mark.filterwarnings("ignore::robustlab.study.competence.CompetenceWarning")
def test_one_changed_level_and_one_added_seed_run_only_the_new_cells(tmp_path):
    study, runs = _write(tmp_path / "grow.toml"), tmp_path / "runs"
    run_dir = _run(study, runs)
    cells, cache = _files(run_dir / "cells"), sorted((runs / ".cache" / "models").iterdir())
    assert len(cells) == 3 * 4, "LQR once and PPO twice × nominal and 3 levels"

    _write(study, seeds="[0, 1, 2]", levels="[0.0, 0.1, 0.3]")
    run = open_study(study, runs_root=runs, workers=1, quiet=True)  # no changed-spec error
    to_train = [c for c, f in zip(run.plan.train, run._model_findings(), strict=True) if f]
    assert [(c.agent, c.seed) for c in to_train] == [("ppo", 2)]
    to_eval = sorted((c.agent, c.seed, c.condition, f"{c.level:g}") for c in run._missing_cells())
    assert to_eval == [
        ("lqr", 0, "sensor_noise", "0.3"),
        ("ppo", 0, "sensor_noise", "0.3"),
        ("ppo", 1, "sensor_noise", "0.3"),
        ("ppo", 2, "nominal", "nan"),
        *[("ppo", 2, "sensor_noise", level) for level in ("0", "0.1", "0.3")],
    ]
    run.close()

    _run(study, runs)
    after = _files(run_dir / "cells")
    assert {n: after[n] for n in cells} == cells, "every old cell reused, none rewritten"
    assert len(set(after) - set(cells)) == 7
    new_cache = sorted((runs / ".cache" / "models").iterdir())
    assert len(set(new_cache) - set(cache)) == 1, "only the new seed trained"
    episodes = pd.read_parquet(run_dir / "episodes.parquet")
    sweep = episodes[episodes.condition == "sensor_noise"]
    assert sorted(sweep.level.unique()) == [0.0, 0.1, 0.3], "the dropped level is not merged"
    assert sorted(episodes.loc[episodes.agent == "ppo", "train_seed"].unique()) == [0, 1, 2]
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["schema_version"] == RUN_SCHEMA_VERSION
    assert manifest["spec"]["seeds"] == [0, 1, 2], "the manifest holds the spec it now extends"


@pytest.mark.filterwarnings("ignore::robustlab.study.competence.CompetenceWarning")
def test_a_changed_agent_is_refused_by_name_and_a_renamed_one_is_new(tmp_path):
    study, runs = _write(tmp_path / "grow.toml"), tmp_path / "runs"
    _run(study, runs)
    _write(study, timesteps=256)  # 2 rounds of 2 envs × 64 steps
    with pytest.raises(StudyError) as error:
        _run(study, runs)
    text = str(error.value)
    assert "holds results of a different version of this study" in text
    assert "agent 'ppo' seed 0 is not the same policy any more (model key " in text
    assert text.endswith(
        "so its cells cannot be reused; give the changed agent another name to keep both; "
        "rerun with --restart to discard them, or give the study another name"
    )
    _write(study, timesteps=256, ppo="ppo_longer")
    run_dir = _run(study, runs)
    episodes = pd.read_parquet(run_dir / "episodes.parquet")
    assert set(episodes.agent) == {"lqr", "ppo_longer"}
    _write(study, timesteps=128)  # the first agent back, unchanged: its cells are still valid
    assert set(pd.read_parquet(_run(study, runs) / "episodes.parquet").agent) == {"lqr", "ppo"}


def test_a_run_folder_of_an_older_schema_is_refused_with_both_versions(tmp_path, capsys):
    study = tmp_path / "grow.toml"
    study.write_text(
        'name = "grow"\nseeds = [0]\n[[agents]]\nname = "lqr"\nalgo = "lqr"\n[eval]\nepisodes = 2\n'
    )
    runs = tmp_path / "runs"
    run_dir = _run(study, runs)
    manifest = json.loads((run_dir / "manifest.json").read_text())
    del manifest["schema_version"], manifest["reuse"]  # as robustlab wrote it before versions
    manifest["versions"]["robustlab"] = "0.9.0"
    (run_dir / "manifest.json").write_text(json.dumps(manifest))
    argv = ["eval", str(study), "--runs", str(runs), "--quiet", "--workers", "1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err == (
        f"robustlab: error: {study}: {run_dir} was written by robustlab 0.9.0 with run-folder "
        f"schema 1; this robustlab ({manifest_version()}) writes schema {RUN_SCHEMA_VERSION} and "
        "does not mix the two: rerun with --restart to discard its results and recompute them "
        "(trained models in the cache are kept where they are still valid), or finish it with "
        "robustlab 0.9.0\n"
    )
    assert main([*argv, "--restart"]) == 0
    assert json.loads((run_dir / "manifest.json").read_text())["schema_version"] == 2


def test_a_model_cache_of_another_schema_is_refused(tmp_path):
    study = tmp_path / "grow.toml"
    study.write_text('name = "grow"\nseeds = [0]\n[[agents]]\nname = "lqr"\nalgo = "lqr"\n')
    runs = tmp_path / "runs"
    _run(study, runs)
    marker = cache_schema_file(runs / ".cache" / "models")
    assert marker == runs / ".cache" / "models.schema.json"
    assert json.loads(marker.read_text())["schema_version"] == 1
    marker.write_text(json.dumps({"schema_version": 7, "robustlab": "9.0"}))
    with pytest.raises(StudyError) as error:
        _run(study, runs)
    assert str(error.value).endswith(
        f"the model cache {runs / '.cache' / 'models'} was written by robustlab 9.0 with cache "
        f"schema 7; this robustlab ({manifest_version()}) reads schema 1: move the cache away "
        "(or delete it) to retrain into a fresh one, or use robustlab 9.0 with it"
    )


def manifest_version() -> str:
    from robustlab._version import __version__

    return __version__
