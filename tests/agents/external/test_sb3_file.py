"""``algo = "sb3"`` end to end: a PPO trained in the test, saved, and swept by a study through the
command line like a trained agent (one design, common random numbers, a report)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from robustlab.agents import ALGORITHMS, load_policy
from robustlab.cli import main
from robustlab.study import StudyError, load_study
from robustlab.study.plan import model_key, plan_study
from robustlab.study.runner import open_study
from tests.agents.external.conftest import study_text

AGENT = '[[agents]]\nname = "{name}"\nalgo = "sb3"\npath = "{path}"\nclass = "{cls}"\n\n'


def _study(folder: Path, ppo_zip: Path, *, agents: str | None = None, env: str = "") -> Path:
    shutil.copyfile(ppo_zip, folder / "my_ppo.zip")
    shutil.copyfile(ppo_zip, folder / "copy.zip")
    if agents is None:
        agents = (
            AGENT.format(name="mine", path="my_ppo.zip", cls="PPO")
            + AGENT.format(name="copy", path="copy.zip", cls="PPO")
            + '[[agents]]\nname = "lqr"\nalgo = "lqr"\n'
        )
    text = study_text(agents)
    if env:
        text = text.replace("robustlab/ContinuousCartPole-v1", env)
    path = folder / "study.toml"
    path.write_text(text)
    return path


def test_external_policies_are_one_design_loaded_not_trained():
    facts = {
        name: (a.classical, a.deterministic_in_seed, a.lockstep, a.curve_axis, a.external)
        for name, a in ALGORITHMS.items()
        if name in ("sb3", "policy")
    }
    assert facts == {
        "sb3": (False, True, False, None, True),
        "policy": (False, True, False, None, True),
    }
    assert ALGORITHMS["sb3"].train_rate is None, "it trains on no env steps"


def test_a_saved_ppo_is_swept_through_the_command_line(ppo_zip, tmp_path):
    study = _study(tmp_path, ppo_zip)
    runs, reports = tmp_path / "runs", tmp_path / "reports"
    argv = ["run", str(study), "--runs", str(runs), "--reports", str(reports), "--quiet"]
    assert main([*argv, "--workers", "1"]) == 0
    episodes = pd.read_parquet(runs / "mine" / "episodes.parquet")
    # 3 one-design policies × (nominal + 2 levels) × 4 episodes; the study's 2 seeds are one
    assert len(episodes) == 3 * 3 * 4
    assert set(episodes.train_seed) == {0}
    assert set(episodes.loc[episodes.agent == "mine", "algorithm"]) == {"sb3"}
    # common random numbers: the same file under two names acts the same on the same draws
    mine = episodes[episodes.agent == "mine"].reset_index(drop=True)
    copy = episodes[episodes.agent == "copy"].reset_index(drop=True)
    np.testing.assert_array_equal(mine["return"], copy["return"])
    assert (reports / "mine" / "index.html").exists()
    # the cache is keyed by content: two copies of one file are one cache entry
    entries = [p for p in (runs / ".cache" / "models").iterdir() if p.is_dir()]
    assert len(entries) == 2, "the PPO file once, the LQR once"
    policy = load_policy(runs / "mine" / "models" / "mine" / "seed_0")
    assert policy.algo == "sb3"
    assert policy.act(np.zeros((3, 4), dtype=np.float32)).shape == (3, 1)


def test_the_cache_key_holds_the_files_hash_not_its_path(ppo_zip, tmp_path):
    spec = load_study(_study(tmp_path, ppo_zip))
    mine, copy = spec.agents[0], spec.agents[1]
    assert model_key(spec, mine, 0) == model_key(spec, copy, 0)
    data = bytearray((tmp_path / "copy.zip").read_bytes())
    (tmp_path / "copy.zip").write_bytes(bytes(data) + b"\0")  # zip readers skip trailing bytes
    assert model_key(spec, mine, 0) != model_key(spec, copy, 0)


def test_an_unknown_class_is_refused_when_the_study_is_planned(ppo_zip, tmp_path):
    agents = AGENT.format(name="mine", path="my_ppo.zip", cls="PPOO")
    spec = load_study(_study(tmp_path, ppo_zip, agents=agents))  # loading imports no SB3
    with pytest.raises(StudyError) as error:
        plan_study(spec)
    assert str(error.value).startswith(
        "study 'mine': agents[0].class: unknown SB3 class 'PPOO'; known: A2C, DDPG, DQN, "
    )
    study = tmp_path / "study.toml"
    with pytest.raises(StudyError, match=rf"^{study}: agents\[0\].class: unknown SB3 class"):
        open_study(study, runs_root=tmp_path / "runs")


def test_a_model_of_other_spaces_is_one_clear_error(ppo_zip, tmp_path, capsys):
    agents = AGENT.format(name="mine", path="my_ppo.zip", cls="PPO")
    study = _study(tmp_path, ppo_zip, agents=agents, env="robustlab/CartPole-v1")
    argv = ["run", str(study), "--runs", str(tmp_path / "runs"), "--quiet", "--workers", "1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("robustlab: error: ")
    assert "the model's action space is Box(-1.0, 1.0, (1,), float32), the study's env has " in err
    assert "Traceback" not in err


class _Recurrent:
    """A stand-in for a recurrent SB3 model (RecurrentPPO): it counts steps in its state."""

    def __init__(self):
        self.starts = []

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.starts.append(episode_start.copy())
        state = np.zeros(len(obs)) if state is None else state
        state = np.where(episode_start, 0, state) + 1
        return state[:, None].copy(), state


def test_a_recurrent_models_state_is_carried_and_cleared_at_resets(tmp_path):
    from robustlab.agents.external.sb3_file import ExternalSb3Policy

    model = _Recurrent()
    policy = ExternalSb3Policy(model, "RecurrentPPO", tmp_path / "m.zip", "0" * 64)
    obs = np.zeros((2, 4), dtype=np.float32)
    policy.reset(np.ones(2, dtype=bool))
    assert policy.act(obs).ravel().tolist() == [1, 1]
    assert policy.act(obs).ravel().tolist() == [2, 2]
    policy.reset(np.array([False, True]))
    assert policy.act(obs).ravel().tolist() == [3, 1]
    assert [s.tolist() for s in model.starts] == [[True, True], [False, False], [False, True]]
