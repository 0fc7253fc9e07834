"""From a sweep to the perturbations of each of its levels.

A level overrides one argument, found by a dotted path (``parameters.pole_half_length.end``);
for a profile the path starts with the name of the perturbation inside it (``obs_delay.steps``).
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import math
from collections.abc import Iterator
from typing import Any

from robustlab.study.errors import StudyError

Perturbations = list[tuple[str, dict[str, Any]]]
"""A stack of perturbations: (registry name, arguments), applied in order."""


Factors = tuple[tuple[str, str, float], ...]
"""The factors of one condition: ``(perturbation, factor, value)`` each, in the sweep's order
(``conditions.parquet``'s rows)."""


@dataclasses.dataclass(frozen=True)
class LevelPoint:
    """One point of a sweep: its level(s), the perturbations that realise it and every factor's
    value (a crossed sweep's first two factors are also its ``level`` and ``level_2``)."""

    level: float
    level_2: float | None
    perturbations: Perturbations
    factors: Factors = ()

    @property
    def values(self) -> tuple[float, ...]:
        """Every factor's value, in order."""
        return tuple(value for _, _, value in self.factors)


def set_path(arguments: dict[str, Any], path: str, value: Any) -> None:
    """Set ``arguments[a][b]...`` for the dotted ``path`` ``"a.b..."``, creating tables."""
    parts = path.split(".")
    table = arguments
    for part in parts[:-1]:
        table = table.setdefault(part, {})
        if not isinstance(table, dict):
            raise StudyError("", path, f"{part!r} is not a table of arguments")
    table[parts[-1]] = value


def as_level_value(level: float) -> int | float:
    """Integral levels become ints (delays in steps), others stay floats."""
    return int(level) if float(level).is_integer() else float(level)


def profile_perturbations(profile_name: str) -> Perturbations:
    """A profile's perturbations as (name, arguments dict) pairs."""
    from robustlab.wrappers import load_profile

    profile = load_profile(profile_name)
    return [(name, _config_to_dict(config)) for name, config in profile.perturbations]


def _config_to_dict(config: Any) -> dict[str, Any]:
    if isinstance(config, dict):
        return copy.deepcopy(config)
    if dataclasses.is_dataclass(config):
        return dataclasses.asdict(config)
    if hasattr(config, "model_dump"):
        return config.model_dump(mode="python")
    raise TypeError(f"cannot read the arguments of {config!r}")


def _base_perturbations(sweep: Any) -> tuple[Perturbations, bool]:
    from robustlab.wrappers import PERTURBATIONS

    if sweep.perturbation in PERTURBATIONS:
        return [(sweep.perturbation, copy.deepcopy(dict(sweep.arguments)))], False
    try:
        return profile_perturbations(sweep.perturbation), True
    except (FileNotFoundError, ValueError):
        known = ", ".join(sorted(PERTURBATIONS))
        raise StudyError(
            "",
            "perturbation",
            f"unknown perturbation or profile {sweep.perturbation!r}; known perturbations: {known}",
        ) from None


def _apply(
    perturbations: Perturbations, is_profile: bool, factor: str, level: float, key: str = "factor"
) -> None:
    # Errors are located at the sweep's key that names the factor (``factor``, ``factor_2``).
    arguments, path = perturbations[0][1], factor
    if is_profile:
        target, _, path = factor.partition(".")
        matches = [args for name, args in perturbations if name == target]
        if not matches or not path:
            names = ", ".join(name for name, _ in perturbations)
            raise StudyError(
                "", key, f"expected <perturbation>.<argument> with one of: {names}; got {factor!r}"
            )
        arguments = matches[0]
    try:
        set_path(arguments, path, as_level_value(level))
    except StudyError as error:
        raise StudyError("", key, f"{factor!r}: {error.expected}") from None


def factor_target(sweep: Any, factor: str) -> tuple[str, str] | None:
    """``(perturbation name, argument)`` that a sweep's ``factor`` sets: the registry name and
    the factor's first part, or for a profile its ``<perturbation>.<argument>``; None where
    the sweep's perturbation or profile is unknown (reported elsewhere)."""
    from robustlab.wrappers import PERTURBATIONS

    if sweep.perturbation in PERTURBATIONS:
        return sweep.perturbation, factor.split(".")[0]
    target, _, path = factor.partition(".")
    if target not in PERTURBATIONS or not path:
        return None
    return target, path.split(".")[0]


def sweep_points(sweep: Any) -> Iterator[LevelPoint]:
    """Every point of the sweep, in order (the product of both factors' levels)."""
    if sweep.profiles:
        yield LevelPoint(0.0, None, [])
        for index, profile in enumerate(sweep.profiles, start=1):
            factors = ((profile, "severity", float(index)),)
            yield LevelPoint(float(index), None, profile_perturbations(profile), factors)
        return
    if getattr(sweep, "space", ()):
        yield from _crossed_points(sweep.space)
        return
    levels_2 = sweep.levels_2 if sweep.factor_2 else (None,)
    for level, level_2 in itertools.product(sweep.levels, levels_2):
        perturbations, is_profile = _base_perturbations(sweep)
        _apply(perturbations, is_profile, sweep.factor, level)
        factors = ((sweep.perturbation, sweep.factor, float(level)),)
        if level_2 is not None:
            _apply(perturbations, is_profile, sweep.factor_2, level_2, "factor_2")
            factors += ((sweep.perturbation, sweep.factor_2, float(level_2)),)
        yield LevelPoint(
            float(level), None if level_2 is None else float(level_2), perturbations, factors
        )


def crossed_label(entry: Any) -> str:
    """A crossed factor's name in results: ``<perturbation>.<factor>``."""
    return f"{entry.perturbation}.{entry.factor}"


def check_space_entry(entry: Any, seen: set[str], source: Any, at: str, takes: str) -> None:
    """One entry of a crossed ``space``: a registry perturbation, and a factor not already in
    ``seen`` (which it joins). ``takes`` ends the unknown-perturbation message ("crossed sweeps
    take registry perturbations")."""
    from robustlab.wrappers import PERTURBATIONS

    if entry.perturbation not in PERTURBATIONS:
        raise StudyError(
            source,
            f"{at}.perturbation",
            f"unknown perturbation {entry.perturbation!r}; known: "
            f"{', '.join(sorted(PERTURBATIONS))} ({takes})",
        )
    label = crossed_label(entry)
    if label in seen:
        raise StudyError(source, f"{at}.factor", f"{label} is already in the space; give each once")
    seen.add(label)


def crossed_stack(space: Any, values: tuple[float, ...]) -> Perturbations:
    """The stack that realises one point of a crossed ``space``: one layer per perturbation, in
    order of first appearance, its entries' fixed arguments merged and their factors set."""
    layers: dict[str, dict[str, Any]] = {}
    for entry, value in zip(space, values, strict=True):
        arguments = layers.get(entry.perturbation)
        if arguments is None:
            arguments = copy.deepcopy(dict(entry.arguments))
        else:
            for key, fixed in entry.arguments.items():
                arguments.setdefault(key, copy.deepcopy(fixed))
        try:
            set_path(arguments, entry.factor, as_level_value(value))
        except StudyError as error:
            raise StudyError("", "factor", f"{entry.factor!r}: {error.expected}") from None
        layers[entry.perturbation] = arguments
    return list(layers.items())


def _crossed_points(space: Any) -> Iterator[LevelPoint]:
    for values in itertools.product(*(entry.levels for entry in space)):
        values = tuple(float(v) for v in values)
        factors = tuple(
            (entry.perturbation, entry.factor, value)
            for entry, value in zip(space, values, strict=True)
        )
        yield LevelPoint(values[0], values[1], crossed_stack(space, values), factors)


def check_crossed_sweep(sweep: Any, source: str, where: str) -> None:
    """Validate a crossed sweep (``space``): one :class:`StudyError` for the first problem,
    located at the offending entry of ``space``."""
    from robustlab.config import known_keys, unknown_keys_message
    from robustlab.wrappers import PERTURBATIONS, validate_arguments

    mixed = [k for k in ("perturbation", "factor", "levels", "factor_2", "levels_2", "profiles",
                         "arguments") if getattr(sweep, k)]  # fmt: skip
    if mixed:
        raise StudyError(
            source,
            where,
            f"give either space (a crossed sweep) or perturbation with factor and levels; "
            f"got space and {', '.join(mixed)}",
        )
    if len(sweep.space) < 2:
        raise StudyError(
            source,
            f"{where}.space",
            "expected at least two factors to cross; sweep one factor with perturbation, "
            "factor and levels",
        )
    seen: set[str] = set()
    for j, entry in enumerate(sweep.space):
        at = f"{where}.space[{j}]"
        check_space_entry(entry, seen, source, at, "crossed sweeps take registry perturbations")
        config = PERTURBATIONS[entry.perturbation].config
        argument = entry.factor.split(".")[0]
        if argument not in known_keys(config) and argument not in config.model_fields:
            message = unknown_keys_message([argument], known_keys(config))
            raise StudyError(source, f"{at}.factor", f"{entry.perturbation}: {message}")
        for k, level in enumerate(entry.levels):
            if not math.isfinite(level) or level < 0:
                raise StudyError(source, f"{at}.levels[{k}]", f"expected a level >= 0, got {level}")
    for j, entry in enumerate(sweep.space):
        at = f"{where}.space[{j}]"
        for level in entry.levels:
            # each level alone, the others at their first: a bad level is named once
            values = [e.levels[0] for e in sweep.space]
            values[j] = level
            try:
                for name, arguments in crossed_stack(sweep.space, tuple(values)):
                    validate_arguments(name, arguments)
            except ValueError as error:
                text = error.expected if isinstance(error, StudyError) else str(error)
                raise StudyError(source, at, f"{entry.factor} = {level:g}: {text}") from None


def sweep_perturbations(sweep: Any) -> Iterator[Perturbations]:
    """The perturbation stack of each point of the sweep."""
    for point in sweep_points(sweep):
        yield point.perturbations
