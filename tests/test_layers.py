"""The floors of the package, written down and enforced.

A module imports only from its own floor or below, at module level or inside a function (so an
import hidden in a function that reaches up is caught too); nothing outside ``agents/`` names an
algorithm. A new top-level module fails here until it is given a floor.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "robustlab"

FLOORS: dict[str, int] = {
    "robustlab._version": 1,
    "robustlab.streams": 1,
    "robustlab.config": 1,
    "robustlab.results": 1,
    "robustlab.paths": 1,
    "robustlab.plugins": 1,  # entry-point registries: imports no robustlab module
    "robustlab.envs": 2,
    "robustlab.wrappers": 3,
    "robustlab.agents": 3,
    "robustlab.search": 4,
    "robustlab.sysid": 4,  # identification: excites envs, designs its LQR with agents
    "robustlab.plant": 3,  # the socket plant interface: an env (client) and its server
    "robustlab.study": 5,
    "robustlab.report": 6,
    "robustlab.cli": 7,
    "robustlab.pipeline": 7,
    "robustlab.listing": 7,
    "robustlab.schema": 7,  # the study reference: reads study, agents and wrappers
    "robustlab": 7,  # the package's __init__: the public names
}
"""Floor of each top-level module or package of ``robustlab``, from the ground up."""

ALONE = {"robustlab.config", "robustlab.paths", "robustlab._version", "robustlab.results"}
"""Floor-1 modules that import no robustlab module at all."""


def _module_of(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _top(module: str) -> str:
    """The top-level unit a dotted module belongs to (``robustlab.study.spec`` -> study)."""
    parts = module.split(".")
    return ".".join(parts[:2]) if len(parts) > 1 else "robustlab"


def _is_submodule(name: str) -> bool:
    """Whether the dotted ``name`` (under ``robustlab``) is a module or package of it."""
    path = ROOT.joinpath(*name.split("."))
    return path.with_suffix(".py").exists() or (path / "__init__.py").exists()


def _imports(tree: ast.AST, importer: str) -> list[tuple[int, str]]:
    """Every robustlab module ``tree`` imports: (line, dotted name); relative imports raise."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.startswith("robustlab")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                raise AssertionError(f"{importer}:{node.lineno}: relative import")
            module = node.module or ""
            if module == "robustlab" or module.startswith("robustlab."):
                # `from robustlab.x import y`: the submodule x.y where there is one, else the
                # package x itself (a name its __init__ defines).
                for alias in node.names:
                    sub = f"{module}.{alias.name}"
                    found.append((node.lineno, sub if _is_submodule(sub) else module))
    return found


def _inside(importer: str, imported: str, path: Path) -> bool:
    """Whether ``importer`` (a module, not an ``__init__``) imports a package that holds it."""
    if path.name == "__init__.py" or imported == "robustlab":
        return False
    return importer.startswith(imported + ".") and (ROOT / imported.replace(".", "/")).is_dir()


def _files() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)


def floor_violations() -> list[str]:
    """Every import that reaches up a floor, or out of a module that stands alone."""
    out = []
    for path in _files():
        importer = _module_of(path)
        unit = _top(importer)
        if unit not in FLOORS:
            out.append(f"{importer}: no floor (add {unit!r} to FLOORS in tests/test_layers.py)")
            continue
        for line, imported in _imports(ast.parse(path.read_text()), importer):
            target = _top(imported)
            where = f"{path.relative_to(ROOT)}:{line}"
            if target not in FLOORS:
                out.append(f"{where}: {importer} -> {imported}: no floor for {target!r}")
            elif unit in ALONE and target != unit:
                out.append(f"{where}: {importer} -> {imported}: {unit} imports no robustlab module")
            elif FLOORS[target] > FLOORS[unit]:
                out.append(
                    f"{where}: {importer} (floor {FLOORS[unit]}) -> {imported} "
                    f"(floor {FLOORS[target]})"
                )
            elif _inside(importer, imported, path):
                # A module imports its siblings, never its own package's __init__ (which
                # re-exports them: an import cycle waiting to happen).
                out.append(f"{where}: {importer} -> {imported}: imports its own package")
    return out


def _algorithm_names() -> set[str]:
    from robustlab.agents import ALGORITHMS

    return set(ALGORITHMS)


def _docstrings(tree: ast.AST) -> set[int]:
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                ids.add(id(body[0].value))
    return ids


def algorithm_name_violations() -> list[str]:
    """String literals equal to an algorithm's name outside ``robustlab/agents/``."""
    names = _algorithm_names()
    out = []
    for path in _files():
        if path.is_relative_to(PACKAGE / "agents"):
            continue
        tree = ast.parse(path.read_text())
        skip = _docstrings(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and node.value in names and id(node) not in skip:
                out.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.value!r}")
    return out


def test_every_import_points_down_a_floor():
    found = floor_violations()
    assert not found, "imports that reach up a floor:\n" + "\n".join(found)


def test_nothing_outside_agents_names_an_algorithm():
    found = algorithm_name_violations()
    assert not found, (
        "ask robustlab.agents (ALGORITHMS[name].<fact>, is_classical, curve_axis) instead:\n"
        + "\n".join(found)
    )


def test_the_checks_catch_what_they_are_for(tmp_path, monkeypatch):
    # An upward import hidden in a function, a relative import and an unclassified module.
    module = _module_of(PACKAGE / "study" / "plan.py")
    assert module == "robustlab.study.plan" and _top(module) == "robustlab.study"
    tree = ast.parse("def f():\n    from robustlab.report import build_report\n")
    assert _imports(tree, "robustlab.study.x") == [(2, "robustlab.report")]
    tree = ast.parse("from robustlab import __version__, study\n")
    assert _imports(tree, "robustlab.study.x") == [(1, "robustlab"), (1, "robustlab.study")]
    tree = ast.parse("from robustlab.study import spec, StudyError\n")
    assert _imports(tree, "robustlab.x") == [(1, "robustlab.study.spec"), (1, "robustlab.study")]
    with pytest.raises(AssertionError, match="relative import"):
        _imports(ast.parse("from . import x\n"), "robustlab.study.x")
    assert FLOORS["robustlab"] > FLOORS["robustlab.study"], "the root is above the study"


def test_every_floor_names_a_real_module():
    for unit in FLOORS:
        if unit in ("robustlab", "robustlab.sysid"):
            continue
        assert _is_submodule(unit), unit


def test_no_known_violations_remain():
    # No exceptions are kept: every violation fails the two tests above, and this one.
    assert not floor_violations() and not algorithm_name_violations()


def _readme_layout() -> str:
    readme = (ROOT / "README.md").read_text()
    return readme.split("\n## Layout\n", 1)[1].split("\n## ", 1)[0]


def test_the_readme_layout_names_every_top_level_module_and_its_floor():
    layout = _readme_layout()
    named = set(re.findall(r"`(robustlab/[^`]*)`", layout))
    for path in named:
        assert (ROOT / path).exists(), f"README layout names {path}, which does not exist"
    unnamed = {"__init__.py", "_version.py", "listing.py", "__pycache__"}
    for entry in sorted(PACKAGE.iterdir()):
        if entry.name in unnamed or entry.suffix not in (".py", ""):
            continue
        shown = f"robustlab/{entry.name}" + ("/" if entry.is_dir() else "")
        assert shown in named, f"README layout lacks {shown}"
    floors = layout.split("(`tests/test_layers.py` checks it):", 1)[1]
    listed = re.findall(r"(\d)\. ([^;\n]+(?:\n[^\d\n][^;\n]*)?)", floors)
    assert [int(f) for f, _ in listed] == sorted(set(FLOORS.values()))
    for floor, text in listed:
        modules = {f"robustlab.{m}" for m in re.findall(r"`(\w+)`", text)}
        assert modules and all(FLOORS[m] == int(floor) for m in modules), (floor, text)
