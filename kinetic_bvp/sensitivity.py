"""Parametric sensitivities of a solved incline case: dH, dU and d(flow rate) w.r.t. the model parameters.

Method: the implicit-function theorem on the collocation system, through CasADi.
The collocation system g(w, theta) = 0 of a solved case (its own mesh, the one
:class:`~kinetic_bvp.solver.InclineSolver` verified) is handed to CasADi's
Newton ``rootfinder``; the root w(theta) is then a differentiable CasADi
expression, whose forward derivative is CasADi's parametric sensitivity
dw/dtheta = -(dg/dw)^-1 dg/dtheta (one sparse QR of the collocation Jacobian
built by AD, one solve per parameter).  H, U and the flow rate are symbolic
functions of w (:func:`depth_integrals`, the quadrature :class:`Solution` uses),
so their derivatives follow by the chain rule inside CasADi.  No finite
differences; ``tests/test_sensitivity.py`` compares with them.

Why not ``nlpsol.factory(..., ['jac:x:p'])`` on the IPOPT form of the same
system: the incline NLP has no objective, so its KKT sensitivities reduce to
exactly this implicit-function theorem on the constraints; but the factory
builds the exact Hessian of the Lagrangian first (8.7 s at 100 intervals on
this machine, more on the 400-800-interval meshes of the shipped cases), and
with CasADi 3.8.2 its evaluation failed ("Evaluation failed" after IPOPT's
Solve_Succeeded) on a converged 25 deg case.  The rootfinder route costs
0.1-0.5 s per case (build and evaluation), cheap enough for every
``kinetic-bvp run``.

Parameters: every entry of the parameter vector (:data:`kinetic_bvp.model.PARAMETER_NAMES`):
the effective restitution e, the chain constant c, the bumpiness psi (per
radian), the inclination (reported per degree), the hold-up, the top pressure
of (39) and the coefficient of (41).  When a case gives the true normal
restitution and the tangential restitution beta_0, e is eq. (14)'s
``constitutive.effective_restitution(e_n, beta_0)``, and the derivatives with
respect to e_n and beta_0 follow through CasADi's derivative of that formula.
"""
from __future__ import annotations

import math
import time
import weakref

import casadi as ca
import numpy as np

from . import model as mdl
from .bvp.collocation import Collocation
from .bvp.mesh import lagrange_basis
from .constitutive import effective_restitution

#: Integral quantities whose derivatives are reported, as named in summary.json.
QUANTITIES = ("H_over_d", "U_over_sqrt_gd", "flow_rate")
METHOD = ("implicit-function theorem on the collocation system via CasADi's Newton rootfinder "
          "(forward sensitivities of the root w.r.t. the parameters; exact derivatives of the "
          "discrete solution, not finite differences)")

_FUNCTIONS: "weakref.WeakKeyDictionary[Collocation, dict]" = weakref.WeakKeyDictionary()


def depth_integrals(col: Collocation, w, h, xs, ps, nu_singular: float, transformed: bool):
    """Symbolic (H, U, flow rate) from a scaled decision vector ``w`` of ``col`` (MX or SX).

    The same quadrature as :meth:`kinetic_bvp.solution.Solution.integrate_state`: Gauss-Legendre
    with K + 3 points per interval on the collocation polynomial, the states turned
    physical at the quadrature points.  U = (1/H) int u dy = int_0^1 u dt, q = H int_0^1 u nu dt.
    ``h`` (interval lengths), ``xs`` (state scales) and ``ps`` (scale of H) may be numbers or symbols.
    """
    nx, N, K = col.bvp.n_x, col.N, col.K
    xg, wg = np.polynomial.legendre.leggauss(K + 3)
    basis = ca.DM(lagrange_basis(col.tau, 0.5 * (xg + 1.0)))          # ns x (K+1)
    wq = ca.DM(0.5 * wg).T                                             # 1 x ns
    Z = ca.reshape(w[:N * col.block], nx, N * (K + 1))
    H = w[N * col.block + nx] * ps[0]

    def at_quadrature(k):
        nodes = ca.reshape(Z[k, :], K + 1, N) * xs[k]                 # (K+1) x N, interval by interval
        return ca.mtimes(basis, nodes)                                 # ns x N

    u = at_quadrature(1)
    nu = at_quadrature(2)
    if transformed:
        nu = nu_singular * (1.0 - ca.exp(-nu))
    hcol = ca.vec(h) if not isinstance(h, np.ndarray) else ca.DM(h)
    U = ca.mtimes(ca.mtimes(wq, u), hcol)
    q = H * ca.mtimes(ca.mtimes(wq, u * nu), hcol)
    return H, U, q


def velocity_segments(col: Collocation, w, h, xs):
    """int of u over each mesh interval in t (1 x N, sums to U): the same quadrature, linear in w."""
    nx, N, K = col.bvp.n_x, col.N, col.K
    xg, wg = np.polynomial.legendre.leggauss(K + 3)
    qw = (0.5 * wg) @ lagrange_basis(col.tau, 0.5 * (xg + 1.0))         # K+1 weights
    Z = ca.reshape(w[:N * col.block], nx, N * (K + 1))
    nodes = ca.reshape(Z[1, :], K + 1, N) * xs[1]
    return ca.mtimes(ca.DM(qw).T, nodes) * ca.DM(np.asarray(h, float)).T


def _functions(solver, col: Collocation) -> dict:
    """The (cached) CasADi functions of one collocation size: root + integrals + their theta-Jacobian."""
    if col in _FUNCTIONS:
        return _FUNCTIONS[col]
    t0 = time.perf_counter()
    ropts = {"abstol": max(solver.numerics.ipopt_tol, 1e-12), "max_iter": 20, "error_on_fail": False}
    if hasattr(col, "jac_g_fun"):       # the assembled block-banded Jacobian, sparse QR
        ropts.update({"jacobian_function": col.jac_g_fun(), "linear_solver": "qr"})
    rf = ca.rootfinder("sens_root", "newton", col.g_fun, ropts)
    nx, N = col.bvp.n_x, col.N
    w0 = ca.MX.sym("w0", col.n_w)
    th = ca.MX.sym("theta", col.bvp.n_theta)
    h = ca.MX.sym("h", N)
    xs = ca.MX.sym("xs", nx)
    ps = ca.MX.sym("ps", col.bvp.n_p)
    w = rf(w0, ca.vertcat(th, h, xs, ps))
    H, U, q = depth_integrals(col, w, h, xs, ps, solver.options.nu_singular, solver.numerics.transformed)
    out = ca.vertcat(H, U, q)
    F = ca.Function("incline_sensitivities", [w0, th, h, xs, ps], [w, out, ca.jacobian(out, th)],
                    ["w0", "theta", "h", "xs", "ps"], ["w", "integrals", "jac_integrals_theta"])
    funs = {"F": F, "root": rf, "build_time": time.perf_counter() - t0}
    _FUNCTIONS[col] = funs
    return funs


def mesh_jacobian(solver, fun, H: float, theta):
    """(values, J, shift) for a solution ``fun`` of the collocation system on its mesh (solver states).

    values = (H, U, q); J = d(values)/d(theta), 3 x 7, by CasADi's implicit-function-theorem
    sensitivities of the Newton root; shift = max change of the (scaled) root in the re-solve.
    Raises ``ValueError`` if the root is not recovered (``fun`` does not solve the system).
    """
    col = solver.collocation(fun.N)
    funs = _functions(solver, col)
    allv = fun.node_values()
    xs, _ = col.scales(allv, [H], solver.workspace.policy.scale_floor)
    ps = np.array([H])
    h = np.diff(fun.mesh)
    theta = np.asarray(theta, float)
    w0 = col.encode(allv, [H], xs, ps)
    w, vals, J = funs["F"](w0, theta, h, xs, ps)
    w = np.array(w).ravel()
    vals = np.array(vals).ravel()
    g = np.array(col.g_fun(w, col.parameters(theta, h, xs, ps))).ravel()
    scale = max(1.0, float(np.max(np.abs(w0))))
    if not (np.all(np.isfinite(g)) and np.all(np.isfinite(np.array(J)))
            and np.max(np.abs(w - w0)) <= 1e-6 * scale):
        raise ValueError("the Newton root of the collocation system was not recovered at the solution "
                         f"(max residual {np.max(np.abs(g)):.2e}, shift {np.max(np.abs(w - w0)):.2e})")
    return vals, np.array(J), float(np.max(np.abs(w - w0)))


def theta_jacobian(sol):
    """(values, J, shift) of :func:`mesh_jacobian` for a converged :class:`Solution`.

    Raises ``ValueError`` if the solution is not converged or its root is not recovered.
    """
    if not sol.converged or sol.fun is None:
        raise ValueError(f"no sensitivities for a case that is not converged ({sol.outcome})")
    return mesh_jacobian(sol.solver, sol.fun, sol.H, sol.theta)


def sensitivities(sol, case: dict | None = None) -> dict:
    """The ``sensitivities`` block of summary.json for a solved case (see the module docstring).

    ``derivatives[Y][X]`` = dY/dX for Y in :data:`QUANTITIES`; X over the parameter names of the
    case file (``inclination_deg`` per degree, ``bumpiness`` per radian).  With ``case`` giving
    ``normal_restitution`` and ``tangential_restitution``, their derivatives through eq. (14)
    are added; otherwise those entries are ``None`` (the case gives the effective e directly).
    """
    t0 = time.perf_counter()
    try:
        vals, J, moved = theta_jacobian(sol)
    except (ValueError, RuntimeError) as err:
        return {"available": False, "message": str(err)}
    names = list(mdl.PARAMETER_NAMES)
    rows = {}
    case = case or {}
    has_true = "normal_restitution" in case and "tangential_restitution" in case
    de = None
    if has_true:
        en, b0 = ca.SX.sym("en"), ca.SX.sym("b0")
        eff = effective_restitution(en, b0)
        dfun = ca.Function("de", [en, b0], [ca.jacobian(eff, ca.vertcat(en, b0))])
        de = np.array(dfun(case["normal_restitution"], case["tangential_restitution"])).ravel()
    for qi, qname in enumerate(QUANTITIES):
        d = {}
        for k, pname in enumerate(names):
            v = float(J[qi, k])
            if pname == "inclination_rad":
                d["inclination_deg"] = v * math.pi / 180.0
            else:
                d[pname] = v
        ie = names.index("restitution")
        d["normal_restitution"] = float(J[qi, ie] * de[0]) if has_true else None
        d["tangential_restitution"] = float(J[qi, ie] * de[1]) if has_true else None
        rows[qname] = d
    return {
        "available": True,
        "method": METHOD,
        "values": dict(zip(QUANTITIES, map(float, vals))),
        "derivatives": rows,
        "units": {"inclination_deg": "per degree", "bumpiness": "per radian",
                  "restitution": "effective restitution of eq. (14)",
                  "normal_restitution": "through eq. (14), beta_0 fixed" if has_true else
                  "not available: the case gives the effective restitution directly; give "
                  "normal_restitution and tangential_restitution for d/d(e_n) and d/d(beta_0)",
                  "tangential_restitution": "beta_0, through eq. (14), e_n fixed" if has_true else
                  "not available (see normal_restitution)"},
        "mesh_intervals": int(sol.fun.N),
        "root_shift": float(moved),
        "wall_time_s": time.perf_counter() - t0,
    }
