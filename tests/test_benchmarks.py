"""Every benchmark runs at a tiny size and prints its result lines (goals are not checked)."""

import json

import pytest

from benchmarks.__main__ import BENCHMARKS, main


@pytest.mark.parametrize("name", ["env_step", "eval_grid"])
def test_benchmark_runs_quick_and_prints_json_lines(name, capsys):
    rows = main([name, "--quick"])
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line]
    assert "machine" in lines[0]
    assert rows and all({"name", "ratio", "goal", "met"} <= set(r) for r in rows)
    assert all(r["robustlab_rate"] > 0 and r["baseline_rate"] > 0 for r in rows)


def test_every_benchmark_module_has_a_main():
    import importlib

    for module in BENCHMARKS.values():
        assert callable(importlib.import_module(module).main)


def test_unknown_benchmark_is_an_error():
    with pytest.raises(SystemExit):
        main(["no_such_benchmark"])


def test_breaking_point_search_runs_quick_and_finds_the_grids_brackets(capsys):
    (row,) = main(["breaking_point_search", "--quick"])
    assert row["name"] == "breaking_point_search" and row["goal"] == 5.0
    assert row["same_brackets"], "the search must give the brackets of the full grid"
    assert row["robustlab_rate"] > 0 and row["baseline_rate"] > 0
    assert all(b["breaks"] - b["holds"] == 1 for b in row["brackets"]), "range / 100 exact"
    assert all(b["probes"] < row["grid_levels"] for b in row["brackets"])


def test_competent_seed_runs_quick_and_counts_time_per_competent_seed(capsys):
    rows = main(["competent_seed", "--quick"])
    assert [r["algo"] for r in rows] == ["ppo", "sac"]
    for row in rows:
        assert row["name"] == "competent_seed" and row["seeds"] == len(row["per_seed"]) == 2
        assert row["competent"] == sum(s["competent"] for s in row["per_seed"])
        assert row["cpu_s_total"] == pytest.approx(sum(s["cpu_s"] for s in row["per_seed"]))
        if row["competent"] == 0:  # 256 steps do not learn the task: failed seeds cost time
            assert row["cpu_s_per_competent_seed"] == float("inf") and not row["met"]
        assert all(0.0 <= s["nominal_success"] <= 1.0 for s in row["per_seed"])


def test_long_benchmarks_run_only_when_named_or_with_all(monkeypatch):
    import types

    import benchmarks.__main__ as entry

    imported = []

    def fake_import(module):
        imported.append(module)
        return types.SimpleNamespace(main=lambda argv: [])

    monkeypatch.setattr(entry.importlib, "import_module", fake_import)
    entry.main([])
    assert "benchmarks.competent_seed" not in imported and len(imported) == len(BENCHMARKS) - 1
    imported.clear()
    entry.main(["--all"])
    assert len(imported) == len(BENCHMARKS)
    imported.clear()
    entry.main(["competent_seed"])
    assert imported == ["benchmarks.competent_seed"]


def test_perturbation_floor_splits_the_layers_cost_and_leaves_the_env_as_it_was(capsys):
    import gymnasium as gym
    import numpy as np

    from benchmarks import perturbation_floor as floor
    from robustlab.wrappers import apply_perturbations, fused

    (row,) = main(["perturbation_floor", "--quick"])
    assert row["name"] == "perturbation_floor" and row["goal"] is None and row["met"] is None
    assert set(row["stages"]) == {"noise", "delay", "drift", "step_count"}
    assert row["quiet_steps"]["bare_step"] > 0 and row["quiet_steps"]["perturbed_step"] > 0
    assert row["stages_total"] == pytest.approx(sum(row["stages"].values()), abs=0.11)
    assert row["layers"] == pytest.approx(row["perturbed_step"] - row["bare_step"], abs=0.11)
    assert row["compiled_layers"] == pytest.approx(
        row["stages_total"] + row["bookkeeping"], abs=0.11
    )
    assert row["layers"] == pytest.approx(
        row["compiled_layers"] + row["python_and_dispatch"], abs=0.11
    )
    # The stages run on copies: timing them leaves every layer's state as it was.
    envs = apply_perturbations(
        gym.make_vec(floor.ENV_ID, num_envs=8, vectorization_mode="vector_entry_point"),
        floor.PERTURBATIONS,
    )
    envs.reset(seed=3)
    envs.step(np.zeros((8, 1), np.float32))
    stack = fused.plan(envs)

    def arrays(value, path=""):  # a kernel's arrays, in its dicts and objects (delay line)
        if isinstance(value, np.ndarray):
            yield path, value
        elif isinstance(value, dict):
            for key, item in value.items():
                yield from arrays(item, f"{path}[{key!r}]")
        elif hasattr(value, "__dict__") and path.count(".") < 2:
            for key, item in vars(value).items():
                yield from arrays(item, f"{path}.{key}")

    def snapshot():
        kernels = [layer.kernel for layer in stack.layers]
        return {path: v.copy() for k in kernels for path, v in arrays(k, k.name)}

    before = snapshot()
    assert any(p.endswith(".line.buffer") for p in before) and any("base[" in p for p in before)
    for function, args in floor._stage_calls(stack).values():
        floor._compiled_us(function, args, 3)
    after = snapshot()
    assert after.keys() == before.keys()
    for path, value in before.items():
        assert np.array_equal(after[path], value, equal_nan=True), path
