"""Intervals over seeds, labels, success rates, comparisons and Holm."""

from __future__ import annotations

import doctest
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from robustlab.report import intervals as iv
from robustlab.report import stats

NOMINAL_CSV = Path(__file__).parents[2] / "reports" / "lab_reproduction" / "tables" / "nominal.csv"


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def normal_cell(n_seeds: int = 10, n_eps: int = 30, seed: int = 0) -> np.ndarray:
    g = rng(seed)
    return 300 + g.normal(0, 40, size=(n_seeds, 1)) + g.normal(0, 60, size=(n_seeds, n_eps))


# --- cells ---------------------------------------------------------------------------------------


def test_seed_means_skip_missing_episodes():
    x = np.array([[1.0, 3.0, np.nan], [2.0, 4.0, 6.0]])
    np.testing.assert_allclose(iv.seed_means(x), [2.0, 4.0])
    np.testing.assert_allclose(iv.seed_means(np.stack([x, x + 1])), [[2.0, 4.0], [3.0, 5.0]])


@pytest.mark.parametrize(
    ("scores", "message"),
    [
        ([1.0, 2.0], "scores must be a (n_seeds, n_episodes) matrix, got shape (2,)"),
        (np.zeros((2, 0)), "scores needs at least one seed and one episode, got shape (2, 0)"),
        ([[1.0, 2.0], [np.nan, np.nan]], "scores: seed rows [1] have no episodes (all NaN)"),
    ],
)
def test_bad_cells_are_refused_with_the_reason(scores, message):
    with pytest.raises(ValueError) as err:
        iv.seed_means(scores)
    assert str(err.value) == message


# --- the candidate intervals ---------------------------------------------------------------------


def test_t_interval_is_students_on_the_seed_means():
    x = normal_cell()
    res = iv.seed_interval(x, rng(), "t", labels=False)
    m = x.mean(axis=1)
    low, high = sps.t.interval(0.95, m.size - 1, loc=m.mean(), scale=sps.sem(m))
    assert res["kind"] == "interval" and res["ci_over"] == "seeds"
    assert (res["low"], res["high"]) == (pytest.approx(low), pytest.approx(high))
    assert res["estimate"] == pytest.approx(m.mean())
    assert res["reason"] == "95% t-interval on seed means, 10 seeds"


def test_percentile_method_is_todays_report_bootstrap():
    x = normal_cell(n_seeds=7)
    ours = iv.seed_interval(x, rng(11), "percentile", reps=3000, labels=False)
    today = stats.bootstrap_ci(x, reps=3000, rng=rng(11))
    assert ours["low"] == pytest.approx(today["low"])
    assert ours["high"] == pytest.approx(today["high"])


def test_hierarchical_bootstrap_adds_the_episode_noise_of_each_seed():
    # identical seed means: resampling seeds alone sees no spread; resampling episodes does
    base = rng(1).normal(0, 10, size=50)
    x = np.stack([base, base[::-1]] * 3)
    rep = iv.hierarchical_replicates(x, 4000, rng(2))
    assert np.ptp(iv.percentile_replicates(x, 500, rng(2))) == pytest.approx(0.0, abs=1e-9)
    # each of 6 drawn seeds averages 50 episode draws: variance sigma^2 / (6 * 50)
    assert rep.std() == pytest.approx(base.std() / np.sqrt(300), rel=0.1)
    assert rep.mean() == pytest.approx(base.mean(), abs=0.3)


def test_hierarchical_bootstrap_never_draws_a_missing_episode():
    x = np.array([[1.0, 2.0, np.nan, np.nan], [3.0, 4.0, 5.0, 6.0], [7.0, np.nan, np.nan, np.nan]])
    rep = iv.hierarchical_replicates(x, 3000, rng(3))
    assert np.isfinite(rep).all()
    assert rep.mean() == pytest.approx((1.5 + 4.5 + 7.0) / 3, abs=0.1)
    assert rep.min() >= 1.0 and rep.max() <= 7.0


def test_batched_bounds_match_one_cell_at_a_time():
    cells = np.stack([normal_cell(seed=s) for s in range(3)])
    est, low, high = iv.interval_bounds(cells, "t", rng())
    for i, cell in enumerate(cells):
        one = iv.seed_interval(cell, rng(), "t", labels=False)
        assert (est[i], low[i], high[i]) == pytest.approx(
            (one["estimate"], one["low"], one["high"])
        )


def test_an_interval_over_seeds_needs_two_seeds_and_a_known_method():
    with pytest.raises(ValueError, match="needs at least 2 seeds, got 1"):
        iv.interval_bounds(np.ones((1, 5)), "t", rng())
    with pytest.raises(ValueError) as err:
        iv.interval_bounds(normal_cell(), "bca", rng())  # type: ignore[arg-type]
    assert str(err.value) == "method must be one of ['t', 'hierarchical', 'percentile'], got 'bca'"


# --- labels --------------------------------------------------------------------------------------


def test_all_equal_seeds_get_a_label_not_a_zero_width_interval():
    res = iv.seed_interval(np.full((10, 100), 500.0), rng())
    assert res["kind"] == "label"
    assert res["text"] == "all 10 seeds at 500"
    assert res["reason"] == (
        "every seed has the same mean: there is no spread to make an interval of"
    )
    assert res["low"] == res["high"] == res["estimate"] == 500.0  # the range is one point
    assert res["bounds"] == "seed range"


def test_below_five_seeds_the_seed_range_is_printed():
    x = np.array([[225.0, 225.0], [486.0, 486.0], [300.5, 300.5]])
    res = iv.seed_interval(x, rng())
    assert res["kind"] == "label"
    assert res["text"] == "below 5 seeds: the seed range [225, 486] (3 seeds)"
    assert res["reason"] == "fewer seeds than an interval over seeds needs to keep its coverage"
    assert (res["low"], res["high"], res["bounds"]) == (225.0, 486.0, "seed range")
    assert iv.seed_interval(x, rng(), labels=False)["kind"] == "interval"


def test_a_failure_mixture_is_described_not_given_an_interval():
    x = np.full((10, 4), 500.0)
    x[3] = [40.0, 50.0, 60.0, 42.8]
    res = iv.seed_interval(x, rng())
    assert res["text"] == "9 of 10 seeds at 500, the other one at 48.2: the seed range [48.2, 500]"
    assert res["reason"].startswith("a failure mixture: most seeds tie at one value")
    # a tie-heavy cell prints the seeds' range as its interval, and says that is what it is
    assert (res["low"], res["high"], res["bounds"]) == (48.2, 500.0, "seed range")
    x[7] = 200.0
    assert iv.seed_interval(x, rng())["text"] == (
        "8 of 10 seeds at 500, the other 2 in [48.2, 200]: the seed range [48.2, 500]"
    )


def test_continuous_seeds_keep_their_interval():
    res = iv.seed_interval(normal_cell(), rng())
    assert res["kind"] == "interval" and res["method"] == res["bounds"] == iv.CHOSEN_METHOD
    assert res["text"] == f"{iv.fmt_value(res['estimate'])} [{iv.fmt_value(res['low'])}, " + (
        f"{iv.fmt_value(res['high'])}]"
    )


def test_label_codes_batched_agree_with_the_rules():
    means = np.array(
        [
            [1.0, 2.0, 3.0, 4.0, 5.0],  # an interval
            [5.0, 5.0, 5.0, 5.0, 5.0],  # all equal
            [5.0, 5.0, 5.0, 1.0, 2.0],  # mixture
            [5.0, 5.0, 1.0, 2.0, 3.0],  # two ties of five: not a mixture
        ]
    )
    codes = iv.label_codes(means)
    assert codes.tolist() == [iv.LABEL_NONE, iv.LABEL_ALL_EQUAL, iv.LABEL_MIXTURE, iv.LABEL_NONE]
    assert iv.label_codes(means[:, :3]).tolist() == [
        iv.LABEL_FEW_SEEDS,
        iv.LABEL_ALL_EQUAL,
        iv.LABEL_ALL_EQUAL,
        iv.LABEL_FEW_SEEDS,
    ]


def test_numbers_print_as_a_report_prints_them():
    assert [iv.fmt_value(v) for v in (500.0, 368.25, 48.23, 1234.5, 0.0452)] == [
        "500",
        "368.2",
        "48.23",
        "1234",
        "0.0452",
    ]


# --- a deterministic agent -----------------------------------------------------------------------


def test_a_deterministic_agent_gets_an_interval_over_episodes():
    eps = rng(4).normal(200, 30, size=100)
    res = iv.episode_interval(np.stack([eps, eps, eps]))  # three copies of one design
    low, high = sps.t.interval(0.95, 99, loc=eps.mean(), scale=sps.sem(eps))
    assert res["ci_over"] == "episodes" and res["n_seeds"] == 1 and res["n_episodes"] == 100
    assert (res["low"], res["high"]) == (pytest.approx(low), pytest.approx(high))
    assert res["text"].endswith("over episodes")
    assert res["reason"] == "95% t-interval over 100 episodes of one deterministic design"


def test_a_deterministic_agent_with_equal_episodes_gets_a_label():
    res = iv.episode_interval([500.0] * 100)
    assert res["kind"] == "label" and res["text"] == "all 100 episodes at 500 (one design)"


def test_copies_of_a_deterministic_design_must_be_identical():
    with pytest.raises(ValueError) as err:
        iv.episode_interval([[1.0, 2.0], [1.0, 3.0]])
    assert str(err.value) == (
        "episodes: a deterministic agent's rows must be identical copies of one design, "
        "got 2 rows that differ"
    )
    with pytest.raises(ValueError, match="needs at least 2, got 1"):
        iv.episode_interval([3.0])


# --- success rates -------------------------------------------------------------------------------


def test_success_rates_over_seeds_100_100_0_are_wide_not_pooled():
    # REVIEW finding 10: PPO at 4 steps, seeds {100, 100, 0}%, pooled Wilson 67% [61, 72]
    succ = np.stack([np.ones(100), np.ones(100), np.zeros(100)])
    pooled_low, pooled_high = stats.wilson_interval(200, 300)
    assert pooled_high - pooled_low < 0.12
    res = iv.success_rate_interval(succ, rng())
    assert res["kind"] == "label"
    assert res["text"] == "below 5 seeds: the seed range [0%, 100%] (3 seeds)"
    raw = iv.success_rate_interval(succ, rng(), labels=False)
    assert raw["estimate"] == pytest.approx(2 / 3)
    assert (raw["low"], raw["high"]) == (0.0, 1.0)  # t on {1, 1, 0}: [-0.77, 2.1], clipped
    assert raw["text"] == "67% [0%, 100%]"


def test_success_rates_combine_per_seed_rates_at_ten_seeds():
    g = rng(5)
    rates = np.array([1.0, 0.9, 0.95, 0.2, 1.0, 0.85, 0.6, 0.99, 0.7, 0.3])
    succ = (g.random(size=(10, 200)) < rates[:, None]).astype(float)
    res = iv.success_rate_interval(succ, rng())
    per_seed = succ.mean(axis=1)
    low, high = sps.t.interval(0.95, 9, loc=per_seed.mean(), scale=sps.sem(per_seed))
    assert (res["low"], res["high"]) == (pytest.approx(low), pytest.approx(min(high, 1.0)))
    pooled_low, pooled_high = stats.wilson_interval(succ.sum(), succ.size)
    assert res["high"] - res["low"] > 3 * (pooled_high - pooled_low)


def test_a_deterministic_agents_success_rate_is_wilson_over_episodes():
    succ = np.r_[np.ones(80), np.zeros(20)][None, :]
    res = iv.success_rate_interval(succ, rng(), deterministic=True)
    low, high = stats.wilson_interval(80, 100)
    assert res["ci_over"] == "episodes" and res["method"] == "wilson"
    assert (res["low"], res["high"]) == (pytest.approx(low), pytest.approx(high))
    assert res["text"] == "80% [71%, 87%] over episodes"


def test_success_must_be_zero_or_one():
    with pytest.raises(ValueError) as err:
        iv.success_rate_interval([[0.0, 0.5]], rng())
    assert str(err.value) == "successes must be 0 or 1 (NaN for missing episodes)"


# --- comparisons ---------------------------------------------------------------------------------


def test_run_level_improvement_is_mann_whitney_over_seeds():
    x, y = np.array([1.0, 2.0, 3.0, 3.0]), np.array([0.0, 0.0, 5.0, 3.0])
    res = iv.run_level_improvement(x, y, rng())
    wins = (x[:, None] > y[None, :]) + 0.5 * (x[:, None] == y[None, :])
    assert res["estimate"] == pytest.approx(wins.mean())
    assert res["p_value"] == pytest.approx(sps.mannwhitneyu(x, y).pvalue)
    assert res["statistic"] == "P(X > Y) over runs (rliable, run level)"
    assert res["low"] <= res["estimate"] <= res["high"]
    assert res == iv.run_level_improvement(x, y, rng())  # one Generator, one answer
    tied = iv.run_level_improvement([500.0] * 3, [500.0] * 3, rng())
    assert (tied["estimate"], tied["p_value"]) == (0.5, 1.0)


def test_paired_episode_improvement_is_todays_statistic():
    g = rng(6)
    x, y = g.normal(10, 3, size=(4, 50)), g.normal(9, 3, size=(3, 50))
    ours = iv.paired_episode_improvement(x, y, rng(9), reps=1500)
    today = stats.probability_of_improvement(x, y, reps=1500, rng=rng(9))
    for key in ("estimate", "low", "high", "ci_over"):
        assert ours[key] == pytest.approx(today[key]) if key != "ci_over" else ours[key] == "seeds"
    assert ours["statistic"] == "P(X > Y) on the same episode (paired per episode)"
    assert 0 < ours["p_value"] <= 1


def test_both_probabilities_of_improvement_are_labelled_side_by_side():
    # X: every seed a little better on every episode; the two notions agree on the direction
    g = rng(7)
    y = g.normal(100, 20, size=(5, 60))
    x = y[::-1] + 5.0
    both = iv.improvement_both(x, y, rng())
    assert both["statistic"].tolist() == [
        "P(X > Y) over runs (rliable, run level)",
        "P(X > Y) on the same episode (paired per episode)",
    ]
    assert both["p_from"].tolist() == ["Mann-Whitney U, two-sided", "bootstrap, two-sided"]
    assert (both["estimate"] > 0.5).all()


def test_deterministic_against_learned_keeps_episode_pairs():
    d = rng(8).normal(200, 80, size=60)
    learned = d[None, :] + np.array([[10.0], [10.0], [10.0], [10.0], [10.0]])
    out = iv.deterministic_vs_learned(learned, d, rng()).set_index("statistic")
    diff = out.loc["mean difference (learned - deterministic)"]
    # paired: the episode noise cancels, so the difference is exactly 10 in every resample
    assert (diff["estimate"], diff["low"], diff["high"]) == pytest.approx((10.0, 10.0, 10.0))
    assert diff["ci_over"] == "learned seeds, then paired episodes"
    assert out.loc["P(learned > deterministic on the same episode)", "estimate"] == 1.0
    assert diff["p_value"] < 0.01


def test_deterministic_against_learned_spreads_over_learned_seeds():
    g = rng(10)
    d = g.normal(200, 50, size=40)
    learned = d[None, :] + g.normal(0, 30, size=(8, 1)) + g.normal(0, 5, size=(8, 40))
    learned[2, 30:] = np.nan  # a ragged seed
    out = iv.deterministic_vs_learned(learned, d, rng(1)).set_index("statistic")
    row = out.loc["mean difference (learned - deterministic)"]
    per_seed = np.nanmean(learned - d, axis=1)
    assert row["estimate"] == pytest.approx(per_seed.mean())
    assert row["low"] < per_seed.mean() < row["high"]
    assert row["high"] - row["low"] > 2 * per_seed.std(ddof=1) / np.sqrt(8)
    with pytest.raises(ValueError) as err:
        iv.deterministic_vs_learned(learned, d[:10], rng())
    assert str(err.value) == (
        "deterministic must be (40,) finite returns on the learned agent's episodes, "
        "got shape (10,)"
    )


def test_bootstrap_p_value_counts_both_tails():
    assert iv.bootstrap_p_value(np.linspace(0.6, 0.9, 999), 0.5) == pytest.approx(2 / 1000)
    assert iv.bootstrap_p_value(np.linspace(0.4, 0.6, 1001), 0.5) == pytest.approx(1.0)


# --- multiple comparisons ------------------------------------------------------------------------


def test_holm_adjusts_step_down_in_input_order():
    np.testing.assert_allclose(iv.holm_adjust([0.01, 0.04, 0.03]), [0.03, 0.06, 0.06])
    np.testing.assert_allclose(iv.holm_adjust([0.5, np.nan, 0.01]), [0.5, np.nan, 0.02])
    np.testing.assert_allclose(iv.holm_adjust([0.4, 0.5]), [0.8, 0.8])
    with pytest.raises(ValueError) as err:
        iv.holm_adjust([0.2, 1.5])
    assert str(err.value) == "p_values must lie in [0, 1]"


def test_holm_table_is_tidy_and_says_it_is_corrected():
    g = rng(12)
    y = g.normal(100, 10, size=(6, 40))
    rows = pd.concat(
        [
            iv.improvement_both(y + shift, y, rng(i)).assign(x=f"agent+{shift}", y="agent")
            for i, shift in enumerate([0.0, 2.0, 30.0])
        ]
    )
    table = iv.holm_table(rows)
    assert {"p_value", "p_from", "p_holm", "significant", "corrected", "alpha", "n_tests"} <= set(
        table.columns
    )
    assert (table["corrected"] == "holm").all() and (table["n_tests"] == 6).all()
    assert (table["p_holm"] >= table["p_value"]).all()
    assert table.loc[table["x"] == "agent+30.0", "significant"].all()
    assert not table.loc[table["x"] == "agent+0.0", "significant"].any()
    with pytest.raises(ValueError) as err:
        iv.holm_table([{"p": 0.1}])
    assert str(err.value) == "tests need a 'p_value' column, got ['p']"


def test_docstring_examples_hold():
    assert doctest.testmod(iv, optionflags=doctest.ELLIPSIS).failed == 0


def test_a_label_never_prints_a_different_seed_as_the_tied_value():
    text = iv._label_text(iv.LABEL_MIXTURE, np.array([1.0] * 9 + [0.9996]), iv.fmt_percent, 5)
    assert text == "9 of 10 seeds at 100%, the other one at 99.96%: the seed range [99.96%, 100%]"
    text = iv._label_text(iv.LABEL_MIXTURE, np.array([500.0] * 6 + [499.99, 300]), iv.fmt_value, 5)
    assert text == "6 of 8 seeds at 500, the other 2 in [300, 499.99]: the seed range [300, 500]"


def test_a_label_in_any_percent_format_stays_a_percent():
    def percent(v):  # the report's own share formatter is not fmt_percent itself
        return f"{100 * v:.0f}%"

    text = iv._label_text(iv.LABEL_MIXTURE, np.array([1.0] * 6 + [0.95, 0.99893]), percent, 5)
    assert text == "6 of 8 seeds at 100%, the other 2 in [95%, 99.9%]: the seed range [95%, 100%]"
