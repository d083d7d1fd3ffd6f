"""Baseline: the incline BVP solved by :func:`scipy.integrate.solve_bvp` (issue 4).

The problem handed to scipy is the one the collocation solver solves, built
from the same pieces, evaluated on numpy arrays:

* the same coordinate t = y/H on [0, 1], with the depth H as solve_bvp's one
  unknown parameter ``p``;
* the same solver states: with ``transformed`` (default) (S, u, chi, Q, ln T, V)
  with nu = 0.60 (1 - exp(-chi)) (:func:`kinetic_bvp.scenes.incline.problem.to_physical`),
  otherwise the physical (S, u, nu, Q, T, V) -- solve_bvp has no bounds, so
  nothing keeps nu below 0.60 or T positive there;
* the same right-hand side, H times :func:`kinetic_bvp.physics.model.rhs_y` through
  :func:`kinetic_bvp.scenes.incline.problem.solver_derivative`, and the same boundary residuals,
  :func:`kinetic_bvp.physics.model.base_residuals` at t = 0 and
  :func:`kinetic_bvp.physics.model.top_residuals` at t = 1 (3 + 4 = 6 states + 1 parameter).

Jacobians are what scipy computes by default (forward differences,
``jacobian="fd"``); ``jacobian="casadi"`` hands it exact Jacobians of the same
functions from CasADi (:func:`kinetic_bvp.scenes.incline.problem.make_bvp`), as a variant.

solve_bvp's ``tol`` bounds the relative residual of its cubic C1 collocation
solution, the RMS over each interval of |S'(t) - f| / (1 + |f|) (Kierzenka &
Shampine's measure), which the collocation solver's ``defect_tol`` imitates
(as a maximum at test points, in scaled variables); ``bc_tol`` defaults to
``tol`` as in scipy.  solve_bvp never removes nodes, so a warm start on a fine
mesh costs at least one Newton solve on that mesh whatever the tolerance.

API::

    res = scipy_solve(theta, ModelOptions(), start=solution, tol=1e-6)
    res.H, res.U, res.status, res.message, res.niter, res.n_nodes, res.wall_time_s
    prof = profiles_on_grid(res, t=np.linspace(0, 1, 201))   # U, nu, u, T, ... on a grid
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.integrate import solve_bvp

from ..physics import boundary as bnd
from ..scenes.incline import problem as inc
from ..physics import model as mdl
from ..bvp.mesh import MeshFunction

#: solve_bvp's status codes, and the two this module adds.
STATUS_MESSAGES = {
    0: "converged",
    1: "maximum number of mesh nodes exceeded",
    2: "singular Jacobian in the Newton iteration",
    3: "boundary conditions not satisfied to bc_tol",
    4: "converged to a non-physical or non-finite solution",
    -1: "exception raised inside solve_bvp",
}

#: Gauss-Legendre points per interval for the depth average (exact for the cubic).
_GAUSS_POINTS = 4


@dataclass
class BaselineResult:
    """Outcome of one :func:`scipy_solve` call.

    ``H`` (depth / d), ``U`` (depth-averaged velocity, the quadrature of the cubic
    interpolant of u, as :class:`~kinetic_bvp.scenes.incline.solution.Solution` integrates its
    collocation polynomial), ``status`` (solve_bvp's code 0-3, 4 when scipy
    reports success on a non-finite or non-physical solution, -1 for an exception),
    ``success``, ``message``, ``niter`` (Newton-mesh iterations), ``n_nodes``
    (final mesh nodes), ``wall_time_s`` (of the solve_bvp call only),
    ``sol`` (callable t -> solver states, nx x len(t); None if solve_bvp raised),
    ``x``, ``y`` (final mesh and solver states there), ``max_rms_residual``.
    """

    theta: np.ndarray
    options: mdl.ModelOptions
    transformed: bool
    tol: float
    jacobian: str
    H: float = math.nan
    U: float = math.nan
    status: int = -1
    success: bool = False
    message: str = ""
    niter: int = 0
    n_nodes: int = 0
    wall_time_s: float = math.nan
    sol: object = None
    x: np.ndarray | None = None
    y: np.ndarray | None = None
    max_rms_residual: float = math.nan
    extra: dict = field(default_factory=dict)

    def physical(self, t):
        """Physical states (S, u, nu, Q, T, V) at t in [0, 1] (clipped), nx x len(t)."""
        t = np.clip(np.atleast_1d(np.asarray(t, float)), 0.0, 1.0)
        return inc.to_physical(self.sol(t), self.options, self.transformed)

    def summary(self) -> dict:
        keys = ("H", "U", "status", "success", "message", "niter", "n_nodes", "wall_time_s",
                "max_rms_residual", "tol", "jacobian", "transformed")
        return {k: getattr(self, k) for k in keys}


# ----------------------------------------------------------------------------
def numpy_problem(theta, options: mdl.ModelOptions, transformed: bool = True):
    """(fun, bc) for solve_bvp: fun(t, Y, p) = H dY/dy (solver states), bc(ya, yb, p) (7 residuals)."""
    theta = np.asarray(theta, float)

    def fun(t, Y, p):
        Xp = inc.to_physical(Y, options, transformed)
        dx, _ = mdl.rhs_y(Xp, theta, options)
        dx = inc.solver_derivative(Xp, dx, options, transformed)
        return p[0] * np.array([np.broadcast_to(np.asarray(v, float), Xp[0].shape) for v in dx])

    def bc(ya, yb, p):
        ra = mdl.base_residuals(inc.to_physical(ya, options, transformed), theta, options)
        rb = mdl.top_residuals(inc.to_physical(yb, options, transformed), theta, options)
        return np.array([float(v) for v in list(ra) + list(rb)])

    return fun, bc


_JACOBIANS: dict = {}


def casadi_jacobians(theta, options: mdl.ModelOptions, transformed: bool = True):
    """(fun_jac, bc_jac) for solve_bvp from exact CasADi derivatives of the same model.

    The symbolic functions are built once per (options, transformed) and cached
    (build time in ``casadi_jacobians.build_time``).
    """
    key = (options, bool(transformed))
    if key not in _JACOBIANS:
        t0 = time.perf_counter()
        bvp = inc.make_bvp(options, transformed)
        x = ca.SX.sym("x", bvp.n_x)
        xb = ca.SX.sym("xb", bvp.n_x)
        p = ca.SX.sym("p", bvp.n_p)
        th = ca.SX.sym("theta", bvp.n_theta)
        f = bvp.rhs(x, p, th)
        ga, gb = bvp.bca(x, p, th), bvp.bcb(xb, p, th)
        # the Jacobian is stored transposed and flattened column-major, so that
        # reshape(n, n, m) in numpy's row-major order gives df_i/dx_j at [i, j, :]
        fj = ca.Function("fun_jac", [x, p, th],
                         [ca.reshape(ca.jacobian(f, x).T, -1, 1), ca.jacobian(f, p)])
        bj = ca.Function("bc_jac", [x, xb, p, th], [ca.jacobian(ga, x), ca.jacobian(gb, xb)])
        _JACOBIANS[key] = (fj, bj, bvp.n_x, bvp.n_a, time.perf_counter() - t0)
    fj, bj, nx, na, build = _JACOBIANS[key]
    casadi_jacobians.build_time = build
    theta = np.asarray(theta, float)

    def fun_jac(t, Y, p):
        J, Jp = fj(Y, p, theta)
        m = Y.shape[1]
        return np.asarray(J).reshape(nx, nx, m), np.asarray(Jp).reshape(nx, 1, m)

    def bc_jac(ya, yb, p):
        Ja, Jb = bj(ya, yb, p, theta)
        nb = nx + 1 - na
        dya = np.vstack([np.asarray(Ja), np.zeros((nb, nx))])
        dyb = np.vstack([np.zeros((na, nx)), np.asarray(Jb)])
        return dya, dyb, np.zeros((nx + 1, 1))

    return fun_jac, bc_jac


casadi_jacobians.build_time = 0.0


# ----------------------------------------------------------------------------
def start_nodes(start, options: mdl.ModelOptions | None = None, transformed: bool = True, nodes=None,
                start_transformed: bool | None = None):
    """(x, y, H) node arrays for solve_bvp from a starting solution, in the requested states.

    ``start`` is a :class:`~kinetic_bvp.scenes.incline.solution.Solution` (its states are in its
    solver's transformation), a :class:`BaselineResult`, a pair
    ``(MeshFunction, H)`` or a triple of node arrays ``(x, y, H)``; for the last
    two the states are (S, u, chi, Q, ln T, V), the collocation solver's default,
    unless ``start_transformed`` is False (physical states).  The states are
    converted to those ``transformed`` asks for.  A mesh function is evaluated on its mesh
    nodes, or on ``nodes`` (abscissae in [0, 1]) if given; node arrays are
    interpolated linearly onto ``nodes`` if given.
    """
    options = options or getattr(start, "options", None) or mdl.ModelOptions()
    src_tr = True if start_transformed is None else bool(start_transformed)
    fun = None
    if hasattr(start, "fun") and start.fun is None:
        raise ValueError(f"the starting solution has no solution to start from: {getattr(start, 'message', '')}")
    if hasattr(start, "fun") and hasattr(start, "H") and isinstance(start.fun, MeshFunction):
        fun, H = start.fun, float(start.H)
        solver = getattr(start, "solver", None)
        if solver is not None:
            src_tr = bool(solver.numerics.transformed)
    elif isinstance(start, BaselineResult):
        if start.x is None:
            raise ValueError("the starting BaselineResult has no solution (solve_bvp raised)")
        x, y, H, src_tr = np.asarray(start.x), np.asarray(start.y), float(start.H), start.transformed
    elif isinstance(start, (tuple, list)) and len(start) == 2 and isinstance(start[0], MeshFunction):
        fun, H = start[0], float(start[1])
    elif isinstance(start, (tuple, list)) and len(start) == 3:
        x, y, H = np.asarray(start[0], float), np.asarray(start[1], float), float(start[2])
    else:
        raise TypeError("start must be a Solution, a BaselineResult, (MeshFunction, H) or (x, y, H)")
    if fun is not None:
        x = np.asarray(fun.mesh if nodes is None else nodes, float)
        y = fun(x)
    elif nodes is not None:
        xn = np.asarray(nodes, float)
        y = np.vstack([np.interp(xn, x, row) for row in y])
        x = xn
    if src_tr != transformed:
        y = inc.to_solver(inc.to_physical(y, options, src_tr), options, transformed)
    return x, np.asarray(y, float), H


def hydrostatic_guess(theta, options: mdl.ModelOptions | None = None, n_nodes: int = 41,
                      nu0: float = 0.58, u_base: float = 1.0):
    """A simple cold start (x, y, H) in transformed solver states, for :func:`scipy_solve`.

    Uniform volume fraction ``nu0``, the hydrostatic pressure p = p_top + V cos(theta) (1 - t)
    with T = p / (p/T)(nu0) from the model's own material functions, the Coulomb shear
    stress S = p tan(theta), Q = 0, V = hold-up t, H = hold-up / nu0, and u rising
    linearly from ``u_base`` to 2 ``u_base``.  No boundary condition is met; it is
    the kind of guess a user of solve_bvp would write down.
    """
    options = options or mdl.ModelOptions()
    P = mdl.unpack_parameters(np.asarray(theta, float))
    th, V = P["inclination_rad"], P["holdup"]
    t = np.linspace(0.0, 1.0, n_nodes)
    p = bnd.top_pressure(1.0, 1.0, 1.0, P["top_pressure"]) + V * math.cos(th) * (1.0 - t)
    S = p * math.tan(th)
    nu = np.full(n_nodes, float(nu0))
    m = mdl.material_functions(nu, np.ones(n_nodes), S, P["restitution"], P["chain_constant"], options)
    X = np.vstack([S, u_base * (1.0 + t), nu, 0.0 * t, p / np.asarray(m.phi), V * t])
    return t, inc.to_solver(X, options, True), V / nu0


def _depth_average_u(sol, x):
    """int_0^1 u dt by Gauss quadrature on each mesh interval (exact for solve_bvp's cubic)."""
    xg, wg = np.polynomial.legendre.leggauss(_GAUSS_POINTS)
    h = np.diff(x)
    t = (x[:-1, None] + 0.5 * h[:, None] * (xg[None, :] + 1.0)).ravel()
    u = sol(t)[1].reshape(len(h), len(xg))            # u is state 1 in both state sets
    return float(np.sum(0.5 * h[:, None] * wg[None, :] * u))


def scipy_solve(theta, options: mdl.ModelOptions | None, start, tol: float = 1e-6,
                max_nodes: int = 20000, transformed: bool = True, *, bc_tol: float | None = None,
                jacobian: str = "fd", nodes=None, start_transformed: bool | None = None,
                verbose: int = 0) -> BaselineResult:
    """Solve the incline BVP with :func:`scipy.integrate.solve_bvp` from ``start``.

    ``theta``: parameter vector (:func:`kinetic_bvp.scenes.incline.problem.theta_vector`);
    ``options``: :class:`~kinetic_bvp.physics.model.ModelOptions` (None: those of ``start`` if it is a
    solution, else the defaults; scipy has no exact interfaces, so give a smoothed model);
    ``start``, ``nodes``, ``start_transformed``: see :func:`start_nodes`;
    ``tol``, ``bc_tol``, ``max_nodes``, ``verbose``: solve_bvp's;
    ``transformed``: solver states (S, u, chi, Q, ln T, V) or physical ones;
    ``jacobian``: "fd" (scipy's own finite differences, the baseline) or
    "casadi" (exact, from CasADi).  Never raises on a solver failure: the
    result's ``status``/``message`` say why (see :data:`STATUS_MESSAGES`).
    """
    options = options or getattr(start, "options", None) or mdl.ModelOptions()
    theta = np.asarray(theta, float)
    if jacobian not in ("fd", "casadi"):
        raise ValueError(f"jacobian must be 'fd' or 'casadi', not {jacobian!r}")
    res = BaselineResult(theta=theta, options=options, transformed=bool(transformed), tol=float(tol),
                         jacobian=jacobian)
    x0, y0, H0 = start_nodes(start, options, transformed, nodes, start_transformed)
    fun, bc = numpy_problem(theta, options, transformed)
    kw = {}
    if jacobian == "casadi":
        kw["fun_jac"], kw["bc_jac"] = casadi_jacobians(theta, options, transformed)
        res.extra["jacobian_build_time_s"] = casadi_jacobians.build_time
    t0 = time.perf_counter()
    try:
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out = solve_bvp(fun, bc, x0, y0, p=[H0], tol=tol, bc_tol=bc_tol, max_nodes=max_nodes,
                            verbose=verbose, **kw)
    except Exception as exc:  # noqa: BLE001 - a failed solve is reported, not raised
        res.wall_time_s = time.perf_counter() - t0
        res.status = -1
        res.message = f"{STATUS_MESSAGES[-1]}: {type(exc).__name__}: {exc}"
        return res
    res.wall_time_s = time.perf_counter() - t0
    res.status, res.message = int(out.status), str(out.message)
    res.niter, res.n_nodes = int(out.niter), len(out.x)
    res.sol, res.x, res.y = out.sol, out.x, out.y
    res.H = float(out.p[0])
    res.max_rms_residual = float(np.max(out.rms_residuals)) if len(out.rms_residuals) else math.nan
    with np.errstate(all="ignore"):
        res.U = _depth_average_u(out.sol, out.x)
        Xp = inc.to_physical(out.y, options, transformed)
    finite = bool(np.all(np.isfinite(out.y)) and math.isfinite(res.H) and math.isfinite(res.U))
    physical = finite and bool(np.all(Xp[2] > 0) and np.all(Xp[2] < options.nu_singular)
                               and np.all(Xp[4] > 0) and res.H > 0)
    res.success = bool(out.success) and physical
    if out.success and not physical:
        res.status = 4
        res.message = (f"{STATUS_MESSAGES[4]} (solve_bvp: {out.message}): "
                       + ("NaN or inf in the solution" if not finite else
                          "nu outside (0, 0.60), T <= 0 or H <= 0 at some node"))
    return res


# ----------------------------------------------------------------------------
def profiles_on_grid(result, t=None, y=None) -> dict:
    """H, U and the physical profiles on a common grid, for error measures.

    ``result`` is a :class:`BaselineResult` or a :class:`~kinetic_bvp.scenes.incline.solution.Solution`.
    The grid is ``t`` (= y/H in [0, 1]) or ``y`` (in diameters, measured from the
    base with the result's own H; points above the surface are clipped to it);
    default 201 equispaced t.  Returns a dict with ``H``, ``U``, ``t``,
    ``y_over_d`` and the physical states ``S``, ``u``, ``nu``, ``Q``, ``T``, ``V``.
    """
    H, U = float(result.H), float(result.U)
    if t is None:
        t = np.linspace(0.0, 1.0, 201) if y is None else np.asarray(y, float) / H
    t = np.clip(np.atleast_1d(np.asarray(t, float)), 0.0, 1.0)
    if isinstance(result, BaselineResult):
        if result.sol is None:
            raise ValueError(f"no solution to evaluate: {result.message}")
        X = result.physical(t)
    else:
        solver = result.solver
        X = inc.to_physical(result.fun(t), solver.options, solver.numerics.transformed)
    out = {"H": H, "U": U, "t": t, "y_over_d": t * H}
    out.update({name: X[i] for i, name in enumerate(mdl.STATE_NAMES)})
    return out
