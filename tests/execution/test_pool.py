"""The studies' one process pool (kinetic_bvp.execution.pool.WorkerPool): results and errors reach
their futures, a worker keeps its state between tasks, the hard limit kills and replaces, a dead
worker is replaced, workers that cannot start stop the pool with the main-guard hint, and nothing
is left running."""
import concurrent.futures as cf
import multiprocessing as mp
import signal
import time

import pytest

import _pool_tasks as tasks
from kinetic_bvp.execution.pool import (MAIN_GUARD_HINT, WorkerLost, WorkerPool, WorkerStartupError,
                                        spawn_context)

FORK = mp.get_context("fork")


def test_results_errors_and_state_per_worker_spawned():
    before = set(mp.active_children())
    pool = WorkerPool(tasks.echo_handler, (100,), workers=2)
    assert pool.ctx.get_start_method() == "spawn" == spawn_context().get_start_method()
    futs = [pool.submit(("value", i)) for i in range(6)] + [pool.submit(("raise", 9))]
    out = [f.result(timeout=120) for f in futs[:6]]
    assert [o[0] for o in out] == [100 + i for i in range(6)]            # the handler built with args
    pids = {o[1] for o in out}
    assert 1 <= len(pids) <= 2 and max(o[2] for o in out) >= 3           # at most `workers`; one served 3+
    for pid in pids:                                                     # state kept between tasks
        ns = sorted(o[2] for o in out if o[1] == pid)
        assert ns == list(range(1, len(ns) + 1))
    with pytest.raises(ValueError, match="bad task 9"):
        futs[-1].result(timeout=60)
    pool.shutdown(wait=True)
    assert [p for p in mp.active_children() if p not in before] == []    # stopped and joined
    with pytest.raises(RuntimeError, match="shut down"):
        pool.submit(("value", 0))


def test_hard_limit_kills_and_replaces_the_worker():
    pool = WorkerPool(tasks.echo_handler, (), workers=1, hard_s=0.5, ctx=FORK)
    t0 = time.perf_counter()
    hung = pool.submit(("sleep", 30))
    after = pool.submit(("value", 1))
    with pytest.raises(WorkerLost) as ei:
        hung.result(timeout=20)
    assert "hard limit of 0.5 s" in str(ei.value) and 0.5 <= ei.value.elapsed_s < 5
    assert time.perf_counter() - t0 < 10                                 # not the 30-s sleep
    v, pid, n = after.result(timeout=20)
    assert v == 1 and pid != ei.value.pid and n == 1                     # a fresh worker took it
    pool.shutdown()


def test_a_dead_worker_is_replaced_and_its_task_fails():
    pool = WorkerPool(tasks.echo_handler, (), workers=1, ctx=FORK)
    dead = pool.submit(("die", 0))
    nxt = pool.submit(("value", 5))
    with pytest.raises(WorkerLost, match="died"):
        dead.result(timeout=20)
    assert nxt.result(timeout=20)[0] == 5
    pool.shutdown()


def test_workers_that_cannot_start_stop_the_pool_with_the_main_guard_hint(monkeypatch):
    starts = []
    real = WorkerPool._start

    def counted(self):
        starts.append(1)
        assert len(starts) <= 20, "workers restarted without end"
        return real(self)
    monkeypatch.setattr(WorkerPool, "_start", counted)
    pool = WorkerPool(tasks.dying_factory, (), workers=1, ctx=FORK)
    fut = pool.submit(("value", 1))
    with pytest.raises(WorkerStartupError) as ei:
        fut.result(timeout=30)
    assert "4 worker processes died or hung before taking a task" in str(ei.value)
    assert MAIN_GUARD_HINT in str(ei.value) and len(starts) == 4         # 1 + 3 replacements per worker
    pool.shutdown()


def test_terminate_sends_sigterm_and_cancels_the_queue():
    pool = WorkerPool(tasks.echo_handler, (), workers=1, ctx=FORK)
    busy = pool.submit(("sleep", 30))
    queued = pool.submit(("value", 1))
    deadline = time.monotonic() + 10
    while busy.running() is False and time.monotonic() < deadline:
        time.sleep(0.02)
    procs = pool.processes()
    pool.terminate()
    assert queued.cancelled()
    assert [p.exitcode for p in procs] == [-signal.SIGTERM]
    with pytest.raises((WorkerLost, cf.CancelledError)):
        busy.result(timeout=10)
