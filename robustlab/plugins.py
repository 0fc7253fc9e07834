"""Third-party plug-ins: registries that also hold what installed packages declare as entry points.

A package adds a perturbation or an algorithm by declaring an entry point in its
``pyproject.toml``::

    [project.entry-points."robustlab.perturbations"]
    gust = "my_package.gust:GustKernel"          # a robustlab.wrappers.kernel.Kernel subclass

    [project.entry-points."robustlab.algorithms"]
    my_ppo = "my_package.algo:ALGORITHM"         # a robustlab.agents.Algorithm

:class:`PluginRegistry` lists the names of both at once (read from the installed packages'
metadata, ``importlib.metadata``), and imports a plug-in's module only when its entry is first
looked up, so that a study that does not use a plug-in never imports it. This module imports no
robustlab module.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator, MutableMapping
from dataclasses import dataclass
from importlib import metadata
from typing import Generic, TypeVar

V = TypeVar("V")

PERTURBATION_GROUP = "robustlab.perturbations"
"""The entry-point group of perturbation plug-ins: ``name = "module:KernelClass"``."""
ALGORITHM_GROUP = "robustlab.algorithms"
"""The entry-point group of algorithm plug-ins: ``name = "module:ALGORITHM"``, an ``Algorithm``."""


class PluginError(ValueError):
    """A plug-in that cannot be loaded, or that does not give what its group expects."""


class PluginWarning(UserWarning):
    """A plug-in left out: its name is one robustlab (or another plug-in) already uses."""


@dataclass(frozen=True)
class PluginOrigin:
    """Where a plug-in comes from: its installed package and its entry point."""

    package: str
    """The distribution that declares it (``pip install <package>``)."""
    version: str
    """That distribution's version."""
    value: str
    """The entry point's ``module:attribute``."""

    def describe(self) -> str:
        """``"plug-in from <package> <version>"``, as ``robustlab list`` prints it."""
        return f"plug-in from {self.package} {self.version}".rstrip()


class PluginRegistry(MutableMapping[str, V], Generic[V]):
    """Built-in entries by name, plus the entry points of ``group``, loaded on first lookup.

    Iterating, ``len`` and ``in`` read only the packages' metadata (no plug-in is imported);
    ``registry[name]`` of a plug-in imports its module and turns the loaded object into an entry
    with ``load(name, obj)``, which raises :class:`PluginError` where the object is not what the
    group expects. A plug-in whose name is built in, or declared twice, is left out with a
    :class:`PluginWarning`. Setting and deleting act on the built-in entries (tests do that).
    """

    def __init__(self, group: str, builtin: dict[str, V], load: Callable[[str, object], V]):
        self.group = group
        self._entries = builtin
        self._load = load
        self._found: dict[str, metadata.EntryPoint] | None = None

    # -- discovery ------------------------------------------------------------------------

    def _points(self) -> dict[str, metadata.EntryPoint]:
        """Every plug-in of the group by name (loaded or not), read once from the metadata."""
        if self._found is None:
            found: dict[str, metadata.EntryPoint] = {}
            for point in metadata.entry_points(group=self.group):
                if point.name in self._entries or point.name in found:
                    taken = "robustlab" if point.name in self._entries else "another plug-in"
                    warnings.warn(
                        f"{self.group}: plug-in {point.name!r} of {_package(point)} left out: "
                        f"{taken} already registers that name",
                        PluginWarning,
                        stacklevel=3,
                    )
                    continue
                found[point.name] = point
            self._found = found
        return self._found

    def _discovered(self) -> dict[str, metadata.EntryPoint]:
        """The plug-ins not loaded yet."""
        return {n: p for n, p in self._points().items() if n not in self._entries}

    def rediscover(self) -> None:
        """Read the installed packages' entry points again (after installing one at run time);
        plug-ins loaded already stay loaded."""
        self._found = None

    def origin(self, name: str) -> PluginOrigin | None:
        """Where plug-in ``name`` comes from; None for a built-in name (or an unknown one)."""
        point = self._points().get(name)
        if point is None:
            return None
        dist = getattr(point, "dist", None)
        return PluginOrigin(
            str(getattr(dist, "name", "") or "?"),
            str(getattr(dist, "version", "") or ""),
            str(point.value),
        )

    # -- mapping --------------------------------------------------------------------------

    def __getitem__(self, name: str) -> V:
        if name in self._entries:
            return self._entries[name]
        point = self._discovered().get(name) if isinstance(name, str) else None
        if point is None:
            raise KeyError(name)
        try:
            obj = point.load()
        except Exception as error:  # a plug-in's import can fail in any way
            raise PluginError(
                f"{self.group}: plug-in {name!r} of {_package(point)} ({point.value}) failed to "
                f"load: {type(error).__name__}: {error}"
            ) from None
        entry = self._load(name, obj)
        self._entries[name] = entry
        return entry

    def __contains__(self, name: object) -> bool:
        return name in self._entries or (isinstance(name, str) and name in self._discovered())

    def __iter__(self) -> Iterator[str]:
        yield from list(self._entries)
        yield from [n for n in self._discovered() if n not in self._entries]

    def __len__(self) -> int:
        return len(self._entries) + len(self._discovered())

    def __setitem__(self, name: str, entry: V) -> None:
        self._entries[name] = entry

    def __delitem__(self, name: str) -> None:
        del self._entries[name]

    def items(self) -> list[tuple[str, V]]:  # type: ignore[override]
        """Every entry that loads, in order; a plug-in that fails to load is left out with a
        :class:`PluginWarning` (looking it up by name raises its :class:`PluginError`), so
        that one broken package does not stop robustlab."""
        out = []
        for name in list(self):
            try:
                out.append((name, self[name]))
            except PluginError as error:
                warnings.warn(f"{error}; left out", PluginWarning, stacklevel=2)
        return out

    def values(self) -> list[V]:  # type: ignore[override]
        """The entries of :meth:`items`."""
        return [entry for _, entry in self.items()]

    def loaded(self) -> dict[str, V]:
        """The entries loaded so far (the built-ins and the plug-ins looked up), importing
        nothing."""
        return dict(self._entries)

    def __repr__(self) -> str:
        return f"PluginRegistry({self.group!r}, {list(self)!r})"


def _package(point: metadata.EntryPoint) -> str:
    dist = getattr(point, "dist", None)
    name = getattr(dist, "name", None) if dist is not None else None
    return f"package {name!r}" if name else "an unknown package"
