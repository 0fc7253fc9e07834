"""Breaking points as brackets and the searches that find them (floor 4).

:mod:`~robustlab.search.brackets` reads a bracket (last level that holds, first that breaks)
per agent, seed and side of nominal from evaluated levels and aggregates it over seeds;
:mod:`~robustlab.search.bisection` finds it by a batched monotone search through an
``evaluate`` callback. Both are numpy/pandas-level and own no environment.
"""

from robustlab.search.bisection import (
    SEARCH_COLUMNS,
    Evaluate,
    Key,
    Level,
    LockstepEvaluate,
    SearchRounds,
    probe_table,
    search_breaking_points,
    search_in_lockstep,
    search_rounds,
)
from robustlab.search.brackets import (
    AGGREGATE_COLUMNS,
    BRACKET_COLUMNS,
    SIDES,
    STATUSES,
    Bracket,
    aggregate_brackets,
    bracket_levels,
    bracket_sides,
    format_bracket,
    format_levels,
    format_median_bracket,
    median_interval_order,
)
from robustlab.search.errors import SearchError

__all__ = [
    "AGGREGATE_COLUMNS",
    "BRACKET_COLUMNS",
    "SEARCH_COLUMNS",
    "SIDES",
    "STATUSES",
    "Bracket",
    "Evaluate",
    "Key",
    "Level",
    "LockstepEvaluate",
    "SearchError",
    "SearchRounds",
    "aggregate_brackets",
    "bracket_levels",
    "bracket_sides",
    "format_bracket",
    "format_levels",
    "format_median_bracket",
    "median_interval_order",
    "probe_table",
    "search_breaking_points",
    "search_in_lockstep",
    "search_rounds",
]
