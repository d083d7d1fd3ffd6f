"""Pseudo-arclength continuation through folds, fold location, branch points (issue 15), on
problems with closed-form answers.

* Bratu, y'' + lambda e^y = 0, y(0) = y(1) = 0: y = -2 ln(cosh((x - 1/2) q / 2) / cosh(q / 4)) with
  q = (2 lambda)^1/2 cosh(q / 4); the branch turns at lambda* = max over q of 2 (q / (2 cosh(q/4)))^2
  = 3.513830719125...; below it two solutions (q below and above the fold's).
* Euler buckling, y'' + lambda sin y = 0, y(0) = y(1) = 0: the trivial branch y = 0 has simple
  eigenvalues lambda = (n pi)^2 of the linearisation, where branches bifurcate (pitchforks).
"""
import math

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from kinetic_bvp.bvp import arclength as al
from kinetic_bvp.bvp.mesh import MeshFunction, mesh_nodes
from kinetic_bvp.bvp.newton import Workspace
from kinetic_bvp.bvp.problem import BVP


def _lam_of(q):
    return 2.0 * (q / (2.0 * math.cosh(q / 4.0))) ** 2


_Q_FOLD = minimize_scalar(lambda q: -_lam_of(q), bounds=(1.0, 8.0), method="bounded",
                          options={"xatol": 1e-13}).x
LAM_FOLD = _lam_of(_Q_FOLD)


def _bratu_mid(lam, upper: bool):
    """y(1/2) of the exact lower or upper solution at lambda."""
    q = brentq(lambda q: _lam_of(q) - lam, *((_Q_FOLD, 30.0) if upper else (1e-9, _Q_FOLD)), xtol=1e-14)
    return 2.0 * math.log(math.cosh(q / 4.0))


def _workspace(f):
    bvp = BVP(n_x=2, n_p=0, n_theta=1, f=lambda x, p, th: ca.vertcat(x[1], f(x[0], th[0])),
              bc_a=lambda x, p, th: [x[0]], bc_b=lambda x, p, th: [x[0]], name="test")
    return Workspace(bvp, 3, "legendre")


def _solve(ws, lam, N, amp=0.0):
    mesh = np.linspace(0.0, 1.0, N + 1)
    col = ws.collocation(N)
    t = mesh_nodes(mesh, col.tau)
    Z = np.vstack([amp * np.sin(math.pi * t), amp * math.pi * np.cos(math.pi * t)])
    fun, p, st = ws.solve_on_mesh([lam], mesh, MeshFunction(mesh, col.tau, Z[:, :-1], Z[:, -1]), [], "newton")
    assert st["success"], st
    return fun, p


@pytest.fixture(scope="module")
def bratu():
    ws = _workspace(lambda y, lam: -lam * ca.exp(y))
    fun, p = _solve(ws, 1.0, 20)
    return ws, al.follow_branch(ws, fun, p, [1.0], 0, lam_stop=(0.5, 4.0), ds=0.1, max_steps=150)


def test_bratu_is_followed_round_its_fold_to_the_upper_branch(bratu):
    ws, br = bratu
    lams = br.lams
    top = int(np.argmax(lams))
    assert 0 < top < len(lams) - 1 and lams[-1] < 2.6             # up to the fold, then back down
    assert np.all(np.diff(lams[:top]) > 0) and np.all(np.diff(lams[top + 1:]) < 0)
    # both sides: each point on the exact lower (before the fold) or upper solution
    for q in br.points[1:top:5] + br.points[top + 2::5]:
        upper = q.s > br.points[top].s
        assert abs(q.fun(np.array([0.5]))[0, 0] - _bratu_mid(q.lam, upper)) < 1e-6, (q.lam, upper)
    assert br.branch_points == []                                   # a fold, not a branch point


def test_the_fold_is_located_by_the_minimally_augmented_newton(bratu):
    _, br = bratu
    assert len(br.folds) == 1
    f = br.folds[0]
    assert f.converged and f.iterations <= 6 and f.residual < 1e-10
    assert abs(f.lam - LAM_FOLD) < 1e-7 * LAM_FOLD                  # discretisation error of N = 20
    # the fold's solution: y(1/2) = 2 ln cosh(q*/4) = 1.1868...
    assert abs(f.fun(np.array([0.5]))[0, 0] - 2 * math.log(math.cosh(_Q_FOLD / 4))) < 1e-5
    # the null vector of dg/dw there is the branch's direction: the y-part a positive bump
    assert abs(np.linalg.norm(f.null_vector) - 1.0) < 1e-12


def test_the_located_fold_converges_at_the_order_of_the_scheme():
    # Gauss-Legendre with K = 3: superconvergence of order 2K = 6 in a functional of the solution
    ws = _workspace(lambda y, lam: -lam * ca.exp(y))
    err = []
    for N in (5, 10):
        fun, p = _solve(ws, 3.4, N)
        f = al.locate_fold(ws, fun, p, [3.4], 0)
        assert f.converged, f.message
        err.append(abs(f.lam - LAM_FOLD))
    assert err[0] / err[1] > 2 ** 5, err


def test_a_pitchfork_on_the_trivial_branch_is_a_branch_point_not_a_fold():
    # y'' + lambda sin y = 0: along y = 0 the bordered determinant changes sign at pi^2
    ws = _workspace(lambda y, lam: -lam * ca.sin(y))
    fun, p = _solve(ws, 5.0, 16)
    br = al.follow_branch(ws, fun, p, [5.0], 0, lam_stop=(4.0, 15.0), ds=0.2, max_steps=200, locate=False)
    assert br.status == "left the interval" and br.folds == []
    assert len(br.branch_points) == 1
    i = br.branch_points[0]
    assert br.lams[i - 1] < math.pi ** 2 < br.lams[i]
    assert all(q.t_lam > 0 for q in br.points)                     # lambda increases throughout


def test_a_branch_followed_the_other_way_has_no_spurious_branch_point():
    # the determinant is bordered by the oriented tangent from the first point: with lambda
    # decreasing, its sign (that of det J times the tangent's lambda-component) must not flip at step 1
    ws = _workspace(lambda y, lam: -lam * ca.exp(y))
    fun, p = _solve(ws, 2.0, 16)
    br = al.follow_branch(ws, fun, p, [2.0], 0, lam_stop=(0.5, 4.0), direction=-1, ds=0.1, max_steps=100)
    assert br.status == "left the interval" and br.lams[-1] < 0.5 and br.folds == []
    assert br.branch_points == [] and all(q.t_lam < 0 for q in br.points)


def test_a_fold_is_followed_in_a_second_parameter():
    # y'' + lambda a e^y = 0 is Bratu in lambda a: its fold curve is lambda* = 3.5138.../a exactly
    bvp = BVP(n_x=2, n_p=0, n_theta=2, f=lambda x, p, th: ca.vertcat(x[1], -th[0] * th[1] * ca.exp(x[0])),
              bc_a=lambda x, p, th: [x[0]], bc_b=lambda x, p, th: [x[0]], name="scaled bratu")
    ws = Workspace(bvp, 3, "legendre")
    mesh = np.linspace(0.0, 1.0, 21)
    col = ws.collocation(20)
    t = mesh_nodes(mesh, col.tau)
    fun, p, st = ws.solve_on_mesh([3.4, 1.0], mesh, MeshFunction(mesh, col.tau, np.zeros((2, len(t) - 1)),
                                                                  np.zeros(2)), [], "newton")
    assert st["success"]
    f0 = al.locate_fold(ws, fun, p, [3.4, 1.0], 0)
    curve = al.fold_curve(ws, f0, [3.4, 1.0], 0, 1, [1.25, 1.6, 2.0, 0.8, 0.5])
    assert [a for a, _ in curve] == [1.0, 1.25, 1.6, 2.0, 0.8, 0.5]
    lam20 = f0.lam                                   # the discrete fold of N = 20 at a = 1
    for a, f in curve:
        assert f.converged and abs(f.lam * a / lam20 - 1) < 1e-10, (a, f.lam)
        assert abs(f.lam * a - LAM_FOLD) < 1e-7 * LAM_FOLD


def _near_singular(n=300, delta=1e-11, seed=0):
    """The 1-D Laplacian shifted to within ``delta`` of its smallest eigenvalue (sparse, nearly
    singular, null vector sin(pi i / (n + 1))), with a random border."""
    import scipy.sparse as sps
    lam_min = 2.0 - 2.0 * math.cos(math.pi / (n + 1))
    J = sps.diags([-np.ones(n - 1), (2.0 - lam_min + delta) * np.ones(n), -np.ones(n - 1)], [-1, 0, 1], format="csc")
    rng = np.random.default_rng(seed)
    return J, rng.standard_normal(n), rng.standard_normal(n), rng.standard_normal(n + 1)


@pytest.mark.parametrize("delta", [1e-2, 1e-8, 1e-13])
def test_bordered_solves_from_the_lu_of_j_agree_with_a_dense_solve(delta):
    # block elimination on a nearly singular J cancels the null-vector components of J^-1 r and
    # J^-1 b (about 1/delta each); the refinement against A restores the digits (with it removed,
    # delta = 1e-13 is wrong in the 4th digit)
    J, b, c, r = _near_singular(delta=delta)
    A = np.block([[J.toarray(), b[:, None]], [c[None, :], np.array([[0.7]])]])
    B = al.BorderedLU(J, b, c, 0.7, sign=True)
    for trans, M in (("N", A), ("T", A.T)):
        x = B.solve(r, trans)
        ref = np.linalg.solve(M, r)
        assert np.max(np.abs(x - ref)) <= 1e-9 * np.max(np.abs(ref)), (trans, delta)
    assert B.sign == int(np.sign(np.linalg.det(A)))


def test_a_bordered_system_with_exactly_singular_j_falls_back_to_one_lu_of_the_whole():
    import scipy.sparse as sps
    n = 6
    J = sps.csc_matrix(np.diag([1.0, 2.0, 0.0, 3.0, 4.0, 5.0]))      # SuperLU: exactly singular
    b, c = np.eye(n)[2], np.eye(n)[2]
    A = np.block([[J.toarray(), b[:, None]], [c[None, :], np.zeros((1, 1))]])
    B = al.BorderedLU(J, b, c, 0.0, sign=True)
    r = np.arange(1.0, n + 2)
    assert np.allclose(B.solve(r), np.linalg.solve(A, r), rtol=1e-14, atol=1e-14)
    assert B.sign == int(np.sign(np.linalg.det(A)))


def test_the_fold_test_functions_gradient_by_differences_agrees_with_its_ad(bratu, monkeypatch):
    # the gradient of psi^T J(w) v: a wrong step, sign or a missing factor 2 in the central difference
    # breaks the agreement; the located fold is the same with either (its residual is exact)
    ws, br = bratu
    q = br.points[len(br.points) // 3]
    sysm = al._System(ws, q.fun, q.p, [q.lam], 0, 1.0)
    rng = np.random.default_rng(5)
    v, psi = rng.standard_normal(len(sysm.w0)), rng.standard_normal(len(sysm.w0))
    monkeypatch.setattr(al, "SIGMA_GRADIENT", "ad")
    gw_ad, gl_ad = sysm.sigma_gradient_at(sysm.w0, q.lam, v, psi)
    fold_ad = al.locate_fold(ws, q.fun, q.p, [q.lam], 0)
    monkeypatch.setattr(al, "SIGMA_GRADIENT", "difference")
    gw, gl = sysm.sigma_gradient_at(sysm.w0, q.lam, v, psi)
    fold = al.locate_fold(ws, q.fun, q.p, [q.lam], 0)
    assert np.max(np.abs(gw - gw_ad)) <= 1e-7 * np.max(np.abs(gw_ad))
    assert abs(gl - gl_ad) <= 1e-7 * abs(gl_ad)
    assert fold.converged and fold_ad.converged and abs(fold.lam - fold_ad.lam) <= 1e-12 * fold.lam
    assert fold.iterations <= fold_ad.iterations + 1


def test_a_branch_past_its_deadline_stops_with_the_time_limit():
    import time
    ws = _workspace(lambda y, lam: -lam * ca.exp(y))
    fun, p = _solve(ws, 1.0, 10)
    br = al.follow_branch(ws, fun, p, [1.0], 0, lam_stop=(0.5, 4.0), deadline=time.perf_counter() - 1.0)
    assert br.status == "time limit" and len(br.points) == 1
    assert al.follow_branch(ws, fun, p, [1.0], 0, lam_stop=(0.5, 4.0), max_steps=3).status == "too many steps"
