"""A study's ``[[searches]]``: validated, planned per (agent, design seed), run as tasks.

Each search brackets one factor's breaking point with :func:`robustlab.search.
search_breaking_points` (a crossed search: once per combination of its held factors' levels).
A task searches every policy that acts in one env, on one or more searches run in lockstep
(:func:`robustlab.search.search_in_lockstep`): round ``r`` of all of them, every probe of all
agents and seeds, is one evaluation, run side by side in batched envs, each policy driving its
own slots (``evaluate_groups``, common random numbers). Searches whose layer can be padded
into the others' stacks at its nominal level (:func:`padding_layer`) share one env; the rows
are those of each probe alone. Each probe is written as an atomic, checksummed cell of kind
``"search"``, so a rerun passes the finished probes as ``known`` and evaluates only what is
missing. The executor runs the tasks side by side (:func:`search_tasks` groups the searches
into as many tasks as it has workers).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import partial
from typing import Any

import pandas as pd

from robustlab.results import SEARCH, SEARCH_RESULT_COLUMNS
from robustlab.study.errors import StudyError
from robustlab.study.levels import Perturbations, as_level_value, set_path
from robustlab.study.plan import EvalCell, design_seeds, is_one_design, probe_cell_id
from robustlab.study.spec import SearchSpec, StudySpec, condition_name

_CANDIDATE_NOMINALS = (0, 1.0)
"""Values tried, in order, for a factor's nominal: the first that leaves the env as it is."""


# -- validation -------------------------------------------------------------------------------


def factor_is_integer(config_class: Any, factor: str) -> bool:
    """True where ``factor`` (a dotted path) is an ``int`` field of the perturbation's config
    model (delays in steps), False for floats and for paths through tables of schedules."""
    from pydantic import BaseModel

    model = config_class
    parts = factor.split(".")
    for i, part in enumerate(parts):
        field = model.model_fields.get(part)
        if field is None:
            return False
        annotation = _without_none(field.annotation)
        if i == len(parts) - 1:
            return annotation is int
        if not (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
            return False
        model = annotation
    return False


def _without_none(annotation: Any) -> Any:
    """``X`` for ``X | None`` (an optional argument); other annotations unchanged."""
    import types
    import typing

    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return annotation


def factor_nominal(name: str, factor: str, arguments: dict[str, Any]) -> float:
    """The factor's value at which the perturbation leaves the plant as it is: 1.0 for a
    relative plant factor (``drift``, ``randomize``), else the first of 0, 1 that makes the
    perturbation the identity on its own (0 for noise, delay and pushes).

    Raises :class:`StudyError` (field ``factor``) where there is none.
    """
    from robustlab.wrappers import PERTURBATIONS, validate_arguments

    entry = PERTURBATIONS[name]
    if entry.family == "plant":
        probe = _with_factor(arguments, factor, 1.0)
        config = validate_arguments(name, probe)
        parameter = factor.split(".")[1] if factor.startswith("parameters.") else None
        table = getattr(config, "parameters", {}).get(parameter) if parameter else None
        if table is not None and getattr(table, "relative", False):
            return 1.0
        raise StudyError(
            "",
            "factor",
            f"{factor!r} of {name} has no nominal level: searches on plant parameters take "
            "relative values (factors of the nominal, 1.0 = nominal; relative = true)",
        )
    for value in _CANDIDATE_NOMINALS:
        try:
            if validate_arguments(name, _with_factor({}, factor, value)).is_identity():
                return float(value)
        except ValueError:
            continue
    raise StudyError(
        "",
        "factor",
        f"{name} is not the identity at {factor} = 0 or 1, so the search has no nominal level "
        "to search from",
    )


def _with_factor(arguments: dict[str, Any], factor: str, value: Any) -> dict[str, Any]:
    import copy

    out = copy.deepcopy(dict(arguments))
    set_path(out, factor, value)
    return out


def check_factor_range(
    table: Any, source: str, where: str, why: str
) -> tuple[float, float, bool, float]:
    """Check a searched factor's ``range`` (a search, or one entry of a worst case's space).

    Returns ``(low, high, integer, nominal)``. Raises one :class:`StudyError` at ``where`` for a
    range that is not ``low < high``, non-whole ends for an integer factor, ends the perturbation
    refuses, or a range without the factor's nominal value (``why`` says what the nominal is
    used for).
    """
    from robustlab.wrappers import PERTURBATIONS, validate_arguments

    low, high = table.range
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise StudyError(
            source, f"{where}.range", f"expected [low, high] with low < high, got {[low, high]}"
        )
    integer = factor_is_integer(PERTURBATIONS[table.perturbation].config, table.factor)
    if integer and not (float(low).is_integer() and float(high).is_integer()):
        raise StudyError(
            source,
            f"{where}.range",
            f"expected whole steps for {table.factor} (an integer), got {[low, high]}",
        )
    for value in (low, high):
        try:
            validate_arguments(
                table.perturbation, _with_factor(table.arguments, table.factor, value)
            )
        except (ValueError, StudyError) as error:
            text = error.expected if isinstance(error, StudyError) else str(error)
            raise StudyError(source, where, text) from None
    try:
        nominal = factor_nominal(table.perturbation, table.factor, dict(table.arguments))
    except StudyError as error:
        raise StudyError(source, f"{where}.{error.field}", error.expected) from None
    if not low <= nominal <= high:
        raise StudyError(
            source,
            f"{where}.range",
            f"expected a range that holds {table.factor}'s nominal value {nominal:g} "
            f"({why}), got {[low, high]}",
        )
    return low, high, integer, nominal


def check_threshold(table: Any, source: str, where: str) -> None:
    """A search's or worst case's ``threshold``: finite, and a rate in [0, 1] for success."""
    if table.metric == "success" and not 0.0 <= table.threshold <= 1.0:
        raise StudyError(
            source,
            f"{where}.threshold",
            f'expected a success rate in [0, 1] for metric = "success", got {table.threshold}',
        )
    if not math.isfinite(table.threshold):
        raise StudyError(
            source, f"{where}.threshold", f"expected a finite number, got {table.threshold}"
        )


def check_searches(spec: StudySpec, source: str) -> tuple[SearchSpec, ...]:
    """Validate ``spec.searches``; returns them with names and resolutions filled in.

    One :class:`StudyError` for the first problem: an unknown perturbation or factor, a range
    that does not hold the factor's nominal value, a threshold outside [0, 1] for a success
    rate, a fractional resolution or range for a factor in whole steps, or a name that a sweep
    or another search already has.
    """
    from robustlab.results import NOMINAL
    from robustlab.wrappers import PERTURBATIONS

    taken = {condition_name(s) for s in spec.sweeps} | {NOMINAL}
    out = []
    for i, search in enumerate(spec.searches):
        where = f"searches[{i}]"
        if search.space:
            j = _check_space(spec, search, source, where)
            searched, at = search.space[j], f"{where}.space[{j}]"
        else:
            for key in ("perturbation", "factor", "range"):
                if not getattr(search, key):
                    raise StudyError(
                        source, f"{where}.{key}", "required but missing (or give a space)"
                    )
            searched, at = search, where
        if searched.perturbation not in PERTURBATIONS:
            raise StudyError(
                source,
                f"{at}.perturbation",
                f"unknown perturbation {searched.perturbation!r}; known: "
                f"{', '.join(sorted(PERTURBATIONS))} (searches take a registry perturbation)",
            )
        name = search.name or default_search_name(search)
        if name in taken:
            what = "the nominal condition" if name == NOMINAL else "a sweep or another search"
            raise StudyError(
                source,
                f"{where}.name",
                f"duplicate name {name!r}: {what} has it; give the search its own name",
            )
        taken.add(name)
        low, high, integer, _ = check_factor_range(
            searched, source, at, "searched outwards from it"
        )
        resolution = search.resolution
        if resolution is None:
            resolution = 1.0 if integer else (high - low) / 100
        if integer and not float(resolution).is_integer():
            raise StudyError(
                source,
                f"{where}.resolution",
                f"expected a whole number of steps for {search.factor} (an integer), "
                f"got {resolution}",
            )
        check_threshold(search, source, where)
        _check_search_horizons(spec, searched, source, at)
        out.append(search.model_copy(update={"name": name, "resolution": float(resolution)}))
    return tuple(out)


def default_search_name(search: SearchSpec) -> str:
    """A search's default name: its perturbation's, or for a crossed search its perturbations'
    (the searched one first) joined by ``_x_``."""
    if not search.space:
        return search.perturbation
    first = [e.perturbation for e in search.space if e.range is not None]
    return "_x_".join(dict.fromkeys([*first, *(e.perturbation for e in search.space)]))


def _check_space(spec: StudySpec, search: SearchSpec, source: str, where: str) -> int:
    """Validate a crossed search's ``space``; returns the index of its searched entry."""
    from robustlab.config import known_keys, unknown_keys_message
    from robustlab.study.levels import check_space_entry
    from robustlab.wrappers import PERTURBATIONS, validate_arguments

    mixed = [k for k in ("perturbation", "factor", "range", "arguments") if getattr(search, k)]
    if mixed:
        raise StudyError(
            source,
            where,
            "give either space (a crossed search) or perturbation, factor and range; got space "
            f"and {', '.join(mixed)}",
        )
    if len(search.space) < 2:
        raise StudyError(
            source,
            f"{where}.space",
            "expected at least two factors, one with a range (searched) and others with "
            "levels; search one factor with perturbation, factor and range",
        )
    ranged = [j for j, e in enumerate(search.space) if e.range is not None]
    if len(ranged) != 1:
        raise StudyError(
            source,
            f"{where}.space",
            f"expected exactly one entry with a range (the searched factor), got {len(ranged)}",
        )
    seen: set[str] = set()
    for j, entry in enumerate(search.space):
        at = f"{where}.space[{j}]"
        check_space_entry(entry, seen, source, at, "searches take registry perturbations")
        if entry.range is not None:
            if entry.levels:
                raise StudyError(source, at, "give range (searched) or levels (crossed), not both")
            continue
        if not entry.levels:
            raise StudyError(
                source, f"{at}.levels", "expected at least one level (or a range: the searched one)"
            )
        config = PERTURBATIONS[entry.perturbation].config
        argument = entry.factor.split(".")[0]
        if argument not in known_keys(config) and argument not in config.model_fields:
            message = unknown_keys_message([argument], known_keys(config))
            raise StudyError(source, f"{at}.factor", f"{entry.perturbation}: {message}")
        for k, level in enumerate(entry.levels):
            if not math.isfinite(level) or level < 0:
                raise StudyError(source, f"{at}.levels[{k}]", f"expected a level >= 0, got {level}")
            try:
                config = validate_arguments(
                    entry.perturbation, _with_factor(entry.arguments, entry.factor, level)
                )
            except (ValueError, StudyError) as error:
                text = error.expected if isinstance(error, StudyError) else str(error)
                raise StudyError(source, at, f"{entry.factor} = {level:g}: {text}") from None
            _check_level_horizon(spec, entry, level, source, f"{at}.levels[{k}]")
    return ranged[0]


def _check_level_horizon(spec: StudySpec, entry: Any, level: float, source: str, at: str) -> None:
    """A crossed level that reaches beyond an agent's episode (a delay longer than it) is an
    error."""
    from robustlab.study.spec import episode_horizon
    from robustlab.wrappers import validate_arguments
    from robustlab.wrappers.horizon import horizon_issues

    config = validate_arguments(
        entry.perturbation, _with_factor(entry.arguments, entry.factor, as_level_value(level))
    )
    for horizon in dict.fromkeys(episode_horizon(spec.env_of(a)) for a in spec.agents):
        for issue in horizon_issues(config, *horizon):
            if issue.error:
                text = f"{entry.perturbation}: {issue.field}: {issue.message}"
                raise StudyError(source, at, text)


def _check_search_horizons(spec: StudySpec, search: SearchSpec, source: str, where: str) -> None:
    """A range end that reaches beyond an agent's episode (a delay longer than it) is an error."""
    from robustlab.study.spec import episode_horizon
    from robustlab.wrappers import validate_arguments
    from robustlab.wrappers.horizon import horizon_issues

    for horizon in dict.fromkeys(episode_horizon(spec.env_of(a)) for a in spec.agents):
        for value in search.range:
            config = validate_arguments(
                search.perturbation, _with_factor(search.arguments, search.factor, value)
            )
            for issue in horizon_issues(config, *horizon):
                if issue.error:
                    raise StudyError(
                        source,
                        f"{where}.range",
                        f"{search.perturbation}: {issue.field}: {issue.message}",
                    )


# -- planning ---------------------------------------------------------------------------------


Fixed = tuple[tuple[str, str, float], ...]
"""A crossed search's held factors at one combination: ``(perturbation, factor, value)`` each,
in ``space`` order (``()`` for a one-factor search)."""


@dataclass(frozen=True)
class SearchPlan:
    """One validated search with what its engine needs."""

    spec: SearchSpec
    nominal: float
    integer: bool
    combos: tuple[Fixed, ...] = ((),)
    """Every combination of a crossed search's held levels (``((),)`` for one factor)."""

    @property
    def name(self) -> str:
        return str(self.spec.name)

    @property
    def searched(self) -> Any:
        """The searched factor's table (``perturbation``, ``factor``, ``range``,
        ``arguments``): the search itself, or its space's entry with a range."""
        return searched_entry(self.spec)

    def level(self, value: float) -> int | float:
        """A level as the perturbation takes it: an int for integer factors."""
        return int(value) if self.integer else as_level_value(value)

    def perturbations(self, level: float, fixed: Fixed = ()) -> Perturbations:
        """The stack that realises ``level`` (with a crossed search's ``fixed`` factors): the
        fixed arguments with the factor set; crossed, one layer per perturbation."""
        if not self.spec.space:
            arguments = _with_factor(self.spec.arguments, self.spec.factor, self.level(level))
            return [(self.spec.perturbation, arguments)]
        from robustlab.study.levels import crossed_stack

        held = iter(value for _, _, value in fixed)
        values = [level if e.range is not None else next(held) for e in self.spec.space]
        return crossed_stack(self.spec.space, tuple(values))

    @property
    def neutral(self) -> tuple[str, dict[str, Any]] | None:
        """The search's layer at its nominal level where other searches' probes may carry it
        beside theirs (:func:`padding_layer`); None for a crossed search or where it may not."""
        if self.spec.space:
            return None
        return padding_layer(self.spec.perturbation, self.perturbations(self.nominal)[0][1])

    def cell(self, agent: str, seed: int, level: float, fixed: Fixed = ()) -> EvalCell:
        """The probe at ``level`` (and ``fixed``) as an eval cell of kind ``"search"``; its
        factors: the searched one, then the fixed ones."""
        searched = self.searched
        return EvalCell(
            agent,
            seed,
            self.name,
            searched.factor,
            float(level),
            "",
            math.nan,
            self.perturbations(level, fixed),
            kind=SEARCH,
            factors=((searched.perturbation, searched.factor, float(level)), *fixed),
        )


def searched_entry(search: SearchSpec) -> Any:
    """The searched factor's table of ``search``: itself, or its space's entry with a range."""
    if not search.space:
        return search
    return next(e for e in search.space if e.range is not None)


def padding_layer(perturbation: str, arguments: dict[str, Any]) -> tuple[str, dict] | None:
    """``(perturbation, arguments)`` as a layer that other searches' probes may carry beside
    their own, so that probes of several searches share one batched env: where it is the
    identity and its kernel leaves the action alone, else None.

    Such a layer at a neutral slot returns its input exactly (0 noise, 0 delay, 0 force), so
    the probe's rows are bit for bit those of its own stack. A layer that rewrites the action
    pads only where its kernel passes a neutral slot's action down untouched
    (``neutral_action_untouched``: action noise); the others (action delay, saturation) cast it
    to the action space's dtype even where neutral, which moves a float64 policy's actions
    (LQR, LQG) in the last bits, so their searches' probes run apart.
    """
    from robustlab.wrappers import PERTURBATIONS, validate_arguments
    from robustlab.wrappers.kernel import Kernel

    entry = PERTURBATIONS[perturbation]
    if entry.kernel.action is not Kernel.action and not entry.kernel.neutral_action_untouched:
        return None
    if not validate_arguments(perturbation, dict(arguments)).is_identity():
        return None
    return perturbation, dict(arguments)


Probe = tuple[str, Perturbations]
"""One probe of a lockstep round: its search's name and its perturbation stack."""


def lockstep_batches(
    probes: list[Probe], neutral: dict[str, tuple[str, dict] | None]
) -> list[tuple[list[int], list[Perturbations]]]:
    """Split one round's probes (of several searches) into batches that each share one env:
    ``(indices into probes, the stacks to run)`` each.

    The probes of the searches with a ``neutral`` layer (:func:`padding_layer`; ``None``: it
    has none; the first search of each perturbation) run together where there are two such
    searches or more in the round and their padded stacks share an env (``can_share_env``):
    each probe's one layer, in the order the searches come, with every other such search's
    neutral layer in its place. Every other search's probes run as a batch of their own, in the
    order the searches come.
    """
    from robustlab.wrappers import can_share_env

    by_search: dict[str, list[int]] = {}
    for i, (name, _) in enumerate(probes):
        by_search.setdefault(name, []).append(i)
    first: dict[str, str] = {}  # perturbation -> the search whose neutral layer stands for it
    for name in by_search:
        layer = neutral.get(name)
        if layer is not None:
            first.setdefault(layer[0], name)
    out: list[tuple[list[int], list[Perturbations]]] = []
    if len(first) > 1:
        layers = [neutral[name] for name in first.values()]
        indices = [i for name in first.values() for i in by_search[name]]
        stacks = [_padded(probes[i][1], layers) for i in indices]  # type: ignore[arg-type]
        if can_share_env(stacks):
            out.append((indices, stacks))
            by_search = {n: v for n, v in by_search.items() if n not in first.values()}
    out += [(indices, [probes[i][1] for i in indices]) for indices in by_search.values()]
    return out


def _padded(stack: Perturbations, layers: list[tuple[str, dict]]) -> Perturbations:
    """A one-layer ``stack`` in its place among the neutral ``layers`` (one a perturbation)."""
    (own, arguments), *_ = stack
    return [(p, arguments if p == own else args) for p, args in layers]


def fixed_json(fixed: Fixed) -> str:
    """``searches.parquet``'s ``fixed``: ``{"<perturbation>.<factor>": value}`` as JSON."""
    return json.dumps({f"{p}.{f}": float(v) for p, f, v in fixed})


def fixed_of(text: str) -> Fixed:
    """The :data:`Fixed` combination a ``fixed`` JSON names (inverse of :func:`fixed_json`)."""
    out = []
    for label, value in json.loads(text or "{}").items():
        perturbation, _, factor = label.partition(".")
        out.append((perturbation, factor, float(value)))
    return tuple(out)


def _combos(search: SearchSpec) -> tuple[Fixed, ...]:
    import itertools

    held = [e for e in search.space if e.range is None]
    if not held:
        return ((),)
    return tuple(
        tuple((e.perturbation, e.factor, float(v)) for e, v in zip(held, values, strict=True))
        for values in itertools.product(*(e.levels for e in held))
    )


def plan_searches(spec: StudySpec) -> list[SearchPlan]:
    """Every search of the study, with its nominal level, whether its factor is whole and the
    combinations of its crossed levels."""
    from robustlab.wrappers import PERTURBATIONS

    plans = []
    for search in spec.searches:
        entry = searched_entry(search)
        plans.append(
            SearchPlan(
                search,
                factor_nominal(entry.perturbation, entry.factor, dict(entry.arguments)),
                factor_is_integer(PERTURBATIONS[entry.perturbation].config, entry.factor),
                _combos(search),
            )
        )
    return plans


def rounds_bound(width: float, resolution: float, points: int, split: str = "even") -> int:
    """Most rounds one side of width ``width`` takes: each round splits the open bracket into
    ``points + 1`` parts until it is at most ``resolution`` wide (``split = "interpolate"``:
    keeps at least three quarters with up to two points, else splits as ``points - 2``)."""
    if width <= resolution:
        return 1
    shrink = points + 1
    if split == "interpolate":
        shrink = 4 / 3 if points <= 2 else points - 1
    return 1 + max(0, math.ceil(math.log(width / resolution) / math.log(shrink)) - 1)


def probe_bound(search: SearchPlan) -> int:
    """An upper bound on the probes one policy's search evaluates (rounds × points, both
    sides, nominal once)."""
    low, high = search.searched.range
    res, k = float(search.spec.resolution or 1), search.spec.points_per_round
    total = 1  # nominal
    for width in (search.nominal - low, high - search.nominal):
        if width > 0:
            rounds = rounds_bound(width, res, k, search.spec.split) + (
                1 if search.integer and k > 1 else 0
            )
            total += 1 + k * rounds  # the end, then k a round (integer splits may be uneven)
    return total


def search_probe_bound(spec: StudySpec) -> int:
    """Most probes all the study's searches evaluate: :func:`probe_bound` per search and
    policy (agent × design seed)."""
    policies = len(search_keys(spec))
    return sum(
        probe_bound(search) * policies * len(search.combos) for search in plan_searches(spec)
    )


def search_keys(spec: StudySpec) -> list[tuple[str, int]]:
    """``(agent, design seed)`` of every policy a search runs on."""
    return [(a.name, seed) for a in spec.agents for seed in design_seeds(spec, a)]


# -- the task ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class SearchTask:
    """Run ``searches`` in lockstep on every policy of ``policies`` (agent, design seed, model
    folder): a round's probes of all of them side by side."""

    spec: StudySpec
    searches: tuple[str, ...]
    policies: tuple[tuple[str, int, str], ...]
    run_dir: str

    @property
    def label(self) -> str:
        """The task's name in failure records: ``<search> + <search>`` over its policies."""
        names = ", ".join(f"{a} seed {s}" for a, s, _ in self.policies)
        return f"{' + '.join(self.searches)} ({names})"


def search_tasks(
    spec: StudySpec, policies: list[tuple[str, int, str]], run_dir: str, groups: int = 1
) -> list[SearchTask]:
    """Tasks that search every policy (agent, design seed, model folder) acting in one env
    together, so each round's probes of all of them run side by side in batched envs
    (``[eval] max_batch`` slots at a time): per env, the searches in at most ``groups`` tasks
    (the executor's workers), each run in lockstep, balanced by :func:`probe_bound` (see
    :func:`group_searches`). With ``groups`` at least the number of searches, one task per
    search and env."""
    by_env: dict[str, list[tuple[str, int, str]]] = {}
    for policy in policies:
        env = spec.env_of(spec.agent(policy[0])).model_dump_json()
        by_env.setdefault(env, []).append(policy)
    weights = {p.name: probe_bound(p) * len(p.combos) for p in plan_searches(spec)}
    return [
        SearchTask(spec, names, tuple(group), run_dir)
        for names in group_searches(weights, groups)
        for group in by_env.values()
    ]


def group_searches(weights: dict[str, int], groups: int) -> list[tuple[str, ...]]:
    """Split searches (``{name: weight}``, in order) into at most ``groups`` groups of about
    equal total weight: heaviest first, each to the lightest group so far (the first on a tie).
    Each group keeps the searches' order; the groups come in the order of their first search.

    >>> group_searches({"noise": 40, "delay": 10, "push": 30}, 2)
    [('noise',), ('delay', 'push')]
    """
    if isinstance(groups, bool) or not isinstance(groups, int) or groups < 1:
        raise ValueError(f"groups: expected an integer >= 1, got {groups!r}")
    order = {name: i for i, name in enumerate(weights)}
    parts: list[list[str]] = [[] for _ in range(min(groups, len(weights)))]
    loads = [0] * len(parts)
    for name in sorted(weights, key=lambda n: (-weights[n], order[n])):
        lightest = loads.index(min(loads))
        parts[lightest].append(name)
        loads[lightest] += weights[name]
    ordered = [tuple(sorted(part, key=order.__getitem__)) for part in parts if part]
    return sorted(ordered, key=lambda part: order[part[0]])


def _metric(rows: pd.DataFrame, metric: str) -> float:
    return float(rows["success"].mean() if metric == "success" else rows["return"].mean())


def finished_probes(task: SearchTask, plan: SearchPlan) -> dict[tuple, float]:
    """``{((agent, seed, combination), level): metric}`` of the probe cells already written and
    intact (``combination``: the index into ``plan.combos``); a damaged one is quarantined (and
    so evaluated again)."""
    from pathlib import Path

    from robustlab.paths import path_inside
    from robustlab.results import EPISODE_COLUMNS
    from robustlab.study import store

    run_dir = Path(task.run_dir)
    cells = path_inside(run_dir, "cells")
    known: dict[tuple, float] = {}
    for agent, seed, _ in task.policies:
        prefix = f"{agent}__seed{seed}__{plan.name}__probe"
        for path in sorted(cells.glob(f"{prefix}*.parquet")):
            problem = store.parquet_problem(path, EPISODE_COLUMNS)
            if problem is not None:
                if problem != "missing":
                    store.quarantine(run_dir, path, f"cells/{path.name}", problem)
                continue
            rows = pd.read_parquet(path, columns=["agent", "train_seed", "condition", "level",
                                                  "success", "return"])  # fmt: skip
            if rows.empty or set(rows.agent) != {agent} or set(rows.train_seed) != {seed}:
                continue
            if set(rows.condition) != {plan.name} or rows.level.nunique() != 1:
                continue
            level = float(rows.level.iloc[0])
            for c, fixed in enumerate(plan.combos):
                if path.stem == probe_cell_id(agent, seed, plan.name, level, fixed):
                    known[(agent, seed, c), plan.level(level)] = _metric(rows, plan.spec.metric)
    return known


def run_search_task(task: SearchTask) -> list[dict[str, Any]]:
    """Search every policy of the task on each of its searches, in lockstep; returns the
    result rows (one per search, policy, combination and side, as in ``searches.parquet``).

    Each round's probes of all the task's searches, policies (and a crossed search's
    combinations) are one evaluation (:func:`~robustlab.search.search_in_lockstep`), run side
    by side in batched envs (:func:`lockstep_batches`; each batch ``[eval] max_batch`` slots at a
    time, :func:`~robustlab.study.tasks.evaluate_policy_cells`), and written as cells before the
    next round starts, so a kill loses at most one round. The rows are the same whatever
    searches share the task.
    """
    from robustlab.agents import load_policy
    from robustlab.search import search_in_lockstep
    from robustlab.study.tasks import limit_threads

    limit_threads()
    by_name = {plan.name: plan for plan in plan_searches(task.spec)}
    plans = {name: by_name[name] for name in task.searches}
    policies = {(agent, seed): load_policy(folder) for agent, seed, folder in task.policies}
    rounds = {name: _search_rounds(task, plan, policies) for name, plan in plans.items()}
    found = search_in_lockstep(rounds, partial(_evaluate_round, task, plans, policies))
    return [row for name, plan in plans.items() for row in _result_rows(task, plan, found[name])]


def _search_rounds(task: SearchTask, plan: SearchPlan, policies: dict) -> Any:
    """One search's rounds over the task's policies and combinations, its finished probes
    known."""
    from robustlab.search import search_rounds

    search = plan.spec
    low, high = plan.searched.range
    keys = [(agent, seed, c) for agent, seed in policies for c in range(len(plan.combos))]
    return search_rounds(
        keys,
        low=low,
        high=high,
        nominal=plan.nominal,
        threshold=search.threshold,
        integer=plan.integer,
        resolution=float(search.resolution or 1),
        points_per_round=search.points_per_round,
        key_names=("agent", "design_seed", "combination"),
        split=search.split,
        known=finished_probes(task, plan),
    )


def _evaluate_round(
    task: SearchTask, plans: dict[str, SearchPlan], policies: dict, points: list[tuple]
) -> list[float]:
    """The metric of each ``(search, (agent, seed, combination), level)`` probe of a round:
    its cell evaluated and written (the round's batches one after another), then read."""
    from dataclasses import replace

    from robustlab.paths import path_inside
    from robustlab.study.tasks import CellsOutOfMemory, evaluate_policy_cells

    cells_dir = str(path_inside(task.run_dir, "cells"))
    entries = [
        (policies[agent, seed], plans[name].cell(agent, seed, level, plans[name].combos[c]))
        for name, (agent, seed, c), level in points
    ]
    neutral = {name: plan.neutral for name, plan in plans.items()}
    probes = [
        (name, cell.perturbations) for (name, _, _), (_, cell) in zip(points, entries, strict=True)
    ]
    failed: dict[str, str] = {}
    for indices, stacks in lockstep_batches(probes, neutral):
        batch = [
            (entries[i][0], replace(entries[i][1], perturbations=stack))  # ids: the probe's
            for i, stack in zip(indices, stacks, strict=True)
        ]
        failed.update(evaluate_policy_cells(task.spec, batch, cells_dir)[1])
    if failed:
        raise CellsOutOfMemory(failed)
    values = []
    for (name, _, _), (_, cell) in zip(points, entries, strict=True):
        rows = pd.read_parquet(path_inside(cells_dir, f"{cell.cell_id}.parquet"))
        values.append(_metric(rows, plans[name].spec.metric))
    return values


def _result_rows(task: SearchTask, plan: SearchPlan, result: pd.DataFrame) -> list[dict]:
    """``searches.parquet``'s rows of one search's result frame."""
    search, searched = plan.spec, plan.searched
    rows = []
    for record in result.to_dict("records"):
        agent = task.spec.agent(record["agent"])
        rows.append(
            {
                "study": task.spec.name,
                "agent": agent.name,
                "algorithm": agent.algo,
                "search": plan.name,
                "perturbation": searched.perturbation,
                "factor": searched.factor,
                "fixed": fixed_json(plan.combos[int(record["combination"])]),
                "side": record["side"],
                "train_seed": None if is_one_design(agent.algo) else int(record["design_seed"]),
                "design_seed": int(record["design_seed"]),
                "nominal": plan.nominal,
                "holds": _float(record["holds"]),
                "breaks": _float(record["breaks"]),
                "status": record["status"],
                "holds_again": _float(record["holds_again"]),
                "integer": plan.integer,
                "metric": search.metric,
                "threshold": float(search.threshold),
                "resolution": float(search.resolution or 1),
                "n_probes": int(record["n_probes"]),
                "rounds": int(record["rounds"]),
                "probes": json.dumps([[_number(lv), float(v)] for lv, v in record["probes"]]),
            }
        )
    return rows


def _float(value: Any) -> float:
    return math.nan if value is None or pd.isna(value) else float(value)


def _number(level: Any) -> int | float:
    return int(level) if isinstance(level, int) or float(level).is_integer() else float(level)


def search_frame(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """``searches.parquet``'s table from task rows, typed and in a stable order."""
    from robustlab.study.store import typed

    frame = pd.DataFrame(rows, columns=list(SEARCH_RESULT_COLUMNS))
    frame = typed(frame, SEARCH_RESULT_COLUMNS)
    keys = ["search", "agent", "design_seed", "fixed", "side"]
    return frame.sort_values(keys, kind="stable").reset_index(drop=True)


def probe_ids(searches: pd.DataFrame) -> list[str]:
    """The cell ids of every probe a ``searches.parquet`` table lists."""
    out = []
    for record in searches.to_dict("records"):
        fixed = fixed_of(record.get("fixed", "{}"))
        for level, _ in json.loads(record["probes"]):
            seed = int(record["design_seed"])
            out.append(probe_cell_id(record["agent"], seed, record["search"], level, fixed))
    return list(dict.fromkeys(out))
