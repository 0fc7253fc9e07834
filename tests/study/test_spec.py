"""Study files: the documented shape validates; bad ones fail with one clear message."""

import subprocess
import sys
from pathlib import Path

import pytest

from robustlab.cli import main
from robustlab.study import StudyError, load_study
from tests.shipped_studies import shipped_studies
from tests.study.conftest import TINY_STUDY

ROOT = Path(__file__).resolve().parents[2]


def test_shipped_studies_validate():
    paths = shipped_studies()
    assert paths, "the project ships studies"
    for path in paths:
        spec = load_study(path)
        assert spec.name == path.stem


# Computed before issue 11's refactor (after issue 20 added eval.max_batch): a move of a module
# or a config base must change neither the run folder's spec hash nor a cached model's key.
# Issues 13/14 add [competence] (default success >= 0.9) and [[searches]] to every resolved spec:
# the spec hashes changed then, the model keys did not. Issue 15 adds each learned agent's
# `tuning` statement to the study files: their spec hashes changed, their model keys did not.
PINNED = {
    # issue 15: 10 REINFORCE and PPO seeds, 5 SAC (REINFORCE trains its seeds together, so its
    # model keys changed)
    "lab_reproduction": ("381ffe9436699acddec8", "faa401adca412b52"),
    # issue 15: tuned PPO/SAC settings, stop_at and 10 seeds (5 in the quick start); LQR's model
    # key is unchanged
    "quickstart": ("7b75d21043b57e39118b", "a7040fc4f2eccd24"),
    "reward_shaping": ("560e0c921f5c06089636", "a7040fc4f2eccd24"),
    "robustness_sweep": ("185ff82da092ca4e7cd5", "a7040fc4f2eccd24"),
    "sim_to_real": ("fccce8f09df5cbec7e75", "a7040fc4f2eccd24"),
    "limits": ("b548cf546a05bd87753b", "a7040fc4f2eccd24"),
}


@pytest.mark.parametrize("name", sorted(PINNED))
def test_shipped_studies_keep_their_spec_hash_and_model_keys(name):
    from robustlab.study.plan import model_key
    from robustlab.study.runner import spec_hash

    spec = load_study(ROOT / "studies" / f"{name}.toml")
    first = spec.agents[0]
    assert (spec_hash(spec), model_key(spec, first, spec.seeds_of(first)[0])) == PINNED[name]


def test_shipped_drift_sweeps_ramp_over_2_s_then_hold_the_level():
    # issue 13 (REVIEW finding 6): a drift reaches its labelled level at 2 s, not at the last step
    import gymnasium as gym

    from robustlab.agents import ALGORITHMS
    from robustlab.envs import CartPoleParams
    from robustlab.study.levels import sweep_points
    from robustlab.wrappers import apply_perturbations

    algo = ALGORITHMS["lqr"]
    lqr = algo.train(algo.make_config({}), None, 0, env_id="robustlab/ContinuousCartPole-v1").policy
    ramps = 0
    for path in shipped_studies():
        for sweep in load_study(path).sweeps:
            tables = sweep.arguments.get("parameters", {}) if sweep.perturbation == "drift" else {}
            for parameter, table in tables.items():
                if table["schedule"] != "ramp":
                    continue
                ramps += 1
                assert (table["duration"], table.get("time", 0.0)) == (2.0, 0.0), sweep.name
                point = min(sweep_points(sweep), key=lambda p: abs(p.level - 2.0))
                env = apply_perturbations(
                    gym.make("robustlab/ContinuousCartPole-v1"), point.perturbations
                )
                obs, _ = env.reset(seed=0)
                for n in range(1, 121):  # step n runs at t = (n - 1) · 0.02 s
                    obs, _, terminated, _, info = env.step(lqr.act(obs[None])[0])
                    assert not terminated, f"LQR holds {sweep.name} at {point.level}"
                    if n >= 101:  # t >= 2 s: the level, held
                        expected = point.level * getattr(CartPoleParams(), parameter)
                        assert info["drift"][parameter] == pytest.approx(expected), sweep.name
    assert ramps == 3


def test_the_tiny_study_round_trips(tiny_study):
    spec = load_study(tiny_study)
    assert [a.name for a in spec.agents] == ["lqr", "reinforce"]
    assert spec.agents[1].settings == {
        "episodes": 30,
        "baseline": {"kind": "constant", "value": 20},
    }
    assert spec.sweeps[1].levels == (0.0, 2.0, 6.0)
    assert spec.resolved()["eval"]["episodes"] == 8


def _replace(old: str, new: str) -> str:
    assert old in TINY_STUDY, old
    return TINY_STUDY.replace(old, new, 1)


MALFORMED = [
    (
        "unknown top-level key",
        'colour = "blue"\n' + TINY_STUDY,
        "bad.toml: unknown key 'colour'; known: name, description, seeds, env, agents, eval, "
        "sweeps",
    ),
    (
        "unknown algorithm",
        _replace('algo = "lqr"', 'algo = "dqn"'),
        "agents[0].algo: unknown algorithm 'dqn'; known: lqg, lqr, mujoco_lqr, policy, ppo, "
        "reinforce, sac, sb3",
    ),
    (
        "unknown perturbation",
        _replace('perturbation = "sensor_noise"', 'perturbation = "sensor_nois"'),
        "sweeps[0].perturbation: unknown perturbation or profile 'sensor_nois'; known",
    ),
    (
        "wrong type",
        _replace("episodes = 8", 'episodes = "many"'),
        "eval.episodes must be an integer, got 'many'",
    ),
    (
        "negative level",
        _replace("levels = [0.0, 0.1, 0.4]", "levels = [0.0, -0.1]"),
        "sweeps[0].levels[1]: expected a level >= 0, got -0.1",
    ),
    (
        "empty sweep",
        _replace("levels = [0.0, 0.1, 0.4]", "levels = []"),
        "sweeps[0].levels: expected at least one level",
    ),
    (
        "duplicate agent name",
        _replace('name = "reinforce"', 'name = "lqr"'),
        "agents[1].name: duplicate agent name 'lqr'",
    ),
    (
        "unreadable TOML",
        TINY_STUDY + "\n[[agents]\n",
        "is not valid TOML",
    ),
    (
        "unknown agent setting",
        _replace("episodes = 30", "epsiodes = 30"),
        "agents[1]",
    ),
    (
        "unknown eval key",
        _replace("episodes = 8", "episodes = 8\nepisdoes = 3"),
        "eval: unknown key 'episdoes'; did you mean 'episodes'? "
        "known: episodes, max_batch, seed, deterministic, nominal",
    ),
    (
        "no seeds",
        _replace("seeds = [0, 1]", "seeds = []"),
        "seeds must have at least 1 item, got []",
    ),
    (
        "unknown env id",
        _replace('env = { id = "robustlab/ContinuousCartPole-v1" }', 'env = { id = "Nope-v0" }'),
        "env.id: unknown gymnasium id 'Nope-v0'",
    ),
    (
        "LQR without a linear model",
        _replace(
            'env = { id = "robustlab/ContinuousCartPole-v1" }', 'env = { id = "Pendulum-v1" }'
        ),
        "agents: lqr need the cart-pole's linear model",
    ),
    (
        "missing factor",
        _replace('factor = "std"\n', ""),
        "sweeps[0].factor: required but missing",
    ),
    (
        "bad perturbation argument",
        _replace('factor = "std"', 'factor = "sdt"'),
        "sweeps[0]",
    ),
    (
        "unknown plant parameter",
        _replace(
            'env = { id = "robustlab/ContinuousCartPole-v1" }',
            'env = { id = "robustlab/ContinuousCartPole-v1", params = { pole_length = 1.0 } }',
        ),
        "env.params: unknown cart-pole parameter(s) ['pole_length']",
    ),
]


@pytest.mark.parametrize(("case", "text", "message"), MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_studies_exit_2_with_one_message_and_leave_no_files(
    case, text, message, tmp_path, capsys
):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(StudyError) as caught:
        load_study(path)
    assert str(caught.value).startswith(f"{path}: ")
    assert message in str(caught.value)
    runs = tmp_path / "runs"
    status = main(["run", str(path), "--runs", str(runs), "--quiet"])
    assert status == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0, "one message"
    assert message in err and str(path) in err
    assert not runs.exists(), "a bad study creates no run folder"


def test_missing_file_is_reported(tmp_path):
    with pytest.raises(StudyError, match="missing.toml: file not found"):
        load_study(tmp_path / "missing.toml")


def test_command_line_exit_status_is_2_in_a_real_process(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(_replace('algo = "lqr"', 'algo = "dqn"'))
    done = subprocess.run(
        [sys.executable, "-m", "robustlab.cli", "run", str(path), "--runs", str(tmp_path / "r")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 2
    assert "unknown algorithm 'dqn'" in done.stderr


BUDGET_STUDY = """
name = "budget"
seeds = [0]

[[agents]]
name = "ppo"
algo = "ppo"
timesteps = 20000
"""


def test_a_rounded_up_budget_is_warned_about_with_the_steps_that_train(tmp_path, capsys):
    import tomllib
    import warnings

    from robustlab.study.spec import BudgetWarning, parse_study

    with pytest.warns(BudgetWarning) as caught:
        parse_study(tomllib.loads(BUDGET_STUDY), "b.toml")
    assert [str(w.message) for w in caught] == [
        "b.toml: agents[0]: timesteps = 20000 trains 32768 steps: PPO's 8 envs × 2048 n_steps, "
        "rounded up to whole rollouts"
    ]
    exact = BUDGET_STUDY.replace("20000", "32768")
    with warnings.catch_warnings():
        warnings.simplefilter("error", BudgetWarning)
        parse_study(tomllib.loads(exact), "b.toml")
    study = tmp_path / "b.toml"
    study.write_text(BUDGET_STUDY)
    assert main(["run", str(study), "--dry-run", "--runs", str(tmp_path / "runs")]) == 0
    assert (
        "robustlab: warning: " + str(study) + ": agents[0]: timesteps = 20000 trains 32768 steps"
    ) in capsys.readouterr().err


def test_a_tuning_table_is_checked_and_is_not_an_algorithm_setting():
    from robustlab.study.plan import model_key
    from robustlab.study.spec import parse_study

    def study(**tuning) -> dict:
        agent = {"name": "ppo", "algo": "ppo", "timesteps": 16384, **tuning}
        return {"name": "s", "seeds": [0], "agents": [agent]}

    spec = parse_study(study(tuning={"settings_tried": 3, "record": "P1-P3 above"}))
    agent = spec.agents[0]
    assert agent.tuning is not None and agent.tuning.settings_tried == 3
    assert "tuning" not in agent.settings
    plain = parse_study(study())
    assert model_key(spec, agent, 0) == model_key(plain, plain.agents[0], 0)  # same models
    with pytest.raises(StudyError, match="settings_tried"):
        parse_study(study(tuning={"settings_tried": 0}))
    with pytest.raises(StudyError, match="tried"):
        parse_study(study(tuning={"tried": 3}))
