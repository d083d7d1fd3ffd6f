"""Parametric sensitivities of a solved incline case: dH, dU and d(flow rate) w.r.t. the model parameters.

Method: the implicit-function theorem on the collocation system g(w, theta) = 0 of a solved
case (its own mesh, the one :class:`~kinetic_bvp.scenes.incline.solver.InclineSolver` verified):
dw/dtheta = -(dg/dw)^-1 dg/dtheta, with dg/dw the assembled block-banded Jacobian and
dg/dtheta by forward AD, solved by :meth:`~kinetic_bvp.bvp.collocation.Collocation.implicit_solve`
(one sparse LU for the Newton correction J^-1 g and every parameter at once: the same
factorisation the continuation predictor uses).  The correction polishes the root (w - J^-1 g;
its size is reported as ``root_shift``).  H, U and the flow rate are symbolic functions of w
(:func:`depth_integrals`, the quadrature :class:`Solution` uses), so their derivatives follow by
the chain rule.  No finite differences; ``tests/scenes/test_sensitivity.py`` compares with them.

Why not ``nlpsol.factory(..., ['jac:x:p'])`` on the IPOPT form of the same
system: the incline NLP has no objective, so its KKT sensitivities reduce to
exactly this implicit-function theorem on the constraints; but the factory
builds the exact Hessian of the Lagrangian first (8.7 s at 100 intervals on
this machine, more on the 400-800-interval meshes of the shipped cases), and
with CasADi 3.8.2 its evaluation failed ("Evaluation failed" after IPOPT's
Solve_Succeeded) on a converged 25 deg case.  (An earlier version differentiated a second
Newton ``rootfinder`` with sparse QR, built per mesh size; the direct solve needs no new
rootfinder and no QR, whose symbolic analysis is the memory hog at large N.)

Parameters: every entry of the parameter vector (:data:`kinetic_bvp.physics.model.PARAMETER_NAMES`):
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

from ...physics import model as mdl
from ...bvp.collocation import Collocation
from ...bvp.mesh import gauss_legendre, lagrange_basis
from ...physics.constitutive import effective_restitution

#: Integral quantities whose derivatives are reported, as named in summary.json.
QUANTITIES = ("H_over_d", "U_over_sqrt_gd", "flow_rate")
METHOD = ("implicit-function theorem on the collocation system: dw/dtheta = -(dg/dw)^-1 dg/dtheta "
          "with one sparse LU of the block-banded collocation Jacobian (exact derivatives of the "
          "discrete solution, not finite differences)")

_FUNCTIONS: "weakref.WeakKeyDictionary[Collocation, dict]" = weakref.WeakKeyDictionary()


def depth_integrals(col: Collocation, w, h, xs, ps, nu_singular: float, transformed: bool):
    """Symbolic (H, U, flow rate) from a scaled decision vector ``w`` of ``col`` (MX or SX).

    The same quadrature as :meth:`kinetic_bvp.scenes.incline.solution.Solution.integrate_state`: Gauss-Legendre
    with K + 3 points per interval on the collocation polynomial, the states turned
    physical at the quadrature points.  U = (1/H) int u dy = int_0^1 u dt, q = H int_0^1 u nu dt.
    ``h`` (interval lengths), ``xs`` (state scales) and ``ps`` (scale of H) may be numbers or symbols.
    """
    nx, N, K = col.bvp.n_x, col.N, col.K
    xg, wg = gauss_legendre(K + 3)
    basis = ca.DM(lagrange_basis(col.tau, 0.5 * (xg + 1.0)))          # ns x (K+1)
    wq = ca.DM(0.5 * wg).T                                             # 1 x ns
    Z = ca.reshape(w[:N * col.block], nx, N * (K + 1))
    P = w[N * col.block + nx:] * ps
    H = P[0]
    m = nx // 6                  # segments of a stacked problem (exact interfaces), else 1
    ends = [0.0] + [P[k] for k in range(1, m)] + [1.0]
    hcol = ca.vec(h) if not isinstance(h, np.ndarray) else ca.DM(h)

    def at_quadrature(k):
        nodes = ca.reshape(Z[k, :], K + 1, N) * xs[k]                 # (K+1) x N, interval by interval
        return ca.mtimes(basis, nodes)                                 # ns x N

    U = q = 0.0
    for j in range(m):           # the integral over segment j is L_j times its integral over s
        u = at_quadrature(6 * j + 1)
        nu = at_quadrature(6 * j + 2)
        if transformed:
            nu = nu_singular * (1.0 - ca.exp(-nu))
        L = ends[j + 1] - ends[j]
        U = U + L * ca.mtimes(ca.mtimes(wq, u), hcol)
        q = q + L * H * ca.mtimes(ca.mtimes(wq, u * nu), hcol)
    return H, U, q


def velocity_segments(col: Collocation, w, h, xs, ps=None):
    """int of u over each mesh interval in t (1 x N, sums to U): the same quadrature.  For a stacked
    problem (exact interfaces, m segments; ``ps`` the scales of its unknowns) the sum over the
    segments of L_j times the integral of u_j over the interval in s; linear in w on one mesh."""
    nx, N, K = col.bvp.n_x, col.N, col.K
    m = nx // 6
    xg, wg = gauss_legendre(K + 3)
    qw = ca.DM((0.5 * wg) @ lagrange_basis(col.tau, 0.5 * (xg + 1.0))).T    # 1 x (K+1) weights
    Z = ca.reshape(w[:N * col.block], nx, N * (K + 1))
    if m == 1:
        ends = [0.0, 1.0]
    else:
        P = w[N * col.block + nx:] * ps
        ends = [0.0] + [P[k] for k in range(1, m)] + [1.0]
    out = 0.0
    for j in range(m):
        seg = ca.mtimes(qw, ca.reshape(Z[6 * j + 1, :], K + 1, N) * xs[6 * j + 1])
        out = out + (seg if m == 1 else (ends[j + 1] - ends[j]) * seg)
    return out * ca.DM(np.asarray(h, float)).T


def _functions(solver, col: Collocation) -> dict:
    """The (cached) CasADi function of one collocation size: (w0, P) -> the Newton correction
    J^-1 g, the integrals (H, U, q) at the polished root and their theta-Jacobian (module docstring)."""
    if col in _FUNCTIONS:
        return _FUNCTIONS[col]
    t0 = time.perf_counter()
    nt, N, nx = col.bvp.n_theta, col.N, col.bvp.n_x
    w0 = ca.MX.sym("w0", col.n_w)
    P = ca.MX.sym("P", col.n_par)
    h, xs, ps = P[nt:nt + N], P[nt + N:nt + N + nx], P[nt + N + nx:]
    g0 = col.g_fun(w0, P)
    X = col.implicit_solve_expr(w0, P, ca.horzcat(g0, col.theta_jacobian()(w0, P)))
    step, dw = X[:, 0], -X[:, 1:]
    wv = ca.MX.sym("w", col.n_w)
    out = ca.vertcat(*depth_integrals(col, wv, h, xs, ps, solver.options.nu_singular, solver.numerics.transformed))
    integrals = ca.Function("integrals", [wv, P], [out, ca.jacobian(out, wv)])
    w = w0 - step
    vals, dI = integrals(w, P)
    F = ca.Function("incline_sensitivities", [w0, P], [step, vals, ca.mtimes(dI, dw), col.g_fun(w, P)],
                    ["w0", "P"], ["newton_correction", "integrals", "jac_integrals_theta", "g"])
    funs = {"F": F, "build_time": time.perf_counter() - t0}
    _FUNCTIONS[col] = funs
    return funs


def mesh_jacobian(solver, fun, H: float, theta, stacked=None):
    """(values, J, shift) for a solution ``fun`` of the collocation system on its mesh (solver states).

    values = (H, U, q) at the polished root w = w0 - J^-1 g; J = d(values)/d(theta), 3 x 7, by
    the implicit-function theorem (module docstring); shift = max |J^-1 g|, the change of the
    (scaled) root.  ``stacked``: the :class:`~kinetic_bvp.scenes.incline.exact.Stacked` of an exact-interface solution, whose system is
    the stacked problem of its segments (the interfaces move with theta too).  Raises
    ``ValueError`` if ``fun`` is not a root of the system (the shift is not small, or a value is
    not finite).
    """
    if stacked is not None:
        fun, p = stacked.fun, stacked.p
        col = solver.interfaces.workspace(stacked.labels, stacked.pinned).collocation(fun.N)
    else:
        p = np.array([H])
        col = solver.collocation(fun.N)
    funs = _functions(solver, col)
    allv = fun.node_values()
    xs, ps = col.scales(allv, p, solver.workspace.policy.scale_floor)
    if stacked is None:
        ps = np.array([H])
    w0 = col.encode(allv, p, xs, ps)
    P = col.parameters(np.asarray(theta, float), np.diff(fun.mesh), xs, ps)
    try:
        step, vals, J, g = (np.array(v) for v in funs["F"](w0, P))
    except RuntimeError:          # NaN in the Jacobian (csparse asserts on it)
        step = vals = J = g = np.array([np.nan])
    scale = max(1.0, float(np.max(np.abs(w0))))
    shift = float(np.max(np.abs(step))) if np.all(np.isfinite(step)) else math.inf
    if not (np.all(np.isfinite(g)) and np.all(np.isfinite(J)) and shift <= 1e-6 * scale):
        g0 = np.array(col.g_fun(w0, P)).ravel()
        raise ValueError("the root of the collocation system was not recovered at this solution (it is "
                         f"not a root: max residual {np.max(np.abs(g0)):.2e}, Newton correction {shift:.2e})")
    return vals.ravel(), J, shift


def theta_jacobian(sol):
    """(values, J, shift) of :func:`mesh_jacobian` for a converged :class:`Solution`.

    Raises ``ValueError`` if the solution is not converged or its root is not recovered.
    """
    if not sol.converged or sol.fun is None:
        raise ValueError(f"no sensitivities for a case that is not converged ({sol.outcome})")
    if sol.segments is not None and "stacked" not in sol.stats:
        raise ValueError("no sensitivities for an exact-interface solution read back from a file: solve it again")
    return mesh_jacobian(sol.solver, sol.fun, sol.H, sol.theta, sol.stats.get("stacked"))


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
