"""A gymnasium env that is a plant in another process, reached over the plant interface.

Point it at the twin's server (``python -m robustlab.plant.server``) or at a rig's bridge that
speaks :mod:`robustlab.plant.protocol`. Every step records the measured round trip and whether
the plant reported a missed deadline; a lost connection ends the episode as a failure
(``info["failure"] = "connection_lost"``), and the next ``reset`` connects again; a reset that
cannot reach the plant starts an episode that its first step ends the same way (so a running
evaluation records failures and keeps every finished episode). Only the constructor raises
:class:`PlantConnectionError` when there is no plant at all.
"""

from __future__ import annotations

import socket
import time
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from robustlab.plant.protocol import connect, receive, send, unbounds

CONNECTION_LOST = "connection_lost"
"""``info["failure"]`` of an episode the plant's connection ended."""


def _numbers(info: dict[str, Any]) -> dict[str, Any]:
    """JSON's integers back as numpy's where int64 cannot hold them (64-bit episode keys are
    ``np.uint64``, as robustlab's envs give them, so gymnasium's vector envs can batch them)."""
    return {k: np.uint64(v) if isinstance(v, int) and v >= 2**63 else v for k, v in info.items()}


class PlantConnectionError(ConnectionError):
    """The plant could not be reached at all (at construction or reset)."""


class RemotePlantEnv(gym.Env[np.ndarray, np.ndarray]):
    """The plant at ``host:port`` as a gymnasium ``Env``.

    Args:
        host, port: the plant server's address.
        timeout: longest wait for one reply, s; a longer silence is a lost connection.

    Step info: ``latency_s`` (round trip of this step, s), ``plant_time`` (the plant's clock at
    the observation, s), ``missed_deadline`` (bool) and ``late_s`` (s), beside the plant's own
    keys. The info of an episode's last step also holds ``deadline_misses`` (count),
    ``latency_mean_s`` and ``latency_max_s`` over the episode.

    Example:
        >>> from robustlab.plant import PlantServer, RemotePlantEnv
        >>> import gymnasium as gym, robustlab
        >>> server = PlantServer(lambda: gym.make("robustlab/LabCartPoleTwin-v0"))
        >>> _ = server.start()
        >>> env = RemotePlantEnv(*server.address)
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape
        (4,)
        >>> env.close(); server.shutdown()
    """

    metadata = {"render_modes": []}

    def __init__(self, host: str = "127.0.0.1", port: int = 5555, timeout: float = 5.0):
        self.host, self.port, self.timeout = host, int(port), float(timeout)
        self._sock: socket.socket | None = None
        self._stream: Any = None
        hello = self._open()
        self.time_step = float(hello["time_step"])
        """The plant's control period, s."""
        self.mode = str(hello["mode"])
        """The plant server's mode, ``"lockstep"`` or ``"realtime"``."""
        self.observation_space = spaces.Box(
            unbounds(hello["obs_low"], -1), unbounds(hello["obs_high"], 1), dtype=np.float32
        )
        self.action_space = spaces.Box(
            unbounds(hello["act_low"], -1), unbounds(hello["act_high"], 1), dtype=np.float32
        )
        self.metadata = {**self.metadata, "render_fps": round(1 / self.time_step)}
        self._last_obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        self._latencies: list[float] = []
        self._misses = 0

    def _open(self) -> dict[str, Any]:
        try:
            self._sock = connect(self.host, self.port, self.timeout)
            self._stream = self._sock.makefile("rwb")
            return self._request({"op": "hello"})
        except (OSError, ConnectionError) as error:
            self._drop()
            raise PlantConnectionError(f"no plant at {self.host}:{self.port} ({error})") from None

    def _request(self, message: dict[str, Any]) -> dict[str, Any]:
        send(self._stream, message)
        reply = receive(self._stream)
        if not reply.get("ok", False):
            raise ConnectionError(f"the plant refused {message.get('op')!r}: {reply.get('error')}")
        return reply

    def _drop(self) -> None:
        for thing in (self._stream, self._sock):
            if thing is not None:
                try:
                    thing.close()
                except OSError:
                    pass
        self._stream = self._sock = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._latencies, self._misses = [], 0
        try:
            if self._sock is None:
                self._open()
            reply = self._request({"op": "reset", "seed": seed})
        except (OSError, ConnectionError) as error:
            # Recorded, not raised: the episode starts lost and its first step ends it, so an
            # evaluation that was running keeps every episode it finished.
            self._drop()
            return self._last_obs.copy(), {"failure": CONNECTION_LOST, "error": str(error)}
        self._last_obs = np.asarray(reply["obs"], dtype=np.float32)
        return self._last_obs.copy(), {**_numbers(reply["info"]), "plant_time": reply["t"]}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._sock is None:
            return self._lost("not connected")
        sent = time.monotonic()
        try:
            reply = self._request({"op": "step", "action": np.asarray(action).ravel().tolist()})
        except (OSError, ConnectionError, ValueError) as error:
            self._drop()
            return self._lost(str(error))
        latency = time.monotonic() - sent
        self._latencies.append(latency)
        self._misses += bool(reply["missed"])
        self._last_obs = np.asarray(reply["obs"], dtype=np.float32)
        info = {
            **_numbers(reply["info"]),
            "latency_s": latency,
            "plant_time": reply["t"],
            "missed_deadline": bool(reply["missed"]),
            "late_s": float(reply["late"]),
        }
        terminated, truncated = bool(reply["terminated"]), bool(reply["truncated"])
        if terminated or truncated:
            info.update(self._episode_summary())
        return self._last_obs.copy(), float(reply["reward"]), terminated, truncated, info

    def _lost(self, why: str) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        info = {"failure": CONNECTION_LOST, "error": why, **self._episode_summary()}
        return self._last_obs.copy(), 0.0, True, False, info

    def _episode_summary(self) -> dict[str, Any]:
        lat = self._latencies
        return {
            "deadline_misses": self._misses,
            "latency_mean_s": float(np.mean(lat)) if lat else float("nan"),
            "latency_max_s": float(np.max(lat)) if lat else float("nan"),
        }

    def close(self) -> None:
        if self._sock is not None:
            try:
                self._request({"op": "close"})
            except (OSError, ConnectionError):
                pass
        self._drop()
