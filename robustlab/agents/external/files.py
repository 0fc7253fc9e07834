"""The files behind an external policy: checked when a study loads, hashed when it is planned.

:func:`check_sb3_file` runs in ``load_study`` (the file exists, is a zip, and lies inside the
study's folder unless ``trusted``); :func:`sb3_identity` and :func:`entry_identity` run when the
study is planned: they resolve the SB3 class or find the user's module, and return what
determines the policy, the file's SHA-256 in place of its path, for the model cache key.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.util
import zipfile
from pathlib import Path
from typing import Any

from robustlab.agents.external.config import PolicyEntryConfig, Sb3FileConfig
from robustlab.config import ConfigError, Problem

SB3_MODULES = ("stable_baselines3", "sb3_contrib")
"""Where an SB3 ``class`` is looked up, in order."""


class ExternalPolicyError(ValueError):
    """An external policy that cannot be used as its study says (bad spaces, a changed file):
    bad input, which the command line prints as one line."""


def _problem(field: str, text: str) -> ConfigError:
    return ConfigError([Problem(field, text)])


def check_sb3_file(config: Sb3FileConfig, folder: Path) -> dict[str, Any]:
    """The table's ``path`` checked against the study's ``folder``; returns the settings to
    keep, with ``path`` made absolute (workers run elsewhere than the study file).

    Raises :class:`~robustlab.config.ConfigError` located at ``path``: the file is missing or
    not a zip, or it lies outside ``folder`` (symbolic links resolved) without ``trusted``.
    """
    folder = folder.resolve()
    path = (folder / Path(config.path).expanduser()).resolve()
    if not path.is_file():
        where = "" if Path(config.path).is_absolute() else f" (relative to {folder})"
        raise _problem("path", f"{path}: no such file{where}")
    if not zipfile.is_zipfile(path):
        raise _problem("path", f"{path}: not a zip file; expected what SB3's model.save writes")
    if not config.trusted and not path.is_relative_to(folder):
        raise _problem(
            "path",
            f"{path} lies outside the study's folder {folder}; an SB3 zip holds pickles, which "
            "run code when loaded: set trusted = true if you trust this file, or move it into "
            "the study's folder",
        )
    return {"path": str(path)}


def sha256_of(path: str | Path) -> str:
    """The SHA-256 hex digest of a file's bytes (remembered while its size and mtime stay)."""
    stat = Path(path).stat()
    return _sha256(str(Path(path).resolve()), stat.st_size, stat.st_mtime_ns)


@functools.lru_cache(maxsize=256)
def _sha256(path: str, size: int, mtime_ns: int) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def sb3_class(name: str) -> type:
    """The SB3 or sb3-contrib algorithm class called ``name``.

    Raises :class:`~robustlab.config.ConfigError` located at ``class`` naming the classes there
    are (imports SB3, and sb3-contrib where it is installed).
    """
    from stable_baselines3.common.base_class import BaseAlgorithm as Algorithm

    known: list[str] = []
    for module_name in SB3_MODULES:
        try:
            module = importlib.import_module(module_name)
        except ImportError:
            continue
        found = getattr(module, name, None)
        if isinstance(found, type) and issubclass(found, Algorithm):
            return found
        classes = [getattr(module, n) for n in dir(module)]
        known += [c.__name__ for c in classes if isinstance(c, type) and issubclass(c, Algorithm)]
    contrib = "" if importlib.util.find_spec("sb3_contrib") else " (sb3-contrib is not installed)"
    raise _problem(
        "class", f"unknown SB3 class {name!r}; known: {', '.join(sorted(set(known)))}{contrib}"
    )


def sb3_identity(config: Sb3FileConfig) -> dict[str, Any]:
    """What determines an SB3 file's policy: its class (module and name) and its SHA-256."""
    cls = sb3_class(config.class_)
    try:
        digest = sha256_of(config.path)
    except FileNotFoundError:
        raise _problem("path", f"{config.path}: no such file (any more)") from None
    return {"class": f"{cls.__module__.split('.')[0]}.{cls.__name__}", "sha256": digest}


def entry_source(entry: str) -> Path:
    """The source file of the module an ``entry`` (``module:attribute``) names, found without
    running it (its parent packages are imported).

    Raises :class:`~robustlab.config.ConfigError` located at ``entry`` where the module cannot
    be found or has no source file.
    """
    module = entry.partition(":")[0]
    try:
        found = importlib.util.find_spec(module)
    except (ImportError, ValueError) as error:
        found, why = None, f" ({type(error).__name__}: {error})"
    else:
        why = ""
    if found is None:
        raise _problem(
            "entry",
            f"module {module!r} not found{why}; install its package or put its folder on "
            "PYTHONPATH",
        )
    if not found.origin or not Path(found.origin).is_file():
        raise _problem("entry", f"module {module!r} has no source file to hash ({found.origin})")
    return Path(found.origin)


def entry_identity(config: PolicyEntryConfig) -> dict[str, Any]:
    """What determines an entry's policy: the entry and its module's SHA-256."""
    return {"entry": config.entry, "sha256": sha256_of(entry_source(config.entry))}
