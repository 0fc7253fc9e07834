"""Studies on any gymnasium env: success per env, and the perturbations an env cannot take
refused at validation with the reason."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from robustlab.study import StudyError
from robustlab.study.environments import RETURN_BELOW, judge_success, success_rule
from robustlab.study.spec import EnvSpec, parse_study

ROOT = Path(__file__).resolve().parents[2]


def _rows() -> pd.DataFrame:
    # what a rollout gives: success = reached the time limit without terminating
    return pd.DataFrame(
        {
            "return": [-150.0, -250.0, 30.0],
            "success": [True, True, False],
            "failure": ["", "", "angle"],
        }
    )


def test_an_env_without_declared_success_records_it_as_missing():
    judged = judge_success(EnvSpec(id="Pendulum-v1"), _rows())
    assert judged["success"].isna().all()
    assert str(judged["success"].dtype) == "boolean"


def test_return_at_least_judges_each_episode_by_its_return():
    env = EnvSpec(id="Pendulum-v1", success={"return_at_least": -200})
    judged = judge_success(env, _rows())
    assert judged["success"].tolist() == [True, False, True]
    assert judged["failure"].tolist() == ["", RETURN_BELOW, "angle"]


def test_both_conditions_must_hold():
    env = EnvSpec(id="Pendulum-v1", success={"return_at_least": 0, "reached_truncation": True})
    assert judge_success(env, _rows())["success"].tolist() == [False, False, False]


def test_the_cart_poles_succeed_by_reaching_the_time_limit():
    rule = success_rule(EnvSpec())
    assert rule.reached_truncation and rule.return_at_least is None
    assert judge_success(EnvSpec(), _rows())["success"].tolist() == [True, True, False]


def test_a_spec_without_success_dumps_as_before_the_key_existed():
    assert "success" not in EnvSpec().model_dump()
    declared = EnvSpec(success={"return_at_least": -200}).model_dump()
    assert declared["success"] == {"return_at_least": -200.0, "reached_truncation": False}


def _study(**env) -> dict:
    return {
        "name": "p",
        "seeds": [0],
        "env": {"id": "Pendulum-v1", **env},
        "agents": [{"name": "sac", "algo": "sac", "timesteps": 1000}],
        "competence": {"metric": "return", "threshold": -200},
    }


def _error(data: dict) -> str:
    with pytest.raises(StudyError) as error:
        parse_study(data, "s.toml")
    return str(error.value)


def test_the_success_gate_needs_a_success_the_env_defines():
    data = _study()
    del data["competence"]
    assert _error(data) == (
        "s.toml: competence.metric: 'Pendulum-v1' defines no success; declare one in the env "
        "table (success = { return_at_least = ... } or { reached_truncation = true }), or give "
        'metric = "return" with a threshold in return units'
    )
    data["env"]["success"] = {"return_at_least": -200}
    assert parse_study(data).competence.metric == "success"


def test_an_empty_success_table_is_refused():
    assert "give return_at_least, or reached_truncation = true" in _error(_study(success={}))


def test_push_is_refused_on_an_env_without_a_force_input():
    data = _study()
    data["sweeps"] = [
        {"perturbation": "push", "factor": "force", "levels": [0, 5], "arguments": {"times": [1]}}
    ]
    message = _error(data)
    assert message.startswith(
        "s.toml: sweeps[0]: cannot be applied to 'Pendulum-v1': push: Pendulum-v1 has no "
        "external force input: its only input is the agent's torque"
    )
    assert message.endswith(
        "(push: it pushes through an external force input: robustlab's cart-poles have one, and "
        "MuJoCo envs whose actuator drives a slide joint (a cart))"
    )


def test_reward_shaping_for_training_is_refused_with_the_field():
    data = _study()
    data["agents"][0]["reward"] = {"theta": 1.0}
    assert _error(data).startswith(
        "s.toml: agents[0].reward: cannot be applied to 'Pendulum-v1': reward: "
    )


def test_a_plant_parameter_the_env_lacks_is_refused():
    data = _study()
    data["sweeps"] = [
        {
            "perturbation": "drift",
            "factor": "parameters.pole_mass.value",
            "arguments": {"parameters": {"pole_mass": {"schedule": "constant", "value": 1}}},
            "levels": [1.0, 2.0],
        }
    ]
    assert _error(data) == (
        "s.toml: sweeps[0]: cannot be applied to 'Pendulum-v1': drift: parameters: unknown "
        "parameter(s) ['pole_mass'] of Pendulum-v1; known: g, m, l"
    )


def test_sensor_latency_actuator_and_plant_perturbations_apply_to_pendulum():
    data = _study()
    data["sweeps"] = [
        {"perturbation": "sensor_noise", "factor": "std", "levels": [0, 0.1]},
        {"perturbation": "obs_delay", "factor": "steps", "levels": [0, 2]},
        {"perturbation": "action_delay", "factor": "steps", "levels": [0, 2]},
        {"perturbation": "action_noise", "factor": "std", "levels": [0, 0.5]},
        {"perturbation": "saturation", "factor": "force_limit", "levels": [2, 1]},
        {
            "perturbation": "drift",
            "factor": "parameters.m.value",
            "arguments": {"parameters": {"m": {"schedule": "constant", "value": 1}}},
            "levels": [1.0, 2.0],
        },
    ]
    data["agents"][0]["train_perturbations"] = [
        {"name": "randomize", "arguments": {"parameters": {"l": {"distribution": "uniform",
                                                                  "low": 0.8, "high": 1.2}}}}
    ]  # fmt: skip
    assert len(parse_study(data).sweeps) == 6


def test_mujoco_lqr_needs_a_mujoco_env():
    data = _study()
    data["agents"].append({"name": "lqr", "algo": "mujoco_lqr"})
    assert _error(data) == (
        "s.toml: agents[1].algo: mujoco_lqr needs a MuJoCo env (gymnasium[mujoco]), not "
        "'Pendulum-v1'"
    )


def test_a_mujoco_study_without_mujoco_says_what_to_install():
    # mujoco hidden from a fresh interpreter: what a user without the extra sees
    code = (
        "import sys; sys.modules['mujoco'] = None\n"
        "from robustlab.study.spec import parse_study\n"
        "try:\n"
        "    parse_study({'name': 'p', 'seeds': [0], 'env': {'id': 'InvertedPendulum-v5'},\n"
        "                 'agents': [{'name': 'sac', 'algo': 'sac', 'timesteps': 1000}]},\n"
        "                's.toml')\n"
        "except Exception as error:\n"
        "    print(type(error).__name__, error)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    message = out.stdout.strip()
    assert message.startswith("StudyError s.toml: env.id: 'InvertedPendulum-v5' needs a package")
    assert message.endswith('(pip install -e ".[mujoco]")')


def test_the_shipped_pendulum_study_validates():
    from robustlab.study import load_study

    spec = load_study(ROOT / "studies" / "pendulum.toml")
    assert spec.seeds == tuple(range(10))
    assert spec.env.success.return_at_least == -200


def test_the_shipped_mujoco_study_validates():
    pytest.importorskip("mujoco")
    from robustlab.study import load_study

    spec = load_study(ROOT / "studies" / "inverted_pendulum_mujoco.toml")
    assert spec.seeds == tuple(range(10))
    assert [a.algo for a in spec.agents] == ["mujoco_lqr", "sac", "ppo"]


def test_judged_rows_keep_their_other_columns():
    rows = _rows().assign(length=np.array([200, 200, 12]))
    judged = judge_success(EnvSpec(id="Pendulum-v1"), rows)
    assert judged["length"].tolist() == [200, 200, 12]
    assert rows["success"].tolist() == [True, True, False]  # the input is not edited


def test_a_search_on_success_needs_a_success_the_env_defines():
    data = _study()
    data["searches"] = [
        {"perturbation": "sensor_noise", "factor": "std", "range": [0, 1], "threshold": 0.5}
    ]
    assert _error(data).startswith("s.toml: searches[0].metric: 'Pendulum-v1' defines no success")
    data["searches"][0].update(metric="return", threshold=-500)
    assert parse_study(data).searches[0].metric == "return"


def test_stop_at_needs_a_survival_task():
    data = _study(success={"return_at_least": -200})
    data["agents"][0]["stop_at"] = {"success": 0.9}
    assert _error(data) == (
        "s.toml: agents[0].stop_at: stops when check episodes reach the time limit, which is "
        "not what success means on 'Pendulum-v1'; remove stop_at, or declare success = "
        "{ reached_truncation = true } for a survival task"
    )


def test_the_hardware_twin_is_evaluated_in_its_own_batched_env():
    from robustlab.envs import LabCartPoleTwinVectorEnv
    from robustlab.study.environments import make_envs

    spec = EnvSpec(id="robustlab/LabCartPoleTwinReal-v0")
    envs = make_envs(spec, 3)
    assert isinstance(envs.unwrapped, LabCartPoleTwinVectorEnv)
    envs.reset(seed=[0, 1, 2])
    assert envs.unwrapped.state.shape == (3, 4)  # the true state the behaviour metrics read
    same_step = make_envs(spec, 3, autoreset_mode="SameStep")  # not implemented by the twin
    assert not isinstance(same_step.unwrapped, LabCartPoleTwinVectorEnv)


def test_the_hardware_twin_is_a_survival_task():
    for env_id in ("robustlab/LabCartPoleTwinReal-v0", "robustlab/LabCartPoleTwin-v0"):
        assert success_rule(EnvSpec(id=env_id)).reached_truncation is True
