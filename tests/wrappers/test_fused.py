"""A fusable stack stepped in one compiled call equals its layers stepped one by one: the
observations, rewards, dones and infos, bit for bit, across autoresets, and every layer's state
after each step (so resets and unfused steps go on from it). Stacks that cannot fuse step
through their wrappers unchanged."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from robustlab.envs import compiled
from robustlab.wrappers import (
    PERTURBATIONS,
    apply_perturbation_groups,
    apply_perturbations,
    fused,
)
from tests.conformance.cases import CASES
from tests.wrappers.test_kernel_compiled import _assert_same

N, STEPS, MAX_STEPS = 6, 40, 12
ENV_ID = "robustlab/ContinuousCartPole-v1"
NOISE = ("sensor_noise", {"std": [0.05, 0.0, 0.02, 0.1]})
NOISE_ALL = ("sensor_noise", {"std": 0.05})
DELAY = ("obs_delay", {"steps": 2})
JITTER = ("obs_delay", {"steps": 2, "jitter": 2})
RAMP = {"schedule": "ramp", "start": 1.0, "end": 1.5, "duration": 0.1}
STEP_UP = {"schedule": "step", "start": 1.0, "end": 2.0, "time": 0.06}
DRIFT = (
    "drift",
    {
        "parameters": {
            "pole_half_length": RAMP,
            "cart_mass": STEP_UP,
            "gravity": {"schedule": "constant", "value": 9.0, "relative": False},
        }
    },
)
SINE = {"schedule": "sine", "mean": 1.0, "amplitude": 0.4, "period": 0.1, "phase": 0.3}
ACTION_NOISE = ("action_noise", {"std": 4.0})
PUSH = ("push", {"force": 15.0, "rate": 8.0, "duration": 0.04})
FORCE_DRIFT = ("drift", {"parameters": {"force_max": {**RAMP, "end": 0.5}}})


class Groups(list):
    """Stacks of the same layers for groups of slots (``N / len(self)`` slots each)."""


FUSABLE = {
    "sine_drift": [("drift", {"parameters": {"pole_half_length": SINE, "cart_mass": RAMP}})],
    "noise": [NOISE_ALL],
    "noise_some_dims": [NOISE],
    "delay": [DELAY],
    "jitter": [JITTER],
    "drift": [DRIFT],
    "noise+delay+drift": [NOISE, DELAY, DRIFT],
    "drift+delay+noise": [DRIFT, JITTER, NOISE_ALL],
    "delay+noise": [DELAY, NOISE],
    "benchmark": [NOISE_ALL, DELAY, ("drift", {"parameters": {"pole_half_length": RAMP}})],
    "action_noise": [ACTION_NOISE],
    "push": [PUSH],
    "push_fixed_times": [("push", {"force": 8.0, "times": [0.02, 0.1], "direction": "left"})],
    # slot groups, as a search round runs its probes: each probe's own layer at its level and
    # the other searches' layers at their nominal (action noise at std 0 passes actions down)
    "search_padding": Groups(
        [
            [NOISE_ALL, ("action_noise", {"std": 0.0}), ("push", {"force": 0.0})],
            [("sensor_noise", {"std": 0.0}), ACTION_NOISE, ("push", {"force": 0.0})],
            [("sensor_noise", {"std": 0.0}), ("action_noise", {"std": 0.0}), PUSH],
        ]
    ),
    # force_max drifts: action noise reads it after the drift below it has written this step's
    # value, and before a drift above it does
    "force_drift+action_noise": [FORCE_DRIFT, ACTION_NOISE, NOISE_ALL],
    "action_noise+force_drift": [ACTION_NOISE, PUSH, FORCE_DRIFT, JITTER],
}


def _make(stack, discrete: bool = False):
    env_id = "robustlab/CartPole-v1" if discrete else ENV_ID
    envs = gym.make_vec(
        env_id, num_envs=N, vectorization_mode="vector_entry_point", max_episode_steps=MAX_STEPS
    )
    if isinstance(stack, Groups):
        return apply_perturbation_groups(envs, list(stack), N // len(stack))
    return apply_perturbations(envs, stack)


def _layers(env):
    out = []
    while hasattr(env, "kernel"):
        out.append(env)
        env = env.env
    return out, env


def _state(env) -> dict:
    """Every piece of state a layer or the env keeps between steps."""
    layers, base = _layers(env)
    state = {
        "env": (base._rows.copy(), base.episode_keys.copy(), base.elapsed_steps.copy(),
                base._needs_reset.copy()),
        "params": {k: v.copy() for k, v in vars(base.params).items() if isinstance(v, np.ndarray)},
    }  # fmt: skip
    for i, layer in enumerate(layers):
        k = layer.kernel
        entry = {
            "keys": k.keys.copy(),
            "elapsed": k.elapsed.copy(),
            "pending": layer._pending.copy(),
            "ended_here": layer._ended_here.copy(),
            "last_obs": layer._last_obs.copy(),
        }
        for name in ("noise", "delay", "invalid"):
            if hasattr(k, name):
                entry[name] = np.array(getattr(k, name))
        if hasattr(k, "line"):
            entry["line"] = (k.line.buffer.copy(), np.array(k.line.head))
        if hasattr(k, "values"):
            entry["values"] = {n: np.array(v) for n, v in k.values.items()}
            entry["base"] = {n: np.array(v) for n, v in k.base.items()}
        state[f"layer{i}"] = entry
    return state


def _fused(on: bool, call):
    before = fused.is_fused()
    fused.use_fused(on)
    try:
        return call()
    finally:
        fused.use_fused(before)


def _rollout_equal(stack, policy: str = "random", discrete: bool = False, seed: int = 3):
    mine, theirs = _make(stack, discrete), _make(stack, discrete)
    _assert_same(mine.reset(seed=seed), theirs.reset(seed=seed), "reset")
    rng = np.random.default_rng(seed)
    ends = 0
    for t in range(STEPS):
        if discrete:
            action = rng.integers(2, size=N)
        elif policy == "random":
            action = rng.uniform(-1, 1, (N, 1)).astype(np.float32)
        else:
            action = np.zeros((N, 1), np.float32)
        a = _fused(True, lambda x=action: mine.step(x))
        b = _fused(False, lambda x=action: theirs.step(x))
        _assert_same(a, b, f"step {t}")
        _assert_same(_state(mine), _state(theirs), f"state after step {t}")
        ends += int((a[2] | a[3]).sum())
    assert ends > 0, "the rollout should autoreset some slots"
    return mine


@pytest.mark.parametrize("case", list(FUSABLE))
def test_a_fusable_stack_runs_fused(case):
    envs = _make(FUSABLE[case])
    envs.reset(seed=0)
    envs.step(np.zeros((N, 1), np.float32))
    assert isinstance(envs._fused, fused.FusedStack)


@pytest.mark.parametrize("case", list(FUSABLE))
@pytest.mark.parametrize("path", [True, False], ids=["compiled", "uncompiled"])
def test_fused_equals_the_layers_one_by_one(case, path):
    before = compiled.is_compiled()
    compiled.use_compiled(path)
    try:
        _rollout_equal(FUSABLE[case])
    finally:
        compiled.use_compiled(before)


def test_fused_equals_layers_on_the_discrete_cart_pole():
    _rollout_equal([NOISE, JITTER, DRIFT], discrete=True)


@pytest.mark.parametrize("path", [True, False], ids=["compiled", "uncompiled"])
def test_a_bad_discrete_action_reaching_the_fused_step_changes_nothing(path, monkeypatch):
    # The layers' own check refuses it first; behind it, the compiled pass refuses it too,
    # before any layer has counted the step.
    envs = _make([NOISE, JITTER, DRIFT], discrete=True)
    envs.reset(seed=5)
    envs.step(np.ones(N, dtype=np.int64))
    stack = envs._fused
    monkeypatch.setattr(stack, "_check_actions", lambda actions, space, n: np.asarray(actions))
    before = _state(envs)
    bad = np.ones(N, dtype=np.int64)
    bad[3] = 2
    was = compiled.is_compiled()
    compiled.use_compiled(path)
    try:
        with pytest.raises(ValueError, match="expected 0 or 1 for the discrete cart-pole, got 2"):
            envs.step(bad)
    finally:
        compiled.use_compiled(was)
    _assert_same(_state(envs), before, "after the refused step")


def test_a_masked_reset_after_fused_steps_equals_the_unfused_one():
    stack = FUSABLE["noise+delay+drift"]
    mine, theirs = _make(stack), _make(stack)
    mine.reset(seed=1), theirs.reset(seed=1)
    for _ in range(5):
        a = np.full((N, 1), 0.3, np.float32)
        _fused(True, lambda x=a: mine.step(x)), _fused(False, lambda x=a: theirs.step(x))
    mask = {"reset_mask": np.arange(N) % 2 == 0}
    _assert_same(mine.reset(options=mask), theirs.reset(options=mask), "masked reset")
    for t in range(5):
        a = np.full((N, 1), -0.2, np.float32)
        _assert_same(
            _fused(True, lambda x=a: mine.step(x)), _fused(False, lambda x=a: theirs.step(x)), t
        )


def test_fused_steps_mixed_with_layered_steps_and_inner_resets_equal_the_layers():
    # The fused stack binds its layers' arrays once; steps taken layer by layer in between, a
    # reset of the whole stack and one of an inner layer alone (each gives its kernels copies of
    # their arrays) must not leave it stepping arrays its layers no longer use.
    stack = [NOISE_ALL, ACTION_NOISE, PUSH, FORCE_DRIFT, JITTER]
    mine, theirs = _make(stack), _make(stack)
    _assert_same(mine.reset(seed=2), theirs.reset(seed=2), "reset")
    rng = np.random.default_rng(2)
    for t in range(STEPS):
        if t == 15:
            _assert_same(mine.reset(seed=9), theirs.reset(seed=9), "stack reset")
        if t == 25:
            mask = {"reset_mask": np.arange(N) % 3 == 0}
            _assert_same(mine.env.env.reset(options=mask), theirs.env.env.reset(options=mask),
                         "inner reset")  # fmt: skip
        action = rng.uniform(-1, 1, (N, 1)).astype(np.float32)
        a = _fused(t % 4 != 1, lambda x=action: mine.step(x))
        b = _fused(False, lambda x=action: theirs.step(x))
        _assert_same(a, b, f"step {t}")
        _assert_same(_state(mine), _state(theirs), f"state after step {t}")
    assert isinstance(mine._fused, fused.FusedStack)


@pytest.mark.parametrize(
    "case", sorted(set(CASES) - {"bare", "sensor_noise", "obs_delay", "action_noise", "push"})
)
def test_stacks_without_a_compiled_stage_fall_back_to_their_wrappers(case):
    stack = CASES[case] + [NOISE]  # a fusable layer on top changes nothing
    envs = _make(stack)
    envs.reset(seed=0)
    envs.step(np.zeros((N, 1), np.float32))
    assert envs._fused is False


def test_every_registry_perturbation_is_fused_or_falls_back():
    fusable = {"sensor_noise", "obs_delay", "drift", "action_noise", "push"}
    assert fusable <= set(PERTURBATIONS)
    # drift fuses only with schedules that stay valid (CASES' drift ramps to an invalid length)
    for name in PERTURBATIONS:
        stack = CASES[name] if name in CASES else []
        envs = _make(stack)
        envs.reset(seed=0)
        envs.step(np.zeros((N, 1), np.float32))
        expected = name in fusable - {"drift"}
        assert isinstance(getattr(envs, "_fused", False), fused.FusedStack) == expected, name


def test_the_layers_and_the_fused_step_run_one_implementation():
    from robustlab.wrappers import actuator, disturbance, latency, plant, sensor

    assert fused.add_noise is sensor.add_noise
    assert fused.delay_rows is latency.delay_rows
    assert fused.schedule_value is plant.schedule_value
    assert fused.add_action_noise is actuator.add_action_noise
    assert fused.push_forces is disturbance.push_forces
    # and the uncompiled fused step calls the stages' own uncompiled twins
    plain = fused.PLAIN.after_physics.__globals__
    assert plain["add_noise"] is sensor.PLAIN.add_noise
    assert plain["delay_rows"] is latency.PLAIN.delay_rows
    before = fused.PLAIN.before_physics.__globals__
    assert before["schedule_value"] is plant.PLAIN.schedule_value
    assert before["add_action_noise"] is actuator.PLAIN.add_action_noise
    assert before["push_forces"] is disturbance.PLAIN.push_forces


def test_a_changed_dependency_empties_the_stale_disk_cache(monkeypatch):
    # numba's cache does not see edits of the modules a compiled function calls into: a hash
    # of their sources beside the cache decides, and a mismatch flushes the module's caches.
    from robustlab import streams

    flushed = []
    caches = [fused.fused_step._cache, fused.after_physics._cache]
    for cache in caches:
        monkeypatch.setattr(cache, "flush", lambda c=cache: flushed.append(c))
    stamp = Path(caches[0].cache_path) / "robustlab.wrappers.fused.dependencies"
    good = stamp.read_text() if stamp.exists() else None
    try:
        stamp.write_text("stale")
        compiled.refresh_caches(vars(fused), streams, compiled)
        assert set(map(id, caches)) <= set(map(id, flushed))
        flushed.clear()
        compiled.refresh_caches(vars(fused), streams, compiled)  # the hash is current now
        assert flushed == []
    finally:
        if good is not None:
            stamp.write_text(good)


def _data_arrays(result) -> list[np.ndarray]:
    """A step's observations, rewards, dones and info values (not the info masks, which the
    layers share from step to step, fused or not)."""
    obs, reward, terminated, truncated, info = result
    arrays = [obs, reward, terminated, truncated]
    for key, value in info.items():
        items = value.items() if isinstance(value, dict) else [(key, value)]
        arrays += [v for k, v in items if not k.startswith("_")]
    return arrays


@pytest.mark.parametrize("case", ["benchmark", "drift+delay+noise", "noise", "drift"])
def test_what_a_fused_step_returns_is_the_users_to_keep_and_change(case):
    # The fused stack reuses its inner arrays from step to step; none of them may be what it
    # hands out: every step's results are new arrays, and a user who writes into the
    # observations, rewards and dones changes nothing after (infos are the user's to keep,
    # not to change: a delay's info is also its state, fused or not).
    stack = FUSABLE[case]
    mine, theirs = _make(stack), _make(stack)
    mine.reset(seed=4), theirs.reset(seed=4)
    rng = np.random.default_rng(4)
    kept = []
    for t in range(STEPS):
        action = rng.uniform(-1, 1, (N, 1)).astype(np.float32)
        a = _fused(True, lambda x=action: mine.step(x))
        b = _fused(False, lambda x=action: theirs.step(x))
        _assert_same(a, b, f"step {t}")
        _assert_same(_state(mine), _state(theirs), f"state after step {t}")
        arrays = _data_arrays(a)
        for earlier in kept:
            assert not any(np.shares_memory(x, y) for x in arrays for y in earlier), t
        kept.append(arrays)
        for x in arrays[:4]:
            x[...] = 7
