"""Cold-start initial guesses for the incline BVP by shooting from the free surface.

At the top the conditions (39)-(41) and V(H) = hold-up fix S, Q, T and V
once the top volume fraction nu_top is chosen; u only shifts by a constant
(it does not feed back into the other equations).  Integrating downward in
the partial hold-up V (monotone, since V' = nu > 0) from V = hold-up to
V = 0 gives a trajectory whose base energy balance (38) residual, with the
base velocity set by the slip condition (36), is a function of nu_top alone.
A root of that function is a solution of the BVP.

Shooting is only used to start: the downward problem is unstable (the dense
core is a saddle), so the bracket that contains the root shrinks roughly
exponentially with the hold-up.  The solver therefore shoots at a thin
hold-up and reaches thicker flows by continuation with the collocation NLP.

The integrator is a vectorised classical Runge-Kutta scheme on numpy arrays
(many nu_top candidates at once), so no ODE library is needed at run time.
"""
from __future__ import annotations

import math

import numpy as np

from ...physics import boundary as bc
from ...physics import model as mdl
from ...physics import rheology as rh


def _top_state(nu_top, P, opts):
    th, e, c = P["inclination_rad"], P["restitution"], P["chain_constant"]
    p = bc.top_pressure(1.0, 1.0, 1.0, P["top_pressure"]) + 0.0 * nu_top
    m = mdl.material_functions(nu_top, np.ones_like(nu_top), 0.0 * nu_top, e, c, opts)
    T = p / m.phi
    S = p * math.tan(th)
    Q = bc.top_energy_flux(p, T, th, P["top_flux_coefficient"])
    return np.vstack([S, 0.0 * nu_top, nu_top, Q, T, 0.0 * nu_top])   # last row: depth below top


def shoot_from_top(nu_top, theta, opts: mdl.ModelOptions, n_steps: int, keep_path: bool = False):
    """Integrate downward from the top for each nu_top; returns (residual, base state, path).

    The state carried is (S, u_rel, nu, Q, T, s) with s = H - y the depth below the
    top.  Failed trajectories (nu leaving (0, nu_singular), T <= 0, overflow) give NaN.
    ``path`` (if kept) has shape (n_steps + 1, 6, len(nu_top)) at V = hold-up .. 0.
    """
    P = mdl.unpack_parameters(theta)
    e, psi, V = P["restitution"], P["bumpiness"], P["holdup"]
    nu_top = np.atleast_1d(np.asarray(nu_top, float))

    def fV(x):
        d, _ = mdl.rhs_y(np.vstack([x[:5], np.zeros_like(x[0])]), theta, opts)
        nu = x[2]
        return np.vstack([-d[0] / nu, -d[1] / nu, -d[2] / nu, -d[3] / nu, -d[4] / nu, 1.0 / nu])

    x = _top_state(nu_top, P, opts)
    dV = V / n_steps           # step in the hold-up counted from the top
    alive = np.ones(nu_top.shape, bool)
    path = [x.copy()] if keep_path else None
    with np.errstate(all="ignore"):
        for _ in range(n_steps):
            k1 = fV(x)
            k2 = fV(x + 0.5 * dV * k1)
            k3 = fV(x + 0.5 * dV * k2)
            k4 = fV(x + dV * k3)
            x = x + dV / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            alive &= (np.isfinite(x).all(0) & (x[2] > 0) & (x[2] < opts.nu_singular * (1 - 1e-4))
                      & (x[4] > 1e-6))
            x[:, ~alive] = np.nan
            if keep_path:
                path.append(x.copy())
        S, u, nu, Q, T, s = x
        m = mdl.material_functions(nu, T, S, e, P["chain_constant"], opts)
        f = bc.base_slip_coefficient(m.J, m.F, m.B, psi)
        u_base = np.sqrt(T) * math.sqrt(math.pi / 2.0) * f * S / m.p     # slip condition (36)
        xb = np.vstack([S, u_base, nu, Q, T, 0.0 * nu])
        residual = mdl.base_residuals(xb, theta, opts)[1]              # energy balance (38)
    return residual, x, (np.array(path) if keep_path else None), u_base


def refine_bracket(theta, opts: mdl.ModelOptions, a: float, b: float, n_steps: int, rounds: int = 3) -> float:
    """Midpoint of a sign-change bracket [a, b] of the shooting residual, narrowed ``rounds``
    times on 33-point sub-grids (between live trajectories)."""
    for _ in range(rounds):
        g = np.linspace(a, b, 33)
        rg, _, _, _ = shoot_from_top(g, theta, opts, n_steps)
        ok2, s2 = np.isfinite(rg), np.sign(rg)
        j = np.where(ok2[:-1] & ok2[1:] & (s2[:-1] != s2[1:]))[0]
        if not j.size:
            break
        a, b = g[j[0]], g[j[0] + 1]
    return 0.5 * (a + b)


class ShootingTimeout(Exception):
    """The wall-clock deadline passed while shooting (see :func:`find_top_fraction`)."""


def find_top_fraction(theta, opts: mdl.ModelOptions, n_steps: int = 600, n_grid: int = 160,
                      rounds: int = 6, deadline: float | None = None):
    """nu_top at which the downward trajectory satisfies the base conditions, or None.

    Scans (0.005, nu_singular - 0.005); where no sign change is seen between live
    trajectories, it zooms on the edge of the live range (the separatrix near which
    the roots sit, in a window that narrows with the hold-up).  A round costs about
    n_grid x n_steps model evaluations (seconds for thick flows), so with a ``deadline``
    (``time.perf_counter()`` value) it raises :class:`ShootingTimeout` between rounds once
    the deadline has passed.
    """
    import time
    lo, hi = 0.005, opts.nu_singular - 0.005
    for _ in range(rounds):
        if deadline is not None and time.perf_counter() > deadline:
            raise ShootingTimeout("time limit reached while shooting from the free surface")
        grid = np.linspace(lo, hi, n_grid)
        r, _, _, _ = shoot_from_top(grid, theta, opts, n_steps)
        ok = np.isfinite(r)
        if not ok.any():
            return None
        sgn = np.sign(r)
        idx = np.where(ok[:-1] & ok[1:] & (sgn[:-1] != sgn[1:]))[0]
        if idx.size:
            return refine_bracket(theta, opts, grid[idx[0]], grid[idx[0] + 1], n_steps)
        # zoom on the edges of the live range
        live = np.where(ok)[0]
        edges = []
        dx = grid[1] - grid[0]
        if live[-1] < n_grid - 1:
            edges.append((max(grid[live[-1]] - 8 * dx, grid[0]), grid[live[-1] + 1]))
        if live[0] > 0:
            edges.append((grid[live[0] - 1], min(grid[live[0]] + 8 * dx, grid[-1])))
        if not edges:
            return None
        lo, hi = edges[0]
    return None


def shot_profile(theta, opts: mdl.ModelOptions, nu_top: float, t_nodes: np.ndarray, n_steps: int = 600):
    """(physical node values nx x len(t_nodes), H) of the trajectory shot down from the top with
    volume fraction ``nu_top``, on the nodes t = y/H, or None if the trajectory fails."""
    r, xb, path, u_base = shoot_from_top(np.array([nu_top]), theta, opts, n_steps, keep_path=True)
    if not np.isfinite(r[0]):
        return None
    path = path[:, :, 0]                     # steps x 6, from the top down
    H = path[-1, 5]
    y = H - path[:, 5]
    V = mdl.unpack_parameters(theta)["holdup"] * (1.0 - np.arange(len(y)) / (len(y) - 1))
    u = path[:, 1] - path[-1, 1] + u_base[0]
    order = np.argsort(y)
    cols = [path[:, 0], u, path[:, 2], path[:, 3], path[:, 4], V]
    ynodes = np.asarray(t_nodes, float) * H
    X = np.vstack([np.interp(ynodes, y[order], q[order]) for q in cols])
    return X, H


def shooting_guess(theta, opts: mdl.ModelOptions, t_nodes: np.ndarray, n_steps: int = 600,
                   deadline: float | None = None):
    """(node values nx x len(t_nodes), H) of a shot solution, or None if shooting fails
    (:class:`ShootingTimeout` past the ``deadline``, as in :func:`find_top_fraction`)."""
    nu_top = find_top_fraction(theta, opts, n_steps=n_steps, deadline=deadline)
    if nu_top is None:
        return None
    return shot_profile(theta, opts, nu_top, t_nodes, n_steps)


def dense_core_guess(theta, opts: mdl.ModelOptions, t_nodes: np.ndarray):
    """(physical node values nx x len(t_nodes), H) of a guess built from the dense-core relations.

    The local rheology of the dense core (eq. 26 with S/p = tan theta) gives the
    volume fraction nu_c; the flow depth is H = hold-up / nu_c, the pressure and
    shear stress are hydrostatic, p = cos(theta) (hold-up - V) + p_top and S = p tan theta
    (eqs 29, 31), T = p / phi(nu_c) (eq. 2), u is the integral of S / mu (eq. 30)
    from a slip velocity of T^1/2, and Q = 0 (the energy balance is local, eq. 21).
    It is good where the flow is dense throughout (low inclinations, thick flows);
    elsewhere the solver reaches the case by continuation from such a guess.
    """
    P = mdl.unpack_parameters(theta)
    th, e, c, hold = P["inclination_rad"], P["restitution"], P["chain_constant"], P["holdup"]
    mu = math.tan(th)
    nu_c = float(rh.solid_fraction_core(e, c, mu, nu_singular=opts.nu_singular,
                                        coefficient=opts.torquato_coefficient))
    nu_c = min(max(nu_c, opts.nu_switch + 0.02), opts.nu_singular * (1.0 - 1e-3))
    H = hold / nu_c
    y = np.asarray(t_nodes, float) * H
    nu = np.full_like(y, nu_c)
    V = nu_c * y
    p = math.cos(th) * (hold - V) + bc.top_pressure(1.0, 1.0, 1.0, P["top_pressure"])
    S = mu * p
    m = mdl.material_functions(nu, np.ones_like(nu), S, e, c, opts)
    T = p / m.phi
    m = mdl.material_functions(nu, T, S, e, c, opts)
    du = S / m.mu
    u = np.sqrt(T[0]) + np.concatenate([[0.0], np.cumsum(0.5 * (du[1:] + du[:-1]) * np.diff(y))])
    return np.vstack([S, u, nu, 0.0 * y, T, V]), H
