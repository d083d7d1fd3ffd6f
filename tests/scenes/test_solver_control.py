"""The control logic of the incline solver (kinetic_bvp/scenes/incline/solver.py) against its documented rules.

The corrector, the predictor, the defect estimate, the mesh redistribution, the clock and the
verification are replaced by scripted fakes, so that the step control of ``continuation``, the
refinement schedule of ``_attempt`` and ``_adapt_on_path``, the time budget, the order of the
cold starts and the re-solve of an unverified solution are checked exactly and in milliseconds.
Every expected value is derived here from the rule as documented (the docstrings of solver.py,
docs/numerics.md, docs/inputs.md), by hand or by a closed form, never read off the solver's output.
"""
import math
import re
import types
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from kinetic_bvp.scenes.incline import starts as gs
from kinetic_bvp.scenes.incline import problem as inc
from kinetic_bvp.physics import model as mdl
from kinetic_bvp.scenes.incline import solver as solver_mod
from kinetic_bvp.bvp import continuation as bvp_continuation
from kinetic_bvp.bvp import driver as bvp_driver
from kinetic_bvp.bvp import error as bvp_error
from kinetic_bvp.bvp import mesh as bvp_mesh
from kinetic_bvp.bvp import newton as bvp_newton
from kinetic_bvp.scenes.incline.solver import InclineSolver, Numerics
import _independent as ind

ROOT = Path(__file__).resolve().parents[2]
IH = mdl.PARAMETER_NAMES.index("holdup")


def theta(incl, hold):
    return inc.theta_vector(incl, hold, 0.6, 0.5, math.pi / 3)


@pytest.fixture(scope="module")
def base_solver():
    return InclineSolver(ind.smoothed_options())


@pytest.fixture
def sv(base_solver, monkeypatch):
    """The module's solver, with numerics and the deadline restored after each test."""
    monkeypatch.setattr(base_solver, "numerics", base_solver.numerics)
    monkeypatch.setattr(base_solver, "_deadline", None)
    return base_solver


def set_numerics(monkeypatch, sv, **kw):
    monkeypatch.setattr(sv, "numerics", replace(Numerics(), **kw))


class Clock:
    """A fake time.perf_counter for kinetic_bvp.scenes.incline.solver and the generic core's loops (newton,
    driver, continuation): time moves only when a test moves it."""

    def __init__(self, t=1000.0):
        self.t = t

    def __call__(self):
        return self.t


@pytest.fixture
def clock(monkeypatch):
    c = Clock()
    for mod in (solver_mod, bvp_newton, bvp_driver, bvp_continuation):
        monkeypatch.setattr(mod, "time", types.SimpleNamespace(perf_counter=c))
    return c


class FakeFun:
    """Stands for a MeshFunction: a mesh and its number of intervals."""

    def __init__(self, mesh):
        self.mesh = np.asarray(mesh, float)

    @property
    def N(self):
        return len(self.mesh) - 1


def uniform(n):
    return np.linspace(0.0, 1.0, n + 1)


def stats(success=True, iterations=3, wall=0.5, status=None, method="newton"):
    return {"success": success, "iterations": iterations, "wall_time_s": wall, "method": method,
            "status": status or ("success" if success else "Maximum_Iterations_Exceeded"),
            "x_scale": np.ones(6)}


# ---------------------------------------------------------------------------
# Documented constants and closed forms
# ---------------------------------------------------------------------------
def _doc_table_defaults():
    """{key: default text} of the numerics rows of the table in docs/inputs.md."""
    out = {}
    for line in (ROOT / "docs" / "inputs.md").read_text().splitlines():
        m = re.match(r"\|\s*numerics\s*\|\s*`(\w+)`\s*\|[^|]*\|\s*([^|]+?)\s*\|", line)
        if m:
            out[m.group(1)] = m.group(2)
    return out


def test_numerics_defaults_are_the_documented_ones():
    doc = _doc_table_defaults()
    nm = Numerics()
    assert set(doc) == {f.name for f in fields(Numerics)}
    for name, text in doc.items():
        value = getattr(nm, name)
        if isinstance(value, bool):
            assert value is {"true": True, "false": False}[text], name
        elif isinstance(value, (int, float)):
            assert value == float(text) and type(value) is (int if "whole" in _doc_row(name) else float), name
        else:
            assert value == text, name
    # and in the prose of docs/numerics.md
    text = (ROOT / "docs" / "numerics.md").read_text()
    text = " ".join(text.split())
    assert "`numerics.time_limit_s` (120 s)" in text and "`path_defect_factor` (100) x `defect_tol`" in text


def _doc_row(name):
    for line in (ROOT / "docs" / "inputs.md").read_text().splitlines():
        if line.startswith("| numerics |") and f"`{name}`" in line:
            return line
    raise AssertionError(name)


def test_the_hopeless_budget_is_the_documented_one():
    inputs = (ROOT / "docs" / "inputs.md").read_text()
    numerics = (ROOT / "docs" / "numerics.md").read_text()
    a = re.search(r"within (\d+(?:\.\d+)?) s \(`solver.HOPELESS_COLD_START_S`\)", inputs)
    b = re.search(r"has (\d+(?:\.\d+)?) s \(`solver.HOPELESS_COLD_START_S`\)", numerics.replace("\n  ", " "))
    assert a and b and float(a.group(1)) == float(b.group(1)) == 10.0
    assert solver_mod.HOPELESS_COLD_START_S == 10.0


def test_monolayer_holdup_is_one_hexagonal_layer_of_spheres():
    # a sphere of diameter 1 has volume pi/6; in a hexagonal layer each sphere occupies a rhombus
    # of side 1 and angle 60 deg, area sin(60 deg) = 0.866: the hold-up of one layer is their ratio
    assert solver_mod.MONOLAYER_HOLDUP == pytest.approx((math.pi / 6) / math.sin(math.radians(60)), rel=1e-14)
    assert round(solver_mod.MONOLAYER_HOLDUP, 3) == 0.605           # docs/inputs.md


def test_path_point_is_linear_but_geometric_in_the_holdup():
    a, b = theta(20, 2), inc.theta_vector(30, 8, 0.8, 0.3, 1.0, 0.05, 2.0)
    for s in (0.0, 0.25, 0.5, 1.0):
        p = solver_mod.path_point(a, b, s)
        for i in range(len(a)):
            if i == IH:
                assert p[i] == pytest.approx(2.0 * 4.0 ** s, rel=1e-13)         # 2 (8/2)^s
            else:
                assert p[i] == pytest.approx((1 - s) * a[i] + s * b[i], rel=1e-13, abs=1e-15)
    assert solver_mod.path_point(a, b, 0.5)[IH] == pytest.approx(4.0, rel=1e-13)  # sqrt(2 * 8)


def test_graded_mesh_is_the_documented_blend():
    # (1 - a) s + a (1 - cos(pi s))/2 with (1 - cos x)/2 = sin^2(x/2)
    for n, a in ((4, 0.5), (7, 0.0), (5, 1.0), (6, 0.3)):
        m = bvp_mesh.graded_mesh(n, a)
        s = np.arange(n + 1) / n
        assert len(m) == n + 1 and m[0] == 0.0 and m[-1] == pytest.approx(1.0, abs=1e-15)
        assert np.allclose(m, (1 - a) * s + a * np.sin(np.pi * s / 2) ** 2, rtol=0, atol=1e-15)
    assert bvp_mesh.graded_mesh(4, 0.5)[2] == pytest.approx(0.5, abs=1e-15)   # symmetric


def test_halved_mesh_splits_every_interval():
    m = np.array([0.0, 0.1, 0.5, 1.0])
    assert np.allclose(bvp_mesh.halved(m), [0.0, 0.05, 0.1, 0.3, 0.5, 0.75, 1.0])


def test_a_fresh_solver_has_no_deadline_and_caches_its_builds():
    s = InclineSolver(ind.smoothed_options(), numerics=Numerics(time_limit_s=7.0))
    assert s._ipopt_wall_budget() == 7.0           # no solve running: no deadline, the full limit
    assert s.build_time == 0.0
    col = s.collocation(4)
    t1 = s.build_time
    assert t1 > 0.0 and s.collocation(4) is col and s.build_time == t1
    s.collocation(5)
    assert s.build_time > t1


# ---------------------------------------------------------------------------
# The IPOPT wall-time budget (fake clock)
# ---------------------------------------------------------------------------
def _ladder_below(left):
    """The largest 0.1 x 2^(k/4) (k = 0, 1, ...) not above left."""
    best = None
    for k in range(0, 400):
        v = 0.1 * 2.0 ** (k / 4)
        if v <= left:
            best = v
    return best


@pytest.mark.parametrize("left", [0.1, 0.13, 0.37, 1.0 + 1e-9, 3.3, 5.0, 17.0, 63.0, 99.0, 119.0])
def test_ipopt_budget_is_the_time_left_rounded_down_on_the_ladder(sv, clock, left):
    sv._deadline = clock.t + left
    got = sv._ipopt_wall_budget()
    assert got == pytest.approx(min(120.0, _ladder_below(left)), rel=1e-12)
    assert got <= left and got >= 0.84 * left          # at most 16 % below the time left


def test_ipopt_budget_is_capped_and_zero_near_the_deadline(sv, clock, monkeypatch):
    sv._deadline = clock.t + 500.0
    assert sv._ipopt_wall_budget() == 120.0
    set_numerics(monkeypatch, sv, time_limit_s=2.0)
    assert sv._ipopt_wall_budget() == 2.0
    sv._deadline = clock.t + 0.0999
    assert sv._ipopt_wall_budget() == 0.0
    sv._deadline = clock.t - 5.0
    assert sv._ipopt_wall_budget() == 0.0


# ---------------------------------------------------------------------------
# Newton's result test and the IPOPT call, on a fake collocation
# ---------------------------------------------------------------------------
class FakeNewton:
    """Workspace.newton (newton.newton_iterations) scripted: (w, status, iterations, success), or an
    exception; records the calls."""

    def __init__(self, w=None, result=("success", 4, True), exc=None):
        self.w, self.result, self.exc = w, result, exc
        self.calls = []

    def __call__(self, col, w0, P, abstol, max_iter, line_search=True):
        self.calls.append({"abstol": abstol, "max_iter": max_iter, "line_search": line_search})
        if self.exc is not None:
            raise self.exc
        status, iters, ok = self.result
        return np.asarray(self.w, float), status, iters, ok


class FakeCol:
    """What _run reads of a Collocation: g and its Jacobian at a point, N, the matrix C, n_theta and
    (for IPOPT) a solver."""

    def __init__(self, g, h_min=0.1, rf=None):
        self.bvp = types.SimpleNamespace(n_theta=2)
        self.N = 3
        self.C = np.array([[1.0, -0.5], [0.5, 0.5]])      # column sums of |C|: 1.5 and 1.0
        self.g = np.asarray(g, float)
        self.n_g = len(self.g)
        self.P = np.array([0.3, 4.0, 0.2, h_min, 0.7])   # theta (2), h (N = 3)
        self.rf = rf
        self.calls = []

    def solver(self, kind, options):
        self.calls.append((kind, dict(options)))
        return self.rf

    def residual_at(self, w, P):
        return self.g if np.all(np.isfinite(w)) else np.full(self.n_g, np.nan)

    def jacobian(self):
        """dg/dw = 0: the row-wise rounding floor 10 eps |J| |w| is 0, so only the documented
        floor 10 eps max_j sum_r |C_rj| / min h is tested here."""
        return np.zeros((self.n_g, 3))

    def jacobian_at(self, w, P):
        import scipy.sparse as sps
        return sps.csc_matrix(self.jacobian()), self.residual_at(w, P)

    def account(self, seconds):
        """Collocation.account: VM time counted towards compiling (nothing to compile here)."""

    def newton_correction(self, w, P):
        """Collocation.newton_correction: dg/dw = 0 is singular, so there is none (NaN), and the
        error-oriented acceptance (tests/bvp/test_newton_acceptance.py) never applies here."""
        return np.full(len(w), np.nan)


LB, UB = np.zeros(3), np.ones(3)
INSIDE = np.array([0.2, 0.5, 0.9])


def run_newton(sv, g, w=INSIDE, result=("success", 4, True), h_min=0.1, exc=None, col=None):
    col = col if col is not None else FakeCol(g, h_min)
    fake = FakeNewton(w, result, exc)
    old, sv.workspace.newton = sv.workspace.newton, fake
    try:
        out = sv.workspace._run("newton", col, np.full(3, 0.5), col.P, LB, UB)
    finally:
        sv.workspace.newton = old
    return out, fake


def floor(h_min):
    # docs/numerics.md: the round-off floor 10 eps max_j sum_r |C_rj| / min h
    return 10 * np.finfo(float).eps * 1.5 / h_min


def test_newton_residual_limit_is_inclusive(sv):
    lim = 10 * 1e-10                         # 10 ipopt_tol (the floor is 3e-14 here)
    (w, g, ok, status, iters), fake = run_newton(sv, [lim, -0.5 * lim])
    assert ok and status == "success" and iters == 4 and np.array_equal(w, INSIDE)
    assert fake.calls[0]["abstol"] == 1e-10
    (_, _, ok, status, _), _ = run_newton(sv, [1.01 * lim, 0.0])
    assert not ok and status == "residual too large"


def test_newton_residual_limit_is_the_round_off_floor_when_larger(sv):
    h = 1e-6
    assert floor(h) > 10 * 1e-10
    assert run_newton(sv, [0.95 * floor(h)], h_min=h)[0][2:4] == (True, "success")
    assert run_newton(sv, [1.05 * floor(h)], h_min=h)[0][2:4] == (False, "residual too large")


class RowScaledCol(FakeCol):
    """A fake collocation whose Jacobian has 1e12 entries in its first row (a 1/eps coefficient)."""

    def jacobian(self):
        J = np.zeros((self.n_g, 3))
        J[0, :] = 1e12
        return J


def test_newton_accepts_a_residual_at_the_row_wise_rounding_floor(sv):
    # docs/numerics.md: where max |g| <= max(10 tol, the h-floor) fails, each row is held to
    # 10 eps (|J| |w|)_i.  Row 0: |J||w| = 1e12 (0.2 + 0.5 + 0.9), floor 3.6e-3 > 1e-6: accepted;
    # row 1 (J = 0) must still meet 10 tol (mutants: the floor without |w|, or without 10 eps)
    floor0 = 10 * np.finfo(float).eps * 1e12 * INSIDE.sum()
    out, _ = run_newton(sv, None, col=RowScaledCol([0.9 * floor0, 0.0], 0.1),
                        result=("max_iteration_reached", 5, False))
    assert out[2] and out[3] == "success"
    assert not run_newton(sv, None, col=RowScaledCol([1.1 * floor0, 0.0], 0.1))[0][2]
    assert not run_newton(sv, None, col=RowScaledCol([0.0, 1e-8], 0.1))[0][2]     # row 1: 1e-8 > 1e-9


def test_newton_result_inside_the_bounds_up_to_1e12(sv):
    # at the bounds widened by exactly 1e-12: inside; 1.05e-12 beyond: outside
    edge = np.array([LB[0] - 1e-12, 0.5, UB[2] + 1e-12])
    assert run_newton(sv, [0.0], w=edge)[0][2:4] == (True, "success")
    for w in (np.array([-1.05e-12, 0.5, 0.5]), np.array([0.5, 0.5, 1.0 + 1.05e-12]),
              np.array([0.5, 0.5, 2.0]), np.array([-1.0, 0.5, 0.5])):
        assert run_newton(sv, [0.0], w=w)[0][2:4] == (False, "left physical range"), w


def test_newton_status_when_it_fails(sv):
    # the iteration's own status is reported as it is, with its iteration count; a claim of success
    # that the residual does not bear out is "residual too large"
    big = [1.0]
    out = run_newton(sv, big, result=("max_iteration_reached", 20, False))[0]
    assert out[2:] == (False, "max_iteration_reached", 20)
    out = run_newton(sv, big, result=("line search found no descent step at iteration 3", 3, False))[0]
    assert out[2:] == (False, "line search found no descent step at iteration 3", 3)
    assert run_newton(sv, big, result=("success", 2, True))[0][2:] == (False, "residual too large", 2)
    nan = [math.nan]
    assert run_newton(sv, nan, result=("success", 2, True))[0][2:] == \
        (False, "success (but the residual is not finite)", 2)


def test_newton_exception_reports_the_last_line_of_the_error(sv):
    exc = RuntimeError(".../casadi/core/function.cpp:1401: Error in Function::call\n"
                       "  at jac_blocks\nnewton: the residual is NaN at the start  ")
    (w, g, ok, status, iters), _ = run_newton(sv, [0.0], exc=exc)
    assert not ok and iters == 0 and np.all(np.isnan(w))
    assert status == "error: newton: the residual is NaN at the start"
    long = RuntimeError("x" * 300)
    assert run_newton(sv, [0.0], exc=long)[0][3] == "error: " + "x" * 200


def test_ipopt_is_not_started_without_time_left(sv, clock):
    sv._deadline = clock.t + 0.05                  # budget 0: less than 0.1 s left
    col = FakeCol([0.0], rf=None)
    w, g, ok, status, iters = sv.workspace._run("ipopt", col, np.full(3, 0.5), col.P, LB, UB)
    assert col.calls == [] and not ok and iters == 0
    assert status == "time limit reached before IPOPT could start"
    assert np.all(np.isnan(w)) and np.all(np.isnan(g)) and len(g) == col.n_g


def test_ipopt_gets_equality_constraints_and_the_budget(sv, clock):
    sv._deadline = clock.t + 5.0
    seen = {}

    class Ipopt:
        def __call__(self, **kw):
            seen.update(kw)
            return {"x": INSIDE, "g": np.zeros(2)}

        def stats(self):
            return {"success": True, "return_status": "Solve_Succeeded", "iter_count": 9}
    col = FakeCol([0.0, 0.0], rf=Ipopt())
    w, g, ok, status, iters = sv.workspace._run("ipopt", col, np.full(3, 0.5), col.P, LB, UB)
    assert (ok, status, iters) == (True, "Solve_Succeeded", 9)
    assert seen["lbg"] == 0 and seen["ubg"] == 0 and seen["lbx"] is LB and seen["ubx"] is UB
    assert col.calls[0][1]["ipopt.max_wall_time"] == pytest.approx(_ladder_below(5.0))


# ---------------------------------------------------------------------------
# The refinement schedule of _attempt (solves, defects and redistribution scripted)
# ---------------------------------------------------------------------------
class Scripted:
    """solve_on_mesh / defect_per_interval / equidistribute fakes; each solve's outcome from a list."""

    def __init__(self, monkeypatch, sv, successes=None, defects=None, iterations=None):
        self.solves, self.redistributions = [], []
        self.successes = list(successes or [])
        self.defects = list(defects or [])
        self.iterations = iterations
        monkeypatch.setattr(sv, "solve_on_mesh", self.solve_on_mesh)
        monkeypatch.setattr(sv, "defect_per_interval", self.defect_per_interval)
        monkeypatch.setattr(bvp_driver, "equidistribute", self.equidistribute)      # refit (_adapt_on_path)
        monkeypatch.setattr(bvp_error, "equidistribute", self.equidistribute)       # DefectControl

    def solve_on_mesh(self, theta, mesh, start, H0, method="auto"):
        i = len(self.solves)
        ok = self.successes.pop(0) if self.successes else True
        it = self.iterations(i) if self.iterations else 3 + i
        self.solves.append((len(mesh) - 1, np.array(mesh), method, it, ok))
        return FakeFun(mesh), H0 + 1.0, stats(ok, it, wall=0.25 * (i + 1))

    def defect_per_interval(self, fun, H, theta, xs):
        d = self.defects.pop(0) if self.defects else 1.0
        return np.full(fun.N, d), None

    def equidistribute(self, mesh, err, order, n):
        assert len(err) == len(mesh) - 1
        self.redistributions.append((len(mesh) - 1, n))
        return uniform(n) ** 1.1 if n == len(mesh) - 1 else uniform(n)

    def sizes(self):
        return [s[0] for s in self.solves]


def test_refinement_redistributes_twice_per_size_then_doubles(sv, monkeypatch):
    # 8 intervals, cap 40, the defect never meets the tolerance: the graded mesh, two
    # redistributions at 8, the doubling to 16 (an equidistributed mesh: the first at 16), one
    # more at 16, the same at 32; 64 > 40 stops it
    set_numerics(monkeypatch, sv, intervals=8, max_intervals=40)
    sc = Scripted(monkeypatch, sv)
    fun, H, st = sv._attempt(theta(22, 3), FakeFun(uniform(8)), 2.0)
    assert sc.sizes() == [8, 8, 8, 16, 16, 32, 32]
    assert sc.redistributions == [(8, 8), (8, 8), (8, 16), (16, 16), (16, 32), (32, 32)]
    assert np.allclose(sc.solves[0][1], bvp_mesh.graded_mesh(8, 0.5))   # mesh=None: the graded mesh
    assert [h[0] for h in st["history"]] == sc.sizes()
    assert st["iterations_total"] == sum(s[3] for s in sc.solves) == 3 + 4 + 5 + 6 + 7 + 8 + 9
    assert st["solve_time_total"] == pytest.approx(0.25 * (1 + 2 + 3 + 4 + 5 + 6 + 7))
    assert fun.N == 32 and H == 2.0 + 1.0 * 7 and st["iterations"] == 9


def test_refinement_stops_after_max_refinements_and_at_the_tolerance(sv, monkeypatch):
    set_numerics(monkeypatch, sv, intervals=8, max_intervals=4000, max_refinements=3)
    sc = Scripted(monkeypatch, sv)
    sv._attempt(theta(22, 3), FakeFun(uniform(8)), 2.0)
    assert sc.sizes() == [8, 8, 8, 16]
    # the defect equal to defect_tol meets it: no refinement after the second solve
    set_numerics(monkeypatch, sv, intervals=8, max_intervals=4000, defect_tol=1e-3)
    sc = Scripted(monkeypatch, sv, defects=[1.0, 1e-3, 1.0])
    mesh = uniform(8) ** 2
    fun, H, st = sv._attempt(theta(22, 3), FakeFun(uniform(8)), 2.0, mesh=mesh)
    assert sc.sizes() == [8, 8] and np.array_equal(sc.solves[0][1], mesh)   # the mesh given is used


def test_refinement_from_an_already_solved_start(sv, monkeypatch):
    set_numerics(monkeypatch, sv, intervals=8)
    sc = Scripted(monkeypatch, sv, defects=[1e-4])
    solved = stats(True, 5, wall=1.5)
    start = FakeFun(uniform(8))
    fun, H, st = sv._attempt(theta(22, 3), start, 2.0, mesh=start.mesh, solved=solved)
    assert sc.solves == [] and fun is start and H == 2.0
    assert st["history"] == [(8, "newton", "success", 5)] and st["iterations_total"] == 5
    assert st["solve_time_total"] == 1.5


def test_refinement_halves_the_mesh_when_a_jump_fails(sv, monkeypatch):
    # cap 20 = 2 N: a failed redistributed solve at 10 falls back to the current mesh halved (20),
    # then redistributes twice at 20 and stops (40 > 20)
    set_numerics(monkeypatch, sv, intervals=10, max_intervals=20)
    sc = Scripted(monkeypatch, sv, successes=[True, False, True, True, True])
    start_mesh = uniform(10) ** 2
    fun, H, st = sv._attempt(theta(22, 3), FakeFun(start_mesh), 2.0, mesh=start_mesh)
    assert sc.sizes() == [10, 10, 20, 20, 20]
    assert np.allclose(sc.solves[2][1], bvp_mesh.halved(start_mesh))
    assert [h[2] for h in st["history"]] == ["success", "Maximum_Iterations_Exceeded", "success",
                                              "success", "success"]
    assert st["iterations_total"] == 3 + 4 + 5 + 6 + 7
    # cap 19: no halving; the failed solve is dropped and the last successful one kept
    set_numerics(monkeypatch, sv, intervals=10, max_intervals=19)
    sc = Scripted(monkeypatch, sv, successes=[True, False])
    fun, H, st = sv._attempt(theta(22, 3), FakeFun(start_mesh), 2.0, mesh=start_mesh)
    assert sc.sizes() == [10, 10] and st["success"] and fun.N == 10 and st["iterations"] == 3
    assert len(st["history"]) == 2 and st["iterations_total"] == 7


def test_refinement_stops_at_the_deadline(sv, monkeypatch, clock):
    set_numerics(monkeypatch, sv, intervals=8, max_intervals=16)
    sc = Scripted(monkeypatch, sv)
    sv._deadline = clock.t                           # reached, not passed: refine
    fun, H, st = sv._attempt(theta(22, 3), FakeFun(uniform(8)), 2.0)
    assert sc.sizes() == [8, 8, 8, 16, 16] and not st.get("time_limit")
    sc = Scripted(monkeypatch, sv)
    sv._deadline = clock.t - 1e-6                    # passed: no refinement, and it says so
    fun, H, st = sv._attempt(theta(22, 3), FakeFun(uniform(8)), 2.0)
    assert sc.sizes() == [8] and st["time_limit"] is True


# ---------------------------------------------------------------------------
# The mesh on a continuation path (_adapt_on_path)
# ---------------------------------------------------------------------------
def test_path_mesh_is_refitted_above_the_factor_only(sv, monkeypatch):
    # threshold path_defect_factor x defect_tol = 100 x 1e-3 = 0.1
    set_numerics(monkeypatch, sv, max_intervals=4000)
    sc = Scripted(monkeypatch, sv, defects=[0.1])
    f = FakeFun(uniform(10))
    st = stats()
    assert sv._adapt_on_path(theta(22, 3), f, 2.0, st)[0] is f and sc.solves == []
    sc = Scripted(monkeypatch, sv, defects=[0.2, 0.05])      # redistribution at the same N suffices
    fun, H, st2, mesh = sv._adapt_on_path(theta(22, 3), f, 2.0, st)
    assert sc.redistributions == [(10, 10)] and [s[2] for s in sc.solves] == ["newton"]
    assert fun.N == 10 and mesh is fun.mesh and H == 3.0


def test_path_mesh_doubles_when_redistribution_is_not_enough(sv, monkeypatch):
    set_numerics(monkeypatch, sv, max_intervals=20)              # 2 N = 20 is allowed
    sc = Scripted(monkeypatch, sv, defects=[0.5, 0.3, 0.01])
    fun, H, st, mesh = sv._adapt_on_path(theta(22, 3), FakeFun(uniform(10)), 2.0, stats())
    assert sc.redistributions == [(10, 10), (10, 20)] and fun.N == 20 and len(mesh) == 21
    # the redistributed solve fails: N is doubled from the unchanged solution
    sc = Scripted(monkeypatch, sv, successes=[False, True], defects=[0.5, 0.01])
    fun, H, st, mesh = sv._adapt_on_path(theta(22, 3), FakeFun(uniform(10)), 2.0, stats())
    assert sc.redistributions == [(10, 10), (10, 20)] and fun.N == 20 and st["success"]
    # 2 N above the cap: only the redistribution
    set_numerics(monkeypatch, sv, max_intervals=19)
    sc = Scripted(monkeypatch, sv, defects=[0.5, 0.3])
    fun, H, st, mesh = sv._adapt_on_path(theta(22, 3), FakeFun(uniform(10)), 2.0, stats())
    assert sc.redistributions == [(10, 10)] and fun.N == 10


# ---------------------------------------------------------------------------
# The step control of continuation (corrector scripted)
# ---------------------------------------------------------------------------
class Path:
    """predict / solve_on_mesh / _adapt_on_path fakes for continuation: the corrector's outcome
    of each step is script(i) -> (success, iterations)."""

    def __init__(self, monkeypatch, sv, script, clock=None, tick=0.0):
        self.script, self.calls, self.adapted, self.predicted = script, [], [], []
        self.clock, self.tick = clock, tick
        monkeypatch.setattr(sv, "predict", self.predict)
        monkeypatch.setattr(sv, "solve_on_mesh", self.solve_on_mesh)
        monkeypatch.setattr(sv, "_adapt_on_path", self.adapt)

    def predict(self, fun, H, th_from, th_to):
        self.predicted.append((np.array(th_from), np.array(th_to)))
        return fun, H

    def solve_on_mesh(self, th, mesh, start, Hg, method="auto"):
        ok, it = self.script(len(self.calls))
        self.calls.append((np.array(th), method, ok, it))
        if self.clock is not None:
            self.clock.t += self.tick
        return FakeFun(mesh), Hg, stats(ok, it)

    def adapt(self, th, fun, H, st):
        self.adapted.append(np.array(th))
        return fun, H, st, fun.mesh


A, B = theta(22, 10), theta(28, 10)
START = types.SimpleNamespace(fun=FakeFun(uniform(8)), H=5.0)


def s_of(th):
    """The path parameter of a point between A and B (linear in the inclination)."""
    return (th[0] - A[0]) / (B[0] - A[0])


def test_continuation_steps_grow_after_easy_successes(sv, monkeypatch):
    # ds = 1 fails; 0.5 succeeds in 3 iterations (ds -> 0.8); s_try = min(1, 0.5 + 0.8) = 1
    p = Path(monkeypatch, sv, lambda i: [(False, 20), (True, 3), (True, 3)][i])
    fun, H, st, path = sv.continuation(A, START, B)
    assert [s for s, _, _ in path] == pytest.approx([1.0, 0.5, 1.0], abs=1e-12)
    assert [s_of(c[0]) for c in p.calls] == pytest.approx([1.0, 0.5, 1.0], abs=1e-12)
    assert [s_of(t[0]) for t in p.predicted] == pytest.approx([0.0, 0.0, 0.5], abs=1e-12)
    assert st["status"] == "ok" and st["last"]["iterations"] == 3 and fun is not None
    assert [s_of(t) for t in p.adapted] == pytest.approx([0.5])          # not at s = 1
    assert [c[1] for c in p.calls] == ["newton"] * 3                       # ds > 0.02: Newton
    assert path == st["path"] and [x[1:] for x in path] == [("Maximum_Iterations_Exceeded", 20),
                                                            ("success", 3), ("success", 3)]


def test_continuation_steps_do_not_grow_after_hard_successes(sv, monkeypatch):
    # two failures: ds = 0.25; successes in 7 iterations keep it: 0.25, 0.5, 0.75, 1
    p = Path(monkeypatch, sv, lambda i: (i >= 2, 7))
    fun, H, st, path = sv.continuation(A, START, B)
    assert [s for s, _, _ in path] == pytest.approx([1.0, 0.5, 0.25, 0.5, 0.75, 1.0], abs=1e-12)
    assert st["status"] == "ok" and len(p.adapted) == 3
    # and in 6 iterations they grow: 0.25 -> 0.4 -> 0.64 -> 1
    p = Path(monkeypatch, sv, lambda i: (i >= 2, 6))
    fun, H, st, path = sv.continuation(A, START, B)
    assert [s for s, _, _ in path] == pytest.approx([1.0, 0.5, 0.25, 0.25 + 0.4, 1.0], abs=1e-12)


def test_continuation_gives_up_below_1_1024(sv, monkeypatch):
    # every step fails: tries at ds = 1, 1/2, ..., 1/1024 (11 tries), then 1/2048 < 1/1024
    p = Path(monkeypatch, sv, lambda i: (False, 20))
    fun, H, st, path = sv.continuation(A, START, B)
    assert fun is None and H is None and st["status"] == "step too small" and st["reached"] == 0.0
    assert [s for s, _, _ in path] == pytest.approx([2.0 ** -k for k in range(11)], rel=1e-12)
    # small steps go to the auto method (IPOPT on small steps): ds <= 0.02 from 1/64 on
    assert [c[1] for c in p.calls] == ["newton"] * 6 + ["auto"] * 5
    # a success at 1/4 (ds -> 0.4) and failures after it: reached 0.25
    p = Path(monkeypatch, sv, lambda i: (i == 2, 3))
    fun, H, st, path = sv.continuation(A, START, B)
    assert st["status"] == "step too small" and st["reached"] == pytest.approx(0.25)
    # tries at ds = 0.4 / 2^j for j = 0..8: 0.4 / 2^9 = 7.8e-4 < 1/1024 ends it
    assert len(path) == 3 + 9
    assert [s for s, _, _ in path][3:5] == pytest.approx([0.25 + 0.4, 0.25 + 0.2])


def test_continuation_step_cap(sv, monkeypatch):
    p = Path(monkeypatch, sv, lambda i: (False, 20))
    fun, H, st, path = sv.continuation(A, START, B, max_steps=3)
    assert fun is None and st["status"] == "too many steps (max 3)" and len(path) == 3 == len(p.calls)
    assert st["reached"] == 0.0
    p = Path(monkeypatch, sv, lambda i: (i == 1, 7))               # 1 fails, 0.5 succeeds, cap 2
    fun, H, st, path = sv.continuation(A, START, B, max_steps=2)
    assert st["status"] == "too many steps (max 2)" and st["reached"] == pytest.approx(0.5)
    p = Path(monkeypatch, sv, lambda i: (True, 3))                   # one full step is enough
    fun, H, st, path = sv.continuation(A, START, B, max_steps=1)
    assert st["status"] == "ok" and [s for s, _, _ in path] == [1.0]


def test_continuation_stops_at_the_deadline(sv, monkeypatch, clock):
    sv._deadline = clock.t + 1.0
    p = Path(monkeypatch, sv, lambda i: (i >= 1, 7), clock=clock, tick=0.5)
    fun, H, st, path = sv.continuation(A, START, B)
    # steps at t = 0 (s_try 1: fails), 0.5 (0.5: succeeds), 1.0 = the deadline: still allowed
    # (0.5 + 0.5 = 1: succeeds); ok
    assert st["status"] == "ok" and len(path) == 3
    sv._deadline = clock.t + 0.9
    p = Path(monkeypatch, sv, lambda i: (i >= 1, 7), clock=clock, tick=0.5)
    fun, H, st, path = sv.continuation(A, START, B)
    assert fun is None and st["status"] == "time limit (120 s) reached"
    assert len(path) == 2 and st["reached"] == pytest.approx(0.5) and st["path"] == path


# ---------------------------------------------------------------------------
# Cold starts, warm starts and the hopeless budget in _solve (everything below _solve scripted)
# ---------------------------------------------------------------------------
class FakeSolution:
    verdicts = []                      # converged flags of the next finalize() calls

    def __init__(self):
        self.converged, self.outcome, self.message, self.failed_checks = False, "not_run", "", ()
        self.finalized, self.fun, self.stats = 0, None, {}

    @classmethod
    def failure(cls, theta, solver, outcome, message, wall):
        s = cls()
        s.theta, s.outcome, s.message, s.wall_time_s = theta, outcome, message, wall
        return s

    @classmethod
    def from_mesh(cls, theta, fun, H, solver, stats):
        s = cls()
        s.theta, s.fun, s.H, s.stats = np.array(theta), fun, H, stats
        return s

    def finalize(self):
        self.finalized += 1
        ok = FakeSolution.verdicts.pop(0) if FakeSolution.verdicts else True
        self.converged = ok
        self.outcome = "converged" if ok else "not_verified"
        self.failed_checks = () if ok else ("defect",)
        self.message = "converged and verified" if ok else "failed verification"


class Cold:
    """anchor / continuation / _attempt / _beyond_dense_core fakes for _solve."""

    def __init__(self, monkeypatch, sv, anchors=None, continuations=None, hopeless=None, clock=None,
                 tick=0.0):
        self.sv, self.anchors, self.continuations = sv, anchors or {}, list(continuations or [])
        self.anchor_calls, self.cont_calls, self.attempts = [], [], []
        self.clock, self.tick = clock, tick
        FakeSolution.verdicts = []
        monkeypatch.setattr(solver_mod, "Solution", FakeSolution)
        monkeypatch.setattr(sv, "anchor", self.anchor)
        monkeypatch.setattr(sv, "continuation", self.continuation)
        monkeypatch.setattr(sv, "_attempt", self.attempt)
        monkeypatch.setattr(sv, "_beyond_dense_core", lambda th: hopeless)

    def anchor(self, th, incl, hold, how="guess"):
        self.anchor_calls.append((how, round(incl, 9), hold, self.sv._deadline))
        if self.clock is not None:
            self.clock.t += self.tick
        r = self.anchors.get((how, round(incl, 9), hold))
        if isinstance(r, Exception):
            raise r
        if r is None:
            return None
        th_a = np.array(th, float)
        th_a[0], th_a[IH] = math.radians(incl), hold
        return th_a, FakeFun(uniform(8)), 4.0, stats(True, r)

    def continuation(self, th_from, sol_from, th_to):
        self.cont_calls.append((np.array(th_from), np.array(th_to)))
        r = self.continuations.pop(0) if self.continuations else "ok"
        if r == "ok":
            i = len(self.cont_calls)
            path = [(0.5, "success", i), (1.0, "success", i + 1)]
            return FakeFun(uniform(8 + i)), 5.0, {"status": "ok", "path": path, "last": stats(True, i + 1)}, path
        path = [(1.0, "Maximum_Iterations_Exceeded", 20), (0.5, "success", 3)]
        return None, None, {"status": r, "path": path, "reached": 0.5}, path

    def attempt(self, th, fun, H, mesh=None, solved=None):
        self.attempts.append((fun, mesh, solved))
        return fun, H, {"success": True, "iterations": 2, "iterations_total": 2, "history": []}


def deg(th):
    return round(math.degrees(th[0]), 9)


def test_cold_start_goes_first_in_inclination_then_in_holdup(sv, monkeypatch):
    # 28 deg, hold-up 5: the guess at the case fails; the guess at (22 deg, hold-up 10) is continued
    # to (28, 10), then to (28, 5)
    c = Cold(monkeypatch, sv, anchors={("guess", 22.0, 10.0): 4})
    sol = sv.solve(theta(28, 5))
    assert [a[:3] for a in c.anchor_calls] == [("guess", 28.0, 5.0), ("guess", 22.0, 10.0)]
    assert [(deg(a), a[IH], deg(b), b[IH]) for a, b in c.cont_calls] == [(22.0, 10.0, 28.0, 10.0),
                                                                        (28.0, 10.0, 28.0, 5.0)]
    assert sol.converged and sol.finalized == 1
    p1 = [(0.5, "success", 1), (1.0, "success", 2)]
    p2 = [(0.5, "success", 2), (1.0, "success", 3)]
    assert sol.stats["continuation_path"] == p1 + p2 and sol.stats["continuation_steps"] == 4
    fun, mesh, solved = c.attempts[0]
    assert mesh is fun.mesh and fun.N == 10 and solved["iterations"] == 3   # the last leg's solve
    assert sv._deadline is None                                            # reset after the solve


def test_cold_start_single_legs(sv, monkeypatch):
    # the guess at (22, 10) for (28, 10): only the inclination differs, one leg
    c = Cold(monkeypatch, sv, anchors={("guess", 22.0, 10.0): 4})
    sv.solve(theta(28, 10))
    assert [(deg(a), a[IH], deg(b), b[IH]) for a, b in c.cont_calls] == [(22.0, 10.0, 28.0, 10.0)]
    # a shot start at (28, 3) for (28, 5): continued in hold-up alone (only guesses go in two legs)
    c = Cold(monkeypatch, sv, anchors={("shoot", 28.0, 3.0): 4})
    sol = sv.solve(theta(28, 5))
    assert [a[:3] for a in c.anchor_calls] == [("guess", 28.0, 5.0), ("guess", 22.0, 10.0),
                                               ("guess", 22.0, 3.0), ("shoot", 28.0, 3.0)]
    assert [(deg(a), a[IH], deg(b), b[IH]) for a, b in c.cont_calls] == [(28.0, 3.0, 28.0, 5.0)]
    assert sol.stats["continuation_steps"] == 2
    # the guess at the case itself: no continuation at all
    c = Cold(monkeypatch, sv, anchors={("guess", 22.0, 10.0): 4})
    sol = sv.solve(theta(22, 10))
    assert c.cont_calls == [] and sol.stats["continuation_path"] == [] and c.attempts[0][2]["iterations"] == 4


def test_a_failed_leg_moves_on_to_the_next_start(sv, monkeypatch):
    c = Cold(monkeypatch, sv, anchors={("guess", 22.0, 10.0): 4, ("guess", 22.0, 3.0): 5},
             continuations=["step too small", "ok", "ok"])
    sol = sv.solve(theta(28, 5))
    assert [a[:3] for a in c.anchor_calls][1:] == [("guess", 22.0, 10.0), ("guess", 22.0, 3.0)]
    assert len(c.cont_calls) == 3 and sol.converged
    # the path of the start that worked only
    assert sol.stats["continuation_steps"] == 4


def test_warm_start_falls_back_to_a_cold_start_by_default(sv, monkeypatch):
    warm = types.SimpleNamespace(theta=theta(22, 10), fun=FakeFun(uniform(8)), H=5.0)
    c = Cold(monkeypatch, sv, anchors={("guess", 25.0, 10.0): 4}, continuations=["step too small"])
    sol = sv.solve(theta(25, 10), warm=warm)
    assert sol.converged and [a[:3] for a in c.anchor_calls] == [("guess", 25.0, 10.0)]
    c = Cold(monkeypatch, sv, anchors={("guess", 25.0, 10.0): 4}, continuations=["step too small"])
    sol = sv.solve(theta(25, 10), warm=warm, cold_fallback=False)
    assert sol.outcome == "continuation_failed" and c.anchor_calls == []
    assert "reached path parameter 0.500 of 1 in 2 steps" in sol.message and "a fold" in sol.message
    c = Cold(monkeypatch, sv, continuations=["ok"])
    sol = sv.solve(theta(25, 10), warm=warm)
    assert sol.converged and c.anchor_calls == [] and sol.stats["continuation_steps"] == 2


def test_hopeless_cold_start_has_the_short_budget(sv, monkeypatch, clock):
    # eq. (26) rules out a dense core at 40 deg: only the shooting starts, with the deadline at
    # t_start + 10 s (the documented budget), not t_start + time_limit_s
    ex = {"text": "no dense steady flow is expected here", "homogeneous_max_inclination_deg": 34.8}
    c = Cold(monkeypatch, sv, hopeless=ex, clock=clock, tick=0.25)
    t0 = clock.t
    sol = sv.solve(theta(40, 8))
    assert [a[:3] for a in c.anchor_calls] == [("shoot", 40.0, 3.0), ("shoot", 40.0, 6.0), ("shoot", 40.0, 8.0)]
    assert {a[3] for a in c.anchor_calls} == {t0 + 10.0}
    assert sol.outcome == "no_start" and "Beyond 34.8 deg not even a dilute flow" in sol.message
    assert "(budget 10 s)" in sol.message and "no shooting root" in sol.message
    assert sol.wall_time_s == pytest.approx(0.75)
    # a time limit below the budget is kept
    set_numerics(monkeypatch, sv, time_limit_s=4.0)
    c = Cold(monkeypatch, sv, hopeless=ex, clock=clock)
    t0 = clock.t
    sv.solve(theta(40, 8))
    assert {a[3] for a in c.anchor_calls} == {t0 + 4.0}


def test_a_thin_cold_start_tries_every_start_within_the_short_budget(sv, monkeypatch, clock):
    c = Cold(monkeypatch, sv, clock=clock)
    t0 = clock.t
    sol = sv.solve(theta(25, 0.3))
    assert [a[0] for a in c.anchor_calls] == ["guess", "guess", "guess", "shoot", "shoot", "shoot"]
    assert {a[3] for a in c.anchor_calls} == {t0 + 10.0}
    assert sol.outcome == "no_start" and "Within the budget of 10 s for such cases" in sol.message
    assert "less than one close-packed monolayer" in sol.message
    assert "dense-flow starts were therefore not tried" not in sol.message
    # hold-up 0.7: above a monolayer, the full limit
    c = Cold(monkeypatch, sv, clock=clock)
    t0 = clock.t
    sol = sv.solve(theta(25, 0.7))
    assert {a[3] for a in c.anchor_calls} == {t0 + 120.0} and sol.outcome == "no_start"


def test_the_cold_start_checks_the_deadline_between_starts(sv, monkeypatch, clock):
    # time limit 5 s; each failed start takes 2.5 s: the third start begins at the deadline
    # itself (allowed), the fourth after it
    set_numerics(monkeypatch, sv, time_limit_s=5.0)
    c = Cold(monkeypatch, sv, clock=clock, tick=2.5)
    t0 = clock.t
    sol = sv.solve(theta(28, 5))
    assert len(c.anchor_calls) == 3 and sol.outcome == "time_limit"
    assert sol.message.startswith("time limit of 5 s (numerics.time_limit_s) reached: cold start: "
                                  "dense-core guess at (28 deg, hold-up 5): Newton did not converge; ")
    assert sol.wall_time_s == pytest.approx(clock.t - t0) == 7.5


def test_shooting_stopped_by_the_deadline(sv, monkeypatch, clock):
    c = Cold(monkeypatch, sv, anchors={("shoot", 28.0, 3.0): gs.ShootingTimeout()}, clock=clock, tick=1.0)
    sol = sv.solve(theta(28, 5))
    assert sol.outcome == "time_limit" and len(c.anchor_calls) == 4
    assert sol.message.endswith("shooting at (28 deg, hold-up 3): stopped by the time limit. Try a warm "
                                "start from a converged neighbour, or raise numerics.time_limit_s.")
    assert sol.wall_time_s == pytest.approx(4.0)
    ex = {"text": "no dense steady flow is expected here", "homogeneous_max_inclination_deg": 34.8}
    c = Cold(monkeypatch, sv, anchors={("shoot", 33.0, 3.0): gs.ShootingTimeout()}, hopeless=ex)
    sol = sv.solve(theta(33, 5))
    assert sol.outcome == "no_start" and "shooting at (33 deg, hold-up 3): stopped by the time limit" in sol.message
    assert "Beyond" not in sol.message                          # 33 < 34.8


def test_hopeless_message_names_the_homogeneous_bound_only_above_it(sv, monkeypatch, clock):
    monkeypatch.setattr(solver_mod, "Solution", FakeSolution)
    th = theta(36, 5)
    at = math.degrees(float(mdl.unpack_parameters(th)["inclination_rad"]))
    t0 = clock.t
    clock.t += 2.0
    for homog, beyond in ((35.0, True), (at, False), (40.0, False), (None, False), (math.inf, False)):
        ex = {"text": "t", "homogeneous_max_inclination_deg": homog}
        sol = sv._hopeless_failure(th, ["a", "b"], ex, t0)
        assert ("not even a dilute flow" in sol.message) is beyond, homog
        assert sol.outcome == "no_start" and sol.wall_time_s == pytest.approx(2.0)
        assert sol.message.endswith("found none: a; b.")
    sol = sv._hopeless_failure(th, [], {"text": "t", "thin": True}, t0)
    assert "no start was tried" in sol.message and "Within the budget of 10 s" in sol.message


def test_a_solve_out_of_time_in_refinement_is_a_time_limit(sv, monkeypatch):
    c = Cold(monkeypatch, sv, anchors={("guess", 22.0, 10.0): 4})
    monkeypatch.setattr(sv, "_attempt", lambda th, fun, H, mesh=None, solved=None:
                        (fun, H, {"success": False, "time_limit": True, "iterations": 1}))
    FakeSolution.verdicts = [False]
    sol = sv.solve(theta(22, 10))
    assert sol.outcome == "time_limit" and "the solve stopped on 8 intervals; " in sol.message


# ---------------------------------------------------------------------------
# The re-solve of an unverified solution (_refine_unverified)
# ---------------------------------------------------------------------------
def unverified(n=10, checks=("reintegration",), outcome="not_verified"):
    s = FakeSolution()
    s.outcome, s.failed_checks, s.converged = outcome, checks, False
    s.fun, s.H, s.message = FakeFun(uniform(n) ** 2), 3.0, "failed verification"
    return s


def test_unverified_solution_is_resolved_on_halved_meshes(sv, monkeypatch):
    monkeypatch.setattr(solver_mod, "Solution", FakeSolution)
    set_numerics(monkeypatch, sv, max_intervals=40)
    sc = Scripted(monkeypatch, sv, iterations=lambda i: 4 + i)
    FakeSolution.verdicts = [False, True]
    sol0 = unverified(10)
    path = [(1.0, "success", 2)]
    st = {"success": True, "iterations_total": 7, "history": [(10, "newton", "success", 7)],
          "continuation_steps": 1, "continuation_path": path}
    sol = sv._refine_unverified(theta(22, 3), sol0, st)
    assert sc.sizes() == [20, 40] and [s[2] for s in sc.solves] == ["newton", "newton"]
    assert np.allclose(sc.solves[0][1], bvp_mesh.halved(sol0.fun.mesh))
    assert sol.converged and sol.fun.N == 40
    assert sol.stats["iterations_total"] == 7 + 4 + 5
    assert sol.stats["history"] == [(10, "newton", "success", 7), (20, "newton", "success", 4),
                                    (40, "newton", "success", 5)]
    assert sol.stats["continuation_steps"] == 1 and sol.stats["continuation_path"] == path
    # without earlier totals in the stats: the sum is the re-solve's iterations alone
    sc = Scripted(monkeypatch, sv, iterations=lambda i: 4)
    FakeSolution.verdicts = [True]
    sol = sv._refine_unverified(theta(22, 3), unverified(10), {"success": True})
    assert sol.stats["iterations_total"] == 4 and sol.stats["history"] == [(20, "newton", "success", 4)]
    assert sol.stats["continuation_steps"] == 0 and sol.stats["continuation_path"] == []


def test_unverified_resolve_respects_max_intervals(sv, monkeypatch):
    monkeypatch.setattr(solver_mod, "Solution", FakeSolution)
    for cap, sizes in ((20, [20]), (25, [20]), (39, [20]), (40, [20, 40]), (19, [])):
        set_numerics(monkeypatch, sv, max_intervals=cap)
        sc = Scripted(monkeypatch, sv)
        FakeSolution.verdicts = [False, False]
        sol = sv._refine_unverified(theta(22, 3), unverified(10), {"success": True})
        assert sc.sizes() == sizes, cap
        assert not sol.converged and sol.outcome == "not_verified"
        tried = "; ".join([f"{n} intervals: success" for n in sizes]
                          + ([f"not past numerics.max_intervals = {cap}"] if len(sizes) < 2 else []))
        assert sol.message == f"failed verification (re-solved with every interval halved: {tried})", cap


def test_unverified_resolve_stops_on_a_failed_solve_and_at_the_deadline(sv, monkeypatch, clock):
    monkeypatch.setattr(solver_mod, "Solution", FakeSolution)
    sc = Scripted(monkeypatch, sv, successes=[False])
    sol0 = unverified(10)
    sol = sv._refine_unverified(theta(22, 3), sol0, {"success": True})
    assert sol is sol0 and sc.sizes() == [20]
    assert sol.message == "failed verification (re-solved with every interval halved: 20 intervals: " \
                          "Maximum_Iterations_Exceeded)"
    sc = Scripted(monkeypatch, sv)
    sv._deadline = clock.t - 1.0
    sol = sv._refine_unverified(theta(22, 3), unverified(10), {"success": True})
    assert sc.sizes() == [] and sol.message.endswith("(re-solved with every interval halved: skipped: "
                                                     "time limit reached)")


def test_only_discretisation_failures_of_a_solved_case_are_resolved(sv, monkeypatch):
    monkeypatch.setattr(solver_mod, "Solution", FakeSolution)
    cases = [(unverified(checks=("defect",)), {"success": False}),
             (unverified(checks=("defect",), outcome="solver_failed"), {"success": True}),
             (unverified(checks=()), {"success": True}),
             (unverified(checks=("defect", "nlp_residual")), {"success": True}),
             (unverified(checks=("physical_range",)), {"success": True})]
    for sol0, st in cases:
        sc = Scripted(monkeypatch, sv)
        sol = sv._refine_unverified(theta(22, 3), sol0, st)
        assert sol is sol0 and sc.solves == [] and sol.message == "failed verification", sol0.failed_checks
    sc = Scripted(monkeypatch, sv)
    FakeSolution.verdicts = [True]
    sol = sv._refine_unverified(theta(22, 3), unverified(checks=tuple(InclineSolver.DISCRETISATION_CHECKS)),
                                {"success": True})
    assert sol.converged and sc.sizes() == [20]
    # no halving allowed: nothing tried, nothing added to the message
    sc = Scripted(monkeypatch, sv)
    sol0 = unverified()
    assert sv._refine_unverified(theta(22, 3), sol0, {"success": True}, max_halvings=0).message == \
        "failed verification" and sc.solves == []


# ---------------------------------------------------------------------------
# Cold-start candidates and anchors
# ---------------------------------------------------------------------------
def test_anchor_candidates_follow_the_documented_order(sv):
    # the guess at the case, at (22 deg, hold-up 10), at (22, anchor hold-up 3), shooting at
    # (case, 3), (case, 6) and, for hold-ups up to 12, at the case's own hold-up; no repeats
    c = sv.anchor_candidates(theta(28, 5))
    assert [(h, round(i, 9), v) for h, i, v in c] == [
        ("guess", 28.0, 5.0), ("guess", 22.0, 10.0), ("guess", 22.0, 3.0),
        ("shoot", 28.0, 3.0), ("shoot", 28.0, 6.0), ("shoot", 28.0, 5.0)]
    c = sv.anchor_candidates(theta(20, 10))          # below 22 deg: the anchor is the case's inclination
    assert [(h, round(i, 9), v) for h, i, v in c] == [
        ("guess", 20.0, 10.0), ("guess", 20.0, 3.0), ("shoot", 20.0, 3.0), ("shoot", 20.0, 6.0),
        ("shoot", 20.0, 10.0)]
    c = sv.anchor_candidates(theta(25, 20))
    assert [x[0] for x in c] == ["guess"] * 3 + ["shoot"] * 2


def test_anchor_uses_the_guess_with_newton_and_shooting_with_the_deadline(sv, monkeypatch):
    seen = []

    def dense(th, opts, tn):
        seen.append(("dense", np.array(th)))
        return np.ones((6, len(tn))), 7.0

    def shoot(th, opts, tn, n_steps=600, deadline=None):
        seen.append(("shoot", np.array(th), deadline))
        return np.ones((6, len(tn))), 7.0
    monkeypatch.setattr(gs, "dense_core_guess", dense)
    monkeypatch.setattr(gs, "shooting_guess", shoot)
    result = {"ok": True}

    def from_profile(th, build, method="auto"):
        build(np.array([0.0, 1.0]))
        seen.append(("method", method))
        return FakeFun(uniform(4)), 7.5, stats(result["ok"])
    monkeypatch.setattr(sv, "solve_from_profile", from_profile)
    th_a, fun, H, st = sv.anchor(theta(28, 5), 22.0, 10.0, "guess")
    assert seen[0][0] == "dense" and seen[1] == ("method", "newton")
    assert th_a[0] == pytest.approx(math.radians(22.0)) and th_a[IH] == 10.0 and H == 7.5
    assert np.array_equal(th_a[2:], theta(28, 5)[2:])
    seen.clear()
    sv._deadline = 1234.5
    sv.anchor(theta(28, 5), 28.0, 3.0, "shoot")
    assert seen[0][0] == "shoot" and seen[0][2] == 1234.5 and seen[1] == ("method", "auto")
    result["ok"] = False
    assert sv.anchor(theta(28, 5), 28.0, 3.0, "shoot") is None


# ---------------------------------------------------------------------------
# One real (small) solve: the start of a solve on another mesh
# ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def small():
    s = InclineSolver(ind.smoothed_options(), numerics=Numerics(intervals=16))
    th = theta(22, 4)
    th_a, fun, H, st = s.anchor(th, 22.0, 4.0, "guess")
    assert st["success"] and fun.N == 16
    return s, th, fun, H


def test_a_start_on_another_mesh_is_interpolated(small):
    s, th, fun, H = small
    fine = bvp_mesh.halved(fun.mesh)
    f2, H2, st = s.solve_on_mesh(th, fine, fun, H, method="newton")
    assert st["success"] and f2.N == 32 and np.array_equal(f2.mesh, fine)
    assert abs(H2 - H) < 1e-3 * H                 # the same depth to the discretisation error
    # on its own mesh the start is the discrete solution already: at most one Newton step
    f3, H3, st3 = s.solve_on_mesh(th, fun.mesh, fun, H, method="newton")
    assert st3["success"] and st3["iterations"] <= 1 and abs(H3 - H) < 1e-9 * H
    # a start of another degree on the same mesh is resampled onto the new collocation nodes
    s2 = InclineSolver(ind.smoothed_options(), numerics=Numerics(intervals=16, degree=2))
    f4, H4, st4 = s2.solve_on_mesh(th, fun.mesh, fun, H, method="newton")
    assert fun.K == 3 and f4.K == 2 and st4["success"] and abs(H4 - H) < 1e-3 * H
    err, per_state = s.defect_per_interval(fun, H, th, st["x_scale"])
    assert err.shape == (16,) and per_state.shape == (6, 16) and np.allclose(err, per_state.max(axis=0))


def test_shooting_anchors_get_a_positive_number_of_steps(sv, monkeypatch):
    # guess.shooting_guess scans in the hold-up coordinate with steps V / n_steps: a shot start
    # needs n_steps >= 1 at every hold-up a case can have (docs/inputs.md: (0, 1000]), thin ones included
    seen = []
    monkeypatch.setattr(gs, "shooting_guess", lambda th, opts, tn, n_steps=600, deadline=None:
                        seen.append(n_steps))
    monkeypatch.setattr(sv, "solve_from_profile", lambda th, build, method="auto": (build(None), None, None))
    for hold in (1e-3, 0.3, 1.0, 1.99, 3.0, 40.0, 1000.0):
        assert sv.anchor(theta(25, hold), 25.0, hold, "shoot") is None
    assert len(seen) == 7 and all(isinstance(n, int) and n >= 1 for n in seen), seen
