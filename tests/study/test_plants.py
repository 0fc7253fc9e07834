"""``[eval] plants``: one condition per plant and policy, evaluated on the plant's env."""

from __future__ import annotations

import pytest

from robustlab.study.errors import StudyError
from robustlab.study.plan import plan_study
from robustlab.study.plants import PLANT_FACTOR, plant_spec
from robustlab.study.spec import parse_study

STUDY = {
    "name": "t",
    "seeds": [0, 1],
    "env": {"id": "robustlab/LabCartPoleTwinSim-v0"},
    "agents": [{"name": "lqr", "algo": "lqr"}, {"name": "ppo", "algo": "ppo", "timesteps": 16384}],
    "eval": {"episodes": 2, "plants": {"twin_real": {"id": "robustlab/LabCartPoleTwinReal-v0"}}},
}


def test_every_designed_policy_gets_one_cell_per_plant_on_the_plant_s_env():
    spec = parse_study(STUDY)
    plan = plan_study(spec)
    plant_cells = [c for c in plan.eval if c.condition == "twin_real"]
    # LQR is one design (one seed), PPO two seeds
    assert sorted((c.agent, c.seed) for c in plant_cells) == [("lqr", 0), ("ppo", 0), ("ppo", 1)]
    assert all(c.factor == PLANT_FACTOR and c.level == 0.0 for c in plant_cells)
    on_plant = plant_spec(spec, "twin_real")
    assert {on_plant.env_of(a).id for a in on_plant.agents} == {"robustlab/LabCartPoleTwinReal-v0"}
    assert plant_spec(spec, "nominal") is spec


def test_a_plant_named_like_a_sweep_is_refused():
    study = {**STUDY, "eval": {"plants": {"nominal": {"id": "robustlab/LabCartPoleTwin-v0"}}}}
    with pytest.raises(StudyError, match="eval.plants.nominal"):
        plan_study(parse_study(study))


def test_identify_runs_once_and_writes_the_run_s_identified_model(tmp_path):
    from robustlab.study.plants import identify_plant
    from robustlab.sysid import load_identified

    study = {
        **STUDY,
        "env": {"id": "robustlab/ContinuousCartPole-v1"},
        "identify": {
            "env": {"id": "robustlab/ContinuousCartPole-v1", "params": {"cart_mass": 1.3}},
            "episodes": 1,
            "fields": ["cart_mass"],
        },
    }
    spec = parse_study(study)
    path = identify_plant(spec, tmp_path / "identified.toml")
    result = load_identified(path)
    assert abs(result.params.cart_mass - 1.3) < 1e-3 and result.prior.cart_mass == 1.0
    stamp = path.stat().st_mtime_ns
    assert identify_plant(spec, path) == path and path.stat().st_mtime_ns == stamp


def test_identify_names_an_unknown_field():
    study = {
        **STUDY,
        "identify": {"env": {"id": "robustlab/LabCartPoleTwinReal-v0"}, "fields": ["mass"]},
    }
    with pytest.raises(StudyError, match=r"identify\.fields"):
        parse_study(study)


IDENTIFY = {
    "env": {"id": "robustlab/ContinuousCartPole-v1", "params": {"cart_mass": 1.3}},
    "episodes": 1,
    "fields": ["cart_mass"],
}
IDENTIFIED_STUDY = {
    "name": "ident",
    "seeds": [0],
    "env": {"id": "robustlab/ContinuousCartPole-v1", "max_episode_steps": 50},
    "identify": IDENTIFY,
    "agents": [
        {"name": "lqr-datasheet", "algo": "lqr"},
        {
            "name": "lqr-identified",
            "algo": "lqr",
            "env": {
                "id": "robustlab/ContinuousCartPole-v1",
                "max_episode_steps": 50,
                "params_from": "identify",
                "params": {"pole_mass": 0.1},
            },
        },
    ],
    "eval": {"episodes": 2},
}


def test_an_agent_designed_on_the_identified_model_end_to_end(tmp_path):
    import json

    from robustlab import run_study
    from robustlab.study.runner import open_study, verify_run
    from robustlab.sysid import load_identified

    spec = parse_study(IDENTIFIED_STUDY)
    written = plan_study(spec).train[1].key
    run_dir = run_study(spec, runs_root=tmp_path, reports_root=None, workers=1, quiet=True)
    identified = load_identified(run_dir / "identified.toml").params.cart_mass
    assert abs(identified - 1.3) < 1e-3
    # designed on the identified model (and the other fields as written), the datasheet one not
    design = json.loads((run_dir / "models/lqr-identified/seed_0/policy.json").read_text())
    assert design["model_params"]["cart_mass"] == identified
    assert design["model_params"]["pole_mass"] == 0.1
    datasheet = json.loads((run_dir / "models/lqr-datasheet/seed_0/policy.json").read_text())
    assert datasheet["model_params"]["cart_mass"] == 1.0
    # the cache key names the identified values; the manifest records them
    run = open_study(spec, runs_root=tmp_path, quiet=True)
    assert run.plan.train[1].key != written
    assert run.plan.train[0].key == plan_study(spec).train[0].key
    manifest = json.loads((run_dir / "manifest.json").read_text())
    agent = manifest["spec"]["agents"][1]["env"]
    assert agent["params"]["cart_mass"] == identified and agent["params_from"] == "identify"
    assert verify_run(run_dir) == []  # the resolved manifest hashes as the study file
    # a rerun keeps the identification and retrains nothing
    stamp = (run_dir / "identified.toml").stat().st_mtime_ns
    model = run_dir / "models/lqr-identified/seed_0/policy.json"
    model_stamp = model.stat().st_mtime_ns
    run_study(spec, runs_root=tmp_path, reports_root=None, workers=1, quiet=True)
    assert (run_dir / "identified.toml").stat().st_mtime_ns == stamp
    assert model.stat().st_mtime_ns == model_stamp


def test_a_changed_identify_table_identifies_again(tmp_path):
    from robustlab.study.plants import identify_plant
    from robustlab.sysid import load_identified

    path = identify_plant(parse_study(IDENTIFIED_STUDY), tmp_path / "identified.toml")
    changed = {**IDENTIFIED_STUDY, "identify": {**IDENTIFY, "env": {
        "id": "robustlab/ContinuousCartPole-v1", "params": {"cart_mass": 1.6}}}}  # fmt: skip
    identify_plant(parse_study(changed), path)
    assert abs(load_identified(path).params.cart_mass - 1.6) < 1e-3


@pytest.mark.parametrize(
    ("change", "field", "expected"),
    [
        ({"identify": None}, "agents[1].env.params_from", "an [identify] table"),
        (
            {"agent_params": {"cart_mass": 2.0}},
            "agents[1].env.params",
            "no field that [identify] fits (cart_mass)",
        ),
        ({"agent_id": "robustlab/LabCartPoleTwin-v0"}, "agents[1].env.id", "CartPoleParams"),
        ({"identify_from": True}, "identify.env.params_from", "none"),
    ],
)
def test_params_from_is_refused_where_it_cannot_be_honoured(change, field, expected):
    import copy

    study = copy.deepcopy(IDENTIFIED_STUDY)
    env = study["agents"][1]["env"]
    if "identify" in change:
        del study["identify"]
    if "agent_params" in change:
        env["params"] = change["agent_params"]
    if "agent_id" in change:
        env["id"] = change["agent_id"]
        del env["params"]
    if "identify_from" in change:
        study["identify"]["env"]["params_from"] = "identify"
    with pytest.raises(StudyError) as error:
        parse_study(study)
    assert error.value.field == field and expected in error.value.expected


def test_an_env_without_params_from_dumps_as_before():
    from robustlab.study.spec import EnvSpec

    # so the hash and the model keys of every study written before it stay as they were
    assert EnvSpec().model_dump() == {"id": EnvSpec().id, "params": {}, "max_episode_steps": None}


def test_replaying_a_plant_cell_runs_on_the_plant(tmp_path):
    from robustlab import run_study
    from robustlab.study.replay import replay

    study = {
        "name": "replayed",
        "seeds": [0],
        "env": {"id": "robustlab/LabCartPoleTwinSim-v0", "max_episode_steps": 40},
        "agents": [{"name": "lqr", "algo": "lqr"}],
        "eval": {
            "episodes": 2,
            "plants": {
                "twin_real": {"id": "robustlab/LabCartPoleTwinReal-v0", "max_episode_steps": 40}
            },
        },
    }
    run_dir = run_study(
        parse_study(study), runs_root=tmp_path, reports_root=None, workers=1, quiet=True
    )
    on_plant = replay(run_dir, "lqr", "twin_real", 1, out=tmp_path / "r")
    on_sim = replay(run_dir, "lqr", "nominal", 1, out=tmp_path / "r")
    assert on_plant.measures == on_plant.recorded and on_plant.recorded is not None
    assert on_plant.trace["time_s"].iloc[1] == 0.02
    # the real preset's voltage (its own info key) is in the plant's trace, not in the sim's
    assert "voltage" in on_plant.trace and "voltage" not in on_sim.trace
    assert not on_plant.trace["x"].equals(on_sim.trace["x"])


def test_cells_written_before_the_plant_columns_get_their_defaults(tmp_path):
    import pandas as pd

    from robustlab import run_study
    from robustlab.study import store
    from robustlab.study.plants import PLANT_COLUMNS
    from robustlab.study.runner import open_study

    study = {
        "name": "old",
        "seeds": [0],
        "env": {"id": "robustlab/ContinuousCartPole-v1", "max_episode_steps": 20},
        "agents": [{"name": "lqr", "algo": "lqr"}],
        "eval": {"episodes": 2},
    }
    spec = parse_study(study)
    run_dir = run_study(spec, runs_root=tmp_path, reports_root=None, workers=1, quiet=True)
    (cell,) = sorted((run_dir / "cells").glob("*.parquet"))
    old = pd.read_parquet(cell).drop(columns=list(PLANT_COLUMNS))
    store.atomic_write_parquet(cell, old)  # as an older robustlab wrote it, checksum and all
    run = open_study(spec, runs_root=tmp_path, quiet=True)
    run.collect()
    episodes = pd.read_parquet(run_dir / "episodes.parquet")
    assert (episodes["deadline_misses"] == 0).all() and episodes["latency_mean_s"].isna().all()
    assert str(episodes["deadline_misses"].dtype) == "int64"


def test_a_plant_changed_under_its_name_is_a_new_cell():
    import copy

    changed = copy.deepcopy(STUDY)
    changed["eval"]["plants"]["twin_real"]["params"] = {"coulomb_friction": 2.0}
    before = {c.cell_id for c in plan_study(parse_study(STUDY)).eval}
    after = {c.cell_id for c in plan_study(parse_study(changed)).eval}
    assert {c for c in before ^ after if "twin_real" not in c} == set()  # nominal: the same
    assert len(before - after) == 3 and len(after - before) == 3  # lqr, ppo seeds 0 and 1
