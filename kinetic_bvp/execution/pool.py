"""One process pool for every study: spawned workers with state, soft and hard time limits, a
parent watch, and ``concurrent.futures`` futures.

:class:`WorkerPool` is a :class:`concurrent.futures.Executor` whose tasks are not functions but
values: each worker process calls ``factory(*args)`` once (building its solvers and caches) and
then serves the tasks sent to it with the handler that returns, one at a time.  The soft limit is
the task's own business (``numerics.time_limit_s``: the solver stops itself and says where); the
pool enforces the **hard** limit: a worker still busy ``hard_s`` after it took a task is killed and
replaced, and the task's future fails with :class:`WorkerLost` saying so.  A worker that dies
(killed, out of memory) is replaced the same way.  Workers exit within a second of their parent's
death (:func:`watch_parent`), so a killed sweep leaves no orphans writing into its folder.

Used by :func:`kinetic_bvp.studies.sweep.run_sweep` (no hard limit by default: a task is a whole
chain of cases) and :class:`kinetic_bvp.studies.envelope.IsolatedRunner` (a hard limit per case).
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import threading
import time
from collections import deque

#: What to do when the workers cannot start, as the message of :class:`WorkerStartupError` says.
MAIN_GUARD_HINT = ('Run from a script, the call that starts the workers must be under '
                   '`if __name__ == "__main__":`, because the workers are spawned and import the main '
                   'script again (Python\'s multiprocessing)')


class WorkerLost(RuntimeError):
    """A task's worker died or was killed at the hard limit; ``how`` says which, ``elapsed_s`` when."""

    def __init__(self, how: str, elapsed_s: float, pid: int | None):
        super().__init__(f"the worker process {how} after {elapsed_s:.1f} s; it was replaced, and the task "
                         "was not finished")
        self.how, self.elapsed_s, self.pid = how, elapsed_s, pid


class WorkerStartupError(RuntimeError):
    """The worker processes keep dying (or hanging) before they take a task."""


def spawn_context():
    """The multiprocessing context of every pool: spawn (no fork of a process holding CasADi state)."""
    return mp.get_context("spawn")


def watch_parent(interval_s: float = 1.0):
    """Exit this process if the process that started it dies (checked every ``interval_s`` by a
    daemon thread, so it neither spins nor keeps a finished process alive)."""
    parent = os.getppid()

    def loop():
        while True:
            time.sleep(interval_s)
            if os.getppid() != parent:
                os._exit(1)
    threading.Thread(target=loop, daemon=True).start()


def _serve(conn, factory, args):
    """A worker process: build the handler, then serve tasks until told to stop (None) or orphaned."""
    watch_parent()
    handler = factory(*args)
    conn.send(("ready", os.getpid()))
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        try:
            out = ("result", handler(task))
        except Exception as err:  # noqa: BLE001 - the task's own failure goes back to its future
            out = ("error", err)
        try:
            conn.send(out)
        except Exception as err:  # noqa: BLE001 - e.g. an unpicklable result
            conn.send(("error", RuntimeError(f"{type(err).__name__}: {err}")))


class WorkerPool(cf.Executor):
    """``workers`` spawned processes serving tasks (module docstring).

    ``submit(task)`` returns a future of the handler's result for ``task``; the handler's
    exception, :class:`WorkerLost` or :class:`WorkerStartupError` otherwise.  ``hard_s`` (None: no
    limit) is counted from when a worker takes the task; ``startup_s`` bounds a worker's start.
    """

    def __init__(self, factory, args=(), workers: int = 1, hard_s: float | None = None, startup_s: float = 120.0,
                 poll_s: float = 0.2, ctx=None):
        self.factory, self.args = factory, tuple(args)
        self.workers = max(1, int(workers))
        self.hard_s, self.startup_s, self.poll_s = hard_s, float(startup_s), float(poll_s)
        self.ctx = ctx or spawn_context()          # tests may fork, to see what they patched
        self._queue: deque = deque()
        self._lock = threading.Lock()
        self._pool: list[dict] = []
        self._failed_starts = 0
        self._closing = False
        self._thread = threading.Thread(target=self._dispatch, daemon=True)
        self._thread.start()

    # -- the Executor interface ---------------------------------------------
    def submit(self, task, *extra, **kw):
        if extra or kw:
            raise TypeError("WorkerPool.submit takes one task (the worker's handler is fixed)")
        fut = cf.Future()
        with self._lock:
            if self._closing:
                raise RuntimeError("cannot submit to a pool that is shut down")
            self._queue.append((task, fut))
            busy = sum(w["fut"] is not None for w in self._pool)
            if len(self._pool) < min(self.workers, len(self._queue) + busy):
                self._pool.append(self._start())      # now, not when the dispatcher next looks
        return fut

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False):
        with self._lock:
            if cancel_futures:
                while self._queue:
                    self._queue.popleft()[1].cancel()
            self._closing = True
        if wait:
            self._thread.join()

    def terminate(self):
        """Stop now: every worker gets SIGTERM, queued tasks are cancelled (an interrupt)."""
        with self._lock:
            self._closing = True
            while self._queue:
                self._queue.popleft()[1].cancel()
            procs = [w["proc"] for w in self._pool]
            for proc in procs:
                if proc.is_alive():
                    proc.terminate()
        for proc in procs:
            proc.join(timeout=5)
        self._thread.join(timeout=10)

    def processes(self) -> list:
        """The worker processes now running (for tests and diagnostics)."""
        return [w["proc"] for w in self._pool]

    # -- the dispatcher thread --------------------------------------------------
    def _start(self):
        a, b = self.ctx.Pipe()
        p = self.ctx.Process(target=_serve, args=(b, self.factory, self.args), daemon=True)
        p.start()
        b.close()
        return {"proc": p, "conn": a, "task": None, "fut": None, "t0": time.perf_counter(), "ready": False}

    @staticmethod
    def _stop(w, kill=False):
        p = w["proc"]
        try:
            if kill:
                p.kill()
            else:
                w["conn"].send(None)
        except (OSError, BrokenPipeError, ValueError):
            pass
        p.join(timeout=5)
        if p.is_alive():
            p.kill()
            p.join(timeout=5)
        w["conn"].close()

    def _lose(self, w, how, now):
        fut = w["fut"]
        self._stop(w, kill=True)
        if fut is not None:
            fut.set_exception(WorkerLost(how, now - w["t0"], w["proc"].pid))
        else:
            self._failed_starts += 1

    def _dispatch(self):
        from multiprocessing.connection import wait
        try:
            while True:
                with self._lock:
                    busy = any(w["fut"] is not None for w in self._pool)
                    if self._closing and not self._queue and not busy:
                        break
                    want = min(self.workers, len(self._queue) + sum(w["fut"] is not None for w in self._pool))
                    while len(self._pool) < want:
                        self._pool.append(self._start())
                    for w in self._pool:
                        if w["ready"] and w["fut"] is None and self._queue:
                            task, fut = self._queue.popleft()
                            if not fut.set_running_or_notify_cancel():
                                continue
                            w["task"], w["fut"], w["t0"] = task, fut, time.perf_counter()
                            try:
                                w["conn"].send(task)
                            except (OSError, BrokenPipeError):
                                pass          # died while idle: found dead below
                if not self._pool:
                    time.sleep(self.poll_s)
                    continue
                ready = wait([w["conn"] for w in self._pool], timeout=self.poll_s)
                now = time.perf_counter()
                for w in list(self._pool):
                    if w["conn"] in ready:
                        try:
                            kind, val = w["conn"].recv()
                        except (EOFError, OSError):
                            kind, val = "dead", None
                        if kind == "ready":
                            w["ready"], w["t0"] = True, now
                            continue
                        if kind in ("result", "error"):
                            fut, w["task"], w["fut"] = w["fut"], None, None
                            if fut is not None:
                                (fut.set_result if kind == "result" else fut.set_exception)(val)
                            continue
                    dead = not w["proc"].is_alive()
                    late = (w["fut"] is not None and self.hard_s is not None and now - w["t0"] > self.hard_s) or \
                           (not w["ready"] and now - w["t0"] > self.startup_s)
                    if dead or late:
                        how = ("died" if dead else f"exceeded the hard limit of {self.hard_s:g} s and was killed"
                               if w["fut"] is not None else f"did not start within {self.startup_s:g} s")
                        with self._lock:
                            self._pool.remove(w)
                            self._lose(w, how, now)
                            if self._failed_starts > 3 * self.workers:
                                err = WorkerStartupError(
                                    f"{self._failed_starts} worker processes died or hung before taking a task "
                                    f"(startup limit {self.startup_s:g} s). " + MAIN_GUARD_HINT)
                                while self._queue:
                                    self._queue.popleft()[1].set_exception(err)
                                self._closing = True
        finally:
            with self._lock:
                for w in self._pool:
                    if w["fut"] is not None and not w["fut"].done():
                        w["fut"].set_exception(WorkerLost("was stopped with the pool", time.perf_counter() - w["t0"],
                                                          w["proc"].pid))
                    self._stop(w, kill=w["fut"] is not None or not w["proc"].is_alive())
                self._pool.clear()
