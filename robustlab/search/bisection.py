"""Breaking-point search: per key (agent, training seed) and side of nominal, a monotone
bracketing search for the level where a metric falls below its threshold.

The engine owns no environment. Each round it asks one ``evaluate`` call for every probe of
every key and side, so the caller can run them side by side in one batched env and store each
as a resumable cell; ``known`` probes (finished cells) are never asked again. With common
random numbers the metric is a deterministic function of the level for a fixed seed, so the
same inputs give the same probes and brackets. Brackets are read by
:func:`robustlab.search.brackets.bracket_sides` from the probes, the same function a grid uses.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator, Hashable, Mapping, Sequence

import numpy as np
import pandas as pd

from robustlab.search.brackets import SIDES, Bracket, bracket_sides
from robustlab.search.errors import SearchError

SPLITS: tuple[str, ...] = ("even", "interpolate")
"""How a round splits an open bracket (``split``)."""

Key = tuple[Hashable, ...]
"""Who is searched: one value per key column (``("ppo", 3)`` for agent and training seed)."""

Level = int | float
"""A level of the factor, in its own units (steps of delay, newtons, metres)."""

Evaluate = Callable[[list[tuple[Key, Level]]], Sequence[float]]
"""``evaluate(points) -> values``: the metric (a success rate, a mean return) of each
``(key, level)`` point, in order; every point of one round comes in one call."""

SearchRounds = Generator[list[tuple[Key, Level]], Sequence[float], pd.DataFrame]
"""One search's rounds (:func:`search_rounds`): yields a round's wanted ``(key, level)``
points, is sent their metric values in order, returns the result frame."""

LockstepEvaluate = Callable[[list[tuple[Hashable, Key, Level]]], Sequence[float]]
"""``evaluate(points) -> values`` of :func:`search_in_lockstep`: the metric of each
``(search, key, level)`` point, in order; one call a round for every live search."""

SEARCH_COLUMNS: tuple[str, ...] = (
    "side", "holds", "breaks", "status", "holds_again", "probes", "n_probes", "rounds",
)  # fmt: skip
"""The columns :func:`search_breaking_points` adds to the key columns, in order."""


def search_breaking_points(
    keys: Sequence[Key | Hashable],
    evaluate: Evaluate,
    *,
    low: float,
    high: float,
    nominal: float,
    threshold: float,
    integer: bool,
    resolution: float = 1,
    points_per_round: int = 1,
    key_names: Sequence[str] = ("agent", "train_seed"),
    known: Mapping[tuple[Key | Hashable, Level], float] | None = None,
    split: str = "even",
) -> pd.DataFrame:
    """Bracket the breaking point of every key on each side of ``nominal`` in ``[low, high]``.

    A level holds when its metric is ``>= threshold``. The first round probes nominal, each
    side's end and ``points_per_round`` levels between them, for every key at once; each
    later round splits every open bracket ``(holds, breaks)`` at ``points_per_round`` interior
    levels (one: bisection), until ``|breaks - holds| <= resolution``: exactly 1 step for an
    ``integer`` factor with ``resolution = 1``. With one point per round a side of width ``W``
    needs ``max(1, ceil(log2(W / resolution)))`` rounds; all keys and sides share them.

    A side is searched where the range extends beyond nominal on it (``low < nominal``,
    ``nominal < high``). It ends ``holds_everywhere`` when its end holds, ``breaks_at_nominal``
    when nominal does not, and ``non_monotone`` when a probe beyond ``breaks`` holds again (the
    level is in ``holds_again``; the first crossing from nominal is still refined). A search
    assumes monotonicity between its probes: a dip that no probe lands in is not seen.

    ``split``: where a later round's levels go in an open bracket. ``"even"`` splits it into
    ``points_per_round + 1`` equal parts. ``"interpolate"`` reads the metric at the bracket's
    ends, interpolates where it crosses the threshold (regula falsi) and probes the two levels
    around that estimate (for a float factor ``resolution`` apart), the rest of the
    ``points_per_round`` levels splitting the bracket evenly; with one level a round it
    probes the estimate; with one or two, the estimate is kept within the bracket's middle
    half, so a round shrinks it by a quarter at least, and with three or more no bracket
    shrinks slower than ``"even"`` with two less. A graded metric (a success rate over many
    episodes) often closes the bracket a round after its first interior value.
    The same inputs give the same probes either way.

    ``keys``: one tuple per key, matching ``key_names`` (a bare value when there is one name).
    ``known``: metric values already evaluated, ``{(key, level): value}`` (finished cells of an
    interrupted search): a probe found there is taken from it and not asked again. It is a
    cache, not extra evidence: a resumed search retraces the same rounds and probes and gives
    the same result, and known levels the search never reaches are ignored.

    Returns one row per key and side: the key columns, then :data:`SEARCH_COLUMNS`;
    ``probes`` lists the side's ``(level, value)`` pairs from nominal outwards, ``n_probes``
    counts them (nominal included), ``rounds`` counts the rounds that side took. Integer
    factors give nullable integer ``holds``/``breaks``/``holds_again``.

    >>> calls = []
    >>> def evaluate(points):
    ...     calls.append(len(points))
    ...     return [1.0 if level <= 6 else 0.0 for _, level in points]
    >>> r = search_breaking_points(["lqr"], evaluate, low=0, high=20, nominal=0, threshold=0.5,
    ...                            integer=True, key_names=["agent"])
    >>> r[["side", "holds", "breaks", "status"]].values.tolist(), calls
    ([['high', 6, 7, 'bracketed']], [3, 1, 1, 1])
    """
    rounds = search_rounds(
        keys, low=low, high=high, nominal=nominal, threshold=threshold, integer=integer,
        resolution=resolution, points_per_round=points_per_round, key_names=key_names,
        known=known, split=split,
    )  # fmt: skip

    def tagged(points: list[tuple[Hashable, Key, Level]]) -> Sequence[float]:
        return evaluate([(key, level) for _, key, level in points])

    return search_in_lockstep({None: rounds}, tagged)[None]


def search_rounds(
    keys: Sequence[Key | Hashable],
    *,
    low: float,
    high: float,
    nominal: float,
    threshold: float,
    integer: bool,
    resolution: float = 1,
    points_per_round: int = 1,
    key_names: Sequence[str] = ("agent", "train_seed"),
    known: Mapping[tuple[Key | Hashable, Level], float] | None = None,
    split: str = "even",
) -> SearchRounds:
    """The rounds of :func:`search_breaking_points` (same arguments but ``evaluate``) as a
    generator: it yields each round's wanted ``(key, level)`` points (never an empty round:
    ``known`` probes are answered from the cache), takes their metric values through
    ``send``, and returns the result frame (in ``StopIteration.value``). The arguments are
    checked here, before the first round (:class:`SearchError`); a round's values when sent.
    Drive it with :func:`search_in_lockstep`.
    """
    names = list(key_names)
    keyed = _check_keys(keys, names)
    lo, hi, nom, res = _check_range(low, high, nominal, resolution, integer)
    if not isinstance(points_per_round, int | np.integer) or points_per_round < 1:
        raise SearchError("points_per_round", f"expected an integer >= 1, got {points_per_round!r}")
    if not math.isfinite(threshold):
        raise SearchError("threshold", f"expected a finite number, got {threshold}")
    if split not in SPLITS:
        raise SearchError("split", f"expected one of {', '.join(SPLITS)}, got {split!r}")
    cache = {(_as_key(key, names), level): value for (key, level), value in (known or {}).items()}
    return _rounds(keyed, names, (lo, hi, nom, res), threshold, integer, points_per_round,
                   cache, split)  # fmt: skip


def search_in_lockstep(
    searches: Mapping[Hashable, SearchRounds], evaluate: LockstepEvaluate
) -> dict[Hashable, pd.DataFrame]:
    """Drive several searches' rounds (:func:`search_rounds`, keyed by a name) together: round
    ``r`` of every search still open is asked of ONE ``evaluate`` call, its points tagged
    ``(name, key, level)`` (the searches in ``searches``' order, each its points in order),
    and the values are sent back to their searches; a search that ends drops out of the later
    rounds. Each search takes the same probes and gives the same frame as alone (its rounds
    do not depend on the others'), so one batched env can run a round of many searches.

    Returns ``{name: result frame}`` in ``searches``' order. Raises :class:`SearchError`
    (``evaluate``) where a call returns a wrong number of values or one that is not finite.

    >>> rounds = {
    ...     name: search_rounds(["lqr"], low=0, high=20, nominal=0, threshold=0.5,
    ...                         integer=True, key_names=["agent"])
    ...     for name in ("noise", "push")
    ... }
    >>> calls = []
    >>> def evaluate(points):
    ...     calls.append(len(points))
    ...     return [1.0 if name == "push" or level <= 6 else 0.0 for name, _, level in points]
    >>> found = search_in_lockstep(rounds, evaluate)
    >>> [found[n].status.iloc[0] for n in found], calls  # push holds everywhere: one round
    (['bracketed', 'holds_everywhere'], [6, 1, 1, 1])
    """
    results: dict[Hashable, pd.DataFrame] = {}
    asked: dict[Hashable, list[tuple[Key, Level]]] = {}
    for name, rounds in searches.items():
        _advance(name, rounds, None, asked, results)
    while asked:
        points = [(name, key, level) for name, wanted in asked.items() for key, level in wanted]
        got = list(evaluate(points))
        if len(got) != len(points):
            raise SearchError(
                "evaluate",
                f"expected {len(points)} metric values, one per point of the round, got {len(got)}",
            )
        sent, asked, start = asked, {}, 0
        for name, wanted in sent.items():
            values, start = got[start : start + len(wanted)], start + len(wanted)
            _advance(name, searches[name], values, asked, results)
    return {name: results[name] for name in searches}


def _advance(
    name: Hashable,
    rounds: SearchRounds,
    values: Sequence[float] | None,
    asked: dict[Hashable, list[tuple[Key, Level]]],
    results: dict[Hashable, pd.DataFrame],
) -> None:
    """Send ``values`` (None: start it) to one search; file its next round or its result."""
    try:
        asked[name] = next(rounds) if values is None else rounds.send(values)
    except StopIteration as stop:
        results[name] = stop.value


def _rounds(
    keyed: list[Key],
    names: list[str],
    bounds: tuple[Level, Level, Level, Level],
    threshold: float,
    integer: bool,
    points_per_round: int,
    cache: dict[tuple[Key, Level], float],
    split: str,
) -> SearchRounds:
    """The round loop of :func:`search_rounds` (its arguments checked)."""
    lo, hi, nom, res = bounds
    values: dict[Key, dict[Level, float]] = {key: {} for key in keyed}
    sides = [s for s in SIDES if (lo < nom if s == "low" else nom < hi)]
    end = {"low": lo, "high": hi}
    open_sides = {(key, side) for key in keyed for side in sides}
    rounds = dict.fromkeys(open_sides, 0)

    def interior(h: Level, b: Level) -> list[Level]:
        return _interior(h, b, points_per_round, integer)

    first = True
    while open_sides:
        wanted: dict[tuple[Key, Level], None] = {}
        for key in keyed:
            for side in sides:
                if (key, side) not in open_sides:
                    continue
                if first:
                    points = [nom, end[side], *interior(nom, end[side])]
                else:
                    b = _side_bracket(values[key], side, nom, threshold)
                    if _closed(b, res):
                        points = []
                    elif split == "interpolate":
                        seen = values[key]
                        points = _guided(
                            b.holds, b.breaks, seen[b.holds], seen[b.breaks], threshold,
                            points_per_round, integer, res,
                        )  # fmt: skip
                    else:
                        points = interior(b.holds, b.breaks)
                    if not points:  # closed, or a float bracket too narrow to split
                        open_sides.discard((key, side))
                        continue
                rounds[key, side] += 1
                for level in points:
                    if level not in values[key]:
                        wanted[key, level] = None
        first = False
        # known probes answer from the cache, so a resumed search retraces the same rounds
        for key, level in [p for p in wanted if p in cache]:
            values[key][level] = float(cache[key, level])
            del wanted[key, level]
        if wanted:
            points = list(wanted)
            _record(points, (yield points), values)

    rows = []
    for key in keyed:
        for side in sides:
            b = _side_bracket(values[key], side, nom, threshold)
            sign = 1 if side == "high" else -1
            on_side = sorted(
                ((lv, v) for lv, v in values[key].items() if sign * (lv - nom) >= 0),
                key=lambda p: sign * p[0],
            )
            rows.append(
                {
                    **dict(zip(names, key, strict=True)),
                    "side": side,
                    "holds": b.holds,
                    "breaks": b.breaks,
                    "status": b.status,
                    "holds_again": b.holds_again,
                    "probes": tuple(on_side),
                    "n_probes": len(on_side),
                    "rounds": rounds[key, side],
                }
            )
    out = pd.DataFrame(rows, columns=[*names, *SEARCH_COLUMNS])
    if integer:
        for column in ("holds", "breaks", "holds_again"):
            out[column] = out[column].astype("Int64")
    return out


def probe_table(
    result: pd.DataFrame, key_names: Sequence[str] = ("agent", "train_seed")
) -> pd.DataFrame:
    """Every distinct probe of a search result, one row each: the key columns, ``level``,
    ``value`` (nominal once per key), ordered by key, then level. Feeding it to
    :func:`robustlab.search.brackets.bracket_levels` gives the result's brackets back."""
    names = list(key_names)
    rows = {}
    for record in result.to_dict("records"):
        key = tuple(record[n] for n in names)
        for level, value in record["probes"]:
            rows[key, level] = value
    order = {key: i for i, key in enumerate(dict.fromkeys(key for key, _ in rows))}
    ordered = sorted(rows.items(), key=lambda item: (order[item[0][0]], item[0][1]))
    return pd.DataFrame(
        [{**dict(zip(names, key, strict=True)), "level": lv, "value": v}
         for (key, lv), v in ordered],
        columns=[*names, "level", "value"],
    )  # fmt: skip


def _record(
    points: list[tuple[Key, Level]], got: Sequence[float], values: dict[Key, dict[Level, float]]
) -> None:
    got = list(got)
    if len(got) != len(points):
        raise SearchError(
            "evaluate",
            f"expected {len(points)} metric values, one per point of the round, got {len(got)}",
        )
    for (key, level), value in zip(points, got, strict=True):
        value = float(value)
        if not math.isfinite(value):
            raise SearchError(
                "evaluate", f"expected finite metric values, got {value} for {key!r} at {level}"
            )
        values[key][level] = value


def _side_bracket(
    levels: dict[Level, float], side: str, nominal: Level, threshold: float
) -> Bracket:
    sides = bracket_sides(list(levels), list(levels.values()), nominal=nominal, threshold=threshold)
    return next(b for b in sides if b.side == side)


def _closed(b: Bracket, resolution: float) -> bool:
    return math.isnan(b.holds) or math.isnan(b.breaks) or abs(b.breaks - b.holds) <= resolution


def _guided(
    h: Level, b: Level, vh: float, vb: float, threshold: float, k: int, integer: bool, res: float
) -> list[Level]:
    """``split = "interpolate"``: up to ``k`` levels strictly inside ``(h, b)``, the two around
    the threshold's linear crossing first, then an even split (see
    :func:`search_breaking_points`)."""
    share = (vh - threshold) / (vh - vb) if vh > vb else 0.5
    share = min(max(share, 0.0), 1.0)
    if k <= 2:
        share = min(max(share, 0.25), 0.75)  # a round shrinks the bracket by a quarter at least
    guess = float(h) + (float(b) - float(h)) * share
    step = 1 if b > h else -1
    if integer:
        near = int(h) + int(guess - int(h))  # truncated towards h
        around = [near, near + step] if k > 1 else [round(guess)]
    else:
        half = step * res / 2
        around = [guess - half, guess + half] if k > 1 else [guess]
    inside = [p for p in around if (p - h) * step > 0 and (b - p) * step > 0]
    points = list(dict.fromkeys(inside[:k]))
    for p in _interior(h, b, max(k - len(points), 0) if k > 2 else 0, integer):
        if p not in points:
            points.append(p)
    if not points:
        points = _interior(h, b, 1, integer)
    return points[:k] if k > 1 else points[:1]


def _interior(h: Level, b: Level, k: int, integer: bool) -> list[Level]:
    """``k`` levels splitting ``(h, b)`` evenly (fewer where an integer gap has fewer)."""
    if integer:
        h, b = int(h), int(b)
        inside = abs(b - h) - 1
        step = 1 if b > h else -1
        if inside <= k:
            return [h + step * i for i in range(1, inside + 1)]
        # truncating the offset rounds towards h, so every level lies strictly inside
        return list(dict.fromkeys(h + int((b - h) * j / (k + 1)) for j in range(1, k + 1)))
    points = [float(h) + (float(b) - float(h)) * j / (k + 1) for j in range(1, k + 1)]
    return list(dict.fromkeys(p for p in points if p != h and p != b))


def _as_key(key: Key | Hashable, names: list[str]) -> Key:
    if len(names) == 1 and not isinstance(key, tuple):
        key = (key,)
    if not isinstance(key, tuple) or len(key) != len(names):
        raise SearchError(
            "keys",
            f"expected tuples of {len(names)} values ({', '.join(names)}), got {key!r}",
        )
    return key


def _check_keys(keys: Sequence[Key | Hashable], names: list[str]) -> list[Key]:
    if not names:
        raise SearchError("key_names", "expected at least one key column name")
    keyed = [_as_key(key, names) for key in keys]
    if not keyed:
        raise SearchError("keys", "expected at least one key to search")
    seen: set[Key] = set()
    for key in keyed:
        if key in seen:
            raise SearchError("keys", f"expected each key once, got {key!r} twice")
        seen.add(key)
    return keyed


def _check_range(
    low: float, high: float, nominal: float, resolution: float, integer: bool
) -> tuple[Level, Level, Level, Level]:
    for field, value in (("range", low), ("range", high), ("nominal", nominal)):
        if not math.isfinite(float(value)):
            raise SearchError(field, f"expected finite numbers, got {value}")
    if not low < high:
        raise SearchError("range", f"expected [low, high] with low < high, got [{low}, {high}]")
    if not low <= nominal <= high:
        raise SearchError(
            "nominal", f"expected a level within the range [{low}, {high}], got {nominal}"
        )
    if integer:
        for field, value in (("range", low), ("range", high), ("nominal", nominal)):
            if not float(value).is_integer():
                raise SearchError(field, f"expected whole steps for an integer factor, got {value}")
        if not (float(resolution).is_integer() and resolution >= 1):
            raise SearchError(
                "resolution",
                f"expected a whole number of steps >= 1 for an integer factor, got {resolution}",
            )
        return int(low), int(high), int(nominal), int(resolution)
    if not (math.isfinite(float(resolution)) and resolution > 0):
        raise SearchError("resolution", f"expected a positive number, got {resolution}")
    return float(low), float(high), float(nominal), float(resolution)
