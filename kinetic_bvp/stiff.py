"""A generic adaptive driver for :class:`~kinetic_bvp.collocation.BVP` and classical stiff test problems.

:func:`solve_generic` solves any collocation BVP (x' = f(x, p, theta) on t in [0, 1],
separated boundary conditions) to a requested tolerance on the error of the
solution, with continuation in the known parameters theta (the perturbation
parameter of a singularly perturbed problem), and returns its own estimate of
the error.  :data:`PROBLEMS` holds five singularly perturbed problems of
J. R. Cash's BVP test set with exact solutions (linear and nonlinear, boundary
and interior layers) used to measure how good that estimate is
(``tests/test_stiff.py``, ``scripts/stiff_problems.py``, ``docs/stiff.md``);
:data:`BURGERS_SHOCK` is a negative control that must be reported as ill-conditioned.

Algorithm of :func:`solve_generic`
----------------------------------
Error measure (COLNEW's mixed absolute/relative test [2]_, with the scale
taken per mesh interval): on mesh interval I_i the error of state j is
max_{t in I_i} |x_h,j(t) - x_j(t)| / (1 + max_{t in I_i} |x_j(t)|), sampled
at ``n_sample`` evenly spaced points of the interval (ends included), and
the error of the solution is the largest over intervals and states (all
states, so for a second-order problem y and y' alike).  The per-interval
scale keeps the measure relative inside a layer of large amplitude without
a spike where a large component crosses zero (T9's y' ~ 1e6 does, at x = 0).

1. **Collocation solve on a mesh.**  The square system of
   :class:`~kinetic_bvp.collocation.Collocation` (mesh and variable scales
   are NLP parameters: one build per number of intervals N) is solved by
   CasADi's Newton rootfinder; if Newton fails and N <=
   ``ipopt_max_intervals``, by IPOPT (zero objective, the same equations,
   the BVP's bounds).  Variables are scaled by max(1, max |x_j|) of the
   starting profile.
2. **Continuation** from ``theta_start`` (where ``guess`` is a fair start)
   to ``theta``: theta(s) = theta_start^(1-s) theta^s componentwise
   (geometric; linear for a component that changes sign or is zero), s
   from 0 to 1, first step one decade of the widest-ranging component.
   Each step is solved by Newton on the current mesh from the previous
   solution, then the mesh is redistributed twice (step 4 at the same
   nominal N, so the NLP is mostly reused) and the step re-solved there,
   so the mesh follows the layer as it thins.  The step in s doubles after
   an easy step (<= 4 Newton iterations) and halves after a failure; below
   ``min_step`` the continuation stops (status 3).  This is the classical
   way to reach small perturbation parameters ([3]_, [5]_, [1]_ Ch. 8).
3. **Error estimate** at the target theta.  (a) Discretisation error: the
   problem is re-solved on the mesh with every interval halved, from the
   interpolated solution, and the error of the coarse solution x_h is
   estimated by extrapolation, |x_h - x_{h/2}| / (1 - 2^-(K+1)) in the
   measure above.  The factor assumes the error falls by 2^(K+1) from h to
   h/2: the uniform order K+1 of collocation at K points ([1]_ Ch. 5);
   the mesh values converge faster (order 2K-1 Radau, 2K Gauss-Legendre),
   which only brings the factor closer to 1.  This is the COLSYS/COLNEW
   estimate ([2]_, [1]_ Ch. 9), except that it is the *coarse*
   solution's error that is estimated and that solution that is returned:
   the estimate only needs |x_{h/2} - x| << |x_h - x| and hardly depends on
   the actual rate, whereas the finer solution's error, |x_h - x_{h/2}| /
   (2^(K+1) - 1), is only as good as the assumed rate.  The finer solution
   is returned too (``fine``), without an estimate of its own.
   (b) Algebraic error: the next Newton correction J^-1 g at the returned
   solution (sparse LU of the collocation Jacobian, scaled variables), with
   an estimate of ||J^-1||.  Halving the mesh cannot see an error of the
   algebraic solve, as the halved-mesh solve starts from the coarse
   solution and leaves a nearly singular direction where it was; (b) does
   (the supersensitive Burgers shock, :data:`BURGERS_SHOCK`, [7]_).  If it
   exceeds tol the result is status 5.  ``error_estimate`` = (a) + (b).
4. **Mesh selection** (de Boor's method as in COLSYS, [1]_ Ch. 9,
   [4]_).  The K-th derivative of the collocation polynomial is constant
   on each interval; its jumps between neighbours over the distance of
   their midpoints estimate x^(K+1), and the local error behaves as
   C h^(K+1) |x^(K+1)| / (1 + |x|).  The new mesh equidistributes the
   monitor rho = max_j (|x_j^(K+1)| / (1 + |x_j|))^(1/(K+1))
   (:func:`~kinetic_bvp.collocation.equidistribute`, floor 5 % of the
   mean) and is then graded so that neighbouring intervals differ by at
   most a factor 2 (:func:`limit_ratio`, splitting intervals).  Without
   the grading, Gauss-Legendre meshes jumped from h = 0.1 eps in the layer
   to h ~ 100 eps next to it; there h lambda >> 1, the scheme is in its
   stiff regime (stability function -> (-1)^K), the error of those
   intervals did not fall on halving, and the estimate drifted (1.7 times
   the true error on T2 at eps = 1e-4).  The number of intervals comes
   from the estimate: with C calibrated by the largest extrapolated
   interval error against the largest C h^(K+1) rho^(K+1),
   N' = (int rho) (4 C / tol)^(1/(K+1)) (aiming at tol/4), between N and
   4 N per pass, a multiple of 8, before the grading adds intervals.
   Steps 1, 3 and 4 repeat until the estimate is at most tol (status 0),
   the next mesh would exceed ``max_intervals`` (status 1) or
   ``max_refinements`` passes are spent (status 4).

Choice of scheme.  The default is Gauss-Legendre collocation, a symmetric
scheme (the incline's too).  Radau IIA collocation (an option) is one-sided:
its stability function tends to 0 at +infinity, so on an interval with
h lambda >> 1 for an *increasing* mode (lambda > 0: a layer at the right
end, or on the left of a turning point or corner) the discrete mode decays
instead of growing and the dichotomy of the BVP is lost ([1]_ Ch. 10,
[6]_); it also has a real pole (h lambda ~ 3.6 for K = 3) where the
interval's collocation block is singular.  On T2 (eps y'' = y', layer at
x = 1) at eps = 1e-4, on layer-adapted (Shishkin) meshes of 32, 64 and 128
intervals, Radau K = 3 has an error of 1.4 in y (which ranges over [0, 1])
that does not decrease, Gauss-Legendre 2e-3, 4e-4, 4e-5; the driver with
Radau fails (status 2 or 5, never 0) on T2, T6 and T20 at small eps
(``docs/stiff.md``).

Statuses (``GenericResult.status``, scipy ``solve_bvp`` style):

* 0 -- the estimated error is at or below ``tol``.
* 1 -- the error estimate is above ``tol`` and the next mesh would exceed
  ``max_intervals``; the solution on the largest mesh is returned.
* 2 -- the collocation system was not solved (Newton, then IPOPT): the
  message names the solver statuses and the largest residual (equation,
  interval, t).  If it is the halved-mesh solve of the error estimate that
  failed, the coarse solution is returned without an estimate.
* 3 -- the continuation in theta stopped: the step fell below ``min_step``
  or ``max_steps`` were used; the last converged theta is reported and the
  solution there returned.
* 4 -- ``max_refinements`` mesh passes without meeting ``tol``.
* 5 -- the algebraic error (next Newton correction) exceeds ``tol``: the
  collocation equations do not determine the solution to the tolerance
  (nearly singular Jacobian); refining the mesh cannot help.

References
----------
.. [1] U. M. Ascher, R. M. M. Mattheij, R. D. Russell, *Numerical Solution
       of Boundary Value Problems for Ordinary Differential Equations*,
       SIAM, 1995 (Ch. 5 collocation, Ch. 8 continuation, Ch. 9 error
       estimation and mesh selection, Ch. 10 singular perturbations).
.. [2] G. Bader, U. M. Ascher, "A new basis implementation for a mixed order
       boundary value ODE solver" (COLNEW), SIAM J. Sci. Stat. Comput. 8
       (1987) 483-500; U. M. Ascher, J. Christiansen, R. D. Russell,
       "Collocation software for boundary-value ODEs" (COLSYS), ACM TOMS 7
       (1981) 209-222.
.. [3] J. R. Cash, G. Moore, R. W. Wright, "An automatic continuation
       strategy for the solution of singularly perturbed linear two-point
       boundary value problems", J. Comput. Phys. 122 (1995) 266-279; the
       test problems: J. R. Cash, "BVP test problems" (bvpT1..bvpT33),
       https://archimede.uniba.it/~bvpsolvers/testsetbvpsolvers/ .
.. [4] C. de Boor, "Good approximation by splines with variable knots II",
       Lecture Notes in Math. 363 (1974) 12-20.
.. [5] J. Kierzenka, L. F. Shampine, "A BVP solver based on residual
       control and the Matlab PSE", ACM TOMS 27 (2001) 299-316 (scipy's
       ``solve_bvp``; continuation in the parameter for singular
       perturbations).
.. [6] U. M. Ascher, R. Weiss, "Collocation for singular perturbation
       problems II: linear first order systems without turning points",
       Math. Comp. 43 (1984) 157-187.
.. [7] J. G. L. Laforgue, R. E. O'Malley, "Shock layer movement for
       Burgers' equation", SIAM J. Appl. Math. 55 (1995) 332-347.
"""
from __future__ import annotations

import contextlib
import io as _io
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from .collocation import BVP, Collocation, MeshFunction, collocation_matrices, equidistribute, mesh_nodes

STATUS_MESSAGES = {
    0: "The estimated error is at or below the tolerance.",
    1: "The maximum number of mesh intervals is reached before the tolerance is met.",
    2: "The collocation system was not solved.",
    3: "The continuation in theta stopped before the target.",
    4: "The maximum number of mesh refinements is spent before the tolerance is met.",
    5: "The collocation system is too ill-conditioned for the tolerance.",
}


# ---------------------------------------------------------------------------
# Result and workspace
# ---------------------------------------------------------------------------
@dataclass
class GenericResult:
    """Outcome of :func:`solve_generic`.

    ``fun`` is the returned collocation solution on t in [0, 1] (``None`` only
    if nothing was ever solved), ``p`` its unknown parameters, ``theta`` the
    parameters it solves (the target unless the continuation stopped).
    ``error_estimate`` is the estimated error of ``fun`` in the measure of the
    module docstring (NaN when not estimated): ``discretization_error`` (the
    extrapolated halved-mesh difference; ``interval_error`` per interval) plus
    ``algebraic_error`` (the next Newton correction), with
    ``inverse_jacobian_norm`` an estimate of ||J^-1||_inf (scaled variables).
    ``fine``/``p_fine`` are the halved-mesh solution, ``defect`` the largest
    relative residual |x_h' - f| / (1 + |f|) between collocation points (for
    comparison only), ``history`` one dict per collocation solve.
    """

    status: int
    message: str
    fun: MeshFunction | None
    p: np.ndarray
    theta: np.ndarray
    tol: float
    error_estimate: float = math.nan
    discretization_error: float = math.nan
    algebraic_error: float = math.nan
    inverse_jacobian_norm: float = math.nan
    interval_error: np.ndarray | None = None
    fine: MeshFunction | None = None
    p_fine: np.ndarray | None = None
    defect: float = math.nan
    continuation_steps: int = 0
    refinements: int = 0
    history: list = field(default_factory=list)
    wall_time_s: float = 0.0

    @property
    def success(self) -> bool:
        return self.status == 0

    @property
    def n_intervals(self) -> int:
        return self.fun.N if self.fun is not None else 0

    @property
    def iterations(self) -> int:
        """Newton (and IPOPT) iterations of all the solves."""
        return int(sum(max(h["iterations"], 0) for h in self.history))


class Workspace:
    """Collocation NLPs and solvers of one BVP, degree and scheme, cached per number of intervals.

    Pass the same workspace to successive :func:`solve_generic` calls (e.g. a
    chain eps = 1e-2, 1e-3, 1e-4) to reuse the builds.
    """

    def __init__(self, bvp: BVP, degree: int = 3, scheme: str = "legendre",
                 newton_tol: float = 1e-10, newton_max_iter: int = 30, ipopt_tol: float = 1e-10,
                 ipopt_max_iter: int = 300, ipopt_max_intervals: int = 400):
        self.bvp, self.degree, self.scheme = bvp, degree, scheme
        self.newton_tol, self.newton_max_iter = newton_tol, newton_max_iter
        self.ipopt_tol, self.ipopt_max_iter = ipopt_tol, ipopt_max_iter
        self.ipopt_max_intervals = ipopt_max_intervals
        self._cols: dict[int, Collocation] = {}
        self._jac: dict[int, ca.Function] = {}
        self.build_time_s = 0.0

    def collocation(self, n: int) -> Collocation:
        if n not in self._cols:
            t0 = time.perf_counter()
            self._cols[n] = Collocation(self.bvp, n, self.degree, self.scheme)
            self.build_time_s += time.perf_counter() - t0
        return self._cols[n]

    def algebraic_check(self, n: int, w, P):
        """(||J^-1||_inf estimate, max |J^-1 g|) at w in the scaled variables; (inf, inf) if J is singular.

        J^-1 g is the next Newton correction: the error left by the algebraic solve, to first
        order.  The norm is Hager and Higham's estimate (scipy ``onenormest``) of ||J^-T||_1
        on a sparse LU of J.
        """
        try:
            import scipy.sparse as sps
            import scipy.sparse.linalg as spla
        except ImportError:          # scipy is optional: no check (reported as NaN)
            return math.nan, 0.0
        col = self.collocation(n)
        if n not in self._jac:
            self._jac[n] = col.jacobian_function()
        J = self._jac[n](w, P)
        r, c = J.sparsity().get_triplet()
        A = sps.csc_matrix((np.array(J.nonzeros()).ravel(), (r, c)), shape=J.shape)
        g = np.array(col.g_fun(w, P)).ravel()
        try:
            lu = spla.splu(A)
        except RuntimeError:
            return math.inf, math.inf
        step = lu.solve(g)
        op = spla.LinearOperator(A.shape, matvec=lambda b: lu.solve(np.asarray(b, float).ravel(), trans="T"),
                                 rmatvec=lambda b: lu.solve(np.asarray(b, float).ravel()), dtype=float)
        norm = float(spla.onenormest(op))
        bad = not (np.isfinite(norm) and np.all(np.isfinite(step)))
        return (math.inf, math.inf) if bad else (norm, float(np.max(np.abs(step))))

    def rhs(self, X: np.ndarray, p, theta) -> np.ndarray:
        """f at the columns of X (nx x M)."""
        return np.array(self.bvp.rhs(X, np.asarray(p, float), np.asarray(theta, float)))

    # ------------------------------------------------------------------
    def solve_on_mesh(self, theta, mesh, start: MeshFunction, p0, method: str = "auto"):
        """Collocation solution on ``mesh`` from ``start``: (fun, p, info).

        ``method``: "newton", "ipopt" or "auto" (Newton, then IPOPT on meshes up to
        ``ipopt_max_intervals``).  ``info``: success, method, status, iterations,
        wall_time_s, residual (max |g|, scaled), worst (label of the largest residual).
        """
        mesh = np.asarray(mesh, float)
        N = len(mesh) - 1
        col = self.collocation(N)
        tn = mesh_nodes(mesh, col.tau)
        if start.N == N and np.array_equal(start.mesh, mesh) and np.array_equal(start.tau, col.tau):
            vals = start.node_values()
        else:
            vals = start(tn)
        xs = np.maximum(np.max(np.abs(vals), axis=1), 1.0)
        p0 = np.asarray(p0, float).ravel()
        ps = np.maximum(np.abs(p0), 1.0)
        w0 = col.pack(vals[:, :-1], vals[:, -1], p0, xs, ps)
        P = col.parameters(theta, np.diff(mesh), xs, ps)
        methods = ["newton", "ipopt"] if method == "auto" else [method]
        if method == "auto" and N > self.ipopt_max_intervals:
            methods = ["newton"]
        attempts, iterations = [], 0
        t0 = time.perf_counter()
        captured = _io.StringIO()
        for m in methods:
            with contextlib.redirect_stdout(captured), contextlib.redirect_stderr(captured):
                w, ok, status, iters = self._run(m, col, w0, P, xs, ps)
            attempts.append(f"{m}: {status} ({iters} iterations)")
            iterations += max(iters, 0)
            if ok:
                break
        g = np.array(col.g_fun(w, P)).ravel()
        info = {"success": ok, "method": m, "status": status, "iterations": iterations,
                "attempts": attempts, "N": N, "theta": np.array(theta, float),
                "wall_time_s": time.perf_counter() - t0, "w": w, "P": P}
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
        Z, xe, p = col.unpack(w, xs, ps)
        return MeshFunction(mesh, col.tau, Z, xe), p, info

    def _run(self, m, col, w0, P, xs, ps):
        if m == "newton":
            rf = col.solver("newton", {"abstol": self.newton_tol, "max_iter": self.newton_max_iter})
            try:
                w = np.array(rf(w0, P)).ravel()
            except RuntimeError:
                w = np.full_like(w0, np.nan)
            st = rf.stats()
            g = np.array(col.g_fun(w, P)).ravel()
            ok = bool(st.get("success", False)) and bool(np.all(np.isfinite(g))) \
                and float(np.max(np.abs(g))) <= 10 * self.newton_tol
            status = st.get("return_status") or ("success" if st.get("success") else "not converged")
            if st.get("success", False) and not ok:
                status += " (residual too large)" if np.all(np.isfinite(g)) else " (but the residual is not finite)"
            return w, ok, status, int(st.get("iter_count", -1))
        opts = {"ipopt.tol": self.ipopt_tol, "ipopt.constr_viol_tol": self.ipopt_tol,
                "ipopt.max_iter": self.ipopt_max_iter, "ipopt.mumps_scaling": 0}
        solver = col.solver("ipopt", opts)
        lb, ub = col.bounds(xs, ps)
        try:
            w = np.array(solver(x0=w0, p=P, lbg=0, ubg=0, lbx=lb, ubx=ub)["x"]).ravel()
        except RuntimeError as err:     # its stats would be an earlier call's: report the error
            return np.full_like(w0, np.nan), False, "failed: " + (str(err).strip().splitlines() or ["?"])[-1][:200], 0
        st = solver.stats()
        g = np.array(col.g_fun(w, P)).ravel()
        ok = bool(st.get("success", False)) and bool(np.all(np.isfinite(g))) \
            and float(np.max(np.abs(g))) <= 10 * max(self.ipopt_tol, self.newton_tol)
        status = st.get("return_status", "?")
        if st.get("success", False) and not ok:
            status += " (residual too large)" if np.all(np.isfinite(g)) else " (but the residual is not finite)"
        return w, ok, status, int(st.get("iter_count", -1))


# ---------------------------------------------------------------------------
# Error estimate and mesh selection
# ---------------------------------------------------------------------------
def halved(mesh: np.ndarray) -> np.ndarray:
    """The mesh with every interval halved."""
    mesh = np.asarray(mesh, float)
    out = np.empty(2 * len(mesh) - 1)
    out[0::2] = mesh
    out[1::2] = 0.5 * (mesh[:-1] + mesh[1:])
    return out


def sample_points(mesh: np.ndarray, n_sample: int) -> np.ndarray:
    """n_sample evenly spaced points in every interval (both ends included): N x n_sample."""
    mesh = np.asarray(mesh, float)
    s = np.linspace(0.0, 1.0, n_sample)
    return mesh[:-1, None] + np.diff(mesh)[:, None] * s[None, :]


def scaled_error(fun: MeshFunction, reference: Callable, n_sample: int = 9) -> np.ndarray:
    """Per interval of fun's mesh: max_j max_s |fun_j - ref_j| / (1 + max_s |ref_j|).

    s runs over ``n_sample`` evenly spaced points of the interval; ``reference(t)``
    returns nx x M values.  The scale 1 + max |ref_j| over the interval (not at each
    point) keeps the measure relative in layers of large amplitude without making it
    spike where a large component crosses zero.
    """
    t = sample_points(fun.mesh, n_sample)
    a = fun(t.ravel())
    b = np.asarray(reference(t.ravel()), float)
    nx, (N, ns) = a.shape[0], t.shape
    d = np.abs(a - b).reshape(nx, N, ns).max(axis=2)
    size = 1.0 + np.abs(b).reshape(nx, N, ns).max(axis=2)
    return (d / size).max(axis=0)


def richardson_estimate(coarse: MeshFunction, fine: MeshFunction, n_sample: int = 9) -> np.ndarray:
    """Extrapolated error of ``coarse`` per interval from the halved-mesh solution ``fine``."""
    K = coarse.K
    return scaled_error(coarse, fine, n_sample) / (1.0 - 2.0 ** -(K + 1))


def monitor(fun: MeshFunction) -> np.ndarray:
    """De Boor's monitor per interval: max_j (|x_j^(K+1)| / (1 + |x_j|))^(1/(K+1)).

    x^(K) is the constant K-th derivative of the polynomial on each interval
    (K! times its leading coefficient, a divided difference of the node values);
    x^(K+1) is estimated by the jumps of x^(K) over the distance of the interval
    midpoints, the larger of the two neighbours of an interval.
    """
    K, N, nx = fun.K, fun.N, fun.Z.shape[0]
    tau = fun.tau
    h = np.diff(fun.mesh)
    wts = np.array([1.0 / np.prod([tau[r] - tau[q] for q in range(K + 1) if q != r]) for r in range(K + 1)])
    Zb = fun.Z.reshape(nx, N, K + 1)
    DK = math.factorial(K) * (Zb @ wts) / h[None, :] ** K            # nx x N
    if N == 1:
        slope = np.zeros((nx, 1))
    else:
        jumps = np.abs(np.diff(DK, axis=1)) / (0.5 * (h[:-1] + h[1:]))[None, :]   # nx x N-1
        slope = np.zeros((nx, N))
        slope[:, :-1] = jumps
        slope[:, 1:] = np.maximum(slope[:, 1:], jumps)
    size = 1.0 + np.max(np.abs(Zb), axis=2)                           # nx x N
    return np.max((slope / size) ** (1.0 / (K + 1)), axis=0)


def limit_ratio(mesh: np.ndarray, ratio: float = 2.0) -> np.ndarray:
    """Split intervals (in halves) until no interval is more than ``ratio`` times a neighbour."""
    mesh = np.asarray(mesh, float)
    while True:
        h = np.diff(mesh)
        big = np.zeros(len(h), bool)
        big[1:] |= h[1:] > ratio * h[:-1]
        big[:-1] |= h[:-1] > ratio * h[1:]
        if not big.any():
            return mesh
        mesh = np.sort(np.concatenate([mesh, 0.5 * (mesh[:-1] + mesh[1:])[big]]))


def select_mesh(fun: MeshFunction, n_new: int, ratio: float = 2.0) -> np.ndarray:
    """A mesh of about n_new intervals equidistributing :func:`monitor` of fun, neighbours within ``ratio``."""
    rho = np.maximum(monitor(fun), 1e-300)
    q = fun.K + 1
    return limit_ratio(equidistribute(fun.mesh, (np.diff(fun.mesh) * rho) ** q, q, n_new), ratio)


def predicted_intervals(fun: MeshFunction, interval_error: np.ndarray, tol: float, safety: float = 4.0) -> int:
    """N' such that an equidistributed mesh is predicted to give max error tol/safety."""
    q = fun.K + 1
    rho = monitor(fun)
    h = np.diff(fun.mesh)
    local = (h * rho) ** q
    if not np.any(local > 0):
        return fun.N
    C = float(np.max(interval_error)) / float(np.max(local))
    return int(math.ceil(float(np.sum(h * rho)) * (C * safety / tol) ** (1.0 / q)))


# ---------------------------------------------------------------------------
# The driver
# ---------------------------------------------------------------------------
def _as_start(guess, n_intervals: int, tau) -> MeshFunction:
    if isinstance(guess, GenericResult):
        guess = guess.fun
    if isinstance(guess, MeshFunction):
        return guess
    mesh = np.linspace(0.0, 1.0, n_intervals + 1)
    tn = mesh_nodes(mesh, tau)
    vals = np.atleast_2d(np.asarray(guess(tn), float))
    return MeshFunction(mesh, np.asarray(tau), vals[:, :-1], vals[:, -1])


def _path(theta_start, theta):
    a, b = np.asarray(theta_start, float), np.asarray(theta, float)
    geo = (a * b) > 0

    def at(s):
        out = a + s * (b - a)
        out[geo] = a[geo] * (b[geo] / a[geo]) ** s
        return out
    span = np.abs(np.log(b[geo] / a[geo])) if np.any(geo) else np.zeros(0)
    return at, float(span.max()) if span.size else 0.0


def solve_generic(bvp: BVP, guess, tol: float = 1e-6, theta=None, *, theta_start=None, p_guess=None,
                  degree: int = 3, scheme: str = "legendre", n_intervals: int = 32,
                  max_intervals: int = 20000, max_refinements: int = 12, n_sample: int = 9,
                  redistribute_passes: int = 2, min_step: float = 1.0 / 1024, max_steps: int = 200,
                  workspace: Workspace | None = None, verbose: int = 0) -> GenericResult:
    """Solve ``bvp`` at ``theta`` to an estimated error ``tol`` (see the module docstring).

    Parameters
    ----------
    bvp : collocation.BVP
    guess : callable, MeshFunction or GenericResult
        Starting profile at ``theta_start``: a callable t -> (n_x, M) array (used on a
        uniform mesh of ``n_intervals``), or a solution whose mesh is the starting mesh.
    tol : float
        Bound on max_j |x_h,j(t) - x_j(t)| / (1 + |x_j|) (all states, sampled; the scale
        is the largest |x_j| on the mesh interval).
    theta : array
        Known parameters of the target problem.
    theta_start : array, optional
        Parameters at which ``guess`` is a fair start; continuation from there to
        ``theta`` (default: no continuation).  A ``GenericResult`` guess defaults to its theta.
    p_guess : array, optional
        Unknown parameters of the guess (a ``GenericResult`` guess supplies its own).
    degree, scheme : collocation degree K and "legendre" (default) or "radau".
    n_intervals, max_intervals, max_refinements : mesh sizes and passes.
    n_sample : points per interval at which errors are measured.
    redistribute_passes : mesh redistributions (same N) after each continuation step.
    min_step, max_steps : continuation limits (step in the path parameter s in [0, 1]).
    workspace : Workspace, optional
        Cached NLPs to reuse (built if not given; must match bvp, degree, scheme).
    verbose : 0 silent, 1 one line per mesh pass, 2 also per continuation step.

    Returns
    -------
    GenericResult
        ``status`` 0 to 5 and ``message`` (module docstring), the solution ``fun`` (on
        t in [0, 1]) and ``p``, the ``theta`` it solves, ``error_estimate`` and its parts.
    """
    t_begin = time.perf_counter()
    theta = np.atleast_1d(np.asarray(theta if theta is not None else np.zeros(bvp.n_theta), float))
    ws = workspace or Workspace(bvp, degree, scheme)
    if ws.bvp is not bvp or ws.degree != degree or ws.scheme != scheme:
        raise ValueError("workspace was built for another BVP, degree or scheme")
    if isinstance(guess, GenericResult):
        if theta_start is None:
            theta_start = guess.theta
        if p_guess is None:
            p_guess = guess.p
    start = _as_start(guess, n_intervals, collocation_matrices(degree, scheme)[0])
    p = np.zeros(bvp.n_p) if p_guess is None else np.atleast_1d(np.asarray(p_guess, float))
    theta_start = theta.copy() if theta_start is None else np.atleast_1d(np.asarray(theta_start, float))
    history: list = []

    def solve(th, mesh, frm, p_from, what):
        f, p_, info = ws.solve_on_mesh(th, mesh, frm, p_from)
        row = {k: v for k, v in info.items() if k not in ("w", "P")}
        row["what"] = what
        history.append(row)
        if verbose >= 2 or (verbose >= 1 and what != "continuation"):
            print(f"  [{what}] N={info['N']} theta={np.array2string(info['theta'], precision=4)} "
                  f"{info['method']} {info['status']} it={info['iterations']} "
                  f"res={info['residual']:.1e} {info['wall_time_s']:.3f}s")
        return f, p_, info

    def result(status, detail, fun, p_, th, **kw):
        msg = STATUS_MESSAGES[status] + (" " + detail if detail else "")
        return GenericResult(status=status, message=msg, fun=fun, p=np.asarray(p_, float),
                             theta=np.asarray(th, float), tol=tol, history=history,
                             wall_time_s=time.perf_counter() - t_begin, **kw)

    hint = (" With Radau collocation, a growing mode on intervals with h lambda >> 1 (a layer at the "
            "right end, or left of a turning point) has no stable discretisation: try "
            "scheme='legendre'." if scheme == "radau" else "")

    def failed(info, where):
        return (f"At theta = {np.array2string(info['theta'], precision=6)} on {info['N']} intervals "
                f"({where}): {'; '.join(info['attempts'])}; largest residual {info['residual']:.3g} "
                f"in the {info['worst']}.")

    # -- first solve at theta_start on the starting mesh ----------------
    fun, p1, cur = solve(theta_start, start.mesh, start, p, "start")
    if not cur["success"]:
        return result(2, failed(cur, "the solve from the guess") + " Try a better guess, a larger "
                      "perturbation parameter to start the continuation from, or more intervals.",
                      None, p, theta_start)
    p = p1
    n_nominal = fun.N           # intervals placed by equidistribution (limit_ratio adds to them)
    for _ in range(redistribute_passes):
        f2, p2, i2 = solve(theta_start, select_mesh(fun, n_nominal), fun, p, "redistribute")
        if not i2["success"]:
            break
        fun, p, cur = f2, p2, i2

    # -- continuation theta_start -> theta, redistributing the mesh ------
    at, span = _path(theta_start, theta)
    steps = 0
    if not np.array_equal(theta_start, theta):
        s, ds = 0.0, (min(1.0, math.log(10.0) / span) if span > 0 else 1.0)
        while s < 1.0:
            if steps >= max_steps:
                return result(3, f"{max_steps} steps used; reached theta = "
                              f"{np.array2string(at(s), precision=6)} (path parameter {s:.4f} of 1)." + hint,
                              fun, p, at(s), continuation_steps=steps)
            s_try = min(1.0, s + ds)
            th = at(s_try)
            steps += 1
            f2, p2, i2 = solve(th, fun.mesh, fun, p, "continuation")
            if not i2["success"]:
                ds *= 0.5
                if ds < min_step:
                    return result(3, f"The step fell below {min_step:g}: the last converged theta is "
                                  f"{np.array2string(at(s), precision=6)} (path parameter {s:.4f} of 1). "
                                  + failed(i2, "the last attempted step") + " Try more intervals, a "
                                  "smaller min_step, or a start nearer the target." + hint,
                                  fun, p, at(s), continuation_steps=steps)
                continue
            easy = 0 <= i2["iterations"] <= 4
            for _ in range(redistribute_passes):
                f3, p3, i3 = solve(th, select_mesh(f2, n_nominal), f2, p2, "continuation")
                if not i3["success"]:
                    break
                f2, p2, i2 = f3, p3, i3
            fun, p, cur, s = f2, p2, i2, s_try
            if easy:
                ds = min(2.0 * ds, 1.0)

    # -- error estimate and refinement at theta --------------------------
    refinements = 0
    while True:
        fine, pf, i_f = solve(theta, halved(fun.mesh), fun, p, "halved mesh")
        if not i_f["success"]:
            return result(2, failed(i_f, "the halved mesh of the error estimate") + " The solution on "
                          "the coarse mesh is returned without an error estimate." + hint, fun, p, theta,
                          continuation_steps=steps, refinements=refinements)
        E = richardson_estimate(fun, fine, n_sample)
        disc = float(E.max())
        inv_norm, alg = ws.algebraic_check(fun.N, cur["w"], cur["P"])
        est = disc + alg
        kw = dict(error_estimate=est, discretization_error=disc, algebraic_error=alg,
                  inverse_jacobian_norm=inv_norm, interval_error=E, fine=fine, p_fine=pf,
                  continuation_steps=steps, refinements=refinements, defect=_defect(ws, fun, p, theta))
        if verbose >= 1:
            print(f"  N={fun.N}: estimated error {disc:.3e} + {alg:.1e} (tol {tol:g})")
        if alg > tol:
            return result(5, f"The next Newton correction J^-1 g is {alg:.3g} > tol {tol:g} with "
                          f"||J^-1|| ~ {inv_norm:.3g} on {fun.N} intervals: the equations do not determine "
                          "the discrete solution to the tolerance: a nearly singular problem (e.g. a shock "
                          "whose position depends exponentially weakly on the boundary data), which mesh "
                          "refinement cannot help, or a nearly singular discretisation." + hint,
                          fun, p, theta, **kw)
        if est <= tol:
            return result(0, f"Estimated error {est:.3g} <= tol {tol:g} on {fun.N} intervals.",
                          fun, p, theta, **kw)
        if refinements >= max_refinements:
            return result(4, f"Estimated error {est:.3g} > tol {tol:g} on {fun.N} intervals after "
                          f"{refinements} refinements." + hint, fun, p, theta, **kw)
        n_new = min(max(predicted_intervals(fun, E, tol), n_nominal), 4 * n_nominal)
        n_new = 8 * int(math.ceil(n_new / 8))
        new_mesh = select_mesh(fun, n_new)
        if len(new_mesh) - 1 > max_intervals:
            return result(1, f"Estimated error {est:.3g} > tol {tol:g} on {fun.N} intervals; the next "
                          f"mesh has {len(new_mesh) - 1} (max_intervals {max_intervals})." + hint,
                          fun, p, theta, **kw)
        refinements += 1
        f2, p2, i2 = solve(theta, new_mesh, fine, pf, "refine")
        n_nominal = n_new
        if not i2["success"]:
            # too big a jump from the old mesh: continue from the halved mesh, already solved
            f2, p2, i2, n_nominal = fine, pf, i_f, fine.N
        fun, p, cur = f2, p2, i2


def _defect(ws: Workspace, fun: MeshFunction, p, theta) -> float:
    """Largest scaled defect |x_h' - f(x_h)| / (1 + |f|) between the collocation points (for reference)."""
    nodes = np.unique(np.concatenate([fun.tau, [1.0]]))
    s = 0.5 * (nodes[:-1] + nodes[1:])
    x = fun.evaluate_local(s)
    dx = fun.evaluate_local(s, derivative=True)
    nx = x.shape[0]
    f = ws.rhs(x.reshape(nx, -1), p, theta).reshape(x.shape)
    return float(np.max(np.abs(dx - f) / (1.0 + np.abs(f))))


# ---------------------------------------------------------------------------
# Classical singularly perturbed test problems with exact solutions
# ---------------------------------------------------------------------------
_erf = np.vectorize(math.erf, otypes=[float])


def _sech2(u):
    """sech(u)^2 without overflow."""
    e = np.exp(-2.0 * np.abs(u))
    return 4.0 * e / (1.0 + e) ** 2


def _logcosh(u, lib=np):
    """log(cosh(u)) without overflow: |u| + log1p(exp(-2|u|)) - log 2."""
    a = lib.fabs(u) if lib is ca else np.abs(u)
    return a + lib.log1p(lib.exp(-2.0 * a)) - math.log(2.0)


@dataclass
class StiffProblem:
    """A singularly perturbed second-order BVP y'' = F(x, y, y', eps) on [a, b] with an exact solution.

    As a first-order BVP on t in [0, 1] (x = a + (b - a) t) the states are (y, y')
    and, for a non-autonomous F, x itself (appended because ``collocation.BVP``'s f
    has no independent variable; x' = b - a, x(0) = a, which collocation
    reproduces exactly).  theta = [eps].
    """

    name: str
    cash: str                      # problem number in Cash's test set
    kind: str                      # e.g. "linear, boundary layer"
    equation: str
    a: float
    b: float
    F: Callable                    # (x, y, z, eps) -> y'' (CasADi expressions)
    bc: Callable                   # eps -> (y(a), y(b))
    exact_fn: Callable             # (x, eps) -> (y, y') numpy
    layer: str                     # where and how wide
    uses_x: bool = True
    eps_start: float = 0.1
    _bvp: BVP | None = field(default=None, repr=False)

    @property
    def bvp(self) -> BVP:
        if self._bvp is None:
            self._bvp = self._make()
        return self._bvp

    def _make(self) -> BVP:
        a, L, F, bc = self.a, self.b - self.a, self.F, self.bc

        def f(X, p, th):
            x = X[2] if self.uses_x else None
            out = [L * X[1], L * F(x, X[0], X[1], th[0])]
            return out + [L] if self.uses_x else out

        def bc_a(X, p, th):
            out = [X[0] - bc(th[0])[0]]
            return out + [X[2] - a] if self.uses_x else out

        def bc_b(X, p, th):
            return [X[0] - bc(th[0])[1]]
        names = ("y", "dy/dx", "x") if self.uses_x else ("y", "dy/dx")
        return BVP(n_x=3 if self.uses_x else 2, n_p=0, n_theta=1, f=f, bc_a=bc_a, bc_b=bc_b,
                   x_names=names, eq_names=tuple(n + "'" for n in names), name=self.name)

    def x_of(self, t):
        return self.a + (self.b - self.a) * np.asarray(t, float)

    def exact(self, t, eps):
        """Exact states at t in [0, 1]: (n_x, M)."""
        x = self.x_of(t)
        y, z = self.exact_fn(x, eps)
        rows = [np.broadcast_to(y, x.shape), np.broadcast_to(z, x.shape)]
        return np.vstack(rows + [x] if self.uses_x else rows)

    def guess(self, t, eps=None):
        """The straight line between the boundary values at eps (default eps_start)."""
        eps = self.eps_start if eps is None else eps
        ya, yb = (float(v) for v in self.bc(eps))
        x = self.x_of(t)
        rows = [ya + (yb - ya) * (x - self.a) / (self.b - self.a),
                np.full_like(x, (yb - ya) / (self.b - self.a))]
        return np.vstack(rows + [x] if self.uses_x else rows)

    def scipy_form(self):
        """``fun(x, y, theta)`` and ``bc(ya, yb, theta)`` of the problem for
        :func:`kinetic_bvp.bvp.solve_bvp` (theta = [eps]), written once for numpy and CasADi."""
        F, bc = self.F, self.bc

        def fun(x, y, theta):
            return np.array([[y[1, 0]], [F(x[0] if self.uses_x else None, y[0, 0], y[1, 0], theta[0])]],
                            dtype=object)

        def bcs(ya, yb, theta):
            ga, gb = bc(theta[0])
            return np.array([ya[0] - ga, yb[0] - gb], dtype=object)
        return fun, bcs

    def solve(self, eps, tol=1e-6, guess=None, n_intervals=32, max_intervals=20000, **kw) -> GenericResult:
        """Solve at eps through :func:`kinetic_bvp.bvp.solve_bvp`, by continuation from
        ``eps_start`` on ``n_intervals`` (or from a previous result, ``guess``); returns the
        driver's result (``GenericResult``: the fields the tests of the estimate read).

        The states solve_bvp builds are those of :attr:`bvp` (y, y', and x when F uses x), on
        the same t in [0, 1], so this is the same collocation system as ``solve_generic(self.bvp, ...)``.
        """
        from .bvp import solve_bvp
        fun, bcs = self.scipy_form()
        x = self.x_of(np.linspace(0.0, 1.0, n_intervals + 1))
        if guess is None:
            eps0 = max(self.eps_start, eps)
            kw.setdefault("theta_start", [eps0])
            y = self.guess((x - self.a) / (self.b - self.a), eps0)[:2]
        else:
            y = np.zeros((2, x.size))
            kw["warm"] = guess
        res = solve_bvp(fun, bcs, x, y, tol=tol, max_nodes=max_intervals + 1, theta=[eps], **kw)
        return res.generic

    def true_error(self, res: GenericResult, n_sample: int = 9, fun: MeshFunction | None = None) -> float:
        """max_j |y_h,j - y_j| / (1 + |y_j|) at the sample points of the mesh (the estimate's measure)."""
        fun = res.fun if fun is None else fun
        eps = float(res.theta[0])
        return float(scaled_error(fun, lambda t: self.exact(t, eps), n_sample).max())


def _t2_exact(x, eps):
    d = -np.expm1(-1.0 / eps)
    ex = np.exp((x - 1.0) / eps)
    return (1.0 - ex) / d, -ex / (eps * d)


def _t6_exact(x, eps):
    r = math.sqrt(2.0 * eps)
    E1 = math.erf(1.0 / r)
    return (np.cos(np.pi * x) + _erf(x / r) / E1,
            -np.pi * np.sin(np.pi * x) + math.sqrt(2.0 / (math.pi * eps)) * np.exp(-x ** 2 / (2 * eps)) / E1)


def _t9_exact(x, eps):
    return 1.0 / (eps + x ** 2), -2.0 * x / (eps + x ** 2) ** 2


X0_T20 = 0.745


def _t20_exact(x, eps):
    u = (x - X0_T20) / eps
    return 1.0 + eps * _logcosh(u), np.tanh(u)


def _t21_exact(x, eps):
    y = np.exp(-x / math.sqrt(eps))
    return y, -y / math.sqrt(eps)


PROBLEMS: dict[str, StiffProblem] = {p.name: p for p in [
    StiffProblem(
        "T2_boundary_layer", "bvpT2", "linear, boundary layer",
        "eps y'' = y',  y(0) = 1, y(1) = 0", 0.0, 1.0,
        F=lambda x, y, z, eps: z / eps, bc=lambda eps: (1.0, 0.0), exact_fn=_t2_exact,
        layer="at x = 1, width eps", uses_x=False),
    StiffProblem(
        "T6_turning_point", "bvpT6", "linear, interior layer (turning point)",
        "eps y'' + x y' = -eps pi^2 cos(pi x) - pi x sin(pi x),  y(-1) = -2, y(1) = 0", -1.0, 1.0,
        F=lambda x, y, z, eps: (-x * z - eps * math.pi ** 2 * ca.cos(math.pi * x)
                                - math.pi * x * ca.sin(math.pi * x)) / eps,
        bc=lambda eps: (-2.0, 0.0), exact_fn=_t6_exact,
        layer="at x = 0, width sqrt(eps): y = cos(pi x) + erf(x/sqrt(2 eps))/erf(1/sqrt(2 eps))"),
    StiffProblem(
        "T9_interior_peak", "bvpT9", "linear, interior peak layer",
        "(eps + x^2) y'' + 4 x y' + 2 y = 0,  y(-1) = y(1) = 1/(1 + eps)", -1.0, 1.0,
        F=lambda x, y, z, eps: -(4.0 * x * z + 2.0 * y) / (eps + x ** 2),
        bc=lambda eps: (1.0 / (1.0 + eps), 1.0 / (1.0 + eps)), exact_fn=_t9_exact,
        layer="at x = 0, width sqrt(eps), height 1/eps: y = 1/(eps + x^2)"),
    StiffProblem(
        "T20_corner_layer", "bvpT20", "nonlinear, interior (corner/shock) layer",
        "eps y'' + (y')^2 = 1,  y(0) = 1 + eps ln cosh(-0.745/eps), y(1) = 1 + eps ln cosh(0.255/eps)",
        0.0, 1.0,
        F=lambda x, y, z, eps: (1.0 - z ** 2) / eps,
        bc=lambda eps: (1.0 + eps * _logcosh(-X0_T20 / eps, ca if isinstance(eps, (ca.SX, ca.MX)) else np),
                        1.0 + eps * _logcosh((1.0 - X0_T20) / eps, ca if isinstance(eps, (ca.SX, ca.MX)) else np)),
        exact_fn=_t20_exact,
        layer="at x = 0.745, width eps: y' = tanh((x - 0.745)/eps), a viscous shock of y'",
        uses_x=False),
    StiffProblem(
        "T21_nonlinear_boundary_layer", "bvpT21", "nonlinear, boundary layer",
        "eps y'' = y + y^2 - exp(-2 x/sqrt(eps)),  y(0) = 1, y(1) = exp(-1/sqrt(eps))", 0.0, 1.0,
        F=lambda x, y, z, eps: (y + y ** 2 - ca.exp(-2.0 * x / ca.sqrt(eps))) / eps,
        bc=lambda eps: (1.0, (ca.exp(-1.0 / ca.sqrt(eps)) if isinstance(eps, (ca.SX, ca.MX))
                              else math.exp(-1.0 / math.sqrt(eps)))),
        exact_fn=_t21_exact,
        layer="at x = 0, width sqrt(eps): y = exp(-x/sqrt(eps))"),
]}


def _burgers_exact(x, eps):
    u = x / (2.0 * eps)
    return -np.tanh(u), -_sech2(u) / (2.0 * eps)


def _tanh(v):
    return ca.tanh(v) if isinstance(v, (ca.SX, ca.MX)) else math.tanh(v)


#: A negative control: the steady viscous Burgers shock.  Its position is fixed by the boundary
#: values only through terms of size exp(-1/(2 eps)) (the translation mode y' is exponentially
#: small at both ends), so the collocation Jacobian is nearly singular already at eps ~ 0.05
#: ("supersensitive", Laforgue & O'Malley, SIAM J. Appl. Math. 55 (1995) 332-347).  The driver
#: must say so (status 5, or a failed solve) instead of returning a shifted shock as converged.
BURGERS_SHOCK = StiffProblem(
    "Burgers_shock", "-", "nonlinear, interior shock (supersensitive)",
    "eps y'' = y y',  y(-1) = tanh(1/(2 eps)) = -y(1)", -1.0, 1.0,
    F=lambda x, y, z, eps: y * z / eps,
    bc=lambda eps: (_tanh(1.0 / (2.0 * eps)), -_tanh(1.0 / (2.0 * eps))),
    exact_fn=_burgers_exact,
    layer="at x = 0, width eps: y = -tanh(x/(2 eps))", uses_x=False)
