"""The shipped studies the tests can load here: those whose optional extras are installed."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

NEEDS = {"inverted_pendulum_mujoco": "mujoco"}
"""Study stem -> the optional package (an extra, ``pip install -e ".[mujoco]"``) it needs."""


def shipped_studies() -> list[Path]:
    """``studies/*.toml``, less the studies whose optional package is not installed."""
    paths = sorted((ROOT / "studies").glob("*.toml"))
    return [p for p in paths if importlib.util.find_spec(NEEDS.get(p.stem, "robustlab"))]
