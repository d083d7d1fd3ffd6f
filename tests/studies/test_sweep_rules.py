"""Sweep rules a user relies on, on cheap heap cases run in this process (test_sweep.py has the
spawned-worker and hard-kill runs): the inputs and columns of results.csv, resume, the folder
lock and its holder, wall time, progress lines, the orphan watchdog and Ctrl-C.

Written against the mutants of sweep.py that survived the suite (docs/mutation.md, "sweep.py");
each test fails with the mutant it names planted.
"""
import concurrent.futures as cf
import csv
import gc
import io
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
import types
import warnings
from pathlib import Path

import pytest

from _procs import cpu_seconds, running
from kinetic_bvp.io import config as cfg
from kinetic_bvp.studies import sweep

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))      # child processes import this tree (and a planted mutant)
HEAP = {"scene": "heap", "name": "h", "inclination_deg": 25, "width_over_d": 100}
INCLINE = {"scene": "incline", "name": "s", "inclination_deg": 22, "holdup": 3}


def _run(spec, out, **kw):
    """run_sweep in this process (one thread: cases finish in sweep order)."""
    kw.setdefault("echo", lambda s: None)
    kw.setdefault("use_tqdm", False)
    with cf.ThreadPoolExecutor(1) as ex:
        return sweep.run_sweep(spec, out, executor=ex, **kw)


def _table(out):
    with open(Path(out) / "results.csv", newline="") as fh:
        return list(csv.reader(fh))


# --------------------------------------------------------------------------- inputs and results.csv
def test_inputs_are_the_varied_keys_plus_the_base_list_entry_only():
    """A scalar hold-up of the base is not an input (mutant: `and` -> `or` in the base-list rule,
    which added holdup=3.0 to every case's inputs and label); a base hold-up list is."""
    cases = sweep.expand({"base": INCLINE, "vary": {"inclination_deg": [22, 25]}})
    assert [c.inputs for c in cases] == [{"inclination_deg": 22}, {"inclination_deg": 25}]
    assert [c.label for c in cases] == ["inclination_deg=22", "inclination_deg=25"]
    cases = sweep.expand({"base": dict(INCLINE, holdup=[3, 4]), "vary": {"inclination_deg": [22]}})
    assert [c.inputs for c in cases] == [{"inclination_deg": 22, "holdup": 3.0}, {"inclination_deg": 22, "holdup": 4.0}]


def test_results_csv_has_the_varied_inputs_as_columns_before_the_results(tmp_path):
    """(mutant: `k not in RESULT_COLUMNS` -> `in` in the header, which dropped width_over_d and
    repeated inclination_deg)."""
    res = _run({"base": HEAP, "vary": {"width_over_d": [50, 100], "inclination_deg": [25, 26]}}, tmp_path)
    assert res.computed == 4 and res.failed == 0
    rows = _table(tmp_path)
    assert rows[0] == ["width_over_d", *sweep.RESULT_COLUMNS]
    assert rows[0] == ["width_over_d", "holdup", "inclination_deg", "H_over_d", "U_over_sqrt_gd", "flow_rate",
                       "iterations", "wall_time_s", "outcome", "hash"]
    body = [dict(zip(rows[0], r)) for r in rows[1:]]
    assert [(int(r["width_over_d"]), float(r["inclination_deg"])) for r in body] == \
        [(50, 25.0), (50, 26.0), (100, 25.0), (100, 26.0)]
    assert [r["hash"] for r in body] == [c.hash for c in res.cases]
    assert all(r["outcome"] == "converged" and float(r["H_over_d"]) > 0 for r in body)
    # sweep.json: the expanded cases, with their folders (mutant: its write removed)
    listed = json.loads((tmp_path / "sweep.json").read_text())["cases"]
    assert [(c["hash"], c["folder"], c["inputs"]) for c in listed] == \
        [(c.hash, f"cases/{c.hash[:16]}", c.inputs) for c in res.cases]
    assert len({c["chain"] for c in listed}) == 4          # heap cases: one task each


def test_resume_skips_failed_cases_rewrites_results_csv_and_removes_stale_temp_files(tmp_path):
    """A re-run skips every finished case, a failed one too (retry_failed is off by default),
    writes results.csv again from the summaries, and removes a killed writer's temporary file with
    one line saying so (mutants: retry_failed on by default; the write before the run removed,
    which left no table when nothing was left to compute; the 'removed' line dropped)."""
    spec = {"base": HEAP, "vary": {"inclination_deg": [40, 25]}}
    first = _run(spec, tmp_path)
    assert (first.computed, first.failed) == (2, 1)
    table = _table(tmp_path)
    assert len(table) == 3
    (tmp_path / "results.csv").unlink()
    stale = tmp_path / "cases" / first.cases[1].folder_name / f".summary.json.{_dead_pid()}.x1y2z3.tmp"
    stale.write_text("half a summary")
    log = []
    again = _run(spec, tmp_path, echo=log.append)
    assert (again.computed, again.skipped, again.failed) == (0, 2, 1)
    assert _table(tmp_path) == table
    assert not stale.exists()
    assert log[0] == "removed 1 temporary file(s) of an interrupted run"
    assert [ln.split(" ")[0] for ln in log[1:]] == ["skipped", "skipped"]
    assert f"skipped {first.cases[0].folder_name} (inclination_deg=40): " in log[1]


def test_wall_time_is_the_elapsed_time_of_the_run(tmp_path):
    """res.wall_time_s lies between 0 and the time measured around the call, for a run that
    computes and for one that only skips (mutants: `perf_counter() - t0` -> `+` on both returns,
    the wall time of an all-skipped run left at 0)."""
    spec = {"base": HEAP, "vary": {"width_over_d": [50]}}
    for expect_computed in (1, 0):
        t0 = time.perf_counter()
        res = _run(spec, tmp_path)
        elapsed = time.perf_counter() - t0
        assert res.computed == expect_computed
        assert 0 < res.wall_time_s <= elapsed


def test_progress_lines_count_done_and_failed_cases(tmp_path, capsys):
    """Without tqdm: one line per finished case, [done/total] label: outcome | failed k | elapsed | ETA
    (40 deg is beyond the heap's maximum inclination: not converged)."""
    res = _run({"base": HEAP, "vary": {"inclination_deg": [40, 25, 26]}}, tmp_path)
    assert (res.computed, res.failed) == (3, 1)
    lines = capsys.readouterr().err.splitlines()
    pat = re.compile(r"^\[(\d)/3\] inclination_deg=(\d+): (\w+) \| failed (\d) \| elapsed (\d+\.\d) s \| ETA (\d+) s$")
    got = [pat.match(ln) for ln in lines]
    assert all(got) and len(got) == 3, lines
    assert [(m[1], m[2], m[4]) for m in got] == [("1", "40", "1"), ("2", "25", "1"), ("3", "26", "1")]
    assert got[0][3] != "converged" and got[1][3] == got[2][3] == "converged"
    assert got[2][6] == "0"                     # nothing left: ETA 0 s
    assert float(got[0][5]) <= float(got[2][5]) < 60


def test_the_case_hash_does_not_depend_on_the_order_of_keys():
    """The resume key is the sha256 of the canonical JSON (docs/sweeps.md): the same case with its
    keys, and the keys of its blocks, in another order has the same hash (mutant: sort_keys off)."""
    (c,) = sweep.expand({"base": INCLINE})
    shuffled = {k: (dict(reversed(list(v.items()))) if isinstance(v, dict) else v)
                for k, v in reversed(list(c.case.items()))}
    assert shuffled == c.case and list(shuffled) != list(c.case)
    assert sweep.case_hash(shuffled) == c.hash
    assert sweep.case_hash(dict(c.case, holdup=3.5)) != c.hash


# --------------------------------------------------------------------------- the folder lock
LOCKER = ("import sys, time\n"
          "from kinetic_bvp.studies import sweep\n"
          "with sweep.FolderLock(sys.argv[1]):\n"
          "    print('locked', flush=True)\n"
          "    time.sleep(60)\n")


def _dead_pid():
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


def test_a_sweep_on_a_locked_folder_names_the_live_holder(tmp_path):
    """Another process holds the lock; the refusal names its pid.  The lock file first held a longer
    pid line of an earlier run (mutants: the seek or truncate before the pid is written removed,
    the pid line parsed wrongly, the liveness check inverted or dropped).  When the holder is
    killed its lock goes with it."""
    out = tmp_path / "out"
    out.mkdir()
    (out / sweep.LOCK).write_text("pid 99999999\n")
    holder = subprocess.Popen([sys.executable, "-c", LOCKER, str(out)], env=ENV, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "locked\n"
        assert (out / sweep.LOCK).read_text() == f"pid {holder.pid}\n"
        spec = {"base": HEAP, "vary": {"width_over_d": [50]}}
        with pytest.raises(cfg.CaseError) as ei:
            _run(spec, out)
        assert str(ei.value) == (f"-o {out}: the folder is in use by another sweep (process {holder.pid} holds "
                                 f".sweep.lock); wait for it to finish or give another folder")
        # a pid that does not run (another machine's, a reused folder) or no pid at all: not named
        for text in (f"pid {_dead_pid()}\n", "garbage\n", ""):
            (out / sweep.LOCK).write_text(text)
            with pytest.raises(cfg.CaseError, match=r"in use by another sweep \(another process holds"):
                _run(spec, out)
        assert not (out / "cases").exists()             # a refused sweep writes nothing
    finally:
        holder.kill()
        holder.communicate()
    assert _run(spec, out).computed == 1           # a killed holder leaves no stale lock


def test_lock_files_are_closed_not_left_to_the_garbage_collector(tmp_path):
    """A sweep releases its lock by closing the file, and a refused one closes what it opened: no
    'unclosed file' warning (mutants: the close in FolderLock.__exit__ or in the refusal removed;
    CPython then closes the file when it is collected, which another Python may do much later)."""
    spec = {"base": HEAP, "vary": {"width_over_d": [50]}}
    gc.collect()                                  # earlier tests' garbage is not ours
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ResourceWarning)
        with sweep.FolderLock(tmp_path):
            with pytest.raises(cfg.CaseError, match="in use by another sweep"):
                sweep.FolderLock(tmp_path).__enter__()
        assert _run(spec, tmp_path).computed == 1       # two sweeps in sequence in one process
        assert _run(spec, tmp_path).skipped == 1
        gc.collect()
    leaks = [str(w.message) for w in caught if issubclass(w.category, ResourceWarning) and sweep.LOCK in str(w.message)]
    assert not leaks


# --------------------------------------------------------------------------- workers
WATCHED = ("import time\n"
           "from kinetic_bvp.execution import pool\n"
           "pool.watch_parent()\n"
           "print('watching', flush=True)\n"
           "time.sleep(60)\n")
PARENT = ("import subprocess, sys, time\n"
          "w = subprocess.Popen([sys.executable, '-c', sys.argv[1]], stdout=subprocess.PIPE, text=True)\n"
          "assert w.stdout.readline() == 'watching\\n'\n"
          "print(w.pid, flush=True)\n"
          "sys.stdin.readline()\n")          # dies when the test closes its stdin




@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc")
def test_a_worker_whose_parent_dies_exits_and_idles_until_then():
    """docs/sweeps.md: 'A worker whose parent dies exits within a second.'  While the parent lives
    the watchdog sleeps (mutants: the loop's sleep removed, a busy loop burning a core; the exit
    removed; the parent test inverted; the loop or its thread not started)."""
    parent = subprocess.Popen([sys.executable, "-c", PARENT, WATCHED], env=ENV, stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    worker = None
    try:
        worker = int(parent.stdout.readline())
        cpu0 = cpu_seconds(worker)
        time.sleep(0.6)
        assert running(worker)                      # the parent lives: the worker stays
        assert cpu_seconds(worker) - cpu0 < 0.25          # and does not spin
        parent.stdin.close()
        parent.wait(timeout=10)
        t0 = time.monotonic()
        while running(worker) and time.monotonic() - t0 < 5:
            time.sleep(0.05)
        assert not running(worker), "the orphaned worker still runs"
        assert time.monotonic() - t0 < 3.0             # 'within a second', with room for a loaded machine
    finally:
        parent.kill()
        parent.wait()
        parent.stdin.close()
        parent.stdout.close()
        if worker is not None and running(worker):
            os.kill(worker, signal.SIGKILL)


def test_a_worker_that_finishes_is_not_kept_alive_by_its_watchdog():
    """The watchdog thread is a daemon (mutant: daemon=False, which kept every finished worker
    process alive for as long as the sweep runs)."""
    code = "from kinetic_bvp.execution import pool; pool.watch_parent(); print('done')"
    r = subprocess.run([sys.executable, "-c", code], env=ENV, capture_output=True, text=True, timeout=10)
    assert r.returncode == 0 and r.stdout == "done\n", r.stderr


def test_a_sweep_with_its_own_workers_leaves_nonerunning(tmp_path):
    """The default executor (spawned processes) is shut down before run_sweep returns: no worker
    is left running (mutants: the shutdown removed, or not waited for)."""
    import multiprocessing as mp
    before = set(mp.active_children())
    res = sweep.run_sweep({"base": HEAP, "vary": {"width_over_d": [50]}}, tmp_path, echo=lambda s: None,
                          use_tqdm=False)
    left = [p for p in mp.active_children() if p not in before]
    assert res.computed == 1 and _table(tmp_path)[1][-2] == "converged"
    assert left == []


# --------------------------------------------------------------------------- progress with tqdm
class _FakeBar:
    """Stands in for tqdm.tqdm (tqdm is optional and not installed here): records what it is shown."""

    def __init__(self, total, unit, file):
        self.total, self.unit, self.n, self.postfix, self.closed = total, unit, 0, [], False
        _FakeBar.made.append(self)

    def set_postfix_str(self, s):
        self.postfix.append(s)

    def update(self, k):
        self.n += k

    def close(self):
        self.closed = True


def test_with_tqdm_installed_the_bar_counts_cases_and_failures(tmp_path, monkeypatch, capsys):
    """A bar of the cases to compute, one step per finished case, 'failed k' beside it, closed at
    the end; use_tqdm=False keeps the plain lines even with tqdm installed."""
    monkeypatch.setitem(sys.modules, "tqdm", types.SimpleNamespace(tqdm=_FakeBar))
    monkeypatch.setattr(_FakeBar, "made", [], raising=False)
    spec = {"base": HEAP, "vary": {"inclination_deg": [40, 25, 26]}}
    _run(spec, tmp_path / "a", use_tqdm=None)
    (bar,) = _FakeBar.made
    assert (bar.total, bar.unit, bar.n, bar.closed) == (3, "case", 3, True)
    assert bar.postfix == ["failed 1", "failed 1", "failed 1"]
    assert "[1/3]" not in capsys.readouterr().err
    _run(spec, tmp_path / "b", use_tqdm=False)
    assert len(_FakeBar.made) == 1 and "[3/3]" in capsys.readouterr().err


# --------------------------------------------------------------------------- Ctrl-C
def test_ctrl_c_terminates_the_workers_at_once_and_is_raised(tmp_path, monkeypatch):
    """An interrupt while the sweep waits for its workers (simulated in the wait) terminates the
    spawned workers instead of letting them finish their tasks, and reaches the caller (mutants:
    the terminate removed, the re-raise removed).  The default is one worker process."""
    import multiprocessing as mp
    before = set(mp.active_children())
    workers = []

    def interrupted(*a, **kw):
        workers.extend(p for p in mp.active_children() if p not in before)
        raise KeyboardInterrupt
    monkeypatch.setattr(sweep, "cf", types.SimpleNamespace(wait=interrupted, FIRST_COMPLETED=cf.FIRST_COMPLETED))
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep({"base": HEAP, "vary": {"width_over_d": [50, 100]}}, tmp_path,
                        echo=lambda s: None, use_tqdm=False)
    assert len(workers) == 1, workers            # two tasks, one worker by default (mutant: workers=2)
    deadline = time.monotonic() + 20
    for p in workers:          # the pool's own thread may reap it first: poll, do not race it in join()
        while p.exitcode is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert p.exitcode == -signal.SIGTERM, p.exitcode
    assert not list((tmp_path / "cases").glob("*/summary.json"))       # stopped before any case finished


# --------------------------------------------------------------------------- progress lines, ETA
def test_the_eta_is_the_mean_time_per_case_times_the_cases_left(monkeypatch):
    clock = iter([100.0, 110.0, 120.0, 150.0])
    monkeypatch.setattr(sweep, "time", types.SimpleNamespace(perf_counter=lambda: next(clock)))
    buf = io.StringIO()
    bar = sweep._LinePrinter(4, stream=buf)
    for label, outcome in (("a", "converged"), ("b", "error"), ("c", "converged")):
        bar.update(label, outcome)
    assert buf.getvalue().splitlines() == ["[1/4] a: converged | failed 0 | elapsed 10.0 s | ETA 30 s",
                                           "[2/4] b: error | failed 1 | elapsed 20.0 s | ETA 20 s",
                                           "[3/4] c: converged | failed 1 | elapsed 50.0 s | ETA 17 s"]


# --------------------------------------------------------------------------- tasks
def test_run_chain_writes_its_cases_into_a_fresh_output_folder(tmp_path):
    """run_chain is the task an executor runs (docs/sweeps.md): it creates the case folders it
    needs and returns the table rows (mutants: mkdir without parents; the rows not returned)."""
    (c,) = sweep.expand({"base": HEAP, "vary": {"width_over_d": [50]}})
    rows = sweep.run_chain([{"case": c.case, "hash": c.hash, "inputs": c.inputs}], str(tmp_path / "new"))
    s = json.loads((tmp_path / "new" / "cases" / c.folder_name / "summary.json").read_text())
    assert s["sweep"] == {"hash": c.hash, "inputs": {"width_over_d": 50}} and s["outcome"] == "converged"
    assert [(r["hash"], r["outcome"], r["H_over_d"]) for r in rows] == [(c.hash, "converged", s["H_over_d"])]


def test_run_chain_makes_no_plots_unless_asked(tmp_path, monkeypatch):
    """(mutant: run_chain's plot default True; the incline solver and writer are stand-ins)."""
    def solve(cases, cache=None, progress=None):
        for case in cases:
            progress(case, "converged")
    plots = _stand_in_incline(monkeypatch, solve)
    (c,) = sweep.expand({"base": INCLINE})
    sweep.run_chain([{"case": c.case, "hash": c.hash, "inputs": c.inputs}], str(tmp_path))
    sweep.run_chain([{"case": c.case, "hash": c.hash, "inputs": c.inputs}], str(tmp_path), True)
    assert plots == [False, True]


def _stand_in_incline(monkeypatch, solve):
    """Replace the incline solver by ``solve`` and the incline writer by one that writes a summary
    like the real one (its inclination through radians and back); returns the plot flags seen."""
    from kinetic_bvp.io import files as kio
    from kinetic_bvp.studies import runner
    plots = []

    def write(case, sol, outdir, plot=True, folder=None, extra=None):
        plots.append(plot)
        kio.atomic_write_json(Path(folder) / sweep.SUMMARY, dict(
            {"holdup": case["holdup"], "inclination_deg": math.degrees(math.radians(case["inclination_deg"])),
             "outcome": sol, "converged": sol == "converged", "case": case}, **extra))
    monkeypatch.setattr(runner, "solve_incline_cases", solve)
    monkeypatch.setattr(runner, "write_incline_result", write)
    return plots


def test_a_chain_that_breaks_keeps_its_finished_cases_and_retries_the_rest_one_by_one(tmp_path, monkeypatch):
    """The continuation of an incline chain raises after its first case: that case is kept (not
    solved again), the others are solved one by one, and one that fails alone is recorded as an
    error with its message.  The solver and the incline writer are stand-ins (a real chain takes
    seconds).  Mutants: the finished case not marked done, or the test inverted (solved twice); the
    one-by-one solve removed; the error summary not written; the summary's inclination
    (24.000000000000004) used instead of the input; plot on by default."""
    calls = []

    def solve(cases, cache=None, progress=None):
        calls.append([c["holdup"] for c in cases])
        if len(cases) > 1:
            progress(cases[0], "converged")
            raise RuntimeError("the chain broke")
        if cases[0]["holdup"] == 3.0:
            raise RuntimeError("alone too")
        progress(cases[0], "converged")
    plots = _stand_in_incline(monkeypatch, solve)
    res = _run({"base": dict(INCLINE, inclination_deg=24), "vary": {"holdup": [2, 3, 4]}}, tmp_path)
    assert calls == [[2.0, 3.0, 4.0], [3.0], [4.0]]
    assert (res.computed, res.failed) == (3, 1) and plots == [False, False]
    rows = [dict(zip(_table(tmp_path)[0], r)) for r in _table(tmp_path)[1:]]
    assert [(r["holdup"], r["inclination_deg"], r["outcome"]) for r in rows] == \
        [("2.0", "24", "converged"), ("3.0", "24", "error"), ("4.0", "24", "converged")]
    s = json.loads((tmp_path / "cases" / res.cases[1].folder_name / sweep.SUMMARY).read_text())
    assert s["outcome"] == "error" and s["message"] == "RuntimeError: alone too"
    assert s["sweep"]["hash"] == res.cases[1].hash


def test_the_longest_chain_is_started_first(tmp_path, monkeypatch):
    """(mutant: reverse=True dropped from the sort, which started the single case first)."""
    calls = []

    def solve(cases, cache=None, progress=None):
        calls.append([(c["inclination_deg"], c["holdup"]) for c in cases])
        for c in cases:
            progress(c, "converged")
    _stand_in_incline(monkeypatch, solve)
    res = _run({"base": INCLINE, "mode": "zip", "vary": {"inclination_deg": [22, 24, 24], "holdup": [2, 3, 4]}},
               tmp_path)
    assert res.computed == 3
    assert calls == [[(24, 3.0), (24, 4.0)], [(22, 2.0)]]


def test_results_csv_follows_the_cases_of_a_running_chain(tmp_path, monkeypatch):
    """docs/sweeps.md: results.csv is rewritten after every case, also while the chain that solves
    it is still running (the caller polls the summaries the worker writes).  The stand-in solver
    waits for each case to appear in results.csv before it solves the next (mutants: the poll of
    the summaries removed or its hash test broken, which reported a chain's cases only at its end)."""
    seen = []

    def solve(cases, cache=None, progress=None):
        for c in cases:
            progress(c, "converged")
            h, t0 = sweep.case_hash(c), time.monotonic()
            while time.monotonic() - t0 < 2.0 and h not in _text(tmp_path / "results.csv"):
                time.sleep(0.01)
            seen.append(h in _text(tmp_path / "results.csv"))
            if not seen[-1]:
                break
    _stand_in_incline(monkeypatch, solve)
    res = _run({"base": INCLINE, "vary": {"holdup": [2, 3]}}, tmp_path, poll_s=0.02)
    assert seen == [True, True] and res.computed == 2


def _text(path):
    try:
        return Path(path).read_text()
    except FileNotFoundError:
        return ""


def test_an_unguarded_script_is_told_to_use_the_main_guard(tmp_path):
    # the spawned workers import the main script again; without the guard they die starting up,
    # and every case failed with outcome "error" and no reason before this message existed
    import subprocess
    import sys
    script = tmp_path / "unguarded.py"
    script.write_text("from kinetic_bvp.studies.sweep import run_sweep\n"
                      f"run_sweep({{'base': {str(ROOT / 'configs' / 'fig1_25deg.yaml')!r}, 'mode': 'grid', "
                      f"'vary': {{'holdup': [9, 10]}}}}, {str(tmp_path / 'out')!r}, workers=1)\n")
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert "WorkerStartupError" in r.stderr and 'if __name__ == "__main__":' in r.stderr, r.stderr[-2000:]
