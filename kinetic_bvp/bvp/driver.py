"""The adaptive driver: solve, estimate, refine; continuation in theta; statuses.

:func:`refine` is the one adaptive loop (estimate, stop or choose a mesh, solve there, fall
back when that solve fails), driven by an error controller of :mod:`kinetic_bvp.bvp.error`:
the incline scene runs it with :class:`~kinetic_bvp.bvp.error.DefectControl`, and
:func:`solve_generic` with :class:`~kinetic_bvp.bvp.error.RichardsonControl`.

:func:`solve_generic` solves any collocation BVP (x' = f(x, p, theta) on t in [0, 1],
separated boundary conditions) to a requested tolerance on the error of the
solution, with continuation in the known parameters theta (the perturbation
parameter of a singularly perturbed problem), and returns its own estimate of
the error; :func:`kinetic_bvp.bvp.solve_bvp` is its scipy-compatible front.  The
singularly perturbed test problems of J. R. Cash's set that measure how good that
estimate is are in :mod:`kinetic_bvp.bvp.problems`.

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
   :class:`~kinetic_bvp.bvp.collocation.Collocation` (mesh and variable scales
   are NLP parameters: one build per number of intervals N) is solved by the
   policy of :mod:`kinetic_bvp.bvp.newton`: Newton on one shared sparse LU; if
   Newton fails and N <= ``ipopt_max_intervals``, IPOPT (zero objective, the
   same equations, the BVP's bounds).  Variables are scaled by max(1, max |x_j|)
   of the starting profile.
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
   A warm start from an earlier result of the same workspace that met its
   tolerance (status 0) at ``theta_start`` is taken as the solve of step 1
   on its own (refined) mesh: neither re-solved nor redistributed there.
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
   (the supersensitive Burgers shock, :data:`kinetic_bvp.bvp.problems.BURGERS_SHOCK`, [7]_).  If it
   exceeds tol the result is status 5.  ``error_estimate`` = (a) + (b).
4. **Mesh selection** (de Boor's method as in COLSYS, [1]_ Ch. 9,
   [4]_).  The K-th derivative of the collocation polynomial is constant
   on each interval; its jumps between neighbours over the distance of
   their midpoints estimate x^(K+1), and the local error behaves as
   C h^(K+1) |x^(K+1)| / (1 + |x|).  The new mesh equidistributes the
   monitor rho = max_j (|x_j^(K+1)| / (1 + |x_j|))^(1/(K+1))
   (:func:`~kinetic_bvp.bvp.mesh.equidistribute`, floor 5 % of the
   mean) and is then graded so that neighbouring intervals differ by at
   most a factor 2 (:func:`~kinetic_bvp.bvp.mesh.limit_ratio`, splitting intervals).  Without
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

Statuses (:class:`~kinetic_bvp.bvp.result.GenericResult` ``.status``, scipy ``solve_bvp`` style):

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

import math
import time

import numpy as np

from .collocation import collocation_matrices
from .continuation import Path, StepControl, follow
from .error import RichardsonControl, relative_defect
from .mesh import MeshFunction, equidistribute, mesh_nodes, select_mesh
from .newton import SolvePolicy, Workspace
from .problem import BVP
from .result import DRIVER_MESSAGES, GenericResult


# ---------------------------------------------------------------------------
# The one adaptive loop
# ---------------------------------------------------------------------------
class Refined:
    """Outcome of :func:`refine`: ``state`` (fun, p, info) of the last accepted solve, ``status``
    (0 within tol, 1 no finer mesh allowed, 2 a solve failed, 4 refinements spent, 5 the
    estimate says the equations are ill-conditioned, -1 deadline), the last ``estimate``,
    ``refinements`` done, and ``failed`` the info of the failed solve (status 2)."""

    def __init__(self, status, state, estimate, refinements, failed=None, next_intervals=None):
        self.status, self.state, self.estimate = status, state, estimate
        self.refinements, self.failed, self.next_intervals = refinements, failed, next_intervals


def refine(state: tuple, controller, solve, tol: float, max_refinements: int, max_intervals: int,
           deadline: float | None = None) -> Refined:
    """Refine the solution ``state`` = (fun, p, info) until ``controller``'s estimate is at most tol.

    Each pass: stop at the deadline; estimate (``controller.estimate``; it may end the solve
    itself); stop if within tol or after ``max_refinements`` passes; take
    ``controller.next_mesh`` (stop if none or above ``max_intervals``) and solve there from the
    estimate's start (or the current solution); if that fails, take ``controller.fallback``
    (stop if it fails too).  ``solve(mesh, fun, p[, what])`` returns (fun, p, info).
    """
    refinements, est = 0, None
    while True:
        if deadline is not None and time.perf_counter() > deadline:
            return Refined(-1, state, est, refinements)
        fun, p, info = state
        est = controller.estimate(fun, p, info, solve)
        if est.stop is not None:
            return Refined(est.stop, state, est, refinements, est.extra.get("failed_info"))
        if est.error <= tol:
            return Refined(0, state, est, refinements)
        if refinements >= max_refinements:
            return Refined(4, state, est, refinements)
        mesh = controller.next_mesh(fun, est)
        if mesh is None or len(mesh) - 1 > max_intervals:
            return Refined(1, state, est, refinements, next_intervals=None if mesh is None else len(mesh) - 1)
        refinements += 1
        frm = est.start if est.start is not None else state
        new = solve(mesh, frm[0], frm[1])
        if not new[2]["success"]:
            failed = new[2]
            new = controller.fallback(fun, p, est, solve)
            if new is None or not new[2]["success"]:
                return Refined(2, state, est, refinements, failed if new is None else new[2])
        state = new


def refit(state: tuple, interval_defect, solve, tol: float, order: int, sizes=(1, 2),
          max_intervals: int | None = None) -> tuple:
    """Keep the mesh fitted to a solution whose parameters moved (a continuation step).

    If the defect of ``state`` = (fun, p, info) (``interval_defect(fun, p, info)``, per interval)
    is finite and at most ``tol``, ``state`` is returned as it is.  Else the defect is
    equidistributed (:func:`~kinetic_bvp.bvp.mesh.equidistribute` with exponent ``order``) on
    k N intervals for k in ``sizes`` (N of the starting mesh; none above ``max_intervals``) and the
    problem re-solved there from the current solution (``solve(mesh, fun, p)``); a failed solve is
    skipped, and the first solution within ``tol`` ends it.  Layers that sharpen along a path
    then stay resolved, and the next corrector does not stall on an under-resolved discrete problem.
    """
    fun, p, info = state
    err = interval_defect(fun, p, info)
    if np.all(np.isfinite(err)) and err.max() <= tol:
        return state
    n0 = fun.N
    for k in sizes:
        n = k * n0
        if max_intervals is not None and n > max_intervals:
            break
        new = solve(equidistribute(state[0].mesh, err, order, n), state[0], state[1])
        if new[2]["success"]:
            state = new
            err = interval_defect(*new)
            if err.max() <= tol:
                break
    return state


# ---------------------------------------------------------------------------
# The generic driver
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


def _defect(ws: Workspace, fun: MeshFunction, p, theta) -> float:
    """Largest scaled defect |x_h' - f(x_h)| / (1 + |f|) between the collocation points (for reference)."""
    err, _ = relative_defect(fun, lambda X: ws.rhs(X, p, theta), 1.0)
    return float(err.max())


def solve_generic(bvp: BVP, guess, tol: float = 1e-6, theta=None, *, theta_start=None, p_guess=None,
                  degree: int = 3, scheme: str = "legendre", n_intervals: int = 32,
                  max_intervals: int = 20000, max_refinements: int = 12, n_sample: int = 9,
                  redistribute_passes: int = 2, min_step: float = 1.0 / 1024, max_steps: int = 200,
                  workspace: Workspace | None = None, verbose: int = 0) -> GenericResult:
    """Solve ``bvp`` at ``theta`` to an estimated error ``tol`` (see the module docstring).

    Parameters
    ----------
    bvp : bvp.problem.BVP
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
    ws = workspace or Workspace(bvp, degree, scheme, SolvePolicy())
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
        row = {k: v for k, v in info.items() if k not in ("w", "P", "g", "collocation")}
        row["what"] = what
        history.append(row)
        if verbose >= 2 or (verbose >= 1 and what != "continuation"):
            print(f"  [{what}] N={info['N']} theta={np.array2string(info['theta'], precision=4)} "
                  f"{info['method']} {info['status']} it={info['iterations']} "
                  f"res={info['residual']:.1e} {info['wall_time_s']:.3f}s")
        return f, p_, info

    def result(status, detail, fun, p_, th, **kw):
        msg = DRIVER_MESSAGES[status] + (" " + detail if detail else "")
        return GenericResult(status=status, message=msg, fun=fun, p=np.asarray(p_, float),
                             theta=np.asarray(th, float), tol=tol, history=history,
                             wall_time_s=time.perf_counter() - t_begin, **kw)

    hint = (" With Radau collocation, a growing mode on intervals with h lambda >> 1 (a layer at the "
            "right end, or left of a turning point) has no stable discretisation: try "
            "scheme='legendre'." if scheme == "radau" else "")

    def failed(info, where):
        tried = "; ".join(f"{m}: {st} ({it} iterations)" for m, st, it, _ in info["attempts"])
        return (f"At theta = {np.array2string(info['theta'], precision=6)} on {info['N']} intervals "
                f"({where}): {tried}; largest residual {info['residual']:.3g} in the {info['worst']}.")

    def redistribute(state, th, what):
        for _ in range(redistribute_passes):
            new = solve(th, select_mesh(state[0], n_nominal), state[0], state[1], what)
            if not new[2]["success"]:
                break
            state = new
        return state

    # -- first solve at theta_start on the starting mesh ----------------
    # A warm start from a result of this workspace that met its tolerance at theta_start is that
    # solve already, on a mesh the refinement chose: the continuation starts from it as it is (no
    # re-solve, no redistribution: 3 of a warm solve's 7 collocation solves before)
    # (at theta_start = theta, one solve there gives the error estimate its Jacobian; still no
    # redistribution)
    solved_start = (isinstance(guess, GenericResult) and guess.status == 0 and guess.fun is not None
                    and getattr(guess, "workspace", None) is ws
                    and np.array_equal(np.atleast_1d(np.asarray(guess.theta, float)), theta_start))
    if solved_start and not np.array_equal(theta_start, theta):
        fun, cur = guess.fun, {"success": True, "N": guess.fun.N, "what": "warm start (solved)"}
        n_nominal = fun.N
    else:
        fun, p1, cur = solve(theta_start, start.mesh, start, p, "start")
        if not cur["success"]:
            return result(2, failed(cur, "the solve from the guess") + " Try a better guess, a larger "
                          "perturbation parameter to start the continuation from, or more intervals.",
                          None, p, theta_start)
        p = p1
        n_nominal = fun.N           # intervals placed by equidistribution (limit_ratio adds to them)
        if not solved_start:
            fun, p, cur = redistribute((fun, p, cur), theta_start, "redistribute")

    # -- continuation theta_start -> theta, redistributing the mesh ------
    steps = 0
    if not np.array_equal(theta_start, theta):
        path = Path(theta_start, theta)
        span = path.span
        control = StepControl(first=min(1.0, math.log(10.0) / span) if span > 0 else 1.0, grow=2.0,
                              easy_iterations=4, min_step=min_step, max_steps=max_steps)
        walk = follow(path, (fun, p, cur),
                      lambda st, s0, s1, ds: solve(path(s1), st[0].mesh, st[0], st[1], "continuation"),
                      control, after_step=lambda st, s: redistribute(st, path(s), "continuation"))
        steps = walk.steps
        fun, p, cur = walk.state
        if not walk.ok:
            at = path(walk.reached)
            where = f"{np.array2string(at, precision=6)} (path parameter {walk.reached:.4f} of 1)"
            if walk.status == "too many steps":
                detail = f"{max_steps} steps used; reached theta = {where}." + hint
            else:
                detail = (f"The step fell below {min_step:g}: the last converged theta is {where}. "
                          + failed(walk.failed, "the last attempted step") + " Try more intervals, a "
                          "smaller min_step, or a start nearer the target." + hint)
            return result(3, detail, fun, p, at, continuation_steps=steps)

    # -- error estimate and refinement at theta --------------------------
    controller = RichardsonControl(
        tol, n_nominal, lambda info: ws.algebraic_check(info["N"], info["w"], info["P"]), n_sample,
        defect=lambda f, p_: _defect(ws, f, p_, theta))

    def solve_at_theta(mesh, frm, p_from, what="refine"):
        return solve(theta, mesh, frm, p_from, what)
    out = refine((fun, p, cur), controller, solve_at_theta, tol, max_refinements, max_intervals)
    fun, p, cur = out.state
    est = out.estimate
    if verbose >= 1 and est is not None and est.stop != 2:
        print(f"  N={fun.N}: estimated error {est.extra['discretization_error']:.3e} + "
              f"{est.extra['algebraic_error']:.1e} (tol {tol:g})")
    kw = dict(continuation_steps=steps, refinements=out.refinements)
    if out.status == 2 and est.stop == 2:
        return result(2, failed(out.failed, "the halved mesh of the error estimate") + " The solution on "
                      "the coarse mesh is returned without an error estimate." + hint, fun, p, theta, **kw)
    kw.update(est.extra)
    e, alg, inv_norm = kw["error_estimate"], kw["algebraic_error"], kw["inverse_jacobian_norm"]
    if out.status == 5:
        return result(5, f"The next Newton correction J^-1 g is {alg:.3g} > tol {tol:g} with "
                      f"||J^-1|| ~ {inv_norm:.3g} on {fun.N} intervals: the equations do not determine "
                      "the discrete solution to the tolerance: a nearly singular problem (e.g. a shock "
                      "whose position depends exponentially weakly on the boundary data), which mesh "
                      "refinement cannot help, or a nearly singular discretisation." + hint,
                      fun, p, theta, **kw)
    if out.status == 0:
        return result(0, f"Estimated error {e:.3g} <= tol {tol:g} on {fun.N} intervals.", fun, p, theta, **kw)
    if out.status == 4:
        return result(4, f"Estimated error {e:.3g} > tol {tol:g} on {fun.N} intervals after "
                      f"{out.refinements} refinements." + hint, fun, p, theta, **kw)
    return result(1, f"Estimated error {e:.3g} > tol {tol:g} on {fun.N} intervals; the next "
                  f"mesh has {out.next_intervals} (max_intervals {max_intervals})." + hint,
                  fun, p, theta, **kw)
