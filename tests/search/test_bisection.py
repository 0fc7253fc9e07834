"""The breaking-point search: known answers, the grid's brackets found in log2 rounds, every
round one batched call, deterministic and resumable, and LQR's delay limit end to end."""

import doctest
import math
from functools import partial

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import robustlab.search.bisection as bisection_module
from robustlab.search import SearchError, bracket_levels, probe_table, search_breaking_points

BRACKET = ["side", "holds", "breaks", "status", "holds_again"]


def test_docstring_examples_hold():
    assert doctest.testmod(bisection_module).failed == 0


class Recorder:
    """An ``evaluate`` callback over a synthetic metric ``metric(key, level)``; keeps every
    call's points."""

    def __init__(self, metric):
        self.metric = metric
        self.calls: list[list] = []

    def __call__(self, points):
        self.calls.append(list(points))
        return [self.metric(key, level) for key, level in points]


def step(low_limit, high_limit):
    """Holds (1.0) on ``[low_limit, high_limit]``, breaks (0.0) outside: for every key."""
    return lambda key, level: 1.0 if low_limit <= level <= high_limit else 0.0


def search(metric, keys=(("a", 0),), **kwargs):
    evaluate = Recorder(metric)
    options = dict(threshold=0.5, integer=True) | kwargs
    return search_breaking_points(list(keys), evaluate, **options), evaluate


def grid(metric, levels, keys=(("a", 0),)):
    """The metric at every level, as the tidy frame a grid sweep gives."""
    return pd.DataFrame(
        [
            {"agent": k[0], "train_seed": k[1], "level": lv, "value": metric(k, lv)}
            for k in keys
            for lv in levels
        ]
    )


def test_an_integer_factor_straddling_nominal_is_bracketed_exactly_on_both_sides():
    result, _ = search(step(-3, 6), low=-10, high=20, nominal=0)
    assert result[BRACKET].values.tolist() == [
        ["low", -3, -4, "bracketed", pd.NA],
        ["high", 6, 7, "bracketed", pd.NA],
    ]
    assert ((result["breaks"] - result["holds"]).abs() == 1).all()


def test_a_float_factor_is_bracketed_within_the_resolution():
    crossing = 0.2317
    result, _ = search(
        lambda k, lv: 1.0 - lv, low=0.0, high=1.0, nominal=0.0, threshold=1 - crossing,
        integer=False, resolution=0.01,
    )  # fmt: skip
    (row,) = result.itertuples()
    assert row.holds <= crossing < row.breaks and row.breaks - row.holds <= 0.01
    assert row.status == "bracketed" and result["holds"].dtype == float


@pytest.mark.parametrize(
    "metric, side, expected",
    [
        (step(-100, 100), "high", (20, pd.NA, "holds_everywhere", pd.NA)),
        (lambda k, lv: 0.0, "high", (pd.NA, 0, "breaks_at_nominal", pd.NA)),
        # a dip from 7 to 12: the speculative midpoint (10) breaks, the range end holds again
        (lambda k, lv: 0.0 if 7 <= lv <= 12 else 1.0, "high", (6, 7, "non_monotone", 20)),
        # broken at nominal, holding beyond: non-monotone, the first crossing is nominal
        (lambda k, lv: 0.0 if lv == 0 else 1.0, "high", (pd.NA, 0, "non_monotone", 10)),
    ],
    ids=["holds_everywhere", "breaks_at_nominal", "non_monotone", "non_monotone_at_nominal"],
)
def test_every_status(metric, side, expected):
    result, _ = search(metric, low=0, high=20, nominal=0)
    (row,) = result.to_dict("records")
    assert row["side"] == side
    got = tuple(row[c] for c in ["holds", "breaks", "status", "holds_again"])
    assert [pd.isna(x) for x in got] == [pd.isna(x) for x in expected]
    assert [x for x in got if not pd.isna(x)] == [x for x in expected if not pd.isna(x)]


def test_nominal_at_an_end_searches_one_side():
    result, _ = search(step(-100, 6), low=0, high=20, nominal=0)
    assert result["side"].tolist() == ["high"]
    result, _ = search(step(-4, 100), low=-20, high=0, nominal=0)
    assert result["side"].tolist() == ["low"]


def test_the_search_finds_the_grids_bracket_for_integers():
    metric = step(-7, 13)
    result, _ = search(metric, low=-15, high=20, nominal=0)
    expected = bracket_levels(grid(metric, range(-15, 21)), nominal=0, threshold=0.5)
    pd.testing.assert_frame_equal(result[BRACKET], expected[BRACKET])


def test_the_search_finds_the_grids_bracket_for_floats_on_the_dyadic_grid():
    # bisection of [0, 1] at resolution 1/64 probes only multiples of 1/64: the fine grid's levels
    metric = lambda k, lv: math.cos(3 * lv)  # noqa: E731 (monotone on [0, 1])
    options = dict(low=0.0, high=1.0, nominal=0.0, threshold=0.3, integer=False)
    result, _ = search(metric, resolution=1 / 64, **options)
    expected = bracket_levels(
        grid(metric, np.arange(65) / 64), nominal=0.0, threshold=0.3
    )  # fmt: skip
    pd.testing.assert_frame_equal(result[BRACKET], expected[BRACKET])
    assert result["breaks"].iloc[0] - result["holds"].iloc[0] == 1 / 64


@pytest.mark.parametrize("width", [1, 2, 3, 7, 8, 20, 100, 1000])
def test_rounds_are_log2_of_the_range_over_the_resolution(width):
    for limit in sorted({0, 1, width // 3, width // 2, width - 1}):
        _, evaluate = search(step(-1, limit), low=0, high=width, nominal=0)
        assert len(evaluate.calls) <= max(1, math.ceil(math.log2(width))), limit
    _, evaluate = search(
        lambda k, lv: 1.0 - lv, low=0.0, high=2.0, nominal=0.0, threshold=0.5, integer=False,
        resolution=0.001,
    )  # fmt: skip
    assert len(evaluate.calls) == math.ceil(math.log2(2.0 / 0.001))


def test_more_points_per_round_take_fewer_rounds():
    _, one = search(step(-1, 37), low=0, high=100, nominal=0)
    result, three = search(step(-1, 37), low=0, high=100, nominal=0, points_per_round=3)
    assert result[["holds", "breaks"]].values.tolist() == [[37, 38]]
    assert len(three.calls) <= math.ceil(math.log(100, 4)) < len(one.calls)


def test_every_round_is_one_call_for_all_keys_and_sides():
    limits = {("a", s): (-s - 1, 3 * s + 2) for s in range(6)}
    keys = list(limits)

    def metric(key, level):
        return 1.0 if limits[key][0] <= level <= limits[key][1] else 0.0

    together, evaluate = search(metric, keys=keys, low=-30, high=30, nominal=0)
    alone = [len(search(metric, keys=[k], low=-30, high=30, nominal=0)[1].calls) for k in keys]
    assert len(evaluate.calls) == max(alone)
    first = evaluate.calls[0]
    assert {k for k, _ in first} == set(keys) and len(first) == len(set(first))
    for key, row in zip(keys, together.to_dict("records")[::2], strict=True):
        assert (row["holds"], row["breaks"]) == (limits[key][0], limits[key][0] - 1)
    asked = [p for call in evaluate.calls for p in call]
    assert len(asked) == len(set(asked)), "no point is asked twice"


def test_every_probe_is_recorded_and_rebrackets_to_the_result():
    result, evaluate = search(step(-5, 9), keys=[("a", 0), ("b", 1)], low=-20, high=20, nominal=0)
    asked = {(k, lv) for call in evaluate.calls for k, lv in call}
    probes = probe_table(result)
    assert {((a, s), lv) for a, s, lv in probes[["agent", "train_seed", "level"]].values} == asked
    assert result["n_probes"].sum() == len(asked) + 2, "nominal counts on both sides"
    again = bracket_levels(probes, nominal=0, threshold=0.5)
    pd.testing.assert_frame_equal(again[BRACKET], result[BRACKET])
    low = result.iloc[0]
    assert low["probes"][0][0] == 0 and low["probes"][-1][0] == -20


def test_the_same_inputs_give_the_same_probes_and_brackets():
    def metric(key, level):  # a noisy but deterministic metric, as common random numbers give
        rng = np.random.default_rng([hash(key) % 2**32, int(level * 1000)])
        return float(level < 0.37 + 0.1 * key[1]) * 0.8 + 0.2 * rng.random()

    keys = [("a", s) for s in range(3)]
    options = dict(low=0.0, high=1.0, nominal=0.0, threshold=0.5, integer=False, resolution=0.01)
    first, one = search(metric, keys=keys, **options)
    second, two = search(metric, keys=keys, **options)
    pd.testing.assert_frame_equal(first, second)
    assert one.calls == two.calls


def test_a_resumed_search_asks_only_for_the_missing_probes_and_ends_the_same():
    metric = step(-9, 14)
    options = dict(low=-20, high=20, nominal=0, threshold=0.5, integer=True)
    keys = [("a", 0), ("b", 0)]
    whole, uninterrupted = search(metric, keys=keys, **options)

    stored: dict = {}  # the cells written before the kill

    def killed_in_the_third_round(points):
        if len(stored) == sum(len(call) for call in uninterrupted.calls[:2]):
            raise KeyboardInterrupt
        values = [metric(key, level) for key, level in points]
        stored.update(zip(points, values, strict=True))
        return values

    with pytest.raises(KeyboardInterrupt):
        search_breaking_points(keys, killed_in_the_third_round, **options)
    resumed = Recorder(metric)
    extra = {(("a", 0), 3): 0.0}  # a known level the search never reaches is no evidence
    result = search_breaking_points(keys, resumed, known=stored | extra, **options)
    pd.testing.assert_frame_equal(result, whole)
    assert resumed.calls == uninterrupted.calls[2:]


@pytest.mark.parametrize(
    "options, message",
    [
        (dict(low=5, high=5, nominal=5), "range: expected [low, high] with low < high, got [5, 5]"),
        (
            dict(low=0, high=20, nominal=25),
            "nominal: expected a level within the range [0, 20], got 25",
        ),
        (
            dict(low=0, high=2.5, nominal=0),
            "range: expected whole steps for an integer factor, got 2.5",
        ),
        (
            dict(low=0, high=20, nominal=0, resolution=0.5),
            "resolution: expected a whole number of steps >= 1 for an integer factor, got 0.5",
        ),
        (
            dict(low=0, high=1, nominal=0, integer=False, resolution=0),
            "resolution: expected a positive number, got 0",
        ),
        (
            dict(low=0, high=20, nominal=0, points_per_round=0),
            "points_per_round: expected an integer >= 1, got 0",
        ),
        (
            dict(low=0, high=20, nominal=0, threshold=math.nan),
            "threshold: expected a finite number, got nan",
        ),
        (dict(low=0, high=math.inf, nominal=0), "range: expected finite numbers, got inf"),
    ],
)
def test_bad_ranges_are_one_clear_error(options, message):
    options = dict(threshold=0.5, integer=True) | options
    with pytest.raises(SearchError) as error:
        search_breaking_points([("a", 0)], Recorder(step(0, 1)), **options)
    assert str(error.value) == message


@pytest.mark.parametrize(
    "keys, evaluate, message",
    [
        ([], lambda p: [1.0] * len(p), "keys: expected at least one key to search"),
        (
            [("a", 0), ("a", 0)],
            lambda p: [1.0] * len(p),
            "keys: expected each key once, got ('a', 0) twice",
        ),
        (
            ["a"],
            lambda p: [1.0] * len(p),
            "keys: expected tuples of 2 values (agent, train_seed), got 'a'",
        ),
        (
            [("a", 0)],
            lambda p: [1.0],
            "evaluate: expected 3 metric values, one per point of the round, got 1",
        ),
        (
            [("a", 0)],
            lambda p: [math.nan] * len(p),
            "evaluate: expected finite metric values, got nan for ('a', 0) at 0",
        ),
    ],
)
def test_bad_keys_and_bad_values_are_one_clear_error(keys, evaluate, message):
    with pytest.raises(SearchError) as error:
        search_breaking_points(
            keys, evaluate, low=0, high=20, nominal=0, threshold=0.5, integer=True
        )
    assert str(error.value) == message


@settings(max_examples=150, deadline=None)
@given(
    st.integers(-60, 0),
    st.integers(0, 60),
    st.integers(-70, 70),
    st.integers(-70, 70),
    st.integers(1, 4),
)
def test_integer_searches_equal_the_grid_in_log_rounds(low, high, limit_low, limit_high, k):
    if low == high:
        return
    metric = step(limit_low, limit_high)
    result, evaluate = search(metric, low=low, high=high, nominal=0, points_per_round=k)
    expected = bracket_levels(grid(metric, range(low, high + 1)), nominal=0, threshold=0.5)
    if expected["status"].eq("breaks_at_nominal").any() or metric(None, 0) == 0.0:
        # nominal broke: both agree it did; the grid may also see a hold beyond it
        assert result["breaks"].eq(0).all()
        return
    pd.testing.assert_frame_equal(result[BRACKET], expected[BRACKET])
    width = max(high, -low)
    # k-section of an integer gap leaves parts up to one step longer than width / (k + 1)
    assert len(evaluate.calls) <= max(1, math.ceil(math.log(width, k + 1)) + (k > 1))


@settings(max_examples=150, deadline=None)
@given(
    st.floats(0.0, 5.0),
    st.floats(0.01, 5.0),
    st.floats(1e-4, 0.5),
    st.floats(0.0, 1.0),
)
def test_float_searches_bracket_the_crossing_within_the_resolution(nominal, width, resolution, at):
    high = nominal + width
    crossing = nominal + at * width
    result, evaluate = search(
        lambda k, lv: 1.0 if lv <= crossing else 0.0, low=nominal, high=high, nominal=nominal,
        integer=False, resolution=resolution,
    )  # fmt: skip
    (row,) = result.itertuples()
    if row.status == "holds_everywhere":
        assert crossing >= high
        return
    assert row.status == "bracketed" and row.holds <= crossing < row.breaks
    assert row.breaks - row.holds <= resolution
    assert len(evaluate.calls) <= max(1, math.ceil(math.log2(width / resolution)))


# --- end to end: LQR and LQG under observation delay ------------------------------------------

EPISODES = 50
EVAL_SEED = 10_000  # [eval] seed's default: episode i is reset with seed 10_000 + i


@pytest.fixture(scope="module")
def classical_policies():
    from robustlab.agents import ALGORITHMS

    env_id = "robustlab/ContinuousCartPole-v1"
    return {
        algo: ALGORITHMS[algo]
        .train(ALGORITHMS[algo].make_config({}), None, 0, env_id=env_id)
        .policy
        for algo in ("lqr", "lqg")
    }


def success_rates(policies, points):
    """Each point's success rate over the same ``EPISODES`` episodes; one agent's levels side by
    side in one batched env (the runner would put every agent and seed of a round in one)."""
    from robustlab.study.environments import make_envs
    from robustlab.study.evaluate import evaluate_levels
    from robustlab.study.spec import EnvSpec

    make_base = partial(make_envs, EnvSpec(id="robustlab/ContinuousCartPole-v1"))
    rates = {}
    for agent in dict.fromkeys(key[0] for key, _ in points):
        levels = [lv for key, lv in points if key[0] == agent]
        stacks = [[("obs_delay", {"steps": lv})] for lv in levels]
        rows = evaluate_levels(policies[agent], make_base, stacks, EPISODES, EVAL_SEED)
        rates.update(
            {(agent, lv): float(r["success"].mean()) for lv, r in zip(levels, rows, strict=True)}
        )
    return [rates[key[0], lv] for key, lv in points]


def test_lqr_and_lqgs_observation_delay_limits_are_exact_and_match_the_full_grid(
    classical_policies,
):
    keys = [("lqr", 0), ("lqg", 0)]
    calls = []

    def batched(points):
        calls.append(points)
        return success_rates(classical_policies, points)

    result = search_breaking_points(
        keys, batched, low=0, high=20, nominal=0, threshold=0.5, integer=True
    )
    everything = [(key, lv) for key in keys for lv in range(21)]
    grid_rows = pd.DataFrame(
        [
            {"agent": key[0], "train_seed": key[1], "level": lv, "value": v}
            for (key, lv), v in zip(
                everything, success_rates(classical_policies, everything), strict=True
            )
        ]
    )
    expected = bracket_levels(grid_rows, nominal=0, threshold=0.5)
    pd.testing.assert_frame_equal(result[BRACKET], expected[BRACKET])
    assert (result["breaks"] - result["holds"]).eq(1).all()
    assert result["status"].eq("bracketed").all()
    # the referee measured LQR holding at 6 and breaking at 7 steps (100 episodes); 50 give the
    # same, and LQG breaks earlier (REVIEW finding 8: 4-6 steps)
    lqr, lqg = result.to_dict("records")
    assert (lqr["holds"], lqr["breaks"]) == (6, 7)
    assert lqg["breaks"] <= lqr["holds"]
    assert len(calls) <= math.ceil(math.log2(20)) and result["n_probes"].max() <= 8


def sigmoid(centre, width=3.0):
    """A graded success rate falling through 0.5 at ``centre`` (a success rate over many
    episodes), the same for every key."""
    return lambda key, level: 1.0 / (1.0 + math.exp((level - centre) / width))


@settings(max_examples=120, deadline=None)
@given(
    st.integers(1, 60),
    st.floats(-5.0, 70.0),
    st.floats(0.5, 8.0),
    st.integers(1, 4),
    st.booleans(),
)
def test_interpolated_splits_give_the_grids_bracket(high, centre, width, k, graded):
    metric = sigmoid(centre, width) if graded else step(-1000, int(centre))
    result, _ = search(metric, low=0, high=high, nominal=0, points_per_round=k, split="interpolate")
    expected = bracket_levels(grid(metric, range(0, high + 1)), nominal=0, threshold=0.5)
    pd.testing.assert_frame_equal(result[BRACKET], expected[BRACKET])


@settings(max_examples=80, deadline=None)
@given(st.floats(0.0, 5.0), st.floats(0.1, 5.0), st.floats(1e-3, 0.5), st.floats(0.2, 3.0))
def test_interpolated_float_splits_bracket_within_the_resolution(nominal, width, res, slope):
    crossing = nominal + width / 2
    metric = sigmoid(crossing, slope * width / 10)
    result, _ = search(
        metric, low=nominal, high=nominal + width, nominal=nominal, integer=False,
        resolution=res, split="interpolate", points_per_round=2,
    )  # fmt: skip
    (row,) = result.itertuples()
    if row.status != "bracketed":  # a slope too shallow for the range's ends to differ
        assert row.status in ("holds_everywhere", "breaks_at_nominal")
        return
    assert metric(None, row.holds) >= 0.5 > metric(None, row.breaks)
    assert 0 < row.breaks - row.holds <= res


def test_interpolation_closes_a_graded_bracket_in_fewer_rounds():
    metric = sigmoid(37.3, 4.0)
    even, calls_even = search(metric, low=0, high=100, nominal=0, points_per_round=2)
    guided, calls_guided = search(
        metric, low=0, high=100, nominal=0, points_per_round=2, split="interpolate"
    )
    pd.testing.assert_frame_equal(even[BRACKET], guided[BRACKET])
    assert (guided.holds.iloc[0], guided.breaks.iloc[0]) == (37, 38)
    assert len(calls_guided.calls) < len(calls_even.calls)


def test_an_unknown_split_is_one_clear_error():
    with pytest.raises(SearchError, match="split: expected one of even, interpolate, got 'x'"):
        search(step(0, 5), low=0, high=10, nominal=0, split="x")


# -- several searches in lockstep -------------------------------------------------------------

LOCKSTEP = {
    "delay": (step(-3, 6), dict(low=-10, high=20, nominal=0, points_per_round=2)),
    "noise": (
        lambda key, level: 1.0 - level / (1.0 + key[1]),
        dict(low=0.0, high=1.0, nominal=0.0, integer=False, resolution=0.01, split="interpolate"),
    ),
    "push": (step(0, 99), dict(low=0, high=40, nominal=0)),  # holds everywhere: one round
}
"""Search name -> (its metric, its options): integer and float, both sides and one, even and
interpolated splits, a search that ends after its first round."""


def _lockstep_rounds(keys, known=None):
    from robustlab.search import search_rounds

    return {
        name: search_rounds(
            keys, **(dict(threshold=0.5, integer=True) | options), known=(known or {}).get(name)
        )
        for name, (_, options) in LOCKSTEP.items()
    }


class LockstepRecorder:
    """A lockstep ``evaluate`` over :data:`LOCKSTEP`'s metrics; keeps every call's points."""

    def __init__(self):
        self.calls: list[list] = []

    def __call__(self, points):
        self.calls.append(list(points))
        return [LOCKSTEP[name][0](key, level) for name, key, level in points]


def test_searches_in_lockstep_give_each_search_its_own_result_in_one_call_a_round():
    from robustlab.search import search_in_lockstep

    keys = [("a", 0), ("b", 1)]
    evaluate = LockstepRecorder()
    found = search_in_lockstep(_lockstep_rounds(keys), evaluate)
    assert list(found) == list(LOCKSTEP)
    alone = {}
    for name, (metric, options) in LOCKSTEP.items():
        alone[name] = search(metric, keys=keys, **options)
        pd.testing.assert_frame_equal(found[name], alone[name][0])
    # round r of every search still open, in one call: the union of their own round r
    rounds = max(len(recorder.calls) for _, recorder in alone.values())
    assert len(evaluate.calls) == rounds
    for r, call in enumerate(evaluate.calls):
        expected = [
            (name, key, level)
            for name, (_, recorder) in alone.items()
            if r < len(recorder.calls)
            for key, level in recorder.calls[r]
        ]
        assert call == expected
    assert len(alone["push"][1].calls) == 1 < rounds, "a finished search drops out"


def test_a_resumed_lockstep_asks_each_search_only_for_its_missing_probes():
    from robustlab.search import search_in_lockstep

    keys = [("a", 0)]
    whole = LockstepRecorder()
    reference = search_in_lockstep(_lockstep_rounds(keys), whole)
    # the cells written before a kill in round 3: rounds 1 and 2 of every search
    known: dict = {}
    for call in whole.calls[:2]:
        for name, key, level in call:
            known.setdefault(name, {})[key, level] = LOCKSTEP[name][0](key, level)
    resumed = LockstepRecorder()
    found = search_in_lockstep(_lockstep_rounds(keys, known), resumed)
    for name in LOCKSTEP:
        pd.testing.assert_frame_equal(found[name], reference[name])
    assert resumed.calls == whole.calls[2:]


def test_lockstep_checks_the_values_of_each_call():
    from robustlab.search import search_in_lockstep

    with pytest.raises(
        SearchError, match=r"evaluate: expected 13 metric values, one per point of the round, got 1"
    ):
        search_in_lockstep(_lockstep_rounds([("a", 0)]), lambda points: [1.0])
    with pytest.raises(SearchError, match=r"evaluate: expected finite metric values, got nan"):
        search_in_lockstep(_lockstep_rounds([("a", 0)]), lambda points: [math.nan] * len(points))


def test_search_rounds_checks_its_arguments_before_the_first_round():
    from robustlab.search import search_rounds

    with pytest.raises(SearchError, match=r"range: expected \[low, high\] with low < high"):
        search_rounds([("a", 0)], low=5, high=5, nominal=5, threshold=0.5, integer=True)
