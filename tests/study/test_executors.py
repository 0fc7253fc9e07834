"""Executors: the same results whatever runs them, one callback per task, clear errors."""

import operator
import os
import subprocess
import sys
import time

import pytest

from robustlab.study import executors
from robustlab.study.executors import InlineExecutor, LocalExecutor, default_workers, make_executor
from tests.processes import HAS_PROC, all_stopped, running


def _collect(executor, fn, tasks):
    seen = []
    executor.map(fn, tasks, lambda task, result: seen.append((task, result)))
    return seen


def test_inline_and_local_give_the_same_results_one_callback_per_task():
    # One pool for every case: starting spawned workers costs seconds.
    tasks = list(range(7))
    inline = _collect(InlineExecutor(), operator.neg, tasks)
    assert inline == [(t, -t) for t in tasks], "inline keeps the task order"
    local = LocalExecutor(workers=2)
    try:
        local.map(operator.neg, [], lambda *_: pytest.fail("no task, no callback"))
        assert local._pool is None, "nothing to do starts no processes"
        assert sorted(_collect(local, operator.neg, tasks)) == inline, "every task once"
        with pytest.raises(TypeError):  # a task's error reaches the caller
            local.map(operator.neg, ["not a number"], lambda *_: None)
        assert sorted(_collect(local, operator.neg, tasks[:2])) == inline[:2], "pool reused"
    finally:
        local.close()
    local.close()  # idempotent
    assert local._pool is None
    with pytest.raises(TypeError):
        InlineExecutor().map(operator.neg, ["x"], lambda *_: None)
    InlineExecutor().close()


def test_default_workers_is_the_cores_this_process_may_use():
    expected = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    assert default_workers() == max(1, expected)


def test_make_executor_picks_by_kind_and_names_the_known_ones(monkeypatch):
    assert isinstance(make_executor("local", workers=1), InlineExecutor)
    pool = make_executor("local", workers=3)
    assert isinstance(pool, LocalExecutor) and pool.workers == 3
    monkeypatch.setattr(executors, "default_workers", lambda: 1)
    assert isinstance(make_executor("local"), InlineExecutor)
    with pytest.raises(ValueError, match=r"^executor: expected 'local' or 'ray', got 'slurm'$"):
        make_executor("slurm")


ORPHAN = """
import threading, time
from robustlab.study.executors import LocalExecutor
pool = LocalExecutor(workers=1)
threading.Thread(target=pool.map, args=(time.sleep, [120], print), daemon=True).start()
while not getattr(pool._pool, "_processes", None):
    time.sleep(0.05)
print(*pool._pool._processes, flush=True)
time.sleep(120)
"""


@pytest.mark.skipif(not HAS_PROC, reason="reads /proc")
def test_a_killed_run_leaves_no_worker_behind():
    process = subprocess.Popen([sys.executable, "-c", ORPHAN], stdout=subprocess.PIPE, text=True)
    try:
        workers = [int(pid) for pid in process.stdout.readline().split()]
        assert workers and all(running(pid) for pid in workers), "the worker sleeps in its task"
        process.kill()
        process.wait()
        assert all_stopped(workers, 10 * executors.PARENT_POLL_S + 5), "orphaned worker lives on"
    finally:
        process.kill()


@pytest.mark.skipif(not HAS_PROC, reason="reads /proc")
def test_an_interrupt_stops_the_running_tasks_at_once():
    pool = LocalExecutor(workers=2)

    def interrupt(task, result):
        if task == 0:
            raise KeyboardInterrupt

    try:
        pool.map(time.sleep, [0], lambda *_: None)  # start the workers outside the clock
        workers = list(pool._pool._processes)
        start = time.monotonic()
        with pytest.raises(KeyboardInterrupt):
            pool.map(time.sleep, [120, 0], interrupt)
        assert time.monotonic() - start < 30, "did not wait for the 120 s task"
        assert pool._pool is None and all_stopped(workers, 10)
    finally:
        pool.close()
