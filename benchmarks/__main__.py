"""``python -m benchmarks [NAME ...] [--quick] [--all]``: every quick benchmark, or the named ones.

Prints the machine first, then one JSON line per benchmark row (name, the rates of robustlab
and of its baseline, their ratio, the goal and whether it is met). The rows in :data:`LONG`
(``competent_seed``: minutes of training) run only when named or with ``--all``.
"""

from __future__ import annotations

import argparse
import importlib

from benchmarks.harness import emit, machine_info

BENCHMARKS: dict[str, str] = {
    "env_step": "benchmarks.env_step",
    "perturbed_env": "benchmarks.perturbed_env",
    "perturbation_floor": "benchmarks.perturbation_floor",
    "eval_grid": "benchmarks.eval_grid",
    "reinforce_grid": "benchmarks.reinforce_grid",
    "sb3_overhead": "benchmarks.sb3_overhead",
    "stats": "benchmarks.stats",
    "breaking_point_search": "benchmarks.breaking_point_search",
    "competent_seed": "benchmarks.competent_seed",
}
"""Benchmark name -> module with ``main(argv) -> list[dict]``. ``env_step`` also prints
``env_vs_gymnasium_vector``; ``eval_grid`` also prints ``lqr_sweep``."""

LONG = frozenset({"competent_seed"})
"""Benchmarks left out of a plain ``python -m benchmarks`` (they train agents for minutes):
run them by name, or all of them with ``--all``."""

ALIASES = {"env_vs_gymnasium_vector": "env_step", "lqr_sweep": "eval_grid"}

_STANDARD = {
    # module's row name -> (issue's benchmark name, robustlab rate key, baseline rate key, unit)
    "perturbation_cost": ("perturbed_env", "batched_perturbed", "batched_unperturbed",
                          "env-steps/s"),
    "batched_vs_single": ("perturbed_env_vs_loop", "batched_perturbed", "single_perturbed",
                          "env-steps/s"),
    "reinforce_grid_lockstep_vs_lab_loop": ("reinforce_grid", "lockstep_steps_per_s",
                                            "lab_steps_per_s", "env-steps/s"),
    "sb3_overhead": ("sb3_overhead", "adapter_steps_per_s", "dummy_vec_env_steps_per_s",
                     "env-steps/s"),
    "report.stats.bootstrap_intervals": ("stats", "robustlab_intervals_per_s",
                                         "baseline_intervals_per_s", "intervals/s"),
}  # fmt: skip


def standardise(row: dict) -> dict:
    """A benchmark's row in the common shape: name, both rates, ratio, goal, met."""
    if row.get("name") not in _STANDARD:
        return row
    name, ours, base, unit = _STANDARD[row["name"]]
    rates = row.get("rates", row)
    out = {
        "name": name,
        "robustlab_rate": round(float(rates[ours]), 1),
        "baseline_rate": round(float(rates[base]), 1),
        "unit": unit,
        "ratio": round(float(row["ratio"]), 3),
        "goal": row["goal"],
        "met": bool(row["met"]),
    }
    if "policy" in row:
        out["policy"] = row["policy"]
    return out


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    parser.add_argument(
        "names", nargs="*", help=f"benchmarks to run (default: all): {', '.join(BENCHMARKS)}"
    )
    parser.add_argument("--quick", action="store_true", help="tiny sizes (for the test suite)")
    parser.add_argument(
        "--all", action="store_true", help=f"also the long ones ({', '.join(sorted(LONG))})"
    )
    args = parser.parse_args(argv)
    default = [n for n in BENCHMARKS if args.all or n not in LONG]
    names = [ALIASES.get(n, n) for n in args.names] or default
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        parser.error(f"unknown benchmark(s) {unknown}; known: {', '.join(BENCHMARKS)}")
    emit({"machine": machine_info()})
    rows: list[dict] = []
    for name in dict.fromkeys(names):
        module = importlib.import_module(BENCHMARKS[name])
        produced = module.main(["--quick"] if args.quick else [])
        rows.extend([produced] if isinstance(produced, dict) else produced)
    summary = [standardise(row) for row in rows]
    for row in summary:
        emit({"summary": True, **row})
    return summary


if __name__ == "__main__":
    main()
