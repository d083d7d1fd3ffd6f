"""The bumpy-base incline scene as a :class:`~kinetic_bvp.bvp.problem.BVP`.

The depth y in [0, H] is mapped to t = y/H in [0, 1]; H is the unknown
parameter.  See :mod:`kinetic_bvp.physics.model` for the equations.
"""
from __future__ import annotations

import math
from functools import lru_cache

import casadi as ca
import numpy as np

from ...physics import backend as bk
from ...physics import model as mdl
from ...bvp.problem import BVP


#: Names of the solver's states when ``transformed`` (see :func:`make_bvp`).
TRANSFORMED_NAMES = ("S", "u", "chi", "Q", "lnT", "V")


def physical_states(x, opts: mdl.ModelOptions, transformed: bool) -> list:
    """[S, u, nu, Q, T, V] from the solver states x (a CasADi column, or numpy rows):
    nu = nu_singular (1 - exp(-chi)) and T = exp(ln T) when ``transformed``."""
    if not transformed:
        return [x[i] for i in range(6)]
    return [x[0], x[1], opts.nu_singular * (1.0 - bk.exp(-x[2])), x[3], bk.exp(x[4]), x[5]]


def to_physical(X, opts: mdl.ModelOptions, transformed: bool):
    """Physical states (S, u, nu, Q, T, V) from solver states (numpy, rows = states)."""
    if not transformed:
        return X
    X = np.array(X, dtype=float, copy=True)
    X[2] = opts.nu_singular * -np.expm1(-X[2])
    X[4] = np.exp(X[4])
    return X


def to_solver(X, opts: mdl.ModelOptions, transformed: bool):
    """Solver states from physical states (inverse of :func:`to_physical`)."""
    if not transformed:
        return X
    X = np.array(X, dtype=float, copy=True)
    X[2] = -np.log1p(-np.minimum(X[2], opts.nu_singular * (1 - 1e-12)) / opts.nu_singular)
    X[4] = np.log(X[4])
    return X


def solver_derivative(xp, dx, opts: mdl.ModelOptions, transformed: bool):
    """y-derivatives of the solver states from the physical state xp and its derivatives dx.

    chi' = nu' / (0.60 - nu) and (ln T)' = T' / T when ``transformed``; symbolic or numpy.
    """
    dx = list(dx)
    if transformed:
        dx[2] = dx[2] / (opts.nu_singular - xp[2])
        dx[4] = dx[4] / xp[4]
    return dx


@lru_cache(maxsize=32)
def make_bvp(opts: mdl.ModelOptions, transformed: bool = True) -> BVP:
    """The incline BVP in t = y/H: x' = H f(x), base conditions at t = 0, top at t = 1.

    With ``transformed`` the solver's states are (S, u, chi, Q, ln T, V) with
    nu = 0.60 (1 - exp(-chi)): the singularity of G at nu = 0.60 moves to
    chi = infinity and T > 0 holds by construction, which keeps Newton steps
    well scaled in the dense core (at 22 deg the core sits at nu = 0.597).
    Otherwise the states are the physical ones and the bounds 0 < nu < 0.60,
    T > 0 are handed to IPOPT.  Cached per (options, transformed): the solvers of one model
    (a case's, its smoothed start's, its segments') share the symbolic build.
    """
    nus = opts.nu_singular

    def phys(x):
        return ca.vertcat(*physical_states(x, opts, transformed)) if transformed else x

    def f(x, p, theta):
        xp = phys(x)
        dx, _ = mdl.rhs_y(xp, theta, opts)
        return [p[0] * v for v in solver_derivative(xp, dx, opts, transformed)]

    if transformed:
        lbx = [-np.inf, -np.inf, 0.0, -np.inf, -np.inf, -np.inf]
        ubx = [np.inf] * 6
    else:
        lbx = [-np.inf, -np.inf, 0.0, -np.inf, 0.0, -np.inf]
        ubx = [np.inf, np.inf, nus, np.inf, np.inf, np.inf]
    return BVP(
        n_x=6, n_p=1, n_theta=len(mdl.PARAMETER_NAMES), f=f,
        bc_a=lambda x, p, th: mdl.base_residuals(phys(x), th, opts),
        bc_b=lambda x, p, th: mdl.top_residuals(phys(x), th, opts),
        x_names=TRANSFORMED_NAMES if transformed else mdl.STATE_NAMES, p_names=("H",),
        eq_names=mdl.EQUATION_NAMES,
        bc_a_names=mdl.BASE_CONDITIONS, bc_b_names=mdl.TOP_CONDITIONS,
        lbx=lbx, ubx=ubx, lbp=[0.05], ubp=[np.inf], name="incline")


def theta_vector(inclination_deg, holdup, restitution, chain_constant, bumpiness,
                 top_pressure=0.037, top_flux_coefficient=1.0):
    """Parameter vector in the order of :data:`kinetic_bvp.physics.model.PARAMETER_NAMES`."""
    return np.array([math.radians(inclination_deg), holdup, restitution, chain_constant,
                     bumpiness, top_pressure, top_flux_coefficient], dtype=float)


def numpy_rhs_y(theta, opts):
    """dx/dy on numpy arrays (nx x M) -> nx x M, for checks and the scipy baseline."""
    def rhs(x):
        dx, _ = mdl.rhs_y(np.asarray(x, float), theta, opts)
        return np.array([np.broadcast_to(v, np.shape(x[0])) for v in dx])
    return rhs
