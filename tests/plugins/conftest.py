"""The fixture plug-in package, made installed for a test: its dist-info (with the entry points
of its ``pyproject.toml``) written into a temporary folder put on ``sys.path``."""

from __future__ import annotations

import importlib
import sys
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest

FIXTURE_PKG = Path(__file__).parent / "fixture_pkg"
PACKAGE = "robustlab_fixture_plugin"


def write_dist_info(site: Path) -> Path:
    """``robustlab_fixture_plugin-<version>.dist-info`` in ``site``, from the fixture's
    ``pyproject.toml``: what ``pip install`` would write for its metadata and entry points."""
    project = tomllib.loads((FIXTURE_PKG / "pyproject.toml").read_text())["project"]
    info = site / f"{PACKAGE}-{project['version']}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(
        f"Metadata-Version: 2.1\nName: {project['name']}\nVersion: {project['version']}\n"
    )
    groups = project["entry-points"]
    (info / "entry_points.txt").write_text(
        "".join(
            f"[{group}]\n" + "".join(f"{name} = {value}\n" for name, value in points.items())
            for group, points in groups.items()
        )
    )
    return site


def forget_plugins() -> None:
    """Drop what the plug-ins registered and read the entry points again."""
    import robustlab.wrappers as wrappers
    from robustlab.agents import ALGORITHMS
    from robustlab.wrappers import PERTURBATIONS, WRAPPERS

    ALGORITHMS.pop("constant", None)
    entry = PERTURBATIONS.pop("obs_gain", None)
    if entry is not None:
        for cls in (entry.wrapper, entry.vector_wrapper):
            WRAPPERS.pop(cls.__name__, None)
            if getattr(wrappers, cls.__name__, None) is cls:
                delattr(wrappers, cls.__name__)
    for name in [m for m in sys.modules if m.startswith(PACKAGE)]:
        del sys.modules[name]
    PERTURBATIONS.rediscover()
    ALGORITHMS.rediscover()


@pytest.fixture
def installed_plugin(tmp_path: Path) -> Iterator[list[str]]:
    """The fixture package importable and its entry points visible; returns the folders put on
    ``sys.path`` (for a subprocess's ``PYTHONPATH``)."""
    folders = [str(write_dist_info(tmp_path / "site")), str(FIXTURE_PKG)]
    sys.path[:0] = folders
    importlib.invalidate_caches()
    forget_plugins()
    try:
        yield folders
    finally:
        for folder in folders:
            sys.path.remove(folder)
        importlib.invalidate_caches()
        forget_plugins()
