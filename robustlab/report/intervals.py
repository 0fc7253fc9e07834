"""Intervals that keep their promise: over seeds, over episodes, for success rates and comparisons.

A cell is a ``(n_seeds, n_episodes)`` matrix of one agent at one condition (NaN-padded where seeds
have different numbers of episodes). The interval over seeds that a report prints,
:data:`CHOSEN_METHOD`, was chosen by the coverage study of :mod:`robustlab.report.coverage`; cells
where no interval keeps its promise get a label that says what was seen instead
(:func:`seed_interval`). Every resample comes from an explicit ``numpy.random.Generator``; nothing
reads a global generator.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy import stats as sps

from robustlab.report import stats

Array = npt.NDArray[np.float64]
Method = Literal["t", "hierarchical", "percentile"]

CONFIDENCE = 0.95
"""Nominal coverage of every interval in this module."""
DEFAULT_REPS = stats.DEFAULT_REPS
"""Bootstrap resamples per interval unless told otherwise."""
METHODS: tuple[Method, ...] = ("t", "hierarchical", "percentile")
"""The intervals over seeds the coverage study compares; ``percentile`` is today's report's."""
CHOSEN_METHOD: Method = "t"
"""What :func:`choose_method` picks from :func:`coverage_table` (pinned by a test)."""
MIN_SEEDS = 5
"""Below this many seeds a cell prints its seed range, not an interval (coverage at 3 seeds)."""
MIN_COVERAGE = 0.93
"""A method must cover the true mean this often for populations (a) and (b) at 10 seeds."""
METHOD_TEXT = {
    "t": "t-interval on seed means",
    "hierarchical": "hierarchical bootstrap (seeds, then episodes within seeds)",
    "percentile": "percentile bootstrap over seed means",
}


# --- cells and seed means -----------------------------------------------------------------------


def _cell(scores: npt.ArrayLike, name: str = "scores") -> Array:
    """A ``(..., n_seeds, n_episodes)`` float array with at least one episode per seed."""
    x = np.asarray(scores, dtype=float)
    if x.ndim < 2:
        raise ValueError(f"{name} must be a (n_seeds, n_episodes) matrix, got shape {x.shape}")
    if x.shape[-1] == 0 or x.shape[-2] == 0:
        raise ValueError(f"{name} needs at least one seed and one episode, got shape {x.shape}")
    empty = np.isnan(x).all(axis=-1)
    if empty.any():
        rows = sorted({int(i) for i in np.argwhere(empty)[:, -1]})
        raise ValueError(f"{name}: seed rows {rows} have no episodes (all NaN)")
    return x


def seed_means(scores: npt.ArrayLike) -> Array:
    """Each seed's mean over its episodes: ``(..., n_seeds, n_episodes)`` -> ``(..., n_seeds)``.

    NaN entries are missing episodes (a ragged cell), not zeros.
    """
    return np.nanmean(_cell(scores), axis=-1)


def _t_bounds(values: Array, confidence: float) -> tuple[Array, Array, Array]:
    """Mean and Student-t interval over the last axis (``n >= 2``): ``(estimate, low, high)``."""
    n = values.shape[-1]
    mean = values.mean(axis=-1)
    half = sps.t.ppf(0.5 + confidence / 2, n - 1) * values.std(axis=-1, ddof=1) / np.sqrt(n)
    return mean, mean - half, mean + half


def _quantiles(replicates: Array, confidence: float) -> tuple[Array, Array]:
    """Percentile interval over the last axis of ``(..., reps)`` replicates."""
    alpha = (1 - confidence) / 2
    low, high = np.quantile(replicates, [alpha, 1 - alpha], axis=-1)
    return low, high


# --- the candidate intervals over seeds ---------------------------------------------------------


def percentile_replicates(scores: npt.ArrayLike, reps: int, rng: np.random.Generator) -> Array:
    """Today's bootstrap: seed means resampled with replacement, ``(..., S, E)`` -> ``(..., reps)``.

    For one cell the draws are those of :func:`robustlab.report.stats.bootstrap_ci` with the same
    Generator, so its interval is this one.
    """
    means = seed_means(scores)
    batch, n = means.shape[:-1], means.shape[-1]
    idx = rng.integers(0, n, size=(*batch, reps, n))
    offsets = (np.arange(int(np.prod(batch))) * n).reshape(*batch, 1, 1)
    return means.reshape(-1)[idx + offsets].mean(axis=-1)


def _hierarchical_means(
    arrays: Sequence[Array], reps: int, rng: np.random.Generator
) -> list[Array]:
    """The two-stage bootstrap's replicate means of ``(B, S, E)`` arrays sharing one NaN pattern.

    One set of draws serves every array, so statistics of the same (seed, episode) pairs (a
    difference and a win indicator, say) are resampled together. Returns ``(B, reps)`` each.
    """
    missing = np.isnan(arrays[0])
    n_batch, n_seeds, n_eps = arrays[0].shape
    ragged = bool(missing.any())
    if ragged:  # move each seed's episodes to the front of its row
        order = np.argsort(missing, axis=-1, kind="stable")
        arrays = [np.take_along_axis(a, order, axis=-1) for a in arrays]
    seeds = rng.integers(0, n_seeds, size=(n_batch, reps, n_seeds), dtype=np.int32)
    if ragged:
        counts = (~missing).sum(axis=-1)  # (B, S)
        drawn = np.take_along_axis(counts[:, None, :], seeds, axis=-1)[..., None]
        u = rng.random(size=(*seeds.shape, n_eps))
        eps = np.minimum((u * drawn).astype(np.int32), drawn - 1)
        used = np.arange(n_eps) < drawn
    else:
        eps = rng.integers(0, n_eps, size=(*seeds.shape, n_eps), dtype=np.int32)
        drawn = np.full((*seeds.shape, 1), n_eps)
    flat = seeds[..., None] * np.int32(n_eps) + eps  # (B, reps, S, E) into each row of S * E
    rows = np.arange(n_batch)[:, None, None, None]
    out = []
    for a in arrays:
        values = a.reshape(n_batch, -1)[rows, flat]
        if ragged:
            values = np.where(used, values, 0.0)
        out.append((values.sum(axis=-1) / drawn[..., 0]).mean(axis=-1))
    return out


def hierarchical_replicates(scores: npt.ArrayLike, reps: int, rng: np.random.Generator) -> Array:
    """Two-stage bootstrap of the mean: ``(..., S, E)`` -> ``(..., reps)``.

    Each replicate draws ``S`` seeds with replacement, then, for every drawn seed, as many of its
    episodes with replacement as it has; the replicate is the mean over seeds of those episode
    means. A seed drawn twice gets two independent episode resamples. NaN entries are missing
    episodes and are never drawn.
    """
    x = _cell(scores)
    batch, (n_seeds, n_eps) = x.shape[:-2], x.shape[-2:]
    (replicates,) = _hierarchical_means([x.reshape(-1, n_seeds, n_eps)], reps, rng)
    return replicates.reshape(*batch, reps)


def interval_bounds(
    scores: npt.ArrayLike,
    method: Method,
    rng: np.random.Generator,
    reps: int = DEFAULT_REPS,
    confidence: float = CONFIDENCE,
) -> tuple[Array, Array, Array]:
    """``(estimate, low, high)`` of the mean over seeds for a batch ``(..., S, E)`` of cells.

    The estimate is the mean of the seed means (every seed weighs the same). ``S >= 2``.
    """
    means = seed_means(scores)
    if means.shape[-1] < 2:
        raise ValueError(f"an interval over seeds needs at least 2 seeds, got {means.shape[-1]}")
    if method == "t":
        return _t_bounds(means, confidence)
    if method == "percentile":
        replicates = percentile_replicates(scores, reps, rng)
    elif method == "hierarchical":
        replicates = hierarchical_replicates(scores, reps, rng)
    else:
        raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
    low, high = _quantiles(replicates, confidence)
    return means.mean(axis=-1), low, high


# --- what a report prints -----------------------------------------------------------------------


def fmt_value(v: float) -> str:
    """A number as a report prints it: whole numbers as integers, else 4 significant digits."""
    if np.isfinite(v) and float(v) == round(v):
        return str(round(v))
    return f"{v:.0f}" if abs(v) >= 1000 else f"{v:.4g}"


def fmt_percent(v: float) -> str:
    """A rate in [0, 1] as a whole percent."""
    return f"{100 * v:.0f}%"


LABEL_NONE, LABEL_ALL_EQUAL, LABEL_FEW_SEEDS, LABEL_MIXTURE = 0, 1, 2, 3
"""Codes of :func:`label_codes`: an interval, all seeds equal, below ``MIN_SEEDS``, a mixture."""


def _tie_mass(values: Array) -> tuple[Array, Array]:
    """Per row of ``(..., n)``: the largest number of exactly equal values, and that value."""
    v = np.asarray(values, dtype=float)
    equal = (v[..., :, None] == v[..., None, :]).sum(axis=-1)  # (..., n): ties of each value
    best = equal.argmax(axis=-1)
    return equal.max(axis=-1), np.take_along_axis(v, best[..., None], axis=-1)[..., 0]


def label_codes(means: npt.ArrayLike, min_seeds: int = MIN_SEEDS) -> npt.NDArray[np.int64]:
    """Which label, if any, replaces the interval of each cell's ``(..., n_seeds)`` seed means.

    In this order: :data:`LABEL_ALL_EQUAL` when every seed has the same mean (an interval would
    have zero width); :data:`LABEL_FEW_SEEDS` below ``min_seeds`` seeds (at 3 seeds the
    bootstraps cover 70-73% and the t-interval 84-88% of the lab populations, and where it does
    cover 94%, normal data, it is 2.6 times as wide as the seed range: :func:`coverage_table`);
    :data:`LABEL_MIXTURE` when at least half of the seeds share one value exactly and the rest do
    not: a ceiling or floor (every episode at 500, a success rate of 100%) next to seeds that
    failed, the failure mixture of population (c), where an interval's coverage depends on
    whether the sample happened to see a failure at all. Else :data:`LABEL_NONE`.
    """
    m = np.asarray(means, dtype=float)
    n = m.shape[-1]
    ties, _ = _tie_mass(m)
    codes = np.full(m.shape[:-1], LABEL_NONE, dtype=np.int64)
    codes = np.where((ties >= n / 2) & (ties < n), LABEL_MIXTURE, codes)
    codes = np.where(n < min_seeds, np.where(ties < n, LABEL_FEW_SEEDS, codes), codes)
    return np.where(ties == n, LABEL_ALL_EQUAL, codes)


def _label_text(code: int, means: Array, fmt: Callable[[float], str], min_seeds: int) -> str:
    """The sentence a report prints in place of an interval."""
    n = means.size
    lo, hi = fmt(float(means.min())), fmt(float(means.max()))
    if code == LABEL_ALL_EQUAL:
        return f"all {n} seeds at {fmt(float(means[0]))}"
    if code == LABEL_FEW_SEEDS:
        return f"below {min_seeds} seeds: the seed range [{lo}, {hi}] ({n} seeds)"
    ties, value = _tie_mass(means)
    rest = means[means != value]

    def apart(x: float) -> str:  # never print a seed that differs as if it were the tied value
        return _distinct(fmt, x, float(value))

    others = (
        f"the other one at {apart(float(rest[0]))}"
        if rest.size == 1
        else f"the other {rest.size} in [{apart(float(rest.min()))}, {apart(float(rest.max()))}]"
    )
    lo, hi = apart(float(means.min())), apart(float(means.max()))
    return f"{int(ties)} of {n} seeds at {fmt(float(value))}, {others}: the seed range [{lo}, {hi}]"


def _distinct(fmt: Callable[[float], str], x: float, value: float) -> str:
    """``fmt(x)``, or ``x`` with as many more digits as it takes to differ from ``fmt(value)``
    (a seed at 99.96% next to seeds at 100% prints as 99.96%, not 100%)."""
    text = fmt(x)
    if x == value or text != fmt(value):
        return text
    scale, unit = (100.0, "%") if text.endswith("%") else (1.0, "")  # a share, as a percent
    for digits in range(1, 7):
        text = f"{scale * x:.{digits}f}{unit}" if unit else f"{x:.{digits + 4}g}"
        if text != (f"{scale * value:.{digits}f}{unit}" if unit else f"{value:.{digits + 4}g}"):
            return text
    return text


LABEL_REASON = {
    LABEL_ALL_EQUAL: "every seed has the same mean: there is no spread to make an interval of",
    LABEL_FEW_SEEDS: "fewer seeds than an interval over seeds needs to keep its coverage",
    LABEL_MIXTURE: (
        "a failure mixture: most seeds tie at one value and the rest lie apart, and no interval "
        "from a few seeds keeps its coverage there"
    ),
}


def seed_interval(
    scores: npt.ArrayLike,
    rng: np.random.Generator,
    method: Method = CHOSEN_METHOD,
    reps: int = DEFAULT_REPS,
    confidence: float = CONFIDENCE,
    min_seeds: int = MIN_SEEDS,
    labels: bool = True,
    fmt: Callable[[float], str] = fmt_value,
) -> dict[str, object]:
    """The interval of the mean over seeds of one ``(n_seeds, n_episodes)`` cell, or its label.

    Returns ``{"kind": "interval" | "label", "bounds", "estimate", "low", "high", "text",
    "reason", "method", "ci_over": "seeds", "n_seeds", "n_episodes"}``. ``text`` is what a report
    prints: ``"368.2 [224.7, 486]"`` or a label such as ``"all 10 seeds at 500"``. ``low`` and
    ``high`` are what is printed: the interval (``bounds`` is the method), or for a label the
    seeds' range (``bounds == "seed range"``; one point when every seed ties), which
    :func:`coverage_table` scores as the printed interval of a labelled study. ``labels=False``
    always gives the interval, for ``n_seeds >= 2``. A deterministic agent's cell is not a seed
    cell: use :func:`episode_interval`.

    >>> r = seed_interval([[500.0, 500.0]] * 10, np.random.default_rng(0))
    >>> r["kind"], r["text"]
    ('label', 'all 10 seeds at 500')
    """
    x = _cell(scores)
    if x.ndim != 2:
        raise ValueError(f"scores must be one (n_seeds, n_episodes) cell, got shape {x.shape}")
    means = seed_means(x)
    n = means.size
    out: dict[str, object] = {
        "estimate": float(means.mean()),
        "method": method,
        "ci_over": "seeds",
        "n_seeds": n,
        "n_episodes": int((~np.isnan(x)).sum()),
    }
    code = int(label_codes(means, min_seeds)) if labels else LABEL_NONE
    if code == LABEL_NONE and n < 2:
        code = LABEL_FEW_SEEDS
    if code != LABEL_NONE:
        out.update(
            kind="label",
            bounds="seed range",
            low=float(means.min()),
            high=float(means.max()),
            text=_label_text(code, means, fmt, min_seeds),
            reason=LABEL_REASON[code],
        )
        return out
    est, low, high = interval_bounds(x, method, rng, reps, confidence)
    out.update(
        kind="interval",
        bounds=method,
        low=float(low),
        high=float(high),
        text=f"{fmt(float(est))} [{fmt(float(low))}, {fmt(float(high))}]",
        reason=f"{confidence:.0%} {METHOD_TEXT[method]}, {n} seeds",
    )
    return out


def episode_interval(
    episodes: npt.ArrayLike,
    confidence: float = CONFIDENCE,
    fmt: Callable[[float], str] = fmt_value,
) -> dict[str, object]:
    """A deterministic agent's interval: a t-interval over the episodes of its one design.

    ``episodes``: ``(n_episodes,)``, or ``(n_copies, n_episodes)`` rows that must be identical
    (copies of one design trained under different seeds; DESIGN decision 9). Its uncertainty is
    over the evaluation episodes only, and the result says so (``ci_over == "episodes"``). All
    episodes equal gives a label.

    >>> episode_interval([500.0] * 100)["text"]
    'all 100 episodes at 500 (one design)'
    """
    x = np.asarray(episodes, dtype=float)
    if x.ndim == 2:
        if not np.array_equal(x, x[:1].repeat(x.shape[0], axis=0), equal_nan=True):
            raise ValueError(
                "episodes: a deterministic agent's rows must be identical copies of one design, "
                f"got {x.shape[0]} rows that differ"
            )
        x = x[0]
    if x.ndim != 1:
        raise ValueError(f"episodes must be (n_episodes,) or (n_copies, n_episodes), got {x.shape}")
    x = x[~np.isnan(x)]
    if x.size < 2:
        raise ValueError(f"episodes: an interval over episodes needs at least 2, got {x.size}")
    out: dict[str, object] = {
        "estimate": float(x.mean()),
        "method": "t",
        "ci_over": "episodes",
        "n_seeds": 1,
        "n_episodes": int(x.size),
    }
    if np.all(x == x[0]):
        out.update(
            kind="label",
            bounds="episode range",
            low=float(x[0]),
            high=float(x[0]),
            text=f"all {x.size} episodes at {fmt(float(x[0]))} (one design)",
            reason="a deterministic agent whose episodes are all equal",
        )
        return out
    est, low, high = _t_bounds(x, confidence)
    out.update(
        kind="interval",
        bounds="t",
        low=float(low),
        high=float(high),
        text=f"{fmt(float(est))} [{fmt(float(low))}, {fmt(float(high))}] over episodes",
        reason=f"{confidence:.0%} t-interval over {x.size} episodes of one deterministic design",
    )
    return out


def success_rate_interval(
    successes: npt.ArrayLike,
    rng: np.random.Generator,
    deterministic: bool = False,
    method: Method = CHOSEN_METHOD,
    confidence: float = CONFIDENCE,
    min_seeds: int = MIN_SEEDS,
    labels: bool = True,
) -> dict[str, object]:
    """Success-rate interval that respects seeds: per-seed rates combined, never pooled episodes.

    ``successes``: ``(n_seeds, n_episodes)`` of 0/1 (NaN-padded). Each seed's rate is one
    replicate (a cluster-level analysis: a seed that fails counts once, however many episodes it
    has); the estimate is their mean, and the interval is ``method``'s on them (by default the
    one chosen for returns, the t-interval) clipped to [0, 1], or a label by the rules of
    :func:`seed_interval`. A deterministic agent (one design, identical rows) gets Wilson's
    interval over its episodes, which are independent given the design, labelled so.
    """
    x = _cell(successes, "successes")
    valid = x[~np.isnan(x)]
    if not np.isin(valid, [0.0, 1.0]).all():
        raise ValueError("successes must be 0 or 1 (NaN for missing episodes)")
    if deterministic:
        row = episode_interval(x, confidence, fmt_percent)  # checks: one design
        n = int(row["n_episodes"])
        k = round(float(row["estimate"]) * n)
        low, high = stats.wilson_interval(k, n, confidence)
        rate = k / n
        row.update(
            kind="interval",
            bounds="wilson",
            method="wilson",
            low=low,
            high=high,
            text=f"{fmt_percent(rate)} [{fmt_percent(low)}, {fmt_percent(high)}] over episodes",
            reason=f"{confidence:.0%} Wilson interval over {n} episodes of one design",
        )
        return row
    res = seed_interval(
        x, rng, method, confidence=confidence, min_seeds=min_seeds, labels=labels, fmt=fmt_percent
    )
    if res["kind"] == "interval":
        low, high = max(0.0, float(res["low"])), min(1.0, float(res["high"]))
        res.update(
            low=low,
            high=high,
            text=f"{fmt_percent(float(res['estimate']))} [{fmt_percent(low)}, {fmt_percent(high)}]",
            reason=f"{res['reason']} (per-seed success rates, clipped to [0, 1])",
        )
    return res


# --- comparisons --------------------------------------------------------------------------------


def bootstrap_p_value(replicates: npt.ArrayLike, null: float) -> float:
    """Two-sided p-value of ``statistic == null`` from bootstrap replicates.

    ``2 * min(share <= null, share >= null)``, each share counted as ``(k + 1) / (reps + 1)`` so
    that a finite number of resamples never gives 0: roughly the smallest ``alpha`` at which the
    ``1 - alpha`` percentile interval excludes ``null``.
    """
    r = np.asarray(replicates, dtype=float).ravel()
    below = (np.count_nonzero(r <= null) + 1) / (r.size + 1)
    above = (np.count_nonzero(r >= null) + 1) / (r.size + 1)
    return float(min(1.0, 2 * min(below, above)))


def _win(diff: Array) -> Array:
    """``1[d > 0] + 0.5 * 1[d == 0]``, NaN kept."""
    return np.where(np.isnan(diff), np.nan, (diff > 0) + 0.5 * (diff == 0))


def _scores_per_seed(scores: npt.ArrayLike, name: str) -> Array:
    """Seed-level scores: ``(n_seeds,)`` as given, or a ``(n_seeds, n_episodes)`` cell's means."""
    x = np.asarray(scores, dtype=float)
    if x.ndim == 1:
        if x.size == 0 or np.isnan(x).any():
            raise ValueError(f"{name}: seed-level scores must be non-empty and finite")
        return x
    return seed_means(_cell(x, name))


def run_level_improvement(
    x: npt.ArrayLike,
    y: npt.ArrayLike,
    rng: np.random.Generator,
    reps: int = DEFAULT_REPS,
    confidence: float = CONFIDENCE,
) -> dict[str, object]:
    """rliable's probability of improvement: ``P(X > Y)`` over runs, ties counting one half.

    ``x``, ``y``: seed-level scores ``(n_seeds_x,)``, ``(n_seeds_y,)``, or cells whose seed means
    are taken. The estimate is the Mann–Whitney ``U / (n_x n_y)``; the interval resamples the seeds
    of X and of Y independently (rliable's stratified bootstrap), with this Generator. The p-value
    is the two-sided Mann–Whitney test of ``P(X > Y) = 1/2`` (``scipy.stats.mannwhitneyu``: exact
    without ties at small n, else the normal approximation; 1 when every score ties).
    """
    sx, sy = _scores_per_seed(x, "x"), _scores_per_seed(y, "y")
    wins = _win(sx[:, None] - sy[None, :])
    wx = stats.resample_weights(sx.size, reps, rng)
    wy = stats.resample_weights(sy.size, reps, rng)
    replicates = np.einsum("ra,ab,rb->r", wx, wins, wy)
    low, high = _quantiles(replicates, confidence)
    if np.ptp(np.concatenate([sx, sy])) == 0:
        p = 1.0
    else:
        p = float(sps.mannwhitneyu(sx, sy, alternative="two-sided").pvalue)
    return {
        "statistic": "P(X > Y) over runs (rliable, run level)",
        "estimate": float(wins.mean()),
        "low": float(low),
        "high": float(high),
        "p_value": p,
        "p_from": "Mann-Whitney U, two-sided",
        "ci_over": "seeds",
        "n_seeds_x": int(sx.size),
        "n_seeds_y": int(sy.size),
    }


def paired_episode_improvement(
    x: npt.ArrayLike,
    y: npt.ArrayLike,
    rng: np.random.Generator,
    reps: int = DEFAULT_REPS,
    confidence: float = CONFIDENCE,
) -> dict[str, object]:
    """Today's report statistic: ``P(X > Y)`` on the same episode, over all seed pairs.

    ``x``: ``(n_seeds_x, n_episodes)``, ``y``: ``(n_seeds_y, n_episodes)``, column ``i`` being
    common-random-numbers episode ``i`` on both sides. Estimate and interval are those of
    :func:`robustlab.report.stats.probability_of_improvement` (same draws from the same
    Generator state); the p-value is :func:`bootstrap_p_value` of those replicates against 1/2.
    """
    cx, cy = _cell(x, "x"), _cell(y, "y")
    if np.isnan(cx).any() or np.isnan(cy).any():
        raise ValueError("x and y: paired episodes must be complete (no NaN)")
    wins = stats.pairwise_win_matrix(cx, cy)
    nx, ny = wins.shape
    if nx > 1 or ny > 1:
        wx = stats.resample_weights(nx, reps, rng)
        wy = stats.resample_weights(ny, reps, rng)
        replicates = np.einsum("ra,ab,rb->r", wx, wins, wy)
        over = "seeds"
    else:
        per_episode = _win(cx[0] - cy[0])
        replicates = stats.resample_weights(per_episode.size, reps, rng) @ per_episode
        over = "episodes"
    low, high = stats.percentile_interval(replicates, confidence)
    return {
        "statistic": "P(X > Y) on the same episode (paired per episode)",
        "estimate": float(wins.mean()),
        "low": float(low),
        "high": float(high),
        "p_value": bootstrap_p_value(replicates, 0.5),
        "p_from": "bootstrap, two-sided",
        "ci_over": over,
        "n_seeds_x": nx,
        "n_seeds_y": ny,
    }


def improvement_both(
    x: npt.ArrayLike,
    y: npt.ArrayLike,
    rng: np.random.Generator,
    reps: int = DEFAULT_REPS,
    confidence: float = CONFIDENCE,
) -> pd.DataFrame:
    """The run-level and the paired per-episode probability of improvement, one labelled row each.

    ``x``: ``(n_seeds_x, n_episodes)``, ``y``: ``(n_seeds_y, n_episodes)`` (paired episodes).
    Columns: ``statistic, estimate, low, high, p_value, p_from, ci_over, n_seeds_x, n_seeds_y``.
    """
    rows = [
        run_level_improvement(x, y, rng, reps, confidence),
        paired_episode_improvement(x, y, rng, reps, confidence),
    ]
    return pd.DataFrame(rows)


def deterministic_vs_learned(
    learned: npt.ArrayLike,
    deterministic: npt.ArrayLike,
    rng: np.random.Generator,
    reps: int = DEFAULT_REPS,
    confidence: float = CONFIDENCE,
) -> pd.DataFrame:
    """A learned agent against a deterministic design, hierarchical over the learned seeds.

    ``learned``: ``(n_seeds, n_episodes)`` (NaN-padded); ``deterministic``: ``(n_episodes,)``, the
    one design's returns on the same common-random-numbers episodes. Each replicate draws the
    learned seeds with replacement, then episodes within each drawn seed, keeping every episode's
    pair (learned, deterministic) together. Two rows: the mean difference (learned minus
    deterministic, p-value against 0) and ``P(learned > deterministic on the same episode)``
    (ties one half, p-value against 1/2); p-values by :func:`bootstrap_p_value`.
    """
    lx = _cell(learned, "learned")
    d = np.asarray(deterministic, dtype=float)
    if d.ndim != 1 or d.size != lx.shape[1] or np.isnan(d).any():
        raise ValueError(
            f"deterministic must be ({lx.shape[1]},) finite returns on the learned agent's "
            f"episodes, got shape {d.shape}"
        )
    diff = lx - d[None, :]
    wins = _win(diff)
    rep_diff, rep_win = _hierarchical_means([diff[None], wins[None]], reps, rng)
    rows = []
    for statistic, values, replicates, null in [
        ("mean difference (learned - deterministic)", diff, rep_diff[0], 0.0),
        ("P(learned > deterministic on the same episode)", wins, rep_win[0], 0.5),
    ]:
        low, high = _quantiles(replicates, confidence)
        rows.append(
            {
                "statistic": statistic,
                "estimate": float(np.nanmean(values, axis=1).mean()),
                "low": float(low),
                "high": float(high),
                "p_value": bootstrap_p_value(replicates, null),
                "p_from": "hierarchical bootstrap, two-sided",
                "ci_over": "learned seeds, then paired episodes",
                "n_seeds": int(lx.shape[0]),
                "n_episodes": int((~np.isnan(lx)).sum()),
            }
        )
    return pd.DataFrame(rows)


# --- multiple comparisons -----------------------------------------------------------------------


def holm_adjust(p_values: npt.ArrayLike) -> Array:
    """Holm's step-down adjusted p-values, in the input order; NaN stays NaN and is not counted.

    >>> holm_adjust([0.01, 0.04, 0.03]).round(3).tolist()
    [0.03, 0.06, 0.06]
    """
    p = np.asarray(p_values, dtype=float)
    if p.ndim != 1:
        raise ValueError(f"p_values must be one-dimensional, got shape {p.shape}")
    ok = ~np.isnan(p)
    if ((p[ok] < 0) | (p[ok] > 1)).any():
        raise ValueError("p_values must lie in [0, 1]")
    out = np.full(p.shape, np.nan)
    idx = np.flatnonzero(ok)
    order = idx[np.argsort(p[idx], kind="stable")]
    m = order.size
    stepped = np.maximum.accumulate(p[order] * (m - np.arange(m)))
    out[order] = np.minimum(stepped, 1.0)
    return out


def holm_table(
    tests: pd.DataFrame | Sequence[dict[str, object]],
    alpha: float = 0.05,
    p_column: str = "p_value",
) -> pd.DataFrame:
    """A family of tests with Holm's correction: the rows as given plus ``p_holm``,
    ``significant`` (``p_holm < alpha``), ``corrected = "holm"``, ``alpha`` and ``n_tests``.

    Each row should say how its p-value was obtained (a ``p_from`` column, as the comparison
    functions here write it).
    """
    frame = pd.DataFrame(tests).reset_index(drop=True)
    if p_column not in frame.columns:
        raise ValueError(f"tests need a {p_column!r} column, got {list(frame.columns)}")
    if not 0 < alpha < 1:
        raise ValueError(f"alpha must lie in (0, 1), got {alpha}")
    adjusted = holm_adjust(frame[p_column].to_numpy(dtype=float))
    return frame.assign(
        p_holm=adjusted,
        significant=adjusted < alpha,
        corrected="holm",
        alpha=alpha,
        n_tests=int(np.count_nonzero(~np.isnan(adjusted))),
    )
