"""A small, realistic synthetic run folder, written the way the study runner writes one."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from robustlab.results import CURVE_COLUMNS, EPISODE_COLUMNS, NOMINAL, with_episode_defaults

AGENTS = [
    # name, algo, nominal hazard per step, sensitivity to severity, reference
    ("reinforce_b50", "reinforce", 4e-4, 3e-3, {"return_mean": 500.0, "return_std": None}),
    ("ppo", "ppo", 1e-5, 1.5e-3, {"return_mean": 500.0, "return_std": 0.0}),
    ("sac", "sac", 5e-5, 1e-3, {"return_mean": 498.98, "return_std": 7.679817706169853}),
    ("lqr", "lqr", 0.0, 4e-4, None),
]
SWEEPS = [
    {"name": "sensor_noise", "perturbation": "sensor_noise", "factor": "std",
     "levels": [0.0, 0.05, 0.1, 0.2, 0.4], "factor_2": None, "levels_2": None},
    {"name": "obs_delay", "perturbation": "obs_delay", "factor": "steps",
     "levels": [0, 1, 2, 4, 8], "factor_2": None, "levels_2": None},
    {"name": "actuator_gain", "perturbation": "actuator_gain", "factor": "gain",
     "levels": [1.0, 0.8, 0.6, 0.4, 0.2], "factor_2": None, "levels_2": None},
    {"name": "noise_x_delay", "perturbation": "noise_and_delay", "factor": "std",
     "levels": [0.0, 0.1, 0.2], "factor_2": "steps", "levels_2": [0, 2, 4]},
    {"name": "pole_length", "perturbation": "drift", "factor": "parameters.pole_half_length.end",
     "levels": [0.25, 0.5, 1.0, 2.0, 3.0], "factor_2": None, "levels_2": None},
    {"name": "combined", "perturbation": "", "factor": "profile", "levels": [0, 1, 2, 3],
     "factor_2": None, "levels_2": None},
]  # fmt: skip
SEVERITY = {
    "std": lambda v: 10 * v,
    "steps": lambda v: v / 2,
    "gain": lambda v: 4 * (1 - v),
    "parameters.pole_half_length.end": lambda v: 2.5 * abs(np.log2(v)),
    "profile": lambda v: 1.5 * v,
}
LEVEL_LABELS = {"combined": {"0": "nominal", "1": "easy", "2": "medium", "3": "hard"}}


def _episodes(study, seeds, n_episodes, sweeps, rng: np.random.Generator):
    conditions = [(NOMINAL, "", np.nan, "", np.nan)]
    for s in sweeps:
        for lv in s["levels"]:
            for lv2 in s["levels_2"] or [np.nan]:
                conditions.append((s["name"], s["factor"], lv, s["factor_2"] or "", lv2))
    # common random numbers: one uniform per (condition, episode), shared by all agents
    crn = rng.uniform(1e-6, 1.0, size=(len(conditions), n_episodes))
    chunks = []
    for name, algo, hazard, sens, _ in AGENTS:
        for seed in seeds:
            skill = 1.0 if algo == "lqr" else float(rng.lognormal(0.0, 0.4))
            for c, (cond, fac, lv, fac2, lv2) in enumerate(conditions):
                sev = 0.0 if cond == NOMINAL else SEVERITY[fac](lv)
                if fac2:
                    sev += SEVERITY[fac2](lv2)
                h = hazard * skill + sens * skill * sev**2
                length = np.minimum(500, np.ceil(-np.log(crn[c]) / max(h, 1e-12))).astype(int)
                success = length >= 500
                cell = {
                    "study": study, "agent": name, "algorithm": algo, "train_seed": seed,
                    "kind": "sweep", "condition": cond, "condition_id": f"{cond}__{lv}_{lv2}",
                    "factor": fac, "level": lv,
                    "factor_2": fac2,
                    "level_2": lv2, "episode": np.arange(n_episodes), "return": length * 1.0,
                    "length": length, "success": success,
                    "failure": np.where(success, "", np.where(crn[c] > 0.5, "angle", "position")),
                }  # fmt: skip
                scales = {"rms_x": 0.3, "rms_x_dot": 0.2, "rms_theta": 0.02, "rms_theta_dot": 0.1}
                scales["effort"] = 2.0 if algo == "lqr" else 4.0
                for m, scale in scales.items():
                    cell[m] = scale * (1 + sev) * rng.lognormal(0, 0.2, n_episodes)
                chunks.append(pd.DataFrame(cell))
    frame = with_episode_defaults(pd.concat(chunks, ignore_index=True))[list(EPISODE_COLUMNS)]
    return frame.astype(EPISODE_COLUMNS)


def _curves(study: str, seeds: list[int], rng: np.random.Generator, n_train: int = 200):
    rows = []
    for name, algo, *_ in AGENTS:
        if algo == "lqr":
            continue
        for seed in seeds:
            rate = rng.uniform(0.02, 0.05)
            t = np.arange(n_train)
            mean = 20 + 480 / (1 + np.exp(-rate * (t - 80)))
            ret = np.clip(mean + rng.normal(0, 40, n_train), 8, 500).round()
            steps = np.cumsum(ret).astype(int)
            rows += [(study, name, algo, seed, int(e), int(steps[e]), float(ret[e])) for e in t]
    return pd.DataFrame(rows, columns=list(CURVE_COLUMNS)).astype(CURVE_COLUMNS)


def write_run_folder(
    root: Path,
    study: str = "synthetic",
    n_seeds: int = 3,
    n_episodes: int = 20,
    seed: int = 0,
    sweeps: list[dict] | None = None,
) -> Path:
    """Write ``root/<study>/`` with a manifest, episodes, curves and LQR margins."""
    sweeps = SWEEPS if sweeps is None else sweeps
    rng = np.random.default_rng(seed)
    run = Path(root) / study
    seeds = list(range(n_seeds))
    models = {}
    for name, algo, *_ in AGENTS:
        models[name] = {}
        for s in seeds:
            rel = f"models/{name}/seed_{s}"
            (run / rel).mkdir(parents=True, exist_ok=True)
            policy = {"algo": algo}
            if algo == "lqr":
                policy["margins"] = {
                    "gain_margin": 0.45,
                    "gain_margin_db": -6.9,
                    "phase_margin_deg": 61.0,
                    "crossover_rad_s": 4.2,
                    "delay_margin_s": 0.052,
                    "delay_margin_steps": 2.6,
                }
            (run / rel / "policy.json").write_text(json.dumps(policy))
            models[name][str(s)] = rel
    agents = [
        {
            "name": name,
            "algo": algo,
            "reference": None if ref is None else {**ref, "source": "lab report, section 4.4"},
        }
        for name, algo, _, _, ref in AGENTS
    ]
    manifest = {
        "study": study,
        "spec_hash": "0123abcd",
        "spec": {
            "name": study,
            "seeds": seeds,
            "env": {"id": "robustlab/CartPoleLab-v0"},
            "agents": agents,
            "eval": {"episodes": n_episodes},
            "sweeps": sweeps,
        },
        "versions": {"robustlab": "0.1.0", "numpy": np.__version__},
        "git_revision": "deadbeef",
        "timings": {"train_s": 1.0, "eval_s": 2.0},
        "models": models,
        "level_labels": {k: v for k, v in LEVEL_LABELS.items() if k in {s["name"] for s in sweeps}},
    }
    (run / "manifest.json").write_text(json.dumps(manifest, indent=2))
    _episodes(study, seeds, n_episodes, sweeps, rng).to_parquet(run / "episodes.parquet")
    _curves(study, seeds, rng).to_parquet(run / "curves.parquet")
    return run


@pytest.fixture(scope="session")
def run_dir(tmp_path_factory) -> Path:
    return write_run_folder(tmp_path_factory.mktemp("runs"))


@pytest.fixture(scope="session")
def report_dir(run_dir: Path, tmp_path_factory) -> Path:
    """The report of the synthetic run, built once for the session (few resamples, for speed)."""
    from robustlab.report import build_report

    return build_report(run_dir, tmp_path_factory.mktemp("reports") / "synthetic", reps=300)
