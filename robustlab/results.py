"""The tidy results schema: one row per evaluation episode, one per training episode.

The columns of ``runs/<study>/episodes.parquet`` and ``curves.parquet``, which every stage
agrees on; a report is computed from these rows only, and so can a user's own pandas code.
Episodes come in kinds (column ``kind``): ``"sweep"`` rows (the nominal condition and every
sweep's levels) are the only ones that feed robustness curves and area tables; ``"search"``
rows are the probes of a breaking-point search (``condition`` is the search's name, ``factor``
and ``level`` the probed argument and value), read through ``searches.parquet``'s brackets.
``"worst_case"`` rows are the candidates of a worst-case search, read through
``worst_cases.parquet``.
One-factor conditions keep the ``factor``/``level`` columns (two-factor sweeps add
``factor_2``/``level_2``); they are kept, not migrated. Any number of factors is carried by
``condition_id``: ``conditions.parquet`` holds one row per condition and factor
(:data:`CONDITION_COLUMNS`), so a crossed sweep of three factors or a worst case's candidate is
read by joining on it (its first two factors are also in ``factor``/``level`` and
``factor_2``/``level_2``). This module imports nothing (floor 1).
"""

from __future__ import annotations

EPISODE_COLUMNS: dict[str, str] = {
    "study": "string",  # the study's name
    "agent": "string",  # the agent's name in the study file
    "algorithm": "string",  # the agent table's algorithm (`robustlab list agents`)
    "train_seed": "int64",  # the seed the agent was trained with
    "kind": "string",  # "sweep" (nominal and sweep levels) or "search" (a search's probes)
    "condition": "string",  # "nominal", the sweep's or the search's name, e.g. "sensor_noise"
    "condition_id": "string",  # the condition's id: its factors in conditions.parquet
    "factor": "string",  # the swept argument, e.g. "std" ("" for nominal)
    "level": "float64",  # its value (NaN for nominal)
    "factor_2": "string",  # second swept argument of a two-factor sweep ("" otherwise)
    "level_2": "float64",  # its value (NaN otherwise)
    "episode": "int64",  # episode index within the cell: the common-random-numbers index
    "return": "float64",  # undiscounted return of the episode (survival steps on the cart-pole)
    "length": "int64",  # steps
    "success": "boolean",  # the env's success (cart-poles: reached the time limit); NA: none
    "failure": "string",  # "" on success, else "angle", "position", "non_finite", "terminated"
    "rms_x": "float64",  # RMS cart position over the episode, m
    "rms_x_dot": "float64",  # RMS cart velocity, m/s
    "rms_theta": "float64",  # RMS pole angle, rad
    "rms_theta_dot": "float64",  # RMS pole rate, rad/s
    "effort": "float64",  # RMS force applied, N
    "deadline_misses": "int64",  # steps a realtime plant stepped late (robustlab.plant); 0 in sim
    "latency_mean_s": "float64",  # mean measured round trip of a step to the plant, s; NaN in sim
    "latency_max_s": "float64",  # its largest, s; NaN in sim
}
"""Column name -> pandas dtype of ``episodes.parquet``."""

CURVE_COLUMNS: dict[str, str] = {
    "study": "string",
    "agent": "string",
    "algorithm": "string",
    "train_seed": "int64",
    "episode": "int64",  # training episode index, from 0
    "timesteps": "int64",  # environment steps seen by the end of this episode
    "return": "float64",  # the episode's return (the training reward, shaped if shaping is on)
}
"""Column name -> pandas dtype of ``curves.parquet`` (learning curves)."""

CONDITION_COLUMNS: dict[str, str] = {
    "condition_id": "string",  # the episodes' ``condition_id``
    "kind": "string",  # "sweep", "search" or "worst_case"
    "condition": "string",  # the sweep's, search's or worst case's name
    "position": "int64",  # the factor's place in the condition, from 0
    "perturbation": "string",  # registry name (or, for a profile sweep, the profile's)
    "factor": "string",  # the argument set (a dotted path for nested ones; "severity")
    "value": "float64",  # its value, in the factor's units
}
"""Column name -> pandas dtype of ``runs/<study>/conditions.parquet``: one row per condition
and factor (the nominal condition has no factors, so no rows)."""

NOMINAL = "nominal"
"""The ``condition`` of episodes run on the unperturbed plant."""

SWEEP = "sweep"
"""The ``kind`` of nominal and sweep episodes: the only rows robustness curves are drawn from."""
SEARCH = "search"
"""The ``kind`` of a breaking-point search's probe episodes."""
WORST_CASE = "worst_case"
"""The ``kind`` of a worst-case search's candidate episodes (``condition`` is its name;
``factor``/``level`` and ``factor_2``/``level_2`` hold its first two factors, and
``worst_cases.parquet``'s ``candidates`` every factor of every candidate)."""
KINDS: tuple[str, ...] = (SWEEP, SEARCH, WORST_CASE)
"""Every ``kind`` an episodes table holds."""

EPISODE_DEFAULTS: dict[str, object] = {
    "kind": SWEEP,
    "condition_id": "",
    "deadline_misses": 0,
    "latency_mean_s": float("nan"),
    "latency_max_s": float("nan"),
}
"""Values of columns that older episodes tables lack: a table written before ``kind`` existed
holds sweep rows only; one written before ``condition_id`` has no ``conditions.parquet``; one
written before the plant interface ran in simulation (no deadline missed, no latency
measured)."""


def with_episode_defaults(frame):
    """``frame`` (a pandas DataFrame of episodes) with the columns of :data:`EPISODE_DEFAULTS`
    it lacks filled in, typed as in :data:`EPISODE_COLUMNS`; other columns untouched. Use it
    when reading an episodes table that an older robustlab may have written."""
    missing = {c: v for c, v in EPISODE_DEFAULTS.items() if c not in frame.columns}
    if not missing:
        return frame
    frame = frame.assign(**missing)
    return frame.astype({c: EPISODE_COLUMNS[c] for c in missing})


SEARCH_RESULT_COLUMNS: dict[str, str] = {
    "study": "string",
    "agent": "string",
    "algorithm": "string",
    "search": "string",  # the search's name (the probes' ``condition``)
    "perturbation": "string",  # registry name of the searched perturbation
    "factor": "string",  # the searched argument (a dotted path for nested ones)
    "fixed": "string",  # crossed searches: JSON {"<perturbation>.<factor>": value} held; "{}"
    "side": "string",  # "low" (below nominal) or "high" (above it)
    "train_seed": "Int64",  # the training seed; <NA> for a deterministic design (one design)
    "design_seed": "int64",  # the seed the searched policy was built with
    "nominal": "float64",  # the factor's nominal (0: noise, delay; 1: relative plant factors)
    "holds": "float64",  # last level from nominal that meets the threshold (NaN: none)
    "breaks": "float64",  # the next probed level, the first below it (NaN: none)
    "status": "string",  # bracketed | holds_everywhere | breaks_at_nominal | non_monotone
    "holds_again": "float64",  # a level beyond ``breaks`` that holds again (NaN: none)
    "integer": "bool",  # the factor is whole (steps): holds/breaks are integers
    "metric": "string",  # "success" (success rate) or "return" (mean return)
    "threshold": "float64",  # a level holds when its metric is >= this
    "resolution": "float64",  # the search stops once |breaks - holds| <= this
    "n_probes": "int64",  # levels probed on this side, nominal included
    "rounds": "int64",  # search rounds this side took
    "probes": "string",  # JSON list of [level, metric] pairs from nominal outwards
}
"""Column name -> pandas dtype of ``runs/<study>/searches.parquet``: one row per agent, design
seed, search and side of nominal."""

WORST_CASE_RESULT_COLUMNS: dict[str, str] = {
    "study": "string",
    "agent": "string",
    "algorithm": "string",
    "worst_case": "string",  # the worst case's name (its candidates' ``condition``)
    "method": "string",  # "cma", "tpe" or "random" (the random search beside the method)
    "train_seed": "Int64",  # the training seed; <NA> for a deterministic design (one design)
    "design_seed": "int64",  # the seed the searched policy was built with
    "optimiser_seed": "int64",  # the seed the method's optimiser was started from
    "factors": "string",  # JSON list of the factors, "<perturbation>.<factor>", in space order
    "metric": "string",  # "success" (success rate) or "return" (mean return)
    "threshold": "float64",  # a condition breaks the agent when its metric is below this
    "budget": "int64",  # candidates the method asked for (nominal included)
    "n_evaluated": "int64",  # distinct conditions it evaluated (rounding can merge candidates)
    "nominal_metric": "float64",  # the metric at nominal
    "worst_metric": "float64",  # the lowest metric of any evaluated condition
    "worst": "string",  # JSON {factor: value} of that condition, in the factors' units
    "distance": "float64",  # normalised distance to failure (0: breaks at nominal; NaN: none)
    "distance_status": "string",  # breaks | breaks_at_nominal | holds_everywhere
    "nearest": "string",  # JSON {factor: value} of the nearest breaking condition ({} if none)
    "direction": "string",  # JSON {factor: normalised coordinate} of it (signed)
    "carried_by": "string",  # factors carrying the distance, with their share of distance**2
    "beats_random": "string",  # method rows: "yes" | "tie" | "no" on distance; random rows: ""
    "beats_random_worst": "string",  # the same on worst_metric
    "candidates": "string",  # JSON list of [[value per factor], metric] in evaluation order
}
"""Column name -> pandas dtype of ``runs/<study>/worst_cases.parquet``: one row per agent,
design seed, worst case and method (the chosen one and the random search beside it)."""
