"""The plant interface's message format: JSON lines over a TCP socket.

One message is one JSON object on one line (UTF-8, ending in ``\\n``). Python's ``json`` writes a
float as the shortest text that reads back to the same float64, so observations cross the
socket bit for bit; the standard library is all either side needs (a rig's controller in C or
MATLAB reads it as easily), which is why this and not msgpack. Infinite space bounds travel as
``null``. Requests (client → plant) and replies (plant → client):

- ``{"op": "hello"}`` → ``{"ok": true, "time_step": s, "mode": "lockstep" | "realtime",
  "obs_low": [...], "obs_high": [...], "act_low": [...], "act_high": [...]}``
- ``{"op": "reset", "seed": int | null}`` → ``{"ok": true, "obs": [...], "info": {...},
  "t": s}``
- ``{"op": "step", "action": [...]}`` → ``{"ok": true, "obs": [...], "reward": r,
  "terminated": bool, "truncated": bool, "info": {...}, "t": s, "missed": bool, "late": s}``
- ``{"op": "close"}`` → ``{"ok": true}``; any failure → ``{"ok": false, "error": "..."}``.

``t`` is the plant's monotonic clock when the observation was taken, s; ``missed`` says that the
step's request came after its deadline (realtime mode), ``late`` by how much, s.
"""

from __future__ import annotations

import json
import math
import socket
from typing import Any

import numpy as np

MAX_LINE = 1 << 20
"""Longest message accepted, bytes."""


def send(stream: Any, message: dict[str, Any]) -> None:
    """Write ``message`` as one line to the binary file ``stream`` and flush it."""
    stream.write(json.dumps(message, separators=(",", ":")).encode() + b"\n")
    stream.flush()


def receive(stream: Any) -> dict[str, Any]:
    """Read one message; raises ``ConnectionError`` when the other side has gone."""
    line = stream.readline(MAX_LINE)
    if not line:
        raise ConnectionError("the plant connection was closed")
    if not line.endswith(b"\n"):
        raise ConnectionError(f"message longer than {MAX_LINE} bytes or cut off")
    message = json.loads(line)
    if not isinstance(message, dict):
        raise ConnectionError(f"expected a JSON object, got {type(message).__name__}")
    return message


def bounds(values: np.ndarray) -> list[float | None]:
    """Space bounds as JSON (infinite ones as null)."""
    return [None if not math.isfinite(v) else float(v) for v in np.asarray(values).ravel()]


def unbounds(values: list[float | None], sign: float) -> np.ndarray:
    """Bounds read back (null as ``sign`` · infinity), float32."""
    return np.array([sign * np.inf if v is None else v for v in values], dtype=np.float32)


def jsonable(value: Any) -> Any:
    """``value`` with numpy scalars and arrays turned into JSON's numbers and lists."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def connect(host: str, port: int, timeout: float) -> socket.socket:
    """A TCP connection with Nagle's algorithm off (every message goes out at once)."""
    sock = socket.create_connection((host, port), timeout=timeout)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return sock
