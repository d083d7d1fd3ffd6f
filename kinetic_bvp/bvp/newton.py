"""The nonlinear solve of a collocation system: one policy for every client.

:class:`Workspace` holds the collocation NLPs of one BVP, degree and scheme (built once per
number of intervals N: the mesh and the variable scales are NLP parameters) and solves the
square collocation system on a mesh by the policy of :class:`SolvePolicy`:

1. Variables are scaled by max(max |x_j|, ``scale_floor``) of the starting profile, unknown
   parameters by max(|p_k|, ``scale_floor``).
2. Newton's method (:func:`newton_iterations`: the iteration and line search of CasADi's ``newton``
   rootfinder, on the assembled block-banded Jacobian and its sparse LU, :mod:`~kinetic_bvp.bvp.sparse_lu`,
   shared with the predictor and the checks below; CasADi's rootfinder where scipy is missing); if it
   fails and N <= ``ipopt_max_intervals``, IPOPT on the same equations with the BVP's bounds (zero
   objective, exact Hessian, MUMPS without its own scaling; ``max_wall_time`` from the caller's
   deadline when it has one).
3. A solve is accepted on its residual, whichever method stopped: max |g| <= max(10
   ``newton_tol``, the round-off floor) with the iterate inside the bounds (for IPOPT, which
   must also report success, 10 max(``newton_tol``, ``ipopt_tol``)).  The round-off floor
   scales with the problem: 10 eps max_j sum_r |C_rj| / min h (the collocation rows are
   divided by h), and, row by row, 10 eps (|J| |w|)_i, the rounding error of evaluating row i
   at w (a linear problem with 1/eps coefficients has residuals of order eps / eps there, far
   above a fixed absolute 1e-10).  Newton also stops without "success" when its steps fall
   below its own threshold with the residual at that floor; the residual test accepts those.
   Last, error-oriented (Deuflhard, *Newton Methods for Nonlinear Problems*, 2004, sec. 2.1):
   a residual above both floors but at most ``ERROR_ORIENTED_MAX_RESIDUAL`` is accepted when
   the Newton correction from the iterate, the estimate of its error in the scaled variables,
   is at most ``newton_tol`` (rows whose terms nearly cancel round above |J| |w| eps: the
   incline's energy balance near nu = 0.60 stagnates at |g| ~ 1.5e-9 with corrections of 6e-12).
"""
from __future__ import annotations

import contextlib
import io as _io
import math
import time
from dataclasses import dataclass

import numpy as np

from . import sparse_lu
from .collocation import Collocation
from .error import algebraic_check
from .fastcall import buffered
from .mesh import MeshFunction
from .problem import BVP


@dataclass(frozen=True)
class SolvePolicy:
    """Settings of :meth:`Workspace.solve_on_mesh` (module docstring)."""

    newton_tol: float = 1e-10
    newton_max_iter: int = 30
    ipopt_tol: float = 1e-10
    ipopt_max_iter: int = 300
    ipopt_max_intervals: int = 400
    scale_floor: float = 1.0
    method: str = "auto"                   # "auto", or "newton"/"ipopt" to force one for every solve
    time_limit_s: float | None = None      # IPOPT's max_wall_time when there is no deadline


#: the largest residual the error-oriented acceptance of :meth:`Workspace._small` takes: the
#: incline's verification limit on the NLP residual (Solution.finalize, 1e-8)
ERROR_ORIENTED_MAX_RESIDUAL = 1e-8


def roundoff_floor(col: Collocation, P) -> float:
    """Smallest collocation residual round-off lets Newton reach: the rows are
    (sum_r C_rj z_r)/h - f/x_scale, so 10 eps max_j sum_r |C_rj| / min h (|z| <= 1)."""
    h = np.asarray(P)[col.bvp.n_theta:col.bvp.n_theta + col.N]
    return 10.0 * np.finfo(float).eps * float(np.abs(col.C).sum(axis=0).max()) / float(h.min())


#: Newton's step test (CasADi's ``abstolStep`` default): a correction with max |dw| at most this ends
#: the iteration (the residual test of :meth:`Workspace._small` then decides)
NEWTON_STEP_TOL = 1e-12


def newton_iterations(col: Collocation, w0, P, abstol: float, max_iter: int, line_search: bool = True,
                      step_tol: float = NEWTON_STEP_TOL):
    """Newton's method on the collocation system g(w, P) = 0 from w0: (w, status, iterations, success).

    The iteration of CasADi's ``newton`` rootfinder (casadi/solvers/newton.cpp), on the Jacobian and
    LU of :meth:`~kinetic_bvp.bvp.collocation.Collocation.jacobian_at` / ``factor_at``: at each
    iterate, stop if max |g| <= ``abstol``; else dw = J^-1 g, stop if max |dw| <= ``step_tol``; with
    ``line_search``, halve alpha from 1 until max |g(w - alpha dw)| <= (1 - alpha / 2) max |g(w)|
    (failure once alpha max |dw| <= ``step_tol``); at most ``max_iter`` iterates are evaluated.
    Unlike CasADi's, the full step is evaluated with its Jacobian (the next iterate's, when the step
    is taken, as it is near a solution), and the last iterate's J and LU stay with the collocation for
    the predictor and the checks that follow.  ``success`` is the iteration's own claim; the
    acceptance is the residual test of :meth:`Workspace._small`.

    Non-finite values differ on purpose: CasADi's max |g| skips NaN (``std::max``), so it reports
    success on a NaN residual and can accept a trial point with NaN in it; here a non-finite residual
    at an iterate stops the iteration with that status, and a trial with one is rejected (alpha is
    halved), so failures that CasADi ran to ``max_iteration_reached`` stop earlier, and say why.
    """
    gcall = buffered(col.numeric()[0])
    w = np.array(w0, float)
    J, g = col.jacobian_at(w, P)
    it = 0
    while True:
        if it >= max_iter:
            return w, "max_iteration_reached", it, False
        it += 1
        if J is None:
            J, g = col.jacobian_at(w, P)
        if not np.all(np.isfinite(g)):
            return w, f"non-finite residual (NaN or Inf) at iteration {it}", it, False
        gmax = float(np.max(np.abs(g))) if g.size else 0.0
        if gmax <= abstol:
            return w, "success", it, True
        lu = col.factor_at(w, P)
        if lu is None:
            return w, f"singular or non-finite Jacobian at iteration {it}", it, False
        dw = lu.solve(g)
        if not np.all(np.isfinite(dw)):
            return w, f"non-finite Newton step at iteration {it}", it, False
        smax = float(np.max(np.abs(dw)))
        if smax <= step_tol:
            return w, "success", it, True
        if not line_search:
            del lu
            col.forget_point()
            w, J = w - dw, None
            continue
        # this iterate's J and LU are done with: free them before the next Jacobian is made (at
        # 10,000 intervals they are 70 MB; the line search needs dw alone)
        del lu
        J = None
        col.forget_point()
        alpha = 1.0
        while True:
            trial = w - alpha * dw
            if alpha == 1.0:
                Jt, gt = col.jacobian_at(trial, P)
            else:
                Jt, gt = None, np.asarray(gcall(trial, P)[0], float).ravel()
            if float(np.max(np.abs(gt))) <= (1.0 - alpha / 2.0) * gmax:      # False on NaN
                break
            if alpha * smax <= step_tol:
                return w, f"line search found no descent step at iteration {it}", it, False
            alpha *= 0.5
        w, g, J = trial, gt, Jt
        Jt = None          # J (and the remembered point) hold it; no second reference past the next step


def wall_budget(deadline: float | None, time_limit: float | None) -> float | None:
    """IPOPT's ``max_wall_time`` for the next call: the time left before ``deadline``, rounded
    down on the ladder 0.1 s x 2^(k/4) (at most 16 % below the time left, and only a few NLP
    solvers built per mesh size), at most ``time_limit``; 0 when less than 0.1 s is left; None
    (no limit) without deadline and limit.  Without this a call begun just before the deadline
    could run a whole ``time_limit`` past it (the stress run saw 94 s on a 60 s limit)."""
    if deadline is None:
        return None if time_limit is None else float(time_limit)
    left = deadline - time.perf_counter()
    if left < 0.1:
        return 0.0
    ladder = 0.1 * 2.0 ** (math.floor(4.0 * math.log2(left / 0.1)) / 4.0)
    return ladder if time_limit is None else min(float(time_limit), ladder)


class Workspace:
    """Collocation NLPs and solvers of one BVP, degree and scheme, cached per number of intervals.

    Pass the same workspace to successive solves (e.g. a chain eps = 1e-2, 1e-3, 1e-4, or the
    cases of a sweep) to reuse the builds.  ``deadline`` (a ``time.perf_counter()`` value or
    None) bounds IPOPT's wall time.
    """

    def __init__(self, bvp: BVP, degree: int = 3, scheme: str = "legendre", policy: SolvePolicy | None = None):
        self.bvp, self.degree, self.scheme = bvp, degree, scheme
        self.policy = policy or SolvePolicy()
        self.deadline: float | None = None
        self._cols: dict[int, Collocation] = {}
        self.build_time_s = 0.0
        #: the Newton iteration (col, w0, P, abstol, max_iter, line_search) -> (w, status, iterations,
        #: success) of :meth:`solve_on_mesh`: :func:`newton_iterations` (replaceable, e.g. by a scripted
        #: fake in tests of the acceptance rules)
        self.newton = newton_iterations

    def collocation(self, n: int) -> Collocation:
        """The (cached) collocation NLP on n intervals.  The other sizes' remembered Jacobians and
        LUs (:meth:`Collocation.jacobian_at`) are dropped: one J and LU per workspace, not one per
        mesh size of a refinement (70 MB each at 10,000 intervals)."""
        if n not in self._cols:
            t0 = time.perf_counter()
            self._cols[n] = Collocation(self.bvp, n, self.degree, self.scheme)
            self.build_time_s += time.perf_counter() - t0
        for m, col in self._cols.items():
            if m != n and col._point is not None:
                col.forget_point()
        return self._cols[n]

    def algebraic_check(self, n: int, w, P):
        """(||J^-1||_inf estimate, max |J^-1 g|) at w (:func:`~kinetic_bvp.bvp.error.algebraic_check`)."""
        col = self.collocation(n)
        if sparse_lu.available():
            J, gv = col.jacobian_at(w, P)
            return algebraic_check(J, gv, lu=col.factor_at(w, P))
        g, jac, _ = col.numeric()
        J, gv = jac(w, P)
        return algebraic_check(J, gv)

    def rhs(self, X: np.ndarray, p, theta) -> np.ndarray:
        """f at the columns of X (nx x M)."""
        X = np.asarray(X, float)
        if X.shape[1] == 0:
            return X.copy()
        k = self.bvp.rhs_kernel()
        return np.array(k(X, np.asarray(p, float), np.asarray(theta, float)))

    # ------------------------------------------------------------------
    def solve_on_mesh(self, theta, mesh, start: MeshFunction, p0, method: str = "auto", max_iter: int | None = None,
                      line_search: bool = True):
        """Collocation solution on ``mesh`` from ``start``: (fun, p, info).

        ``method``: "newton", "ipopt" or "auto" (Newton, then IPOPT on meshes up to
        ``ipopt_max_intervals``); ``policy.method`` other than "auto" overrides it.  ``info``:
        success, method, status, iterations, attempts (method, status, iterations, wall time),
        wall_time_s, residual (max |g|, scaled), worst (label of the largest residual), and the
        NLP's own w, P, g, x_scale, p_scale, collocation.  ``max_iter``: Newton's iteration cap
        instead of ``policy.newton_max_iter`` (a continuation corrector that needs more than a few
        iterations is better retried with a shorter step than pushed on).
        """
        pol = self.policy
        mesh = np.asarray(mesh, float)
        N = len(mesh) - 1
        col = self.collocation(N)
        vals = col.start_values(start, mesh)
        p0 = np.asarray(p0, float).ravel()
        xs, ps = col.scales(vals, p0, pol.scale_floor)
        w0 = col.encode(vals, p0, xs, ps)
        P = col.parameters(theta, np.diff(mesh), xs, ps)
        lb, ub = col.bounds(xs, ps)
        method = method if pol.method == "auto" else pol.method
        methods = ["newton", "ipopt"] if method == "auto" else [method]
        if method == "auto" and N > pol.ipopt_max_intervals:
            methods = ["newton"]      # IPOPT's MUMPS factorisations stall on large meshes (issue 4)
        attempts, iterations = [], 0
        t0 = time.perf_counter()
        captured = _io.StringIO()
        for m in methods:
            t1 = time.perf_counter()
            with contextlib.redirect_stdout(captured), contextlib.redirect_stderr(captured):
                w, g, ok, status, iters = self._run(m, col, w0, P, lb, ub, max_iter, line_search)
            attempts.append((m, status, iters, time.perf_counter() - t1))
            iterations += max(iters, 0)
            if ok:
                break
        info = {"success": ok, "method": m, "status": status, "iterations": iterations,
                "attempts": attempts, "N": N, "theta": np.array(theta, float),
                "wall_time_s": time.perf_counter() - t0, "w": w, "P": P, "g": g,
                "x_scale": xs, "p_scale": ps, "collocation": col}
        if np.all(np.isfinite(g)):
            k = int(np.argmax(np.abs(g)))
            info["residual"] = float(abs(g[k]))
            kind, name, i, j = col.row_labels()[k]
            if kind == "collocation":
                tk = mesh[i] + (mesh[i + 1] - mesh[i]) * col.tau[j]
            else:                          # continuity: end of interval i; bc_a: t = 0; bc_b: t = 1
                tk = mesh[min(i + (kind == "continuity"), N)]
            info["worst"] = f"{kind} row of {name!r}, interval {i}, t = {tk:.6g}"
        else:
            info["residual"] = math.inf
            info["worst"] = "non-finite residual (NaN or Inf in f or in the boundary conditions)"
        fun, p = col.decode(w, mesh, xs, ps)
        return fun, p, info

    def _small(self, col, w, P, g, tol: float) -> bool:
        """The acceptance test of the module docstring on a finite residual g at w."""
        gmax = float(np.max(np.abs(g)))
        if gmax <= max(10.0 * tol, roundoff_floor(col, P)):
            return True
        # the row-wise rounding floor, only where the plain test fails (it costs a Jacobian)
        if sparse_lu.available():
            absJw = abs(col.jacobian_at(w, P)[0]) @ np.abs(w)
        else:
            J = col.numeric()[1](w, P)[0]
            r, c = (np.asarray(v, dtype=np.int64) for v in J.sparsity().get_triplet())
            absJw = np.bincount(r, weights=np.abs(np.array(J.nonzeros(), float).ravel() * w[c]), minlength=col.n_g)
        floor = 10.0 * np.finfo(float).eps * absJw
        if bool(np.all(np.abs(g) <= np.maximum(10.0 * tol, floor))):
            return True
        # error-oriented (Deuflhard): where the rows' own rounding (terms that nearly cancel, as
        # the dense branch's production and dissipation near nu = 0.60) keeps |g| above both
        # floors, the iterate is accepted when the Newton correction it would take, its error
        # estimate in the scaled variables, is below tol, and |g| is within the verification's
        # limit (ERROR_ORIENTED_MAX_RESIDUAL)
        if gmax > ERROR_ORIENTED_MAX_RESIDUAL:
            return False
        dw = col.newton_correction(w, P)
        return bool(np.all(np.isfinite(dw)) and np.max(np.abs(dw)) <= tol)

    def ipopt_options(self, wall: float | None = None) -> dict:
        """The IPOPT options of a solve (``wall``: its max_wall_time, :func:`wall_budget`).

        mumps_scaling 0: the variables and equations are scaled already, and MUMPS's own scaling of
        this square KKT system (zero Hessian block) is what made IPOPT stall on meshes of 600+
        intervals (issue 4); exact Hessian (built on the mapped one-interval graph, so cheap): the
        limited-memory approximation fails more often from cold guesses."""
        pol = self.policy
        opts = {"ipopt.tol": pol.ipopt_tol, "ipopt.constr_viol_tol": pol.ipopt_tol,
                "ipopt.max_iter": pol.ipopt_max_iter, "ipopt.mumps_scaling": 0,
                "ipopt.hessian_approximation": "exact"}
        if wall is not None:
            opts["ipopt.max_wall_time"] = float(wall)
        return opts

    def _run(self, m, col, w0, P, lb, ub, max_iter: int | None = None, line_search: bool = True):
        """One Newton or IPOPT run: (w, g, ok, status, iterations). CasADi's messages are captured."""
        pol = self.policy
        if m == "newton" and sparse_lu.available():
            t0 = time.perf_counter()
            try:
                w, status, iters, _ = self.newton(col, w0, P, pol.newton_tol,
                                                  int(max_iter or pol.newton_max_iter), line_search)
            except RuntimeError as e:   # the evaluation itself failed
                w, iters = np.full_like(w0, np.nan), 0
                status = "error: " + (str(e).strip().splitlines() or ["?"])[-1][:200]
            col.account(time.perf_counter() - t0)
            rst = {"iter_count": iters}
        elif m == "newton":             # without scipy: CasADi's rootfinder (csparse)
            opts = {"abstol": pol.newton_tol, "max_iter": int(max_iter or pol.newton_max_iter)}
            if not line_search:
                opts["line_search"] = False
            rf = col.solver("newton", opts)
            t0 = time.perf_counter()
            try:
                w = np.array(rf(w0, P)).ravel()
                rst = rf.stats()
            except RuntimeError as e:   # casadi raises on NaN in the first evaluation
                w = np.full_like(w0, np.nan)
                err = (str(e).strip().splitlines() or ["?"])[-1][:200]
                rst = {"success": False, "return_status": f"error: {err}", "iter_count": 0}
            col.account(time.perf_counter() - t0)
            status = rst.get("return_status", "?") or "stopped"
        else:
            wall = wall_budget(self.deadline, pol.time_limit_s)
            if wall is not None and wall <= 0.0:
                return (np.full_like(w0, np.nan), np.full(col.n_g, np.nan), False,
                        "time limit reached before IPOPT could start", 0)
            solver = col.solver("ipopt", self.ipopt_options(wall))
            try:
                w = np.array(solver(x0=w0, p=P, lbg=0, ubg=0, lbx=lb, ubx=ub)["x"]).ravel()
                rst = solver.stats()
            except RuntimeError as e:   # its stats would be an earlier call's: report the error
                w = np.full_like(w0, np.nan)
                rst = {"success": False, "iter_count": 0,
                       "return_status": "failed: " + (str(e).strip().splitlines() or ["?"])[-1][:200]}
            status = rst.get("return_status", "?")
        g = col.residual_at(w, P) if sparse_lu.available() else np.array(col.numeric()[0](w, P)).ravel()
        finite = bool(np.all(np.isfinite(g)))
        tol = pol.newton_tol if m == "newton" else max(pol.newton_tol, pol.ipopt_tol)
        small = finite and self._small(col, w, P, g, tol)
        inside = bool(np.all(w >= lb - 1e-12) and np.all(w <= ub + 1e-12))
        ok = small and inside
        if m == "ipopt":
            ok = ok and bool(rst.get("success", False))
        if ok:
            status = "success" if m == "newton" else status
        elif small:
            status = "left physical range"
        elif status == "success":          # Newton's claim, not borne out by the residual
            status = "residual too large" if finite else "success (but the residual is not finite)"
        elif status == "Solve_Succeeded":
            status += " (but the residual is not finite)" if not finite else " (residual too large)"
        return w, g, ok, status, int(rst.get("iter_count", -1))
