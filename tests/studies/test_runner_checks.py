"""runner.py: the order of a chain's solves, solver sharing, the files of a case, run_file's count and lines.

Written against the survivors of scripts/mutation_test.py (docs/mutation.md).  What is expected comes
from the docstrings of runner.py, the README ("summary.json ... written last", profile.csv's columns)
and docs/heap.md; no number here is a copy of the code's own output:

* the order of solves inside a chain, its warm starts and the cross-chain start are the docstring of
  :func:`solve_incline_cases`, checked with a stand-in solver that records every call;
* solver sharing is the module docstring ("cases that share model options and numerics share one
  InclineSolver") and the docstring of :func:`solver_for`;
* the heap depth is eq. (50), H = W (tan theta - alpha) / mu_w, with the values of heap_fig3.yaml;
* the PNG size is figsize x dpi of figures.profile_figure (12 x 3.6 in at 90 dpi).
"""
from __future__ import annotations

import copy
import json
import math
import struct
from pathlib import Path
from types import SimpleNamespace

import pytest

from kinetic_bvp.io import config as cfg
from kinetic_bvp.scenes.incline import diagnosis
from kinetic_bvp.studies import envelope, runner
from kinetic_bvp.scenes.heap import theory as heap
from kinetic_bvp.io import files as kio
from kinetic_bvp.physics import rheology as rh
from kinetic_bvp.scenes.incline.solution import PROFILE_COLUMNS, Solution
from kinetic_bvp.scenes.incline.solver import InclineSolver

ROOT = Path(__file__).resolve().parents[2]
F22 = ROOT / "configs" / "fig1_22deg.yaml"
HEAP = ROOT / "configs" / "heap_fig3.yaml"


def strict_json(path):
    def refuse(const):
        raise ValueError(f"{path}: non-standard JSON constant {const}")
    return json.loads(Path(path).read_text(), parse_constant=refuse)


def png_size(path):
    """(width, height) from the IHDR chunk: bytes 16-24 of a PNG."""
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def cases_of(*overrides):
    return cfg.load_cases(F22, list(overrides))


# ---------------------------------------------------------------------------
# A stand-in solver that records the calls of solve_incline_cases
# ---------------------------------------------------------------------------
class Recorder:
    def __init__(self):
        self.calls = []          # dicts: key (inclination, holdup), warm (key or None), cold, solver
        self.plan = {}           # key -> "fail" | "raise"; default: converge
        self.made = []


@pytest.fixture
def rec(monkeypatch):
    r = Recorder()

    class FakeSolver:
        def __init__(self, options=None, numerics=None):
            self.options, self.numerics = options, numerics
            r.made.append(self)

        def solve(self, theta, warm=None, cold_fallback=True):
            key = (round(math.degrees(theta[0]), 9), float(theta[1]))
            r.calls.append(dict(key=key, warm=None if warm is None else warm.key, cold=cold_fallback, solver=self))
            what = r.plan.get(key)
            if what == "raise":
                raise RuntimeError("planted crash")
            return SimpleNamespace(key=key, converged=what != "fail")

    monkeypatch.setattr(runner, "InclineSolver", FakeSolver)
    return r


def order(rec):
    return [(c["key"][1], c["warm"] and c["warm"][1], c["cold"]) for c in rec.calls]


def test_a_chain_starts_nearest_hold_up_10_and_goes_up_then_down(rec):
    # docstring: the case nearest start_holdup (10) is solved first, cold; then upward and downward,
    # each warm-started from the last converged neighbour (so no cold fallback)
    cases = cases_of("holdup=[20, 2, 40, 10, 5]")
    seen = []
    out = runner.solve_incline_cases(cases, progress=lambda c, s: seen.append((c["holdup"], s.key[1])))
    assert order(rec) == [(10, None, True), (20, 10, False), (40, 20, False), (5, 10, False), (2, 5, False)]
    # the results are in the order of the cases given, each the solution of its own case
    assert [s.key[1] for s in out] == [c["holdup"] for c in cases]
    # progress is called once per case, with that case and its solution, in the order of solving
    assert seen == [(h, h) for h in (10, 20, 40, 5, 2)]


@pytest.mark.parametrize("holdups, start, first", [("[3, 9, 12]", None, 9.0), ("[3, 9, 12]", 3.0, 3.0),
                                                   ("[1, 4, 30]", None, 4.0)])
def test_the_first_case_is_the_one_nearest_start_holdup(rec, holdups, start, first):
    # 9 is nearer 10 than 12 is; with start_holdup = 3 the 3 goes first; 4 is nearer 10 than 1 or 30
    kw = {} if start is None else {"start_holdup": start}
    runner.solve_incline_cases(cases_of(f"holdup={holdups}"), **kw)
    assert rec.calls[0]["key"][1] == first and rec.calls[0]["warm"] is None and rec.calls[0]["cold"] is True


def test_after_a_failed_case_the_chain_goes_on_from_the_last_converged_one(rec):
    rec.plan = {(22.0, 12.0): "fail", (22.0, 8.0): "fail"}
    cases = cases_of("holdup=[6, 8, 10, 12, 14]")
    out = runner.solve_incline_cases(cases)
    assert order(rec) == [(10, None, True), (12, 10, False), (14, 10, False), (8, 10, False), (6, 10, False)]
    assert [s.converged for s in out] == [True, False, True, False, True]   # reported as such


def test_when_the_cold_start_fails_the_next_case_is_a_cold_start_and_leads_the_chain(rec):
    rec.plan = {(22.0, 10.0): "fail"}
    runner.solve_incline_cases(cases_of("holdup=[8, 10, 12]"))
    # 12 has no converged neighbour: cold (with the fallback); 8 continues from 12, the chain's start
    assert order(rec) == [(10, None, True), (12, None, True), (8, 12, False)]


def test_a_crash_in_one_case_is_a_solver_error_and_the_others_go_on(rec, monkeypatch):
    monkeypatch.delenv("KINETIC_BVP_DEBUG", raising=False)
    rec.plan = {(22.0, 12.0): "raise"}
    cases = cases_of("holdup=[10, 12, 14]")
    out = runner.solve_incline_cases(cases)
    assert isinstance(out[1], Solution) and out[1].outcome == "solver_error" and not out[1].converged
    assert out[1].message == "internal error: RuntimeError: planted crash (rerun with --debug for the traceback)"
    assert out[1].holdup == 12.0 and out[0].converged and out[2].converged
    assert order(rec)[-1] == (14, 10, False)


def _reordered(case):
    """The same case with every dict's keys in reverse order (another file may list them so)."""
    c = {k: case[k] for k in reversed(list(case))}
    for block in ("model", "numerics"):
        c[block] = {k: case[block][k] for k in reversed(list(case[block]))}
    return c


def test_chains_of_one_material_start_from_the_chain_at_the_next_lower_inclination(rec):
    # the 25-deg cases come first in the list, with another key order: the 22-deg chain is still
    # solved first (lower inclination), and the 25-deg chain's first case continues from its start
    c25 = [_reordered(c) for c in cases_of("inclination_deg=25", "holdup=[10, 20]")]
    c22 = cases_of("holdup=[20, 5, 10]")
    c22[0] = _reordered(c22[0])          # the same chain whatever the key order (not its lowest case)
    out = runner.solve_incline_cases(c25 + c22)
    assert [(c["key"], c["warm"], c["cold"]) for c in rec.calls] == [
        ((22.0, 10.0), None, True), ((22.0, 20.0), (22.0, 10.0), False), ((22.0, 5.0), (22.0, 10.0), False),
        ((25.0, 10.0), (22.0, 10.0), True), ((25.0, 20.0), (25.0, 10.0), False)]
    assert [s.key for s in out] == [(25.0, 10.0), (25.0, 20.0), (22.0, 20.0), (22.0, 5.0), (22.0, 10.0)]
    # one model and numerics: one solver for every case (module docstring)
    assert len(rec.made) == 1 and all(c["solver"] is rec.made[0] for c in rec.calls)


def test_a_single_case_chain_and_another_material_start_cold(rec):
    # restitution is another material: its chain does not continue from the 22-deg chain of e = 0.6
    cases = cases_of("inclination_deg=25", "restitution=0.7", "holdup=7") + cases_of("holdup=7")
    runner.solve_incline_cases(cases)
    assert [(c["key"], c["warm"], c["cold"]) for c in rec.calls] == [((22.0, 7.0), None, True),
                                                                   ((25.0, 7.0), None, True)]


def test_a_given_cache_is_filled_and_reused(rec):
    cache = {}
    runner.solve_incline_cases(cases_of("holdup=[3, 4]"), cache=cache)
    assert len(cache) == 1 and len(rec.made) == 1
    runner.solve_incline_cases(cases_of("inclination_deg=25", "holdup=5"), cache=cache)
    assert len(rec.made) == 1 and rec.calls[-1]["solver"] is rec.made[0]
    runner.solve_incline_cases(cases_of("numerics.intervals=60", "holdup=5"), cache=cache)
    assert len(rec.made) == 2 and len(cache) == 2


# ---------------------------------------------------------------------------
# solver_for
# ---------------------------------------------------------------------------
def test_solver_for_shares_one_solver_per_model_and_numerics():
    a, = cases_of("holdup=3")
    b, = cases_of("holdup=7", "inclination_deg=25")
    c, = cases_of("holdup=3", "numerics.intervals=60")
    cache = {}
    s = runner.solver_for(a, cache)
    assert isinstance(s, InclineSolver) and s.numerics.intervals == 50
    assert runner.solver_for(b, cache) is s
    assert runner.solver_for(_reordered(a), cache) is s       # the same content in another key order
    sc = runner.solver_for(c, cache)
    assert sc is not s and sc.numerics.intervals == 60 and len(cache) == 2
    # without a cache every call builds its own
    assert runner.solver_for(a) is not runner.solver_for(a)


# ---------------------------------------------------------------------------
# internal_error_text
# ---------------------------------------------------------------------------
def test_internal_error_text_prints_the_traceback_only_with_debug(monkeypatch, capsys):
    try:
        raise KeyError("k")
    except KeyError as e:
        err = e
    monkeypatch.setenv("KINETIC_BVP_DEBUG", "0")
    assert runner.internal_error_text(err) == ("internal error: KeyError: 'k' (rerun with --debug for the "
                                               "traceback)")
    assert capsys.readouterr().err == ""
    monkeypatch.setenv("KINETIC_BVP_DEBUG", "1")
    assert runner.internal_error_text(err) == "internal error: KeyError: 'k'"
    printed = capsys.readouterr().err
    assert printed.startswith("Traceback (most recent call last)") and "KeyError: 'k'" in printed


# ---------------------------------------------------------------------------
# write_incline_result and _diagnosis, on one real solution (0.3 s)
# ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def solved():
    case, = cases_of("holdup=3")
    sol = runner.solver_for(case).solve(cfg.theta_of(case))
    assert sol.converged
    return case, sol


def test_a_converged_case_writes_profile_png_and_summary_last(solved, tmp_path, monkeypatch):
    case, sol = solved
    seen = {}
    orig = kio.atomic_write_json

    def spy(path, obj):           # README: summary.json is written last
        seen[Path(path).name] = sorted(p.name for p in Path(path).parent.iterdir())
        orig(path, obj)
    monkeypatch.setattr(kio, "atomic_write_json", spy)
    d = runner.write_incline_result(case, sol, tmp_path)
    assert d == (tmp_path / "fig1_22deg" / "holdup_3").resolve()
    assert seen == {"summary.json": ["profile.csv", "profiles.png"]}
    lines = (d / "profile.csv").read_text().splitlines()
    assert tuple(lines[0].split(",")) == PROFILE_COLUMNS
    assert len(lines) == 1 + len(sol.profiles["y_over_d"])
    first = [float(x) for x in lines[1].split(",")]
    assert first == [float(sol.profiles[k][0]) for k in PROFILE_COLUMNS]
    assert png_size(d / "profiles.png") == (12 * 90, round(3.6 * 90))     # figures.profile_figure
    s = strict_json(d / "summary.json")
    assert s["converged"] is True and s["case"] == case and s["H_over_d"] == pytest.approx(sol.H, rel=1e-15)
    assert s["diagnosis"]["label"] == "dense"        # computed when no extra gives one
    # a rerun into the same folder overwrites it
    runner.write_incline_result(case, sol, tmp_path, plot=False)
    assert strict_json(d / "summary.json")["converged"] is True


def test_no_plot_a_given_folder_and_extra_entries(solved, tmp_path):
    case, sol = solved
    planted = {"label": "planted", "flags": []}
    d = runner.write_incline_result(case, sol, tmp_path, plot=False, folder=tmp_path / "here",
                                    extra={"sweep": {"hash": "abc"}, "diagnosis": planted})
    assert d == tmp_path / "here" and sorted(p.name for p in d.iterdir()) == ["profile.csv", "summary.json"]
    assert not (tmp_path / "fig1_22deg").exists()
    s = strict_json(d / "summary.json")
    assert s["sweep"] == {"hash": "abc"} and s["diagnosis"] == planted       # extra's diagnosis is kept


def test_a_failed_case_leaves_no_profile_even_a_stale_one(solved, tmp_path):
    case, sol = solved
    bad = copy.copy(sol)                       # a solution that has a mesh but failed verification
    bad.converged, bad.outcome, bad.message = False, "not_verified", "planted"
    d = tmp_path / "fig1_22deg" / "holdup_3"
    d.mkdir(parents=True)
    (d / "profile.csv").write_text("stale\n")
    (d / "profiles.png").write_bytes(b"stale")
    runner.write_incline_result(case, bad, tmp_path)
    assert sorted(p.name for p in d.iterdir()) == ["summary.json"]
    s = strict_json(d / "summary.json")
    assert s["converged"] is False and s["outcome"] == "not_verified" and s["diagnosis"]["label"] == "not_verified"
    # a failure without a mesh, into a fresh folder
    fail = Solution.failure(cfg.theta_of(case), None, "no_start", "planted", 0.0)
    d2 = runner.write_incline_result(case, fail, tmp_path / "new")
    assert sorted(p.name for p in d2.iterdir()) == ["summary.json"]


def test_diagnosis_of_a_converged_case_and_what_eq26_expects(solved):
    case, sol = solved
    d = runner._diagnosis(sol)
    assert d["label"] == "dense" and d["flags"] == ["dense"] and d["reason"]
    # eq. (26) at S/p = tan(22 deg) for e = 0.6, c = 0.5 (rheology.solid_fraction_core)
    assert d["nu_core_eq26"] == pytest.approx(float(rh.solid_fraction_core(0.6, 0.5, math.tan(math.radians(22)))),
                                              rel=1e-12)
    assert d["dense_core_max_inclination_deg"] == pytest.approx(envelope.dense_core_max_inclination_deg(0.6, 0.5),
                                                                rel=1e-12)
    assert d["expected"].startswith("a dense core is possible")
    # a failure before any solver exists still gets the expectation (default model options)
    nos = runner._diagnosis(Solution.failure(cfg.theta_of(case), None, "no_start", "x", 0.0))
    assert nos["label"] == "no_start" and nos["expected"].startswith("a dense core is possible")
    assert nos["nu_core_eq26"] == pytest.approx(d["nu_core_eq26"], rel=1e-12)


def test_a_diagnosis_that_raises_does_not_lose_the_rest(solved, monkeypatch):
    case, sol = solved

    def boom(*a, **k):
        raise ZeroDivisionError("planted")
    monkeypatch.setattr(diagnosis, "classify", boom)
    d = runner._diagnosis(sol)
    assert d["label"] is None and d["reason"] == "no diagnosis: ZeroDivisionError: planted"
    assert d["expected"].startswith("a dense core is possible")
    monkeypatch.undo()
    monkeypatch.setattr(diagnosis, "expectation", boom)
    d = runner._diagnosis(sol)
    assert d["label"] == "dense" and d["expected"] == "no expectation: ZeroDivisionError: planted"
    assert d["nu_core_eq26"] is None


# ---------------------------------------------------------------------------
# run_heap_case and run_file
# ---------------------------------------------------------------------------
def test_run_heap_case_converged_and_no_flow():
    ok, = cfg.load_cases(HEAP, ["inclination_deg=25"])
    res = runner.run_heap_case(ok)
    # eq. (50) with heap_fig3.yaml's W = 100, alpha = 0.40, mu_w = 0.25
    assert res["converged"] is True and res["outcome"] == "converged" and res["case"] == ok
    assert res["H_over_d"] == pytest.approx(100 * (math.tan(math.radians(25)) - 0.40) / 0.25, rel=1e-12)
    assert all(type(v) is float for v in res.values() if isinstance(v, float))    # plain floats for JSON
    low, = cfg.load_cases(HEAP, ["inclination_deg=20"])
    res = runner.run_heap_case(low)
    assert res["converged"] is False and res["outcome"] == "no_flow" and res["case"] == low
    # the depth, velocity and flow rate the theory does not give are None (strict JSON), never NaN;
    # the inputs stay numbers
    for k in ("H_over_d", "U_over_sqrt_gd_cos", "flow_rate", "flow_rate_exact_G"):
        assert res[k] is None, k
    assert res["tan_theta"] == pytest.approx(math.tan(math.radians(20)), rel=1e-12)


def test_run_file_heap_counts_failures_writes_summaries_and_echoes(tmp_path):
    lines = []
    n = runner.run_file(HEAP, tmp_path, ["inclination_deg=[20, 25]"], echo=lines.append)
    assert n == 1
    ok = strict_json(tmp_path / "heap_fig3" / "inclination_deg_25" / "summary.json")
    assert ok["converged"] is True
    low = strict_json(tmp_path / "heap_fig3" / "inclination_deg_20" / "summary.json")
    assert low["outcome"] == "no_flow" and low["H_over_d"] is None
    assert lines == [f"heap_fig3/inclination_deg_20: no_flow: {low['message']}",
                     f"heap_fig3/inclination_deg_25: converged: H/d = {ok['H_over_d']}, q = {ok['flow_rate']}"]
    assert runner.run_file(HEAP, tmp_path / "b", ["inclination_deg=[24, 25]"], echo=lambda s: None) == 0
    assert runner.run_file(HEAP, tmp_path / "c", ["inclination_deg=25"], echo=lambda s: None) == 0


def _plant_failure(monkeypatch, holdup, message="planted failure of this case"):
    orig = InclineSolver.solve

    def solve(self, theta, warm=None, cold_fallback=True):
        if float(theta[1]) == holdup:
            return Solution.failure(theta, self, "no_start", message, 0.0)
        return orig(self, theta, warm=warm, cold_fallback=cold_fallback)
    monkeypatch.setattr(InclineSolver, "solve", solve)


def _plant_reason(monkeypatch, reason):
    orig = envelope.classify

    def classify(sol, *a, **k):
        d = orig(sol, *a, **k)
        return d if sol.converged else SimpleNamespace(label=d.label, flags=d.flags, reason=reason(sol))
    monkeypatch.setattr(diagnosis, "classify", classify)


def test_run_file_incline_counts_failures_and_says_why(tmp_path, monkeypatch):
    _plant_failure(monkeypatch, 4.0)
    _plant_reason(monkeypatch, lambda sol: "a reason of its own")
    lines = []
    n = runner.run_file(F22, tmp_path, ["holdup=[3, 4]"], echo=lines.append, plots=True, sensitivities=True)
    assert n == 1
    ok = strict_json(tmp_path / "fig1_22deg" / "holdup_3" / "summary.json")
    assert ok["converged"] and ok["sensitivities"]["available"] is True      # dH, dU, dq (issue 7)
    assert ok["diagnosis"]["label"] == "dense" and (tmp_path / "fig1_22deg" / "holdup_3" / "profiles.png").exists()
    assert (tmp_path / "fig1_22deg" / "overview.png").exists()             # the converged case's overview
    bad = strict_json(tmp_path / "fig1_22deg" / "holdup_4" / "summary.json")
    assert bad["outcome"] == "no_start" and "sensitivities" not in bad and bad["diagnosis"]["label"] == "no_start"
    fail, conv = lines               # 4 is nearer hold-up 10, so it is solved (and reported) first
    # a dense case carries no label; the failure says why on a second line
    assert conv.startswith("fig1_22deg/holdup_3: converged: H/d = ") and conv.endswith(" s)")
    assert fail == "fig1_22deg/holdup_4: no_start: planted failure of this case\n    why: a reason of its own"


def test_a_reason_that_repeats_the_message_is_replaced_by_the_expectation(tmp_path, monkeypatch):
    _plant_failure(monkeypatch, 3.0)
    _plant_reason(monkeypatch, lambda sol: f"as said: {sol.message}")
    lines = []
    assert runner.run_file(F22, tmp_path, ["holdup=3"], echo=lines.append) == 1
    exp = strict_json(tmp_path / "fig1_22deg" / "holdup_3" / "summary.json")["diagnosis"]["expected"]
    assert exp and lines == [f"fig1_22deg/holdup_3: no_start: planted failure of this case\n    why: expected: {exp}"]
    # no reason at all: no second line
    _plant_reason(monkeypatch, lambda sol: "")
    lines.clear()
    runner.run_file(F22, tmp_path, ["holdup=3"], echo=lines.append)
    assert lines == ["fig1_22deg/holdup_3: no_start: planted failure of this case"]


def test_a_sensitivity_that_raises_is_reported_and_the_case_kept(tmp_path, monkeypatch):
    from kinetic_bvp.scenes.incline import sensitivity

    def boom(sol, case):
        raise ArithmeticError("planted")
    monkeypatch.setattr(sensitivity, "sensitivities", boom)
    assert runner.run_file(F22, tmp_path, ["holdup=3"], echo=lambda s: None, sensitivities=True) == 0
    s = strict_json(tmp_path / "fig1_22deg" / "holdup_3" / "summary.json")
    assert s["converged"] is True and s["sensitivities"] == {"available": False, "message": "ArithmeticError: planted"}


def test_a_converged_case_written_without_plot_removes_a_stale_plot(tmp_path):
    # the README: profiles.png is written only with --plots; one from an earlier run must not stay
    # beside the new profile.csv
    from kinetic_bvp import solve_case
    sol = solve_case(F22, holdup=3)
    case = cfg.load_cases(F22, ["holdup=3"])[0]
    d = tmp_path / "case"
    d.mkdir()
    (d / "profiles.png").write_bytes(b"stale")
    runner.write_incline_result(case, sol, tmp_path, plot=False, folder=d)
    assert (d / "profile.csv").exists() and not (d / "profiles.png").exists()
