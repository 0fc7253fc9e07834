"""The perturbation benchmark runs at a tiny size and prints its ratios."""

import importlib.util
import json
from pathlib import Path

BENCHMARK = Path(__file__).resolve().parents[2] / "benchmarks" / "perturbed_env.py"


def test_quick_benchmark_prints_ratios(capsys):
    spec = importlib.util.spec_from_file_location("perturbed_env", BENCHMARK)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    lines = module.main(["--quick", "--policy", "feedback"])
    printed = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert printed == lines
    assert {line["name"] for line in lines} == {
        "perturbation_cost",
        "batched_vs_single",
        "perturbed_vs_gymnasium_vector",
    }
    for line in lines:
        assert line["ratio"] > 0 and set(line) >= {"name", "rates", "ratio", "goal", "met"}
