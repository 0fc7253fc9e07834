"""Which processes run, read from Linux's /proc (for the tests of stopping workers)."""

from __future__ import annotations

import time
from collections.abc import Iterable
from pathlib import Path

HAS_PROC = Path("/proc/self/stat").exists()


def _stat(path: Path) -> list[str] | None:
    """The fields of a /proc stat file after the command name, or None once the process is gone."""
    try:
        return path.read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def running(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie waiting for its reaper has stopped)."""
    fields = _stat(Path(f"/proc/{pid}/stat"))
    return fields is not None and fields[0] != "Z"


def children(pid: int) -> list[int]:
    """The running processes whose parent is ``pid``."""
    found = []
    for path in Path("/proc").glob("[0-9]*/stat"):
        fields = _stat(path)
        if fields is not None and fields[0] != "Z" and int(fields[1]) == pid:
            found.append(int(path.parent.name))
    return found


def all_stopped(pids: Iterable[int], seconds: float) -> bool:
    """Whether every one of ``pids`` stops running within ``seconds``."""
    pids = list(pids)
    deadline = time.monotonic() + seconds
    while any(running(pid) for pid in pids):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True
