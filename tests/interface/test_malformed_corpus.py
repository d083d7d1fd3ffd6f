"""Regression tests from the corpus of malformed inputs (issue 12, ``scripts/malformed_inputs.py``).

* Every fast entry expected to be refused is run in-process (``kinetic_bvp.cli.main``, cwd in a
  fresh sandbox) and must be a ``clear_error``: exit 2, no traceback, one ``error:`` line naming the
  key or file and the value, nothing written outside ``-o``.
* The entries that used to hang or exhaust memory (alias bombs, endless or huge inputs, a sweep
  of 10^9 cases) run as subprocesses with a 20 s budget and a memory cap: each must be refused
  clearly, in time.
* Hopeless but valid cases (inclination 89.9 deg, hold-up 1e-300) answer within 30 s.
* A few cheap legitimate inputs must still work (``ok``), so the refusals are not too eager.

``KBVP_CORPUS_SUBPROCESS=1`` runs the fast subset as subprocesses too (slower, closest to a user).
"""
from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("malformed_inputs", ROOT / "scripts" / "malformed_inputs.py")
corpus = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = corpus          # the importlib recipe: dataclasses look their module up there
_spec.loader.exec_module(corpus)

SUBPROCESS = os.environ.get("KBVP_CORPUS_SUBPROCESS") == "1"
NEEDS_SUBPROCESS = ("main_install", "two_sweeps")

FAST_ERRORS = [e for e in corpus.ENTRIES if e.expect == "error" and e.fast and e.special is None]
BOUNDED = [e for e in corpus.ENTRIES if e.expect == "error" and not e.fast and e.special is None]
LEGIT = [e for e in corpus.ENTRIES if e.expect in ("ok", "fail") and e.fast and e.special is None
         and not e.allow_refusal]


def _check(entry, result, want):
    if result.result == "skipped":
        pytest.skip(result.reason)
    assert result.result == want, (
        f"{entry.id} ({entry.cls}): {result.result}: {result.reason}\n  argv: {result.argv}\n"
        f"  stderr: {result.stderr_tail[-300:]!r}")


def test_corpus_is_large_and_covers_every_subcommand():
    assert len(corpus.ENTRIES) >= 170
    assert {e.command for e in corpus.ENTRIES} >= {"run", "figures", "sweep", "jacobian", "fit"}
    assert len(FAST_ERRORS) >= 150


@pytest.mark.parametrize("entry", FAST_ERRORS, ids=lambda e: e.id)
def test_fast_malformed_input_is_a_clear_error(entry, tmp_path):
    res = corpus.run_entry(entry, base_dir=tmp_path, timeout=30, inprocess=not SUBPROCESS)
    _check(entry, res, "clear_error")


@pytest.mark.parametrize("entry", BOUNDED, ids=lambda e: e.id)
def test_resource_bomb_is_refused_in_time(entry, tmp_path):
    res = corpus.run_entry(entry, base_dir=tmp_path, timeout=20, mem_mb=3072)
    _check(entry, res, "clear_error")


@pytest.mark.parametrize("entry", LEGIT, ids=lambda e: e.id)
def test_cheap_legitimate_input_still_works(entry, tmp_path):
    res = corpus.run_entry(entry, base_dir=tmp_path, timeout=60, inprocess=not SUBPROCESS)
    _check(entry, res, "ok")


# a representative few (each may take ~10 s to be judged hopeless): the corpus script runs them all
HOPELESS = [e for e in corpus.ENTRIES if e.id in ("run_slow_incl_89_9", "run_slow_holdup_1e-300", "fit_slow_incl_89")]


@pytest.mark.slow
@pytest.mark.parametrize("entry", HOPELESS, ids=lambda e: e.id)
def test_hopeless_case_answers_in_seconds(entry, tmp_path):
    """Physically valid but hopeless cases (89.9 deg, hold-up 1e-300, ...): exit 1 with a summary that
    says why, or a clear exit 2, within the entry's budget (30 s), never a traceback."""
    res = corpus.run_entry(entry, base_dir=tmp_path, timeout=entry.timeout or 30)
    if res.result == "skipped":
        pytest.skip(res.reason)
    assert res.result in ("ok", "clear_error"), f"{entry.id}: {res.result}: {res.reason}"


SPECIAL = [e for e in corpus.ENTRIES if e.special in NEEDS_SUBPROCESS]


@pytest.mark.slow
@pytest.mark.parametrize("entry", SPECIAL, ids=lambda e: e.id)
def test_main_install_and_shared_folder(entry, tmp_path):
    """Subcommands on the README's main install (test extras unimportable) work; a second sweep on
    the folder of a running one is refused clearly and the first finishes cleanly."""
    res = corpus.run_entry(entry, base_dir=tmp_path, timeout=entry.timeout or 90)
    _check(entry, res, "clear_error" if entry.expect == "error" else "ok")
