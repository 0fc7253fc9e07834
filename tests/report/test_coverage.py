"""The coverage study: populations, the coverage table and the method it chooses."""

from __future__ import annotations

import doctest
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from robustlab.report import coverage as cov
from robustlab.report.intervals import CHOSEN_METHOD, MIN_COVERAGE, MIN_SEEDS

LAB_TABLES = Path(__file__).parents[2] / "reports" / "lab_reproduction" / "tables"


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


# --- populations ---------------------------------------------------------------------------------


@pytest.mark.parametrize("population", list(cov.default_populations().values()), ids=str)
def test_each_population_has_the_mean_it_claims(population):
    draws = population.draw(rng(13), 4000, 10, 20)
    assert draws.shape == (4000, 10, 20)
    se = draws.mean(axis=-1).std() / np.sqrt(draws.shape[0] * draws.shape[1])
    assert draws.mean() == pytest.approx(population.true_mean, abs=5 * se + 1e-9)


def test_the_failure_mixture_reaches_500_or_fails():
    pop = cov.FailureMixture()
    draws = pop.draw(rng(14), 2000, 10, 5)
    at_ceiling = (draws == 500.0).all(axis=-1)
    assert at_ceiling.mean() == pytest.approx(0.9, abs=0.01)
    assert pop.true_mean == pytest.approx(0.9 * 500 + 0.1 * 60)


def test_the_lab_populations_are_the_lab_studys_seeds():
    # the per-seed means are the shipped study's, seed by seed, and their mean is its mean
    competence = pd.read_csv(LAB_TABLES / "competence.csv")
    reproduction = pd.read_csv(LAB_TABLES / "reproduction.csv").set_index("agent")
    assert set(cov.LAB_SEEDS) == {"reinforce-b50", "reinforce-b20"}
    for agent, (means, sds) in cov.LAB_SEEDS.items():
        shipped = competence[competence["agent"] == agent].sort_values("train_seed")
        assert shipped["train_seed"].tolist() == list(range(10))
        assert (shipped["n_episodes"] == 100).all()
        assert means == pytest.approx(shipped["nominal_return"].tolist(), abs=0.005)
        assert np.mean(means) == pytest.approx(reproduction.loc[agent, "mean"], abs=0.005)
        # a seed has no episode spread exactly where every episode reached the 500 steps
        assert [sd == 0 for sd in sds] == [m == 500.0 for m in means]


def test_empirical_population_checks_its_lengths():
    with pytest.raises(ValueError) as err:
        cov.EmpiricalPopulation("bad", (1.0, 2.0), (1.0,), "nowhere")
    assert str(err.value) == (
        "population 'bad': seed_means and episode_sds need the same, non-zero length, got 2 and 1"
    )


# --- the coverage study --------------------------------------------------------------------------


def check_coverage(table: pd.DataFrame) -> None:
    """What the issue asks of the chosen method, and what the labels are for."""
    assert (table["n_studies"] >= 4000).all()
    chosen = table[table["method"] == CHOSEN_METHOD].set_index(["population", "n_seeds"])
    # what a report prints, over EVERY study (the interval, or the seed range where a label
    # replaces it), keeps 93% at 10 seeds for (a) and both lab populations
    for population in ("a", "b50", "b20"):
        assert chosen.loc[(population, 10), "coverage_printed"] >= MIN_COVERAGE, population
    # b = 50 has four of its ten seeds at exactly 500, so in about 37% of its 10-seed studies
    # half the seeds or more tie at the ceiling; there the t-interval alone undercovers (about
    # 89% over all studies), and the labelled studies print the seed range instead, which covers
    assert chosen.loc[("b50", 10), "labelled"] > 0.3
    assert chosen.loc[("b50", 10), "coverage"] < MIN_COVERAGE
    # b = 20 has one seed at 500: a study ties at the ceiling only where half its draws are it
    assert chosen.loc[("b20", 10), "labelled"] < 0.01
    a = chosen.loc[("a", 10)]  # nothing labelled there: printed is the interval
    assert a["labelled"] == 0 and a["coverage"] == a["coverage_printed"] >= MIN_COVERAGE
    # (c): no interval knows about failures a study did not see (coverage about 1 - 0.9^n);
    # the labels take over
    c = table[table["population"] == "c"].set_index(["method", "n_seeds"])
    for n, bound in [(3, 0.30), (5, 0.45), (10, 0.70)]:
        assert c.loc[(CHOSEN_METHOD, n), "coverage"] < bound
    assert c.loc[(CHOSEN_METHOD, 10), "labelled"] > 0.99
    # today's percentile bootstrap at 3 seeds: about 75%, as REVIEW finding 10 says
    pct = table[table["method"] == "percentile"].set_index(["population", "n_seeds"])
    assert pct.loc[("a", 3), "coverage"] < 0.8
    assert pct.loc[("a", 10), "coverage"] < MIN_COVERAGE
    # normal seed effects never look like a failure mixture
    normal = table[(table["population"] == "a") & (table["n_seeds"] >= MIN_SEEDS)]
    assert (normal["labelled"] == 0).all()


def test_coverage_of_the_chosen_interval(capsys):
    # the bootstrap with 500 resamples keeps this fast; `python -m robustlab.report.coverage`
    # and the slow variant run every method with 1000
    table = cov.coverage_table(methods=("t", "percentile"), n_studies=4000, reps=500)
    with capsys.disabled():
        print("\ncoverage over 4000 studies per row (hierarchical: the slow variant)")
        print(cov.format_coverage(table))
    check_coverage(table)


@pytest.mark.slow
def test_coverage_study_chooses_the_pinned_method(capsys):
    table = cov.coverage_table(n_studies=4000, reps=1000)
    with capsys.disabled():
        print("\ncoverage over 4000 studies per row, every method")
        print(cov.format_coverage(table))
    check_coverage(table)
    assert cov.choose_method(table) == CHOSEN_METHOD


def test_coverage_table_is_reproducible_and_rows_are_independent():
    pops = {"a": cov.NormalPopulation()}
    a = cov.coverage_table(pops, seeds=(5,), n_studies=300, reps=200, methods=("t", "percentile"))
    b = cov.coverage_table(pops, seeds=(5,), n_studies=300, reps=200, methods=("percentile",))
    pd.testing.assert_frame_equal(
        a,
        cov.coverage_table(pops, seeds=(5,), n_studies=300, reps=200, methods=("t", "percentile")),
    )
    shared = a[a["method"].isin(["range", "percentile"])].reset_index(drop=True)
    pd.testing.assert_frame_equal(shared, b.reset_index(drop=True))


def synthetic_table(coverage: dict[str, dict[int, float]], width: dict[str, float]) -> pd.DataFrame:
    rows = [
        {"population": p, "n_seeds": n, "method": m, "coverage_printed": c, "mean_width": width[m]}
        for m, by_n in coverage.items()
        for p in ("a", "b50", "c")
        for n, c in by_n.items()
    ]
    return pd.DataFrame(rows)


def test_choose_method_prefers_coverage_where_intervals_are_printed():
    table = synthetic_table(
        {
            "t": {5: 0.93, 10: 0.95},
            "hierarchical": {5: 0.88, 10: 0.935},
            "percentile": {5: 0.85, 10: 0.91},
        },
        {"t": 2.0, "hierarchical": 1.5, "percentile": 1.0},
    )
    assert cov.choose_method(table) == "t"
    over = table["method"] == "hierarchical"
    table.loc[over, "coverage_printed"] = 0.96  # over-coverage earns nothing
    assert cov.choose_method(table) == "hierarchical"  # same capped score as t, and narrower
    table["coverage_printed"] = 0.5
    with pytest.raises(ValueError) as err:
        cov.choose_method(table)
    assert str(err.value).startswith("no method covers 93% for ['a', 'b50'] at 10 seeds;")


def test_module_main_prints_the_table(capsys):
    cov.main(["--studies", "200", "--episodes", "5", "--reps", "100"])
    out = capsys.readouterr().out
    assert "(a) normal seed effects" in out and "(c) 10% of seeds fail" in out
    assert "printed n=10" in out and out.strip().splitlines()[-1].startswith("chosen: ")


def test_docstring_examples_hold():
    assert doctest.testmod(cov, optionflags=doctest.ELLIPSIS).failed == 0
