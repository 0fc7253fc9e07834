"""The plant interface on the loopback: lockstep equals the in-process twin bit for bit,
realtime records its deadlines and latencies, and a killed server is a recorded failure."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import pytest

import robustlab  # noqa: F401  (registers the ids)
from robustlab.plant import (
    CONNECTION_LOST,
    PlantConnectionError,
    PlantServer,
    RemotePlantEnv,
)
from robustlab.plant.protocol import bounds, unbounds

TWIN = "robustlab/LabCartPoleTwin-v0"


@pytest.fixture
def lockstep():
    server = PlantServer(lambda: gym.make(TWIN, preset="real"))
    server.start()
    yield server
    server.shutdown()


def _actions(n: int) -> np.ndarray:
    return np.random.default_rng(0).uniform(-0.4, 0.4, (n, 1)).astype(np.float32)


def test_lockstep_episodes_equal_the_in_process_twin_bit_for_bit(lockstep):
    remote = RemotePlantEnv(*lockstep.address)
    local = gym.make(TWIN, preset="real")
    assert remote.observation_space == local.observation_space
    assert remote.action_space == local.action_space
    for seed in (0, 1):
        r_obs, r_info = remote.reset(seed=seed)
        l_obs, l_info = local.reset(seed=seed)
        np.testing.assert_array_equal(r_obs, l_obs)
        assert r_info["episode_key"] == int(l_info["episode_key"])
        for action in _actions(120):
            r = remote.step(action)
            l_ = local.step(action)
            np.testing.assert_array_equal(r[0], l_[0])
            assert r[1:4] == l_[1:4]
            assert (r[4]["voltage"], r[4]["force"]) == (l_[4]["voltage"], l_[4]["force"])
            assert r[4].get("failure") == l_[4].get("failure")
            if r[2] or r[3]:
                assert r[4]["deadline_misses"] == 0
                break
    remote.close()


def test_realtime_records_deadlines_and_latencies():
    server = PlantServer(lambda: gym.make(TWIN), mode="realtime")
    server.start()
    env = RemotePlantEnv(*server.address)
    assert env.mode == "realtime" and env.time_step == 0.02
    env.reset(seed=0)
    stamps, infos = [], []
    for k, action in enumerate(_actions(12)):
        if k == 6:
            time.sleep(0.05)  # the controller stalls: this step's deadline is missed
        _, _, terminated, _, info = env.step(action)
        stamps.append(info["plant_time"])
        infos.append(info)
        assert not terminated
    env.close()
    server.shutdown()
    # Paced by the wall clock at 50 Hz, not as fast as asked: the schedule only moves forward,
    # so 12 steps span at least 11 periods (less one step's own compute time).
    assert stamps[-1] - stamps[0] > 11 * 0.02 - 0.015
    # The stalled step is a missed deadline (a busy machine may miss others too).
    assert infos[6]["missed_deadline"] and infos[6]["late_s"] > 0.02
    assert all(i["late_s"] > 0 for i in infos if i["missed_deadline"])
    assert all(i["latency_s"] > 0 for i in infos)


def test_killing_the_server_mid_episode_records_a_failure():
    proc = subprocess.Popen(
        [sys.executable, "-m", "robustlab.plant.server", "--port", "0"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stdout.readline()
        port = int(line.split()[3].rsplit(":", 1)[1])
        env = gym.wrappers.TimeLimit(RemotePlantEnv("127.0.0.1", port, timeout=2.0), 500)
        env.reset(seed=0)
        finished = []
        for action in _actions(5):
            finished.append(env.step(action))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        obs, reward, terminated, truncated, info = env.step(_actions(1)[0])
        assert terminated and not truncated and reward == 0.0
        assert info["failure"] == CONNECTION_LOST
        np.testing.assert_array_equal(obs, finished[-1][0])  # the last observation it had
        # the next episode cannot reach the plant: recorded as lost at once, nothing raised
        _, info = env.reset(seed=1)
        assert info["failure"] == CONNECTION_LOST and "no plant at 127.0.0.1" in info["error"]
        _, _, terminated, _, info = env.step(_actions(1)[0])
        assert terminated and info["failure"] == CONNECTION_LOST
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


def test_bounds_travel_as_json_and_a_missing_plant_is_named():
    low = np.array([-1.0, -np.inf], dtype=np.float32)
    assert bounds(low) == [-1.0, None]
    np.testing.assert_array_equal(unbounds(bounds(low), -1), low)
    with pytest.raises(PlantConnectionError, match="no plant at 127.0.0.1:9"):
        RemotePlantEnv("127.0.0.1", 9, timeout=0.5)
    with pytest.raises(ValueError, match="mode: expected 'lockstep' or 'realtime'"):
        PlantServer(lambda: gym.make(TWIN), mode="fast")


class _CrashAfter(gym.Wrapper):
    """A plant process that dies after ``steps`` steps (its connection closes mid-episode)."""

    def __init__(self, env, steps):
        super().__init__(env)
        self.left = steps

    def step(self, action):
        self.left -= 1
        if self.left < 0:
            raise ConnectionResetError("the plant process died")
        return self.env.step(action)


def test_an_evaluation_keeps_its_finished_episodes_when_a_plant_dies():
    from robustlab.study.evaluate import evaluate

    # the third client's plant dies after 10 steps; later clients (reconnections) live on
    crash_at = itertools.chain([1000, 1000, 10], itertools.repeat(1000))
    server = PlantServer(lambda: _CrashAfter(gym.make(TWIN, max_episode_steps=30), next(crash_at)))
    server.start()

    class Hold:  # a policy that pushes nothing: 30 steps survive from the small initial states
        def act(self, obs, deterministic=True):
            return np.zeros((len(obs), 1), dtype=np.float32)

        def reset(self, mask=None):
            pass

        def seed(self, seed):
            pass

    def make(n):
        return gym.vector.SyncVectorEnv(
            [lambda: RemotePlantEnv(*server.address, timeout=2.0) for _ in range(n)]
        )

    try:
        rows = evaluate(Hold(), make, 3, seed=0)
    finally:
        server.shutdown()
    assert len(rows) == 3
    lost = rows[rows["failure"] == CONNECTION_LOST]
    assert len(lost) == 1 and int(lost["length"].iloc[0]) == 11
    assert (rows.loc[rows["failure"] != CONNECTION_LOST, "length"] == 30).all()


def test_a_realtime_evaluation_puts_deadline_misses_and_latencies_in_its_rows():
    from robustlab.study.environments import make_envs
    from robustlab.study.evaluate import evaluate
    from robustlab.study.spec import EnvSpec

    server = PlantServer(lambda: gym.make(TWIN, max_episode_steps=15), mode="realtime")
    server.start()

    class StallOnce:  # a controller that stalls once, at step 5: that deadline is missed
        steps = 0

        def act(self, obs, deterministic=True):
            self.steps += 1
            if self.steps == 5:
                time.sleep(0.06)
            return np.zeros((len(obs), 1), dtype=np.float32)

        def reset(self, mask=None):
            pass

        def seed(self, seed):
            pass

    def make(n):
        return gym.vector.SyncVectorEnv(
            [lambda: RemotePlantEnv(*server.address, timeout=2.0) for _ in range(n)]
        )

    try:
        rows = evaluate(StallOnce(), make, 2, seed=0)
    finally:
        server.shutdown()
    assert (rows["length"] == 15).all()
    assert (rows["deadline_misses"] >= 1).all() and (rows["deadline_misses"] <= 15).all()
    assert (rows["latency_mean_s"] > 0).all()
    assert (rows["latency_max_s"] >= rows["latency_mean_s"]).all()
    # in simulation nothing is measured: no deadline missed, latencies NaN
    sim = evaluate(
        StallOnce(), lambda n: make_envs(EnvSpec(id=TWIN, max_episode_steps=15), n), 2, 0
    )
    assert (sim["deadline_misses"] == 0).all() and sim["latency_mean_s"].isna().all()
    assert sim["latency_max_s"].isna().all()
