"""The coverage study: how often each interval over seeds covers the true mean.

Three fixed populations (issue 13): (a) normal seed effects plus normal episode noise, (b) seeds
resampled from a real run's per-seed means (the lab study's REINFORCE b = 50 and b = 20), (c) a
failure mixture. :func:`coverage_table` simulates studies from them; :func:`choose_method` picks
the interval that :mod:`robustlab.report.intervals` prints (its ``CHOSEN_METHOD``, pinned by a
test). Run ``python -m robustlab.report.coverage`` for the table.
"""

from __future__ import annotations

import argparse
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from robustlab.report.intervals import (
    CONFIDENCE,
    LABEL_ALL_EQUAL,
    LABEL_NONE,
    METHOD_TEXT,
    METHODS,
    MIN_COVERAGE,
    MIN_SEEDS,
    Array,
    Method,
    fmt_value,
    interval_bounds,
    label_codes,
)


@dataclass(frozen=True)
class NormalPopulation:
    """Population (a): normal seed effects plus normal episode noise (returns, unclipped)."""

    name: str = "a"
    mean: float = 250.0
    """True mean return over seeds and episodes."""
    seed_sd: float = 50.0
    """Standard deviation of a seed's mean return around ``mean``."""
    episode_sd: float = 100.0
    """Standard deviation of an episode's return around its seed's mean."""

    @property
    def true_mean(self) -> float:
        return self.mean

    @property
    def description(self) -> str:
        return (
            f"normal seed effects (sd {fmt_value(self.seed_sd)}) plus normal episode noise "
            f"(sd {fmt_value(self.episode_sd)}) around {fmt_value(self.mean)}"
        )

    def draw(self, rng: np.random.Generator, studies: int, seeds: int, episodes: int) -> Array:
        """``(studies, seeds, episodes)`` returns."""
        effect = rng.normal(self.mean, self.seed_sd, size=(studies, seeds, 1))
        return effect + rng.normal(0.0, self.episode_sd, size=(studies, seeds, episodes))


@dataclass(frozen=True)
class EmpiricalPopulation:
    """Population (b): seeds drawn from a real run's seeds, each with its mean and episode spread.

    A simulated seed is one of the real seeds, chosen uniformly with replacement; its episodes are
    normal around that seed's mean with that seed's episode standard deviation (unclipped, so the
    true mean is exactly the mean of the real seed means). A seed whose episodes all tied (every
    episode at 500) keeps that: its episodes are exactly its mean.
    """

    name: str
    seed_means: tuple[float, ...]
    """Each real seed's mean return over its test episodes."""
    episode_sds: tuple[float, ...]
    """Each real seed's standard deviation of the return over its test episodes (ddof = 0)."""
    source: str
    """Where the per-seed numbers come from."""

    def __post_init__(self) -> None:
        if len(self.seed_means) != len(self.episode_sds) or not self.seed_means:
            raise ValueError(
                f"population {self.name!r}: seed_means and episode_sds need the same, non-zero "
                f"length, got {len(self.seed_means)} and {len(self.episode_sds)}"
            )

    @property
    def true_mean(self) -> float:
        return float(np.mean(self.seed_means))

    @property
    def description(self) -> str:
        means = ", ".join(fmt_value(m) for m in self.seed_means)
        return f"seeds resampled from {self.source} (seed means {means})"

    def draw(self, rng: np.random.Generator, studies: int, seeds: int, episodes: int) -> Array:
        """``(studies, seeds, episodes)`` returns."""
        which = rng.integers(0, len(self.seed_means), size=(studies, seeds))
        means = np.asarray(self.seed_means)[which][..., None]
        sds = np.asarray(self.episode_sds)[which][..., None]
        return means + sds * rng.standard_normal(size=(studies, seeds, episodes))


@dataclass(frozen=True)
class FailureMixture:
    """Population (c): a share of seeds fails, the rest reach the ceiling on every episode."""

    name: str = "c"
    fail_share: float = 0.1
    """Probability that a seed fails to learn."""
    ceiling: float = 500.0
    """Every episode of a seed that learned returns this (the cart-pole's 500 steps)."""
    fail_mean: float = 60.0
    """Mean return of a failed seed's episodes, over failed seeds."""
    fail_seed_sd: float = 10.0
    """Standard deviation of a failed seed's mean return."""
    fail_episode_sd: float = 20.0
    """Standard deviation of a failed seed's episode returns around its mean."""

    @property
    def true_mean(self) -> float:
        return (1 - self.fail_share) * self.ceiling + self.fail_share * self.fail_mean

    @property
    def description(self) -> str:
        return (
            f"{self.fail_share:.0%} of seeds fail (mean {fmt_value(self.fail_mean)}), the rest "
            f"reach {fmt_value(self.ceiling)} on every episode"
        )

    def draw(self, rng: np.random.Generator, studies: int, seeds: int, episodes: int) -> Array:
        """``(studies, seeds, episodes)`` returns."""
        failed = rng.random(size=(studies, seeds, 1)) < self.fail_share
        level = rng.normal(self.fail_mean, self.fail_seed_sd, size=(studies, seeds, 1))
        noise = rng.normal(0.0, self.fail_episode_sd, size=(studies, seeds, episodes))
        return np.where(failed, level + noise, self.ceiling)


Population = NormalPopulation | EmpiricalPopulation | FailureMixture

LAB_SOURCE = "studies/lab_reproduction.toml"
"""The study whose REINFORCE seeds population (b) resamples."""
LAB_SEEDS: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "reinforce-b50": (
        (477.6, 500.0, 409.97, 461.1, 411.23, 221.46, 500.0, 500.0, 500.0, 377.35),
        (80.0953, 0.0, 49.3057, 49.8196, 93.2923, 35.4853, 0.0, 0.0, 0.0, 98.8848),
    ),
    "reinforce-b20": (
        (213.92, 383.12, 145.26, 181.09, 500.0, 61.28, 492.8, 215.65, 379.9, 113.95),
        (21.9229, 53.1233, 46.4081, 29.116, 0.0, 11.8491, 50.9543, 26.2299, 72.7034, 17.0501),
    ),
}
"""Per-seed test means and return standard deviations (ddof 0) of the lab study's REINFORCE
b = 50 and b = 20, training seeds 0-9 in order, 100 test episodes each (mean action).

From the 2026-12-24 run of ``studies/lab_reproduction.toml`` (its nominal episodes in
``runs/lab_reproduction/episodes.parquet``). The means are the per-seed ``nominal_return`` of the
shipped ``reports/lab_reproduction/tables/competence.csv``, which a test checks; the standard
deviations are not in a shipped table.
"""


def default_populations() -> dict[str, Population]:
    """The three fixed populations of issue 13: (a), (b) at b = 50 and b = 20, and (c)."""
    out: dict[str, Population] = {"a": NormalPopulation()}
    for agent, (means, sds) in LAB_SEEDS.items():
        name = "b" + agent.removeprefix("reinforce-b")
        out[name] = EmpiricalPopulation(name, means, sds, f"{agent} in {LAB_SOURCE}")
    out["c"] = FailureMixture()
    return out


def _rng(seed: int, *key: object) -> np.random.Generator:
    """A Generator for one row of the study, independent of the others and of their order."""
    return np.random.default_rng([seed, zlib.crc32(repr(key).encode())])


def _bounds_in_chunks(
    studies: Array, method: Method, rng: np.random.Generator, reps: int, confidence: float
) -> tuple[Array, Array]:
    """``interval_bounds`` over ``(n_studies, S, E)`` in chunks that keep memory bounded."""
    n_studies, n_seeds, n_eps = studies.shape
    per_study = reps * n_seeds * (n_eps if method == "hierarchical" else 1)
    chunk = n_studies if method == "t" else max(1, 4_000_000 // per_study)
    lows, highs = [], []
    for start in range(0, n_studies, chunk):
        _, low, high = interval_bounds(
            studies[start : start + chunk], method, rng, reps, confidence
        )
        lows.append(low)
        highs.append(high)
    return np.concatenate(lows), np.concatenate(highs)


def coverage_table(
    populations: dict[str, Population] | None = None,
    seeds: Sequence[int] = (3, 5, 10),
    n_studies: int = 4000,
    n_episodes: int = 20,
    reps: int = 1000,
    seed: int = 0,
    methods: Sequence[Method] = METHODS,
    confidence: float = CONFIDENCE,
    min_seeds: int = MIN_SEEDS,
) -> pd.DataFrame:
    """How often each interval covers the true mean: method x population x number of seeds.

    For every population and seed count, ``n_studies`` studies of ``(seeds, n_episodes)`` are
    drawn at once, and every method's interval is computed on the same studies. The row
    ``method == "range"`` is the seed range ``[min, max]`` of the seed means, what a labelled
    cell prints (:func:`seed_interval`). Columns: ``population, n_seeds, method, coverage``
    (the method's interval in every study), ``mean_width``, ``labelled`` (share of studies
    :func:`label_codes` replaces by a label), ``coverage_printed`` (coverage of what a report
    prints, over ALL studies: the method's interval where it is kept, the seed range where a
    label replaces it), ``coverage_kept`` (the interval's coverage over the studies that keep
    it; NaN if none), ``all_equal`` (share whose seeds all tie), ``true_mean, n_studies,
    n_episodes, reps``.
    """
    populations = default_populations() if populations is None else populations
    rows = []
    for name, population in populations.items():
        for n in seeds:
            studies = population.draw(_rng(seed, "draw", name, n), n_studies, n, n_episodes)
            means = studies.mean(axis=-1)
            codes = label_codes(means, min_seeds)
            bounds = {"range": (means.min(axis=-1), means.max(axis=-1))}
            for method in methods:
                rng = _rng(seed, "method", name, n, method)
                bounds[method] = _bounds_in_chunks(studies, method, rng, reps, confidence)
            mu = population.true_mean
            kept = codes == LABEL_NONE
            range_low, range_high = bounds["range"]
            for method, (low, high) in bounds.items():
                covered = (low <= mu) & (mu <= high)
                printed = np.where(
                    kept, covered, (range_low <= mu) & (mu <= range_high)
                )  # what a report prints: the interval, or the seed range of a label
                rows.append(
                    {
                        "population": name,
                        "n_seeds": n,
                        "method": method,
                        "coverage": float(covered.mean()),
                        "mean_width": float((high - low).mean()),
                        "labelled": float((~kept).mean()),
                        "coverage_printed": float(printed.mean()),
                        "coverage_kept": float(covered[kept].mean()) if kept.any() else np.nan,
                        "all_equal": float((codes == LABEL_ALL_EQUAL).mean()),
                        "true_mean": mu,
                        "n_studies": n_studies,
                        "n_episodes": n_episodes,
                        "reps": reps,
                    }
                )
    return pd.DataFrame(rows)


def choose_method(
    table: pd.DataFrame,
    populations: Sequence[str] | None = None,
    min_coverage: float = MIN_COVERAGE,
    at_seeds: int = 10,
    min_seeds: int = MIN_SEEDS,
    confidence: float = CONFIDENCE,
) -> Method:
    """The interval over seeds that keeps its promise best, from a :func:`coverage_table`.

    The promise is what a report prints: an interval wherever :func:`label_codes` leaves one and
    the seed range where a label replaces it, so coverage is judged over every study on what is
    printed (``coverage_printed``; the labels depend on the seed means only, so every method is
    judged on the same studies and the same ranges). A method qualifies when it
    covers the true mean in at least ``min_coverage`` of them for every population in
    ``populations`` (default: all but the failure mixture ``"c"``) at ``at_seeds`` seeds. Of
    those, the one whose worst coverage over those populations at every seed count where
    intervals are printed (``>= min_seeds``) is highest wins; coverage above ``confidence`` earns
    nothing, and ties (to 0.001) go to the narrower.
    """
    t = table[table["method"].isin(METHODS) & (table["n_seeds"] >= min_seeds)]
    if populations is None:
        populations = [p for p in t["population"].unique() if p != "c"]
    names = list(populations)
    t = t[t["population"].isin(names)]
    at = t[t["n_seeds"] == at_seeds]
    if at.empty:
        raise ValueError(f"coverage table has no rows for {names} at {at_seeds} seeds")
    passing = at.groupby("method")["coverage_printed"].min()
    passing = passing[passing >= min_coverage].index
    if passing.empty:
        worst = at.groupby("method")["coverage_printed"].min().round(3).to_dict()
        raise ValueError(
            f"no method covers {min_coverage:.0%} for {names} at {at_seeds} seeds; "
            f"worst coverage: {worst}"
        )
    t = t[t["method"].isin(passing)]
    score = t.groupby("method")["coverage_printed"].min().clip(upper=confidence).round(3)
    relative = t["mean_width"] / t.groupby(["population", "n_seeds"])["mean_width"].transform("min")
    width = relative.groupby(t["method"]).mean()
    ranked = pd.DataFrame({"score": score, "width": width}).sort_values(
        ["score", "width"], ascending=[False, True]
    )
    return str(ranked.index[0])  # type: ignore[return-value]


def format_coverage(table: pd.DataFrame) -> str:
    """The coverage table as text: method x population rows, one column block per seed count.

    ``interval``: the method's interval over every study; ``printed``: what a report prints
    (the interval, or the seed range of a labelled study) over every study; ``labelled``: the
    share of studies given a label (and the seed range) instead.
    """
    blocks = []
    for column, title in [
        ("coverage", "interval"),
        ("coverage_printed", "printed"),
        ("labelled", "labelled"),
    ]:
        wide = table.pivot_table(
            index=["population", "method"],
            columns="n_seeds",
            values=column,
            sort=False,
            dropna=False,
        )
        wide.columns = [f"{title} n={n}" for n in wide.columns]
        blocks.append(wide)
    return blocks[0].join(blocks[1:]).round(3).to_string(na_rep="-")


def main(argv: Sequence[str] | None = None) -> None:
    """Print the coverage table and the method it chooses."""
    parser = argparse.ArgumentParser(
        prog="python -m robustlab.report.coverage", description=main.__doc__
    )
    parser.add_argument("--studies", type=int, default=4000, help="simulated studies per row")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per seed")
    parser.add_argument("--reps", type=int, default=1000, help="bootstrap resamples")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulation")
    args = parser.parse_args(argv)
    table = coverage_table(
        n_studies=args.studies, n_episodes=args.episodes, reps=args.reps, seed=args.seed
    )
    for name, population in default_populations().items():
        print(f"({name}) {population.description}; true mean {population.true_mean:.4g}")
    print(format_coverage(table))
    try:
        chosen = choose_method(table)
    except ValueError as err:  # a small simulation can leave every method short
        print(f"chosen: none ({err}; {args.studies} studies per row: try more --studies)")
        return
    print(f"chosen: {chosen} ({METHOD_TEXT[chosen]})")


if __name__ == "__main__":
    main()
