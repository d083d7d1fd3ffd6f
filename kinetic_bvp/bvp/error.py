"""Error control: estimates of the error of a collocation solution and the mesh they ask for.

Two measures, each with a controller that turns it into the next mesh (in the spirit of
BoundaryValueDiffEq.jl's ``DefectControl`` and ``GlobalErrorControl``):

* :class:`DefectControl` -- the continuous residual (defect) of the collocation polynomial
  between the collocation points, relative as in scipy's ``solve_bvp``:
  |x_h' - f(x_h)| / (scale + |f|) (:func:`relative_defect`).  The next mesh equidistributes it,
  at the same N twice (the NLP already built is reused), then at 2 N; a failed solve on that mesh
  is retried on the mesh with every interval halved.  The incline's controller.
* :class:`RichardsonControl` -- the error of the solution itself, from a re-solve on the halved
  mesh (Richardson extrapolation, :func:`richardson_estimate`) plus the algebraic error of the
  nonlinear solve (:func:`algebraic_check`); the next mesh is de Boor's
  (:func:`~kinetic_bvp.bvp.mesh.select_mesh`) with N predicted from the estimate.  The generic
  driver's controller; the algorithm and its references are in :mod:`kinetic_bvp.bvp.driver`.

A controller has ``estimate(fun, p, info, solve) -> Estimate``, ``next_mesh(fun, est)`` (None:
no finer mesh allowed) and ``fallback(fun, p, est, solve)`` (what to take when the solve on the
next mesh fails); :func:`kinetic_bvp.bvp.driver.refine` is the one loop that drives them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .mesh import MeshFunction, equidistribute, halved, predicted_intervals, sample_points, select_mesh


def defect(fun: MeshFunction, rhs: Callable, s_test=None):
    """Continuous residual r = x_h' - f(x_h) at test points inside each interval.

    Returns (t, r, fvals) with arrays nx x N x ns.  ``rhs`` maps an nx x M array of
    states to an nx x M array of derivatives.  Default test points are the
    midpoints between the nodes 0, tau_1..tau_K, 1 (where the collocation
    residual is not zero by construction).
    """
    if s_test is None:
        nodes = np.unique(np.concatenate([fun.tau, [1.0]]))
        s_test = 0.5 * (nodes[:-1] + nodes[1:])
    s_test = np.asarray(s_test, float)
    x = fun.evaluate_local(s_test)
    dx = fun.evaluate_local(s_test, derivative=True)
    nx, N, ns = x.shape
    f = np.asarray(rhs(x.reshape(nx, -1))).reshape(nx, N, ns)
    h = np.diff(fun.mesh)
    t = fun.mesh[:-1, None] + h[:, None] * s_test[None, :]
    return t, dx - f, f


def relative_defect(fun: MeshFunction, rhs: Callable, scale=1.0):
    """Relative defect per interval, max over the test points of |r| / (scale + |f|) (:func:`defect`),
    and per state (nx x N).  ``scale`` (a number or one per state) is 1 in scipy's measure, the
    variable scales of the NLP in the incline's."""
    _, r, fv = defect(fun, rhs)
    sc = np.broadcast_to(np.asarray(scale, float), (r.shape[0],))
    per_state = (np.abs(r) / (sc[:, None, None] + np.abs(fv))).max(axis=2)      # nx x N
    return per_state.max(axis=0), per_state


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


#: :func:`algebraic_check`'s ``lu`` when the caller has none: one is computed
COMPUTE_LU = object()


def algebraic_check(J, g, lu=COMPUTE_LU):
    """(||J^-1||_inf estimate, max |J^-1 g|) for the sparse Jacobian J (CasADi or scipy) and residual
    g of the collocation system at a solution (scaled variables); (inf, inf) if J is singular.

    J^-1 g is the next Newton correction: the error left by the algebraic solve, to first
    order.  The norm is Hager and Higham's estimate (scipy ``onenormest``) of ||J^-T||_1
    on a sparse LU of J (``lu``: J's own, from :meth:`~kinetic_bvp.bvp.collocation.Collocation.factor_at`,
    None for a singular J; by default one is computed).  Without scipy (an optional dependency) the check
    is skipped: (NaN, 0).
    """
    try:
        import scipy.sparse as sps
        import scipy.sparse.linalg as spla
    except ImportError:
        return math.nan, 0.0
    if sps.issparse(J):
        A = J
    else:
        r, c = J.sparsity().get_triplet()
        A = sps.csc_matrix((np.array(J.nonzeros()).ravel(), (r, c)), shape=J.shape)
    if lu is COMPUTE_LU:
        from .sparse_lu import factorise
        lu = factorise(A)
    if lu is None:
        return math.inf, math.inf
    g = np.asarray(g, float).ravel()
    step = lu.solve(g)
    op = spla.LinearOperator(A.shape, matvec=lambda b: lu.solve(np.asarray(b, float).ravel(), trans="T"),
                             rmatvec=lambda b: lu.solve(np.asarray(b, float).ravel()), dtype=float)
    norm = float(spla.onenormest(op))
    bad = not (np.isfinite(norm) and np.all(np.isfinite(step)))
    return (math.inf, math.inf) if bad else (norm, float(np.max(np.abs(step))))


# ---------------------------------------------------------------------------
# Controllers
# ---------------------------------------------------------------------------
@dataclass
class Estimate:
    """One error estimate: ``error`` (the largest), ``interval_error`` (per interval), ``stop`` a
    generic status (2, 5) if the estimate itself ends the solve, ``start`` a solution to start the
    next solve from (the halved-mesh one), and ``extra`` what the controller reports."""

    error: float
    interval_error: np.ndarray | None = None
    stop: int | None = None
    detail: str = ""
    start: tuple | None = None            # (fun, p, info) already solved
    extra: dict = field(default_factory=dict)


class DefectControl:
    """Refine on the relative defect (module docstring).

    ``interval_defect(fun, p, info)`` returns the defect per interval of a solution (for example
    ``relative_defect(fun, rhs, scale)[0]``); ``order`` is the exponent it is equidistributed
    with; ``passes_same_n`` redistributions at the same N come before N doubles.
    """

    def __init__(self, interval_defect: Callable, order: int, max_intervals: int, passes_same_n: int = 2):
        self.interval_defect, self.order = interval_defect, order
        self.max_intervals, self.passes_same_n = max_intervals, passes_same_n
        self.redistributed = 0

    def estimate(self, fun, p, info, solve) -> Estimate:
        err = np.asarray(self.interval_defect(fun, p, info), float)
        return Estimate(float(err.max()), err)

    def next_mesh(self, fun, est):
        if self.redistributed < self.passes_same_n:
            self.redistributed += 1
            return equidistribute(fun.mesh, est.interval_error, self.order, fun.N)
        if 2 * fun.N <= self.max_intervals:
            self.redistributed = 1
            return equidistribute(fun.mesh, est.interval_error, self.order, 2 * fun.N)
        return None

    def fallback(self, fun, p, est, solve):
        """Too big a jump: solve on the mesh with every interval halved instead."""
        if 2 * fun.N > self.max_intervals:
            return None
        self.redistributed = 0
        return solve(halved(fun.mesh), fun, p)


class RichardsonControl:
    """Refine on the Richardson estimate plus the algebraic check (module docstring).

    ``algebraic(info)`` returns (||J^-1|| estimate, next Newton correction) at the solution;
    ``n_nominal`` is the number of intervals placed by equidistribution (the grading adds to it).
    """

    def __init__(self, tol: float, n_nominal: int, algebraic: Callable, n_sample: int = 9,
                 defect: Callable | None = None):
        self.tol, self.n_nominal, self.algebraic, self.n_sample = tol, n_nominal, algebraic, n_sample
        self.defect = defect

    def estimate(self, fun, p, info, solve) -> Estimate:
        fine = solve(halved(fun.mesh), fun, p, "halved mesh")
        if not fine[2]["success"]:
            return Estimate(math.nan, stop=2, extra={"failed_info": fine[2]})
        E = richardson_estimate(fun, fine[0], self.n_sample)
        disc = float(E.max())
        inv_norm, alg = self.algebraic(info)
        extra = dict(error_estimate=disc + alg, discretization_error=disc, algebraic_error=alg,
                     inverse_jacobian_norm=inv_norm, interval_error=E, fine=fine[0], p_fine=fine[1])
        if self.defect is not None:
            extra["defect"] = self.defect(fun, p)
        est = Estimate(disc + alg, E, start=fine, extra=extra)
        if alg > self.tol:
            est.stop = 5
        return est

    def next_mesh(self, fun, est):
        n_new = min(max(predicted_intervals(fun, est.interval_error, self.tol), self.n_nominal),
                    4 * self.n_nominal)
        n_new = 8 * int(math.ceil(n_new / 8))
        self.n_nominal = n_new
        return select_mesh(fun, n_new)

    def fallback(self, fun, p, est, solve):
        """Too big a jump from the old mesh: continue from the halved mesh, already solved."""
        self.n_nominal = est.start[0].N
        return est.start
