"""Worker handlers for tests/execution/test_pool.py (importable by spawned workers: tests/ is on
pytest's pythonpath, which a spawned process inherits)."""
import os
import time


def echo_handler(offset=0):
    """task (kind, value) -> what the kind says: a result, an exception, a hang, or the worker's death."""
    state = {"n": 0}

    def handle(task):
        kind, value = task
        state["n"] += 1
        if kind == "value":
            return (value + offset, os.getpid(), state["n"])
        if kind == "raise":
            raise ValueError(f"bad task {value}")
        if kind == "sleep":
            time.sleep(value)
            return ("slept", os.getpid(), state["n"])
        if kind == "die":
            os._exit(7)
        raise AssertionError(kind)
    return handle


def dying_factory():
    os._exit(3)
