"""The algorithm registry: names, config validation, training through one interface."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from pydantic import ValidationError

from robustlab.agents import (
    ALGORITHMS,
    CURVE_FIELDS,
    Algorithm,
    Policy,
    TrainResult,
    build_config,
    curve_axis,
    is_classical,
    load_policy,
    resolve_model_params,
    write_policy_file,
)
from robustlab.agents.registry import (
    REPLAY_BYTES_PER_STEP,
    Rate,
    _import,
    replay_buffer_bytes,
    union_tags,
)
from robustlab.config import ConfigError, Problem, StrictConfig, known_keys
from robustlab.envs import CartPoleParams


def test_every_algorithm_is_registered():
    assert set(ALGORITHMS) == {
        "reinforce", "ppo", "sac", "lqr", "lqg", "mujoco_lqr", "sb3", "policy"
    }  # fmt: skip
    assert ALGORITHMS["reinforce"].train_many_path.endswith(":train_reinforce")


def test_each_algorithm_states_its_facts():
    facts = {
        name: (a.classical, a.deterministic_in_seed, a.lockstep, a.curve_axis, a.cost_rank)
        for name, a in ALGORITHMS.items()
    }
    assert facts == {
        "reinforce": (False, False, True, "episode", 2),
        "ppo": (False, False, False, "timesteps", 1),
        "sac": (False, False, False, "timesteps", 0),
        "lqr": (True, True, False, None, 4),
        "lqg": (True, True, False, None, 3),
        "mujoco_lqr": (True, True, False, None, 4),
        "sb3": (False, True, False, None, 5),  # loaded, not trained: one design
        "policy": (False, True, False, None, 5),
    }
    # the costliest first: SAC, PPO, REINFORCE, LQG, LQR, then what is only loaded
    assert sorted(ALGORITHMS, key=lambda n: ALGORITHMS[n].cost_rank) == [
        "sac",
        "ppo",
        "reinforce",
        "lqg",
        "lqr",
        "mujoco_lqr",
        "sb3",
        "policy",
    ]
    assert [n for n, a in ALGORITHMS.items() if a.external] == ["sb3", "policy"]


def test_each_algorithm_states_its_measured_cost():
    measured = {
        name: (
            a.train_rate and a.train_rate.env_steps_per_s,
            a.eval_rate and a.eval_rate.env_steps_per_s,
            a.slot_bytes,
            a.training_bytes_path is not None,
        )
        for name, a in ALGORITHMS.items()
    }
    assert measured == {
        "reinforce": (17_028, 147_000, 8192, False),
        "ppo": (2_031, 50_774, 4096, False),
        "sac": (27, 8_600, 4096, True),
        "lqr": (None, 1_013_074, 1024, False),
        "lqg": (None, 314_000, 2048, False),
        "mujoco_lqr": (None, None, None, False),  # not measured
        "sb3": (None, None, None, False),  # not measured: its class and network are the user's
        "policy": (None, None, None, False),
    }
    for a in ALGORITHMS.values():
        rates = [r for r in (a.train_rate, a.eval_rate) if r is not None]
        assert all("README" in r.source or "rate ×" in r.source for r in rates), a.name
        # what trains on env steps has a training rate; a design from the model has none
        assert (a.train_rate is None) == (a.classical or a.external), a.name


def test_training_memory_is_the_replay_buffer_where_there_is_one():
    sac, ppo = ALGORITHMS["sac"], ALGORITHMS["ppo"]
    assert REPLAY_BYTES_PER_STEP == 4 * 4 + 4 * 4 + 4 + 4 + 4 + 4
    small = sac.make_config({"timesteps": 5000, "hyperparams": {"buffer_size": 2000}})
    assert sac.training_bytes(small) == replay_buffer_bytes(small) == 2000 * 48
    assert sac.training_bytes(sac.make_config({"timesteps": 3000})) == 3000 * 48
    assert sac.training_bytes(sac.make_config({})) == 100_000 * 48, "SB3's 1e6 > timesteps"
    assert ppo.training_bytes(ppo.make_config({"timesteps": 3000})) == 0


def test_union_tags_follow_their_field():
    reinforce = ALGORITHMS["reinforce"].config_class
    tags = {("baseline", t) for t in ("none", "constant", "average", "value")}
    assert union_tags(reinforce) == tags
    assert all(union_tags(ALGORITHMS[n].config_class) == set() for n in ("ppo", "lqr", "lqg"))


@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_every_import_path_resolves(name):
    entry = ALGORITHMS[name]
    paths = (entry.config_path, entry.train_path, entry.train_many_path, entry.loader_path)
    for path in (*paths, entry.training_bytes_path):
        if path is not None:
            assert callable(_import(path)), path


def test_helpers_answer_for_names_from_a_results_table():
    assert [curve_axis(n) for n in ("reinforce", "ppo", "lqr")] == ["episode", "timesteps", None]
    assert [is_classical(n) for n in ("lqr", "lqg", "sac")] == [True, True, False]
    # a name this registry does not know (results written elsewhere) still reports
    assert curve_axis("dqn") == "timesteps" and is_classical("dqn") is False


def test_facts_are_checked():
    with pytest.raises(
        ValueError, match="toy: curve_axis: expected 'episode', 'timesteps' or None"
    ):
        Algorithm("toy", "m:C", "m:train", curve_axis="steps")
    with pytest.raises(ValueError, match="toy: cost_rank: expected >= 0, got -1"):
        Algorithm("toy", "m:C", "m:train", cost_rank=-1)
    with pytest.raises(ValueError, match="toy: slot_bytes: expected > 0, got 0"):
        Algorithm("toy", "m:C", "m:train", slot_bytes=0)
    with pytest.raises(ValueError, match=r"env_steps_per_s: expected > 0, got 0"):
        Rate(0, "a benchmark")
    with pytest.raises(ValueError, match="source: expected where the rate comes from"):
        Rate(10.0, "")
    toy = Algorithm("toy", "m:C", "m:train")
    assert (toy.classical, toy.deterministic_in_seed, toy.lockstep) == (False, False, False)
    assert (toy.curve_axis, toy.cost_rank, toy.loader_path) == ("timesteps", 0, None)
    assert (toy.train_rate, toy.eval_rate, toy.slot_bytes) == (None, None, None)
    assert toy.training_bytes(object()) == 0


def test_load_policy_errors_name_the_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="no saved policy here"):
        load_policy(tmp_path)
    (tmp_path / "policy.json").write_text("{not json")
    with pytest.raises(ValueError, match="damaged, not valid JSON"):
        load_policy(tmp_path)
    write_policy_file(tmp_path, "dqn")
    with pytest.raises(
        ValueError,
        match=rf"^{tmp_path}/policy.json: unknown algo 'dqn'; known: lqg, lqr, mujoco_lqr, "
        r"policy, ppo, reinforce, sac, sb3$",
    ):
        load_policy(tmp_path)
    for text, algo in (("[1]", "None"), ('{"algo": ["lqr"]}', r"\['lqr'\]")):
        (tmp_path / "policy.json").write_text(text)
        with pytest.raises(ValueError, match=rf"unknown algo {algo}; known: lqg, lqr, "):
            load_policy(tmp_path)


def test_load_policy_dispatches_through_the_entrys_loader_path(tmp_path, monkeypatch):
    import sys
    import types

    calls = []
    module = types.ModuleType("toy_loader")
    module.load = lambda directory, meta: calls.append((directory, meta)) or "the policy"
    monkeypatch.setitem(sys.modules, "toy_loader", module)
    monkeypatch.setitem(
        ALGORITHMS, "toy", Algorithm("toy", "m:C", "m:train", loader_path="toy_loader:load")
    )
    write_policy_file(tmp_path, "toy", gain=2.0)
    assert load_policy(str(tmp_path)) == "the policy"
    assert calls == [(tmp_path, {"algo": "toy", "gain": 2.0})]
    # an entry without a loader cannot be read, and is not listed as readable
    monkeypatch.setitem(ALGORITHMS, "toy", Algorithm("toy", "m:C", "m:train"))
    with pytest.raises(
        ValueError,
        match=r"unknown algo 'toy'; known: lqg, lqr, mujoco_lqr, policy, ppo, reinforce, sac, sb3$",
    ):
        load_policy(tmp_path)


@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_configs_are_frozen_documented_and_strict(name):
    cls = ALGORITHMS[name].config_class
    for field_name, field in cls.model_fields.items():
        assert field.description, f"{cls.__name__}.{field_name} has no docstring"
    minimal = {"sb3": {"path": "m.zip", "class": "PPO"}, "policy": {"entry": "m:make"}}
    config = ALGORITHMS[name].make_config(minimal.get(name, {}))
    with pytest.raises(ValidationError):
        setattr(config, next(iter(cls.model_fields)), None)
    assert issubclass(cls, StrictConfig)
    known = ", ".join(known_keys(cls))
    with pytest.raises(ConfigError) as err:
        ALGORITHMS[name].make_config({**minimal.get(name, {}), "bogus": 1, "timesteps_": 2})
    # A close match is suggested (a config with a ``timesteps`` field gets one).
    close = "did you mean 'timesteps' for 'timesteps_'? " if "timesteps" in cls.model_fields else ""
    assert str(err.value) == f"unknown keys 'bogus', 'timesteps_'; {close}known: {known}"
    assert err.value.problems == (Problem("", str(err.value)),)


def test_make_config_locates_each_problem_inside_the_table():
    cases = {
        "ppo": ({"hyperparams": {"n_step": 64}}, "hyperparams: unknown PPO hyper-parameter(s) "),
        "sac": ({"timesteps": 0}, "timesteps must be > 0, got 0"),
        "lqg": ({"measured": ["y"]}, "measured[0] must be one of 'x', 'x_dot', 'theta' or "),
        "reinforce": ({"gamma": 1.5}, "gamma must be <= 1.0, got 1.5"),
    }
    for name, (table, start) in cases.items():
        with pytest.raises(ConfigError) as err:
            ALGORITHMS[name].make_config(table)
        assert str(err.value).startswith(start), (name, str(err.value))
        assert isinstance(err.value, ValueError)


@pytest.mark.parametrize("name", ["lqr", "lqg"])
def test_model_based_training_through_the_registry(name):
    def make_envs(n):
        return gym.make_vec(
            "robustlab/CartPole-v1", num_envs=n, vectorization_mode="vector_entry_point"
        )

    result = ALGORITHMS[name].train(
        ALGORITHMS[name].make_config({}), make_envs, 0, model_params=CartPoleParams(force_max=5.0)
    )
    assert isinstance(result, TrainResult) and isinstance(result.policy, Policy)
    assert result.curve.empty and dict(result.curve.dtypes.astype(str)) == CURVE_FIELDS
    assert result.policy.algo == name
    actions = result.policy.act(np.zeros((3, 4)))
    assert actions.shape == (3,) and actions.dtype == np.int64  # discrete, read from the envs


def test_resolve_model_params():
    assert resolve_model_params(None, "robustlab/CartPoleLab-v0").force_max == 1.0
    params = resolve_model_params(CartPoleParams(), None, {"pole_mass": 0.2})
    assert params.pole_mass == 0.2
    with pytest.raises(ValueError, match="unknown env id 'nope'"):
        resolve_model_params(None, "nope")


def test_dataclass_configs_and_train_many_adapter():
    @dataclasses.dataclass(frozen=True)
    class ToyConfig:
        gain: float = 1.0

    with pytest.raises(
        ConfigError, match=r"^unknown key 'gian'; did you mean 'gain'\? known: gain$"
    ):
        build_config(ToyConfig, {"gian": 2.0})
    assert build_config(ToyConfig, {"gain": 2.0}).gain == 2.0

    calls = []

    def toy_train_many(configs, seeds, env_id=None, make_envs=None):
        calls.append((configs, seeds))
        return [("policy", "curve") for _ in seeds]

    import sys
    import types

    module = types.ModuleType("toy_algo")
    module.ToyConfig, module.train_many = ToyConfig, toy_train_many
    sys.modules["toy_algo"] = module
    try:
        entry = Algorithm("toy", "toy_algo:ToyConfig", None, "toy_algo:train_many")
        result = entry.train(entry.make_config({}), None, 3)
        assert result == TrainResult("policy", "curve") and calls[-1][1] == [3]
        assert len(entry.train_many([ToyConfig()] * 2, None, [1, 2])) == 2
    finally:
        del sys.modules["toy_algo"]
