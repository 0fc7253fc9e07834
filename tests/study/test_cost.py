"""The plan's cost: cells, episodes, env-steps, wall time from the benchmark rates, peak memory."""

import tomllib
from functools import partial

import pytest

from robustlab.pipeline import run_study
from robustlab.study import cost as cost_module
from robustlab.study import parse_study
from robustlab.study.cost import (
    BASE_BYTES,
    EVAL_RATES,
    TRAIN_RATES,
    delay_line_bytes,
    estimate_cost,
)
from robustlab.study.spec import algorithm_config

STUDY = """
name = "priced"
seeds = [0, 1]

[[agents]]
name = "lqr"
algo = "lqr"

[[agents]]
name = "ppo"
algo = "ppo"
timesteps = 3000

[eval]
episodes = 40
max_batch = {max_batch}

[[sweeps]]
perturbation = "obs_delay"
factor = "steps"
levels = [0, 2, 500]
"""


def _spec(max_batch: int = 16384):
    return parse_study(tomllib.loads(STUDY.format(max_batch=max_batch)))


def test_counts_cells_episodes_and_env_steps():
    cost = estimate_cost(_spec(), workers=2)
    # LQR is one design (one seed), PPO two seeds: 3 policies
    assert (cost.models, cost.models_to_train) == (3, 3)
    assert (cost.cells, cost.cells_to_evaluate) == (12, 12)  # 3 policies × (nominal + 3 levels)
    assert cost.episodes == 12 * 40
    # LQR is designed; PPO's 3000 steps train one whole rollout (8 envs × 2048 n_steps) per seed
    assert cost.train_env_steps == 2 * 16384
    assert cost.eval_env_steps == 12 * 40 * 500, "every episode at most at its time limit"
    assert cost.search_probes == 0 and "search:" not in cost.describe()
    ppo_train = 16384 / TRAIN_RATES["ppo"].env_steps_per_s
    assert cost.train_s == pytest.approx(ppo_train), "two PPO seeds on two workers"
    assert set(cost.rates) == {"train ppo", "eval lqr", "eval ppo"}


def test_search_probes_are_counted_as_an_upper_bound():
    text = (
        STUDY.format(max_batch=16384)
        + """
[[searches]]
name = "delay_limit"
perturbation = "obs_delay"
factor = "steps"
range = [0, 20]
threshold = 0.5
"""
    )
    cost = estimate_cost(parse_study(tomllib.loads(text)))
    # per policy: nominal, the end (20), then one bisection point a round for 5 rounds
    assert cost.search_probes == 3 * (1 + 1 + 5)
    assert cost.search_episodes == cost.search_probes * 40
    assert "search:   at most 21 probes (840 episodes; rounds × points, an upper bound)" in (
        cost.describe()
    )


def test_every_rate_says_where_it_comes_from():
    for rate in [*TRAIN_RATES.values(), *EVAL_RATES.values()]:
        assert rate.env_steps_per_s > 0 and ("README" in rate.source or "rate ×" in rate.source)


def test_delay_lines_are_sized_by_the_episode():
    stack = [("obs_delay", {"steps": 10**8}), ("action_delay", {"steps": 3, "jitter": 2})]
    assert delay_line_bytes(stack, 500, (4, 1)) == 501 * 4 * 4 + 6 * 1 * 4
    assert delay_line_bytes([("sensor_noise", {"std": 1.0})], 500, (4, 1)) == 0


def test_delay_lines_in_seconds_are_sized_in_control_steps():
    # a profile's dumped arguments (None for the unit not used) and a delay in seconds
    stack = [
        ("obs_delay", {"steps": None, "seconds": 0.06, "jitter": None, "jitter_seconds": 0.02}),
        ("action_delay", {"steps": 3, "seconds": None, "jitter": None, "jitter_seconds": None}),
    ]
    assert delay_line_bytes(stack, 500, (4, 1), time_step=0.02) == 5 * 4 * 4 + 4 * 1 * 4


def test_peak_memory_is_bounded_by_max_batch():
    # The sweep's three levels run side by side (120 slots) with a 500-step delay line each.
    cost = estimate_cost(_spec())
    assert cost.largest_batch == 120
    per_slot = 4096 + 256 + 501 * 4 * 4  # PPO's slot, one layer, the longest delay line
    assert cost.peak_bytes == BASE_BYTES + 120 * per_slot + 120 * 512
    tight = estimate_cost(_spec(max_batch=16))
    assert tight.largest_batch == 16 and tight.peak_bytes < cost.peak_bytes


def test_the_estimate_bounds_the_measured_batch_memory():
    import tracemalloc

    from robustlab.agents import ALGORITHMS
    from robustlab.study.environments import make_envs
    from robustlab.study.evaluate import evaluate
    from robustlab.study.spec import EnvSpec

    entry = ALGORITHMS["lqr"]
    lqr = entry.train(entry.make_config({}), None, seed=0, env_id=EnvSpec().id).policy
    stack = [("sensor_noise", {"std": 0.1}), ("obs_delay", {"steps": 50})]
    make = partial(make_envs, EnvSpec(), perturbations=stack)
    evaluate(lqr, make, 64, 0)  # warm-up: one-time allocations are part of the base
    tracemalloc.start()
    rows = evaluate(lqr, make, 4096, 0, max_batch=4096)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    delays = delay_line_bytes(stack, 500, (4, 1))
    estimate = cost_module.eval_batch_bytes("lqr", 4096, len(stack), delays, len(rows))
    assert peak <= estimate, (peak, estimate)
    assert estimate < 4 * peak, "the estimate is a bound, not a guess far above it"


def test_cached_models_and_finished_cells_are_left_out(tmp_path):
    spec = parse_study(
        tomllib.loads(
            'name = "done"\nseeds = [0]\n[[agents]]\nname = "lqr"\nalgo = "lqr"\n'
            "[eval]\nepisodes = 3\n"
        )
    )
    assert estimate_cost(spec, tmp_path).cells_to_evaluate == 1
    run_study(spec, runs_root=tmp_path, reports_root=None, workers=1, quiet=True)
    after = estimate_cost(spec, tmp_path)
    assert (after.models_to_train, after.cells_to_evaluate, after.episodes) == (0, 0, 0)
    assert after.summary().startswith("done: train 0 of 1 models, evaluate 0 of 1 cells")


def test_a_changed_study_that_reuses_its_cells_is_priced_without_them(tmp_path):
    """A change that leaves every policy and the evaluation as they were (a description, a
    reference's setting) reuses the run folder's cells: the estimate leaves them out, as the
    runner does; a changed [eval] reuses none."""
    base = 'name = "done"\nseeds = [0]\n[[agents]]\nname = "lqr"\nalgo = "lqr"\n'
    spec = parse_study(tomllib.loads(base + "[eval]\nepisodes = 3\n"))
    run_study(spec, runs_root=tmp_path, reports_root=None, workers=1, quiet=True)
    changed = base.replace('algo = "lqr"', 'algo = "lqr"\nreference = { return_mean = 500.0 }')
    kept = parse_study(
        tomllib.loads('description = "changed"\n' + changed + "[eval]\nepisodes = 3\n")
    )
    assert estimate_cost(kept, tmp_path).cells_to_evaluate == 0
    other = parse_study(tomllib.loads(base + "[eval]\nepisodes = 4\n"))
    assert estimate_cost(other, tmp_path).cells_to_evaluate == 1


def test_sb3_budgets_are_priced_as_the_steps_sb3_trains():
    text = STUDY.format(max_batch=16384).replace(
        "timesteps = 3000", "timesteps = 50000\nhyperparams = { n_steps = 64 }"
    )
    cost = estimate_cost(parse_study(tomllib.loads(text)))
    assert cost.train_env_steps == 2 * 50176, "50000 rounded up to 8 envs × 64 n_steps rollouts"


def test_a_rate_measured_for_an_agents_settings_prices_that_agent(monkeypatch):
    from robustlab.agents.sb3 import config as sb3_config

    spec = _spec()
    ppo = next(a for a in spec.agents if a.algo == "ppo")
    key = algorithm_config(ppo).rate_key()
    monkeypatch.setattr(sb3_config, "MEASURED_TRAIN_RATES", ((key, 1000.0, "a timed run"),))
    cost = estimate_cost(spec, workers=2)
    assert cost.train_s == pytest.approx(16384 / 1000.0)
    assert cost.rates["train ppo (ppo's settings)"].source == "a timed run"
    assert "train ppo" not in cost.rates
