"""A plant server: serves a gymnasium env (by default the IP02 twin) over the plant interface.

``lockstep`` steps the plant when asked (for tests and for fast, exact runs); ``realtime``
paces it by the wall clock at the control rate, as a rig runs: a step's request is due by the
next tick, the plant steps at the tick, and a request that comes after its tick is a missed
deadline (the plant then steps at once and the schedule restarts from there).

    python -m robustlab.plant.server --port 5555 --mode realtime --env-arg preset=real
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from robustlab.plant.protocol import bounds, jsonable, receive, send

Mode = Literal["lockstep", "realtime"]
TWIN_ID = "robustlab/LabCartPoleTwin-v0"


class PlantServer:
    """Serves ``make_env()`` on ``host:port`` (port 0: any free one), a fresh plant to each client
    (a twin serves many side by side; a rig's own bridge would accept one).

    Args:
        make_env: builds the plant (a fresh one per connection).
        host, port: where to listen (default the loopback interface).
        mode: ``"lockstep"`` or ``"realtime"``.
        time_step: the control period in realtime mode, s (default: the env's
            ``unwrapped.plant.time_step``, else 0.02).
    """

    def __init__(
        self,
        make_env: Callable[[], gym.Env],
        host: str = "127.0.0.1",
        port: int = 0,
        mode: Mode = "lockstep",
        time_step: float | None = None,
    ):
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode: expected 'lockstep' or 'realtime', got {mode!r}")
        self.make_env, self.mode = make_env, mode
        self._time_step = time_step
        self._listener = socket.create_server((host, port))
        self.address: tuple[str, int] = self._listener.getsockname()[:2]
        self._stop = threading.Event()

    def serve_forever(self) -> None:
        """Accept clients one after another until :meth:`shutdown`."""
        self._listener.settimeout(0.2)
        while not self._stop.is_set():
            try:
                conn, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                break
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.settimeout(None)
            # one thread and one plant per client: a batched evaluation connects N clients
            threading.Thread(target=self._serve_and_close, args=(conn,), daemon=True).start()
        self._listener.close()

    def _serve_and_close(self, conn: socket.socket) -> None:
        with conn:
            self._serve(conn)

    def start(self) -> threading.Thread:
        """Serve in a daemon thread (for tests and notebooks); returns it."""
        thread = threading.Thread(target=self.serve_forever, daemon=True)
        thread.start()
        return thread

    def shutdown(self) -> None:
        """Stop accepting clients (those connected are served to their end)."""
        self._stop.set()

    def _serve(self, conn: socket.socket) -> None:
        env = self.make_env()
        dt = self._time_step or getattr(getattr(env.unwrapped, "plant", None), "time_step", 0.02)
        stream = conn.makefile("rwb")
        next_tick = None
        try:
            while True:
                try:
                    request = receive(stream)
                except (ConnectionError, OSError, json.JSONDecodeError):
                    return
                op = request.get("op")
                if op == "hello":
                    send(stream, _hello(env, dt, self.mode))
                elif op == "reset":
                    obs, info = env.reset(seed=request.get("seed"))
                    next_tick = time.monotonic() + dt
                    send(
                        stream,
                        {
                            "ok": True,
                            "obs": obs.tolist(),
                            "info": jsonable(info),
                            "t": time.monotonic(),
                        },
                    )
                elif op == "step":
                    missed, late = False, 0.0
                    if self.mode == "realtime" and next_tick is not None:
                        now = time.monotonic()
                        if now > next_tick:
                            missed, late = True, now - next_tick
                            next_tick = now
                        else:
                            time.sleep(next_tick - now)
                    action = np.asarray(request["action"], dtype=np.float32)
                    obs, reward, terminated, truncated, info = env.step(action)
                    stamp = time.monotonic()
                    if next_tick is not None:
                        next_tick += dt
                    send(
                        stream,
                        {
                            "ok": True,
                            "obs": obs.tolist(),
                            "reward": float(reward),
                            "terminated": bool(terminated),
                            "truncated": bool(truncated),
                            "info": jsonable(info),
                            "t": stamp,
                            "missed": missed,
                            "late": late,
                        },
                    )
                elif op == "close":
                    send(stream, {"ok": True})
                    return
                else:
                    send(stream, {"ok": False, "error": f"unknown op {op!r}"})
        except (ConnectionError, BrokenPipeError, OSError):
            return
        finally:
            env.close()
            stream.close()


def _hello(env: gym.Env, dt: float, mode: str) -> dict[str, Any]:
    return {
        "ok": True,
        "time_step": dt,
        "mode": mode,
        "obs_low": bounds(env.observation_space.low),
        "obs_high": bounds(env.observation_space.high),
        "act_low": bounds(env.action_space.low),
        "act_high": bounds(env.action_space.high),
    }


def env_arguments(pairs: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings as keyword arguments (values read as JSON where they parse)."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--env-arg: expected KEY=VALUE, got {pair!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def main(argv: list[str] | None = None) -> int:
    """``python -m robustlab.plant.server``: serve an env id (default the twin)."""
    from robustlab.envs import register_envs

    register_envs()
    parser = argparse.ArgumentParser(prog="python -m robustlab.plant.server")
    parser.add_argument("env", nargs="?", default=TWIN_ID, help=f"a gymnasium id ({TWIN_ID})")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=5555, help="0: any free port")
    parser.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep")
    parser.add_argument("--env-arg", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args(argv)
    kwargs = env_arguments(args.env_arg)
    server = PlantServer(lambda: gym.make(args.env, **kwargs), args.host, args.port, args.mode)
    print(
        f"serving {args.env} on {server.address[0]}:{server.address[1]} ({args.mode})", flush=True
    )
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
