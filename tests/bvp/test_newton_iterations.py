"""The package's own Newton iteration (kinetic_bvp.bvp.newton.newton_iterations) and the LU it
shares (Collocation.jacobian_at / factor_at / same_point).

- It is CasADi's ``newton`` rootfinder's iteration: on Bratu's problem from a poor start (line search
  active) and with full steps, the same number of iterations and the same solution to rounding.
- The predictor at the solution Newton reached reuses that point's Jacobian: no new evaluation.
- Its statuses say what stopped it (NaN in f; a singular Jacobian; no descent step).
"""
import math

import casadi as ca
import numpy as np
import pytest

from kinetic_bvp.bvp import collocation as cm
from kinetic_bvp.bvp import sparse_lu
from kinetic_bvp.bvp.continuation import tangent_predictor
from kinetic_bvp.bvp.mesh import MeshFunction, mesh_nodes
from kinetic_bvp.bvp.newton import Workspace, newton_iterations
from kinetic_bvp.bvp.problem import BVP

N = 16
BRATU = BVP(n_x=2, n_p=0, n_theta=1, f=lambda x, p, th: [x[1], -th[0] * ca.exp(x[0])],
            bc_a=lambda x, p, th: [x[0]], bc_b=lambda x, p, th: [x[0]])


def start_point(ws, amp):
    col = ws.collocation(N)
    mesh = np.linspace(0.0, 1.0, N + 1)
    t = mesh_nodes(mesh, col.tau)
    vals = np.vstack([amp * t * (1 - t), amp * (1 - 2 * t)])
    xs, ps = col.scales(vals, [], 1.0)
    return col, col.encode(vals, [], xs, ps), col.parameters([3.0], np.diff(mesh), xs, ps), mesh


@pytest.mark.parametrize("line_search", [True, False])
@pytest.mark.parametrize("amp", [0.0, 2.0, 6.0])
def test_same_iterations_and_solution_as_casadis_rootfinder(amp, line_search):
    ws = Workspace(BRATU)
    col, w0, P, _ = start_point(ws, amp)
    opts = {"abstol": 1e-10, "max_iter": 30}
    if not line_search:
        opts["line_search"] = False
    rf = col.solver("newton", opts)
    w_ca = np.array(rf(w0, P)).ravel()
    it_ca = rf.stats()["iter_count"]
    w, status, it, ok = newton_iterations(col, w0, P, 1e-10, 30, line_search)
    assert ok and status == "success" and rf.stats()["success"]
    assert it == it_ca, (it, it_ca)
    assert np.max(np.abs(w - w_ca)) <= 1e-10
    assert np.max(np.abs(col.residual_at(w, P))) <= 1e-10


def test_max_iter_counts_iterates_as_casadi_does():
    ws = Workspace(BRATU)
    col, w0, P, _ = start_point(ws, 6.0)
    rf = col.solver("newton", {"abstol": 1e-10, "max_iter": 2, "error_on_fail": False})
    rf(w0, P)
    w, status, it, ok = newton_iterations(col, w0, P, 1e-10, 2)
    assert not ok and status == "max_iteration_reached" and it == 2 == rf.stats()["iter_count"]


def test_the_predictor_reuses_newtons_last_jacobian(monkeypatch):
    ws = Workspace(BRATU)
    col, w0, P, mesh = start_point(ws, 1.0)
    start = col.decode(w0, mesh, P[1 + N:1 + N + 2], np.zeros(0))[0]
    fun, p, info = ws.solve_on_mesh([3.0], mesh, start, np.zeros(0), method="newton")
    assert info["success"]
    calls = []
    orig = cm.Collocation.jacobian_at

    def counting(self, w, P):
        pt = self._point
        fresh = not (pt is not None and pt[2] is not None and np.array_equal(pt[0], w) and np.array_equal(pt[1], P))
        calls.append(fresh)
        return orig(self, w, P)
    monkeypatch.setattr(cm.Collocation, "jacobian_at", counting)
    f1, _ = tangent_predictor(ws, fun, p, [3.0], [3.1])
    assert calls and not any(calls), calls                 # Newton's J at the solution, not a new one
    # and the prediction is the one a fresh Jacobian gives (re-encoding changes only the scales)
    monkeypatch.setattr(cm.Collocation, "jacobian_at", orig)
    col.forget_point()
    f2, _ = tangent_predictor(ws, fun, p, [3.0], [3.1])
    assert np.max(np.abs(f1.node_values() - f2.node_values())) <= 1e-12 * np.max(np.abs(f2.node_values()))
    assert np.max(np.abs(f1.node_values() - fun.node_values())) > 1e-3  # it did move


def test_statuses_name_what_stopped_newton():
    nan_bvp = BVP(n_x=2, n_p=0, n_theta=1, f=lambda x, p, th: [x[1], ca.sqrt(x[0] - 10.0)],
                  bc_a=lambda x, p, th: [x[0]], bc_b=lambda x, p, th: [x[0]])
    ws = Workspace(nan_bvp)
    col, w0, P, _ = start_point(ws, 1.0)
    w, status, it, ok = newton_iterations(col, w0, P, 1e-10, 30)
    assert not ok and status == "non-finite residual (NaN or Inf) at iteration 1"
    # x'' = 0 with the same condition at both ends twice: a singular Jacobian
    sing = BVP(n_x=2, n_p=0, n_theta=1, f=lambda x, p, th: [x[1], 0 * x[0]],
               bc_a=lambda x, p, th: [x[1]], bc_b=lambda x, p, th: [x[1] - 1.0])
    ws = Workspace(sing)
    col, w0, P, _ = start_point(ws, 1.0)
    w, status, it, ok = newton_iterations(col, w0, P, 1e-10, 30)
    assert not ok and status == "singular or non-finite Jacobian at iteration 1", status
    # no real solution: x'' = -(1 + x'^2)... a line search that cannot descend: y' = 1 + y^2 over
    # a length where tan blows up has no solution with y(0) = y(1) = 0 for n_x = 1
    nosol = BVP(n_x=1, n_p=0, n_theta=1, f=lambda x, p, th: [1.0 + x[0] ** 2],
                bc_a=lambda x, p, th: [], bc_b=lambda x, p, th: [x[0]])
    ws = Workspace(nosol)
    col = ws.collocation(N)
    mesh = np.linspace(0.0, 2.0, N + 1) / 2.0
    vals = np.zeros((1, N * (col.K + 1) + 1))
    w0 = col.encode(vals, [], np.ones(1), np.zeros(0))
    P = col.parameters([0.0], 4.0 * np.diff(mesh), np.ones(1), np.zeros(0))   # length 4 > pi
    w, status, it, ok = newton_iterations(col, w0, P, 1e-10, 60)
    assert not ok and status.startswith(("line search found no descent step", "max_iteration_reached")), status


def test_the_lu_is_natural_order_superlu_and_none_when_singular():
    import scipy.sparse as sps
    A = sps.csc_matrix(np.array([[2.0, 1.0], [1.0, 3.0]]))
    lu = sparse_lu.factorise(A)
    assert np.allclose(A @ lu.solve(np.array([1.0, 2.0])), [1.0, 2.0])
    assert sparse_lu.factorise(sps.csc_matrix(np.array([[1.0, 2.0], [2.0, 4.0]]))) is None
    assert sparse_lu.factorise(sps.csc_matrix(np.array([[math.nan, 0.0], [0.0, 1.0]]))) is None


def test_the_algebraic_check_computes_an_lu_unless_given_one():
    import scipy.sparse as sps
    from kinetic_bvp.bvp.error import algebraic_check
    A = sps.csc_matrix(2.0 * np.eye(3))
    norm, step = algebraic_check(A, np.ones(3))                 # no LU given: one is computed
    assert norm == pytest.approx(0.5) and step == pytest.approx(0.5)
    assert algebraic_check(A, np.ones(3), lu=sparse_lu.factorise(A)) == (norm, step)
    assert algebraic_check(A, np.ones(3), lu=None) == (math.inf, math.inf)   # the caller's LU: singular


def test_one_remembered_jacobian_per_workspace():
    # a refinement ladder solves on several N; only the collocation in use keeps its J and LU
    ws = Workspace(BRATU)
    col, w0, P, mesh = start_point(ws, 1.0)
    start = col.decode(w0, mesh, P[1 + N:1 + N + 2], np.zeros(0))[0]
    ws.solve_on_mesh([3.0], mesh, start, np.zeros(0), method="newton")
    assert col._point is not None
    ws.collocation(2 * N)
    assert col._point is None
    # and the remembered residual cannot be written into by a caller
    fun, p, info = ws.solve_on_mesh([3.0], mesh, start, np.zeros(0), method="newton")
    with pytest.raises(ValueError):
        info["g"][0] = 1.0
