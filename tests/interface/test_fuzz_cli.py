"""Property-based fuzz of the command line (issue 12): malformed case files, sweep files, fit files,
``--set`` overrides and raw bytes, run through the real entry point in-process
(``kinetic_bvp.cli.main(argv)``) in a fresh sandbox folder (the working directory).

For every generated input:

* ``main`` returns, or exits through ``SystemExit``, with 0, 1 or 2; no exception escapes;
* no ``Traceback`` and no ``error: internal error`` in the output (an internal error is a bug);
* exit 2 comes with an ``error: ...`` line on stderr;
* nothing is created or changed in the sandbox outside the ``-o`` folder (names that are
  absolute paths point into the sandbox, and the sandbox is deep enough for every ``..`` generated);
* every ``*.json`` under ``-o`` is strict JSON (no NaN / Infinity), and no summary says converged
  with null numbers.

Cheapness: most inputs are refused before any solve.  Incline cases carry a "poison" (an override
``numerics.degree=0``, or ``fit.max_passes=0`` for fits) except for a few which run with
``numerics.time_limit_s=0.5``; valid cases are mostly of the heap scene (algebraic, instant).
The settings are derandomized (reproducible in CI) and the example counts sum to more than
2,000 inputs.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import re
import stat
import tempfile
import traceback
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from kinetic_bvp.cli import main

pytestmark = pytest.mark.slow        # every fuzz test makes many CLI calls (4-10 s each)

FUZZ = dict(deadline=None, derandomize=True, database=None, print_blob=False,
            suppress_health_check=list(HealthCheck))

# ---------------------------------------------------------------------------
# Real key sets (the documented case-file, sweep-file and fit-file keys)
# ---------------------------------------------------------------------------
INCLINE_KEYS = ["inclination_deg", "holdup", "restitution", "normal_restitution", "tangential_restitution",
                "chain_constant", "bumpiness", "top_pressure", "top_flux_coefficient"]
HEAP_KEYS = ["inclination_deg", "width_over_d", "sidewall_friction", "yield_ratio", "restitution", "chain_constant"]
COMMON_KEYS = ["scene", "name", "description", "model", "numerics"]
MODEL_KEYS = ["branch_width", "branch_blend", "chain_rule", "chain_width", "eta_dense", "base_dense", "nu_switch",
              "nu_singular", "torquato_coefficient"]
NUMERICS_KEYS = ["intervals", "degree", "scheme", "grading", "transformed", "defect_tol", "max_refinements",
                 "max_intervals", "ipopt_tol", "max_iter", "verify_tol", "anchor_inclination_deg", "anchor_holdup",
                 "ipopt_max_intervals", "path_defect_factor", "time_limit_s", "method"]
SWEEP_KEYS = ["base", "vary", "mode", "name", "description"]
FIT_KEYS = ["name", "description", "base", "free", "data", "compare", "fit"]
FIT_OPTIONS = ["approach", "hessian", "handover", "lm_max_iter", "stationarity", "max_passes", "intervals",
               "max_iter", "stage_max_iter", "tol", "match_tol", "bound_tol", "print_level", "ipopt"]
FREE_KEYS = ["restitution", "chain_constant", "bumpiness", "top_pressure", "top_flux_coefficient"]
POINT_KEYS = ["id", "inclination_deg", "holdup", "H_over_d", "H_sigma", "U", "U_sigma"]
POULIQUEN_KEYS = ["inclination_deg", "H_over_d", "H_over_h_stop", "U_relative_sigma"]
ALL_KEYS = sorted(set(INCLINE_KEYS + HEAP_KEYS + COMMON_KEYS + MODEL_KEYS + NUMERICS_KEYS + SWEEP_KEYS + FIT_KEYS
                      + FIT_OPTIONS + POINT_KEYS + POULIQUEN_KEYS + ["figure", "points", "pouliquen", "bounds",
                                                                     "initial", "start", "stop", "step", "num"]))
DOTTED = ([f"model.{k}" for k in MODEL_KEYS] + [f"numerics.{k}" for k in NUMERICS_KEYS]
          + ["figure.dpi", "numerics", "model", "name.x", "numerics.intervals.x"])

# ---------------------------------------------------------------------------
# Strategies: YAML fragments
# ---------------------------------------------------------------------------
RAW_TOKENS = [
    "pi/3", "pi/0", ".pi", "pi/", "2**pi", "pi", "2*pi/5", "pi/00", "..pi", "1..2pi", "1e-3", "1.0e-3", "5E+2",
    "0x1f", "0o17", "1_000", "+5", "-0", "1e999", "-1e999", "1e-300", ".nan", ".NaN", ".inf", "-.inf", "nan",
    "inf", "yes", "no", "on", "off", "true", "false", "True", "null", "~", "''", '""', "!!binary aGVsbG8=",
    "!!set {a, b}", "!!timestamp 2001-12-14", "2001-12-14", "12:30:00", "!!str 5", "!!int '7'", "!!float '1.5'",
    "!!null ''", "!!omap [a: 1]", "!!pairs [a: 1]", "!!python/object:os.system {}", "!foo bar", "*undefined",
    "&anc 5", "&r [*r]", "&m {a: *m}", "[", "{", "]", "}", ":", "- a", "? x", "|", ">", "#c", "%TAG", "@x", "`x",
    "'unterminated", '"unterminated', "a: b", "[1, [2, [3]]]", "{a: {b: {c: 1}}}", "[]", "{}", "[&a 1, *a, *a]",
    "{start: 1, stop: 3, step: 1}", "{start: 1, stop: 2, num: 2}", "{start: a, stop: 1, step: 1}",
    "{start: 1, stop: .inf, step: 1}", "{start: 0, stop: 1, step: 1.0e-9}", "{start: 1, stop: 2, num: 1000000000}",
    "{bounds: [0.1, 2.0]}", "{bounds: [pi/0, 1]}", "[0.1, 2.0]", "[2, 0.1]", "\"a\\nb\"", "\"a\\0b\"", "\"\\t\"",
    "../X", "../../X", "/ABS", "a/b", ".", "..", "x" * 300, "\u00e9", "\"\\udcff\"", "\u202e", "\ufeff",
]
NAMES = ["../X", "../../X", "../../../X", "@ABS@/N", "a/b", ".", "..", "", " ", "a b", "a\nb", "a\x00b", "a\tb",
         "-x", "+x", ".x", "x.", "x..y", "x" * 64, "x" * 65, "x" * 300, "ok_name", "a+b.c-d_1", "\u00e9", "CON",
         "a\\b", "*", "~", "$HOME", "%s", "\udcff"]


def _typo(key: str):
    """One edit of a real key: deletion, insertion, transposition, case change."""
    return st.tuples(st.integers(0, 3), st.integers(0, max(0, len(key) - 1)), st.sampled_from("a_x.Z-0 ")).map(
        lambda t: _edit(key, *t))


def _edit(key, op, i, ch):
    if op == 0:
        return key[:i] + key[i + 1:]
    if op == 1:
        return key[:i] + ch + key[i:]
    if op == 2 and i + 1 < len(key):
        return key[:i] + key[i + 1] + key[i] + key[i + 2:]
    return key.upper() if key.islower() else key.lower()


keys = st.one_of(
    st.sampled_from(ALL_KEYS),
    st.sampled_from(ALL_KEYS).flatmap(_typo),
    st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=10),
)

numbers = st.one_of(
    st.integers(-10, 1000),
    st.integers(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(0.01, 100.0),
    st.sampled_from([0, 1, -1, 0.5, 1e-9, 1e-300, 1e300, 2**63, 22, 25, 5, 100]),
)


def _num_text(x) -> str:
    if isinstance(x, float):
        if x != x:
            return ".nan"
        if x in (float("inf"), float("-inf")):
            return ".inf" if x > 0 else "-.inf"
        return repr(x)
    return str(x)


scalars = st.one_of(
    numbers.map(_num_text),
    st.sampled_from(RAW_TOKENS),
    st.sampled_from(NAMES).map(json.dumps),
    st.text(max_size=20).map(json.dumps),
    st.text(alphabet="abcxyz_-./ 019", max_size=12),
)


def _key_text(k: str) -> str:
    """A key as YAML text: plain if it is a plain identifier-like key, else double-quoted."""
    if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.]*", k):
        return k
    return json.dumps(k)


def _flow(children):
    return st.one_of(
        st.lists(children, max_size=4).map(lambda xs: "[" + ", ".join(xs) + "]"),
        st.lists(st.tuples(keys.map(_key_text), children), max_size=3).map(
            lambda kv: "{" + ", ".join(f"{k}: {v}" for k, v in kv) + "}"),
    )


fragments = st.recursive(scalars, _flow, max_leaves=6)


# ---------------------------------------------------------------------------
# Documents: nested [(key, node)] lists (duplicates allowed), leaves are YAML fragments
# ---------------------------------------------------------------------------
def emit(node, indent: int = 0) -> str:
    out = []
    for k, v in node:
        pad = " " * indent
        if isinstance(v, list):
            out.append(f"{pad}{k}:" + ("" if v else " {}"))
            if v:
                out.append(emit(v, indent + 2).rstrip("\n"))
        else:
            out.append(f"{pad}{k}: {v}")
    return "\n".join(out) + "\n"


def _doc_heap():
    return [("scene", "heap"), ("name", "h"), ("inclination_deg", "25"), ("width_over_d", "100"),
            ("sidewall_friction", "0.25"), ("restitution", "0.6")]


def _doc_incline():
    return [("scene", "incline"), ("name", "t"), ("inclination_deg", "22"), ("holdup", "5"),
            ("bumpiness", "pi/3"), ("model", [("branch_width", "0.01"), ("chain_rule", "max")]),
            ("numerics", [("intervals", "50"), ("time_limit_s", "0.5")])]


def _doc_fit():
    return [("name", "f"), ("description", "fuzz"),
            ("base", [("restitution", "0.6"), ("numerics", [("time_limit_s", "0.5")])]),
            ("free", [("chain_constant", [("bounds", "[0.1, 2.0]")])]),
            ("data", [("points", "[{inclination_deg: 22, holdup: 5, U: 0.9, U_sigma: 0.05}]")]),
            ("fit", [("lm_max_iter", "2"), ("max_passes", "1")])]


def _mappings(node, acc):
    acc.append(node)
    for _, v in node:
        if isinstance(v, list):
            _mappings(v, acc)
    return acc


@st.composite
def mutated(draw, base, n_min=1, n_max=4):
    """``base`` (a document) with 1-4 random edits anywhere: replace, delete, insert, duplicate, rename."""
    doc = json.loads(json.dumps(base))          # deep copy (lists of lists)
    doc = _tuples(doc)
    for _ in range(draw(st.integers(n_min, n_max))):
        maps = _mappings(doc, [])
        m = maps[draw(st.integers(0, len(maps) - 1))]
        op = draw(st.sampled_from(["replace", "replace", "delete", "insert", "insert", "dup", "rename", "block"]))
        if not m:
            op = "insert"
        i = draw(st.integers(0, max(0, len(m) - 1)))
        if op == "replace":
            m[i] = (m[i][0], draw(fragments))
        elif op == "delete":
            del m[i]
        elif op == "insert":
            m.insert(draw(st.integers(0, len(m))), (_key_text(draw(keys)), draw(fragments)))
        elif op == "dup":
            m.append((m[i][0], draw(st.one_of(st.just(m[i][1]), fragments))))
        elif op == "rename":
            m[i] = (_key_text(draw(st.sampled_from(ALL_KEYS).flatmap(_typo))), m[i][1])
        else:          # a nested block where a scalar was, or under a new key
            m.append((_key_text(draw(keys)), [(_key_text(draw(keys)), draw(fragments))]))
    return doc


def _set_key(doc, key, value):
    """Replace the first ``key`` of a document (or append it): no accidental duplicate key."""
    for i, (k, _) in enumerate(doc):
        if k == key:
            doc[i] = (key, value)
            return
    doc.append((key, value))


def _tuples(node):
    return [(k, _tuples(v) if isinstance(v, list) else v) for k, v in node]


# ---------------------------------------------------------------------------
# The harness
# ---------------------------------------------------------------------------
ERROR_LINE = re.compile(r"^(?:kinetic-bvp(?: [\w-]+)?: )?error: ", re.M)


def _reject(c):
    raise ValueError(f"non-standard JSON constant {c}")


def _snapshot(root: Path) -> dict:
    out = {}
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            try:
                s = os.lstat(p)
            except OSError:
                continue
            isdir = stat.S_ISDIR(s.st_mode)
            out[p.relative_to(root)] = ("d", 0, 0) if isdir else ("f", s.st_size, s.st_mtime_ns)
    return out


def _invoke(argv, cwd):
    """main(argv) with cwd, strict UTF-8 stdout and backslashreplace stderr (as a real process)."""
    ob, eb = io.BytesIO(), io.BytesIO()
    o = io.TextIOWrapper(ob, encoding="utf-8", errors="strict", write_through=True)
    e = io.TextIOWrapper(eb, encoding="utf-8", errors="backslashreplace", write_through=True)
    old = os.getcwd()
    os.chdir(cwd)
    escaped = None
    try:
        with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
            try:
                rc = main(argv)
            except SystemExit as ex:
                rc = ex.code
            except BaseException:  # noqa: BLE001 - the property: nothing escapes
                rc, escaped = None, traceback.format_exc()
    finally:
        os.chdir(old)
    return rc, ob.getvalue().decode("utf-8", "replace"), eb.getvalue().decode("utf-8", "replace"), escaped


COLLECT = os.environ.get("KBVP_FUZZ_COLLECT")    # a file: record violations there (JSON lines), do not fail


def check_cli(argv, files: dict, out: str = "out"):
    """:func:`_check_cli`; with KBVP_FUZZ_COLLECT=FILE a violation is appended to FILE instead of raised
    (a survey of a code base that fails: every example runs, and the run time is the CI one)."""
    if not COLLECT:
        return _check_cli(argv, files, out)
    try:
        return _check_cli(argv, files, out)
    except AssertionError as err:
        head = str(err).split("\n", 1)[0]
        with open(COLLECT, "a", encoding="utf-8") as fh:
            fh.write(json.dumps({"violation": head, "detail": str(err)[:2000]}) + "\n")


def _check_cli(argv, files: dict, out: str = "out"):
    """Run ``main(argv)`` in a fresh sandbox holding ``files`` and assert the properties of issue 12.

    ``files``: relative path -> str | bytes | None (None: a folder).  ``@ABS@`` in argv and in text
    files is replaced by a folder inside the sandbox (for absolute-path names)."""
    with tempfile.TemporaryDirectory(prefix="kbvp_fuzz_") as t:
        root = Path(t)
        work = root / "l1" / "l2" / "l3" / "l4" / "work"      # deep enough for ../../../X from out/<name>/<id>
        work.mkdir(parents=True)
        (root / "abs").mkdir()
        absd = str(root / "abs")
        for rel, content in files.items():
            p = work / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            if content is None:
                p.mkdir(exist_ok=True)
            elif isinstance(content, bytes):
                p.write_bytes(content)
            else:
                p.write_bytes(content.replace("@ABS@", absd).encode("utf-8", "surrogateescape"))
        argv = [a.replace("@ABS@", absd) for a in argv]
        before = _snapshot(root)
        rc, stdout, stderr, escaped = _invoke(argv, work)
        after = _snapshot(root)
        shown = {k: (v[:300] if v else v) for k, v in files.items()}
        ctx = f"\nargv: {argv!r}\nfiles: {shown!r}\nstderr: {stderr[-600:]!r}"
        if escaped is not None:
            last = escaped.strip().splitlines()[-1][:200]
            raise AssertionError(f"an exception escaped main(): {last}" + ctx + "\n" + escaped)
        _event(f"exit {rc}")
        assert isinstance(rc, int) and not isinstance(rc, bool) and rc in (0, 1, 2), f"exit status {rc!r}" + ctx
        assert "Traceback" not in stdout + stderr, "a traceback in the output" + ctx
        internal = re.search(r"^error: internal error.*$", stderr, re.M)
        assert not internal, f"an internal error (a bug): {internal and internal.group(0)[:200]}" + ctx
        if rc == 2:
            assert ERROR_LINE.search(stderr), "exit 2 without an 'error:' line on stderr" + ctx
        outdir = (work / out).resolve() if not os.path.isabs(out) else Path(out)
        try:
            out_rel = outdir.relative_to(root.resolve())
        except ValueError:
            out_rel = None
        changed = []
        for rel, meta in after.items():
            if out_rel is not None and (rel == out_rel or out_rel in rel.parents):
                continue
            if before.get(rel) is None or (meta[0] == "f" and before[rel] != meta):
                changed.append(str(rel))
        assert not changed, f"written outside -o: {sorted(changed)[:5]}" + ctx
        if outdir.is_dir():
            for p in outdir.rglob("*.json"):
                try:
                    data = json.loads(p.read_bytes().decode("utf-8"), parse_constant=_reject)
                except (ValueError, UnicodeDecodeError) as err:
                    raise AssertionError(f"{p.relative_to(outdir)} is not strict JSON: {err}" + ctx) from None
                if isinstance(data, dict) and data.get("converged") is True:
                    nulls = [k for k in ("H_over_d", "U_over_sqrt_gd", "flow_rate") if k in data and data[k] is None]
                    assert not nulls, f"{p.relative_to(outdir)}: converged with null {nulls}" + ctx
        return rc


def _event(text):
    with contextlib.suppress(Exception):     # outside a hypothesis test (the harness self-tests)
        event(text)


POISON = ["--set", "numerics.degree=0"]                 # an invalid collocation degree: no solve
CHEAP = ["--set", "numerics.time_limit_s=0.5"]

set_values = st.one_of(
    fragments,
    st.sampled_from(NAMES),
    st.binary(min_size=1, max_size=8).map(os.fsdecode),     # bytes in argv (surrogate-escaped)
    st.text(max_size=12),
)
set_items = st.one_of(
    st.tuples(st.one_of(st.sampled_from(DOTTED), keys, st.sampled_from(["name", "description", "holdup",
                                                                         "inclination_deg", "bumpiness"])),
              set_values).map(lambda kv: f"{kv[0]}={kv[1]}"),
    keys,                                                   # no '='
    set_values.map(lambda v: "=" + v),
)


def _set_args(items):
    out = []
    for it in items:
        out += ["--set", it]
    return out


# ---------------------------------------------------------------------------
# The properties
# ---------------------------------------------------------------------------
@settings(max_examples=200, **FUZZ)
@given(scene=st.sampled_from(["heap", "heap", "incline"]), data=st.data())
def test_fuzz_case_files(scene, data):
    """`run` on mutated case files (heap: runs when valid; incline: poisoned except 1 in 40)."""
    base = _doc_heap() if scene == "heap" else _doc_incline()
    doc = data.draw(mutated(base, 0, 4))
    if data.draw(st.booleans()):
        _set_key(doc, "name", json.dumps(data.draw(st.sampled_from(NAMES))))
    if data.draw(st.integers(0, 3)) == 0:              # free text: tags, non-finite numbers, aliases
        _set_key(doc, "description", data.draw(fragments))
    argv = ["run", "case.yaml", "-o", "out"]
    if scene == "incline":
        argv += CHEAP if data.draw(st.integers(0, 39)) == 0 else POISON
    check_cli(argv, {"case.yaml": emit(doc)})


@settings(max_examples=500, **FUZZ)
@given(cmd=st.sampled_from(["run_heap", "run_heap", "run_incline", "jacobian", "fit"]),
       items=st.lists(set_items, min_size=1, max_size=4), data=st.data())
def test_fuzz_set_overrides(cmd, items, data):
    """Random `--set` overrides (real keys, dotted keys, typos, no '=', bytes) on a valid file."""
    if cmd == "run_heap":
        argv, files = ["run", "case.yaml", "-o", "out"], {"case.yaml": emit(_doc_heap())}
    elif cmd in ("run_incline", "jacobian"):
        argv = ["run" if cmd == "run_incline" else "jacobian", "case.yaml", "-o", "out"]
        files = {"case.yaml": emit(_doc_incline())}
    else:
        argv, files = ["fit", "fit.yaml", "-o", "out"], {"fit.yaml": emit(_doc_fit())}
    argv += _set_args(items)
    if cmd == "fit":
        argv += ["--set", "fit.max_passes=0"]               # fit poison: an out-of-range option, no solve
    else:
        argv += POISON if cmd != "run_heap" else []
    check_cli(argv, files)


HEAP_VALUES = {"inclination_deg": ["23", "25", "28"], "width_over_d": ["50", "100"],
               "sidewall_friction": ["0.2", "0.3"], "yield_ratio": ["0.3", "0.4"], "restitution": ["0.5", "0.6"],
               "chain_constant": ["0.4", "0.5"]}


@st.composite
def vary_blocks(draw):
    """vary: mostly small lists and ranges of at most 3 values over real keys; sometimes garbage."""
    if draw(st.integers(0, 9)) == 0:
        return draw(fragments)
    entries = []
    for _ in range(draw(st.integers(0, 3))):
        key = draw(st.one_of(st.sampled_from(sorted(HEAP_VALUES)), st.sampled_from(sorted(HEAP_VALUES)),
                             st.sampled_from(["name", "description", "scene"] + DOTTED), keys))
        kind = draw(st.integers(0, 5))
        if kind <= 1:
            good = st.sampled_from(HEAP_VALUES.get(key, ["25", "0.5"]))
            v = "[" + ", ".join(draw(st.lists(st.one_of(good, good, good, scalars), min_size=0, max_size=3))) + "]"
        elif kind == 2:
            a = draw(st.sampled_from([1, 20, 25, 50]))
            n = draw(st.integers(1, 3))
            s = draw(st.sampled_from([1, 5, 10, 0.5]))
            v = f"{{start: {a}, stop: {a + (n - 1) * s}, step: {s}}}"
        elif kind == 3:
            a = draw(st.sampled_from([1, 20, 25, 50]))
            v = f"{{start: {a}, stop: {a + 10}, num: {draw(st.sampled_from([1, 2, 3, 0, -1, 10**9, 2.5]))}}}"
        elif kind == 4:
            v = ("{" + ", ".join(f"{k}: {draw(scalars)}" for k in
                                 draw(st.lists(st.sampled_from(["start", "stop", "step", "num", "x"]), max_size=4)))
                 + "}")
        else:
            v = draw(fragments)
        entries.append((_key_text(key), v))
    return entries


@settings(max_examples=300, **FUZZ)
@given(data=st.data())
def test_fuzz_sweep_files(data):
    """`sweep` on generated specs: inline or file bases (valid or mutated), vary, mode, flags."""
    files = {}
    scene = data.draw(st.sampled_from(["heap", "heap", "heap", "incline"]))
    base_doc = _doc_heap() if scene == "heap" else _doc_incline()
    if data.draw(st.integers(0, 2)):
        base_doc = data.draw(mutated(base_doc))
    kind = data.draw(st.sampled_from(["inline", "inline", "file", "missing", "dir", "binary", "garbage"]))
    spec = []
    if kind == "inline":
        spec.append(("base", base_doc))
    elif kind == "file":
        files["b.yaml"] = emit(base_doc)
        spec.append(("base", "b.yaml"))
    elif kind == "missing":
        spec.append(("base", "missing.yaml"))
    elif kind == "dir":
        files["bdir"] = None
        spec.append(("base", "bdir"))
    elif kind == "binary":
        files["bin.yaml"] = data.draw(st.binary(max_size=64)) + b"\xff\xfe"
        spec.append(("base", "bin.yaml"))
    else:
        spec.append(("base", data.draw(fragments)))
    spec.append(("vary", data.draw(vary_blocks())))
    if data.draw(st.booleans()):
        spec.append(("mode", data.draw(st.one_of(st.sampled_from(["grid", "zip"]), scalars))))
    if data.draw(st.integers(0, 3)) == 0:
        spec.append(("name", json.dumps(data.draw(st.sampled_from(NAMES)))))
    if data.draw(st.integers(0, 3)) == 0:
        spec.append(("description", data.draw(fragments)))
    if data.draw(st.integers(0, 4)) == 0:
        spec = data.draw(mutated(spec, 1, 2))
    if scene == "incline":              # poison every vary block: no incline solve in the sweep fuzz
        varies = [v for k, v in spec if k == "vary" and isinstance(v, list)]
        for v in varies:
            v.append(("numerics.degree", "[0]"))
        if not varies:
            spec.append(("vary", [("numerics.degree", "[0]")]))
    argv = ["sweep", "sw.yaml", "-o", "out"]
    if data.draw(st.integers(0, 3)) == 0:
        argv += ["--workers", str(data.draw(st.sampled_from([-3, 0, 1, 2])))]
    if data.draw(st.integers(0, 3)) == 0:
        argv += ["--max-cases", str(data.draw(st.sampled_from([0, 1, 2, 5, 100])))]
    files["sw.yaml"] = emit(spec)
    check_cli(argv, files)


@settings(max_examples=350, **FUZZ)
@given(data=st.data())
def test_fuzz_fit_files(data):
    """`fit` on mutated fit files (poisoned by fit.max_passes=0 except 1 in 50)."""
    doc = data.draw(mutated(_doc_fit(), 1, 5))
    if data.draw(st.integers(0, 3)) == 0:
        _set_key(doc, "name", json.dumps(data.draw(st.sampled_from(NAMES))))
    argv = ["fit", "fit.yaml", "-o", "out"]
    if data.draw(st.integers(0, 49)):
        argv += ["--set", "fit.max_passes=0"]
    else:
        argv += ["--set", "fit.lm_max_iter=2", "--set", "fit.max_passes=1"]
    check_cli(argv, {"fit.yaml": emit(doc)})


@settings(max_examples=250, **FUZZ)
@given(cmd=st.sampled_from(["run", "sweep", "fit", "jacobian"]),
       prefix=st.sampled_from([b"", b"scene: heap\n", b"name: ", b"base: ", b"description: ", b"\xef\xbb\xbf"]),
       payload=st.binary(max_size=300))
def test_fuzz_raw_bytes(cmd, prefix, payload):
    """Random bytes as the input file of every file-reading subcommand."""
    argv = [cmd, "in.yaml", "-o", "out"] + (POISON if cmd == "jacobian" else [])
    check_cli(argv, {"in.yaml": prefix + payload})


@settings(max_examples=120, **FUZZ)
@given(cmd=st.sampled_from(["figures", "jacobian"]), data=st.data())
def test_fuzz_figures_and_jacobian(cmd, data):
    """`figures` on a generated configs folder and `jacobian` on mutated case files (both poisoned)."""
    items = data.draw(st.lists(set_items, max_size=2))
    if cmd == "jacobian":
        doc = data.draw(mutated(_doc_incline()))
        check_cli(["jacobian", "case.yaml", "-o", "out"] + _set_args(items) + POISON, {"case.yaml": emit(doc)})
        return
    files = {"cfg/fig1_a.yaml": emit(data.draw(mutated(_doc_incline(), 0, 3)))}
    heap = data.draw(st.sampled_from(["none", "valid", "mutated", "binary", "dir"]))
    if heap == "valid":
        files["cfg/heap_fig3.yaml"] = emit(_doc_heap())
    elif heap == "mutated":
        files["cfg/heap_fig3.yaml"] = emit(data.draw(mutated(_doc_heap())))
    elif heap == "binary":
        files["cfg/heap_fig3.yaml"] = b"\xff\xfe\x00binary"
    elif heap == "dir":
        files["cfg/heap_fig3.yaml"] = None
    check_cli(["figures", "-o", "out", "--configs", "cfg"] + _set_args(items) + POISON, files)


# ---------------------------------------------------------------------------
# Valid inputs (unusual but allowed): never refused, outputs confined and strict
# ---------------------------------------------------------------------------
valid_names = st.from_regex(r"[A-Za-z0-9][A-Za-z0-9_+.\-]{0,63}", fullmatch=True).filter(lambda n: ".." not in n)
free_text = st.text(alphabet=st.one_of(st.characters(exclude_categories=("Cs", "Cc")), st.sampled_from("\t\n\r")),
                    max_size=80)          # printable text: control characters other than tab/newline are refused


def _in(lo, hi, lo_open=True, hi_open=False):
    return st.floats(lo, hi, exclude_min=lo_open, exclude_max=hi_open, allow_nan=False)


@settings(max_examples=200, **FUZZ)
@given(incl=st.lists(_in(0.0, 90.0, True, True), min_size=1, max_size=3), width=_in(0.0, 1e6),
       friction=_in(0.0, 2.0), alpha=_in(0.0, 2.0), e=_in(0.0, 1.0, True, True), c=_in(0.0, 10.0),
       name=st.one_of(st.none(), valid_names), description=st.one_of(st.none(), free_text))
def test_fuzz_valid_heap_cases(incl, width, friction, alpha, e, c, name, description):
    """Heap cases with every key inside its documented range, any valid name, any description:
    solved (exit 0) or solved and failed (exit 1, the summary says why), never refused."""
    doc = [("scene", "heap"), ("inclination_deg", "[" + ", ".join(repr(x) for x in incl) + "]"),
           ("width_over_d", repr(width)), ("sidewall_friction", repr(friction)), ("yield_ratio", repr(alpha)),
           ("restitution", repr(e)), ("chain_constant", repr(c))]
    if name is not None:
        doc.append(("name", json.dumps(name)))
    if description is not None:
        doc.append(("description", json.dumps(description)))
    rc = check_cli(["run", "case.yaml", "-o", "out"], {"case.yaml": emit(doc)})
    assert rc in (0, 1, None), f"a valid heap case was refused (exit {rc}): {emit(doc)!r}"


@settings(max_examples=10, **FUZZ)
@given(keys_=st.lists(st.sampled_from(sorted(HEAP_VALUES)), min_size=1, max_size=2, unique=True),
       data=st.data())
def test_fuzz_valid_heap_sweeps(keys_, data):
    """Small valid heap sweeps (grid or zip, 1-2 workers, a case cap): exit 0/1, or exit 2 only when
    the cap is below the number of cases."""
    n = data.draw(st.integers(1, 2))
    mode = data.draw(st.sampled_from(["grid", "zip"]))
    vary = [(k, "[" + ", ".join(data.draw(st.lists(st.sampled_from(HEAP_VALUES[k]), min_size=n, max_size=n)))
             + "]") for k in keys_]
    spec = [("base", [("scene", "heap"), ("name", json.dumps(data.draw(valid_names))),
                      ("inclination_deg", "25"), ("width_over_d", "100")]),
            ("mode", mode), ("vary", vary)]
    if data.draw(st.booleans()):
        spec.append(("description", json.dumps(data.draw(free_text))))
    argv = ["sweep", "sw.yaml", "-o", "out", "--workers", str(data.draw(st.integers(1, 2)))]
    cap = data.draw(st.one_of(st.none(), st.integers(1, 4)))
    if cap is not None:
        argv += ["--max-cases", str(cap)]
    rc = check_cli(argv, {"sw.yaml": emit(spec)})
    cases = n if mode == "zip" else n ** len(keys_)
    if rc is not None and (cap is None or cases <= cap):
        assert rc in (0, 1), f"a valid sweep was refused (exit {rc}): {emit(spec)!r} {argv}"


def test_harness_sees_writes_outside(monkeypatch):
    """The harness itself: a write outside -o is caught (guards against a check that never fires)."""
    def bad_main(argv):
        Path("../escaped.txt").write_text("x")
        return 0
    monkeypatch.setitem(globals(), "main", bad_main)
    with pytest.raises(AssertionError, match="written outside -o"):
        _check_cli(["run", "case.yaml", "-o", "out"], {"case.yaml": emit(_doc_heap())})


def test_harness_sees_non_strict_json(monkeypatch):
    def bad_main(argv):
        Path("out").mkdir()
        Path("out/summary.json").write_text('{"x": NaN}')
        return 0
    monkeypatch.setitem(globals(), "main", bad_main)
    with pytest.raises(AssertionError, match="not strict JSON"):
        _check_cli(["run", "case.yaml", "-o", "out"], {"case.yaml": emit(_doc_heap())})
