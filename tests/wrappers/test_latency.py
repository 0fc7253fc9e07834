"""Delays: exact (echo env), jitter monotone, identity at zero, single == batched, seconds as
whole control steps (never rounded)."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

from robustlab.wrappers import PerturbationError, wrap

from .echo_env import EchoEnv, echo_vector
from .helpers import assert_identity, assert_single_equals_batched, batched, single

pytestmark = pytest.mark.filterwarnings("ignore:.*WARN.*:UserWarning")


@pytest.mark.parametrize("name", ["obs_delay", "action_delay"])
def test_zero_delay_is_the_identity(name):
    assert_identity([(name, {"steps": 0, "jitter": 0})])


@pytest.mark.parametrize("steps", [1, 3, 7])
def test_observation_delay_is_exact(steps):
    env = wrap(EchoEnv(1), "obs_delay", steps=steps)
    first, info = env.reset(seed=0)
    assert first[0] == 0 and info["obs_delay"] == 0
    for t in range(1, 30):
        obs, *_, info = env.step(np.array([float(t)], dtype=np.float32))
        # the echo at step t is t; the agent sees step max(t - steps, 0) (the first obs is 0)
        assert obs[0] == max(t - steps, 0)
        assert info["obs_delay"] == min(t, steps)


@pytest.mark.parametrize("steps", [1, 2, 5])
def test_action_delay_is_exact_with_initial_zero(steps):
    env = wrap(EchoEnv(1), "action_delay", steps=steps)
    env.reset(seed=0)
    for t in range(1, 30):
        obs, *_, info = env.step(np.array([float(t)], dtype=np.float32))
        assert obs[0] == (t - steps if t > steps else 0.0)
        assert info["action_delay"] == min(t, steps)


def test_both_delays_add_up():
    env = wrap(wrap(EchoEnv(1), "action_delay", steps=2), "obs_delay", steps=3)
    env.reset(seed=0)
    for t in range(1, 20):
        obs, *_ = env.step(np.array([float(t)], dtype=np.float32))
        assert obs[0] == max(t - 5, 0)


@pytest.mark.parametrize("name", ["obs_delay", "action_delay"])
def test_jitter_is_bounded_and_never_goes_back_in_time(name):
    envs = wrap(echo_vector(64, dims=1, max_steps=10_000), name, steps=2, jitter=3)
    envs.reset(seed=5)
    previous = np.zeros(64)
    delays = []
    for t in range(1, 200):
        obs, *_, info = envs.step(np.full((64, 1), float(t), dtype=np.float32))
        seen = obs[:, 0]
        delay = info[name]
        delays.append(delay)
        assert np.all(seen >= previous)  # age never goes backwards
        assert np.all(delay <= 5)
        if name == "obs_delay":
            np.testing.assert_array_equal(seen, np.maximum(t - delay, 0))
        previous = seen
    delays = np.array(delays[10:])
    assert set(np.unique(delays)) <= {2, 3, 4, 5} and len(np.unique(delays)) >= 3


@pytest.mark.parametrize(
    "p",
    [
        [("obs_delay", {"steps": 3})],
        [("obs_delay", {"steps": 1, "jitter": 2})],
        [("action_delay", {"steps": 2})],
        [("action_delay", {"steps": 1, "jitter": 3}), ("obs_delay", {"steps": 2, "jitter": 1})],
        [
            ("action_delay", {"seconds": 0.02, "jitter_seconds": 0.06}),
            ("obs_delay", {"seconds": 0.04, "jitter": 1}),
        ],
    ],
)
def test_single_equals_batched(p):
    keys = [name for name, _ in p]
    assert (
        assert_single_equals_batched(lambda: single(p), lambda n: batched(p, n), info_keys=keys) > 6
    )


def test_single_equals_batched_on_pendulum():
    p = {"steps": 2, "jitter": 2}
    assert_single_equals_batched(
        lambda: wrap(wrap(gym.make("Pendulum-v1"), "action_delay", **p), "obs_delay", **p),
        lambda n: wrap(
            wrap(
                gym.make_vec("Pendulum-v1", num_envs=n, vectorization_mode="sync"),
                "action_delay",
                **p,
            ),
            "obs_delay",
            **p,
        ),
        steps=250,
        info_keys=["obs_delay", "action_delay"],
    )


@pytest.mark.parametrize("name", ["obs_delay", "action_delay"])
def test_check_env_passes(name):
    check_env(single([(name, {"steps": 2, "jitter": 1})]), skip_render_check=True)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ({"steps": -1}, "obs_delay: steps must be >= 0, got -1"),
        ({"steps": 1.5}, "obs_delay: steps must be an integer, got 1.5"),
        ({"steps": "two"}, "obs_delay: steps must be an integer, got 'two'"),
        ({"jitter": -2}, "obs_delay: jitter must be >= 0, got -2"),
        (
            {"delay": 2},
            "obs_delay: unknown key 'delay'; known: steps, seconds, jitter, jitter_seconds",
        ),
        ({"seconds": -0.02}, "obs_delay: seconds must be >= 0.0, got -0.02"),
        ({"seconds": True}, "obs_delay: seconds must be a number, got True"),
        ({"jitter_seconds": "x"}, "obs_delay: jitter_seconds must be a number, got 'x'"),
        (
            {"steps": 3, "seconds": 0.06},
            "obs_delay: give steps or seconds, not both (got steps = 3, seconds = 0.06)",
        ),
        (
            {"steps": 0, "seconds": 0.06},
            "obs_delay: give steps or seconds, not both (got steps = 0, seconds = 0.06)",
        ),
        (
            {"jitter": 1, "jitter_seconds": 0.02},
            "obs_delay: give jitter or jitter_seconds, not both (got jitter = 1, "
            "jitter_seconds = 0.02)",
        ),
    ],
)
def test_bad_arguments(args, message):
    with pytest.raises(PerturbationError) as err:
        single([("obs_delay", args)])
    assert str(err.value) == message


def test_action_delay_needs_box_actions():
    with pytest.raises(PerturbationError, match="action_delay: needs a 1-D Box action space"):
        single([("action_delay", {"steps": 1})], env_id="robustlab/CartPole-v1")


@settings(max_examples=20, deadline=None)
@given(steps=st.integers(0, 6), jitter=st.integers(0, 4), seed=st.integers(0, 1000))
def test_delivered_age_is_within_bounds(steps, jitter, seed):
    env = wrap(EchoEnv(1), "obs_delay", steps=steps, jitter=jitter)
    env.reset(seed=seed)
    last = 0.0
    for t in range(1, 25):
        obs, *_, _info = env.step(np.array([float(t)], dtype=np.float32))
        assert obs.dtype == np.float32 and obs.shape == (1,)
        assert max(t - steps - jitter, 0) <= obs[0] <= max(t - steps, 0)
        assert obs[0] >= last
        last = obs[0]


# -- delays beyond the episode ---------------------------------------------------------------


def _cartpole_vector(n: int, max_steps: int = 500):
    return gym.make_vec(
        "robustlab/ContinuousCartPole-v1", num_envs=n, vectorization_mode="vector_entry_point",
        max_episode_steps=max_steps,
    )  # fmt: skip


def test_the_delay_line_is_sized_by_the_episode_not_the_delay():
    from robustlab.wrappers.horizon import HorizonWarning

    with pytest.warns(HorizonWarning) as warned:
        env = wrap(_cartpole_vector(40), "obs_delay", steps=100_000_000)
    assert env.kernel.line.buffer.shape == (501, 40, 4)
    assert str(warned[0].message) == (
        "obs_delay: steps: a delay of 100000000 steps is longer than the episode (500 steps); "
        "expected at most 500"
    )
    with pytest.warns(HorizonWarning, match="steps \\+ jitter: a delay of 52 steps"):
        single = wrap(gym.make("robustlab/ContinuousCartPole-v1", max_episode_steps=30),
                      "obs_delay", steps=12, jitter=40)  # fmt: skip
    assert single.kernel.line.buffer.shape == (31, 1, 4)


@pytest.mark.filterwarnings("ignore::robustlab.wrappers.horizon.HorizonWarning")
@pytest.mark.parametrize("name", ["obs_delay", "action_delay"])
def test_a_delay_beyond_the_episode_behaves_as_one_of_the_episode_length(name):
    # Both deliver only the first sample (obs) or the initial action 0 within the episode.
    def run(steps):
        env = wrap(_cartpole_vector(6, max_steps=40), name, steps=steps)
        obs, _ = env.reset(seed=3)
        trace = [obs]
        for t in range(120):  # three episodes, across autoresets
            obs, *_ = env.step(np.full((6, 1), np.sin(t), dtype=np.float32))
            trace.append(obs)
        return np.array(trace)

    np.testing.assert_array_equal(run(10**6), run(40))


def test_no_limit_known_no_cap():
    env = wrap(EchoEnv(1), "obs_delay", steps=700)  # EchoEnv ends itself: no TimeLimit
    assert env.kernel.line.buffer.shape == (701, 1, 1)


def test_a_study_refuses_a_delay_longer_than_the_episode():
    from robustlab.study import StudyError, parse_study

    data = {
        "name": "late",
        "seeds": [0],
        "agents": [{"name": "lqr", "algo": "lqr"}],
        "sweeps": [{"perturbation": "obs_delay", "factor": "steps", "levels": [0, 100_000_000]}],
    }
    with pytest.raises(StudyError) as refused:
        parse_study(data, "late.toml")
    assert str(refused.value) == (
        "late.toml: sweeps[0].levels[1]: obs_delay: steps: a delay of 100000000 steps is longer "
        "than the episode (500 steps); expected at most 500"
    )
    short = {**data, "env": {"max_episode_steps": 20}}
    short["sweeps"] = [
        {"perturbation": "action_delay", "factor": "jitter", "levels": [3, 30],
         "arguments": {"steps": 2}}
    ]  # fmt: skip
    with pytest.raises(
        StudyError,
        match=r"sweeps\[0\]\.levels\[1\]: action_delay: steps \+ "
        r"jitter: a delay of 32 steps is longer than the episode \(20 steps\)",
    ):
        parse_study(short, "late.toml")
    short["sweeps"][0]["levels"] = [3, 18]
    parse_study(short, "late.toml")  # 2 + 18 = 20 steps: the episode's length, allowed


# -- delays in seconds -----------------------------------------------------------------------


def _trace(env, steps: int = 80, seed: int = 4):
    """Observations, rewards and delay infos of ``steps`` random actions, across autoresets."""
    obs, info = env.reset(seed=seed)
    trace = [(obs, 0.0, info.get("obs_delay"), info.get("action_delay"))]
    for action in np.random.default_rng(seed).uniform(-1, 1, (steps, 1)).astype(np.float32):
        obs, reward, terminated, truncated, info = env.step(action)
        trace.append((obs, reward, info.get("obs_delay"), info.get("action_delay")))
        if terminated or truncated:
            obs, info = env.reset()
    return trace


def _assert_same_trace(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x, y, strict=True):
            np.testing.assert_array_equal(u, v)


@pytest.mark.parametrize(
    ("in_seconds", "in_steps"),
    [
        ({"seconds": 0.06}, {"steps": 3}),
        ({"seconds": 0.02, "jitter_seconds": 0.04}, {"steps": 1, "jitter": 2}),
        ({"seconds": 0.1 + 0.2}, {"steps": 15}),  # 0.30000000000000004 s: 15 steps
        ({"seconds": 0}, {"steps": 0}),
    ],
)
def test_a_delay_in_seconds_is_that_delay_in_steps(in_seconds, in_steps):
    for name in ("obs_delay", "action_delay"):
        _assert_same_trace(_trace(single([(name, in_seconds)])), _trace(single([(name, in_steps)])))
        a, b = batched([(name, in_seconds)], 5), batched([(name, in_steps)], 5)
        np.testing.assert_array_equal(a.reset(seed=1)[0], b.reset(seed=1)[0])
        for act in np.random.default_rng(2).uniform(-1, 1, (60, 5, 1)).astype(np.float32):
            for u, v in zip(a.step(act), b.step(act), strict=True):
                if isinstance(u, dict):  # the delays in force, in steps (none at zero)
                    assert (name in u) == (name in v)
                    np.testing.assert_array_equal(u.get(name), v.get(name))
                else:
                    np.testing.assert_array_equal(u, v)


def test_seconds_use_the_envs_own_control_step():
    # the cart-pole's time_step, a batched cart-pole's, and gymnasium's unwrapped.dt
    env = wrap(gym.make("robustlab/ContinuousCartPole-v1", time_step=0.01), "obs_delay",
               seconds=0.06)  # fmt: skip
    assert env.kernel.delay_steps.tolist() == [6]
    envs = wrap(_cartpole_vector(3), "action_delay", seconds=0.06, jitter_seconds=0.02)
    assert envs.kernel.delay_steps.tolist() == [3, 3, 3] and envs.kernel.spread.tolist() == [2] * 3
    pendulum = wrap(gym.make("Pendulum-v1"), "obs_delay", seconds=0.1)  # dt = 0.05 s
    assert pendulum.kernel.delay_steps.tolist() == [2]
    vector = gym.make_vec("Pendulum-v1", num_envs=2, vectorization_mode="sync")
    assert wrap(vector, "action_delay", seconds=0.15).kernel.delay_steps.tolist() == [3, 3]


def test_info_reports_the_delay_in_steps():
    env = wrap(gym.make("robustlab/ContinuousCartPole-v1"), "obs_delay", seconds=0.06)
    env.reset(seed=0)
    for t in range(1, 8):
        *_, info = env.step(np.zeros(1, dtype=np.float32))
        assert info["obs_delay"] == min(t, 3)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            {"seconds": 0.03},
            "obs_delay: seconds: 0.03 s is not a whole number of control steps of 0.02 s "
            "(1.5 steps); expected a multiple of 0.02 s, such as 0.02 s (1 step) or 0.04 s "
            "(2 steps)",
        ),
        (
            {"seconds": 0.005},
            "obs_delay: seconds: 0.005 s is not a whole number of control steps of 0.02 s "
            "(0.25 steps); expected a multiple of 0.02 s, such as 0 s (0 steps) or 0.02 s "
            "(1 step)",
        ),
        (
            {"seconds": 0.0600001},
            "obs_delay: seconds: 0.0600001 s is not a whole number of control steps of 0.02 s "
            "(3.000005 steps); expected a multiple of 0.02 s, such as 0.06 s (3 steps) or 0.08 s "
            "(4 steps)",
        ),
        (
            {"steps": 2, "jitter_seconds": 0.05},
            "obs_delay: jitter_seconds: 0.05 s is not a whole number of control steps of 0.02 s "
            "(2.5 steps); expected a multiple of 0.02 s, such as 0.04 s (2 steps) or 0.06 s "
            "(3 steps)",
        ),
    ],
)
def test_a_time_that_is_not_a_whole_number_of_steps_is_refused_not_rounded(args, message):
    with pytest.raises(PerturbationError) as err:
        single([("obs_delay", args)])
    assert str(err.value) == message
    with pytest.raises(PerturbationError) as err:
        batched([("obs_delay", args)], 4)
    assert str(err.value) == message


def test_an_env_without_a_control_step_refuses_seconds():
    with pytest.raises(PerturbationError) as err:
        wrap(EchoEnv(1), "action_delay", seconds=0.04)
    assert str(err.value) == (
        "action_delay: seconds: a time in seconds needs the env's control step (the "
        "cart-pole's time_step, or gymnasium's unwrapped.dt), and EchoEnv has neither; give "
        "steps instead"
    )
    with pytest.raises(PerturbationError, match="^obs_delay: jitter_seconds: a time in seconds"):
        wrap(echo_vector(2, dims=1), "obs_delay", steps=1, jitter_seconds=0.02)
    assert wrap(EchoEnv(1), "obs_delay", seconds=0.0).identity  # zero needs no step


def test_slots_with_different_control_steps_refuse_seconds():
    envs = _cartpole_vector(2)
    envs.unwrapped.params.time_step[1] = 0.01
    with pytest.raises(PerturbationError) as err:
        wrap(envs, "obs_delay", seconds=0.04)
    assert (
        str(err.value) == "obs_delay: the env's slots have different control steps (0.01, 0.02 s)"
    )
    assert wrap(envs, "obs_delay", steps=2).kernel.delay_steps.tolist() == [2, 2]


def test_a_config_in_seconds_rebuilds_from_what_it_records():
    from robustlab.wrappers.latency import DelayConfig

    cfg = DelayConfig.model_validate({"seconds": 0.06, "jitter_seconds": 0.02})
    assert DelayConfig.model_validate(cfg.model_dump()) == cfg
    assert cfg.in_steps(0.02) == (3, 1) and cfg.in_steps(0.01) == (6, 2)
    env = wrap(gym.make("robustlab/ContinuousCartPole-v1"), "obs_delay", config=cfg)
    _assert_same_trace(_trace(env.spec.make()), _trace(env))


def test_a_sweep_over_seconds_groups_like_one_over_steps():
    from robustlab.wrappers import apply_perturbation_groups

    def run(stacks):
        envs = apply_perturbation_groups(_cartpole_vector(4 * len(stacks)), stacks, 4)
        obs, _ = envs.reset(seed=list(range(4)) * len(stacks))
        trace = [obs]
        for act in np.random.default_rng(0).uniform(-1, 1, (50, len(obs), 1)):
            trace.append(envs.step(act.astype(np.float32))[0])
        return np.array(trace)

    seconds = [[("obs_delay", {"seconds": s})] for s in (0, 0.02, 0.06, 0.12)]
    steps = [[("obs_delay", {"steps": k})] for k in (0, 1, 3, 6)]
    np.testing.assert_array_equal(run(seconds), run(steps))


def test_a_study_refuses_seconds_that_are_not_whole_steps():
    from robustlab.study import StudyError, parse_study

    data = {
        "name": "units",
        "seeds": [0],
        "agents": [{"name": "lqr", "algo": "lqr"}],
        "sweeps": [{"perturbation": "obs_delay", "factor": "seconds",
                    "levels": [0, 0.02, 0.03]}],
    }  # fmt: skip
    with pytest.raises(StudyError) as refused:
        parse_study(data, "units.toml")
    assert str(refused.value) == (
        "units.toml: sweeps[0].levels[2]: obs_delay: seconds: 0.03 s is not a whole number of "
        "control steps of 0.02 s (1.5 steps); expected a multiple of 0.02 s, such as 0.02 s "
        "(1 step) or 0.04 s (2 steps)"
    )
    # the env's own step decides: 0.03 s is 3 steps of a 0.01 s cart-pole
    parse_study({**data, "env": {"params": {"time_step": 0.01}}}, "units.toml")
    # the horizon check sees the resolved steps: 20 s is 1000 steps of a 500-step episode
    data["sweeps"][0]["levels"] = [0, 20]
    with pytest.raises(StudyError) as refused:
        parse_study(data, "units.toml")
    assert str(refused.value) == (
        "units.toml: sweeps[0].levels[1]: obs_delay: seconds: a delay of 1000 steps is longer "
        "than the episode (500 steps); expected at most 500"
    )
    training = {**data, "sweeps": []}
    training["agents"] = [
        {"name": "ppo", "algo": "ppo", "timesteps": 64,
         "train_perturbations": [{"name": "action_delay", "arguments": {"seconds": 0.07}}]}
    ]  # fmt: skip
    with pytest.raises(StudyError, match=r"^units.toml: agents\[0\]\.train_perturbations\[0\]: "
                       r"action_delay: seconds: 0.07 s is not a whole number"):  # fmt: skip
        parse_study(training, "units.toml")


def test_a_study_sweeps_seconds_with_the_rows_of_the_same_sweep_in_steps(tmp_path):
    import pandas as pd

    from robustlab import run_study

    def study(name: str, factor: str, levels: list) -> Path:
        path = tmp_path / f"{name}.toml"
        path.write_text(
            f'name = "{name}"\nseeds = [0]\n[[agents]]\nname = "lqr"\nalgo = "lqr"\n'
            f"[eval]\nepisodes = 6\n"
            f'[[sweeps]]\nname = "delay"\nperturbation = "obs_delay"\nfactor = "{factor}"\n'
            f"levels = {levels}\n"
        )
        run = run_study(path, runs_root=tmp_path / "runs", reports_root=None, workers=1,
                        quiet=True)  # fmt: skip
        rows = pd.read_parquet(run / "episodes.parquet")
        return rows[rows.condition == "delay"]

    seconds = study("in_seconds", "seconds", [0.0, 0.04, 0.12, 0.2])
    steps = study("in_steps", "steps", [0, 2, 6, 10])
    assert sorted(seconds.level.unique()) == [0.0, 0.04, 0.12, 0.2]
    columns = ["episode", "return", "length", "success", "failure"]
    for a, b in zip((0.0, 0.04, 0.12, 0.2), (0, 2, 6, 10), strict=True):
        pd.testing.assert_frame_equal(
            seconds.loc[seconds.level == a, columns].reset_index(drop=True),
            steps.loc[steps.level == b, columns].reset_index(drop=True),
        )
    assert seconds.loc[seconds.level == 0.2, "success"].mean() < 1  # 10 steps break LQR


@pytest.mark.parametrize("path", ["compiled", "uncompiled"])
@pytest.mark.parametrize("fixed", [0, 1, 3])
def test_one_delay_for_every_slot_gives_what_the_per_slot_path_gives(path, fixed):
    # delay_rows copies whole rows when every slot has the same delay and no jitter; the
    # per-slot path (``fixed < 0``: each slot reads at its own ``steps``) is the reference.
    from robustlab.envs import compiled
    from robustlab.wrappers import latency

    kernels = latency.COMPILED if path == "compiled" else latency.PLAIN
    n, length, dims = 9, 4, 4
    rng = np.random.default_rng(fixed)
    keys, spread = np.zeros(n, dtype=np.uint64), np.zeros(n, dtype=np.uint64)
    elapsed, steps = rng.integers(0, 6, n), np.full(n, fixed)
    start = rng.standard_normal((length, n, dims)).astype(np.float32)
    samples = rng.standard_normal((5, n, dims)).astype(np.float32)
    runs = []
    for f in (fixed, -1):
        buffer, out, delay = start.copy(), np.empty((n, dims), np.float32), np.empty(n, np.int64)
        run = []
        for head, below in zip((1, 2, 3, 0, 1), samples, strict=True):
            compiled.call(
                kernels.delay_rows, keys, elapsed, steps, spread, delay, delay, f, False,
                buffer, head, below, out,
            )  # fmt: skip
            run.append((buffer.copy(), out.copy(), delay.copy()))
        runs.append(run)
    for mine, theirs in zip(*runs, strict=True):
        for a, b in zip(mine, theirs, strict=True):
            np.testing.assert_array_equal(a, b)
