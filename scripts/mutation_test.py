"""Mutation testing of kinetic_bvp with a small AST mutator of our own (issue 17, item 6).

For each module it enumerates single-point mutants, applies each one to a private copy of the
repository and runs a targeted test subset with ``-x``; a mutant is *killed* if a test fails (or
the run times out), *survived* if the subset passes.  Not in CI: run it by hand after changing a
module or its tests.  See docs/mutation.md.

    python scripts/mutation_test.py --modules boundary,rheology,io -o output/mutation
    python scripts/mutation_test.py --modules heap --list            # enumerate only
    python scripts/mutation_test.py --modules config --max-mutants 60 --jobs 2 -o output/mutation
    python scripts/mutation_test.py --equivalent scripts/mutation_equivalent.txt ...

Mutation operators
    const     numbers: float c -> c*1.1 (0.0 -> 1.0), int c -> c+1; bool True <-> False
    binop     + <-> -, * <-> /, ** -> *, // -> /, % -> *   (also in augmented assignments)
    cmp       < <-> <=, > <-> >=, == <-> !=, is <-> is not, in <-> not in
    boolop    and <-> or
    not       not x -> x
    neg       -x -> x
    stmt      a raise, an augmented assignment, an assignment to an attribute or item, or a bare
              call statement inside a function body -> pass   (off with --no-stmt)

Skipped as message-only (tagged, never run): nodes inside f-strings, ``"..." % x`` and ``.format()``
formatting, the arguments of a raised exception, of print/logging/warnings calls and of assert
messages, assignments to message variables (msg, shown, why, where, ...), ``__repr__``/``__str__``,
docstrings, annotations, and lines or blocks marked ``pragma: no cover`` / ``no mutate``.

Each run copies the repository (kinetic_bvp, tests, configs, scripts, docs, pyproject.toml,
README.md) once into a snapshot, then into one work folder per job; a mutant is written over the
module in its job's folder, pytest runs there with PYTHONPATH=<folder> (checked at start: the
editable install does not win, and ``tests/`` computes ROOT from its own location), and the
original is put back.  Other people's edits to /work/main during a run therefore do not leak in.

Results go to OUTDIR/mutants.csv as they come (resumable: mutants already in the CSV with the same
source line are skipped), the summary to OUTDIR/summary.txt.  Score = killed / (run - equivalent),
timeouts counting as killed.
"""
from __future__ import annotations

import argparse
import ast
import copy
import csv
import json
import math
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PACKAGE = "kinetic_bvp"
COPY_ITEMS = [PACKAGE, "tests", "configs", "scripts", "docs", "pyproject.toml", "README.md"]
IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", ".pytest_cache", ".hypothesis", "output*",
                                "*.egg-info")

# Targeted test subsets: the tests that exercise each module, fastest-failing first.  Left out for
# time: test_fuzz_cli (~40 s, uses io/config), test_envelope (~35 s, uses rheology),
# test_malformed_corpus; add them with --tests when a module's survivors point there.
TESTS = {
    "physics/backend.py": ["test_backend", "test_derivations", "test_boundary_independent"],
    "studies/baseline.py": ["test_baseline_checks", "test_baseline"],
    "bvp/solve.py": ["test_bvp_solve", "test_stiff"],
    "physics/boundary.py": ["test_boundary_independent", "test_config", "test_backend", "test_derivations"],
    "cli.py": ["test_cli_checks", "test_commands", "test_outcomes", "test_inputs", "test_incline"],
    "bvp/collocation.py": ["test_collocation_layout", "test_collocation", "test_incline",
                       "test_ivp_independent"],
    "io/config.py": ["test_ranges", "test_case_files", "test_config", "test_inputs"],
    "physics/constitutive.py": ["test_derivations", "test_backend", "test_boundary_independent",
                        "test_ivp_independent", "test_heap"],
    "studies/envelope.py": ["test_envelope_checks", "test_envelope"],
    "scenes/incline/diagnosis.py": ["test_envelope_checks", "test_runner_checks", "test_outcomes", "test_envelope"],
    "scenes/incline/figures.py": ["test_figure_content", "test_figure_checks", "test_commands"],
    "studies/fit.py": ["test_fit_checks", "test_fit", "test_sensitivity"],
    "scenes/incline/starts.py": ["test_guess_independent", "test_guess", "test_incline", "test_ivp_independent"],
    "scenes/heap/theory.py": ["test_heap", "test_inputs", "test_outcomes"],
    "scenes/heap/figures.py": ["test_heap_figures_checks", "test_heap", "test_commands"],
    "scenes/incline/problem.py": ["test_transform", "test_incline", "test_ivp_independent"],
    "io/files.py": ["test_io", "test_inputs", "test_sweep", "test_incline", "test_commands"],
    "studies/jacobian.py": ["test_jacobian_checks", "test_jacobian"],
    "physics/model.py": ["test_material_independent", "test_derivations", "test_backend",
                 "test_boundary_independent", "test_ivp_independent", "test_incline"],
    "physics/reference.py": ["test_reference", "test_figure_content"],
    "physics/rheology.py": ["test_derivations", "test_backend", "test_ivp_independent", "test_heap",
                    "test_incline"],
    "studies/runner.py": ["test_runner_checks", "test_outcomes", "test_commands"],
    "scenes/incline/sensitivity.py": ["test_sensitivity_checks", "test_sensitivity"],
    "scenes/incline/solution.py": ["test_incline", "test_guards", "test_ivp_independent", "test_solution_io"],
    "scenes/incline/solver.py": ["test_solver_control", "test_solver_paths", "test_incline", "test_guards",
                  "test_ivp_independent", "test_collocation", "test_outcomes"],
    "bvp/driver.py": ["test_stiff_parts", "test_stiff", "test_solver_control"],
    "bvp/error.py": ["test_stiff_parts", "test_stiff", "test_solver_control"],
    "bvp/mesh.py": ["test_stiff_parts", "test_collocation", "test_solver_control"],
    "bvp/newton.py": ["test_solver_control", "test_stiff_parts", "test_stiff"],
    "bvp/continuation.py": ["test_stiff_parts", "test_solver_control", "test_solver_paths"],
    "bvp/problems.py": ["test_stiff", "test_stiff_parts", "test_bvp_solve"],
    "bvp/result.py": ["test_bvp_solve", "test_stiff_parts"],
    "bvp/piecewise.py": ["test_piecewise"],
    "scenes/incline/exact.py": ["test_exact_switch", "test_incline"],
    "bvp/stacked.py": ["test_stacked", "test_exact_switch"],
    "bvp/verify.py": ["test_incline", "test_guards", "test_ivp_independent"],
    "bvp/problem.py": ["test_collocation_layout", "test_collocation", "test_stiff_parts"],
    "status.py": ["test_status", "test_outcomes"],
    "execution/pool.py": ["test_pool", "test_sweep_rules", "test_envelope_checks"],
    "studies/planner.py": ["test_planner", "test_runner_checks", "test_fit_checks", "test_envelope_checks"],
    "studies/sweep.py": ["test_sweep_rules", "test_inputs", "test_sweep", "test_outcomes"],
}

MESSAGE_NAMES = {"msg", "message", "messages", "shown", "why", "where", "reason", "hint", "note",
                 "label", "labels", "title", "desc", "description"}
MESSAGE_CALLS = {"print", "warn", "debug", "info", "warning", "error", "exception", "critical",
                 "format", "write_text_message"}
MESSAGE_FUNCS = {"__repr__", "__str__", "__format__"}
PRAGMA = re.compile(r"pragma:\s*no\s*(cover|mutate)")

BINOP_SWAP = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult,
              ast.Pow: ast.Mult, ast.FloorDiv: ast.Div, ast.Mod: ast.Mult}
CMP_SWAP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq,
            ast.NotEq: ast.Eq, ast.Is: ast.IsNot, ast.IsNot: ast.Is, ast.In: ast.NotIn,
            ast.NotIn: ast.In}
SYMBOL = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**", ast.FloorDiv: "//",
          ast.Mod: "%", ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==",
          ast.NotEq: "!=", ast.Is: "is", ast.IsNot: "is-not", ast.In: "in", ast.NotIn: "not-in",
          ast.And: "and", ast.Or: "or"}

KILLERS_FIRST = 3        # how many of a module's best killers run before the other selected tests

CSV_FIELDS = ["id", "module", "line", "col", "kind", "mutation", "status", "seconds", "failed_test",
              "source", "tests_run"]


# ---------------------------------------------------------------------------
# Enumeration
# ---------------------------------------------------------------------------
@dataclass
class Mutant:
    module: str
    line: int
    col: int
    kind: str
    mutation: str          # human-readable, no spaces: "Add->Sub", "5.0->5.5", "raise->pass"
    source: str            # the stripped source line
    new_text: str = field(repr=False, default="")   # the whole mutated module
    tag: str = ""          # "" (to run) or why it is skipped ("message-only", "pragma")

    @property
    def id(self):
        return f"{self.module}:{self.line}:{self.col}:{self.kind}:{self.mutation}"


def _num_text(v):
    return repr(v).replace(" ", "")


def _const_mutation(v):
    if isinstance(v, bool):
        return not v
    if isinstance(v, int):
        return v + 1
    if isinstance(v, float):
        return 1.0 if v == 0.0 else float(f"{v * 1.1:.12g}")
    if isinstance(v, complex):
        return complex(f"{v * 1.1:.12g}") if v else 1j
    return None


def _is_str_expr(node):
    return (isinstance(node, ast.JoinedStr)
            or (isinstance(node, ast.Constant) and isinstance(node.value, (str, bytes))))


def _call_name(node):
    f = node.func
    if isinstance(f, ast.Name):
        return f.id
    if isinstance(f, ast.Attribute):
        return f.attr
    return ""


def _target_names(stmt):
    out = []
    targets = stmt.targets if isinstance(stmt, ast.Assign) else [stmt.target]
    for t in targets:
        for n in ast.walk(t):
            if isinstance(n, ast.Name):
                out.append(n.id)
    return out


class _Marker(ast.NodeVisitor):
    """Sets ``node._skip`` to a reason on every node that is message-only or excluded."""

    def __init__(self, lines):
        self.lines = lines

    def _mark(self, node, reason):
        for n in ast.walk(node):
            if not getattr(n, "_skip", ""):
                n._skip = reason

    def generic_visit(self, node):
        ln = getattr(node, "lineno", None)
        if isinstance(node, ast.stmt) and ln is not None and PRAGMA.search(self.lines[ln - 1]):
            self._mark(node, "pragma")
        if isinstance(node, ast.ExceptHandler) and PRAGMA.search(self.lines[node.lineno - 1]):
            self._mark(node, "pragma")
        if isinstance(node, ast.expr) and ln is not None and PRAGMA.search(self.lines[ln - 1]):
            if not getattr(node, "_skip", ""):
                node._skip = "pragma"
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Mod) and _is_str_expr(node.left):
            self._mark(node, "message-only")
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add) and (
                _is_str_expr(node.left) or _is_str_expr(node.right)):
            if not getattr(node, "_skip", ""):
                node._skip = "message-only"      # str + str -> str - str: a TypeError, not a test
        elif isinstance(node, ast.Call) and _call_name(node) in MESSAGE_CALLS:
            for a in list(node.args) + [k.value for k in node.keywords]:
                self._mark(a, "message-only")
        elif isinstance(node, ast.Raise) and node.exc is not None:
            self._mark(node.exc, "message-only")
            if node.cause is not None:
                self._mark(node.cause, "message-only")
        elif isinstance(node, ast.Assert) and node.msg is not None:
            self._mark(node.msg, "message-only")
        elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            if node.value is not None and set(_target_names(node)) & MESSAGE_NAMES:
                self._mark(node.value, "message-only")
            if isinstance(node, ast.AnnAssign):
                self._mark(node.annotation, "annotation")
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            if node.name in MESSAGE_FUNCS:
                self._mark(node, "message-only")
            if node.returns is not None:
                self._mark(node.returns, "annotation")
            for a in node.args.args + node.args.kwonlyargs + node.args.posonlyargs + [
                    node.args.vararg, node.args.kwarg]:
                if a is not None and a.annotation is not None:
                    self._mark(a.annotation, "annotation")
        elif isinstance(node, ast.If) and _is_main_guard(node.test):
            self._mark(node, "main-guard")
        # docstrings are str constants: never mutated anyway
        super().generic_visit(node)


def _is_main_guard(test):
    return (isinstance(test, ast.Compare) and isinstance(test.left, ast.Name)
            and test.left.id == "__name__")


def _replace_segment(text_lines, node, new_src):
    """The module text with ``node``'s source segment replaced by ``(new_src)``; the line count is
    kept (padding newlines inside the parentheses) so later line numbers do not move."""
    l0, c0, l1, c1 = node.lineno - 1, node.col_offset, node.end_lineno - 1, node.end_col_offset
    # col offsets are in UTF-8 bytes
    first = text_lines[l0].encode("utf-8")
    last = text_lines[l1].encode("utf-8")
    pad = "\n" * (l1 - l0)
    if isinstance(node, ast.stmt):
        replacement = new_src + pad        # a multi-line statement: "pass" and blank lines
    else:
        replacement = "(" + new_src + pad + ")"
    head = first[:c0].decode("utf-8")
    tail = last[c1:].decode("utf-8")
    new_lines = text_lines[:l0] + [head + replacement + tail] + text_lines[l1 + 1:]
    return "".join(new_lines)


def _swapped_dump(tree, parents, node, new_node):
    """ast.dump of ``tree`` with ``node`` replaced by ``new_node`` (restored afterwards)."""
    parent = parents[id(node)]
    for name, value in ast.iter_fields(parent):
        if value is node:
            setattr(parent, name, new_node)
            try:
                return ast.dump(tree)
            finally:
                setattr(parent, name, node)
        if isinstance(value, list):
            for i, v in enumerate(value):
                if v is node:
                    value[i] = new_node
                    try:
                        return ast.dump(tree)
                    finally:
                        value[i] = node
    raise AssertionError("node not found in its parent")


def _in_function(parents, node):
    p = parents.get(id(node))
    while p is not None:
        if isinstance(p, (ast.FunctionDef, ast.AsyncFunctionDef)):
            return True
        p = parents.get(id(p))
    return False


def enumerate_mutants(path: Path, module: str, stmt_deletion=True):
    text = path.read_text(encoding="utf-8")
    tree = ast.parse(text)
    lines = text.splitlines(keepends=True)
    plain = text.splitlines()
    _Marker(plain).visit(tree)
    parents = {}
    for n in ast.walk(tree):
        for ch in ast.iter_child_nodes(n):
            parents[id(ch)] = n
    # docstring constants: mark
    for n in ast.walk(tree):
        if isinstance(n, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and n.body:
            s = n.body[0]
            if isinstance(s, ast.Expr) and _is_str_expr(s.value):
                s._skip = "docstring"
    out = []
    dropped = []

    reference = ast.dump(tree)

    def add(node, kind, mutation, new_node, anchor=None):
        """Mutant replacing ``node`` by ``new_node`` (an AST node).  ``anchor`` (line, col): where
        the mutated operator sits (the end of its left operand), so that the operators of one chain
        a * b / c get distinct ids.  The spliced text is checked to parse to exactly the original
        tree with that one node replaced; a mutant that does not is dropped."""
        new_text = _replace_segment(lines, node, ast.unparse(new_node))
        try:
            got = ast.dump(ast.parse(new_text))
        except SyntaxError:
            got = None
        if got is None or got != _swapped_dump(tree, parents, node, new_node) or got == reference:
            dropped.append((node.lineno, kind, mutation))
            return
        line, col = anchor or (node.lineno, node.col_offset)
        m = Mutant(module, line, col, kind, mutation, plain[line - 1].strip(), new_text,
                   getattr(node, "_skip", ""))
        out.append(m)

    def end(n):
        return (n.end_lineno, n.end_col_offset)

    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and type(node.value) in (bool, int, float, complex):
            new = _const_mutation(node.value)
            if new is not None and new != node.value or isinstance(node.value, bool):
                add(node, "const", f"{_num_text(node.value)}->{_num_text(new)}", ast.Constant(new))
        elif isinstance(node, ast.BinOp) and type(node.op) in BINOP_SWAP:
            m = copy.deepcopy(node)
            m.op = BINOP_SWAP[type(node.op)]()
            add(node, "binop", f"{SYMBOL[type(node.op)]}->{SYMBOL[type(m.op)]}", m,
                end(node.left))
        elif isinstance(node, ast.AugAssign) and type(node.op) in BINOP_SWAP:
            m = copy.deepcopy(node)
            m.op = BINOP_SWAP[type(node.op)]()
            add(node, "augop", f"{SYMBOL[type(node.op)]}=->{SYMBOL[type(m.op)]}=", m)
        elif isinstance(node, ast.Compare):
            for i, op in enumerate(node.ops):
                if type(op) in CMP_SWAP:
                    m = copy.deepcopy(node)
                    m.ops[i] = CMP_SWAP[type(op)]()
                    mut = f"{SYMBOL[type(op)]}->{SYMBOL[type(m.ops[i])]}"
                    if len(node.ops) > 1:
                        mut += f"#{i}"
                    add(node, "cmp", mut, m,
                        end(node.left if i == 0 else node.comparators[i - 1]))
        elif isinstance(node, ast.BoolOp):
            m = copy.deepcopy(node)
            m.op = ast.Or() if isinstance(node.op, ast.And) else ast.And()
            add(node, "boolop", f"{SYMBOL[type(node.op)]}->{SYMBOL[type(m.op)]}", m,
                end(node.values[0]))
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            add(node, "not", "not-x->x", node.operand)
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            add(node, "neg", "-x->x", node.operand)
        elif stmt_deletion and isinstance(node, ast.stmt) and _in_function(parents, node):
            what = None
            if isinstance(node, ast.Raise):
                what = "raise"
            elif isinstance(node, ast.AugAssign):
                what = "augassign"
            elif isinstance(node, ast.Assign) and all(isinstance(t, (ast.Attribute, ast.Subscript))
                                                      for t in node.targets):
                what = "setitem"
            elif isinstance(node, ast.Expr) and isinstance(node.value, ast.Call):
                what = "call"
            if what is not None:
                # a raise is never message-only itself: only its message is
                if what == "raise" and getattr(node, "_skip", "") == "message-only":
                    node._skip = ""
                add(node, "stmt", f"{what}->pass", ast.Pass())
    if dropped:
        print(f"note: {module}: {len(dropped)} mutant(s) could not be placed exactly and are "
              f"dropped: {dropped[:5]}", file=sys.stderr)
    out.sort(key=lambda m: (m.line, m.col, m.kind, m.mutation))
    # ids must be unique (two identical mutations at one place cannot happen, but be safe)
    seen = {}
    for m in out:
        k = m.id
        if k in seen:
            seen[k] += 1
            m.mutation += f"~{seen[k]}"
        else:
            seen[k] = 0
    return out


# ---------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------

# ---------------------------------------------------------------------------
# Coverage-guided test selection
# ---------------------------------------------------------------------------
# The unmutated subset is run once per module under coverage.py with one coverage context per
# test (its pytest node id).  A mutant then runs only the tests whose context executed the
# statement it changes, fastest file first.  A test that never executes a statement runs the same
# under the mutant (the code is deterministic), so it cannot kill it: skipping it changes the time,
# not the verdict.  Subprocesses a test starts (the CLI, spawned sweep workers) are measured too,
# under the test's context, through a sitecustomize.py on PYTHONPATH.  A statement that no test
# context executed (import-time code such as constants and default arguments, or code reached only
# where coverage cannot follow, e.g. a process that ends in os._exit) falls back to the whole
# subset.  --no-select turns the selection off.
PLUGIN_SRC = r"""
import json, os, time
import coverage
import pytest

_cov = coverage.Coverage(data_file=os.environ["MUTCOV_DATA"], data_suffix=True, config_file=False,
                         include=[os.environ["MUTCOV_INCLUDE"]])
_cov.start()                     # at import of the plugin: before conftest and test modules
_dur = {}


def _context(name):
    with open(os.environ["MUTCOV_CTX_FILE"], "w", encoding="utf-8") as fh:
        fh.write(name)
    _cov.switch_context(name)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _context(item.nodeid)
    t0 = time.perf_counter()
    yield
    _dur[item.nodeid] = time.perf_counter() - t0
    _context("")


def pytest_unconfigure(config):
    _cov.stop()
    _cov.save()
    with open(os.environ["MUTCOV_DURATIONS"], "w", encoding="utf-8") as fh:
        json.dump(_dur, fh)
"""

SITECUSTOMIZE_SRC = r"""
# Written by scripts/mutation_test.py into its job folder for the coverage run only: measures a
# subprocess started by a test (the CLI, a spawned sweep worker) under that test's context.  The
# context is read from a file, not the environment, so that a test that built its subprocess
# environment at import time is still attributed.
import os
_ctx = ""
if os.environ.get("MUTCOV_DATA") and os.environ.get("MUTCOV_CTX_FILE"):
    try:
        with open(os.environ["MUTCOV_CTX_FILE"], encoding="utf-8") as _fh:
            _ctx = _fh.read().strip()
    except OSError:
        pass
if _ctx:
    try:
        import atexit
        import coverage
        _mutcov = coverage.Coverage(data_file=os.environ["MUTCOV_DATA"], data_suffix=True,
                                    config_file=False, include=[os.environ["MUTCOV_INCLUDE"]],
                                    context=_ctx)
        _mutcov.start()

        def _mutcov_save():
            _mutcov.stop()
            _mutcov.save()
        atexit.register(_mutcov_save)
    except Exception:        # coverage must never change what the test sees
        pass
"""



# A zygote per job: a process that has imported the heavy libraries (numpy, scipy, casadi,
# matplotlib, yaml, pytest) but not kinetic_bvp, and forks one child per pytest run.  The child
# takes the job folder's environment, puts the folder first on sys.path (what PYTHONPATH does for a
# fresh interpreter) and calls pytest.main, so each run imports the (mutated) package afresh and
# skips ~1 s of interpreter and library start-up.  --no-zygote runs `python -m pytest` instead.
ZYGOTE_SRC = r"""
import json, os, sys
for name in ("numpy", "scipy", "scipy.integrate", "scipy.optimize", "scipy.interpolate",
             "scipy.linalg", "casadi", "matplotlib", "matplotlib.pyplot", "yaml", "pytest",
             "coverage", "hypothesis", "sympy"):
    try:
        __import__(name)
    except Exception:
        pass
import pytest


def serve():
    out = sys.stdout
    sys.path.pop(0)                   # the helpers folder: never visible to the tests
    base_path = list(sys.path)
    for line in sys.stdin:
        serve_one(line, out, base_path)


def serve_one(line, out, base_path):
    req = json.loads(line)
    pid = os.fork()
    if pid == 0:
        try:
            os.setsid()
            null = os.open(os.devnull, os.O_RDONLY)      # the request pipe is not the test's stdin
            os.dup2(null, 0)
            os.close(null)
            fd = os.open(req["out"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(fd, 1)
            os.dup2(fd, 2)
            os.close(fd)
            os.chdir(req["cwd"])
            os.environ.clear()
            os.environ.update(req["env"])
            sys.path[:] = [p for p in req["env"].get("PYTHONPATH", "").split(os.pathsep) if p] + base_path
            sys.argv = ["pytest"] + req["args"]
            rc = pytest.main(req["args"])
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(int(rc))
        except BaseException as exc:
            try:
                os.write(2, repr(exc).encode())
            finally:
                os._exit(99)
    out.write(json.dumps({"pid": pid}) + "\n")
    out.flush()
    _, status = os.waitpid(pid, 0)
    code = os.waitstatus_to_exitcode(status)
    out.write(json.dumps({"rc": code}) + "\n")
    out.flush()


# A spawned multiprocessing worker (a sweep's ProcessPoolExecutor) runs this file again as
# __mp_main__: only the real zygote serves requests, or a worker would read the next one.
if __name__ == "__main__":
    serve()
"""


class Zygote:
    """One forking pytest server (see ZYGOTE_SRC); used by one job at a time."""

    def __init__(self, helpers: Path, folder: Path):
        env = env_for(folder)
        self.p = subprocess.Popen([sys.executable, str(helpers / "mutcov_zygote.py")], cwd=folder,
                                  env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.tmp = folder / ".zygote_out.txt"

    def run(self, folder, args, env, timeout):
        req = {"args": list(args), "cwd": str(folder), "env": env, "out": str(self.tmp)}
        self.p.stdin.write(json.dumps(req) + "\n")
        self.p.stdin.flush()
        pid = json.loads(self.p.stdout.readline())["pid"]
        fired = []
        timer = threading.Timer(timeout, lambda: (fired.append(True), _killpg(pid)))
        timer.start()
        try:
            line = self.p.stdout.readline()
        finally:
            timer.cancel()
        rc = json.loads(line)["rc"]
        out = self.tmp.read_text(encoding="utf-8", errors="replace") if self.tmp.exists() else ""
        if fired:
            rc = None
        return rc, out

    def close(self):
        try:
            self.p.stdin.close()
            self.p.wait(timeout=10)
        except Exception:
            self.p.kill()


def _killpg(pid):
    try:
        os.killpg(pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def write_coverage_helpers(folder: Path):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "mutcov_zygote.py").write_text(ZYGOTE_SRC, encoding="utf-8")
    (folder / "mutcov_plugin.py").write_text(PLUGIN_SRC, encoding="utf-8")



def statement_spans(path: Path):
    """line -> (first, last, runtime): the innermost statement that contains the line (a compound
    statement's header only), and whether it runs when a function is called (True) or when the
    module is imported (False: module and class bodies, a def's decorators and default arguments).
    Import-time code is recorded under whichever test imported the module first, so its mutants
    always run the whole subset."""
    spans = {}

    def visit(stmts, runtime):
        for st in stmts:
            first, last = st.lineno, st.end_lineno
            body = getattr(st, "body", None)
            if isinstance(body, list) and body:           # compound: its header only
                first = min([first] + [d.lineno for d in getattr(st, "decorator_list", [])])
                last = max(first, body[0].lineno - 1)
            for ln in range(first, last + 1):
                old = spans.get(ln)
                if old is None or (last - first) < (old[1] - old[0]):
                    spans[ln] = (first, last, runtime)
            inner = runtime or isinstance(st, (ast.FunctionDef, ast.AsyncFunctionDef))
            for name in ("body", "orelse", "finalbody"):
                visit(getattr(st, name, None) or [], inner)
            for block in getattr(st, "handlers", None) or getattr(st, "cases", None) or []:
                visit(block.body, inner)                  # except handlers, match cases
    visit(ast.parse(path.read_text(encoding="utf-8")).body, False)
    return spans


def read_coverage(data_dir: Path, module: str):
    """{line: {nodeid, ...}} for kinetic_bvp/<module> (``module`` may be ``bvp/solve.py``) from the
    parallel data files in data_dir."""
    import coverage
    files = [str(p) for p in data_dir.glob(".mutcov*")]
    if not files:
        return {}
    cov = coverage.Coverage(data_file=str(data_dir / "combined"), config_file=False)
    # a subprocess still exiting can list a data file that is renamed or gone when it is read:
    # combine what exists, and once more after a moment if a file vanished in between
    for attempt in range(3):
        try:
            cov.combine([f for f in files if os.path.exists(f)], keep=True)
            break
        except coverage.exceptions.NoDataError:
            time.sleep(0.5)
            files = [str(p) for p in data_dir.glob(".mutcov*")]
    data = cov.get_data()
    by_line = {}
    for f in data.measured_files():
        p = Path(f)
        if p.as_posix().endswith(f"/{PACKAGE}/{module}"):
            for ln, ctxs in data.contexts_by_lineno(f).items():
                # "" (no test running: imports, collection) is kept as a marker: a function body
                # run at import time, e.g. by a module-level call, was executed, by no one test
                by_line.setdefault(ln, set()).update(c if c else "" for c in ctxs)
    return by_line


def order_tests(nodeids, durations, file_order, killers=None, n_first=KILLERS_FIRST):
    """The order in which a mutant's selected tests run (pytest keeps the order of its arguments).

    First up to ``n_first`` of the tests that killed most of this module's mutants so far
    (``killers``: {nodeid: kills}; ties go to the quicker test), because a mutant is usually
    killed by the test that killed its neighbours.  Then whole files in ascending order of the
    selected tests' total time, the tests of a file in the order pytest collected them (module
    fixtures are built once).  The order changes the time, not the verdict: a survivor runs all."""
    first = []
    if killers:
        first = sorted((n for n in nodeids if killers.get(n)),
                       key=lambda n: (-killers[n], durations.get(n, 0.0)))[:n_first]
    by_file = {}
    for n in nodeids:
        if n not in first:
            by_file.setdefault(n.split("::", 1)[0], []).append(n)
    rank = {n: i for i, n in enumerate(durations)}          # collection order
    files = sorted(by_file, key=lambda f: (sum(durations.get(n, 0.0) for n in by_file[f]),
                                           file_order.get(f, 0)))
    return first + [n for f in files for n in sorted(by_file[f], key=lambda n: rank.get(n, 0))]


def mutant_timeout(tests, durations, whole):
    """3 x the unmutated time of the tests a mutant runs + 20 s (a hung mutant costs that, not
    the whole subset's timeout); ``whole`` (the subset's timeout) when they are not known."""
    if tests is None or not durations or any(t not in durations for t in tests):
        return whole
    return min(whole, 3.0 * sum(durations[t] for t in tests) + 20.0)


def make_snapshot(dest: Path):
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    for item in COPY_ITEMS:
        src = REPO / item
        if src.is_dir():
            shutil.copytree(src, dest / item, ignore=IGNORE)
        elif src.exists():
            shutil.copy2(src, dest / item)


def env_for(folder: Path, extra_path=(), extra_env=None):
    env = dict(os.environ)
    for k in ("MUTCOV_CTX_FILE", "MUTCOV_DATA", "MUTCOV_INCLUDE", "MUTCOV_DURATIONS"):
        env.pop(k, None)
    path = [str(folder)] + [str(p) for p in extra_path]
    env["PYTHONPATH"] = os.pathsep.join(path) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.update(extra_env or {})
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env.setdefault("MPLBACKEND", "Agg")
    return env


def check_import(folder: Path):
    r = subprocess.run([sys.executable, "-c", f"import {PACKAGE}; print({PACKAGE}.__file__)"],
                       cwd=folder, env=env_for(folder), capture_output=True, text=True, timeout=120)
    got = Path(r.stdout.strip()).resolve() if r.returncode == 0 else None
    if got is None or folder.resolve() not in got.parents:
        sys.exit(f"import {PACKAGE} in {folder} gives {r.stdout.strip() or r.stderr.strip()}: "
                 "the mutated copy would not be tested; aborting")


def run_pytest(folder: Path, tests, timeout, extra=(), stop_first=True, extra_path=(), extra_env=None,
               zygote=None):
    cmd = [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", "-rfE", "--no-header",
           "-o", "addopts="]
    if stop_first:
        cmd.append("-x")
    cmd += list(extra) + list(tests)
    t0 = time.perf_counter()
    if zygote is not None:
        rc, out = zygote.run(folder, cmd[3:], env_for(folder, extra_path, extra_env), timeout)
        return rc, out, time.perf_counter() - t0
    p = subprocess.Popen(cmd, cwd=folder, env=env_for(folder, extra_path, extra_env), stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = p.communicate(timeout=timeout)
        rc = p.returncode
    except subprocess.TimeoutExpired:
        try:
            os.killpg(p.pid, signal.SIGKILL)       # the group of the pytest we started
        except ProcessLookupError:
            pass
        out, _ = p.communicate()
        rc = None
    return rc, out or "", time.perf_counter() - t0


def failed_ids(output):
    return re.findall(r"^(?:FAILED|ERROR) (\S+)", output, flags=re.M)


def load_equivalent(path):
    eq = {}
    if not path:
        return eq
    for raw in Path(path).read_text(encoding="utf-8").splitlines():
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split(None, 1)
        eq[parts[0]] = parts[1].lstrip("-:| ").strip() if len(parts) > 1 else "(no reason given)"
    return eq


def load_done(csv_path: Path):
    done = {}
    if csv_path.exists():
        with csv_path.open(newline="", encoding="utf-8") as fh:
            for row in csv.DictReader(fh):
                done[row["id"]] = row
    return done


class Runner:
    def __init__(self, args, snapshot: Path, workroot: Path, csv_path: Path):
        self.args = args
        self.snapshot = snapshot
        self.workroot = workroot
        self.csv_path = csv_path
        self.lock = threading.Lock()
        self.slots = []
        self.free = []
        self.free_cv = threading.Condition()
        for k in range(args.jobs):
            d = workroot / f"job{k}"
            if d.exists():
                shutil.rmtree(d)
            shutil.copytree(snapshot, d)
            self.slots.append(d)
            self.free.append(d)
        check_import(self.slots[0])
        self.helpers = workroot / "mutcov"
        write_coverage_helpers(self.helpers)
        self.zygotes = {} if args.no_zygote else {d: Zygote(self.helpers, d) for d in self.slots}
        new = not csv_path.exists()
        fields = CSV_FIELDS
        if not new:                  # append in the existing file's columns (older runs: fewer)
            with csv_path.open(newline="", encoding="utf-8") as fh:
                fields = next(csv.reader(fh), None) or CSV_FIELDS
        self.fh = csv_path.open("a", newline="", encoding="utf-8")
        self.writer = csv.DictWriter(self.fh, fieldnames=fields, extrasaction="ignore")
        if new:
            self.writer.writeheader()
            self.fh.flush()
        self.n_done = 0

    def acquire(self):
        with self.free_cv:
            while not self.free:
                self.free_cv.wait()
            return self.free.pop()

    def release(self, d):
        with self.free_cv:
            self.free.append(d)
            self.free_cv.notify()

    def baseline(self, module, tests):
        """Run the subset unmutated (under coverage unless --no-select); returns (tests kept,
        --deselect args, seconds, {line: {nodeid}} or None, {nodeid: seconds})."""
        d = self.acquire()
        by_line, durations = None, {}
        try:
            if self.args.no_select:
                rc, out, secs = run_pytest(d, tests, timeout=self.args.baseline_timeout,
                                           stop_first=False, zygote=self.zygotes.get(d))
            else:
                helpers = self.workroot / "mutcov"
                write_coverage_helpers(helpers)
                covdir = self.workroot / f"cov_{module[:-3].replace('/', '_')}"
                if covdir.exists():
                    shutil.rmtree(covdir)
                covdir.mkdir(parents=True)
                env = {"MUTCOV_DATA": str(covdir / ".mutcov"),
                       "MUTCOV_INCLUDE": str(d / PACKAGE / "*"),
                       "MUTCOV_DURATIONS": str(covdir / "durations.json"),
                       "MUTCOV_CTX_FILE": str(covdir / "context.txt")}
                # in the job folder itself: every test subprocess has it on its path, even one
                # that sets PYTHONPATH to the tree alone
                site = d / "sitecustomize.py"
                site.write_text(SITECUSTOMIZE_SRC, encoding="utf-8")
                try:
                    rc, out, secs = run_pytest(d, tests, timeout=self.args.baseline_timeout,
                                               extra=["-p", "mutcov_plugin"], stop_first=False,
                                               extra_path=[helpers], extra_env=env,
                                               zygote=self.zygotes.get(d))
                finally:
                    site.unlink()
                try:
                    durations = json.loads((covdir / "durations.json").read_text(encoding="utf-8"))
                    by_line = read_coverage(covdir, module)
                except (OSError, ValueError) as exc:
                    print(f"  note: no coverage data ({exc}); every mutant runs the whole subset",
                          flush=True)
                    by_line = None
        finally:
            self.release(d)
        if rc is None:
            sys.exit(f"{module}: the unmutated test subset timed out after {secs:.0f} s")
        bad = failed_ids(out)
        keep = [t for t in tests if t not in bad]       # a file that fails to collect is dropped
        desel = []
        for b in bad:
            if "::" in b:
                desel += ["--deselect", b]
        if rc not in (0, 1) and not bad:
            sys.exit(f"{module}: pytest on the unmutated subset exited {rc}:\n{out[-2000:]}")
        if bad:
            print(f"  note: {len(bad)} test(s) already fail unmutated and are left out: "
                  + ", ".join(bad), flush=True)
        return keep, desel, secs, by_line, durations

    def run_one(self, m: Mutant, tests, desel, timeout, selected="all", record=True):
        if tests is None:            # no test executes the mutated statement: it survives
            return self.record(m, "survived", 0.0, "", "none", write=record)
        d = self.acquire()
        target = d / PACKAGE / m.module
        original = (self.snapshot / PACKAGE / m.module).read_text(encoding="utf-8")
        try:
            target.write_text(m.new_text, encoding="utf-8")
            rc, out, secs = run_pytest(d, tests, timeout, extra=desel, zygote=self.zygotes.get(d))
        finally:
            target.write_text(original, encoding="utf-8")
            for pyc in (target.parent / "__pycache__").glob(Path(m.module).stem + ".*.pyc") if (
                    target.parent / "__pycache__").exists() else []:
                pyc.unlink()
            self.release(d)
        if rc is None:
            status, first = "timeout", ""
        elif rc == 0:
            status, first = "survived", ""
        elif rc == 5:           # nothing collected/selected: cannot judge
            status, first = "no-tests", ""
        else:
            bad = failed_ids(out)
            status, first = "killed", (bad[0] if bad else f"exit {rc}")
        return self.record(m, status, secs, first, selected, write=record)

    def record(self, m, status, secs, first, selected, write=True):
        row = {"id": m.id, "module": m.module, "line": m.line, "col": m.col, "kind": m.kind,
               "mutation": m.mutation, "status": status, "seconds": f"{secs:.1f}",
               "failed_test": first, "source": m.source, "tests_run": selected}
        if not write:
            return row
        with self.lock:
            self.writer.writerow(row)
            self.fh.flush()
            self.n_done += 1
            if self.args.verbose or status != "killed":
                print(f"  [{self.n_done}] {status:8s} {secs:5.1f}s {m.module}:{m.line} {m.kind} "
                      f"{m.mutation}  | {m.source[:70]}", flush=True)
        return row


# ---------------------------------------------------------------------------
# Reporting
# ---------------------------------------------------------------------------
def wilson_interval(k, n, z=1.96):
    """The Wilson score interval of a proportion k/n (95 % for z = 1.96): the score of a random
    sample of a module's mutants estimates the module's score within it."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    mid = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, mid - half), min(1.0, mid + half)


def summarise(rows_by_module, equivalent, enumerated):
    lines = []
    lines.append(f"{'module':18s} {'mutants':>7s} {'skipped':>7s} {'run':>5s} {'killed':>6s} "
                 f"{'timeout':>7s} {'survived':>8s} {'equiv':>5s} {'score':>7s}  95% interval if sampled")
    surv_lines = []
    total_k = total_d = 0
    for module in sorted(rows_by_module):
        rows = rows_by_module[module]
        all_m = enumerated.get(module, [])
        n_skipped = sum(1 for m in all_m if m.tag)
        k = sum(1 for r in rows if r["status"] == "killed")
        t = sum(1 for r in rows if r["status"] == "timeout")
        s_rows = [r for r in rows if r["status"] == "survived"]
        eq = [r for r in s_rows if r["id"] in equivalent]
        denom = len(rows) - len(eq) - sum(1 for r in rows if r["status"] == "no-tests")
        score = (k + t) / denom if denom else float("nan")
        total_k += k + t
        total_d += denom
        sampled = len(rows) < len(all_m) - n_skipped
        ci = ""
        if sampled and denom:
            lo, hi = wilson_interval(k + t, denom)
            ci = f"  {100 * lo:5.1f}-{100 * hi:5.1f}%"
        lines.append(f"{module:18s} {len(all_m):7d} {n_skipped:7d} {len(rows):5d} {k:6d} {t:7d} "
                     f"{len(s_rows):8d} {len(eq):5d} {100 * score:6.1f}%{ci}")
        for r in sorted(s_rows, key=lambda r: (int(r["line"]), int(r["col"]))):
            tag = f"  [equivalent: {equivalent[r['id']]}]" if r["id"] in equivalent else ""
            if r.get("tests_run") == "none":
                tag += "  [executed by no test]"
            surv_lines.append(f"  {PACKAGE}/{r['module']}:{r['line']}  {r['kind']:6s} {r['mutation']:18s}"
                              f" | {r['source']}{tag}\n      id: {r['id']}")
    if total_d:
        lines.append(f"{'total':18s} {'':7s} {'':7s} {'':5s} {'':6s} {'':7s} {'':8s} {'':5s} "
                     f"{100 * total_k / total_d:6.1f}%")
    lines.append("")
    lines.append("surviving mutants:" if surv_lines else "no surviving mutants")
    lines += surv_lines
    return "\n".join(lines)


def _module_path(m: str) -> str:
    """A module of the package by its path under kinetic_bvp/ (scenes/incline/solver.py), or by its
    file name alone when that is unique (solver.py)."""
    if (REPO / PACKAGE / m).exists():
        return m
    hits = sorted(p.relative_to(REPO / PACKAGE).as_posix() for p in (REPO / PACKAGE).rglob(Path(m).name))
    if len(hits) == 1:
        return hits[0]
    sys.exit(f"no module {PACKAGE}/{m}" + (f"; did you mean one of {', '.join(hits)}?" if hits else ""))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--modules", default="physics/boundary,physics/rheology,io/files",
                    help="comma-separated module names of kinetic_bvp (with or without .py), or 'all'")
    ap.add_argument("--max-mutants", type=int, default=0,
                    help="per module: run a seeded random sample of this many (0 = all)")
    ap.add_argument("--seed", type=int, default=17)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--list", action="store_true", help="enumerate the mutants without running")
    ap.add_argument("--report", action="store_true",
                    help="only print the summary of the CSV in OUTDIR for --modules (no runs)")
    ap.add_argument("--show-skipped", action="store_true", help="with --list: list skipped too")
    ap.add_argument("-o", "--outdir", default="output/mutation")
    ap.add_argument("--equivalent", default=None, help="file of known-equivalent mutant ids, "
                    "one a line: ID  reason")
    ap.add_argument("--no-stmt", action="store_true", help="no statement deletion")
    ap.add_argument("--timeout", type=float, default=0,
                    help="per-mutant timeout in s (default: 3 x the unmutated subset + 30)")
    ap.add_argument("--baseline-timeout", type=float, default=1800)
    ap.add_argument("--tests", default=None,
                    help="override the test subset (comma-separated files under tests/)")
    ap.add_argument("--retest-survived", action="store_true",
                    help="run again the mutants that survived in the CSV (e.g. with a wider --tests); "
                    "the newest row of a mutant counts")
    ap.add_argument("--deadline", default=None,
                    help="stop starting new mutants after this UTC time, HH:MM (results so far kept)")
    ap.add_argument("--workdir", default=None, help="where the snapshot and job folders go "
                    "(default: a fresh folder under $TMPDIR/mut)")
    ap.add_argument("--run-unexecuted", action="store_true",
                    help="run the whole subset for a mutant in a function that no test executes "
                    "(default: it survives without a run)")
    ap.add_argument("--confirm-survivors", action="store_true",
                    help="run a mutant that survived its selected tests again on the whole subset "
                    "(exact verdicts; without it a score is a lower bound, see docs/mutation.md)")
    ap.add_argument("--no-zygote", action="store_true",
                    help="start `python -m pytest` afresh for every run instead of forking it from a "
                    "process that has the libraries imported")
    ap.add_argument("--killers-first", type=int, default=KILLERS_FIRST,
                    help="how many of the module's best killers so far run first (0: off)")
    ap.add_argument("--no-select", action="store_true",
                    help="run the whole subset for every mutant (no coverage-guided selection)")
    ap.add_argument("-v", "--verbose", action="store_true", help="print killed mutants too")
    args = ap.parse_args(argv)

    if args.modules == "all":
        modules = sorted(p.relative_to(REPO / PACKAGE).as_posix() for p in (REPO / PACKAGE).rglob("*.py")
                         if p.name != "__init__.py")
    else:
        modules = [_module_path(m if m.endswith(".py") else m + ".py") for m in args.modules.split(",") if m]
    equivalent = load_equivalent(args.equivalent)

    workroot = Path(args.workdir) if args.workdir else Path(tempfile.gettempdir()) / "mut" / (
        f"run{os.getpid()}")
    snapshot = workroot / "snapshot"
    if args.report:
        args.list = False
    if not args.list and not args.report:
        make_snapshot(snapshot)
        src_root = snapshot
    else:
        src_root = REPO

    enumerated = {}
    for module in modules:
        enumerated[module] = enumerate_mutants(src_root / PACKAGE / module, module,
                                               stmt_deletion=not args.no_stmt)

    if args.list:
        for module in modules:
            ms = enumerated[module]
            todo = [m for m in ms if not m.tag]
            print(f"{module}: {len(ms)} mutants, {len(todo)} to run, {len(ms) - len(todo)} skipped "
                  f"({', '.join(sorted({m.tag for m in ms if m.tag}))}); tests: "
                  + " ".join(TESTS.get(module, ["(none mapped)"])))
            for m in ms:
                if m.tag and not args.show_skipped:
                    continue
                eq = "  [equivalent]" if m.id in equivalent else ""
                tag = f"  [{m.tag}]" if m.tag else ""
                print(f"  {m.line:4d}:{m.col:<3d} {m.kind:6s} {m.mutation:20s} | {m.source[:80]}{tag}{eq}")
        return 0

    outdir = Path(args.outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    csv_path = outdir / "mutants.csv"
    done = load_done(csv_path)
    known = {m.id for ms in enumerated.values() for m in ms}
    stale = [k for k in equivalent if k.split(":")[0] in modules and k not in known]
    if stale:
        print(f"warning: {len(stale)} equivalent id(s) match no mutant (the source moved?): "
              + ", ".join(stale[:10]), flush=True)

    deadline = None
    if args.deadline:
        hh, mm = (int(x) for x in args.deadline.split(":"))
        now = time.gmtime()
        deadline = time.time() - (now.tm_hour * 3600 + now.tm_min * 60 + now.tm_sec) + hh * 3600 + mm * 60

    t_start = time.time()
    runner = Runner(args, snapshot, workroot, csv_path) if not args.report else None
    try:
        for module in (modules if runner is not None else []):
            ms = [m for m in enumerated[module] if not m.tag]
            if args.max_mutants and len(ms) > args.max_mutants:
                rng = random.Random(f"{args.seed}:{module}")
                ms = sorted(rng.sample(ms, args.max_mutants), key=lambda m: (m.line, m.col))
            def finished(m):
                row = done.get(m.id)
                if row is None or row["source"] != m.source:
                    return False
                return not (args.retest_survived and row["status"] == "survived")

            todo = [m for m in ms if not finished(m)]
            tests = [f.relative_to(snapshot).as_posix()
                     for t in (args.tests.split(",") if args.tests else TESTS.get(module, []))
                     for f in sorted((snapshot / "tests").rglob(f"{t}.py"))]     # tests/<layer>/
            if not tests:
                print(f"{module}: no test subset mapped; skipped (give --tests)")
                continue
            n_skip = len(enumerated[module]) - len([m for m in enumerated[module] if not m.tag])
            print(f"{module}: {len(enumerated[module])} mutants ({n_skip} message-only/skipped), "
                  f"{len(ms)} selected, {len(ms) - len(todo)} already in the CSV; tests: "
                  + " ".join(tests), flush=True)
            if not todo:
                continue
            tests, desel, base, by_line, durations = runner.baseline(module, tests)
            timeout = args.timeout or 3 * base + 30
            print(f"  unmutated subset: {base:.1f} s; per-mutant timeout {timeout:.0f} s", flush=True)
            failing = set(desel[1::2])
            killers = {}               # nodeid -> mutants of this module it killed (CSV and this run)
            for r in done.values():
                if r["module"] == module and r["status"] == "killed" and "::" in r["failed_test"]:
                    killers[r["failed_test"]] = killers.get(r["failed_test"], 0) + 1
            spans = statement_spans(snapshot / PACKAGE / module)
            file_order = {t: i for i, t in enumerate(tests)}

            def tests_for(m):
                """(pytest args, label for the CSV): the tests that executed m's statement, or
                the whole subset."""
                if by_line is None:
                    return tests, "all"
                first, last, runtime = spans.get(m.line, (m.line, m.line, False))
                if not runtime:
                    return tests, "all"
                sel = set()
                for ln in range(first, last + 1):
                    sel |= by_line.get(ln, set())
                if "" in sel:                 # run at import or collection time: any test may see it
                    return tests, "all"
                sel = {n for n in sel if n not in failing and n.split("::", 1)[0] in file_order}
                if not sel:
                    return None if not args.run_unexecuted else tests, "none" if not args.run_unexecuted else "all"
                return order_tests(sel, durations, file_order, killers, args.killers_first), str(len(sel))

            if by_line is not None:
                n_sel = [tests_for(m)[1] for m in todo]
                n_all = sum(1 for x in n_sel if x == "all")
                n_none = sum(1 for x in n_sel if x == "none")
                print(f"  coverage: {len(durations)} tests; {len(todo) - n_all - n_none} mutants run only "
                      f"the tests that execute them, {n_all} the whole subset (import-time code), "
                      f"{n_none} are executed by no test (survived, not run)", flush=True)
            stop = threading.Event()

            def job(m):
                if stop.is_set() or (deadline and time.time() > deadline):
                    stop.set()
                    return None
                sel, label = tests_for(m)
                t_out = timeout if label == "all" else mutant_timeout(sel, durations, timeout)
                row = runner.run_one(m, sel, desel, t_out, label, record=not args.confirm_survivors)
                if row["status"] == "killed" and "::" in row["failed_test"]:
                    with runner.lock:
                        killers[row["failed_test"]] = killers.get(row["failed_test"], 0) + 1
                if args.confirm_survivors:
                    if row["status"] == "survived" and label != "all":
                        # a kill the selection can miss: a module-scoped fixture or a cache filled by
                        # another test (coverage credits the code to that test only)
                        row = runner.run_one(m, tests, desel, timeout, "all (confirmed)")
                    else:
                        runner.record(m, row["status"], float(row["seconds"]), row["failed_test"],
                                      row["tests_run"])
                return row

            with ThreadPoolExecutor(max_workers=args.jobs) as pool:
                list(pool.map(job, todo))
            if stop.is_set():
                print("deadline reached: stopping", flush=True)
                break
    except KeyboardInterrupt:
        print("interrupted: results so far are in the CSV", flush=True)
    finally:
        if runner is not None:
            runner.fh.close()
            for z in runner.zygotes.values():
                z.close()

    done = load_done(csv_path)
    selected_ids = {m.id: m for ms in enumerated.values() for m in ms}
    rows_by_module = {}
    for r in done.values():
        m = selected_ids.get(r["id"])
        if r["module"] in modules and m is not None and m.source == r["source"]:
            rows_by_module.setdefault(r["module"], []).append(r)
    text = summarise(rows_by_module, equivalent, enumerated)
    print(f"\n{len(done)} mutants in {csv_path}; this run {time.time() - t_start:.0f} s\n")
    print(text)
    (outdir / "summary.txt").write_text(text + "\n", encoding="utf-8")
    if not args.workdir and not args.report:
        shutil.rmtree(workroot, ignore_errors=True)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BrokenPipeError:          # --list | head
        sys.stderr.close()
        sys.exit(0)
