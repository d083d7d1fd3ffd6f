"""Parameter sweeps: a YAML sweep spec -> resolved cases -> parallel, resumable runs -> a tidy table.

Sweep spec (YAML, see ``docs/sweeps.md``)::

    base: ../configs/fig1_22deg.yaml    # a case file (relative to the spec) or an inline case mapping
    mode: grid                          # grid (cartesian product, default) or zip
    vary:
      inclination_deg: [22, 25]
      holdup: {start: 2, stop: 26, step: 0.5}     # stop included (within step/1e6)
      numerics.intervals: {start: 100, stop: 200, num: 3}   # linspace; dotted keys as --set

Each combination is applied to the base case with :func:`config.apply_overrides`
and expanded with :func:`config.resolve` (a base hold-up list not varied stays a
list: each entry is its own case).  Every resolved case gets a content hash
(sha256 of its canonical JSON); its results go to ``OUTDIR/cases/<hash[:16]>/``
(``profile.csv``, then ``summary.json`` last, both atomic), and the summary
carries ``sweep.hash``.  A case whose summary has the same hash is skipped on a
re-run (``retry_failed`` re-runs the failed ones).  ``OUTDIR/results.csv`` is
rewritten atomically after every case.

Parallelism: incline cases that differ only in hold-up form a chain run in one
task (one worker), by :func:`runner.solve_incline_cases` (continuation along
hold-up).  Tasks are submitted to any executor with ``submit`` returning a
``concurrent.futures.Future`` (default: the studies' one process pool,
:class:`~kinetic_bvp.execution.pool.WorkerPool`; a Dask ``Client(...).get_executor()`` works too).  CasADi objects never cross process
boundaries: a task receives plain case dicts and builds its solvers in the
worker (cached per process and thread).  Workers write the per-case files
themselves (the output folder must be on a file system they share with the
caller); the caller polls the case folders for progress.
"""
from __future__ import annotations

import concurrent.futures as cf
import copy
import csv
import hashlib
import io as _io
import itertools
import json
import math
import os
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ..execution.pool import MAIN_GUARD_HINT, WorkerLost, WorkerPool
from ..io import config as cfg
from ..scenes import DEFAULT_SCENE, SCENES, scene_of
from ..io import files as io
from ..status import Status

SUMMARY = "summary.json"
RESULT_COLUMNS = ("holdup", "inclination_deg", "H_over_d", "U_over_sqrt_gd", "flow_rate", "iterations",
                  "wall_time_s", "outcome", "hash")
SPEC_KEYS = {"base", "vary", "mode", "name", "description"}
DEFAULT_MAX_CASES = 10000      # cases one sweep may create (kinetic-bvp sweep --max-cases)


# ---------------------------------------------------------------------------
# Spec -> cases
# ---------------------------------------------------------------------------
@dataclass
class SweepCase:
    """One resolved case of a sweep: its varied inputs, the resolved case, its content hash."""

    index: int
    inputs: dict
    case: dict
    hash: str = ""
    chain: str = ""

    @property
    def folder_name(self) -> str:
        return self.hash[:16]

    @property
    def label(self) -> str:
        return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in self.inputs.items()) \
            or self.case.get("id", "")


def case_hash(case: dict) -> str:
    """sha256 of the canonical JSON of a resolved case."""
    text = json.dumps(case, sort_keys=True, separators=(",", ":"), default=io._default)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _round(v: float) -> float:
    """Remove the float noise of linspace / arange (0.30000000000000004 -> 0.3)."""
    return float(f"{v:.12g}")


def _range_number(key, name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise cfg.CaseError(f"vary.{key}.{name} = {value!r} must be a finite number")
    return float(value)


def expand_values(key: str, spec, max_cases: int | None = DEFAULT_MAX_CASES):
    """A vary entry: a list, a scalar, or a range {start, stop, num} / {start, stop, step} (stop included).
    A range of more than ``max_cases`` values is refused before it is built."""
    if isinstance(spec, list):
        if not spec:
            raise cfg.CaseError(f"vary.{key} is an empty list")
        return list(spec)
    if isinstance(spec, dict):
        keys = set(spec)
        if keys == {"start", "stop", "num"}:
            a, b = (_range_number(key, k, spec[k]) for k in ("start", "stop"))
            n = spec["num"]
            if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                raise cfg.CaseError(f"vary.{key}.num = {n!r} must be a positive integer")
            if max_cases is not None and n > max_cases:
                raise cfg.CaseError(f"vary.{key}.num = {n} exceeds the cap of {max_cases} cases "
                                    "(--max-cases raises it)")
            if n == 1:
                return [_round(float(a))]
            return [_round(a + (b - a) * k / (n - 1)) for k in range(n)]
        if keys == {"start", "stop", "step"}:
            a, b, s = (_range_number(key, k, spec[k]) for k in ("start", "stop", "step"))
            if not s or (b - a) / s < 0:
                raise cfg.CaseError(f"vary.{key}: step {s:g} does not lead from {a:g} to {b:g}")
            count = (b - a) / s + 1
            if not math.isfinite(count) or (max_cases is not None and count > max_cases + 1):
                raise cfg.CaseError(f"vary.{key}: step {s:g} from {a:g} to {b:g} gives {count:.3g} values, more "
                                    f"than the cap of {max_cases} cases (--max-cases raises it)")
            n = int(math.floor((b - a) / s + 1e-6)) + 1
            return [_round(a + k * s) for k in range(n)]
        raise cfg.CaseError(f"vary.{key} = {spec!r}: a range is {{start, stop, num}} or {{start, stop, step}}")
    return [spec]


def _yaml_value(v) -> str:
    """A value as YAML text that config.apply_overrides parses back to the same value."""
    text = yaml.safe_dump(v, default_flow_style=True, width=float("inf")).strip()
    if text.endswith("..."):
        text = text[:-3].strip()
    return text


def load_spec(spec_or_path) -> tuple[dict, dict]:
    """(spec, base case dict) from a sweep YAML path or a spec mapping."""
    base_dir = Path(".")
    if isinstance(spec_or_path, (str, Path)):
        p = Path(spec_or_path)
        spec = cfg.read_yaml_file(p, what="sweep file")
        base_dir = p.parent
        if not isinstance(spec, dict):
            raise cfg.CaseError(f"sweep file {p}: a sweep file is a mapping with 'base' and 'vary'")
        spec.setdefault("name", io.sanitise_path_part(p.stem, "sweep"))
    else:
        if not isinstance(spec_or_path, dict):
            raise cfg.CaseError(f"a sweep spec is a mapping with 'base' and 'vary', not {type(spec_or_path).__name__}")
        spec = copy.deepcopy(spec_or_path)
    for k in spec:
        if k not in SPEC_KEYS:
            raise cfg.CaseError(f"unknown sweep key '{k}'" + cfg._suggest(k, SPEC_KEYS))
    if "name" in spec:
        io.check_path_part("name", spec["name"])
    if "description" in spec:
        cfg.check_free_text("description", spec["description"])
    if "base" not in spec:
        raise cfg.CaseError("a sweep needs 'base': a case file path or an inline case mapping")
    base = spec["base"]
    if isinstance(base, str):
        bp = Path(base)
        if not bp.is_absolute():
            bp = base_dir / bp
        base = cfg.load_yaml(bp)
    elif isinstance(base, dict):
        base = copy.deepcopy(base)
        base.setdefault("name", str(spec.get("name", "sweep")))
    else:
        raise cfg.CaseError(f"base = {base!r}: give a case file path or an inline case mapping")
    mode = spec.get("mode", "grid")
    if not isinstance(mode, str) or mode not in ("grid", "zip"):
        raise cfg.CaseError(f"mode = {mode!r} is not allowed: choose 'grid' (cartesian) or 'zip'")
    vary = spec.get("vary") or {}
    if not isinstance(vary, dict):
        raise cfg.CaseError(f"vary = {vary!r} must be a mapping of case keys to lists or ranges")
    for k in vary:
        if not isinstance(k, str) or not k:
            raise cfg.CaseError(f"vary key {k!r} must be a case key (dotted keys reach into blocks)")
    return spec, base


def expand(spec_or_path, max_cases: int | None = DEFAULT_MAX_CASES) -> list[SweepCase]:
    """All resolved cases of a sweep, in order (grid: last key fastest; zip: position by position).

    A sweep may create at most ``max_cases`` cases (None: no cap); the count is checked
    before any case is built.  Errors name the sweep file."""
    with cfg.in_file(spec_or_path if isinstance(spec_or_path, (str, Path)) else "sweep spec"):
        return _expand(spec_or_path, max_cases)


def _expand(spec_or_path, max_cases):
    spec, base = load_spec(spec_or_path)
    vary = spec.get("vary") or {}
    keys = list(vary)
    values = [expand_values(k, vary[k], max_cases) for k in keys]
    if spec.get("mode", "grid") == "zip":
        lens = {k: len(v) for k, v in zip(keys, values)}
        if len(set(lens.values())) > 1:
            raise cfg.CaseError(f"mode: zip needs lists of equal length, got {lens}")
        combos = list(zip(*values))
    else:
        total = math.prod(len(v) for v in values)
        base_list = base.get(scene_of(base).list_key) if base.get("scene", DEFAULT_SCENE) in SCENES else None
        total *= len(base_list) if isinstance(base_list, list) and base_list else 1
        if max_cases is not None and total > max_cases:
            raise cfg.CaseError(f"the sweep would create {total} cases: at most {max_cases} "
                                f"(--max-cases raises the cap)")
        combos = list(itertools.product(*values))
    out: list[SweepCase] = []
    seen = {}
    for combo in combos:
        inputs = dict(zip(keys, combo))
        overrides = [f"{k}={_yaml_value(v)}" for k, v in inputs.items()]
        try:
            resolved = cfg.resolve(cfg.apply_overrides(base, overrides))
        except cfg.CaseError as err:
            where = ", ".join(f"{k}={cfg._short(v, 40)}" for k, v in inputs.items())
            raise cfg.CaseError(f"{err}" + (f" (in the sweep's case {where})" if where else "")) from None
        for case in resolved:
            sc = SweepCase(len(out), dict(inputs), case)
            sc.hash = case_hash(case)
            if sc.hash in seen:          # the same case twice (e.g. repeated values): run it once
                continue
            seen[sc.hash] = sc.index
            list_key = scene_of(case).list_key
            if list_key not in inputs and isinstance(base.get(list_key), list):
                sc.inputs[list_key] = case[list_key]     # the base's list: each entry is a case
            sc.chain = chain_key(case)
            out.append(sc)
            if max_cases is not None and len(out) > max_cases:
                raise cfg.CaseError(f"the sweep creates more than {max_cases} cases (--max-cases raises the cap)")
    return out


def chain_key(case: dict) -> str:
    """Cases of a chained scene with the same key differ only in its list key (the incline's
    hold-up): one continuation chain.  Other cases are chains of one."""
    sc = scene_of(case)
    if not sc.chained:
        return f"{sc.name}:" + case_hash(case)
    return f"{sc.name}:" + case_hash({k: v for k, v in case.items() if k not in (sc.list_key, "id")})


# ---------------------------------------------------------------------------
# Worker side (runs in the executor's processes: only plain data in and out)
# ---------------------------------------------------------------------------
_LOCAL = threading.local()


def _solver_cache() -> dict:
    """Per-process (and per-thread) solver cache: CasADi objects stay in the process that built them."""
    if not hasattr(_LOCAL, "cache"):
        _LOCAL.cache = {}
    return _LOCAL.cache


def _chain_handler():
    """The handler of a sweep's worker process (:class:`~kinetic_bvp.execution.pool.WorkerPool`):
    a task is (items, outdir, plot), run by :func:`run_chain`."""
    return lambda task: run_chain(*task)


def _row_from_summary(summary: dict, h: str) -> dict:
    row = {k: summary.get(k) for k in RESULT_COLUMNS if k != "hash"}
    case = summary.get("case") or {}
    # the inputs as given (the summary's inclination went through radians and back: 24.000000000000004)
    for k in ("holdup", "inclination_deg"):
        if case.get(k) is not None:
            row[k] = case[k]
    row["hash"] = h
    return row


def write_case(folder: Path, case: dict, h: str, inputs: dict, sol=None, heap_result=None,
               plot: bool = False) -> dict:
    """Write one case's results atomically (profile.csv first, summary.json last); returns the summary.

    Incline cases go through :func:`runner.write_incline_result` into an explicit folder,
    with the sweep's hash and inputs in the summary (the resume key).
    """
    folder = Path(folder)
    extra = {"sweep": {"hash": h, "inputs": inputs}}
    if heap_result is not None:
        folder.mkdir(parents=True, exist_ok=True)
        summary = dict(heap_result, **extra)
        io.atomic_write_json(folder / SUMMARY, summary)
        return summary
    from .runner import write_incline_result
    write_incline_result(case, sol, folder, plot=plot, folder=folder, extra=extra)
    return json.loads((folder / SUMMARY).read_text())


def _error_summary(case: dict, err: BaseException) -> dict:
    return {"holdup": case.get("holdup"), "inclination_deg": case.get("inclination_deg"),
            Status.CONVERGED: False, "outcome": Status.ERROR,
            "message": f"{type(err).__name__}: {err}", "traceback": traceback.format_exc(limit=5),
            "case": case}


def run_chain(items: list[dict], outdir: str, plot: bool = False) -> list[dict]:
    """Task: solve a chain of cases (plain dicts ``{case, hash, inputs}``) and write each as it completes.

    Incline: :func:`runner.solve_incline_cases` (continuation along hold-up) with a
    progress callback that writes the case; heap: :func:`runner.run_heap_case`.
    Never raises for a failing case: an exception is recorded as outcome 'error'.
    Returns the result-table rows.
    """
    from . import runner
    outdir = Path(outdir)
    rows = []
    by_id = {id(it["case"]): it for it in items}

    def record(it, sol=None, heap_result=None):
        s = write_case(outdir / "cases" / it["hash"][:16], it["case"], it["hash"], it["inputs"], sol=sol,
                       heap_result=heap_result, plot=plot)
        rows.append(_row_from_summary(s, it["hash"]))

    todo = list(items)
    if items and not scene_of(items[0]["case"]).bvp:
        for it in todo:
            try:
                record(it, heap_result=runner.run_heap_case(it["case"]))
            except Exception as err:  # noqa: BLE001 - a failing case never stops the sweep
                record(it, heap_result=_error_summary(it["case"], err))
        return rows
    done = set()

    def progress(case, sol):
        it = by_id[id(case)]
        record(it, sol=sol)
        done.add(it["hash"])

    cache = _solver_cache()
    try:
        runner.solve_incline_cases([it["case"] for it in todo], cache=cache, progress=progress)
    except Exception:  # noqa: BLE001 - fall back to the cases one by one
        for it in todo:
            if it["hash"] in done:
                continue
            try:
                runner.solve_incline_cases([it["case"]], cache=cache, progress=progress)
            except Exception as err:  # noqa: BLE001
                record(it, heap_result=_error_summary(it["case"], err))
                done.add(it["hash"])
    return rows


# ---------------------------------------------------------------------------
# Caller side
# ---------------------------------------------------------------------------
class _LinePrinter:
    """Progress without tqdm: one line per finished case with done / failed / elapsed / ETA."""

    def __init__(self, total, stream=None):
        self.total, self.n, self.failed, self.t0 = total, 0, 0, time.perf_counter()
        self.stream = stream or sys.stderr

    def update(self, label, outcome):
        self.n += 1
        self.failed += outcome != Status.CONVERGED
        el = time.perf_counter() - self.t0
        eta = el / self.n * (self.total - self.n) if self.n else math.nan
        print(f"[{self.n}/{self.total}] {label}: {outcome} | failed {self.failed} | elapsed {el:.1f} s | "
              f"ETA {eta:.0f} s", file=self.stream, flush=True)

    def close(self):
        pass


class _TqdmBar:
    def __init__(self, total):
        from tqdm import tqdm
        self.bar, self.failed = tqdm(total=total, unit="case", file=sys.stderr), 0

    def update(self, label, outcome):
        self.failed += outcome != Status.CONVERGED
        self.bar.set_postfix_str(f"failed {self.failed}")
        self.bar.update(1)

    def close(self):
        self.bar.close()


def _progress_bar(total, use_tqdm=None):
    if use_tqdm is not False:
        try:
            import tqdm  # noqa: F401
            return _TqdmBar(total)
        except ImportError:
            pass
    return _LinePrinter(total)


def read_summary(folder: Path):
    """The summary of a case folder, or None if absent or unreadable."""
    try:
        return json.loads((Path(folder) / SUMMARY).read_text())
    except (OSError, ValueError):
        return None


def clean_temp_files(outdir: Path) -> int:
    """Remove temporary files of io.atomic_write_* left by killed runs (``.NAME.<pid>.XXXX.tmp``
    of processes that no longer run); in-flight files of live processes are kept."""
    outdir = Path(outdir)
    return io.clean_stale_temp_files([outdir, *sorted(p for p in (outdir / "cases").glob("*") if p.is_dir())])


LOCK = ".sweep.lock"


class FolderLock:
    """An exclusive lock on a sweep's output folder (``OUTDIR/.sweep.lock``, ``flock``): a second
    sweep on a folder in use is refused at once with a :class:`kinetic_bvp.io.config.CaseError`
    naming the process that holds it.  The lock goes with the process: a killed sweep leaves
    no stale lock."""

    def __init__(self, outdir: Path):
        self.path = Path(outdir) / LOCK
        self.fh = None

    def __enter__(self):
        import fcntl
        fh = open(self.path, "a+")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.seek(0)
            words = fh.read().split()
            fh.close()
            pid = int(words[1]) if len(words) == 2 and words[0] == "pid" and words[1].isdigit() else None
            who = f"process {pid}" if pid is not None and io._alive(pid) else "another process"
            raise cfg.CaseError(f"-o {self.path.parent}: the folder is in use by another sweep ({who} holds "
                                f"{self.path.name}); wait for it to finish or give another folder") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()}\n")
        fh.flush()
        self.fh = fh
        return self

    def __exit__(self, *exc):
        if self.fh is not None:
            self.fh.close()        # closing releases the lock
            self.fh = None
        return False


def write_results(outdir: Path, cases: list[SweepCase], rows: dict):
    """OUTDIR/results.csv: one row per finished case, in sweep order (atomic)."""
    keys = []
    for c in cases:
        for k in c.inputs:
            if k not in keys:
                keys.append(k)
    header = [k for k in keys if k not in RESULT_COLUMNS] + list(RESULT_COLUMNS)
    buf = _io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for c in cases:
        if c.hash not in rows:
            continue
        r = dict(rows[c.hash])
        for k, v in c.inputs.items():
            r.setdefault(k, v)
            if k not in RESULT_COLUMNS:
                r[k] = v
        w.writerow(["" if r.get(k) is None else (repr(r[k]) if isinstance(r[k], float) else r[k])
                    for k in header])
    io.atomic_write_text(Path(outdir) / "results.csv", buf.getvalue())


@dataclass
class SweepResult:
    cases: list
    rows: dict = field(default_factory=dict)
    skipped: int = 0
    computed: int = 0
    failed: int = 0
    wall_time_s: float = 0.0


def run_sweep(spec_or_path, outdir, workers: int = 1, executor=None, retry_failed: bool = False,
              plot: bool = False, echo=None, use_tqdm=None, poll_s: float = 0.25,
              max_cases: int | None = DEFAULT_MAX_CASES) -> SweepResult:
    """Run a sweep; see the module docstring and :func:`_run_sweep`.  The output folder is
    locked for the run (:class:`FolderLock`)."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise cfg.CaseError(f"workers = {workers!r} must be a whole number of at least 1")
    cases = expand(spec_or_path, max_cases=max_cases)
    outdir = io.prepare_output_dir(outdir)
    with FolderLock(outdir):
        return _run_sweep(cases, outdir, workers, executor, retry_failed, plot, echo, use_tqdm, poll_s)


def _run_sweep(cases, outdir, workers, executor, retry_failed, plot, echo, use_tqdm, poll_s) -> SweepResult:
    """Run a sweep; see the module docstring.

    ``executor``: any object with ``submit(fn, *args)`` returning a
    ``concurrent.futures.Future`` (e.g. ``distributed.Client(addr).get_executor()``);
    default the studies' own pool, :class:`~kinetic_bvp.execution.pool.WorkerPool` with
    ``workers`` spawned processes that exit when this one dies.  ``echo``
    receives log lines ("skipped ..."); default: print to stderr.
    """
    t0 = time.perf_counter()
    echo = echo or (lambda s: print(s, file=sys.stderr, flush=True))
    outdir = Path(outdir)
    (outdir / "cases").mkdir(parents=True, exist_ok=True)
    removed = clean_temp_files(outdir)
    if removed:
        echo(f"removed {removed} temporary file(s) of an interrupted run")
    io.atomic_write_json(outdir / "sweep.json", {
        "cases": [{"hash": c.hash, "folder": f"cases/{c.folder_name}", "inputs": c.inputs, "chain": c.chain}
                  for c in cases]})
    res = SweepResult(cases)
    todo = []
    for c in cases:
        s = read_summary(outdir / "cases" / c.folder_name)
        if s is not None and (s.get("sweep") or {}).get("hash") == c.hash and \
                not (retry_failed and s.get("outcome") != Status.CONVERGED):
            res.rows[c.hash] = _row_from_summary(s, c.hash)
            res.skipped += 1
            echo(f"skipped {c.folder_name} ({c.label}): {s.get('outcome')} in an earlier run")
        else:
            todo.append(c)
    res.failed = sum(r.get("outcome") != Status.CONVERGED for r in res.rows.values())
    write_results(outdir, cases, res.rows)
    chains: dict[str, list[SweepCase]] = {}
    for c in todo:
        chains.setdefault(c.chain, []).append(c)
    if not todo:
        res.wall_time_s = time.perf_counter() - t0
        return res
    bar = _progress_bar(len(todo), use_tqdm)
    own = executor is None
    if own:
        executor = WorkerPool(_chain_handler, (), workers=workers)
    pending = {c.hash: c for c in todo}

    def finish(c: SweepCase, row: dict):
        if c.hash not in pending:
            return
        del pending[c.hash]
        res.rows[c.hash] = row
        res.computed += 1
        res.failed += row.get("outcome") != Status.CONVERGED
        write_results(outdir, cases, res.rows)
        bar.update(c.label, row.get("outcome"))

    # big chains first: the longest tasks should not start last
    order = sorted(chains.values(), key=len, reverse=True)
    futures = {}
    try:
        for chain in order:
            items = [{"case": c.case, "hash": c.hash, "inputs": c.inputs} for c in chain]
            task = (items, str(outdir), plot)
            futures[executor.submit(task) if own else executor.submit(run_chain, *task)] = chain
        not_done = set(futures)
        while not_done:
            done, not_done = cf.wait(not_done, timeout=poll_s, return_when=cf.FIRST_COMPLETED)
            # cases finished inside running chains: the workers' summaries are the channel
            for h, c in list(pending.items()):
                s = read_summary(outdir / "cases" / c.folder_name)
                if s is not None and (s.get("sweep") or {}).get("hash") == h:
                    finish(c, _row_from_summary(s, h))
            for fut in done:
                chain = futures[fut]
                try:
                    rows = {r["hash"]: r for r in fut.result()}
                except Exception as err:  # noqa: BLE001 - a crashed worker never stops the sweep
                    rows = {}
                    echo(f"a task of {len(chain)} case(s) failed: {task_failure_text(err)}")
                for c in chain:
                    finish(c, rows.get(c.hash) or {"holdup": c.case.get("holdup"),
                                                    "inclination_deg": c.case.get("inclination_deg"),
                                                    "outcome": "error", "hash": c.hash})
    except BaseException:
        # interrupted (Ctrl-C, SIGTERM): stop our workers now; finished cases are on disk
        if own:
            executor.terminate()
            own = False
        raise
    finally:
        bar.close()
        if own:
            executor.shutdown(wait=True)
    res.wall_time_s = time.perf_counter() - t0
    return res


def task_failure_text(err: BaseException) -> str:
    """Why a worker's task failed, with what to try when the worker process itself died."""
    from concurrent.futures.process import BrokenProcessPool
    text = f"{type(err).__name__}: {str(err).rstrip('.')}"
    if isinstance(err, BrokenProcessPool):        # an external executor's processes
        text += (". The worker processes died (killed, out of memory, or failing to start). " + MAIN_GUARD_HINT)
    elif isinstance(err, WorkerLost):
        text += ". Killed, out of memory, or a crash in the solver: run the case alone (kinetic-bvp run) to see"
    return text

