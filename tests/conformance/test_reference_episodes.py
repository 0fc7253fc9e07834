"""Shipped studies' LQR cells give the same episodes, bit for bit, as before issue 12.

``reference_episodes.json`` was written by this module's :func:`write_reference` on the code
before the episode key became an ``np.uint64`` in ``info`` (issue 12, bug 1): one SHA-256 per
cell over the float64 bytes of every episode's metrics, and the keys of the first episodes of
single envs seeded 0..99. The committed report tables (``reports/<study>/tables/cells.csv``)
are a second, independent anchor, and the only one, at a stated tolerance
(:data:`PLATFORM_RTOL`), on a machine whose LAPACK gives the LQR design other last bits.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from functools import partial
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

import robustlab  # noqa: F401
from robustlab.agents import ALGORITHMS
from robustlab.envs import ENV_IDS
from robustlab.study.environments import make_envs, nominal_params
from robustlab.study.evaluate import evaluate
from robustlab.study.levels import profile_perturbations
from robustlab.study.plan import plan_study
from robustlab.study.spec import algorithm_config, load_study

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = Path(__file__).with_name("reference_episodes.json")
NUMBERS = ["return", "length", "success", "rms_x", "rms_x_dot", "rms_theta", "rms_theta_dot"]
NUMBERS += ["effort"]
FAST_CELLS = [
    "quickstart/nominal/nan",
    "quickstart/sensor_noise/0.2",
    "quickstart/obs_delay/8.0",
    "sim_to_real/cart_friction/5.0",
    "sim_to_real/combined/1.0",
]
"""A few cells with failures of every kind and noise, delay and drift; the slow test runs all."""


def episode_digest(rows: pd.DataFrame) -> str:
    """SHA-256 over the float64 bytes of each metric column and the failure reasons."""
    digest = hashlib.sha256()
    for column in NUMBERS:
        digest.update(np.ascontiguousarray(rows[column].to_numpy(np.float64)).tobytes())
    digest.update("\n".join(rows["failure"]).encode())
    return digest.hexdigest()


REFERENCE_PROFILES = Path(__file__).with_name("reference_profiles")
"""The combined profiles as the committed reports ran them (``perturbations/*.toml`` at 10757ae).

The RWRL profiles were remapped to keep RWRL's latency in seconds afterwards (issue 13), so the
shipped ``easy|medium|hard`` no longer describe the committed reports' profile cells; these
copies keep those cells, which exercise every kind of draw, as bit-for-bit anchors."""


def lqr_cells(study: str) -> dict[str, tuple]:
    """The LQR policy and each distinct evaluation point of a shipped study."""
    spec = load_study(ROOT / "studies" / f"{study}.toml")
    agent = spec.agent("lqr")
    env = spec.env_of(agent)
    design = ALGORITHMS["lqr"].train(
        algorithm_config(agent), None, 0, env_id=env.id, model_params=nominal_params(env)
    )
    profiles = {s.name: s.profiles for s in spec.sweeps if s.profiles}
    cells = {}
    for cell in plan_study(spec).eval:
        name = f"{study}/{cell.condition}/{cell.level}"
        if cell.agent == "lqr" and name not in cells:
            perturbations = cell.perturbations
            if cell.condition in profiles and cell.level > 0:
                profile = profiles[cell.condition][int(cell.level) - 1]
                perturbations = profile_perturbations(REFERENCE_PROFILES / f"{profile}.toml")
            cells[name] = (design.policy, env, perturbations, spec.eval, cell.perturbations)
    return cells


def evaluate_cell(policy, env, perturbations, eval_spec) -> pd.DataFrame:
    make = partial(make_envs, env, perturbations=perturbations)
    return evaluate(policy, make, eval_spec.episodes, eval_spec.seed, eval_spec.deterministic)


def first_keys(env_id: str, seeds: range) -> list[str]:
    """``info["episode_key"]`` of the first three episodes of single envs (as decimal text)."""
    keys = []
    env = gym.make(env_id)
    for seed in seeds:
        _, info = env.reset(seed=seed)
        keys.append(str(int(info["episode_key"])))
        for _ in range(2):
            keys.append(str(int(env.reset()[1]["episode_key"])))
    return keys


def keys_digest(env_id: str) -> str:
    """SHA-256 of :func:`first_keys` for seeds 0..99."""
    return hashlib.sha256(",".join(first_keys(env_id, range(100))).encode()).hexdigest()


def write_reference(path: Path = REFERENCE) -> None:
    """Write the reference (run once, on the code the numbers must stay equal to)."""
    cells = {**lqr_cells("quickstart"), **lqr_cells("sim_to_real")}
    data = {
        "cells": {name: episode_digest(evaluate_cell(*args)) for name, args in cells.items()},
        "keys": {env_id: keys_digest(env_id) for env_id in sorted(ENV_IDS)},
        "keys_seed_0": first_keys(sorted(ENV_IDS)[0], range(1)),
    }
    path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


@pytest.fixture(scope="module")
def reference() -> dict:
    return json.loads(REFERENCE.read_text())


@pytest.fixture(scope="module")
def cells() -> dict[str, tuple]:
    return {**lqr_cells("quickstart"), **lqr_cells("sim_to_real")}


PLATFORM_RTOL = 1e-9
"""Relative tolerance of the committed-table anchor where this machine's LQR gain differs from
the reference machine's in its last bits: OpenBLAS picks its LAPACK kernels per CPU, so
``control.dlqr`` gives, say, K[0] = -1.0000000000000058 on an AVX2 AMD EPYC and
-1.0000000000000062 with ``OPENBLAS_CORETYPE=Nehalem``; the metric means then move by about
4e-12 relative. A change to the episodes (a stream drawn in another order, a step changed)
moves them by far more than this."""


def _check_cell(name: str, cells: dict, reference: dict) -> None:
    policy, env, perturbations, eval_spec, shipped = cells[name]
    rows = evaluate_cell(policy, env, perturbations, eval_spec)
    bit_exact = episode_digest(rows) == reference["cells"][name]
    if not bit_exact:
        # Not the reference machine's LAPACK (or a real change): the committed table decides.
        warnings.warn(
            f"{name}: episodes differ from the reference digest in their bits; checking the "
            f"committed table at rtol {PLATFORM_RTOL:g} (LQR gain {policy.K.tolist()})",
            stacklevel=2,
        )
    # The committed table is the report of the shipped study: for a profile cell, the shipped
    # profile, which may differ from the reference copy.
    if shipped != perturbations:
        rows = evaluate_cell(policy, env, shipped, eval_spec)
    study, condition, level = name.split("/")
    table = pd.read_csv(ROOT / "reports" / study / "tables" / "cells.csv")
    row = table[(table.agent == "lqr") & (table.condition == condition)]
    if not math.isnan(float(level)):
        row = row[row.level == float(level)]
    assert len(row) == 1, name
    committed = row.iloc[0]
    # The report averages seed means of one design: equal up to the order of the sums.
    sums, metrics = (1e-14, 1e-12) if bit_exact else (PLATFORM_RTOL, PLATFORM_RTOL)
    np.testing.assert_allclose(rows["return"].mean(), committed["mean"], rtol=sums)
    np.testing.assert_allclose(rows["success"].mean(), committed["success_rate"], rtol=sums)
    for metric in ["rms_x", "rms_theta", "effort"]:
        np.testing.assert_allclose(rows[metric].mean(), committed[metric], rtol=metrics)


@pytest.mark.parametrize("name", FAST_CELLS)
def test_lqr_cells_give_the_committed_episodes(name, cells, reference):
    _check_cell(name, cells, reference)


@pytest.mark.slow
def test_every_lqr_cell_of_two_shipped_studies_gives_the_committed_episodes(cells, reference):
    assert sorted(cells) == sorted(reference["cells"])
    for name in cells:
        _check_cell(name, cells, reference)


def test_episode_keys_of_single_envs_are_unchanged(reference):
    assert first_keys(sorted(ENV_IDS)[0], range(1)) == reference["keys_seed_0"]
    for env_id, digest in reference["keys"].items():
        assert keys_digest(env_id) == digest, env_id
