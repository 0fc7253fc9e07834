"""Where cells run: in this process, in a local process pool (the default), or on Ray.

Every executor runs the same task functions and calls ``on_done`` in the main process as each
task finishes, so results do not depend on where they were computed.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Protocol

from robustlab.study.tasks import limit_threads


class Executor(Protocol):
    """Runs ``fn(task)`` for every task, calling ``on_done(task, result)`` as each finishes."""

    workers: int

    def map(
        self, fn: Callable[[Any], Any], tasks: Sequence[Any], on_done: Callable[[Any, Any], None]
    ) -> None: ...

    def close(self) -> None: ...


def default_workers() -> int:
    """One worker per core."""
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1)


class InlineExecutor:
    """Runs tasks one after another in this process (for one worker, debugging and tests)."""

    workers = 1

    def map(self, fn, tasks, on_done) -> None:
        for task in tasks:
            on_done(task, fn(task))

    def close(self) -> None:
        pass


PARENT_POLL_S = 0.5
"""How often a pool worker checks that the process that started it is still alive (seconds)."""


def _exit_when_orphaned(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    os._exit(1)  # the run that owns this worker is gone: its task's result has nowhere to go


def init_worker(parent_pid: int) -> None:
    """A pool worker's start: one torch thread, and an exit within :data:`PARENT_POLL_S` of its
    parent's death (a killed ``robustlab run`` leaves no worker training on for minutes)."""
    limit_threads()
    threading.Thread(
        target=_exit_when_orphaned, args=(parent_pid,), name="parent-watch", daemon=True
    ).start()


class LocalExecutor:
    """A pool of ``workers`` processes (spawned, one torch thread each).

    Workers exit when the process that started them dies (:func:`init_worker`), and an
    interrupt (Ctrl-C, ``SystemExit``) stops them at once instead of waiting for their tasks:
    only the unfinished tasks are lost, since every finished one was handed to ``on_done``.
    """

    def __init__(self, workers: int | None = None):
        self.workers = workers or default_workers()
        self._pool: ProcessPoolExecutor | None = None

    def map(self, fn, tasks, on_done) -> None:
        if not tasks:
            return
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=init_worker,
                initargs=(os.getpid(),),
            )
        pending = {self._pool.submit(fn, task): task for task in tasks}
        try:
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    task = pending.pop(future)
                    on_done(task, future.result())
        except BaseException as error:
            for future in pending:
                future.cancel()
            if not isinstance(error, Exception):  # an interrupt: stop the running tasks too
                self.terminate()
            raise

    def close(self) -> None:
        """Wait for running tasks, then stop the workers."""
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def terminate(self) -> None:
        """Stop the workers now, running tasks and all."""
        if self._pool is None:
            return
        processes = list(getattr(self._pool, "_processes", {}).values())
        for process in processes:
            process.terminate()
        self._pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.join(timeout=10)
        self._pool = None


class RayExecutor:
    """Cells as Ray tasks, on a running cluster (``address``) or a local Ray instance."""

    def __init__(self, address: str | None = None, workers: int | None = None):
        try:
            import ray
        except ImportError as error:
            raise RuntimeError(
                "the Ray executor needs Ray: pip install 'robustlab[ray]'"
            ) from error
        self._ray = ray
        self._owns = not ray.is_initialized()
        if self._owns:
            kwargs: dict[str, Any] = {"address": address, "include_dashboard": False}
            if address is None:
                kwargs["num_cpus"] = workers or default_workers()
            ray.init(log_to_driver=False, **kwargs)
        self.workers = int(ray.cluster_resources().get("CPU", 1))

    def map(self, fn, tasks, on_done) -> None:
        if not tasks:
            return
        remote = self._ray.remote(num_cpus=1)(_ray_task)
        refs = {remote.remote(fn, task): task for task in tasks}
        while refs:
            ready, _ = self._ray.wait(list(refs), num_returns=1)
            for ref in ready:
                task = refs.pop(ref)
                on_done(task, self._ray.get(ref))

    def close(self) -> None:
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()


def _ray_task(fn: Callable[[Any], Any], task: Any) -> Any:
    limit_threads()
    return fn(task)


def make_executor(kind: str = "local", workers: int | None = None, address: str | None = None):
    """``"local"`` (a process pool; inline for one worker) or ``"ray"``."""
    if kind == "local":
        workers = workers or default_workers()
        return InlineExecutor() if workers == 1 else LocalExecutor(workers)
    if kind == "ray":
        return RayExecutor(address=address, workers=workers)
    raise ValueError(f"executor: expected 'local' or 'ray', got {kind!r}")
