"""Import is lazy for real: validating configs and studies loads no learner or control library.

Each case runs in a fresh interpreter (this one has torch loaded already) and prints which of the
heavy modules it ended up importing.
"""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from tests.shipped_studies import shipped_studies
from tests.study.conftest import TINY_STUDY

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("torch", "stable_baselines3", "control", "filterpy")
REPORT = f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))"

LIGHT_STUDY = TINY_STUDY + '\n[[agents]]\nname = "lqg"\nalgo = "lqg"\nmeasured = ["x", "theta"]\n'
"""The study tests' tiny study (LQR, REINFORCE) with an LQG as well."""


def _heavy_modules_after(code: str) -> list[str]:
    done = subprocess.run(
        [sys.executable, "-c", f"import sys\n{code}\n{REPORT}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    return ast.literal_eval(done.stdout.strip().splitlines()[-1])


def test_importing_robustlab_and_its_agents_loads_nothing_heavy():
    code = (
        "import robustlab, robustlab.agents, robustlab.agents.reinforce, "
        "robustlab.agents.classical\n"
        "import robustlab.agents.reinforce.config, robustlab.agents.classical.config"
    )
    assert _heavy_modules_after(code) == []


def test_reinforce_and_classical_configs_load_nothing_heavy():
    code = (
        "from robustlab.agents import ALGORITHMS\n"
        "for name in ('reinforce', 'lqr', 'lqg'):\n"
        "    ALGORITHMS[name].make_config({})\n"
        "from robustlab.agents.reinforce import ReinforceConfig\n"
        "from robustlab.agents.classical import LqgConfig\n"
        "ReinforceConfig(baseline='average'), LqgConfig(measured=['x'])"
    )
    assert _heavy_modules_after(code) == []


def test_loading_a_study_of_reinforce_lqr_and_lqg_loads_nothing_heavy(tmp_path):
    (tmp_path / "light.toml").write_text(LIGHT_STUDY)
    code = f"import robustlab\nrobustlab.study.load_study({str(tmp_path / 'light.toml')!r})"
    assert _heavy_modules_after(code) == []


def test_loading_a_saved_lqr_imports_only_what_lqr_needs(tmp_path):
    from robustlab.agents import ALGORITHMS

    entry = ALGORITHMS["lqr"]
    result = entry.train(entry.make_config({}), None, 0, env_id="robustlab/CartPoleLab-v0")
    result.policy.save(tmp_path)
    code = f"from robustlab.agents import load_policy\nload_policy({str(tmp_path)!r}).act"
    assert _heavy_modules_after(code) == ["control"]


def test_loading_the_shipped_studies_imports_neither_torch_nor_sb3():
    studies = sorted(str(p.relative_to(ROOT)) for p in shipped_studies())
    assert len(studies) >= 5, studies
    code = (
        "import robustlab\n"
        f"for path in {studies!r}:\n"
        "    robustlab.load_study(path)\n"
        "from robustlab.agents import ALGORITHMS\n"
        "for entry in ALGORITHMS.values():\n"
        "    if not entry.external:  # their tables name a file\n"
        "        entry.make_config({})"
    )
    assert _heavy_modules_after(code) == []


def test_ppo_and_sac_configs_with_hyperparameters_load_nothing_heavy():
    code = (
        "from robustlab.agents.sb3 import PpoConfig, SacConfig\n"
        "PpoConfig(hyperparams={'n_steps': 64}, policy_kwargs={'activation_fn': 'tanh'})\n"
        "SacConfig(hyperparams={'learning_starts': 10})"
    )
    assert _heavy_modules_after(code) == []


@pytest.mark.parametrize(
    "package", ["robustlab.agents.reinforce", "robustlab.agents.sb3", "robustlab.agents.classical"]
)
def test_every_lazy_name_is_its_modules_object(package):
    module = importlib.import_module(package)
    assert module.__all__ and set(module.__all__) <= set(dir(module))
    for name in module.__all__:
        source = importlib.import_module(f"{package}.{module._EXPORTS[name]}")
        assert getattr(module, name) is getattr(source, name), name
    with pytest.raises(AttributeError, match=f"module '{package}' has no attribute 'nope'"):
        module.nope  # noqa: B018
