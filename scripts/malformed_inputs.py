"""A reproducible corpus of malformed and unusual inputs for every subcommand, with a classifier (issue 12).

Each entry is a command line (``python -m kinetic_bvp.cli ...``), the input files it needs (built in
a fresh sandbox folder that is the working directory), the class of issue 12 it exercises and what
is expected: ``error`` (exit 2 with a clear one-line message) or ``ok`` / ``fail`` (a legitimate
input: exit 0 or 1).  Every entry is run as a subprocess with a timeout and a memory cap, and its
result is classified:

* ``clear_error``: exit 2, no traceback, exactly one stderr line starting with ``error:`` (argparse's
  ``usage:`` lines are tolerated), at most 1000 characters, naming what the entry lists in
  ``mention`` (the key or the file / option, and the value);
* ``unclear_error``: exit 2 but the message does not meet that;
* ``traceback``: a Python traceback in the output, or killed by a signal / an unexpected exit code;
* ``internal_error``: ``error: internal error ...`` on stderr (the tool's own report of an unexpected
  exception: a bug, counted apart from tracebacks);
* ``hang``: still running at the timeout (killed with its process group);
* ``silent_acceptance``: exit 0 or 1 for an input that should have been refused;
* ``false_success``: exit 0 (or 1) but a ``*.json`` under ``-o`` is not strict JSON (NaN, Infinity)
  or a summary says converged with null numbers;
* ``writes_outside``: a file or folder created or changed in the sandbox outside the ``-o`` folder
  (absolute paths named by an input point into the entry's own folder, so they are seen too);
* ``wrong_refusal``: exit 2 for a legitimate input;
* ``ok``: a legitimate input that behaved (exit 0 or 1, valid outputs);
* ``skipped``: not applicable here (e.g. a permission test when running as root).

Usage::

    python scripts/malformed_inputs.py -o output/malformed          # all entries, table + CSV
    python scripts/malformed_inputs.py -o out --only 'sweep_*' --jobs 4 --timeout 60
    python scripts/malformed_inputs.py --list                       # ids, classes, expectations
    python scripts/malformed_inputs.py -o out --source /tmp/head    # run the package from another
                                                                    # tree (e.g. a `git archive`)

The CSV (``OUTDIR/results.csv``) has one row per entry.  The module can be imported (see
``tests/interface/test_malformed_corpus.py``): :data:`ENTRIES`, :func:`run_entry`, :func:`classify`.
"""
from __future__ import annotations

import argparse
import contextlib
import csv
import fnmatch
import io as _io
import json
import os
import re
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
import traceback
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
SUBCOMMANDS = ("run", "figures", "sweep", "jacobian", "fit")
RESULT_CLASSES = ("clear_error", "ok", "unclear_error", "traceback", "internal_error", "hang",
                  "silent_acceptance", "false_success", "writes_outside", "wrong_refusal", "skipped")
DEFECTS = tuple(c for c in RESULT_CLASSES if c not in ("clear_error", "ok", "skipped"))
OUT = "out"                      # the -o folder of most entries (relative to the sandbox)


# ---------------------------------------------------------------------------
# Entries
# ---------------------------------------------------------------------------
class _Marker:
    def __init__(self, kind, arg=None, mode=None):
        self.kind, self.arg, self.mode = kind, arg, mode

    def __repr__(self):
        return f"<{self.kind}>"


DIR = _Marker("dir")
FIFO = _Marker("fifo")


def symlink(target):
    return _Marker("symlink", target)


def chmod(content, mode):
    return _Marker("chmod", content, mode)


@dataclass
class Entry:
    """One corpus input.

    argv items and file contents may hold the placeholders ``@SB@`` (the sandbox, the working
    directory), ``@ABS@`` (an empty folder beside the sandbox for absolute paths) and ``@CONFIGS@``
    (the shipped configs).  ``files``: relative path -> str (UTF-8) | bytes | callable() -> str or bytes
    | DIR | FIFO | symlink(target) | chmod(content, mode).
    """

    id: str
    cls: str                    # the class of issue 12 exercised
    argv: list
    expect: str = "error"       # error | ok | fail
    files: dict = field(default_factory=dict)
    mention: tuple = ()         # strings (or tuples of alternatives) the error line must contain
    timeout: float | None = None
    allow_refusal: bool = False  # a legitimate input for which a clear exit 2 is fine too
    special: str | None = None  # "main_install" | "two_sweeps"
    skip_if_root: bool = False
    fast: bool = True           # once fixed: refused (or done) in a second or two, safe in-process
    note: str = ""

    @property
    def command(self) -> str:
        for a in self.argv:
            if isinstance(a, str) and a in SUBCOMMANDS:
                return a
        return "cli"

    @property
    def output(self):
        """The -o folder named by argv (relative to the sandbox), or None."""
        for i, a in enumerate(self.argv):
            if a in ("-o", "--output") and i + 1 < len(self.argv):
                return self.argv[i + 1]
            if isinstance(a, str) and a.startswith("--output="):
                return a.split("=", 1)[1]
        return None


# ---------------------------------------------------------------------------
# Templates (cheap legitimate inputs)
# ---------------------------------------------------------------------------
HEAP = "scene: heap\nname: h\ninclination_deg: 25\nwidth_over_d: 100\n"
HEAP_BODY = "scene: heap\ninclination_deg: 25\nwidth_over_d: 100\n"          # no name
INCL = "scene: incline\nname: t\ninclination_deg: 22\nholdup: 5\nnumerics: {time_limit_s: 20}\n"
INCL_BODY = "scene: incline\ninclination_deg: 22\nholdup: 5\n"                # no name, no numerics
FIG1 = "scene: incline\nname: fig1_22deg\ninclination_deg: 22\nholdup: [5]\n"
HEAP_FIG3 = ("scene: heap\nname: heap_fig3\ninclination_deg: [25]\nwidth_over_d: 100\nsidewall_friction: 0.25\n"
             "yield_ratio: 0.40\nrestitution: 0.60\nchain_constant: 0.50\n")
CFG = {"cfg/fig1_22deg.yaml": FIG1, "cfg/heap_fig3.yaml": HEAP_FIG3}
FIT_BASE = "  restitution: 0.6\n"
FIT_FREE = "free:\n  chain_constant: {bounds: [0.1, 2.0]}\n"
FIT_DATA = "data:\n  points:\n    - {inclination_deg: 22, holdup: 5, U: 0.9, U_sigma: 0.05}\n"
FIT_OPTS = "fit: {lm_max_iter: 5, max_passes: 1}\n"
FIT = "name: f\nbase:\n" + FIT_BASE + FIT_FREE + FIT_DATA + FIT_OPTS
SWEEP_HEAP = ("base: {scene: heap, name: s, inclination_deg: 25, width_over_d: 100}\n"
              "vary:\n  width_over_d: [50, 100]\n")
SWEEP_INCL = ("base: {scene: incline, name: s, inclination_deg: 22, holdup: 5}\n"
              "vary:\n  holdup: [5, 6]\n")
BIN = bytes(range(256)) * 4                       # not UTF-8 (and NUL bytes)
LATIN1 = ("scene: heap\nname: h\ndescription: caf\u00e9 cr\u00e8me\ninclination_deg: 25\n"
          "width_over_d: 100\n").encode("latin-1")
UTF16 = HEAP.encode("utf-16")
ALIAS_BOMB = ('a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n'
              'b: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]\nc: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]\n'
              'd: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c]\ne: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d]\n'
              'f: &f [*e,*e,*e,*e,*e,*e,*e,*e,*e]\ng: &g [*f,*f,*f,*f,*f,*f,*f,*f,*f]\n'
              'h: &h [*g,*g,*g,*g,*g,*g,*g,*g,*g]\ni: &i [*h,*h,*h,*h,*h,*h,*h,*h,*h]\n')


def bomb_under(key: str, indent: str = "") -> str:
    """``key:`` holding the ~1 KB billion-laughs mapping (its last entry expands to 9**9 strings)."""
    return f"{indent}{key}:\n" + "".join(f"{indent}  {ln}\n" for ln in ALIAS_BOMB.splitlines())


def aliases(n: int) -> str:
    """A heap case whose inclination list is one anchor and ``n`` aliases of it."""
    return "scene: heap\nname: h\nwidth_over_d: 100\ninclination_deg: [&v 25" + ", *v" * n + "]\n"


def big_comment_file(head: str = None):
    """A valid document followed by 2.5 MB of comments (a callable, built when the sandbox is)."""
    def build() -> bytes:
        line = b"# " + b"x" * 98 + b"\n"
        return (HEAP if head is None else head).encode() + line * 25_000
    return build


def big_scalar_file() -> bytes:
    return HEAP.encode() + b"description: " + b"y" * 2_500_000 + b"\n"


def huge_holdup_list() -> bytes:
    return b"scene: heap\nname: h\nwidth_over_d: 100\ninclination_deg: [" + b"25, " * 600_000 + b"25]\n"


def A(*args):
    return list(args)


def _entries() -> list[Entry]:
    E = []

    def add(id, cls, argv, **kw):
        argv = list(argv)
        if "jacobian" in argv and "--dense-limit" not in argv:
            argv += ["--dense-limit", "500"]          # the dense SVD of a large mesh takes ~1 min
        E.append(Entry(id, cls, argv, **kw))

    # ---------------------------------------------------------------- writes outside -o (names)
    bad_names = [
        ("dotdot", "../X", ("name", "../X")), ("dotdot2", "../../X", ("name", "../../X")),
        ("abs", "@ABS@/ABS", ("name", "/")), ("slash", "a/b", ("name", "a/b")),
        ("dot", ".", ("name",)), ("dotdot_only", "..", ("name", "..")),
        ("inner_dotdot", "a..b", ("name", "a..b")), ("leading_dash", "-x", ("name", "-x")),
        ("leading_dot", ".hidden", ("name", ".hidden")), ("space", "a b", ("name", "a b")),
        ("backslash", "a\\b", ("name",)), ("len65", "n" * 65, ("name", "nnnnnnnnnn")),
        ("len300", "L" * 300, ("name", "LLLLLLLLLL")), ("star", "a*b", ("name", "a*b")),
        ("colon", "a:b", ("name", "a:b")), ("leading_plus", "+a", ("name", "+a")),
    ]
    for tag, value, ment in bad_names:
        add(f"run_name_{tag}_set", "writes_outside", A("run", "case.yaml", "-o", OUT, "--set", f"name={value}"),
            files={"case.yaml": HEAP}, mention=ment)
    for tag, value, ment in bad_names[:4]:
        add(f"run_name_{tag}_incline", "writes_outside",
            A("run", "case.yaml", "-o", OUT, "--set", f"name={value}"), files={"case.yaml": INCL}, mention=ment)
    file_names = [
        ("empty", 'name: ""\n', ("name",)), ("null", "name: null\n", ("name",)),
        ("tilde", "name: ~\n", ("name",)), ("newline", 'name: "a\\nb"\n', ("name",)),
        ("nul", 'name: "a\\0b"\n', ("name",)), ("tab", 'name: "a\\tb"\n', ("name",)),
        ("cr", 'name: "a\\rb"\n', ("name",)), ("int", "name: 5\n", ("name", "5")),
        ("float", "name: 1.5\n", ("name", "1.5")), ("list", "name: [a, b]\n", ("name",)),
        ("map", "name: {a: 1}\n", ("name",)), ("bool", "name: true\n", ("name", ("True", "true"))),
        ("len300", "name: " + "L" * 300 + "\n", ("name", "LLLLLLLLLL")),
        ("dotdot", "name: ../X\n", ("name", "../X")), ("abs", "name: @ABS@/ABS2\n", ("name", "/")),
        ("slash_end", "name: abc/\n", ("name", "abc/")),
    ]
    for tag, line, ment in file_names:
        add(f"run_name_{tag}_file", "writes_outside", A("run", "case.yaml", "-o", OUT),
            files={"case.yaml": HEAP_BODY + line}, mention=ment)
    add("run_name_newline_incline", "writes_outside", A("run", "case.yaml", "-o", OUT),
        files={"case.yaml": INCL_BODY + 'name: "a\\nb"\n'}, mention=("name",))
    add("run_name_null_incline", "writes_outside", A("run", "case.yaml", "-o", OUT),
        files={"case.yaml": INCL_BODY + 'name: null\n'}, mention=("name",))
    # legitimate names and file stems
    add("run_name_ok_charset", "legit", A("run", "case.yaml", "-o", OUT, "--set", "name=a+b.c-d_1"),
        files={"case.yaml": HEAP}, expect="ok")
    add("run_name_len64_ok", "legit", A("run", "case.yaml", "-o", OUT, "--set", "name=" + "n" * 64),
        files={"case.yaml": HEAP}, expect="ok")
    add("run_stem_sanitised", "legit", A("run", "my case!.yaml", "-o", OUT),
        files={"my case!.yaml": HEAP_BODY}, expect="ok", note="default name from a stem that breaks the rule")
    add("run_stem_long_sanitised", "legit", A("run", "s" * 200 + ".yaml", "-o", OUT),
        files={"s" * 200 + ".yaml": HEAP_BODY}, expect="ok", note="200-character stem, no name key")
    add("run_stem_dotdot_sanitised", "legit", A("run", "..x.yaml", "-o", OUT),
        files={"..x.yaml": HEAP_BODY}, expect="ok")
    add("figures_name_dotdot", "writes_outside",
        A("figures", "-o", OUT, "--configs", "cfg", "--set", "name=../../X"), files=CFG, mention=("name", "../../X"))
    add("figures_name_abs", "writes_outside",
        A("figures", "-o", OUT, "--configs", "cfg", "--set", "name=@ABS@/F"), files=CFG, mention=("name",))
    add("jacobian_name_dotdot", "writes_outside", A("jacobian", "case.yaml", "-o", OUT, "--set", "name=../X"),
        files={"case.yaml": INCL}, mention=("name", "../X"))
    add("fit_name_dotdot", "writes_outside", A("fit", "fit.yaml", "-o", OUT),
        files={"fit.yaml": FIT.replace("name: f", "name: ../X")}, mention=("name", "../X"))
    add("fit_name_empty", "writes_outside", A("fit", "fit.yaml", "-o", OUT),
        files={"fit.yaml": FIT.replace("name: f", 'name: ""')}, mention=("name",))
    add("fit_name_null", "writes_outside", A("fit", "fit.yaml", "-o", OUT),
        files={"fit.yaml": FIT.replace("name: f", "name: null")}, mention=("name",))
    add("fit_name_len300", "writes_outside", A("fit", "fit.yaml", "-o", OUT),
        files={"fit.yaml": FIT.replace("name: f", "name: " + "L" * 300)}, mention=("name",))
    add("sweep_name_dotdot_inline", "writes_outside", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": SWEEP_HEAP.replace("name: s", "name: ../X")}, mention=("name", "../X"))
    add("sweep_vary_name", "writes_outside", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": SWEEP_HEAP + "  name: [../A, /B]\n"}, mention=("name",))

    # ---------------------------------------------------------------- not UTF-8, not a file, -o
    for cmd, extra, valid in (("run", (), HEAP), ("jacobian", (), INCL), ("fit", (), FIT), ("sweep", (), SWEEP_HEAP)):
        add(f"{cmd}_binary_file", "traceback", A(cmd, "bin.yaml", "-o", OUT, *extra), files={"bin.yaml": BIN},
            mention=("bin.yaml", ("UTF-8", "utf8")))
        add(f"{cmd}_latin1_file", "traceback", A(cmd, "latin.yaml", "-o", OUT, *extra),
            files={"latin.yaml": LATIN1}, mention=("latin.yaml", ("UTF-8", "utf8")))
        add(f"{cmd}_directory_as_file", "traceback", A(cmd, "casedir", "-o", OUT, *extra),
            files={"casedir/x.yaml": HEAP}, mention=("casedir",))
        add(f"{cmd}_missing_file", "regression", A(cmd, "nope.yaml", "-o", OUT, *extra), mention=("nope.yaml",))
        add(f"{cmd}_empty_file", "regression", A(cmd, "empty.yaml", "-o", OUT, *extra),
            files={"empty.yaml": ""}, mention=("empty.yaml",))
        add(f"{cmd}_top_level_list", "regression", A(cmd, "list.yaml", "-o", OUT, *extra),
            files={"list.yaml": "- a\n- b\n"}, mention=("list.yaml",))
        add(f"{cmd}_huge_file", "resource", A(cmd, "huge.yaml", "-o", OUT, *extra),
            files={"huge.yaml": big_comment_file(valid)}, mention=("huge.yaml", ("MB", "bytes", "large", "big")))
        add(f"{cmd}_permission_denied", "traceback", A(cmd, "secret.yaml", "-o", OUT, *extra),
            files={"secret.yaml": chmod(HEAP, 0o000)}, mention=("secret.yaml",), skip_if_root=True)
    add("run_utf16_file", "traceback", A("run", "u16.yaml", "-o", OUT), files={"u16.yaml": UTF16},
        mention=("u16.yaml",))
    add("run_nul_in_utf8", "regression", A("run", "nul.yaml", "-o", OUT),
        files={"nul.yaml": HEAP + "description: a\x00b\n"}, mention=("nul.yaml",))
    add("run_comments_only", "regression", A("run", "c.yaml", "-o", OUT), files={"c.yaml": "# nothing\n"},
        mention=("c.yaml",))
    add("run_scalar_top", "regression", A("run", "s.yaml", "-o", OUT), files={"s.yaml": "42\n"},
        mention=("s.yaml",))
    add("run_multi_document", "regression", A("run", "m.yaml", "-o", OUT), files={"m.yaml": HEAP + "---\n" + HEAP},
        mention=("m.yaml",))
    add("run_tab_indent", "regression", A("run", "t.yaml", "-o", OUT),
        files={"t.yaml": "scene: heap\nmodel:\n\tbranch_width: 0.01\n"}, mention=("t.yaml",))
    add("run_huge_scalar", "resource", A("run", "big.yaml", "-o", OUT), files={"big.yaml": big_scalar_file},
        mention=("big.yaml",))
    add("run_huge_list", "resource", A("run", "list.yaml", "-o", OUT), files={"list.yaml": huge_holdup_list},
        mention=("list.yaml",), timeout=30, fast=False, note="2.4 MB flow list of 600,000 inclinations")
    add("run_dev_null", "regression", A("run", "/dev/null", "-o", OUT), mention=("/dev/null",))
    add("run_dev_zero", "resource", A("run", "/dev/zero", "-o", OUT), mention=("/dev/zero",), timeout=30,
        fast=False, note="an endless file: must stop at the size cap")
    add("run_fifo", "traceback", A("run", "pipe.yaml", "-o", OUT), files={"pipe.yaml": FIFO},
        mention=("pipe.yaml",), timeout=30, fast=False, note="a named pipe nobody writes: not a regular file")
    add("run_symlink_loop", "regression", A("run", "loop.yaml", "-o", OUT), files={"loop.yaml": symlink("loop.yaml")},
        mention=("loop.yaml",))
    add("run_symlink_ok", "legit", A("run", "link.yaml", "-o", OUT),
        files={"real.yaml": HEAP, "link.yaml": symlink("real.yaml")}, expect="ok")
    add("run_bom_ok", "legit", A("run", "bom.yaml", "-o", OUT), files={"bom.yaml": b"\xef\xbb\xbf" + HEAP.encode()},
        expect="ok")
    add("run_crlf_ok", "legit", A("run", "crlf.yaml", "-o", OUT), files={"crlf.yaml": HEAP.replace("\n", "\r\n")},
        expect="ok")
    add("figures_config_not_utf8", "traceback", A("figures", "-o", OUT, "--configs", "cfg"),
        files={"cfg/fig1_22deg.yaml": LATIN1, "cfg/heap_fig3.yaml": HEAP_FIG3},
        mention=("fig1_22deg.yaml", ("UTF-8", "utf8")))
    add("figures_heap_config_binary", "traceback", A("figures", "-o", OUT, "--configs", "cfg"),
        files={"cfg/fig1_22deg.yaml": FIG1, "cfg/heap_fig3.yaml": BIN}, mention=("heap_fig3.yaml",))
    add("figures_heap_config_dir", "traceback", A("figures", "-o", OUT, "--configs", "cfg"),
        files={"cfg/fig1_22deg.yaml": FIG1, "cfg/heap_fig3.yaml/x": "a"}, mention=("heap_fig3.yaml",))
    add("figures_fig1_dir", "traceback", A("figures", "-o", OUT, "--configs", "cfg"),
        files={"cfg/fig1_x.yaml/y": "a", "cfg/heap_fig3.yaml": HEAP_FIG3}, mention=("fig1_x.yaml",))

    # -o at an existing file, below a file, uncreatable
    afile = {"afile.txt": "not a folder\n"}
    for cmd, argv, files in (
            ("run", A("run", "case.yaml"), {"case.yaml": HEAP}),
            ("run_incline", A("run", "case.yaml"), {"case.yaml": INCL}),
            ("figures", A("figures", "--configs", "cfg"), dict(CFG)),
            ("sweep", A("sweep", "sw.yaml"), {"sw.yaml": SWEEP_HEAP}),
            ("jacobian", A("jacobian", "case.yaml", "--dense-limit", "500"), {"case.yaml": INCL}),
            ("fit", A("fit", "fit.yaml"), {"fit.yaml": FIT})):
        add(f"{cmd}_o_is_file", "traceback", argv + ["-o", "afile.txt"], files=dict(files, **afile),
            mention=("afile.txt",))
        add(f"{cmd}_o_below_file", "traceback", argv + ["-o", "afile.txt/sub"], files=dict(files, **afile),
            mention=("afile.txt",))
    add("run_o_proc", "traceback", A("run", "case.yaml", "-o", "/proc/kinetic_bvp_corpus"),
        files={"case.yaml": HEAP}, mention=("/proc/kinetic_bvp_corpus",))
    add("run_o_name_too_long", "traceback", A("run", "case.yaml", "-o", "o" * 300), files={"case.yaml": HEAP},
        mention=("-o", "ooooooooo"))
    add("sweep_o_proc", "traceback", A("sweep", "sw.yaml", "-o", "/proc/kinetic_bvp_corpus"),
        files={"sw.yaml": SWEEP_HEAP}, mention=("/proc/kinetic_bvp_corpus",))

    # ---------------------------------------------------------------- bumpiness expressions
    for tag, expr in (("pi_over_0", "pi/0"), ("dot_pi", ".pi"), ("pi_slash", "pi/"), ("pow_pi", "2**pi"),
                      ("pi_over_00", "pi/00"), ("dotdot_pi", "..pi"), ("pi_over_dot", "pi/."),
                      ("pi_over_0p0", "pi/0.0"), ("double_div", "pi/3/2"), ("neg_pi", "-pi"),
                      ("pi_e", "pi/1e-9"), ("text", "quarter"), ("nan_text", "nan"), ("inf_text", "inf"),
                      ("one_dot_dot_pi", "1..2pi")):
        value = (expr, "3141592653") if tag == "pi_e" else expr       # pi/1e-9 = 3.14e9: the value may be shown
        add(f"run_bumpiness_{tag}", "traceback", A("run", "case.yaml", "-o", OUT, "--set", f"bumpiness={expr}"),
            files={"case.yaml": INCL}, mention=("bumpiness", value))
    add("run_bumpiness_pi_over_0_file", "traceback", A("run", "case.yaml", "-o", OUT),
        files={"case.yaml": INCL + "bumpiness: pi/0\n"}, mention=("bumpiness", "pi/0"))
    add("fit_bumpiness_bound_pi_over_0", "traceback", A("fit", "fit.yaml", "-o", OUT),
        files={"fit.yaml": FIT.replace("chain_constant: {bounds: [0.1, 2.0]}", "bumpiness: {bounds: [0.1, pi/0]}")},
        mention=("bumpiness", "pi/0"))
    add("fit_compare_dot_pi", "traceback", A("fit", "fit.yaml", "-o", OUT),
        files={"fit.yaml": FIT + "compare: {bumpiness: .pi}\n"}, mention=("bumpiness", ".pi"))
    add("fit_base_bumpiness_pi_slash", "traceback", A("fit", "fit.yaml", "-o", OUT),
        files={"fit.yaml": FIT.replace(FIT_BASE, FIT_BASE + "  bumpiness: pi/\n")}, mention=("bumpiness", "pi/"))
    add("sweep_vary_bumpiness_pi_over_0", "traceback", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": SWEEP_INCL + "  bumpiness: [pi/0]\n"}, mention=("bumpiness", "pi/0"))
    add("jacobian_bumpiness_dot_pi", "traceback", A("jacobian", "case.yaml", "-o", OUT, "--set", "bumpiness=.pi"),
        files={"case.yaml": INCL}, mention=("bumpiness", ".pi"))
    add("run_bumpiness_3pi_range", "regression", A("run", "case.yaml", "-o", OUT, "--set", "bumpiness=3pi"),
        files={"case.yaml": INCL}, mention=("bumpiness", ("3pi", "9.42")))
    add("run_bumpiness_pi_over_4_ok", "legit", A("run", "case.yaml", "-o", OUT, "--set", "bumpiness=pi/4"),
        files={"case.yaml": INCL}, expect="ok")

    # ---------------------------------------------------------------- YAML tags in free-text keys
    tags = (("set", "!!set {a, b}"), ("binary", "!!binary aGVsbG8="), ("timestamp", "!!timestamp 2001-12-14"),
            ("date", "2001-12-14"), ("omap", "!!omap [a: 1, b: 2]"), ("pairs", "!!pairs [a: 1]"),
            ("python_object", "!!python/object:os.system {}"), ("unknown_tag", "!foo bar"),
            ("list", "[a, b]"), ("mapping", "{a: 1}"), ("int", "5"), ("null", "null"))
    for tag, val in tags:
        add(f"run_description_{tag}", "traceback", A("run", "case.yaml", "-o", OUT),
            files={"case.yaml": HEAP + f"description: {val}\n"},
            mention=(("description", "line 5"),))        # the key, or where it is (a YAML error)
    for tag, val in tags[:3]:
        add(f"run_name_tag_{tag}", "traceback", A("run", "case.yaml", "-o", OUT),
            files={"case.yaml": HEAP_BODY + f"name: {val}\n"}, mention=("name",))
        add(f"run_incline_description_{tag}", "traceback", A("run", "case.yaml", "-o", OUT),
            files={"case.yaml": INCL + f"description: {val}\n"}, mention=("description",))
        add(f"fit_description_{tag}", "traceback", A("fit", "fit.yaml", "-o", OUT),
            files={"fit.yaml": FIT + f"description: {val}\n"}, mention=("description",))
        add(f"sweep_description_{tag}", "traceback", A("sweep", "sw.yaml", "-o", OUT),
            files={"sw.yaml": SWEEP_HEAP + f"description: {val}\n"}, mention=("description",))
    add("jacobian_description_binary", "traceback", A("jacobian", "case.yaml", "-o", OUT),
        files={"case.yaml": INCL + "description: !!binary aGVsbG8=\n"}, mention=("description",))
    add("sweep_base_description_set", "traceback", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": "base: {scene: heap, name: s, inclination_deg: 25, width_over_d: 100, "
                          "description: !!set {a}}\nvary: {width_over_d: [50]}\n"}, mention=("description",))

    # ---------------------------------------------------------------- non-finite free text, JSON files
    for tag, val in (("nan", ".nan"), ("inf", ".inf"), ("minus_inf", "-.inf"), ("NaN", ".NaN")):
        add(f"run_description_{tag}_set", "false_success",
            A("run", "case.yaml", "-o", OUT, "--set", f"description={val}"), files={"case.yaml": HEAP},
            mention=("description",))
    add("run_description_nan_set_incline", "false_success",
        A("run", "case.yaml", "-o", OUT, "--set", "description=.nan"), files={"case.yaml": INCL},
        mention=("description",))
    add("run_name_nan_set", "false_success", A("run", "case.yaml", "-o", OUT, "--set", "name=.nan"),
        files={"case.yaml": HEAP}, mention=("name",))
    add("jacobian_description_nan", "false_success",
        A("jacobian", "case.yaml", "-o", OUT, "--dense-limit", "500", "--set", "description=.nan"),
        files={"case.yaml": INCL}, mention=("description",))
    add("fit_description_nan", "false_success", A("fit", "fit.yaml", "-o", OUT, "--set", "description=.nan"),
        files={"fit.yaml": FIT}, mention=("description",))
    add("sweep_vary_description_nan", "false_success", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": SWEEP_HEAP + "  description: [.nan]\n"}, mention=("description",))
    add("figures_description_nan", "false_success",
        A("figures", "-o", OUT, "--configs", "cfg", "--set", "description=.nan"), files=CFG,
        mention=("description",))
    for tag, text, ment in (
            ("NaN", '{"scene": "heap", "name": "j", "inclination_deg": NaN, "width_over_d": 100}', "inclination_deg"),
            ("Infinity", '{"scene": "heap", "name": "j", "inclination_deg": 25, "width_over_d": Infinity}',
             "width_over_d"),
            ("1e999", '{"scene": "heap", "name": "j", "inclination_deg": 25, "width_over_d": 1e999}',
             "width_over_d"),
            ("neg_Infinity", '{"scene": "incline", "name": "j", "inclination_deg": 22, "holdup": -Infinity}',
             "holdup")):
        add(f"run_json_{tag}", "false_success", A("run", "case.json", "-o", OUT), files={"case.json": text},
            mention=(ment,))
    add("run_json_ok", "legit", A("run", "case.json", "-o", OUT),
        files={"case.json": '{"scene": "heap", "name": "j", "inclination_deg": 25, "width_over_d": 100}'},
        expect="ok")
    add("run_heap_invalid_json_nulls", "legit", A("run", "case.yaml", "-o", OUT, "--set", "inclination_deg=40"),
        files={"case.yaml": HEAP}, expect="fail", allow_refusal=True,
        note="above tan(theta_max): the heap summary must hold nulls, not NaN")
    add("run_incline_failed_json", "legit", A("run", "case.yaml", "-o", OUT, "--set", "numerics.defect_tol=1e-12",
                                              "--set", "numerics.max_refinements=0"),
        files={"case.yaml": INCL}, expect="fail", note="a failed solve: summary.json must be strict JSON")
    add("jacobian_failed_json", "legit", A("jacobian", "case.yaml", "-o", OUT, "--dense-limit", "500",
                                           "--set", "numerics.defect_tol=1e-12", "--set", "numerics.max_refinements=0"),
        files={"case.yaml": INCL}, expect="fail", note="a failed solve: jacobian.json must be strict JSON")
    add("run_nonutf8_description_argv", "traceback", A("run", "case.yaml", "-o", OUT, b"--set",
                                                        b"description=caf\xe9"),
        files={"case.yaml": HEAP}, mention=("description",), note="Latin-1 bytes in argv")
    add("run_nonutf8_name_argv", "writes_outside", A("run", "case.yaml", "-o", OUT, b"--set", b"name=\xff\xfe"),
        files={"case.yaml": HEAP}, mention=("name",))
    add("run_nonutf8_key_argv", "traceback", A("run", "case.yaml", "-o", OUT, b"--set", b"\xff=1"),
        files={"case.yaml": HEAP}, mention=(("key", "--set"),))
    add("run_nonutf8_case_path_argv", "traceback", A("run", b"caf\xe9.yaml", "-o", OUT),
        files={b"caf\xe9.yaml": HEAP_BODY}, expect="ok", allow_refusal=True,
        note="a Latin-1 file name: run (sanitised stem) or a clear refusal")

    # ---------------------------------------------------------------- resources: aliases, sweep size
    add("run_alias_bomb_description", "resource", A("run", "bomb.yaml", "-o", OUT),
        files={"bomb.yaml": HEAP + bomb_under("description")},
        mention=(("alias", "bomb.yaml"),), timeout=30, fast=False, note="the 1 KB classic in a free-text key")
    add("run_alias_bomb_incline_description", "resource", A("run", "bomb.yaml", "-o", OUT),
        files={"bomb.yaml": INCL + bomb_under("description")},
        mention=(("alias", "bomb.yaml"),), timeout=30, fast=False)
    add("run_alias_bomb_in_holdup", "resource", A("run", "bomb.yaml", "-o", OUT),
        files={"bomb.yaml": INCL.replace("holdup: 5\n", "") + bomb_under("holdup")},
        mention=(("alias", "bomb.yaml", "holdup"),), timeout=30, fast=False)
    add("run_alias_bomb_heap_list", "resource", A("run", "bomb.yaml", "-o", OUT),
        files={"bomb.yaml": "scene: heap\nname: h\nwidth_over_d: 100\nx0: &a [25,25,25,25,25,25,25,25,25]\n"
               "x1: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]\nx2: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]\n"
               "x3: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c]\nx4: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d]\n"
               "x5: &f [*e,*e,*e,*e,*e,*e,*e,*e,*e]\nx6: &g [*f,*f,*f,*f,*f,*f,*f,*f,*f]\n"
               "x7: &h [*g,*g,*g,*g,*g,*g,*g,*g,*g]\ninclination_deg: *h\n"},
        mention=(("alias", "bomb.yaml", "x0"),), timeout=30, fast=False)
    add("fit_alias_bomb", "resource", A("fit", "bomb.yaml", "-o", OUT),
        files={"bomb.yaml": FIT + bomb_under("description")},
        mention=(("alias", "bomb.yaml", "description"),), timeout=30, fast=False)
    add("sweep_alias_bomb", "resource", A("sweep", "bomb.yaml", "-o", OUT),
        files={"bomb.yaml": SWEEP_HEAP + bomb_under("description")},
        mention=(("alias", "bomb.yaml", "description"),), timeout=30, fast=False)
    add("sweep_alias_bomb_vary", "resource", A("sweep", "bomb.yaml", "-o", OUT),
        files={"bomb.yaml": "base: {scene: heap, name: s, inclination_deg: 25, width_over_d: 100}\n"
               "vary:\n" + bomb_under("description", "  ")},
        mention=(("alias", "bomb.yaml", "description"),), timeout=30, fast=False)
    add("run_aliases_101", "resource", A("run", "al.yaml", "-o", OUT), files={"al.yaml": aliases(101)},
        mention=(("alias",),), note="101 aliases of one scalar: over the documented limit of 100")
    add("run_aliases_99_ok", "legit", A("run", "al.yaml", "-o", OUT), files={"al.yaml": aliases(98)}, expect="ok",
        note="99 aliases: under the limit; 99 identical heap cases")
    add("run_anchor_merge_ok", "legit", A("run", "m.yaml", "-o", OUT),
        files={"m.yaml": "scene: heap\nname: h\ninclination_deg: &a 25\nwidth_over_d: 100\n"
               "description: plain text\n"}, expect="ok")
    add("run_recursive_alias_description", "resource", A("run", "rec.yaml", "-o", OUT),
        files={"rec.yaml": HEAP + "description: &r [*r]\n"}, mention=(("alias", "recursive", "rec.yaml"),),
        note="PyYAML builds a list that contains itself: the JSON writer meets a cycle")
    add("run_recursive_alias_holdup", "resource", A("run", "rec.yaml", "-o", OUT),
        files={"rec.yaml": INCL.replace("holdup: 5", "holdup: &r [5, *r]")},
        mention=(("alias", "recursive", "rec.yaml", "holdup"),))
    add("run_recursive_alias_model", "resource", A("run", "rec.yaml", "-o", OUT),
        files={"rec.yaml": INCL + "model: &m {chain_rule: max, branch_blend: *m}\n"},
        mention=(("alias", "recursive", "rec.yaml", "branch_blend"),))
    add("sweep_recursive_alias_vary", "resource", A("sweep", "rec.yaml", "-o", OUT),
        files={"rec.yaml": SWEEP_HEAP + "  description: [&r [*r]]\n"},
        mention=(("alias", "recursive", "rec.yaml", "description"),))
    add("fit_recursive_alias_description", "resource", A("fit", "rec.yaml", "-o", OUT),
        files={"rec.yaml": FIT + "description: &r {a: *r}\n"},
        mention=(("alias", "recursive", "rec.yaml", "description"),))
    add("run_undefined_alias", "regression", A("run", "al.yaml", "-o", OUT), files={"al.yaml": HEAP + "x: *nope\n"},
        mention=("al.yaml",))
    for tag, rng in (("step_1e-9", "{start: 20, stop: 30, step: 1.0e-9}"),
                     ("num_1e9", "{start: 20, stop: 30, num: 1000000000}"),
                     ("step_tiny_float", "{start: 0, stop: 1.0e300, step: 1}")):
        add(f"sweep_range_{tag}", "resource", A("sweep", "sw.yaml", "-o", OUT),
            files={"sw.yaml": "base: {scene: heap, name: s, inclination_deg: 25, width_over_d: 100}\n"
                   f"vary:\n  width_over_d: {rng}\n"},
            mention=(("max-cases", "max_cases", "cases"),), timeout=30, fast=False)
    add("sweep_grid_huge", "resource", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": "base: {scene: heap, name: s, inclination_deg: 25, width_over_d: 100}\nvary:\n"
               "  width_over_d: {start: 10, stop: 1000, num: 200}\n  sidewall_friction: {start: 0.1, stop: 0.5, num: 200}\n"
               "  yield_ratio: {start: 0.2, stop: 0.6, num: 200}\n"},
        mention=(("max-cases", "max_cases", "cases"),), timeout=30, fast=False, note="8 million cases")
    add("sweep_max_cases_flag", "resource", A("sweep", "sw.yaml", "-o", OUT, "--max-cases", "2"),
        files={"sw.yaml": SWEEP_HEAP.replace("[50, 100]", "[50, 100, 150]")}, mention=("max-cases", "3"))
    add("sweep_max_cases_ok", "legit", A("sweep", "sw.yaml", "-o", OUT, "--max-cases", "5"),
        files={"sw.yaml": SWEEP_HEAP}, expect="ok")
    add("sweep_max_cases_zero", "resource", A("sweep", "sw.yaml", "-o", OUT, "--max-cases", "0"),
        files={"sw.yaml": SWEEP_HEAP}, mention=("max-cases", "0"))
    add("sweep_max_cases_text", "regression", A("sweep", "sw.yaml", "-o", OUT, "--max-cases", "many"),
        files={"sw.yaml": SWEEP_HEAP}, mention=("max-cases", "many"))

    # ---------------------------------------------------------------- sweep spec defects
    sw_base = "base: {scene: heap, name: s, inclination_deg: 25, width_over_d: 100}\n"
    for tag, vary, ment in (
            ("start_text", "width_over_d: {start: a, stop: 100, step: 10}", ("width_over_d", "a")),
            ("stop_null", "width_over_d: {start: 10, stop: null, step: 10}", ("width_over_d", ("None", "null"))),
            ("step_text", "width_over_d: {start: 10, stop: 100, step: x}", ("width_over_d", "x")),
            ("start_nan", "width_over_d: {start: .nan, stop: 100, step: 10}", ("width_over_d", "nan")),
            ("stop_inf", "width_over_d: {start: 10, stop: .inf, step: 10}", ("width_over_d", "inf")),
            ("num_start_text", "width_over_d: {start: a, stop: 100, num: 3}", ("width_over_d", "a")),
            ("num_stop_list", "width_over_d: {start: 10, stop: [1], num: 3}", ("width_over_d",)),
            ("num_bool", "width_over_d: {start: 10, stop: 100, num: true}", ("width_over_d", ("True", "true"))),
            ("step_zero", "width_over_d: {start: 10, stop: 100, step: 0}", ("width_over_d", "0")),
            ("step_wrong_way", "width_over_d: {start: 100, stop: 10, step: 10}", ("width_over_d",)),
            ("num_zero", "width_over_d: {start: 10, stop: 100, num: 0}", ("width_over_d", "0")),
            ("num_float", "width_over_d: {start: 10, stop: 100, num: 2.5}", ("width_over_d", "2.5")),
            ("range_extra_key", "width_over_d: {start: 10, stop: 100, step: 10, num: 3}", ("width_over_d",)),
            ("range_missing_stop", "width_over_d: {start: 10, step: 10}", ("width_over_d",)),
            ("empty_list", "width_over_d: []", ("width_over_d",)),
            ("unknown_key", "width_ovr_d: [50]", ("width_ovr_d",)),
            ("dotted_into_scalar", "name.x: [1]", ("name",)),
            ("key_with_equals", "'width_over_d=3': [1]", ("width_over_d",)),
            ("empty_key", "'': [1]", (("''", '""', "empty"),)),
            ("value_out_of_range", "width_over_d: [-5]", ("width_over_d", "-5")),
            ("value_tag_set", "width_over_d: !!set {1, 2}", ("width_over_d",)),
            ("figure_key", "figure.dpi: [100]", ("figure",))):
        add(f"sweep_vary_{tag}", "traceback" if tag in ("start_text", "stop_null", "step_text", "start_nan", "stop_inf",
                                                          "num_start_text", "num_stop_list")
            else "regression", A("sweep", "sw.yaml", "-o", OUT), files={"sw.yaml": sw_base + "vary:\n  " + vary + "\n"},
            mention=ment)
    add("sweep_vary_list", "regression", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": sw_base + "vary: [width_over_d, 50]\n"}, mention=("vary",))
    add("sweep_vary_string", "regression", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": sw_base + "vary: width_over_d\n"}, mention=("vary",))
    add("sweep_zip_unequal", "regression", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": sw_base + "mode: zip\nvary:\n  width_over_d: [50, 100]\n  sidewall_friction: [0.2]\n"},
        mention=("zip",))
    add("sweep_mode_bad", "regression", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": SWEEP_HEAP + "mode: cartesian\n"}, mention=("mode", "cartesian"))
    add("sweep_mode_null", "regression", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": SWEEP_HEAP + "mode: null\n"}, mention=("mode",))
    add("sweep_unknown_top_key", "regression", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": SWEEP_HEAP + "bases: x\n"}, mention=("bases",))
    add("sweep_no_base", "regression", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": "vary: {width_over_d: [50]}\n"}, mention=("base",))
    add("sweep_base_missing_file", "regression", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": "base: nothere.yaml\nvary: {width_over_d: [50]}\n"}, mention=("nothere.yaml",))
    add("sweep_base_directory", "traceback", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": "base: basedir\nvary: {width_over_d: [50]}\n", "basedir/x": "a"}, mention=("basedir",))
    add("sweep_base_binary", "traceback", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": "base: b.yaml\nvary: {width_over_d: [50]}\n", "b.yaml": BIN},
        mention=("b.yaml", ("UTF-8", "utf8")))
    add("sweep_base_latin1", "traceback", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": "base: b.yaml\nvary: {width_over_d: [50]}\n", "b.yaml": LATIN1},
        mention=("b.yaml", ("UTF-8", "utf8")))
    add("sweep_base_huge", "resource", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": "base: b.yaml\nvary: {width_over_d: [50]}\n", "b.yaml": big_comment_file()},
        mention=("b.yaml",))
    add("sweep_base_list", "regression", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": "base: [1, 2]\nvary: {width_over_d: [50]}\n"}, mention=("base",))
    add("sweep_base_null", "regression", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": "base: null\nvary: {width_over_d: [50]}\n"}, mention=("base",))
    add("sweep_base_unknown_key", "silent_acceptance", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": "base: {scene: heap, name: s, inclination_deg: 25, width_over_d: 100, colour: red}\n"
               "vary: {width_over_d: [50]}\n"}, mention=("colour",))
    add("sweep_base_figure_key", "silent_acceptance", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": "base: {scene: heap, name: s, inclination_deg: 25, width_over_d: 100, figure: {dpi: 9}}\n"
               "vary: {width_over_d: [50]}\n"}, mention=("figure",))
    add("sweep_base_abs_missing", "regression", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": "base: @ABS@/missing.yaml\nvary: {width_over_d: [50]}\n"}, mention=("missing.yaml",))
    add("sweep_dask_missing", "regression", A("sweep", "sw.yaml", "-o", OUT, "--dask", "tcp://127.0.0.1:1"),
        files={"sw.yaml": SWEEP_HEAP}, mention=(("dask", "distributed"),))
    add("sweep_ok_heap", "legit", A("sweep", "sw.yaml", "-o", OUT), files={"sw.yaml": SWEEP_HEAP}, expect="ok")
    add("sweep_ok_incline", "legit", A("sweep", "sw.yaml", "-o", OUT), files={"sw.yaml": SWEEP_INCL}, expect="ok")
    add("sweep_ok_base_file", "legit", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": "base: b.yaml\nvary: {width_over_d: [50]}\n", "b.yaml": HEAP}, expect="ok")
    add("sweep_ok_zip", "legit", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": sw_base + "mode: zip\nvary:\n  width_over_d: [50, 100]\n  sidewall_friction: [0.2, 0.3]\n"},
        expect="ok")
    # workers
    for w in ("0", "-3"):
        add(f"sweep_workers_{w}", "silent_acceptance", A("sweep", "sw.yaml", "-o", OUT, "--workers", w),
            files={"sw.yaml": SWEEP_HEAP}, mention=("workers", w))
    for w in ("abc", "1.5", ""):
        add(f"sweep_workers_text_{w or 'empty'}", "regression", A("sweep", "sw.yaml", "-o", OUT, "--workers", w),
            files={"sw.yaml": SWEEP_HEAP}, mention=("workers",))
    add("sweep_workers_2_ok", "legit", A("sweep", "sw.yaml", "-o", OUT, "--workers", "2"),
        files={"sw.yaml": SWEEP_HEAP}, expect="ok")
    # two sweeps on one folder
    long_sweep = ("base: {scene: incline, name: s, inclination_deg: 22, holdup: 5}\n"
                  "vary:\n  holdup: {start: 3, stop: 20, step: 0.1}\n")
    add("sweep_two_on_one_folder", "shared_folder", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": long_sweep}, special="two_sweeps",
        mention=(("lock", "in use", "another", "already", "running"),), timeout=120, fast=False,
        note="a second sweep on the folder of a running one must be refused; the first must finish cleanly")

    # ---------------------------------------------------------------- duplicate keys
    add("run_dup_top", "silent_acceptance", A("run", "case.yaml", "-o", OUT),
        files={"case.yaml": HEAP + "inclination_deg: 26\n"}, mention=("inclination_deg", ("duplicate", "twice",
                                                                                          "more than once", "repeated")))
    add("run_dup_name", "silent_acceptance", A("run", "case.yaml", "-o", OUT),
        files={"case.yaml": HEAP + "name: other\n"}, mention=("name", ("duplicate", "twice", "more than once",
                                                                      "repeated")))
    add("run_dup_numerics", "silent_acceptance", A("run", "case.yaml", "-o", OUT),
        files={"case.yaml": INCL.replace("numerics: {time_limit_s: 20}", "numerics:\n  intervals: 50\n  intervals: 60\n"
                                         "  time_limit_s: 20")}, mention=("intervals", ("duplicate", "twice",
                                                                                       "more than once", "repeated")))
    add("run_dup_block", "silent_acceptance", A("run", "case.yaml", "-o", OUT),
        files={"case.yaml": INCL + "numerics: {intervals: 60}\n"}, mention=("numerics", ("duplicate", "twice",
                                                                                       "more than once", "repeated")))
    add("run_dup_flow_mapping", "silent_acceptance", A("run", "case.yaml", "-o", OUT),
        files={"case.yaml": INCL + "model: {chain_width: 0.02, chain_width: 0.03}\n"},
        mention=("chain_width", ("duplicate", "twice", "more than once", "repeated")))
    add("sweep_dup_vary", "silent_acceptance", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": SWEEP_HEAP + "  width_over_d: [60]\n"}, mention=("width_over_d", ("duplicate", "twice",
                                                                                         "more than once", "repeated")))
    add("sweep_dup_base", "silent_acceptance", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": SWEEP_HEAP + "base: {scene: heap, name: t, inclination_deg: 26, width_over_d: 100}\n"},
        mention=("base", ("duplicate", "twice", "more than once", "repeated")))
    add("fit_dup_free", "silent_acceptance", A("fit", "fit.yaml", "-o", OUT),
        files={"fit.yaml": FIT + "free: {chain_constant: {bounds: [0.2, 1.0]}}\n"},
        mention=("free", ("duplicate", "twice", "more than once", "repeated")))
    add("fit_dup_base_key", "silent_acceptance", A("fit", "fit.yaml", "-o", OUT),
        files={"fit.yaml": FIT.replace(FIT_BASE, FIT_BASE + "  restitution: 0.7\n")},
        mention=("restitution", ("duplicate", "twice", "more than once", "repeated")))
    add("fit_dup_point_key", "silent_acceptance", A("fit", "fit.yaml", "-o", OUT),
        files={"fit.yaml": FIT.replace("U: 0.9,", "U: 0.9, U: 0.8,")},
        mention=("U", ("duplicate", "twice", "more than once", "repeated")))
    add("jacobian_dup_key", "silent_acceptance", A("jacobian", "case.yaml", "-o", OUT, "--dense-limit", "500"),
        files={"case.yaml": INCL + "holdup: 6\n"}, mention=("holdup", ("duplicate", "twice", "more than once",
                                                                      "repeated")))
    add("figures_dup_key", "silent_acceptance", A("figures", "-o", OUT, "--configs", "cfg"),
        files={"cfg/fig1_22deg.yaml": FIG1 + "inclination_deg: 23\n", "cfg/heap_fig3.yaml": HEAP_FIG3},
        mention=("inclination_deg", ("duplicate", "twice", "more than once", "repeated")))

    # ---------------------------------------------------------------- booleans
    for tag, val in (("1", "1"), ("0", "0"), ("quoted_yes", '"yes"'), ("quoted_true", '"true"'), ("float", "1.0"),
                     ("null", "null"), ("list", "[true]")):
        add(f"run_transformed_{tag}", "silent_acceptance", A("run", "case.yaml", "-o", OUT),
            files={"case.yaml": INCL.replace("numerics: {time_limit_s: 20}",
                                             f"numerics: {{time_limit_s: 20, transformed: {val}}}")},
            mention=("transformed",))
    add("run_transformed_set_1", "silent_acceptance", A("run", "case.yaml", "-o", OUT, "--set", "numerics.transformed=1"),
        files={"case.yaml": INCL}, mention=("transformed", "1"))
    add("fit_transformed_1", "silent_acceptance", A("fit", "fit.yaml", "-o", OUT),
        files={"fit.yaml": FIT.replace(FIT_BASE, FIT_BASE + "  numerics: {transformed: 1}\n")},
        mention=("transformed", "1"))
    add("sweep_transformed_0", "silent_acceptance", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": SWEEP_INCL + "  numerics.transformed: [0]\n"}, mention=("transformed", "0"))
    add("run_transformed_false_ok", "legit", A("run", "case.yaml", "-o", OUT, "--set", "numerics.transformed=false"),
        files={"case.yaml": INCL}, expect="ok")

    # ---------------------------------------------------------------- cross-key constraints
    add("run_intervals_above_max", "silent_acceptance",
        A("run", "case.yaml", "-o", OUT, "--set", "numerics.intervals=1000", "--set", "numerics.max_intervals=4"),
        files={"case.yaml": INCL}, mention=("intervals", "max_intervals"))
    add("run_intervals_above_max_file", "silent_acceptance", A("run", "case.yaml", "-o", OUT),
        files={"case.yaml": INCL.replace("numerics: {time_limit_s: 20}",
                                         "numerics: {time_limit_s: 20, intervals: 100, max_intervals: 50}")},
        mention=("intervals", "max_intervals"))
    add("run_nu_switch_above_singular", "silent_acceptance",
        A("run", "case.yaml", "-o", OUT, "--set", "model.nu_switch=0.58", "--set", "model.nu_singular=0.55"),
        files={"case.yaml": INCL}, mention=("nu_switch", "nu_singular"))
    add("run_nu_switch_equal_singular", "silent_acceptance",
        A("run", "case.yaml", "-o", OUT, "--set", "model.nu_switch=0.55", "--set", "model.nu_singular=0.55"),
        files={"case.yaml": INCL}, mention=("nu_switch", "nu_singular"))
    add("fit_intervals_above_max", "silent_acceptance", A("fit", "fit.yaml", "-o", OUT),
        files={"fit.yaml": FIT.replace(FIT_BASE, FIT_BASE + "  numerics: {intervals: 1000, max_intervals: 4}\n")},
        mention=("intervals", "max_intervals"))
    add("sweep_nu_switch_above_singular", "silent_acceptance", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": SWEEP_INCL + "  model.nu_switch: [0.58]\n  model.nu_singular: [0.55]\n"},
        mention=("nu_switch", "nu_singular"))
    add("run_both_restitutions", "regression", A("run", "case.yaml", "-o", OUT, "--set", "normal_restitution=0.9",
                                                 "--set", "tangential_restitution=0.2", "--set", "restitution=0.6"),
        files={"case.yaml": INCL}, mention=("restitution",))

    # ---------------------------------------------------------------- unknown keys, figure:
    for tag, text, ment in (
            ("top", HEAP + "widht_over_d: 5\n", ("widht_over_d",)),
            ("figure_block", HEAP + "figure: {dpi: 100}\n", ("figure",)),
            ("figure_null", HEAP + "figure: null\n", ("figure",)),
            ("figure_incline", INCL + "figure: {colour: red}\n", ("figure",)),
            ("model", INCL + "model: {branch_widht: 0.01}\n", ("branch_widht",)),
            ("numerics", INCL.replace("time_limit_s: 20", "time_limit_s: 20, interval: 50"), ("interval",)),
            ("int_key", HEAP + "5: x\n", ("5",)), ("null_key", HEAP + "~: x\n", (("None", "null", "~"),)),
            ("bool_key", HEAP + "true: x\n", (("True", "true"),)), ("float_key", HEAP + "1.5: x\n", ("1.5",)),
            ("list_key", HEAP + "? [a, b]\n: x\n", ("key",)), ("heap_model", HEAP + "model: {}\n", ("model",)),
            ("heap_holdup", HEAP + "holdup: 5\n", ("holdup",)), ("scene_typo", HEAP.replace("heap", "Heap"), ("scene",)),
            ("scene_list", HEAP.replace("scene: heap", "scene: [heap]"), ("scene",)),
            ("scene_null", HEAP.replace("scene: heap", "scene: null"), ("scene",))):
        add(f"run_unknown_{tag}", "silent_acceptance" if tag.startswith("figure") else
            ("traceback" if tag in ("int_key", "null_key", "bool_key", "float_key") else "regression"),
            A("run", "case.yaml", "-o", OUT), files={"case.yaml": text}, mention=ment)
    add("run_unknown_figure_set", "silent_acceptance", A("run", "case.yaml", "-o", OUT, "--set", "figure.dpi=100"),
        files={"case.yaml": HEAP}, mention=("figure",))
    add("fit_unknown_top", "regression", A("fit", "fit.yaml", "-o", OUT), files={"fit.yaml": FIT + "fitt: {}\n"},
        mention=("fitt",))
    add("fit_base_figure", "silent_acceptance", A("fit", "fit.yaml", "-o", OUT),
        files={"fit.yaml": FIT.replace(FIT_BASE, FIT_BASE + "  figure: {dpi: 10}\n")}, mention=("figure",))
    add("fit_unknown_free", "regression", A("fit", "fit.yaml", "-o", OUT),
        files={"fit.yaml": FIT.replace("chain_constant: {bounds", "chain_constnt: {bounds")}, mention=("chain_constnt",))
    add("fit_unknown_point_key", "regression", A("fit", "fit.yaml", "-o", OUT),
        files={"fit.yaml": FIT.replace("U: 0.9,", "U: 0.9, Uu: 1,")}, mention=("Uu",))
    add("fit_int_top_key", "traceback", A("fit", "fit.yaml", "-o", OUT), files={"fit.yaml": FIT + "7: x\n"},
        mention=("7",))
    add("jacobian_unknown_key", "regression", A("jacobian", "case.yaml", "-o", OUT, "--set", "holdupp=3"),
        files={"case.yaml": INCL}, mention=("holdupp",))
    add("jacobian_heap_case", "regression", A("jacobian", "case.yaml", "-o", OUT), files={"case.yaml": HEAP},
        mention=(("heap", "incline", "scene"),))

    # ---------------------------------------------------------------- --set syntax
    for tag, item, ment in (("no_equals", "holdup", ("--set", "holdup")), ("numerics_scalar", "numerics=3", ("numerics",)),
                            ("into_number", "numerics.intervals.x=1", ("numerics.intervals",)),
                            ("empty_key", "=5", (("--set", "''", "empty"),)), ("double_dot", "numerics..intervals=3", ("numerics",)),
                            ("trailing_dot", "numerics.=3", ("numerics",)), ("empty_value", "holdup=", ("holdup",)),
                            ("into_name", "name.x=1", ("name",)), ("yaml_error", "holdup=[1, 2", ("holdup",)),
                            ("model_list", "model=[1, 2]", ("model",)), ("holdup_text", "holdup=five", ("holdup", "five")),
                            ("holdup_bool", "holdup=true", ("holdup", ("True", "true"))),
                            ("holdup_nan", "holdup=.nan", ("holdup", "nan")),
                            ("intervals_float", "numerics.intervals=50.5", ("intervals", "50.5")),
                            ("time_limit_zero", "numerics.time_limit_s=0", ("time_limit_s", "0"))):
        add(f"run_set_{tag}", "regression", A("run", "case.yaml", "-o", OUT, "--set", item),
            files={"case.yaml": INCL}, mention=ment)
    add("figures_set_unknown_key", "traceback", A("figures", "-o", OUT, "--configs", "cfg", "--set", "holdupp=3"),
        files=CFG, mention=("holdupp",))
    add("figures_set_no_equals", "traceback", A("figures", "-o", OUT, "--configs", "cfg", "--set", "holdup"),
        files=CFG, mention=("--set", "holdup"))
    add("figures_set_bad_value", "traceback", A("figures", "-o", OUT, "--configs", "cfg", "--set", "restitution=2"),
        files=CFG, mention=("restitution", "2"))
    add("figures_set_bumpiness", "traceback", A("figures", "-o", OUT, "--configs", "cfg", "--set", "bumpiness=pi/0"),
        files=CFG, mention=("bumpiness", "pi/0"))
    add("fit_set_no_equals", "regression", A("fit", "fit.yaml", "-o", OUT, "--set", "base"), files={"fit.yaml": FIT},
        mention=("--set", "base"))
    add("fit_set_into_scalar", "regression", A("fit", "fit.yaml", "-o", OUT, "--set", "name.x=1"),
        files={"fit.yaml": FIT}, mention=("name",))
    add("jacobian_set_numerics_scalar", "regression", A("jacobian", "case.yaml", "-o", OUT, "--set", "numerics=3"),
        files={"case.yaml": INCL}, mention=("numerics",))

    # ---------------------------------------------------------------- figures --configs
    add("figures_configs_missing", "traceback", A("figures", "-o", OUT, "--configs", "@ABS@/missing"),
        mention=("missing",), note="an absolute folder that does not exist")
    add("figures_configs_is_file", "traceback", A("figures", "-o", OUT, "--configs", "afile.txt"),
        files={"afile.txt": "x"}, mention=("afile.txt",))
    add("figures_configs_empty", "traceback", A("figures", "-o", OUT, "--configs", "emptycfg"),
        files={"emptycfg": DIR}, mention=("emptycfg",), note="no fig1_*.yaml: nothing to draw Fig. 1 from")
    add("figures_fig1_heap_scene", "traceback", A("figures", "-o", OUT, "--configs", "cfg"),
        files={"cfg/fig1_heap.yaml": HEAP, "cfg/heap_fig3.yaml": HEAP_FIG3},
        mention=("fig1_heap.yaml",), note="a Fig. 1 case file must be an incline case")
    add("figures_heap_unknown_key", "traceback", A("figures", "-o", OUT, "--configs", "cfg"),
        files={"cfg/fig1_22deg.yaml": FIG1, "cfg/heap_fig3.yaml": HEAP_FIG3 + "colour: red\n"},
        mention=("colour",))
    add("figures_ok_small", "legit", A("figures", "-o", OUT, "--configs", "cfg"), files=CFG, expect="ok",
        fast=False, note="one hold-up, Fig. 3 and rheology figure: ~7 s")

    # ---------------------------------------------------------------- fit file defects
    for tag, text, ment in (
            ("base_list", FIT.replace("base:\n" + FIT_BASE, "base: [1, 2]\n"), ("base",)),
            ("base_inclination", FIT.replace(FIT_BASE, FIT_BASE + "  inclination_deg: 20\n"), ("inclination_deg",)),
            ("base_unknown", FIT.replace(FIT_BASE, FIT_BASE + "  restitutoin: 0.6\n"), ("restitutoin",)),
            ("free_list", FIT.replace(FIT_FREE, "free: [chain_constant]\n"), ("free",)),
            ("free_empty", FIT.replace(FIT_FREE, "free: {}\n"), ("free",)),
            ("bounds_text", FIT.replace("[0.1, 2.0]", "[low, high]"), ("bounds", "low")),
            ("bounds_nan", FIT.replace("[0.1, 2.0]", "[.nan, 2.0]"), ("bounds", "nan")),
            ("bounds_scalar", FIT.replace("[0.1, 2.0]", "5"), ("bounds", "5")),
            ("bounds_reversed", FIT.replace("[0.1, 2.0]", "[2.0, 0.1]"), ("bounds",)),
            ("data_missing", FIT.replace(FIT_DATA, ""), ("data",)),
            ("data_list", FIT.replace(FIT_DATA, "data: [1, 2]\n"), ("data",)),
            ("points_int", FIT.replace(FIT_DATA, "data: {points: 5}\n"), ("points", "5")),
            ("points_string", FIT.replace(FIT_DATA, "data: {points: abc}\n"), ("points",)),
            ("points_mapping", FIT.replace(FIT_DATA, "data: {points: {a: 1}}\n"), ("points",)),
            ("point_missing_U", FIT.replace("U: 0.9, ", ""), ("U",)),
            ("point_U_nan", FIT.replace("U: 0.9", "U: .nan"), ("U", "nan")),
            ("point_sigma_zero", FIT.replace("U_sigma: 0.05", "U_sigma: 0"), ("U_sigma", "0")),
            ("point_incl_text", FIT.replace("inclination_deg: 22", "inclination_deg: steep"),
             ("inclination_deg", "steep")),
            ("point_holdup_list", FIT.replace("holdup: 5", "holdup: [5]"), ("holdup",)),
            ("point_dup_ids", FIT.replace(FIT_DATA, "data:\n  points:\n"
                                          "    - {id: a, inclination_deg: 22, holdup: 5, U: 0.9, U_sigma: 0.05}\n"
                                          "    - {id: a, inclination_deg: 22, holdup: 6, U: 1.0, U_sigma: 0.05}\n"),
             ("id",)),
            ("pouliquen_angle", FIT.replace(FIT_DATA, "data: {pouliquen: {inclination_deg: [40], H_over_d: [20]}}\n"),
             ("inclination_deg", "40")),
            ("pouliquen_null", FIT.replace(FIT_DATA, "data: {pouliquen: {inclination_deg: null, H_over_d: [20]}}\n"),
             ("inclination_deg",)),
            ("pouliquen_text_H", FIT.replace(FIT_DATA, "data: {pouliquen: {inclination_deg: [25], H_over_d: [deep]}}\n"),
             ("H_over_d", "deep")),
            ("option_float_int", FIT.replace("lm_max_iter: 5", "lm_max_iter: 1.5"), ("lm_max_iter", "1.5")),
            ("option_choice", FIT.replace("lm_max_iter: 5", "approach: newton"), ("approach", "newton")),
            ("option_ipopt_scalar", FIT.replace("lm_max_iter: 5", "ipopt: 5"), ("ipopt", "5")),
            ("compare_unknown", FIT + "compare: {colour: 1}\n", ("colour",)),
            ("compare_scalar", FIT + "compare: 5\n", ("compare", "5")),
            ("top_list", "- a\n", ("fit.yaml",))):
        add(f"fit_{tag}", "traceback" if tag in ("points_int", "points_mapping") else "regression",
            A("fit", "fit.yaml", "-o", OUT), files={"fit.yaml": text}, mention=ment)
    add("fit_ipopt_bogus_option", "legit", A("fit", "fit.yaml", "-o", OUT),
        files={"fit.yaml": FIT.replace("lm_max_iter: 5", "lm_max_iter: 0, ipopt: {no_such_option: 1}")},
        expect="fail", allow_refusal=True, fast=False, note="an IPOPT option IPOPT does not know: exit 1 or 2, no traceback")
    add("fit_ok", "legit", A("fit", "fit.yaml", "-o", OUT), files={"fit.yaml": FIT}, expect="ok", fast=False)
    add("fit_ok_set_bounds", "legit", A("fit", "fit.yaml", "-o", OUT, "--set", "free.chain_constant.bounds=[0.2,1.5]"),
        files={"fit.yaml": FIT}, expect="ok", fast=False)

    # ---------------------------------------------------------------- jacobian, dependencies
    add("jacobian_main_install", "dependency", A("jacobian", "@CONFIGS@/fig1_22deg.yaml", "--set", "holdup=5", "-o", OUT,
                                                 "--dense-limit", "500"),
        expect="ok", special="main_install", fast=False,
        note="the README's main install: test-only extras (scipy, ...) made unimportable")
    add("run_main_install", "dependency", A("run", "@CONFIGS@/heap_fig3.yaml", "-o", OUT), expect="ok",
        special="main_install", fast=False)
    add("fit_main_install", "dependency", A("fit", "fit.yaml", "-o", OUT), files={"fit.yaml": FIT}, expect="ok",
        special="main_install", fast=False)
    add("sweep_main_install", "dependency", A("sweep", "sw.yaml", "-o", OUT), files={"sw.yaml": SWEEP_INCL},
        expect="ok", special="main_install", fast=False)
    add("jacobian_ok", "legit", A("jacobian", "case.yaml", "-o", OUT, "--dense-limit", "500"),
        files={"case.yaml": INCL}, expect="ok", fast=False)
    add("jacobian_at_bad", "regression", A("jacobian", "case.yaml", "-o", OUT, "--at", "middle"),
        files={"case.yaml": INCL}, mention=("--at", "middle"))
    add("jacobian_dense_limit_text", "regression", A("jacobian", "case.yaml", "-o", OUT, "--dense-limit", "big"),
        files={"case.yaml": INCL}, mention=("--dense-limit", "big"))

    # ---------------------------------------------------------------- slow refusals
    for tag, sets in (("incl_89_9", ("inclination_deg=89.9",)), ("holdup_1e-300", ("holdup=1e-300",)),
                      ("incl_0_001", ("inclination_deg=0.001",)), ("holdup_1e-6", ("holdup=1e-6",)),
                      ("incl_60", ("inclination_deg=60",)), ("restitution_0_999", ("restitution=0.999999",))):
        argv = A("run", "case.yaml", "-o", OUT)
        for s in sets:
            argv += ["--set", s]
        add(f"run_slow_{tag}", "slow_refusal", argv, files={"case.yaml": INCL_BODY + "name: t\n"}, expect="fail",
            allow_refusal=True, timeout=30, fast=False,
            note="default numerics (time limit 120 s): must answer within 30 s")
    add("fit_slow_incl_89", "slow_refusal", A("fit", "fit.yaml", "-o", OUT),
        files={"fit.yaml": FIT.replace("inclination_deg: 22", "inclination_deg: 89")}, expect="fail",
        allow_refusal=True, timeout=30, fast=False)
    add("sweep_slow_incl_89_9", "slow_refusal", A("sweep", "sw.yaml", "-o", OUT),
        files={"sw.yaml": "base: {scene: incline, name: s, inclination_deg: 89.9, holdup: 5}\nvary: {holdup: [5, 10]}\n"},
        expect="fail", allow_refusal=True, timeout=30, fast=False)
    add("run_heap_incl_89_9", "slow_refusal", A("run", "case.yaml", "-o", OUT, "--set", "inclination_deg=89.9"),
        files={"case.yaml": HEAP}, expect="fail", allow_refusal=True)

    # ---------------------------------------------------------------- usage
    add("cli_no_args", "regression", A(), mention=(("command", "run", "required"),))
    add("cli_unknown_command", "regression", A("solve"), mention=("solve",))
    add("run_missing_o", "regression", A("run", "case.yaml"), files={"case.yaml": HEAP}, mention=(("-o", "--output"),))
    add("run_unknown_option", "regression", A("run", "case.yaml", "-o", OUT, "--sett", "x=1"),
        files={"case.yaml": HEAP}, mention=("--sett",))
    add("cli_help_ok", "legit", A("--help"), expect="ok")
    add("cli_debug_flag_ok", "legit", A("--debug", "run", "case.yaml", "-o", OUT), files={"case.yaml": HEAP},
        expect="ok", note="the top-level --debug flag of the contract")
    add("run_heap_ok", "legit", A("run", "case.yaml", "-o", OUT), files={"case.yaml": HEAP}, expect="ok")
    add("run_incline_ok", "legit", A("run", "case.yaml", "-o", OUT), files={"case.yaml": INCL}, expect="ok")
    add("run_shipped_heap_ok", "legit", A("run", "@CONFIGS@/heap_fig3.yaml", "-o", OUT), expect="ok")
    add("run_o_existing_dir_ok", "legit", A("run", "case.yaml", "-o", OUT), files={"case.yaml": HEAP, OUT: DIR},
        expect="ok")
    return E


ENTRIES: list[Entry] = _entries()


def _check_unique():
    seen = Counter(e.id for e in ENTRIES)
    dup = [k for k, n in seen.items() if n > 1]
    if dup:
        raise RuntimeError(f"duplicate corpus ids: {dup}")


_check_unique()


# ---------------------------------------------------------------------------
# Sandbox
# ---------------------------------------------------------------------------
def _sub(x, ctx):
    if isinstance(x, bytes):
        for k, v in ctx.items():
            x = x.replace(k.encode(), os.fsencode(v))
        return x
    if isinstance(x, str):
        for k, v in ctx.items():
            x = x.replace(k, v)
    return x


def prepare(entry: Entry, root: Path) -> dict:
    """Build the entry's folder: ROOT/work (the sandbox, cwd) with its files, ROOT/abs (absolute targets)."""
    root = Path(root)
    work, absd = root / "work", root / "abs"
    work.mkdir(parents=True, exist_ok=True)
    absd.mkdir(exist_ok=True)
    ctx = {"@SB@": str(work), "@ABS@": str(absd), "@CONFIGS@": str(CONFIGS)}
    for rel, content in entry.files.items():
        p = Path(os.fsdecode(rel)) if isinstance(rel, bytes) else Path(rel)
        path = work / p
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, _Marker):
            if content.kind == "dir":
                path.mkdir(parents=True, exist_ok=True)
            elif content.kind == "fifo":
                os.mkfifo(path)
            elif content.kind == "symlink":
                os.symlink(content.arg, path)
            elif content.kind == "chmod":
                _write(path, content.arg, ctx)
                os.chmod(path, content.mode)
            continue
        _write(path, content, ctx)
    argv = [_sub(a, ctx) for a in entry.argv]
    return {"root": root, "work": work, "abs": absd, "argv": argv, "ctx": ctx}


def _write(path, content, ctx):
    if callable(content):
        content = content()
    if isinstance(content, str):
        content = _sub(content, ctx).encode("utf-8")
    else:
        content = _sub(content, ctx)
    with open(path, "wb") as fh:
        fh.write(content)


def snapshot(root: Path) -> dict:
    """{relative path: (kind, size, mtime_ns)} of everything under root (no symlink following)."""
    out = {}
    root = Path(root)
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            try:
                st = os.lstat(p)
            except OSError:
                continue
            rel = p.relative_to(root)
            kind = "dir" if stat.S_ISDIR(st.st_mode) else "file"
            out[rel] = (kind, 0 if kind == "dir" else st.st_size, 0 if kind == "dir" else st.st_mtime_ns)
    return out


def outside_changes(before: dict, after: dict, root: Path, outdirs) -> list[str]:
    """Paths created or changed under root that are not inside one of ``outdirs`` (absolute)."""
    root = Path(root)
    outs = []
    for o in outdirs:
        if o is None:
            continue
        try:
            outs.append(Path(os.path.abspath(o)).relative_to(root))
        except ValueError:
            pass

    def inside(rel):
        return any(rel == o or o in rel.parents for o in outs)

    changed = []
    for rel, meta in after.items():
        if inside(rel):
            continue
        old = before.get(rel)
        if old is None or (meta[0] == "file" and old != meta):
            changed.append(str(rel))
    return sorted(changed)


def _reject_constant(c):
    raise ValueError(f"non-standard JSON constant {c}")


def json_problems(outdir) -> list[str]:
    """*.json files under outdir that are not strict JSON, or claim convergence with null numbers."""
    probs = []
    try:
        if outdir is None or not Path(outdir).is_dir():
            return probs
    except OSError:                      # e.g. a name too long for the file system
        return probs
    for p in sorted(Path(outdir).rglob("*.json")):
        try:
            data = json.loads(p.read_bytes().decode("utf-8"), parse_constant=_reject_constant)
        except (ValueError, UnicodeDecodeError, OSError) as err:
            probs.append(f"{p.relative_to(outdir)}: {type(err).__name__}: {str(err)[:80]}")
            continue
        if isinstance(data, dict) and data.get("converged") is True:
            nulls = [k for k in ("H_over_d", "U_over_sqrt_gd", "flow_rate") if k in data and data[k] is None]
            if nulls:
                probs.append(f"{p.relative_to(outdir)}: converged with null {', '.join(nulls)}")
    return probs


# ---------------------------------------------------------------------------
# Classification
# ---------------------------------------------------------------------------
ERROR_LINE = re.compile(r"^(?:kinetic-bvp(?: [\w-]+)?: )?error: ")
INTERNAL = re.compile(r"^error: internal error.*$|^.*rerun with --debug.*$", re.M)


@dataclass
class Result:
    id: str
    command: str
    issue_class: str
    expect: str
    result: str
    reason: str
    exit_code: object = None
    elapsed_s: float = 0.0
    outside: list = field(default_factory=list)
    json_problems: list = field(default_factory=list)
    error_line: str = ""
    stderr_tail: str = ""
    argv: str = ""


def _usage_line(line: str, in_usage: bool) -> bool:
    return line.startswith("usage:") or (in_usage and line[:1].isspace())


def error_message_problem(stderr: str, mention) -> tuple[str, str]:
    """('', line) if stderr holds one clear error line naming everything in ``mention``; else (why, line)."""
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    errs = [ln for ln in lines if ERROR_LINE.match(ln)]
    other, in_usage = [], False
    for ln in lines:
        in_usage = _usage_line(ln, in_usage)
        if not in_usage and not ERROR_LINE.match(ln):
            other.append(ln)
    if not errs:
        return "no stderr line starting with 'error:'", (lines[-1] if lines else "")
    if len(errs) > 1:
        return f"{len(errs)} 'error:' lines", errs[0]
    line = errs[0]
    if other:
        return f"{len(other)} other stderr line(s) besides the error line: {other[0][:80]!r}", line
    if len(line) > 1000:
        return f"error line of {len(line)} characters", line[:200]
    low = line.lower()
    for m in mention:
        alts = (m,) if isinstance(m, str) else tuple(m)
        if not any(a.lower() in low for a in alts):
            return "message does not name " + " / ".join(repr(a) for a in alts), line
    return "", line


def classify(entry: Entry, rc, stdout: str, stderr: str, timed_out: bool, outside: list, jprobs: list) -> tuple:
    """(result class, reason, error line)."""
    text = (stdout or "") + "\n" + (stderr or "")
    if timed_out:
        return "hang", "no answer before the timeout", ""
    if outside:
        return "writes_outside", "wrote outside -o: " + ", ".join(outside[:3]) + (" ..." if len(outside) > 3 else ""), ""
    if "Traceback (most recent call last)" in text:
        last = [ln for ln in (stderr or stdout).splitlines() if ln.strip()]
        return "traceback", (last[-1][:200] if last else "traceback"), ""
    m = INTERNAL.search(stderr or "")
    if m:
        return "internal_error", m.group(0)[:200], m.group(0)
    if rc not in (0, 1, 2):
        return "traceback", f"exit code {rc} (killed or crashed)", ""
    if rc in (0, 1) and jprobs:
        return "false_success", f"exit {rc} with invalid output: " + "; ".join(jprobs[:2]), ""
    if rc == 2:
        why, line = error_message_problem(stderr or "", entry.mention if entry.expect == "error" else ())
        if entry.expect == "error" or entry.allow_refusal:
            if why:
                return "unclear_error", why + (f": {line[:160]!r}" if line else ""), line
            return "clear_error", "", line
        return "wrong_refusal", "a legitimate input refused: " + (line[:200] or why), line
    if entry.expect == "error":
        last = [ln for ln in ((stderr or "") + "\n" + (stdout or "")).splitlines() if ln.strip()]
        return "silent_acceptance", f"exit {rc}: accepted" + (f" ({last[0][:120]})" if last else ""), ""
    return "ok", f"exit {rc}", ""


# ---------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------
_SHARED = {}


def _shared_dir() -> Path:
    """A folder shared by the runs of this process (matplotlib cache, the main-install blocker),
    outside every sandbox; removed at exit."""
    if "dir" not in _SHARED:
        import atexit
        _SHARED["dir"] = Path(tempfile.mkdtemp(prefix="kbvp_corpus_shared_"))
        atexit.register(_rmtree, _SHARED["dir"])
    return _SHARED["dir"]


def _optional_only_packages(source: Path | None) -> list[str]:
    """Import names of packages that only the optional (test) extras of pyproject.toml install."""
    import tomllib
    py = (source / "pyproject.toml") if source is not None and (source / "pyproject.toml").exists() \
        else ROOT / "pyproject.toml"
    data = tomllib.loads(py.read_text())
    proj = data.get("project", {})

    def names(reqs):
        return {re.split(r"[<>=!~\[; ]", r.strip(), maxsplit=1)[0].lower().replace("-", "_") for r in reqs}
    main = names(proj.get("dependencies", []))
    extra = set()
    for reqs in proj.get("optional-dependencies", {}).values():
        extra |= names(reqs)
    extra |= {"hypothesis"}            # the fuzz test's dependency: not a runtime one
    return sorted(extra - main)


def _blocker_dir(source) -> Path:
    d = _shared_dir() / "main_install_blocker"
    if not d.exists():
        for mod in _optional_only_packages(source):
            (d / mod).mkdir(parents=True)
            (d / mod / "__init__.py").write_text(
                f"raise ModuleNotFoundError(\"No module named '{mod}' (corpus: not installed by the README's main "
                f"install)\", name='{mod}')\n")
    return d


def _env(entry: Entry, source) -> dict:
    env = dict(os.environ)
    env["MPLCONFIGDIR"] = str(_shared_dir() / "mpl")
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    env.pop("PYTHONSTARTUP", None)
    paths = []
    if entry.special == "main_install":
        paths.append(str(_blocker_dir(source)))
    if source is not None:
        paths.append(str(source))
    if paths:
        env["PYTHONPATH"] = os.pathsep.join(paths + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return env


def _limits(mem_mb):
    def f():
        if mem_mb:
            import resource
            b = int(mem_mb) * 1024 * 1024
            resource.setrlimit(resource.RLIMIT_AS, (b, b))
    return f


def _popen(argv, cwd, env, mem_mb):
    return subprocess.Popen([sys.executable, "-m", "kinetic_bvp.cli", *argv], cwd=cwd, env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True, preexec_fn=_limits(mem_mb))


def _communicate(proc, timeout):
    try:
        out, err = proc.communicate(timeout=timeout)
        return proc.returncode, out, err, False
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)        # the process group of this entry only
        out, err = proc.communicate()
        return None, out, err, True


def _dec(b: bytes) -> str:
    return b.decode("utf-8", "backslashreplace") if isinstance(b, bytes) else (b or "")


def _is_root() -> bool:
    return hasattr(os, "geteuid") and os.geteuid() == 0


def run_entry(entry: Entry, base_dir=None, timeout: float = 60.0, mem_mb: int = 4096, source=None,
              keep: bool = False, inprocess: bool = False) -> Result:
    """Run one entry in a fresh sandbox (a subprocess unless ``inprocess``) and classify it."""
    argv_text = clean(" ".join(os.fsdecode(a) if isinstance(a, bytes) else a for a in entry.argv))
    res = Result(entry.id, entry.command, entry.cls, entry.expect, "", "", argv=argv_text)
    if entry.skip_if_root and _is_root():
        res.result, res.reason = "skipped", "running as root: file permissions do not stop reads"
        return res
    tmp = Path(tempfile.mkdtemp(prefix=f"kbvp_{entry.id[:40]}_", dir=base_dir))
    try:
        ctx = prepare(entry, tmp)
        work = ctx["work"]
        out_rel = entry.output
        outdir = (work / _sub(out_rel, ctx["ctx"])) if out_rel is not None else None
        before = snapshot(tmp)
        t = min(timeout, entry.timeout) if entry.timeout else timeout
        t0 = time.perf_counter()
        if inprocess:
            rc, out, err, timed_out = run_inprocess(ctx["argv"], work)
        elif entry.special == "two_sweeps":
            rc, out, err, timed_out, extra = _two_sweeps(entry, ctx, outdir, t, mem_mb, source)
        else:
            proc = _popen(ctx["argv"], work, _env(entry, source), mem_mb)
            rc, out, err, timed_out = _communicate(proc, t)
            out, err = _dec(out), _dec(err)
        res.elapsed_s = time.perf_counter() - t0
        res.exit_code = rc
        after = snapshot(tmp)
        res.outside = outside_changes(before, after, tmp, [outdir])
        res.json_problems = json_problems(outdir)
        if entry.special == "two_sweeps" and not timed_out:
            res.result, res.reason, res.error_line = _classify_two(entry, rc, out, err, extra, res)
        else:
            res.result, res.reason, res.error_line = classify(entry, rc, out, err, timed_out, res.outside,
                                                              res.json_problems)
        res.stderr_tail = (err or "")[-400:]
    except Exception as exc:  # noqa: BLE001 - a harness problem is reported on the entry, not raised
        res.result, res.reason = "traceback", f"harness: {type(exc).__name__}: {exc}"
        res.stderr_tail = traceback.format_exc()[-400:]
    finally:
        if not keep:
            _rmtree(tmp)
    return res


def _rmtree(p):
    def onerror(func, path, exc):
        with contextlib.suppress(OSError):
            os.chmod(path, 0o700)
            func(path)
    shutil.rmtree(p, onerror=onerror)


def _two_sweeps(entry, ctx, outdir, timeout, mem_mb, source):
    """Start sweep A, wait until it has written into -o, run sweep B on the same folder, wait for A."""
    env = _env(entry, source)
    work = ctx["work"]
    a = _popen(ctx["argv"], work, env, mem_mb)
    t0 = time.time()
    while time.time() - t0 < 30 and a.poll() is None:
        if outdir.is_dir() and any(outdir.iterdir()):
            break
        time.sleep(0.05)
    time.sleep(0.3)
    a_done_early = a.poll() is not None
    b = _popen(ctx["argv"], work, env, mem_mb)
    rc_b, out_b, err_b, to_b = _communicate(b, timeout)
    rc_a, out_a, err_a, to_a = _communicate(a, max(1.0, timeout - (time.time() - t0)))
    extra = {"rc_a": rc_a, "out_a": _dec(out_a), "err_a": _dec(err_a), "timed_out_a": to_a,
             "a_done_early": a_done_early}
    return rc_b, _dec(out_b), _dec(err_b), to_b or to_a, extra


def _classify_two(entry, rc_b, out_b, err_b, extra, res):
    if res.outside:
        return "writes_outside", "wrote outside -o: " + ", ".join(res.outside[:3]), ""
    text_a = extra["out_a"] + extra["err_a"]
    if "Traceback (most recent call last)" in text_a or extra["rc_a"] not in (0, 1):
        last = [ln for ln in extra["err_a"].splitlines() if ln.strip()]
        return "traceback", f"the first sweep ended with exit {extra['rc_a']}: " + (last[-1][:160] if last else ""), ""
    if extra["a_done_early"]:
        return "skipped", "the first sweep ended before the second started (machine too fast?)", ""
    cls, why, line = classify(entry, rc_b, out_b, err_b, False, [], res.json_problems)
    if cls == "silent_acceptance":
        why = f"the second sweep ran too (exit {rc_b}) while the first was running"
    return cls, why, line


def run_inprocess(argv, work):
    """``kinetic_bvp.cli.main(argv)`` in this process with cwd = work; (rc, stdout, stderr, False).

    stdout is strict UTF-8 and stderr backslashreplace, as a real process's streams; an exception
    escaping main is reported as a traceback on stderr (rc None)."""
    from kinetic_bvp.cli import main
    argv = [os.fsdecode(a) if isinstance(a, bytes) else a for a in argv]
    ob, eb = _io.BytesIO(), _io.BytesIO()
    o = _io.TextIOWrapper(ob, encoding="utf-8", errors="strict", write_through=True)
    e = _io.TextIOWrapper(eb, encoding="utf-8", errors="backslashreplace", write_through=True)
    cwd = os.getcwd()
    rc = None
    os.chdir(work)
    try:
        with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
            try:
                rc = main(argv)
            except SystemExit as ex:
                rc = ex.code if isinstance(ex.code, int) else (0 if ex.code is None else 1)
                if not isinstance(ex.code, (int, type(None))):
                    print(ex.code, file=sys.stderr)
            except BaseException:  # noqa: BLE001
                rc = None
                e.write(traceback.format_exc())
    finally:
        os.chdir(cwd)
    return rc, ob.getvalue().decode("utf-8", "replace"), eb.getvalue().decode("utf-8", "replace"), False


# ---------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------
CSV_COLUMNS = ("id", "command", "issue_class", "expect", "result", "reason", "exit_code", "elapsed_s",
               "outside", "json_problems", "error_line", "stderr_tail", "argv")


def table(results: list[Result]) -> str:
    cols = [c for c in RESULT_CLASSES if any(r.result == c for r in results)]
    cmds = [c for c in ("cli",) + SUBCOMMANDS if any(r.command == c for r in results)]
    head = f"{'':10s}" + "".join(f"{c:>{len(c) + 2}s}" for c in cols) + "   total"
    lines = [head]
    for cmd in cmds + ["all"]:
        rs = [r for r in results if cmd == "all" or r.command == cmd]
        cnt = Counter(r.result for r in rs)
        lines.append(f"{cmd:10s}" + "".join(f"{cnt.get(c, 0):>{len(c) + 2}d}" for c in cols) + f"{len(rs):>8d}")
    return "\n".join(lines)


def clean(text) -> str:
    """Text safe to print or write as UTF-8 (lone surrogates from argv bytes backslash-escaped)."""
    return str(text).encode("utf-8", "backslashreplace").decode("utf-8")


def write_csv(path: Path, results: list[Result]):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8", errors="backslashreplace") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for r in results:
            w.writerow([r.id, r.command, r.issue_class, r.expect, r.result, r.reason, r.exit_code,
                        f"{r.elapsed_s:.2f}", "; ".join(r.outside), "; ".join(r.json_problems), r.error_line[:300],
                        r.stderr_tail.replace("\n", "\\n"), r.argv])


def select(pattern: str | None) -> list[Entry]:
    if not pattern:
        return list(ENTRIES)
    pats = [p.strip() for p in pattern.split(",") if p.strip()]
    return [e for e in ENTRIES if any(fnmatch.fnmatchcase(e.id, p) or p in e.id for p in pats)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", help="folder for results.csv (and kept sandboxes with --keep)")
    ap.add_argument("--only", help="run only entries whose id matches (glob or substring; comma-separated)")
    ap.add_argument("--jobs", type=int, default=2, help="entries run in parallel (default 2)")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per entry (default 60; some entries "
                                                                  "have a shorter budget of their own)")
    ap.add_argument("--mem-mb", type=int, default=4096, help="address-space cap per run, MB (0: none)")
    ap.add_argument("--source", help="import kinetic_bvp from this folder (prepended to PYTHONPATH)")
    ap.add_argument("--keep", action="store_true", help="keep every entry's sandbox under OUTPUT/sandboxes")
    ap.add_argument("--list", action="store_true", help="list the entries and exit")
    args = ap.parse_args(argv)
    entries = select(args.only)
    if args.list:
        for e in entries:
            print(f"{e.id:45s} {e.command:9s} {e.cls:18s} {e.expect:6s} {e.note}")
        print(f"{len(entries)} entries")
        return 0
    if not args.output:
        ap.error("-o/--output is required (except with --list)")
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    base = None
    if args.keep:
        base = out / "sandboxes"
        base.mkdir(exist_ok=True)
    source = Path(args.source).resolve() if args.source else None
    t0 = time.perf_counter()
    done = [0]

    def one(e):
        r = run_entry(e, base_dir=base, timeout=args.timeout, mem_mb=args.mem_mb, source=source, keep=args.keep)
        done[0] += 1
        print(clean(f"[{done[0]}/{len(entries)}] {e.id}: {r.result} ({r.elapsed_s:.1f} s)"
                    + (f" - {r.reason[:120]}" if r.result not in ("ok", "clear_error") else "")), flush=True)
        return r

    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as ex:
        results = list(ex.map(one, entries))
    write_csv(out / "results.csv", results)
    print()
    print(table(results))
    defects = [r for r in results if r.result in DEFECTS]
    print(f"\n{len(results)} entries in {time.perf_counter() - t0:.0f} s; {len(defects)} not clear_error/ok/skipped; "
          f"CSV: {out / 'results.csv'}")
    return 1 if defects else 0


if __name__ == "__main__":
    sys.exit(main())
