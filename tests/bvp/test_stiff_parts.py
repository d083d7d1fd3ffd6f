"""The parts of the generic core (kinetic_bvp.bvp: mesh, error, newton, driver) one by one: the documented formulas of the error estimate and the
mesh selection checked on small inputs against a hand computation (the formula of the module
docstring typed again here), the Cash problems' exact solutions against their ODE and boundary
values at large eps as well, the bookkeeping of one collocation solve, and statuses and verbose
output produced on purpose on small problems.

Expected values come from: the docstrings' formulas retyped, closed forms (exact solutions,
sech^2 = 1/cosh^2, the Bratu fold lambda_c = 3.5138...), finite differences, and the solver's
own rules stated in its docstrings (never a number printed by the code).
"""
import dataclasses
import math
import re
import sys
import time

import casadi as ca
import numpy as np
import pytest

from kinetic_bvp.bvp import driver as S
from kinetic_bvp.bvp import problems as PR
from kinetic_bvp.bvp.continuation import Path
from kinetic_bvp.bvp.newton import SolvePolicy
from kinetic_bvp.bvp.collocation import collocation_matrices
from kinetic_bvp.bvp.mesh import MeshFunction, mesh_nodes
from kinetic_bvp.bvp.problem import BVP
from kinetic_bvp.bvp.driver import solve_generic
from kinetic_bvp.bvp.error import richardson_estimate, scaled_error
from kinetic_bvp.bvp.mesh import halved, limit_ratio, monitor, predicted_intervals, sample_points, select_mesh
from kinetic_bvp.bvp.newton import Workspace
from kinetic_bvp.bvp.problems import BURGERS_SHOCK, PROBLEMS
from kinetic_bvp.bvp.result import GenericResult

TAU3 = collocation_matrices(3, "legendre")[0]


def mesh_function(funcs, mesh, tau=TAU3):
    """The piecewise polynomial through funcs (t -> value) at the nodes of mesh."""
    mesh = np.asarray(mesh, float)
    tn = mesh_nodes(mesh, tau)
    vals = np.vstack([f(tn) for f in funcs])
    return MeshFunction(mesh, np.asarray(tau), vals[:, :-1], vals[:, -1])


# polynomials of degree <= 3: reproduced exactly by a K = 3 mesh function
CUBIC = (lambda t: t ** 3 - 0.5 * t, lambda t: 0.25 - t ** 2)
MESH = np.array([0.0, 0.1, 0.3, 0.35, 0.6, 1.0])


# ---------------------------------------------------------------------------
# GenericResult
# ---------------------------------------------------------------------------
def test_result_properties():
    fun = mesh_function(CUBIC, MESH)
    ok = GenericResult(status=0, message="", fun=fun, p=np.zeros(0), theta=np.zeros(1), tol=1e-6,
                       history=[{"iterations": 3}, {"iterations": -1}, {"iterations": 0}, {"iterations": 2}])
    assert ok.success is True
    assert ok.n_intervals == 5
    # "Newton (and IPOPT) iterations of all the solves": a -1 (count unknown) counts as none
    assert ok.iterations == 5
    bad = GenericResult(status=3, message="", fun=None, p=np.zeros(0), theta=np.zeros(1), tol=1e-6)
    assert bad.success is False and bad.n_intervals == 0 and bad.iterations == 0


# ---------------------------------------------------------------------------
# error measure and estimate
# ---------------------------------------------------------------------------
def test_halved_and_sample_points():
    assert np.array_equal(halved([0.0, 0.2, 1.0]), [0.0, 0.1, 0.2, 0.6, 1.0])
    np.testing.assert_allclose(sample_points([0.0, 0.25, 1.0], 3),
                               [[0.0, 0.125, 0.25], [0.25, 0.625, 1.0]], rtol=0, atol=1e-15)


def _hand_scaled_error(mesh, a, b, n_sample):
    """max_j max_s |a_j - b_j| / (1 + max_s |b_j|) per interval, s evenly spaced, ends included."""
    out = []
    for lo, hi in zip(mesh[:-1], mesh[1:]):
        t = np.array([lo + (hi - lo) * k / (n_sample - 1) for k in range(n_sample)])
        A, B = a(t), b(t)
        out.append(max(np.max(np.abs(A[j] - B[j])) / (1.0 + np.max(np.abs(B[j]))) for j in range(len(A))))
    return np.array(out)


def test_scaled_error_and_richardson_estimate():
    fun = mesh_function(CUBIC, MESH)
    exact_a = lambda t: np.vstack([f(t) for f in CUBIC])                       # noqa: E731
    ref = lambda t: np.vstack([np.sin(3 * t) + 2.0, -3.0 * np.cos(t)])        # noqa: E731
    # the piecewise cubic reproduces the cubics (round-off only): 1e-12 relative
    np.testing.assert_allclose(scaled_error(fun, ref, 9), _hand_scaled_error(MESH, exact_a, ref, 9),
                               rtol=1e-12)
    np.testing.assert_allclose(scaled_error(fun, ref, 4), _hand_scaled_error(MESH, exact_a, ref, 4),
                               rtol=1e-12)
    # |x_h - x_h/2| / (1 - 2^-(K+1)): the factor 16/15 for K = 3
    fine = mesh_function((lambda t: t ** 2, lambda t: 1.0 - t), halved(MESH))
    exact_f = lambda t: np.vstack([t ** 2, 1.0 - t])                          # noqa: E731
    np.testing.assert_allclose(richardson_estimate(fun, fine, 9),
                               _hand_scaled_error(MESH, exact_a, exact_f, 9) * 16.0 / 15.0, rtol=1e-12)


# ---------------------------------------------------------------------------
# mesh selection
# ---------------------------------------------------------------------------
def _hand_monitor(fun):
    """The docstring's monitor: K-th derivative of each interval's interpolant (least squares through
    its K+1 nodes = interpolation), jumps over the midpoint distance, the larger neighbour, scaled."""
    K, N = fun.K, fun.N
    nx = fun.Z.shape[0]
    h = np.diff(fun.mesh)
    Zb = fun.Z.reshape(nx, N, K + 1)
    DK = np.array([[np.polyfit(fun.tau, Zb[j, i], K)[0] * math.factorial(K) / h[i] ** K for i in range(N)]
                   for j in range(nx)])
    rho = np.zeros(N)
    for i in range(N):
        vals = []
        for j in range(nx):
            slopes = [abs(DK[j, k + 1] - DK[j, k]) / (0.5 * (h[k] + h[k + 1])) for k in (i - 1, i)
                      if 0 <= k < N - 1]
            vals.append((max(slopes) / (1.0 + np.max(np.abs(Zb[j, i])))) ** (1.0 / (K + 1)))
        rho[i] = max(vals)
    return rho


SMOOTH = (lambda t: np.exp(2.0 * t), lambda t: np.sin(5.0 * t))


def test_monitor_against_hand_computation():
    fun = mesh_function(SMOOTH, MESH)
    # polyfit of K+1 points on [0, 1] vs the code's divided differences: round-off, 1e-8 relative
    np.testing.assert_allclose(monitor(fun), _hand_monitor(fun), rtol=1e-8)
    # x = t^4 on a uniform mesh (K = 3): the interpolant's 3rd derivative is 3! times the sum of the
    # nodes, its jumps over h are exactly 4! everywhere, so rho = (24 / (1 + max_nodes t^4))^(1/4)
    u = mesh_function((lambda t: t ** 4,), np.linspace(0, 1, 5))
    tn = mesh_nodes(u.mesh, TAU3)[:-1].reshape(4, 4)
    np.testing.assert_allclose(monitor(u), (24.0 / (1.0 + np.max(tn ** 4, axis=1))) ** 0.25, rtol=1e-8)
    # one interval: no neighbours to estimate x^(K+1) from
    one = mesh_function(SMOOTH, [0.0, 1.0])
    assert np.array_equal(monitor(one), [0.0])


def test_limit_ratio_splits_in_halves():
    assert np.array_equal(limit_ratio([0.0, 0.25, 1.0], 2.0), [0.0, 0.25, 0.625, 1.0])
    assert np.array_equal(limit_ratio([0.0, 0.75, 1.0], 2.0), [0.0, 0.375, 0.75, 1.0])
    assert np.array_equal(limit_ratio([0.0, 0.5, 1.0], 2.0), [0.0, 0.5, 1.0])
    m = limit_ratio(np.array([0.0, 0.01, 0.02, 1.0]), 3.0)
    h = np.diff(m)
    assert np.all(h[1:] <= 3 * h[:-1]) and np.all(h[:-1] <= 3 * h[1:])
    assert set([0.0, 0.01, 0.02, 1.0]) <= set(m)


def _hand_equidistribute(mesh, rho, n):
    """New mesh points carrying equal shares of int max(rho, 5 % of its mean) dt."""
    h = np.diff(mesh)
    dens = np.maximum(rho, 0.05 * np.sum(rho * h) / np.sum(h))
    cum = np.concatenate([[0.0], np.cumsum(dens * h)])
    out = np.interp(np.linspace(0, cum[-1], n + 1), cum, mesh)
    out[0], out[-1] = mesh[0], mesh[-1]
    return out


@pytest.mark.parametrize("degree", [1, 3])
def test_select_mesh_equidistributes_the_monitor(degree):
    tau = collocation_matrices(degree, "legendre")[0]
    fun = mesh_function(SMOOTH, MESH, tau)
    rho = monitor(fun)
    for n in (6, 12):
        # equidistribution reproduced to round-off (1e-12 absolute on [0, 1]), then the factor-2 grading
        np.testing.assert_allclose(select_mesh(fun, n), limit_ratio(_hand_equidistribute(MESH, rho, n)),
                                   rtol=0, atol=1e-12)


def test_predicted_intervals_formula():
    fun = mesh_function(SMOOTH, MESH)
    rho, h, q = monitor(fun), np.diff(MESH), 4
    E = np.array([1e-5, 3e-4, 2e-6, 7e-5, 1e-5])
    for tol, safety in ((1e-6, 4.0), (1e-8, 2.0)):
        C = E.max() / np.max((h * rho) ** q)
        expected = math.ceil(np.sum(h * rho) * (C * safety / tol) ** (1.0 / q))
        assert predicted_intervals(fun, E, tol, safety) == expected
    # no estimate of x^(K+1) (one interval): keep N
    one = mesh_function(SMOOTH, [0.0, 1.0])
    assert predicted_intervals(one, np.array([1e-3]), 1e-6) == 1


# ---------------------------------------------------------------------------
# start and continuation path
# ---------------------------------------------------------------------------
def test_start_from_a_callable_is_a_uniform_mesh():
    start = S._as_start(lambda t: np.vstack([t, 2 * t]), 8, TAU3)
    assert np.array_equal(start.mesh, np.linspace(0, 1, 9))
    np.testing.assert_allclose(start(np.array([0.3, 1.0])), [[0.3, 1.0], [0.6, 2.0]], atol=1e-14)
    assert S._as_start(start, 3, TAU3) is start
    res = GenericResult(status=0, message="", fun=start, p=np.zeros(0), theta=np.zeros(1), tol=1.0)
    assert S._as_start(res, 3, TAU3) is start


def test_path_geometric_or_linear():
    at = Path([0.1, -1.0, 0.0, 2.0], [1e-4, 1.0, 3.0, 2.0])
    span = at.span
    np.testing.assert_allclose(at(0.0), [0.1, -1.0, 0.0, 2.0], rtol=1e-14)
    np.testing.assert_allclose(at(1.0), [1e-4, 1.0, 3.0, 2.0], rtol=1e-14)
    # geometric for a same-sign component: the midpoint is the geometric mean; linear otherwise
    np.testing.assert_allclose(at(0.5), [math.sqrt(0.1 * 1e-4), 0.0, 1.5, 2.0], rtol=1e-12)
    np.testing.assert_allclose(at(1.0 / 3.0)[0], 1e-2, rtol=1e-12)
    assert span == pytest.approx(math.log(1000.0), rel=1e-14)
    assert Path([-1.0], [1.0]).span == 0.0


# ---------------------------------------------------------------------------
# one collocation solve: the bookkeeping
# ---------------------------------------------------------------------------
def _line_bvp(f2=lambda x, p, th: 0.0 * th[0]):
    # y'' = 0, y(0) = 0, y(1) = 1: y = t (any degree reproduces it)
    return BVP(n_x=2, n_p=0, n_theta=1, f=lambda x, p, th: [x[1], f2(x, p, th)],
               bc_a=lambda x, p, th: [x[0]], bc_b=lambda x, p, th: [x[0] - 1.0])


LINE = _line_bvp()


def test_start_values_are_taken_as_given():
    # newton_max_iter = 0 returns the starting point: what solve_on_mesh built from ``start``
    ws = Workspace(LINE, policy=SolvePolicy(newton_max_iter=0))
    start = mesh_function((lambda t: t ** 2 - 0.5 * t, lambda t: 0.75 - t), [0.0, 0.3, 0.5, 1.0])
    t0 = time.perf_counter()
    f, p, info = ws.solve_on_mesh([1.0], start.mesh, start, [], method="newton")
    elapsed = time.perf_counter() - t0
    # on its own mesh, the node values as they are (values <= 1: the variable scale is 1, exact)
    assert np.array_equal(f.node_values(), start.node_values())
    assert not info["success"]
    # the solver's own reason, in the status and the attempts list
    assert "max_iter" in info["status"]
    assert [a[:3] for a in info["attempts"]] == [("newton", info["status"], 0)]
    assert 0.0 <= info["wall_time_s"] <= elapsed
    # another mesh of the same N: the start is interpolated there, and the end value is x(1)
    other = np.array([0.0, 0.2, 0.7, 1.0])
    f, p, info = ws.solve_on_mesh([1.0], other, start, [], method="newton")
    tn = mesh_nodes(other, TAU3)
    np.testing.assert_allclose(f.node_values(), start(tn), rtol=0, atol=1e-14)
    np.testing.assert_allclose(f.x_end, [0.5, -0.25], rtol=0, atol=1e-14)


def test_worst_residual_is_located():
    # x1' = 1000 exp(-((x2 - t*)/0.01)^2), x2' = 1 from the start x1 = 0, x2 = t: every residual is
    # zero but the collocation rows of x1', largest at the collocation point t* itself
    ts = 0.5 + 0.25 * TAU3[1]
    bvp = BVP(n_x=2, n_p=0, n_theta=1,
              f=lambda x, p, th: [1000.0 * ca.exp(-((x[1] - ts) / 0.01) ** 2), 1.0],
              bc_a=lambda x, p, th: [x[1]], bc_b=lambda x, p, th: [x[0]])
    ws = Workspace(bvp, policy=SolvePolicy(newton_max_iter=0))
    start = mesh_function((lambda t: 0 * t, lambda t: t), np.linspace(0, 1, 5))
    f, p, info = ws.solve_on_mesh([0.0], start.mesh, start, [], method="newton")
    assert "collocation row" in info["worst"] and "interval 2," in info["worst"], info["worst"]
    t_worst = float(re.search(r"t = ([-0-9.e+]+)", info["worst"]).group(1))
    assert t_worst == pytest.approx(ts, rel=1e-5)          # printed with 6 significant digits


def test_method_choice_and_ipopt():
    start = mesh_function((lambda t: 0 * t, lambda t: 0 * t), np.linspace(0, 1, 5))
    # Newton fails (no iterations allowed): "auto" goes on to IPOPT up to ipopt_max_intervals ...
    ws = Workspace(LINE, policy=SolvePolicy(newton_max_iter=0, ipopt_max_intervals=4))
    f, p, info = ws.solve_on_mesh([0.0], start.mesh, start, [])
    assert [a[0] for a in info["attempts"]] == ["newton", "ipopt"]
    assert info["success"] and info["method"] == "ipopt"
    np.testing.assert_allclose(f(np.array([0.25, 0.5])), [[0.25, 0.5], [1.0, 1.0]], atol=1e-8)
    # ... and not beyond it
    ws = Workspace(LINE, policy=SolvePolicy(newton_max_iter=0, ipopt_max_intervals=3))
    f, p, info = ws.solve_on_mesh([0.0], start.mesh, start, [])
    assert [a[0] for a in info["attempts"]] == ["newton"] and not info["success"]
    # an explicit method="ipopt" is used whatever N
    f, p, info = ws.solve_on_mesh([0.0], start.mesh, start, [], method="ipopt")
    assert info["method"] == "ipopt" and info["success"]


def test_residual_acceptance():
    # a start that solves the equations exactly (y = 0 for y'' = 0, y(0) = y(1) = 0, all residuals
    # exactly 0.0) meets the residual test even with newton_tol = 0: the test is |g| <= 10 tol
    bvp = BVP(n_x=2, n_p=0, n_theta=1, f=lambda x, p, th: [x[1], 0.0 * th[0]],
              bc_a=lambda x, p, th: [x[0]], bc_b=lambda x, p, th: [x[0]])
    zero = mesh_function((lambda t: 0 * t, lambda t: 0 * t), np.linspace(0, 1, 5))
    f, p, info = Workspace(bvp, policy=SolvePolicy(newton_tol=0.0)).solve_on_mesh([0.0], zero.mesh, zero, [], method="newton")
    assert info["success"] and info["residual"] == 0.0
    # IPOPT's success is accepted when the residual is within 10 max(ipopt_tol, newton_tol): with
    # ipopt_tol = 10 IPOPT stops at once at the constant start y = 0.5 (residual |0.5 - 5| = 4.5 <= 10)
    bvp5 = BVP(n_x=2, n_p=0, n_theta=1, f=lambda x, p, th: [x[1], -x[0] ** 3],
               bc_a=lambda x, p, th: [x[0] - 0.5], bc_b=lambda x, p, th: [x[0] - 5.0])
    half = mesh_function((lambda t: 0 * t + 0.5, lambda t: 0 * t), np.linspace(0, 1, 5))
    f, p, info = Workspace(bvp5, policy=SolvePolicy(ipopt_tol=10.0)).solve_on_mesh([0.0], half.mesh, half, [], method="ipopt")
    assert info["success"] and 1.0 < info["residual"] <= 10.0, info


def test_without_scipy_there_is_no_algebraic_check(monkeypatch):
    ws = Workspace(LINE)
    start = mesh_function((lambda t: 0 * t, lambda t: 0 * t), np.linspace(0, 1, 5))
    f, p, info = ws.solve_on_mesh([0.0], start.mesh, start, [])
    norm, step = ws.algebraic_check(4, info["w"], info["P"])
    assert np.isfinite(norm) and step < 1e-10
    monkeypatch.setitem(sys.modules, "scipy.sparse", None)        # import scipy.sparse fails
    monkeypatch.setitem(sys.modules, "scipy.sparse.linalg", None)
    norm, step = ws.algebraic_check(4, info["w"], info["P"])
    assert math.isnan(norm) and step == 0.0                       # "reported as NaN", nothing added
    res = solve_generic(LINE, lambda t: np.vstack([0 * t, 0 * t]), 1e-8, [0.0], n_intervals=4, workspace=ws)
    assert res.status == 0, res.message
    assert res.algebraic_error == 0.0 and res.error_estimate == res.discretization_error


def test_defect_between_collocation_points():
    # x = (t^2, t) exactly; f = (3 x2, 1): |x1' - f1| / (1 + |f1|) = t/(1 + 3t), largest at the last
    # test point, the midpoint between the last collocation point and t = 1 of the last interval
    bvp = BVP(n_x=2, n_p=0, n_theta=1, f=lambda x, p, th: [3.0 * x[1], 1.0 + 0.0 * th[0]],
              bc_a=lambda x, p, th: [x[0]], bc_b=lambda x, p, th: [x[1] - 1.0])
    fun = mesh_function((lambda t: t ** 2, lambda t: t), MESH)
    t = MESH[-2] + (MESH[-1] - MESH[-2]) * 0.5 * (TAU3[-1] + 1.0)
    assert S._defect(Workspace(bvp), fun, np.zeros(0), [0.0]) == pytest.approx(t / (1 + 3 * t), rel=1e-10)


# ---------------------------------------------------------------------------
# the driver: statuses and output on purpose
# ---------------------------------------------------------------------------
def test_driver_defaults_history_and_verbose(capsys):
    # theta does not enter y'' = 0: a continuation 1 -> 1e-3 of easy steps
    guess = lambda t: np.vstack([0.5 * t, 0 * t + 0.5])                    # noqa: E731
    res = solve_generic(LINE, guess, 1e-8, [1e-3], theta_start=[1.0], n_intervals=4)
    assert capsys.readouterr().out == ""                                   # verbose 0: silent
    assert res.status == 0 and res.fun.K == 3                              # default K = 3
    whats = [h["what"] for h in res.history]
    assert whats[0] == "start" and whats[-1] == "halved mesh" and "continuation" in whats
    assert res.history[0]["N"] == 4
    solve_generic(LINE, guess, 1e-8, [1e-3], theta_start=[1.0], n_intervals=4, verbose=1)
    out = capsys.readouterr().out
    assert "[start]" in out and "[halved mesh]" in out and "estimated error" in out
    assert "[continuation]" not in out                                     # 1: per mesh pass only
    solve_generic(LINE, guess, 1e-8, [1e-3], theta_start=[1.0], n_intervals=4, verbose=2)
    out = capsys.readouterr().out
    assert "[continuation]" in out and "[start]" in out and "estimated error" in out


def test_continuation_past_a_fold_is_status_3():
    # Bratu y'' + lam e^y = 0, y(0) = y(1) = 0 has no solution for lam > lam_c = 3.51383...: the
    # continuation 1 -> 5 must halve its step to below min_step and stop below lam_c
    lam_c = 3.513830719125162
    bratu = BVP(n_x=2, n_p=0, n_theta=1, f=lambda x, p, th: [x[1], -th[0] * ca.exp(x[0])],
                bc_a=lambda x, p, th: [x[0]], bc_b=lambda x, p, th: [x[0]])
    res = solve_generic(bratu, lambda t: np.zeros((2, len(t))), 1e-6, [5.0], theta_start=[1.0],
                        min_step=1 / 64, max_steps=60, n_intervals=16)
    assert res.status == 3 and "The step fell below 0.015625" in res.message, res.message
    assert 2.5 < res.theta[0] < lam_c
    assert res.fun is not None
    # the path 1 -> 5 is less than a decade: the first step is the whole path (s = 1, lam = 5), and
    # after its failure the step is halved: s = 0.5, lam = sqrt(5) on the geometric path
    tried = [h["theta"][0] for h in res.history if h["what"] == "continuation"]
    assert tried[0] == pytest.approx(5.0, rel=1e-14) and tried[1] == pytest.approx(math.sqrt(5.0), rel=1e-14)
    # without a lower limit on the step it creeps up to the fold (the K = 3 collocation fold on 16
    # intervals is lam_c to ~1e-8) until the default max_steps = 200 are used
    res = solve_generic(bratu, lambda t: np.zeros((2, len(t))), 1e-6, [5.0], theta_start=[1.0],
                        min_step=1e-300, n_intervals=16, redistribute_passes=0)
    assert res.status == 3 and "200 steps used" in res.message, res.message
    assert res.continuation_steps == 200
    assert res.theta[0] == pytest.approx(lam_c, rel=1e-5)


def test_failed_halved_mesh_is_status_2():
    # f is NaN only within 0.003 of a collocation point of the halved 8-interval mesh, 0.014 away
    # from every node of the 4-interval mesh: the coarse solve succeeds, the estimate's fails
    ts = 0.125 + 0.125 * TAU3[1]
    bvp = BVP(n_x=2, n_p=0, n_theta=1,
              f=lambda x, p, th: [1.0 + 1e-30 * ca.sqrt(ca.fabs(x[1] - ts) - 0.003), 1.0],
              bc_a=lambda x, p, th: [x[0], x[1]], bc_b=lambda x, p, th: [])
    res = solve_generic(bvp, lambda t: np.vstack([t, t]), 1e-6, [1.0], n_intervals=4, redistribute_passes=0)
    assert res.status == 2 and "halved mesh of the error estimate" in res.message, res.message
    assert res.fun is not None and res.fun.N == 4 and math.isnan(res.error_estimate)


def test_algebraic_error_above_tol_is_status_5():
    # Newton stops at a residual of round-off size, so the next correction J^-1 g is > 0 but tiny:
    # a tolerance of 1e-30 lies below it, and the driver must say so (status 5), not refine
    bratu = BVP(n_x=2, n_p=0, n_theta=1, f=lambda x, p, th: [x[1], -th[0] * ca.exp(x[0])],
                bc_a=lambda x, p, th: [x[0]], bc_b=lambda x, p, th: [x[0]])
    res = solve_generic(bratu, lambda t: np.zeros((2, len(t))), 1e-30, [1.0], n_intervals=8)
    assert res.status == 5 and "J^-1 g" in res.message, res.message
    assert 1e-30 < res.algebraic_error < 1e-8 and res.refinements == 0


def test_refinement_limit_is_status_4():
    res = PROBLEMS["T21_nonlinear_boundary_layer"].solve(1e-2, 1e-10, max_refinements=1)
    assert res.status == 4 and "after 1 refinements" in res.message, res.message
    assert res.refinements == 1 and res.error_estimate > 1e-10


def test_max_intervals_is_inclusive():
    pb = PROBLEMS["T21_nonlinear_boundary_layer"]
    first = pb.solve(1e-2, 1e-10, max_refinements=1)
    n1 = [h["N"] for h in first.history if h["what"] == "refine"][0]
    # a next mesh of exactly max_intervals is allowed; one more is status 1
    res = pb.solve(1e-2, 1e-10, max_refinements=1, max_intervals=n1)
    assert res.status == 4 and [h["N"] for h in res.history if h["what"] == "refine"] == [n1]
    res = pb.solve(1e-2, 1e-10, max_refinements=1, max_intervals=n1 - 1)
    assert res.status == 1 and f"the next mesh has {n1} (max_intervals {n1 - 1})" in res.message


# ---------------------------------------------------------------------------
# the problems: exact solutions at large eps too, boundary values, guesses
# ---------------------------------------------------------------------------
ALL = list(PROBLEMS.values()) + [BURGERS_SHOCK]


@pytest.mark.parametrize("eps", [0.5, 0.1, 0.05])
@pytest.mark.parametrize("pb", ALL, ids=lambda p: p.name)
def test_exact_solutions_at_large_eps(pb, eps):
    # at large eps the exponentially small terms (erf(1/sqrt(2 eps)) < 1, e^(-1/eps), tanh(1/(2 eps))
    # < 1) are not negligible.  6th-order central differences with step 1e-3 in t: truncation
    # ~ d^6 y^(7) < 1e-9 here, round-off ~ 1e-16 |y| / d = 1e-13; asserted 1e-7 relative
    t = np.linspace(0.01, 0.99, 57)
    d = 1e-3
    c = [(-3, -1 / 60), (-2, 3 / 20), (-1, -3 / 4), (1, 3 / 4), (2, -3 / 20), (3, 1 / 60)]
    deriv = sum(w * pb.exact(t + k * d, eps) for k, w in c) / d
    f = np.array(pb.bvp.rhs(pb.exact(t, eps), np.zeros(0), [eps]))
    assert np.max(np.abs(deriv - f) / (1 + np.abs(f))) < 1e-7
    ga = np.array(pb.bvp.bca(pb.exact(np.array([0.0]), eps)[:, 0], np.zeros(0), [eps])).ravel()
    gb = np.array(pb.bvp.bcb(pb.exact(np.array([1.0]), eps)[:, 0], np.zeros(0), [eps])).ravel()
    assert np.max(np.abs(np.concatenate([ga, gb]))) < 1e-12
    # the numeric boundary values (used by the guess) are the exact solution's end values, and the
    # guess is the straight line between them
    ya, yb = (float(v) for v in pb.bc(eps))
    ends = pb.exact(np.array([0.0, 1.0]), eps)[0]
    np.testing.assert_allclose([ya, yb], ends, rtol=1e-12, atol=1e-15)
    g = pb.guess(np.array([0.0, 0.25, 1.0]), eps)
    np.testing.assert_allclose(g[0], ya + (yb - ya) * np.array([0.0, 0.25, 1.0]), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(g[1], (yb - ya) / (pb.b - pb.a), rtol=1e-12, atol=1e-15)


def test_sech2_closed_form():
    u = np.array([-30.0, -2.0, -0.3, 0.0, 0.7, 5.0])
    np.testing.assert_allclose(PR._sech2(u), 1.0 / np.cosh(u) ** 2, rtol=1e-13)
    assert PR._sech2(np.array([1e4]))[0] == 0.0                     # no overflow


def test_problem_repr_does_not_change_with_the_cached_bvp():
    pb = dataclasses.replace(PROBLEMS["T2_boundary_layer"], _bvp=None)
    before = repr(pb)
    assert pb.bvp is pb.bvp
    assert repr(pb) == before


def test_a_non_finite_residual_is_called_so():
    """The halved-mesh solve of test_failed_halved_mesh_is_status_2 meets NaN in f. CasADi's
    Newton reported success from there: the attempt must say the residual is not finite (it said
    'residual too large' once, then 'success (but the residual is not finite)'; the package's own
    Newton names it), and no attempt may show stale stats (an IPOPT call that raises used to print
    'Unset (-68396624 iterations)')."""
    ts = 0.125 + 0.125 * TAU3[1]
    bvp = BVP(n_x=2, n_p=0, n_theta=1,
              f=lambda x, p, th: [1.0 + 1e-30 * ca.sqrt(ca.fabs(x[1] - ts) - 0.003), 1.0],
              bc_a=lambda x, p, th: [x[0], x[1]], bc_b=lambda x, p, th: [])
    res = solve_generic(bvp, lambda t: np.vstack([t, t]), 1e-6, [1.0], n_intervals=4, redistribute_passes=0)
    assert res.status == 2
    assert "newton: non-finite residual (NaN or Inf) at iteration 1" in res.message, res.message
    assert "Unset" not in res.message and "(-" not in res.message, res.message


# ---------------------------------------------------------------------------
# where the largest residual is, IPOPT's status text, and the driver's continuation rules
# ---------------------------------------------------------------------------
def _worst_t(info):
    return float(re.search(r"t = ([-0-9.e+]+)", info["worst"]).group(1))


def test_worst_residual_in_a_continuity_or_boundary_row_is_located():
    # y'' = 0 from starts whose collocation rows all vanish (x1 piecewise constant, x2 = 0): the one
    # nonzero residual is where the start breaks the equations.  Documented location (solve_on_mesh):
    # a continuity row of interval i at the END of interval i, t = mesh[i+1]; bc_a at t = 0, bc_b at 1
    ws = Workspace(LINE, policy=SolvePolicy(newton_max_iter=0))
    mesh = np.array([0.0, 0.2, 0.45, 0.7, 1.0])
    # a jump of 1 at t = 0.45, the end of interval 1 (both boundary conditions hold)
    jump = mesh_function((lambda t: (t > 0.44).astype(float), lambda t: 0 * t), mesh)
    f, p, info = ws.solve_on_mesh([0.0], mesh, jump, [], method="newton")
    assert info["worst"].startswith("continuity row") and "interval 1," in info["worst"], info["worst"]
    assert _worst_t(info) == 0.45 and info["residual"] == pytest.approx(1.0, rel=1e-12)
    # x1 = 0.7: bc_a residual 0.7 > bc_b residual 0.3
    const = mesh_function((lambda t: 0 * t + 0.7, lambda t: 0 * t), mesh)
    f, p, info = ws.solve_on_mesh([0.0], mesh, const, [], method="newton")
    assert info["worst"].startswith("bc_a row") and _worst_t(info) == 0.0, info["worst"]
    # x1 = 0.2: bc_b residual 0.8 > bc_a residual 0.2
    const = mesh_function((lambda t: 0 * t + 0.2, lambda t: 0 * t), mesh)
    f, p, info = ws.solve_on_mesh([0.0], mesh, const, [], method="newton")
    assert info["worst"].startswith("bc_b row") and _worst_t(info) == 1.0, info["worst"]


class _FakeIpopt:
    """Stands in for the compiled IPOPT solver: returns x0 (or x0 * nan) and the given stats."""

    def __init__(self, stats, nan=False):
        self._stats, self._nan = stats, nan

    def __call__(self, x0, **kw):
        return {"x": ca.DM(np.asarray(x0, float) * (math.nan if self._nan else 1.0))}

    def stats(self):
        return dict(self._stats)


@pytest.mark.parametrize("stats, nan, expected", [
    # IPOPT claims success at a point whose residual fails our check: said so
    ({"success": True, "return_status": "Solve_Succeeded", "iter_count": 3}, False,
     "Solve_Succeeded (residual too large)"),
    ({"success": True, "return_status": "Solve_Succeeded", "iter_count": 3}, True,
     "Solve_Succeeded (but the residual is not finite)"),
    # no claim of success (success False, or not reported at all): IPOPT's own status, unchanged
    ({"success": False, "return_status": "Maximum_Iterations_Exceeded", "iter_count": 3}, False,
     "Maximum_Iterations_Exceeded"),
    ({"return_status": "Maximum_Iterations_Exceeded", "iter_count": 3}, False, "Maximum_Iterations_Exceeded"),
])
def test_ipopt_status_suffix_only_on_a_claimed_success(monkeypatch, stats, nan, expected):
    ws = Workspace(LINE)
    col = ws.collocation(4)
    monkeypatch.setattr(col, "solver", lambda kind="ipopt", options=None: _FakeIpopt(stats, nan))
    zero = mesh_function((lambda t: 0 * t, lambda t: 0 * t), np.linspace(0, 1, 5))   # bc_b residual 1
    f, p, info = ws.solve_on_mesh([0.0], zero.mesh, zero, [], method="ipopt")
    assert not info["success"]
    assert info["status"] == expected
    assert [a[:3] for a in info["attempts"]] == [("ipopt", expected, 3)]


def test_ipopt_genuine_success_and_failure_keep_ipopts_status():
    zero = mesh_function((lambda t: 0 * t, lambda t: 0 * t), np.linspace(0, 1, 5))
    f, p, info = Workspace(LINE).solve_on_mesh([0.0], zero.mesh, zero, [], method="ipopt")
    assert info["success"] and info["status"] == "Solve_Succeeded", info
    f, p, info = Workspace(LINE, policy=SolvePolicy(ipopt_max_iter=0)).solve_on_mesh([0.0], zero.mesh, zero, [], method="ipopt")
    assert not info["success"] and info["status"] == "Maximum_Iterations_Exceeded", info


@pytest.fixture(scope="module")
def line_ws():
    return Workspace(LINE)


LINE_GUESS = lambda t: np.vstack([0.5 * t, 0 * t + 0.5])                 # noqa: E731


def test_result_guess_starts_the_continuation_at_its_theta(line_ws):
    first = solve_generic(LINE, LINE_GUESS, 1e-8, [0.5], n_intervals=4, workspace=line_ws)
    assert first.status == 0 and first.theta[0] == 0.5
    # "A GenericResult guess defaults to its theta": continuation 0.5 -> 0.05
    res = solve_generic(LINE, first, 1e-8, [0.05], workspace=line_ws)
    starts = [h["theta"][0] for h in res.history if h["what"] == "start"]
    assert starts == [0.5] and res.continuation_steps >= 1
    assert res.status == 0 and res.theta[0] == 0.05
    # an explicit theta_start wins over the guess's theta
    res = solve_generic(LINE, first, 1e-8, [0.05], theta_start=[0.2], workspace=line_ws)
    assert [h["theta"][0] for h in res.history if h["what"] == "start"] == [0.2]
    assert res.status == 0 and res.theta[0] == 0.05


def test_wall_time_is_the_elapsed_time_of_the_call(line_ws):
    t0 = time.perf_counter()
    res = solve_generic(LINE, LINE_GUESS, 1e-8, [1e-2], theta_start=[1.0], n_intervals=4, workspace=line_ws)
    elapsed = time.perf_counter() - t0
    assert res.status == 0
    assert 0.0 <= res.wall_time_s <= elapsed


def _failing(ws, monkeypatch, fails):
    """Make ws.solve_on_mesh report failure (values NaN, like a diverged Newton) when fails(theta, mesh)."""
    real = ws.solve_on_mesh

    def solve_on_mesh(theta, mesh, start, p0, method="auto"):
        f, p, info = real(theta, mesh, start, p0, method)
        if fails(np.asarray(theta, float), np.asarray(mesh, float)):
            f = MeshFunction(f.mesh, f.tau, f.Z * math.nan, f.x_end * math.nan)
            info = dict(info, success=False, status="forced failure", attempts=[("newton", "forced failure", 0, 0.0)])
        return f, p, info
    monkeypatch.setattr(ws, "solve_on_mesh", solve_on_mesh)


def test_failed_redistribution_keeps_the_start_solution(line_ws, monkeypatch):
    # the redistributed mesh is this one, and the solve on it fails: the converged solution on the
    # starting mesh must be kept (and no further pass made from a failed one)
    other = np.array([0.0, 0.1, 0.3, 0.6, 1.0])
    monkeypatch.setattr(S, "select_mesh", lambda fun, n, ratio=2.0: other.copy())
    _failing(line_ws, monkeypatch, lambda th, mesh: np.array_equal(mesh, other))
    res = solve_generic(LINE, LINE_GUESS, 1e-8, [1.0], n_intervals=4, workspace=line_ws)
    assert res.status == 0, res.message
    assert [h["what"] for h in res.history] == ["start", "redistribute", "halved mesh"]
    assert not res.history[1]["success"]
    assert np.array_equal(res.fun.mesh, np.linspace(0, 1, 5))
    np.testing.assert_allclose(res.fun(np.array([0.3, 0.8])), [[0.3, 0.8], [1.0, 1.0]], atol=1e-10)


def _s_tried(res, target):
    """Path parameter s of every continuation attempt (geometric path from theta = 1)."""
    return [math.log(h["theta"][0]) / math.log(target) for h in res.history if h["what"] == "continuation"]


def test_step_halving_stops_only_below_min_step(line_ws, monkeypatch):
    # every continuation step fails.  1 -> 2 is less than a decade: the first step is the whole path,
    # then 1/2, then 1/4 = min_step (not below it: still tried), then 1/8 < min_step: status 3
    _failing(line_ws, monkeypatch, lambda th, mesh: th[0] != 1.0)
    res = solve_generic(LINE, LINE_GUESS, 1e-8, [2.0], theta_start=[1.0], n_intervals=4,
                        min_step=0.25, redistribute_passes=0, workspace=line_ws)
    assert res.status == 3 and "The step fell below 0.25" in res.message, res.message
    np.testing.assert_allclose(_s_tried(res, 2.0), [1.0, 0.5, 0.25], rtol=1e-12)
    assert res.continuation_steps == 3 and res.theta[0] == 1.0


def test_easy_steps_double_the_path_step(line_ws):
    # theta does not enter y'' = 0: every step is easy.  1 -> 1e-6: the first step is one decade,
    # s = 1/6, then the step doubles: 1/3 (s = 1/2), 2/3 (s = 1, clipped to the end of the path)
    res = solve_generic(LINE, LINE_GUESS, 1e-8, [1e-6], theta_start=[1.0], n_intervals=4,
                        redistribute_passes=0, workspace=line_ws)
    assert res.status == 0, res.message
    assert all(0 <= h["iterations"] <= 4 for h in res.history if h["what"] == "continuation")
    np.testing.assert_allclose(_s_tried(res, 1e-6), [1 / 6, 1 / 2, 1.0], rtol=1e-12)
    assert res.continuation_steps == 3


def test_doubled_step_is_capped_at_one(line_ws, monkeypatch):
    # 1 -> 10^-1.5: first step 2/3 (one decade of 1.5); after it (easy) the step doubles to 4/3,
    # capped at the whole path, 1.  Steps to s = 1 fail: halved to 1/2 (s_try clipped to 1, fails
    # again), 1/4: s = 2/3 + 1/4 = 11/12 is tried (it would be 2/3 + 0.275 with a cap above 1)
    target = 10 ** -1.5
    _failing(line_ws, monkeypatch, lambda th, mesh: th[0] == target)
    res = solve_generic(LINE, LINE_GUESS, 1e-8, [target], theta_start=[1.0], n_intervals=4,
                        min_step=0.1, redistribute_passes=0, workspace=line_ws)
    assert res.status == 3, res.message
    # after s = 11/12 (easy) the step doubles to 1/2: s = 1 fails at 1/2, 1/4, 1/8; 1/16 < min_step
    np.testing.assert_allclose(_s_tried(res, target), [2 / 3, 1, 1, 11 / 12, 1, 1, 1], rtol=1e-12)
    assert res.theta[0] == pytest.approx(10 ** (-1.5 * 11 / 12), rel=1e-12)
