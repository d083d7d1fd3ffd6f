"""Pseudo-arclength continuation of a collocation system in one parameter, folds detected and located.

The discrete problem of :class:`~kinetic_bvp.bvp.collocation.Collocation` on a fixed mesh is
g(w, lambda) = 0, n equations in the n scaled unknowns w and one parameter lambda = theta[k]
(any component of the problem's parameter vector).  Its solutions form curves; natural-parameter
continuation (:mod:`kinetic_bvp.bvp.continuation`) stops where a curve turns back in lambda (a
fold, dg/dw singular).  Here the curve is followed in its arclength s ([1]_ Sec. 10.2, [2]_):

* predictor z + ds t along the unit tangent t of z = (w, lambda / lambda_scale), which solves
  [dg/dw, dg/dlambda; t_prev^T] t = [0; 1] (the bordered system, non-singular at a fold);
* corrector: Newton on [g(z); t^T (z - z_pred)] = 0 (the same bordered Jacobian);
* step control: ds grows after an easy corrector, halves after a failed one, within
  [ds_min, ds_max];
* a **fold** is a sign change of the lambda-component of t between two points; a **branch
  point** a sign change of det of the bordered Jacobian (its determinant keeps its sign
  through a fold, [1]_ Sec. 10.2);
* a fold is **located** by Newton on the minimally augmented system [g; sigma] = 0 ([3]_):
  sigma from the bordered system [J, b; c^T, 0][v; sigma] = [0; 1], with b and c the left and
  right null vectors of the last iterate, and its gradient -psi^T (d/dz)(J v) (psi the adjoint
  solution) by a central difference of the (compiled) Jacobian along v, or CasADi's automatic
  differentiation (:data:`SIGMA_GRADIENT`); quadratic convergence up to the difference's error,
  no second-order system of size 2n as in the Moore-Spence extension.

The linear algebra is scipy's sparse LU (``splu``) on the bordered block-banded Jacobian.
The mesh is the start solution's along the whole branch (the curve of the discrete problem on
that mesh; :func:`follow_branch` reports the defect where it ends, and a fold located on it is
the discrete problem's fold, converging with the mesh at the scheme's order).

.. [1] U. M. Ascher, R. M. M. Mattheij, R. D. Russell, *Numerical Solution of Boundary Value
       Problems for Ordinary Differential Equations*, SIAM, 1995.
.. [2] H. B. Keller, "Numerical solution of bifurcation and nonlinear eigenvalue problems",
       in *Applications of Bifurcation Theory*, Academic Press, 1977.
.. [3] W. Govaerts, *Numerical Methods for Bifurcations of Dynamical Equilibria*, SIAM, 2000, Ch. 4
       (the minimally augmented system of a fold).
"""
from __future__ import annotations

import math
import time
import weakref
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .fastcall import as_csc, buffered
from .mesh import MeshFunction

#: collocation -> {k: the fold test function's gradient} (:meth:`_System.sigma_gradient`)
_SIGMA: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
#: collocation -> {(k, numeric Jacobian): (J^T psi, psi^T dg/dtheta_k)} (:meth:`_System.sigma_gradient_at`)
_SIGMA_FD: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
#: how the fold test function's gradient is computed (:meth:`_System.sigma_gradient_at`): "difference" or "ad"
SIGMA_GRADIENT = "difference"
#: the central difference's step along the unit of the scaled unknowns (about eps^(1/3))
SIGMA_DIFFERENCE_STEP = 6e-6


@dataclass
class BranchPoint:
    """One point of a branch: the parameter, the solution and the tangent's parameter component."""

    lam: float
    fun: MeshFunction
    p: np.ndarray
    t_lam: float              # d(lambda / lambda_scale)/ds: its sign says which way lambda moves
    det_sign: int             # sign of det of the bordered Jacobian
    s: float                  # arclength from the start


@dataclass
class Fold:
    """A located fold: lambda*, the solution there, and how well it was located."""

    lam: float
    fun: MeshFunction
    p: np.ndarray
    iterations: int
    residual: float           # max |g| at the fold
    sigma: float              # the test function there (0 at a fold)
    null_vector: np.ndarray   # the right null vector v of dg/dw (scaled variables, unit length)
    converged: bool
    message: str = ""


@dataclass
class Branch:
    """The outcome of :func:`follow_branch`."""

    points: list
    folds: list = field(default_factory=list)          # located Fold objects, in the order met
    branch_points: list = field(default_factory=list)  # indices i: det changes sign between i - 1 and i
    status: str = "ok"
    message: str = ""

    @property
    def lams(self) -> np.ndarray:
        return np.array([q.lam for q in self.points])


class _System:
    """The scaled collocation system of ``ws`` on one mesh with lambda = theta[k] free."""

    def __init__(self, ws, fun: MeshFunction, p, theta, k: int, lam_scale: float):
        self.ws, self.k, self.mesh = ws, int(k), np.asarray(fun.mesh, float)
        self.col = col = ws.collocation(fun.N)
        vals = col.start_values(fun, fun.mesh)
        self.xs, self.ps = col.scales(vals, p, ws.policy.scale_floor)
        self.h = np.diff(self.mesh)
        self.theta = np.asarray(theta, float).copy()
        self.lam_scale = float(lam_scale)
        self.w0 = col.encode(vals, p, self.xs, self.ps)

    def P(self, lam: float) -> np.ndarray:
        th = self.theta.copy()
        th[self.k] = lam
        return self.col.parameters(th, self.h, self.xs, self.ps)

    def jac(self, w, lam):
        """(J as scipy CSC, g, dg/dlambda) at (w, lambda) (the numeric, compiled functions called
        through their buffers, :mod:`~kinetic_bvp.bvp.fastcall`)."""
        P = self.P(lam)
        _, jac, dth = self.col.numeric()
        J, g = buffered(jac)(w, P)
        D = as_csc(buffered(dth)(w, P)[0], dth.size_out(0))
        return J, g, D[:, [self.k]].toarray().ravel()

    def residual(self, w, lam) -> np.ndarray:
        """g at (w, lambda)."""
        return buffered(self.col.numeric()[0])(w, self.P(lam))[0]

    def decode(self, w):
        return self.col.decode(w, self.mesh, self.xs, self.ps)

    def sigma_gradient_at(self, w, lam, v, psi):
        """(d/dw, d/dlambda) of psi^T (dg/dw) v at (w, lambda), by :data:`SIGMA_GRADIENT`: "difference",
        the central difference along v of J^T psi and psi^T dg/dlambda (two calls of the numeric, compiled
        Jacobian: d/dw (psi^T J(w) v) = d/de J(w + e v)^T psi, the second derivatives being symmetric),
        or "ad", :meth:`sigma_gradient` (CasADi's reverse over forward mode on the virtual machine, 27 ms
        an evaluation on the incline's stacked problems against about 3 ms).  The gradient enters only
        the Newton matrix of :func:`locate_fold`, whose residual [g; sigma] is exact, so the
        difference's error (about 1e-10 relative at the step below) leaves the located fold as it is."""
        if SIGMA_GRADIENT == "ad":
            gw, gl = self.sigma_gradient()(w, self.P(lam), v, psi)
            return np.array(gw).ravel(), float(np.array(gl).ravel()[0])
        col = self.col
        _, jac, dth = col.numeric()
        funs = _SIGMA_FD.setdefault(col, {})
        key = (self.k, id(jac))
        if key not in funs:
            wm, Pm, pm = ca.MX.sym("w", col.n_w), ca.MX.sym("P", col.n_par), ca.MX.sym("psi", col.n_w)
            for old in [q for q in funs if q[1] != id(jac)]:     # built on an earlier numeric Jacobian
                del funs[old]
            funs[key] = (jac, ca.Function("adjoint_rows", [wm, Pm, pm],
                                          [ca.mtimes(jac(wm, Pm)[0].T, pm), ca.dot(dth(wm, Pm)[:, self.k], pm)]))
        f = funs[key][1]
        vmax = float(np.max(np.abs(v)))
        if not vmax > 0.0:
            return np.zeros(len(w)), 0.0
        eps = SIGMA_DIFFERENCE_STEP * max(1.0, float(np.max(np.abs(w)))) / vmax
        P = self.P(lam)
        fb = buffered(f)
        ap, lp = fb(w + eps * v, P, psi)
        am, lm = fb(w - eps * v, P, psi)
        gw, gl = (ap - am) / (2.0 * eps), (float(lp[0]) - float(lm[0])) / (2.0 * eps)
        if not (np.all(np.isfinite(gw)) and np.isfinite(gl)):    # w +- eps v left the model's range: AD at w
            gw, gl = self.sigma_gradient()(w, P, v, psi)
            return np.array(gw).ravel(), float(np.array(gl).ravel()[0])
        return gw, gl

    def sigma_gradient(self):
        """(w, P, v, psi) -> (d/dw, d/dtheta_k) of psi^T (dg/dw) v (MX, by AD of the symbolic g; built
        once per collocation and k, shared by every fold located or followed on it)."""
        funs = _SIGMA.setdefault(self.col, {})
        if self.k not in funs:
            col = self.col
            w, P = ca.MX.sym("w", col.n_w), ca.MX.sym("P", col.n_par)
            v, psi = ca.MX.sym("v", col.n_w), ca.MX.sym("psi", col.n_w)
            e = ca.dot(psi, ca.jtimes(col.g_fun(w, P), w, v))
            funs[self.k] = ca.Function("fold_sigma_gradient", [w, P, v, psi],
                                       [ca.gradient(e, w), ca.gradient(e, P)[self.k]])
        return funs[self.k]


def _bordered(J, col_right, row_bottom, corner: float):
    import scipy.sparse as sps
    return sps.bmat([[J, sps.csc_matrix(np.asarray(col_right, float).reshape(-1, 1))],
                     [sps.csr_matrix(np.asarray(row_bottom, float).reshape(1, -1)),
                      sps.csc_matrix(np.array([[float(corner)]]))]], format="csc")


def _perm_parity(perm: np.ndarray) -> int:
    """The sign of a permutation: (-1)^(n - number of cycles)."""
    perm = np.asarray(perm)
    seen = np.zeros(len(perm), bool)
    cycles = 0
    for i in np.flatnonzero(perm != np.arange(len(perm))):
        if not seen[i]:
            cycles += 1
            j = i
            while not seen[j]:
                seen[j] = True
                j = perm[j]
    moved = int(np.count_nonzero(perm != np.arange(len(perm))))
    return -1 if (moved - cycles) % 2 else 1


def _lu(A, sign: bool = True):
    """(splu of A, sign of det A); the sign is 0 when not asked for (it costs two permutation walks)."""
    from scipy.sparse.linalg import splu
    lu = splu(A)
    if not sign:
        return lu, 0
    d = lu.U.diagonal()
    return lu, int(np.prod(np.sign(d))) * _perm_parity(lu.perm_r) * _perm_parity(lu.perm_c)


class BorderedLU:
    """Solves of the bordered system A = [J, b; c^T, d] (J sparse n x n, b and c n-vectors, d a scalar)
    from one sparse LU of J: block elimination, x_2 = (r_2 - c^T J^-1 r_1) / s with the Schur complement
    s = d - c^T J^-1 b, x_1 = J^-1 r_1 - x_2 J^-1 b, then iterative refinement against A itself (at most
    :data:`BORDER_REFINEMENTS` steps, until the residual reaches the rounding of A x).

    Why not one LU of A: the dense border row and column make SuperLU's fill grow twentyfold (the
    incline's stacked Jacobian of 2,414 unknowns: 17,434 nonzeros, 346,416 in the factors of A,
    17 ms a factorisation, against 1.3 ms for J in its own block-banded order).  Near a fold J is
    nearly singular, and plain block elimination loses digits in the cancelling null-vector
    components of J^-1 r_1 and J^-1 b ([1]_ Sec. 3.6); the refinement, with A applied exactly,
    recovers them (the same idea as Govaerts' mixed block elimination).  J exactly singular to
    SuperLU: one LU of A (:func:`_lu`).  ``sign``: the sign of det A = det J * s (J's from its
    factors).

    .. [1] W. Govaerts, *Numerical Methods for Bifurcations of Dynamical Equilibria*, SIAM, 2000.
    """

    def __init__(self, J, b, c, d: float, sign: bool = False, lu=None):
        from scipy.sparse.linalg import splu
        self.J = J.tocsc()
        self.b, self.c, self.d = np.asarray(b, float).ravel(), np.asarray(c, float).ravel(), float(d)
        self.sign, self._whole = 0, None
        try:
            self.lu = lu if lu is not None else splu(self.J, permc_spec="NATURAL")
            self.yb = self.lu.solve(self.b)
            self.s = self.d - float(self.c @ self.yb)
            ok = np.isfinite(self.s) and self.s != 0.0 and np.all(np.isfinite(self.yb))
        except RuntimeError:                         # J exactly singular to SuperLU
            ok = False
        if not ok:
            self._whole, self.sign = _lu(_bordered(self.J, self.b, self.c, self.d), sign)
            return
        self.yc = None                               # J^-T c, for transposed solves (on first use)
        if sign:
            u = self.lu.U.diagonal()
            self.sign = (int(np.prod(np.sign(u))) * _perm_parity(self.lu.perm_r) * _perm_parity(self.lu.perm_c)
                         * int(np.sign(self.s)))

    def _once(self, r, trans: bool):
        r1, r2 = r[:-1], float(r[-1])
        if not trans:
            y = self.lu.solve(r1)
            x2 = (r2 - float(self.c @ y)) / self.s
            return np.append(y - x2 * self.yb, x2)
        if self.yc is None:
            self.yc = self.lu.solve(self.c, trans="T")
        y = self.lu.solve(r1, trans="T")
        x2 = (r2 - float(self.b @ y)) / self.s
        return np.append(y - x2 * self.yc, x2)

    def _apply(self, x, trans: bool):
        x1, x2 = x[:-1], float(x[-1])
        if not trans:
            return np.append(self.J @ x1 + x2 * self.b, float(self.c @ x1) + self.d * x2)
        return np.append(self.J.T @ x1 + x2 * self.c, float(self.b @ x1) + self.d * x2)

    def solve(self, r, trans: str = "N"):
        """A^-1 r (``trans`` "T": A^-T r), like SuperLU's solve."""
        r = np.asarray(r, float).ravel()
        if self._whole is not None:
            return self._whole.solve(r, trans=trans)
        tr = trans == "T"
        norms = self.__dict__.setdefault("_norms", {})
        if tr not in norms:              # ||A||_inf, or ||A^T||_inf (rows of J^T: columns of J)
            aJ = abs(self.J)
            rows = np.asarray((aJ.T if tr else aJ).sum(axis=1)).ravel() + np.abs(self.c if tr else self.b)
            norms[tr] = max(float(np.max(rows)), float(np.sum(np.abs(self.b if tr else self.c))) + abs(self.d))
        x = self._once(r, tr)
        for _ in range(BORDER_REFINEMENTS):
            res = r - self._apply(x, tr)
            floor = 8.0 * np.finfo(float).eps * (np.max(np.abs(r)) + norms[tr] * np.max(np.abs(x)))
            if not np.all(np.isfinite(res)) or np.max(np.abs(res)) <= floor:
                break
            x = x + self._once(res, tr)
        return x


#: iterative-refinement steps of a bordered solve (:class:`BorderedLU`)
BORDER_REFINEMENTS = 2


def _tangent(sysm: _System, w, lam, t_prev):
    """Unit tangent (dw, dlambda/lambda_scale) continuing t_prev, and the sign of det."""
    J, g, gl = sysm.jac(w, lam)
    lu = BorderedLU(J, gl * sysm.lam_scale, t_prev[:-1], t_prev[-1], sign=True)
    sign = lu.sign
    rhs = np.zeros(J.shape[0] + 1)
    rhs[-1] = 1.0
    t = lu.solve(rhs)
    return t / np.linalg.norm(t), sign


def _correct(sysm: _System, w, lam, t, z_pred, tol: float, max_iter: int):
    """Newton on [g; t^T (z - z_pred)] = 0 from (w, lambda); (w, lambda, iterations, ok)."""
    for it in range(1, max_iter + 1):
        J, g, gl = sysm.jac(w, lam)
        if not np.all(np.isfinite(g)):
            return w, lam, it, False
        z = np.append(w, lam / sysm.lam_scale)
        r = np.append(g, t @ (z - z_pred))
        try:
            dz = -BorderedLU(J, gl * sysm.lam_scale, t[:-1], t[-1]).solve(r)
        except RuntimeError:          # singular
            return w, lam, it, False
        w, lam = w + dz[:-1], lam + dz[-1] * sysm.lam_scale
        if np.max(np.abs(dz)) <= tol * max(1.0, np.max(np.abs(z))) and np.max(np.abs(g)) <= 1e3 * tol:
            g2 = sysm.residual(w, lam)
            if np.all(np.isfinite(g2)) and np.max(np.abs(g2)) <= tol:
                return w, lam, it, True
    return w, lam, max_iter, False


def follow_branch(ws, fun: MeshFunction, p, theta, k: int, lam_stop=None, direction: int = 1,
                  ds: float = 0.05, ds_min: float = 1e-6, ds_max: float = 0.5, max_steps: int = 200,
                  lam_scale: float | None = None, tol: float = 1e-10, max_iter: int = 8,
                  locate: bool = True, stop_at_fold: int | None = None, deadline: float | None = None) -> Branch:
    """Follow the solution ``fun`` (unknowns ``p``) of ``ws`` at ``theta`` along its branch in
    lambda = theta[k] by pseudo-arclength continuation (module docstring).

    ``direction`` +1 / -1: the side the first step takes lambda to.  ``lam_stop``: a (lo, hi)
    interval; the branch is followed until lambda leaves it (the last point is on its edge), or
    for ``max_steps`` steps.  ``ds``: the first step in the scaled arclength
    (||dw||^2 + (dlambda / lambda_scale)^2, w the solver's scaled unknowns; ``lam_scale``
    default max(|lambda_0|, 1)).  Every fold met is located (:func:`locate_fold`) if ``locate``;
    ``stop_at_fold``: stop after that many folds; ``deadline``: a ``time.perf_counter()`` value, past
    which the branch stops with status "time limit".  Returns a :class:`Branch`.
    """
    lam0 = float(np.asarray(theta, float)[k])
    sysm = _System(ws, fun, p, theta, k, lam_scale or max(abs(lam0), 1.0))
    w, lam = sysm.w0.copy(), lam0
    # the first tangent: bordered with e_lambda, oriented to ``direction``
    e = np.zeros(len(w) + 1)
    e[-1] = 1.0
    t, sign = _tangent(sysm, w, lam, e)
    if np.sign(t[-1]) != np.sign(direction):
        t = -t
    _, sign = _tangent(sysm, w, lam, t)          # the determinant bordered by the oriented tangent
    f0, p0 = sysm.decode(w)
    out = Branch(points=[BranchPoint(lam, f0, p0, float(t[-1]), sign, 0.0)])
    s_total = 0.0
    lo, hi = (-math.inf, math.inf) if lam_stop is None else (float(min(lam_stop)), float(max(lam_stop)))
    for _ in range(max_steps):
        if deadline is not None and time.perf_counter() > deadline:
            out.status = "time limit"
            return out
        z = np.append(w, lam / sysm.lam_scale)
        z_pred = z + ds * t
        w2, lam2, iters, ok = _correct(sysm, z_pred[:-1].copy(), z_pred[-1] * sysm.lam_scale, t, z_pred,
                                       tol, max_iter)
        if not ok:
            ds *= 0.5
            if ds < ds_min:
                out.status, out.message = "step too small", (
                    f"the corrector failed for steps down to {ds_min:g} at lambda = {lam:.10g}")
                return out
            continue
        t2, sign2 = _tangent(sysm, w2, lam2, t)
        s_total += ds
        f2, p2 = sysm.decode(w2)
        out.points.append(BranchPoint(lam2, f2, p2, float(t2[-1]), sign2, s_total))
        if sign2 != out.points[-2].det_sign:
            out.branch_points.append(len(out.points) - 1)
        if np.sign(t2[-1]) != np.sign(t[-1]) and locate:
            a, b = out.points[-2], out.points[-1]
            start = a if abs(a.t_lam) < abs(b.t_lam) else b
            fold = locate_fold(ws, start.fun, start.p, _with(theta, k, start.lam), k, tol=tol,
                               guess_null=(t if start is a else t2)[:-1], sysm=sysm)
            out.folds.append(fold)
            if stop_at_fold is not None and len(out.folds) >= stop_at_fold:
                out.status = "fold"
                return out
        w, lam, t = w2, lam2, t2
        ds = min(ds_max, ds * (1.5 if iters <= 3 else 1.0 if iters <= 5 else 0.5))
        if not lo <= lam <= hi:
            out.status = "left the interval"
            return out
    out.status = "too many steps"
    return out


def _with(theta, k, lam):
    th = np.asarray(theta, float).copy()
    th[k] = lam
    return th


def _null_guesses(J, guess=None):
    """Unit right and left near-null vectors of J: two steps of inverse iteration (from ``guess``
    for the right one, else a fixed pseudo-random vector), which near a fold converge fast to the
    singular directions; the guess itself if J cannot be factorised."""
    from scipy.sparse.linalg import splu
    n = J.shape[0]
    r0 = np.asarray(guess, float) if guess is not None else np.random.default_rng(0).standard_normal(n)
    l0 = np.random.default_rng(1).standard_normal(n)
    try:
        lu = splu(J.tocsc())
        for _ in range(2):
            r0, l0 = lu.solve(r0 / np.linalg.norm(r0)), lu.solve(l0 / np.linalg.norm(l0), trans="T")
    except RuntimeError:
        pass
    return r0 / np.linalg.norm(r0), l0 / np.linalg.norm(l0)


def locate_fold(ws, fun: MeshFunction, p, theta, k: int, tol: float = 1e-10, max_iter: int = 20,
                guess_null=None, sysm: _System | None = None) -> Fold:
    """The fold of the discrete problem in lambda = theta[k] near the solution ``fun``: Newton on
    the minimally augmented system [g(w, lambda); sigma(w, lambda)] = 0 (module docstring),
    from ``fun`` at ``theta`` (on its mesh).  ``guess_null``: a start for the right null vector
    (the w-part of the branch tangent near the fold; default: from the smallest pivot)."""
    if sysm is None:
        sysm = _System(ws, fun, p, theta, k, max(abs(float(theta[k])), 1.0))
        w = sysm.w0.copy()
    else:
        w = sysm.col.encode(sysm.col.start_values(fun, sysm.mesh), p, sysm.xs, sysm.ps)
    lam = float(np.asarray(theta, float)[k])
    n = len(w)
    J, _, _ = sysm.jac(w, lam)
    c, b = _null_guesses(J, guess_null)
    sigma, res, v = math.nan, math.nan, c
    for it in range(1, max_iter + 1):
        J, g, gl = sysm.jac(w, lam)
        if not np.all(np.isfinite(g)):
            break
        try:
            lu = BorderedLU(J, b, c, 0.0)
        except RuntimeError:                  # singular bordered system: no fold near this start
            break
        rhs = np.zeros(n + 1)
        rhs[-1] = 1.0
        vs = lu.solve(rhs)
        v, sigma = vs[:n], vs[n]
        psis = lu.solve(rhs, trans="T")
        psi = psis[:n]
        gw, glam = sysm.sigma_gradient_at(w, lam, v, psi)
        # sigma_z = -psi^T (d/dz)(J v)
        try:         # the same J: its LU shared, unless J itself was singular to it
            dz = -BorderedLU(J, gl, -gw, -glam, lu=getattr(lu, "lu", None)).solve(np.append(g, sigma))
        except RuntimeError:
            break
        w, lam = w + dz[:-1], lam + dz[-1]
        res = float(np.max(np.abs(g)))
        if it == 1:
            res0 = res
        elif res > 1e4 * max(res0, 1e-2):         # diverging (scaled residual > 100): no fold near here
            break
        # the bordering vectors follow the null vectors (keeps the bordered system well conditioned)
        c = v / np.linalg.norm(v)
        b = psi / np.linalg.norm(psi)
        small = np.max(np.abs(dz[:-1])) <= tol * max(1.0, np.max(np.abs(w))) and abs(dz[-1]) <= tol * max(1.0, abs(lam))
        # or stalled at round-off: residual and test function at their floors, the step 1e-8 of lambda
        # (a fold where a segment of a piecewise problem vanishes is not a regular fold of one system)
        stalled = res <= tol and abs(sigma) <= tol and abs(dz[-1]) <= 1e-8 * max(1.0, abs(lam))
        if small or stalled:
            g2 = sysm.residual(w, lam)
            f, pp = sysm.decode(w)
            return Fold(lam, f, pp, it, float(np.max(np.abs(g2))), float(sigma), c, True,
                        f"fold located in {it} Newton steps" + ("" if small else " (stalled at round-off)"))
    f, pp = sysm.decode(w)
    return Fold(lam, f, pp, max_iter, res, float(sigma), c, False,
                f"the minimally augmented Newton did not converge in {max_iter} steps, or met a singular "
                f"system (last |g| = {res:.2e}, sigma = {sigma:.2e})")


@dataclass
class Junction:
    """The point of a branch where an unknown parameter takes a given value (:func:`locate_where`)."""

    lam: float
    fun: MeshFunction
    p: np.ndarray
    iterations: int
    residual: float
    converged: bool
    message: str = ""


def locate_where(ws, fun: MeshFunction, p, theta, k: int, j: int, value: float, tol: float = 1e-12,
                 max_iter: int = 20) -> Junction:
    """The point of the branch through ``fun`` (unknowns ``p``, at ``theta``) where the unknown
    parameter p[j] equals ``value``, with lambda = theta[k] free: Newton on
    [g(w, lambda); p_j(w) - value] = 0 (the bordered Jacobian with the row of p_j), from ``fun``.

    Where a branch of a piecewise-smooth problem ends on the boundary of its topology (a pinned
    base's weight reaching 0, a layer's thickness reaching 0) and the branch of the neighbouring
    topology starts there, this is the junction; if both branches leave it on the same side in
    lambda, the junction is a fold of the whole (non-smooth) curve, which :func:`locate_fold`
    cannot find (dg/dw is regular there)."""
    sysm = _System(ws, fun, p, theta, k, 1.0)
    col = sysm.col
    w, lam = sysm.w0.copy(), float(np.asarray(theta, float)[k])
    i = col.N * col.block + col.bvp.n_x + int(j)
    row = np.zeros(len(w))
    row[i] = sysm.ps[j]
    res = math.nan
    for it in range(1, max_iter + 1):
        J, g, gl = sysm.jac(w, lam)
        r = np.append(g, w[i] * sysm.ps[j] - value)
        res = float(np.max(np.abs(r)))
        if not np.all(np.isfinite(r)):
            break
        try:
            dz = -BorderedLU(J, gl, row, 0.0).solve(r)
        except RuntimeError:
            break
        w, lam = w + dz[:-1], lam + dz[-1]
        if np.max(np.abs(dz[:-1])) <= tol * max(1.0, np.max(np.abs(w))) and abs(dz[-1]) <= tol * max(1.0, abs(lam)):
            g2 = sysm.residual(w, lam)
            f, pp = sysm.decode(w)
            return Junction(lam, f, pp, it, float(np.max(np.abs(g2))), True, f"located in {it} Newton steps")
    f, pp = sysm.decode(w)
    return Junction(lam, f, pp, max_iter, res, False, f"Newton did not converge in {max_iter} steps "
                    f"(last residual {res:.2e})")


def fold_curve(ws, fold: Fold, theta, k: int, k2: int, values, max_halvings: int = 6) -> list:
    """A fold followed in a second parameter: for each value of theta[k2] (in order, from the
    located ``fold`` at ``theta``), the fold in theta[k] by :func:`locate_fold` from the previous one
    (its solution and null vector), the step towards a value halved on a failure.  Returns a list of
    (theta[k2], Fold), the first the given fold; it ends early where a point cannot be located."""
    th = np.asarray(theta, float).copy()
    th[k] = fold.lam
    out = [(float(th[k2]), fold)]
    cur = fold
    for v in values:
        frm, target, halvings = float(th[k2]), float(v), 0
        while True:
            t2 = th.copy()
            t2[k2] = target
            t2[k] = cur.lam
            f = locate_fold(ws, cur.fun, cur.p, t2, k, guess_null=cur.null_vector)
            if f.converged:
                cur, th = f, t2
                th[k] = f.lam
                if target == float(v):
                    out.append((target, f))
                    break
                frm, target = target, float(v)
                continue
            halvings += 1
            if halvings > max_halvings:
                return out
            target = 0.5 * (frm + target)
    return out
