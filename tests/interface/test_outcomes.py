"""Every outcome produced on purpose (issue 17, item 4): message, exit code, files left behind.

Outcomes, by where they are set:

* incline (solver.py, solution.py, runner.py): converged, not_verified, solver_failed, no_start
  (beyond the dense-core bound, below a monolayer, no start converged), time_limit (cold start,
  continuation, refinement), continuation_failed (diagnosis label ``fold``), solver_error; the
  labels of envelope.classify for failures (``fold``, ``continuation_failed``, ``invalid``) and
  two converged labels (``dense``, ``chain_reaches_depth``).
* heap (heap.py, runner.run_heap_case): converged, no_flow, beyond_dense_limit, invalid_input,
  quadrature_unconverged, solver_error.
* sweep (sweep.py): ``error`` (an exception in a case, and a task that crashed), with resume and
  --retry-failed.
* fit (fit.py): converged, at_bound, fit_failed, not_identifiable, not_stationary, no_start (also
  through a point's ``depth_not_matched``), not_verified.

Exit codes (cli.py): 0 every case solved, 1 a case failed, 2 bad input.  A failed incline case
leaves summary.json (strict JSON) and no profile.csv / profiles.png.

Where no input produces an outcome cheaply and deterministically, the one function that decides
it is monkeypatched, and the test says so: ``solver_failed`` (not reachable through
InclineSolver.solve, see test_solver_failed_through_the_cli), the time limit inside refinement
(the deadline is moved, not waited for), solver_error, quadrature_unconverged, the fit's
not_verified and depth_not_matched.  ``hard_timeout`` (envelope.IsolatedRunner, worker processes)
is produced in tests/studies/test_envelope.py.
"""
import concurrent.futures as cf
import csv
import json
import math
import time
import types
from pathlib import Path

import numpy as np
import pytest
import yaml

from kinetic_bvp.studies import envelope, fit, runner, sweep
from kinetic_bvp.scenes.heap import theory as heap
from kinetic_bvp.scenes.incline import problem as inc
from kinetic_bvp.scenes.incline.solution import PROFILE_COLUMNS, Solution
from kinetic_bvp.scenes.incline.solver import InclineSolver, Numerics

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"
F22, F25, F28, HEAP = (str(CONFIGS / f) for f in ("fig1_22deg.yaml", "fig1_25deg.yaml", "fig1_28deg.yaml",
                                                   "heap_fig3.yaml"))


def strict_json(path):
    """json.loads that refuses NaN / Infinity (the files must be strict JSON)."""
    def refuse(const):
        raise ValueError(f"{path}: non-standard JSON constant {const}")
    return json.loads(Path(path).read_text(), parse_constant=refuse)


def failed_case(folder, outcome, *parts, label=None):
    """The files a failed incline case leaves: a strict-JSON summary.json naming the outcome, no profile."""
    s = strict_json(folder / "summary.json")
    assert s["outcome"] == outcome and s["converged"] is False, (s["outcome"], s["message"])
    for p in parts:
        assert p in s["message"], (p, s["message"])
    assert not (folder / "profile.csv").exists() and not (folder / "profiles.png").exists()
    assert s["H_over_d"] is None or math.isfinite(s["H_over_d"])
    assert s["diagnosis"]["label"] == (label or outcome)
    return s


# ---------------------------------------------------------------------------
# Incline scene through `kinetic-bvp run`
# ---------------------------------------------------------------------------
def test_converged_cases_leave_profiles_and_labels(cli, tmp_path):
    rc, out, err = cli("run", F22, "--set", "holdup=[3,0.4]", "--set", "numerics.method=newton", "-o", tmp_path,
                       "--plots")
    assert rc == 0 and "failed" not in err, err
    assert (tmp_path / "fig1_22deg" / "overview.png").stat().st_size > 10000
    # hold-up 0.4: H/d < 1 while L/d >= 1 by the chain rule "max" (L = max(d, L_20)), so the chain
    # length reaches the depth whatever the solution
    for cid, label in (("holdup_3", "dense"), ("holdup_0.4", "chain_reaches_depth")):
        d = tmp_path / "fig1_22deg" / cid
        s = strict_json(d / "summary.json")
        assert (s["H_over_d"] < 1.0) is (label == "chain_reaches_depth")
        assert s["outcome"] == "converged" and s["converged"] is True
        assert s["message"].startswith("converged and verified")
        assert s["diagnosis"]["label"] == label
        rows = list(csv.reader(open(d / "profile.csv")))
        assert tuple(rows[0]) == PROFILE_COLUMNS and len(rows) > 100
        assert (d / "profiles.png").stat().st_size > 10000
    assert "fig1_22deg/holdup_0.4: converged" in out and "[chain_reaches_depth]" in out


def test_not_verified_by_input(cli, tmp_path):
    # a defect limit (10 x 1e-9) that 10 intervals of degree 3 cannot meet, and no room to refine;
    # a stale profile of an earlier run is removed beside the failed summary
    d = tmp_path / "fig1_22deg" / "holdup_10"
    d.mkdir(parents=True)
    (d / "profile.csv").write_text("stale\n")
    rc, out, err = cli("run", F22, "--set", "holdup=10", "--set", "numerics.intervals=10",
                       "--set", "numerics.max_intervals=10", "--set", "numerics.defect_tol=1e-9", "-o", tmp_path)
    assert rc == 1 and "1 case(s) failed" in err
    s = failed_case(d, "not_verified", "converged but the solution failed verification", "defect = ", "> 1e-08",
                    "(re-solved with every interval halved: not past numerics.max_intervals = 10)")
    assert "defect" in s["checks"] and s["checks"]["defect"] > 1e-8
    assert "fig1_22deg/holdup_10: not_verified:" in out


def test_solver_failed_through_the_cli(cli, tmp_path, monkeypatch):
    # Not reachable by input: InclineSolver._attempt is always handed the successful stats of the
    # anchor or of the continuation's last step, and a failed refinement solve is dropped (the
    # last successful one is kept), so Solution.finalize never sees success = False from solve().
    # The stats of the final solve are marked failed here, as IPOPT's would be.
    orig = InclineSolver._attempt

    def attempt(self, *a, **k):
        fun, H, st = orig(self, *a, **k)
        return fun, H, dict(st, success=False, status="Maximum_Iterations_Exceeded",
                            attempts=[("ipopt", "Maximum_Iterations_Exceeded", 200, 1.0)])
    monkeypatch.setattr(InclineSolver, "_attempt", attempt)
    rc, out, err = cli("run", F22, "--set", "holdup=3", "-o", tmp_path)
    assert rc == 1
    failed_case(tmp_path / "fig1_22deg" / "holdup_3", "solver_failed",
                "the solver did not converge (ipopt: Maximum_Iterations_Exceeded)", "largest residual",
                "Try a warm start")


def test_no_start_beyond_the_dense_core_bound(cli, tmp_path):
    rc, out, err = cli("run", F25, "--set", "inclination_deg=45", "--set", "holdup=6",
                       "--set", "numerics.time_limit_s=0.5", "-o", tmp_path)
    assert rc == 1
    failed_case(tmp_path / "fig1_25deg" / "holdup_6", "no_start", "no steady solution found",
                "no dense steady flow is expected here", "The dense-flow starts were therefore not tried")


def test_no_start_below_a_monolayer(cli, tmp_path):
    rc, out, err = cli("run", F25, "--set", "holdup=0.3", "--set", "numerics.time_limit_s=0.5", "-o", tmp_path)
    assert rc == 1
    failed_case(tmp_path / "fig1_25deg" / "holdup_0.3", "no_start",
                "less than one close-packed monolayer of spheres (0.605 d)")


def test_no_start_when_no_start_converges(cli, tmp_path, monkeypatch):
    # every start failing (by input this takes 35 s of shooting: numerics.method=ipopt, max_iter=1)
    monkeypatch.setattr(InclineSolver, "anchor", lambda self, theta, incl, hold, how="guess": None)
    rc, out, err = cli("run", F22, "--set", "holdup=10", "-o", tmp_path)
    assert rc == 1
    failed_case(tmp_path / "fig1_22deg" / "holdup_10", "no_start",
                "no starting solution: dense-core guess at (22 deg, hold-up 10): Newton did not converge",
                "shooting at (22 deg, hold-up 10): no shooting root", "try a warm start")


def test_time_limit_in_a_cold_start(cli, tmp_path):
    # 28 deg is reached by continuation in inclination from 22 deg: far more than 0.1 s
    rc, out, err = cli("run", F28, "--set", "holdup=10", "--set", "numerics.time_limit_s=0.1", "-o", tmp_path)
    assert rc == 1
    failed_case(tmp_path / "fig1_28deg" / "holdup_10", "time_limit",
                "time limit of 0.1 s (numerics.time_limit_s) reached: cold start", "raise numerics.time_limit_s")


def test_time_limit_in_a_continuation():
    warm = InclineSolver().solve(inc.theta_vector(22, 10, 0.6, 0.5, math.pi / 3))
    assert warm.converged
    s = InclineSolver(numerics=Numerics(time_limit_s=0.1))
    sol = s.solve(inc.theta_vector(28, 10, 0.6, 0.5, math.pi / 3), warm=warm, cold_fallback=False)
    assert sol.outcome == "time_limit" and not sol.converged
    assert "time limit of 0.1 s (numerics.time_limit_s) reached: continuation from the converged neighbour " \
           "reached path parameter" in sol.message
    assert envelope.classify(sol, neighbour=warm).label == "time_limit"


def test_time_limit_during_refinement(cli, tmp_path, monkeypatch):
    # the deadline moved to the moment refinement starts (not waited for): the 50-interval solution
    # misses the defect limit of 10 x 1e-6, and the halvings are skipped for the time limit
    orig = InclineSolver._attempt

    def attempt(self, *a, **k):
        self._deadline = time.perf_counter()
        return orig(self, *a, **k)
    monkeypatch.setattr(InclineSolver, "_attempt", attempt)
    rc, out, err = cli("run", F22, "--set", "holdup=10", "--set", "numerics.defect_tol=1e-6", "-o", tmp_path)
    assert rc == 1
    failed_case(tmp_path / "fig1_22deg" / "holdup_10", "time_limit",
                "time limit of 120 s (numerics.time_limit_s) reached: the solve stopped on 50 intervals; ",
                "failed verification: defect = ", "skipped: time limit reached")


def test_continuation_failed_at_a_fold(cli, tmp_path):
    # the 25-deg branch followed down in hold-up ends near 0.58 (docs/model.md); the runner warm-
    # starts the second case from the first without a cold fallback
    rc, out, err = cli("run", F25, "--set", "holdup=[10,0.55]", "--set", "numerics.method=newton", "-o", tmp_path)
    assert rc == 1 and "1 case(s) failed" in err
    ok = strict_json(tmp_path / "fig1_25deg" / "holdup_10" / "summary.json")
    assert ok["outcome"] == "converged" and (tmp_path / "fig1_25deg" / "holdup_10" / "profile.csv").exists()
    s = failed_case(tmp_path / "fig1_25deg" / "holdup_0.55", "continuation_failed",
                    "continuation from the converged neighbour (25 deg, hold-up 10) reached path parameter",
                    "the step became too small", label="fold")
    assert "fold" in s["diagnosis"]["reason"]


@pytest.mark.parametrize("debug", [False, True])
def test_solver_error(cli, tmp_path, monkeypatch, debug):
    def boom(self, theta, warm=None, cold_fallback=True):
        raise RuntimeError("planted")
    monkeypatch.setattr(InclineSolver, "solve", boom)
    rc, out, err = cli(*(["--debug"] if debug else []), "run", F22, "--set", "holdup=[3,4]", "-o", tmp_path)
    assert rc == 1 and "2 case(s) failed" in err
    for cid in ("holdup_3", "holdup_4"):          # one case's crash does not stop the others
        s = failed_case(tmp_path / "fig1_22deg" / cid, "solver_error", "internal error: RuntimeError: planted")
        assert ("rerun with --debug" in s["message"]) is not debug
    assert ("Traceback (most recent call last)" in err) is debug


def test_bad_input_exit_2_and_nothing_written(cli, tmp_path):
    rc, out, err = cli("run", F22, "--set", "holdup=0", "-o", tmp_path / "o")
    assert rc == 2 and err.startswith("error: ") and "holdup" in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.rglob("summary.json"))
    rc, out, err = cli("run", tmp_path / "missing.yaml", "-o", tmp_path / "o")
    assert rc == 2 and "missing.yaml" in err


def test_failure_labels_of_classify():
    th = inc.theta_vector(25, 6, 0.6, 0.5, 1.0)
    s = Solution.failure(th, None, "continuation_failed", "continuation ... stopped: too many steps (max 80)", 1.0)
    assert envelope.classify(s).label == "continuation_failed"
    s = Solution.failure(th, None, "continuation_failed", "stopped: the step became too small", 1.0)
    assert envelope.classify(s).label == "fold"
    assert envelope.classify(Solution.failure(th, None, "no_start", "x", 1.0)).label == "no_start"
    d = envelope.classify(Solution())
    assert d.label == "not_run" and not d.converged


def test_a_converged_solution_with_a_nan_is_labelled_invalid():
    sol = InclineSolver().solve(inc.theta_vector(22, 3, 0.6, 0.5, math.pi / 3))
    assert sol.converged and envelope.classify(sol).label == "dense"
    sol.profiles["u"] = sol.profiles["u"].copy()
    sol.profiles["u"][5] = math.nan
    d = envelope.classify(sol)
    assert d.label == "invalid" and not d.converged and "non-finite" in d.reason


# ---------------------------------------------------------------------------
# Heap scene
# ---------------------------------------------------------------------------
def _heap(tmp_path, cid):
    return strict_json(tmp_path / "heap_fig3" / cid / "summary.json")


def test_heap_converged_no_flow_and_beyond_the_dense_limit(cli, tmp_path):
    rc, out, err = cli("run", HEAP, "--set", "inclination_deg=[20, 25, 35]", "-o", tmp_path)
    assert rc == 1 and "2 case(s) failed" in err
    ok = _heap(tmp_path, "inclination_deg_25")
    assert ok["outcome"] == "converged" and ok["converged"] is True and ok["message"] == "ok"
    # eq. (50): H/W = (tan(theta) - alpha) / mu_w with the file's alpha = 0.40, mu_w = 0.25, W = 100
    assert ok["H_over_d"] == pytest.approx(100 * (math.tan(math.radians(25)) - 0.40) / 0.25, rel=1e-12)
    low = _heap(tmp_path, "inclination_deg_20")
    assert low["outcome"] == "no_flow" and low["converged"] is False and low["H_over_d"] is None
    assert "inclination_deg = 20.0 is out of range" in low["message"] and "no flow" in low["message"]
    high = _heap(tmp_path, "inclination_deg_35")
    assert high["outcome"] == "beyond_dense_limit" and high["flow_rate"] is None
    assert "exceeds the limit of eq. (57)" in high["message"]
    assert "heap_fig3/inclination_deg_20: no_flow:" in out and "heap_fig3/inclination_deg_25: converged" in out


def test_heap_invalid_input(cli, tmp_path):
    # alpha above tan(theta_max): the case file passes validation (yield_ratio up to 2) but no
    # inclination is inside the theory; reported as a failed case (exit 1), not as bad input (2)
    rc, out, err = cli("run", HEAP, "--set", "yield_ratio=1.0", "--set", "inclination_deg=25", "-o", tmp_path)
    assert rc == 1
    s = _heap(tmp_path, "inclination_deg_25")
    assert s["outcome"] == "invalid_input" and s["converged"] is False
    assert s["message"].startswith("alpha = 1.0 is out of range; allowed: alpha < tan_theta_max = 0.5801")


def test_heap_quadrature_unconverged(cli, tmp_path, monkeypatch):
    # the exact-G quadrature converges to 1e-14 everywhere in the theory's range: its error
    # estimate is replaced
    monkeypatch.setattr(heap, "exact_G_quadrature_error", lambda *a, **k: 1e-6)
    rc, out, err = cli("run", HEAP, "--set", "inclination_deg=25", "-o", tmp_path)
    assert rc == 1
    s = _heap(tmp_path, "inclination_deg_25")
    assert s["outcome"] == "quadrature_unconverged" and s["converged"] is False
    assert "exact-G quadrature with n = 48 changes by 1.00e-06" in s["message"]


def test_heap_solver_error(cli, tmp_path, monkeypatch):
    def boom(*a, **k):
        raise ZeroDivisionError("planted")
    monkeypatch.setattr(heap, "solve_heap", boom)
    rc, out, err = cli("run", HEAP, "--set", "inclination_deg=25", "-o", tmp_path)
    assert rc == 1
    s = _heap(tmp_path, "inclination_deg_25")
    assert s["outcome"] == "solver_error" and "internal error: ZeroDivisionError: planted" in s["message"]


def test_heap_bad_input_exit_2(cli, tmp_path):
    rc, out, err = cli("run", HEAP, "--set", "width_over_d=-1", "-o", tmp_path)
    assert rc == 2 and err.startswith("error: ") and "width_over_d" in err
    assert not list(tmp_path.rglob("summary.json"))


# ---------------------------------------------------------------------------
# Sweeps: outcome 'error', resume and --retry-failed (tasks run in this process, so that the
# planted exception reaches them; the spawned workers are exercised in tests/interface/test_commands.py)
# ---------------------------------------------------------------------------
class _InProcessPool(cf.ThreadPoolExecutor):
    """Stands in for the studies' WorkerPool: the same handler, in a thread of this process."""

    def __init__(self, factory, args=(), workers=1, **kw):
        super().__init__(max_workers=1)
        self.handler = factory(*args)

    def submit(self, task):
        return super().submit(self.handler, task)

    def terminate(self):
        self.shutdown(wait=False, cancel_futures=True)


@pytest.fixture
def in_process(monkeypatch):
    monkeypatch.setattr(sweep, "WorkerPool", _InProcessPool)


def _heap_sweep(tmp_path):
    spec = tmp_path / "sweep.yaml"
    spec.write_text(yaml.safe_dump({"base": {"scene": "heap", "name": "h", "inclination_deg": 25,
                                             "width_over_d": 100},
                                    "vary": {"inclination_deg": [25, 26]}}))
    return spec


def _rows(out):
    return {float(r["inclination_deg"]): r for r in csv.DictReader(open(out / "results.csv"))}


def test_sweep_error_outcome_resume_and_retry(cli, tmp_path, monkeypatch, in_process):
    spec, out = _heap_sweep(tmp_path), tmp_path / "out"
    orig = runner.run_heap_case

    def planted(case):
        if case["inclination_deg"] == 26:
            raise RuntimeError("planted")
        return orig(case)
    monkeypatch.setattr(runner, "run_heap_case", planted)
    rc, o, err = cli("sweep", spec, "-o", out)
    assert rc == 1 and "2 computed, 0 skipped (earlier run), 1 not converged" in o
    rows = _rows(out)
    assert rows[25.0]["outcome"] == "converged" and rows[26.0]["outcome"] == "error"
    bad = [strict_json(p) for p in out.glob("cases/*/summary.json")]
    bad = [s for s in bad if s["outcome"] == "error"]
    assert len(bad) == 1 and bad[0]["message"] == "RuntimeError: planted" and "Traceback" in bad[0]["traceback"]
    assert bad[0]["converged"] is False and bad[0]["sweep"]["hash"]
    # resume: both skipped, the failure kept
    rc, o, err = cli("sweep", spec, "-o", out)
    assert rc == 1 and "0 computed, 2 skipped (earlier run), 1 not converged" in o
    assert "error in an earlier run" in err
    # --retry-failed reruns only the failed case; fixed, it converges
    monkeypatch.setattr(runner, "run_heap_case", orig)
    rc, o, err = cli("sweep", spec, "-o", out, "--retry-failed")
    assert rc == 0 and "1 computed, 1 skipped (earlier run), 0 not converged" in o
    assert {r["outcome"] for r in _rows(out).values()} == {"converged"}


def test_sweep_task_that_crashes(cli, tmp_path, monkeypatch, in_process):
    def crash(items, outdir, plot=False):
        raise MemoryError("planted")
    monkeypatch.setattr(sweep, "run_chain", crash)
    spec, out = _heap_sweep(tmp_path), tmp_path / "out"
    rc, o, err = cli("sweep", spec, "-o", out)
    assert rc == 1 and "2 not converged" in o
    assert "a task of 1 case(s) failed: MemoryError: planted" in err
    assert {r["outcome"] for r in _rows(out).values()} == {"error"}
    assert not list(out.glob("cases/*/summary.json"))     # nothing on disk: the next run retries them


def test_sweep_bad_spec_exit_2(cli, tmp_path):
    spec = tmp_path / "s.yaml"
    spec.write_text("base: {scene: heap, name: h, inclination_deg: 25, width_over_d: 100}\nvari: {}\n")
    rc, o, err = cli("sweep", spec, "-o", tmp_path / "out")
    assert rc == 2 and "did you mean 'vary'" in err


# ---------------------------------------------------------------------------
# Fit
# ---------------------------------------------------------------------------
BASE = {"restitution": 0.60, "chain_constant": 0.50, "bumpiness": "pi/3",
        "model": {"branch_width": 0.01, "chain_width": 0.02}}     # the fit needs the smoothed switch (docs/fit.md)
# one point at 25 deg, hold-up 6: the model gives U = 2.97 at c = 0.5; U = 1.6 asks for c = 0.34
POINT = {"id": "a", "inclination_deg": 25, "holdup": 6, "U": 1.6, "U_sigma": 0.02}
C_FREE = {"chain_constant": {"bounds": [0.2, 1.0]}}


def _fit(cli, tmp_path, points=(POINT,), free=None, options=None, base=None):
    d = {"name": "t", "base": dict(BASE, **(base or {})), "free": free or C_FREE, "data": {"points": list(points)},
         "compare": None}
    if options:
        d["fit"] = options
    spec = tmp_path / "fit.yaml"
    spec.write_text(yaml.safe_dump(d))
    out = tmp_path / "out"
    rc, o, err = cli("fit", spec, "-o", out)
    res = strict_json(out / "fit.json")
    assert (out / "points.csv").exists()
    if res["outcome"] in ("converged", "at_bound", "not_identifiable", "not_stationary"):
        assert (out / "fit.png").stat().st_size > 10000 and "figure_error" not in res
    else:
        # a failed fit of hold-up points draws no fit.png (matplotlib: "Data cannot be log-scaled"),
        # although the command says it wrote one; the error is kept in fit.json
        assert (out / "fit.png").exists() or res["figure_error"]
    assert f"outcome: {res['outcome']}: " in o
    return rc, res


@pytest.mark.parametrize("outcome, rc_expected, free, options, message", [
    ("converged", 0, None, None, "every case re-solved and verified at the fitted parameters (1 pass(es))"),
    ("at_bound", 0, {"chain_constant": {"bounds": [0.45, 0.55]}}, None,
     "the fit hit a bound: chain_constant = 0.45 at its lower bound"),
    # IPOPT stopped after one iteration from the start (no reduced-space steps first)
    ("fit_failed", 1, None, {"lm_max_iter": 0, "max_iter": 1},
     "IPOPT did not converge on the joint NLP (Maximum_Iterations_Exceeded"),
    # two free parameters, one measured velocity
    ("not_identifiable", 1, {"chain_constant": {"bounds": [0.2, 1.0]}, "bumpiness": {"bounds": [0.5, 1.5]}}, None,
     "the parameters are not identifiable from these data"),
    # a stationarity test no Gauss-Newton step can pass, one pass allowed
    ("not_stationary", 1, None, {"stationarity": 0.0, "max_passes": 1},
     "after 1 pass(es) the Gauss-Newton step at the verified solutions is still"),
])
def test_fit_outcomes(cli, tmp_path, outcome, rc_expected, free, options, message):
    rc, res = _fit(cli, tmp_path, free=free, options=options)
    assert res["outcome"] == outcome and rc == rc_expected, res["message"]
    assert message in res["message"]
    if outcome == "fit_failed":
        assert "parameters" not in res and res["rms_rel_error_U_fit"] is None
    else:
        c = res["parameters"]["chain_constant"]
        assert res["points"][0]["outcome_fit"] == "converged"
        if outcome == "converged":
            # one free parameter, one velocity: an exact fit (chi2 = 0), c below the start's 0.5
            # since the model at c = 0.5 is faster than U = 1.6
            assert c["std"] > 0 and 0.2 < c["value"] < 0.5 and abs(res["points"][0]["U_fit"] - 1.6) < 1e-6
            assert res["statistics"]["dof"] == 0 and res["statistics"]["chi2"] < 1e-12
        if outcome == "at_bound":
            assert c["at_bound"] == "lower" and c["value"] == pytest.approx(0.45, rel=1e-5) and c["std"] is None
        if outcome == "not_identifiable":
            assert c["std"] is None and "correlation" not in res


def test_fit_no_start(cli, tmp_path):
    # a point at 45 deg, where eq. (26) rules out a dense core: its start fails within the limit
    # (alone, so that no other point has to solve within 0.5 s on a loaded machine; that only the
    # failing points are named is tests/studies/test_fit.py's)
    steep = dict(POINT, id="steep", inclination_deg=45)
    rc, res = _fit(cli, tmp_path, points=(steep,), base={"numerics": {"time_limit_s": 0.5}})
    assert rc == 1 and res["outcome"] == "no_start"
    assert res["message"].startswith("no verified steady solution was found at the initial parameters for 1 of 1 "
                                     "point(s): steep: no_start: no steady solution found")
    assert "The fit needs every case solved at its start" in res["message"]
    assert "parameters" not in res and res["points"][0]["outcome_start"] == "no_start"
    assert res["rms_rel_error_U_fit"] is None


def test_fit_no_start_when_a_depth_is_not_matched(cli, tmp_path, monkeypatch):
    # a point with its depth imposed: Newton on the hold-up, planted with a derivative dH/d(hold-up)
    # 1e12 times too large, so that its steps do not move
    def theta_jacobian(sol):
        J = np.zeros((3, len(sol.theta)))
        J[0, fit.HOLDUP_INDEX] = 1e12
        return None, J, None
    monkeypatch.setattr(fit.sens, "theta_jacobian", theta_jacobian)
    pt = {"id": "d", "inclination_deg": 25, "H_over_d": 12.0, "U": 2.0, "U_sigma": 0.05}
    rc, res = _fit(cli, tmp_path, points=(pt,))
    assert rc == 1 and res["outcome"] == "no_start"
    assert "d: depth_not_matched: the hold-up giving H/d = 12 was not found in 10 Newton steps" in res["message"]


def test_fit_not_verified(cli, tmp_path, monkeypatch):
    # the re-solve at the fitted parameters by the normal solver path fails (planted)
    orig = fit._resolve_fitted

    def resolve(solver, spec, fitted, res, warm_sols, echo):
        final = orig(solver, spec, fitted, res, warm_sols, echo)
        final[0] = Solution.failure(final[0].theta, solver, "not_verified", "planted", 0.0)
        return final
    monkeypatch.setattr(fit, "_resolve_fitted", resolve)
    rc, res = _fit(cli, tmp_path)
    assert rc == 1 and res["outcome"] == "not_verified"
    assert "1 case(s) have no verified steady solution by the normal solver path: a" in res["message"]
    assert "parameters" not in res and res["points"][0]["outcome_fit"] is None


def test_fit_bad_input_exit_2(cli, tmp_path):
    spec = tmp_path / "fit.yaml"
    spec.write_text(yaml.safe_dump({"name": "t", "base": BASE, "free": {"chain_constnt": {"bounds": [0.2, 1]}},
                                    "data": {"points": [POINT]}}))
    rc, o, err = cli("fit", spec, "-o", tmp_path / "out")
    assert rc == 2 and "did you mean 'chain_constant'" in err
    assert not (tmp_path / "out" / "fit.json").exists()
