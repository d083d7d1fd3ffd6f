"""``solve_bvp``: scipy's interface to the adaptive collocation driver of :mod:`kinetic_bvp.bvp.driver`.

The arguments and result fields mean what they mean in ``scipy.integrate.solve_bvp`` [1]_:
``fun(x, y[, p])`` and ``bc(ya, yb[, p])``, a starting mesh ``x`` with values ``y``, unknown
parameters ``p``, an optional singular term ``S``; the result has ``sol, p, x, y, yp,
rms_residuals, niter, status, message, success``.  Three things differ, each on purpose:

* ``fun`` and ``bc`` are evaluated once on CasADi symbols (numpy ufuncs such as ``np.exp``,
  ``np.sin``, ``np.sqrt``, ``np.abs`` and arithmetic work on them), and every derivative comes
  from CasADi's automatic differentiation.  ``fun_jac`` and ``bc_jac`` are accepted and not
  called.  A ``fun`` that branches on values (``if y[0] > 0``) cannot be traced: write the branch
  with ``casadi.if_else``.
* ``tol`` bounds the *estimated error of the solution*, not the residual: the returned ``y``
  satisfies max_j |y_h,j(x) - y_j(x)| / (1 + max |y_j| on the mesh interval) <= tol, sampled on
  every interval, with the estimate from Richardson extrapolation on a halved mesh plus the
  algebraic error of the nonlinear solve (``error_estimate``; algorithm and references in
  :func:`kinetic_bvp.bvp.driver.solve_generic`).  scipy's ``tol`` bounds the relative residual.
* ``max_nodes`` bounds the number of mesh nodes (intervals + 1); each interval carries a
  collocation polynomial of degree ``degree`` + 1 (default 4, Gauss-Legendre points).

Boundary conditions need not be separated: a condition that couples ``ya`` and ``yb`` (periodic,
integral) is made separated by the classical device of constant states z' = 0, z(a) = y(a) for
the components of ``ya`` it uses ([2]_ Sec. 1.1); the collocation Jacobian stays block-banded.
An ``x``-dependent ``fun`` gets x itself as a state (x' = 1, x(a) = a), which collocation
reproduces exactly.

``theta`` (not in scipy): known parameters of ``fun`` and ``bc``, passed as their last argument
(``fun(x, y, p, theta)``, or ``fun(x, y, theta)`` without ``p``), and reached by continuation
from ``theta_start``, where the guess is fair (for example a large perturbation parameter).

Statuses: 0 to 3 mean what scipy's mean, 4 to 7 are this solver's own (:data:`STATUS_MESSAGES`).

References
----------
.. [1] J. Kierzenka, L. F. Shampine, "A BVP solver based on residual control and the Matlab PSE",
       ACM TOMS 27 (2001) 299-316 (scipy.integrate.solve_bvp).
.. [2] U. M. Ascher, R. M. M. Mattheij, R. D. Russell, *Numerical Solution of Boundary Value
       Problems for Ordinary Differential Equations*, SIAM, 1995.
"""
from __future__ import annotations

import inspect
import math
from dataclasses import dataclass
from numbers import Integral, Real

import casadi as ca
import numpy as np

from .collocation import collocation_matrices
from .driver import solve_generic
from .mesh import MeshFunction, mesh_nodes
from .newton import Workspace
from .problem import BVP
from .result import STATUS_MESSAGES, BVPResult, GenericResult, _Solution

_FROM_GENERIC = {0: 0, 1: 1, 2: 2, 3: 6, 4: 4, 5: 5}
ROUNDOFF_SAFETY = 10.0       # the attainable error is taken as this many times the rounding floor


# ---------------------------------------------------------------------------
# Input checks: each names the input, its value and what is allowed
# ---------------------------------------------------------------------------
def _real_array(name, v, ndim):
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of real numbers; got {type(v).__name__} ({exc})") from None
    if np.iscomplexobj(np.asarray(v)):
        raise ValueError(f"{name} must be real; complex values are not supported")
    if a.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-D; got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite; it holds NaN or Inf")
    return a


def _positive(name, v):
    if isinstance(v, bool) or not isinstance(v, Real) or not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} = {v!r} must be a positive finite number")
    return float(v)


def _check_inputs(x, y, p, S, tol, max_nodes, verbose, bc_tol, degree, scheme):
    x = _real_array("x", x, 1)
    if x.size < 2:
        raise ValueError(f"x must hold at least 2 mesh nodes; got {x.size}")
    if not np.all(np.diff(x) > 0):
        k = int(np.argmax(np.diff(x) <= 0))
        raise ValueError(f"x must be strictly increasing; x[{k}] = {float(x[k])!r} >= x[{k + 1}] = {float(x[k + 1])!r}")
    y = _real_array("y", y, 2)
    if y.shape[1] != x.size:
        raise ValueError(f"y must have shape (n, {x.size}) to match x; got {y.shape}")
    p = None if p is None else _real_array("p", p, 1)
    n = y.shape[0]
    if S is not None:
        S = _real_array("S", S, 2)
        if S.shape != (n, n):
            raise ValueError(f"S must have shape ({n}, {n}); got {S.shape}")
    tol = _positive("tol", tol)
    bc_tol = tol if bc_tol is None else _positive("bc_tol", bc_tol)
    if isinstance(max_nodes, bool) or not isinstance(max_nodes, Integral) or max_nodes < x.size:
        raise ValueError(f"max_nodes = {max_nodes!r} must be a whole number >= len(x) = {x.size}")
    if verbose not in (0, 1, 2):
        raise ValueError(f"verbose = {verbose!r} must be 0, 1 or 2")
    if isinstance(degree, bool) or not isinstance(degree, Integral) or not 1 <= degree <= 9:
        raise ValueError(f"degree = {degree!r} must be a whole number in [1, 9]")
    if scheme not in ("legendre", "radau"):
        raise ValueError(f"scheme = {scheme!r} must be 'legendre' or 'radau'")
    return x, y, p, S, tol, bc_tol, int(max_nodes)


def _sym_array(name, n, shape=None):
    v = ca.SX.sym(name, n)
    arr = np.empty(n, dtype=object)
    for i in range(n):
        arr[i] = v[i]
    return v, (arr.reshape(shape) if shape else arr)


def _to_sx(name, out, shape_ok, expected):
    """CasADi column from what fun or bc returned, after checking its shape."""
    if isinstance(out, (ca.SX, ca.MX, ca.DM)):
        out = np.array([out[i] for i in range(out.numel())], dtype=object).reshape(out.shape)
    arr = np.asarray(out, dtype=object)
    if arr.shape not in shape_ok:
        raise ValueError(f"{name} returned shape {arr.shape}; expected {expected}")
    items = []
    for e in arr.ravel():
        if isinstance(e, (ca.SX, ca.DM)):
            if e.numel() != 1:
                raise ValueError(f"{name} returned an entry with {e.numel()} elements; expected scalars")
            items.append(ca.SX(e))
        elif isinstance(e, Real):
            items.append(ca.SX(float(e)))
        else:
            raise ValueError(f"{name} returned an entry of type {type(e).__name__}; expected numbers "
                             "or expressions of its arguments")
    return ca.vertcat(*items) if items else ca.SX(0, 1)


def _trace(name, func, args):
    mode = ca.GlobalOptions.getNumpyMode()
    ca.GlobalOptions.setNumpyMode(-1)     # numpy ufuncs on CasADi scalars, without CasADi's notice
    try:
        return func(*args)
    except (RuntimeError, TypeError, NotImplementedError) as exc:
        raise ValueError(
            f"{name} could not be evaluated on CasADi symbols ({type(exc).__name__}: "
            f"{str(exc).strip().splitlines()[-1] if str(exc).strip() else exc}). Write it with numpy "
            "ufuncs (np.exp, np.sin, ...) and arithmetic; a branch on a value (if y[0] > 0, np.where) "
            "needs casadi.if_else.") from exc
    finally:
        ca.GlobalOptions.setNumpyMode(mode)


def _n_args(func):
    try:
        sig = inspect.signature(func)
    except (TypeError, ValueError):
        return None
    ps = list(sig.parameters.values())
    if any(q.kind == q.VAR_POSITIONAL for q in ps):
        return None
    return len([q for q in ps if q.kind in (q.POSITIONAL_ONLY, q.POSITIONAL_OR_KEYWORD)
                and q.default is q.empty])


# ---------------------------------------------------------------------------
# The problem on t in [0, 1] with separated conditions
# ---------------------------------------------------------------------------
@dataclass
class _Reformulated:
    bvp: BVP
    n: int                 # states of the user's problem
    uses_x: bool
    z_of: list             # components of ya copied to constant states z
    bc_fun: ca.Function    # (ya, yb, p, theta) -> bc residual, the user's
    f_fun: ca.Function     # (x, y, p, theta) -> f, the user's (S term included)


def _reformulate(fun, bc, a, b, n, k, S, n_theta):
    L = b - a
    xs, x_arr = _sym_array("x", 1)
    ys, y_arr = _sym_array("y", n, (n, 1))
    ps, p_arr = _sym_array("p", k)
    th, th_arr = _sym_array("theta", n_theta)
    extra = ([p_arr] if k else []) + ([th_arr] if n_theta else [])
    f = _to_sx("fun(x, y" + (", p" if k else "") + (", theta" if n_theta else "") + ")",
               _trace("fun", fun, [x_arr, y_arr] + extra), {(n, 1), (n,)}, f"({n}, 1) = (len(y), m)")
    if S is not None:
        f = f + ca.mtimes(ca.DM(S), ys) / (xs - a)
    yas, ya_arr = _sym_array("ya", n)
    ybs, yb_arr = _sym_array("yb", n)
    g = _to_sx("bc(ya, yb" + (", p" if k else "") + (", theta" if n_theta else "") + ")",
               _trace("bc", bc, [ya_arr, yb_arr] + extra), {(n + k,)}, f"({n + k},) = (n + k,)")
    Ja = ca.jacobian(g, yas).sparsity()
    Jb = ca.jacobian(g, ybs).sparsity()
    Jp = ca.jacobian(g, ps).sparsity()
    rank = ca.sprank(ca.jacobian(g, ca.vertcat(yas, ybs, ps)).sparsity())
    if rank < n + k:
        raise ValueError(f"the boundary conditions are structurally singular: their Jacobian with respect "
                         f"to (ya, yb, p) has structural rank {rank} < n + k = {n + k}, so they cannot "
                         "determine the solution (a condition repeated, or one that uses none of ya, yb, p)")

    def rows_of(sp):
        r, _ = sp.get_triplet()
        return set(r)
    ra, rb, rp = rows_of(Ja), rows_of(Jb), rows_of(Jp)
    rows_a = sorted((ra - rb) | (rp - ra - rb))          # ya only, or p only
    rows_b = sorted(rb - ra)
    mixed = sorted(ra & rb)
    z_of = sorted({j for i, j in zip(*Ja.get_triplet()) if i in mixed})
    uses_x = bool(ca.depends_on(f, xs))
    f_fun = ca.Function("f", [xs, ys, ps, th], [f])
    bc_fun = ca.Function("bc", [yas, ybs, ps, th], [g])
    nz = len(z_of)
    ix = n                                   # index of the x state, when there is one
    iz = n + int(uses_x)

    def ya_full(X):
        """ya as the user's bc sees it at t = 1: the z copies where a mixed row needs them."""
        out = [0.0] * n
        for m, j in enumerate(z_of):
            out[j] = X[iz + m]
        return ca.vertcat(*out)

    def f_t(X, p, theta):
        xx = X[ix] if uses_x else 0.0
        out = [L * e for e in ca.vertsplit(f_fun(xx, X[:n], p, theta))]
        return out + ([L] if uses_x else []) + [0.0] * nz

    def bc_a(X, p, theta):
        g_a = bc_fun(X[:n], ca.DM.zeros(n), p, theta)
        out = [g_a[i] for i in rows_a]
        out += [X[ix] - a] if uses_x else []
        return out + [X[iz + m] - X[j] for m, j in enumerate(z_of)]

    def bc_b(X, p, theta):
        g_b = bc_fun(ya_full(X), X[:n], p, theta)
        return [g_b[i] for i in rows_b + mixed]
    names = [f"y{i}" for i in range(n)] + (["x"] if uses_x else []) + [f"y{j}(a)" for j in z_of]
    bvp = BVP(n_x=n + int(uses_x) + nz, n_p=k, n_theta=n_theta, f=f_t, bc_a=bc_a, bc_b=bc_b,
              x_names=names, eq_names=[s + "'" for s in names], p_names=[f"p{i}" for i in range(k)],
              bc_a_names=[f"bc[{i}]" for i in rows_a] + (["x(a) = a"] if uses_x else [])
              + [f"y{j}(a) copy" for j in z_of],
              bc_b_names=[f"bc[{i}]" for i in rows_b + mixed], name="solve_bvp")
    return _Reformulated(bvp, n, uses_x, z_of, bc_fun, f_fun)


def _same_problem(b1: BVP, b2: BVP) -> bool:
    """Whether two traced problems are the same expressions (their serialised CasADi functions)."""
    return all(getattr(b1, k).serialize() == getattr(b2, k).serialize() for k in ("rhs", "bca", "bcb"))


def _start(ref: _Reformulated, x, y, a, b, tau):
    """The guess as a collocation polynomial on the user's mesh (linear between the nodes)."""
    mesh = (x - a) / (b - a)
    mesh[0], mesh[-1] = 0.0, 1.0
    tn = mesh_nodes(mesh, tau)
    xn = a + (b - a) * tn
    rows = [np.interp(xn, x, y[i]) for i in range(ref.n)]
    rows += [xn] if ref.uses_x else []
    rows += [np.full_like(xn, y[j, 0]) for j in ref.z_of]
    vals = np.vstack(rows)
    return MeshFunction(mesh, np.asarray(tau), vals[:, :-1], vals[:, -1])


#: ||J^-1|| above which a collocation system counts as nearly singular (half the digits lost to
#: rounding: eps ||J^-1|| >= sqrt(eps)); below it, an algebraic check that fails at the rounding
#: floor reports status 7 (tol below rounding) rather than 5 (ill-conditioned)
NEARLY_SINGULAR_NORM = 1.0 / math.sqrt(np.finfo(float).eps)


def roundoff_floor(res: GenericResult) -> float:
    """Error that rounding alone leaves in the collocation solution, in the measure of ``tol``.

    The residual of the collocation equations can only be made as small as the rounding of its
    terms, about eps * max(1, |w|) in the scaled variables w (each of order 1; f times h is of
    the size of the state change over an interval); through the solve it becomes an error of up
    to ||J^-1|| times that ([2]_ Sec. 2.8 on the conditioning of BVPs and their discretisations).
    Richardson extrapolation cannot see an error at that level: the coarse and halved-mesh
    solutions carry the same rounding, so their difference may be far below it (this is how tol
    1e-14 could be reported met at 18 times the true error).
    """
    if res.fun is None or not math.isfinite(res.inverse_jacobian_norm):
        return math.inf
    return float(np.finfo(float).eps * max(1.0, res.inverse_jacobian_norm))


def _rms_residuals(ref: _Reformulated, fun: MeshFunction, p, theta, a, b):
    """Per interval: rms over the states and over the midpoints between consecutive local nodes
    (0, the collocation points, 1) of |y_h' - f(x, y_h)| / (1 + |f|)."""
    nodes = np.unique(np.concatenate([fun.tau, [1.0]]))
    s = 0.5 * (nodes[:-1] + nodes[1:])
    X = fun.evaluate_local(s)                         # nx x N x ns
    dX = fun.evaluate_local(s, derivative=True)
    nx, N, ns = X.shape
    flat = X.reshape(nx, -1)
    xx = flat[ref.n] if ref.uses_x else np.zeros(flat.shape[1])       # f does not use x then
    f = np.array(ref.f_fun(xx[None, :], flat[: ref.n], np.asarray(p, float), np.asarray(theta, float)))
    f = f.reshape(ref.n, N, ns)
    r = (dX[: ref.n] / (b - a) - f) / (1.0 + np.abs(f))
    return np.sqrt(np.mean(r ** 2, axis=(0, 2)))


def solve_bvp(fun, bc, x, y, p=None, S=None, fun_jac=None, bc_jac=None, tol=1e-3, max_nodes=1000,
              verbose=0, bc_tol=None, *, theta=None, theta_start=None, warm=None, degree=3,
              scheme="legendre", max_refinements=12, max_steps=200, min_step=1.0 / 1024,
              workspace=None):
    """Solve y' = f(x, y, p) (+ S y / (x - a)) on [x[0], x[-1]] with bc(y(a), y(b), p) = 0.

    Parameters are those of ``scipy.integrate.solve_bvp`` (module docstring for what differs),
    and:

    theta, theta_start : array, optional
        Known parameters, the last argument of ``fun`` and ``bc``; with ``theta_start`` the
        problem is continued from ``theta_start`` (where the guess is fair) to ``theta``.
    warm : BVPResult or the driver's GenericResult, optional
        An earlier solution of the same problem (at another theta): its collocation polynomial
        and mesh are the start, its theta the default ``theta_start``, its unknown parameters
        the start of ``p``, and its CasADi builds are reused.  ``x`` and ``y`` then only fix the
        interval and the number of states.
    degree, scheme : collocation points per interval (default 3) and "legendre" or "radau".
    max_refinements : mesh refinement passes before status 4.
    max_steps, min_step : limits of the continuation in theta (status 6 when reached).
    workspace : the ``generic.workspace`` of an earlier call on the same problem, to reuse its
        CasADi builds; it must come from the same fun, bc, degree and scheme (checked).

    Returns
    -------
    BVPResult
        ``status``: 0 converged (estimated error <= tol and the conditions met to bc_tol); 1 the
        mesh would exceed max_nodes; 2 the collocation system was not solved; 3 the boundary
        conditions are not met to bc_tol; 4 max_refinements spent; 5 too ill-conditioned for tol;
        6 the continuation in theta stopped; 7 tol is below what rounding errors allow.
        Status 0 is ``success``.
    """
    x, y, p, S, tol, bc_tol, max_nodes = _check_inputs(x, y, p, S, tol, max_nodes, verbose, bc_tol,
                                                       degree, scheme)
    a, b = float(x[0]), float(x[-1])
    n, k = y.shape[0], (0 if p is None else p.size)
    th = None if theta is None else _real_array("theta", np.atleast_1d(theta), 1)
    th0 = None if theta_start is None else _real_array("theta_start", np.atleast_1d(theta_start), 1)
    if th0 is not None and th is None:
        raise ValueError("theta_start is given without theta: give the target theta too")
    if th0 is not None and th0.shape != th.shape:
        raise ValueError(f"theta_start has shape {th0.shape}; theta has {th.shape}")
    n_theta = 0 if th is None else th.size
    for name, func, want in (("fun", fun, 2 + (k > 0) + (n_theta > 0)), ("bc", bc, 2 + (k > 0) + (n_theta > 0))):
        if not callable(func):
            raise ValueError(f"{name} must be callable; got {type(func).__name__}")
        got = _n_args(func)
        if got is not None and got != want:
            what = ", ".join((["x", "y"] if name == "fun" else ["ya", "yb"]) + (["p"] if k else [])
                             + (["theta"] if n_theta else []))
            raise ValueError(f"{name} takes {got} required argument(s); with "
                             f"{'p' if k else 'no p'} and {'theta' if n_theta else 'no theta'} it is "
                             f"called as {name}({what})")
    ref = _reformulate(fun, bc, a, b, n, k, S, n_theta)
    tau = collocation_matrices(degree, scheme)[0]
    warm_gen = warm.generic if isinstance(warm, BVPResult) else warm
    if warm_gen is not None and not isinstance(warm_gen, GenericResult):
        raise ValueError(f"warm must be an earlier BVPResult; got {type(warm).__name__}")
    if workspace is None and warm_gen is not None:
        workspace = getattr(warm_gen, "workspace", None)
    ws = workspace if workspace is not None else Workspace(ref.bvp, degree, scheme)
    if workspace is not None:
        if not (_same_problem(ws.bvp, ref.bvp) and ws.degree == degree and ws.scheme == scheme):
            raise ValueError("workspace (or warm) was built for another problem, degree or scheme")
        ref.bvp = ws.bvp
    if warm_gen is not None and warm_gen.fun is not None:
        if warm_gen.fun.Z.shape[0] != ref.bvp.n_x:
            raise ValueError("warm is a solution of another problem (its number of states differs)")
        start = warm_gen.fun
        if th0 is None and n_theta:
            th0 = np.asarray(warm_gen.theta, float)
        if k:
            p = np.asarray(warm_gen.p, float)
    else:
        start = _start(ref, x, y, a, b, tau)
    # a warm result goes in whole (solve_generic takes one that met its tolerance at theta_start as
    # solved there); its solution on its mesh is the start either way
    guess = warm_gen if warm_gen is not None and warm_gen.fun is not None else start
    gen = solve_generic(ref.bvp, guess, tol, th if th is not None else np.zeros(0),
                        theta_start=th0, p_guess=(p if p is not None else np.zeros(0)),
                        degree=degree, scheme=scheme, n_intervals=start.N,
                        max_intervals=max_nodes - 1, max_refinements=max_refinements,
                        max_steps=max_steps, min_step=min_step, workspace=ws, verbose=verbose)
    gen.workspace = ws
    status = _FROM_GENERIC[gen.status]
    message = gen.message
    fun_h = gen.fun
    theta_out = np.asarray(gen.theta, float)
    if fun_h is None:                      # nothing solved: return the guess, marked failed
        fun_h = start
        p_out = p
    else:
        p_out = np.asarray(gen.p, float) if k else None
    # tol below the rounding floor: also where the algebraic check stopped the solve (status 5) with
    # a Newton correction J^-1 g that is itself below the floor on a system that is not nearly
    # singular (||J^-1|| <= NEARLY_SINGULAR_NORM): rounding, not ill-conditioning, is what stops it
    if status == 0 or (gen.status == 5 and gen.inverse_jacobian_norm <= NEARLY_SINGULAR_NORM):
        floor = ROUNDOFF_SAFETY * roundoff_floor(gen)
        if tol < floor and (status == 0 or gen.algebraic_error <= floor):
            status = 7
            message = (f"{STATUS_MESSAGES[7]} The rounding floor of this discretisation is about "
                       f"{floor:.2g} (eps * ||J^-1|| with ||J^-1|| ~ {gen.inverse_jacobian_norm:.3g}, "
                       f"times {ROUNDOFF_SAFETY:g}); the estimate {gen.error_estimate:.2g} cannot be "
                       f"trusted below it. Ask for tol >= {floor:.1g}.")
    X = fun_h.node_values()
    xa_, xb_ = X[:, 0], X[:, -1]
    ya, yb = xa_[:n], xb_[:n]
    pp = np.zeros(0) if p_out is None else p_out
    thv = theta_out if n_theta else np.zeros(0)
    bc_res = np.array(ref.bc_fun(ya, yb, pp, thv)).ravel()
    if status == 0 and not float(np.max(np.abs(bc_res), initial=0.0)) <= bc_tol:
        status = 3
        message = (f"{STATUS_MESSAGES[3]} Largest |bc| = {np.max(np.abs(bc_res)):.3g} > bc_tol {bc_tol:g} "
                   f"(condition {int(np.argmax(np.abs(bc_res)))}).")
    if status == 0:
        message = f"{STATUS_MESSAGES[0]} {message}"
    mesh_x = a + (b - a) * fun_h.mesh
    mesh_x[0], mesh_x[-1] = a, b
    sol = _Solution(fun_h, a, b, n)
    y_out = sol(mesh_x)
    yp = np.array(ref.f_fun(mesh_x[None, :], y_out, pp, thv)) if S is None else sol(mesh_x, 1)
    rms = _rms_residuals(ref, fun_h, pp, thv, a, b) if gen.fun is not None else np.full(fun_h.N, np.nan)
    return BVPResult(sol=sol, p=p_out, x=mesh_x, y=y_out, yp=yp, rms_residuals=rms,
                     niter=gen.iterations, status=status, message=message, success=status == 0,
                     error_estimate=gen.error_estimate, theta=theta_out if n_theta else None, generic=gen)
