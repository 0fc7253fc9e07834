"""``algo = "sb3"`` and ``algo = "policy"`` tables: keys, files and trust, checked by load_study
without importing SB3 or the user's code."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from robustlab.study import StudyError, load_study
from tests.agents.external.conftest import study_text

ROOT = Path(__file__).resolve().parents[3]

SB3_AGENT = '[[agents]]\nname = "mine"\nalgo = "sb3"\npath = "{path}"\nclass = "PPO"\n{extra}\n'


def _write(folder: Path, agents: str) -> Path:
    path = folder / "study.toml"
    path.write_text(study_text(agents))
    return path


def _zip(folder: Path) -> Path:
    path = folder / "model.zip"
    shutil.make_archive(str(path.with_suffix("")), "zip", root_dir=folder, base_dir=".")
    return path


def test_an_sb3_path_is_made_absolute_against_the_study_folder(tmp_path):
    _zip(tmp_path)
    spec = load_study(_write(tmp_path, SB3_AGENT.format(path="model.zip", extra="")))
    assert spec.agents[0].settings == {"path": str(tmp_path / "model.zip"), "class": "PPO"}


@pytest.mark.parametrize(
    ("table", "expected"),
    [
        (
            '[[agents]]\nname = "m"\nalgo = "sb3"\nclass = "PPO"\n',
            "agents[0].path is required",
        ),
        (
            '[[agents]]\nname = "m"\nalgo = "sb3"\npath = "model.zip"\nclas = "PPO"\n',
            "agents[0]: unknown key 'clas'; did you mean 'class'? known: path, class, trusted",
        ),
        (
            '[[agents]]\nname = "m"\nalgo = "policy"\nentry = "my_pd.make"\n',
            "agents[0].entry: expected 'package.module:function' (dotted names, one ':'), got "
            "'my_pd.make'",
        ),
        (
            '[[agents]]\nname = "m"\nalgo = "sb3"\npath = "model.zip"\nclass = "PPO"\n'
            'train_perturbations = [{ name = "sensor_noise", arguments = { std = 0.1 } }]\n',
            "agents[0].train_perturbations: sb3 agents are loaded, not trained here, so they "
            "take no train_perturbations",
        ),
    ],
)
def test_bad_tables_are_one_clear_error(tmp_path, table, expected):
    _zip(tmp_path)
    with pytest.raises(StudyError) as error:
        load_study(_write(tmp_path, table))
    assert str(error.value) == f"{tmp_path / 'study.toml'}: {expected}"


def test_a_missing_or_non_zip_file_is_refused(tmp_path):
    study = _write(tmp_path, SB3_AGENT.format(path="gone.zip", extra=""))
    with pytest.raises(StudyError) as error:
        load_study(study)
    assert str(error.value) == (
        f"{study}: agents[0].path: {tmp_path / 'gone.zip'}: no such file (relative to {tmp_path})"
    )
    (tmp_path / "gone.zip").write_text("not a zip")
    with pytest.raises(StudyError, match="not a zip file; expected what SB3's model.save writes"):
        load_study(study)


def test_a_file_outside_the_study_folder_needs_trusted(tmp_path):
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    model = _zip(outside)
    folder = tmp_path / "studies"
    folder.mkdir()
    study = _write(folder, SB3_AGENT.format(path=model, extra=""))
    with pytest.raises(StudyError) as error:
        load_study(study)
    assert str(error.value) == (
        f"{study}: agents[0].path: {model} lies outside the study's folder {folder}; an SB3 zip "
        "holds pickles, which run code when loaded: set trusted = true if you trust this "
        "file, or move it into the study's folder"
    )
    relative = _write(folder, SB3_AGENT.format(path="../elsewhere/model.zip", extra=""))
    with pytest.raises(StudyError, match="lies outside the study's folder"):
        load_study(relative)
    trusted = _write(folder, SB3_AGENT.format(path=model, extra="trusted = true"))
    assert load_study(trusted).agents[0].settings["path"] == str(model)


def test_load_study_imports_neither_sb3_nor_user_code(tmp_path):
    _zip(tmp_path)
    (tmp_path / "boom.py").write_text("raise SystemExit('user code ran')\n")
    agents = SB3_AGENT.format(path="model.zip", extra="") + (
        '[[agents]]\nname = "own"\nalgo = "policy"\nentry = "boom:make"\n'
    )
    study = _write(tmp_path, agents)
    code = (
        f"import sys; sys.path.insert(0, {str(tmp_path)!r})\n"
        "from robustlab.study import load_study\n"
        f"spec = load_study({str(study)!r})\n"
        "print(sorted(m for m in ('torch', 'stable_baselines3', 'boom') if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "[]"
