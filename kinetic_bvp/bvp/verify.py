"""Verification independent of the collocation: classical RK4 from each mesh node to the next.

A collocation solution that solved its equations can still be wrong between the nodes (a layer the
mesh under-resolves, a wrong branch of a switch).  :func:`reintegration_mismatch` integrates the ODE
itself from every interval's start across the interval by classical Runge-Kutta (order 4, with
``substeps`` steps: independent of the collocation scheme and of its degree) and compares the end
with the next node value, relative to the state's scale.  All intervals in one call of a CasADi
function (:func:`rk4_step_function`), mapped over the mesh.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .mesh import MeshFunction
from .problem import BVP


def rk4_step_function(bvp: BVP, substeps: int) -> ca.Function:
    """CasADi function (x0: n_x x N, h: 1 x N, p, theta) -> x after ``substeps`` classical RK4 steps
    of length h/substeps on each interval."""
    x0 = ca.SX.sym("x0", bvp.n_x)
    h = ca.SX.sym("h")
    p = ca.SX.sym("p", bvp.n_p)
    th = ca.SX.sym("theta", bvp.n_theta)
    dt = h / substeps
    x = x0
    for _ in range(substeps):
        k1 = bvp.rhs(x, p, th)
        k2 = bvp.rhs(x + 0.5 * dt * k1, p, th)
        k3 = bvp.rhs(x + 0.5 * dt * k2, p, th)
        k4 = bvp.rhs(x + dt * k3, p, th)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("rk4_interval", [x0, h, p, th], [x])


def reintegration_mismatch(fun: MeshFunction, step: ca.Function, p, theta, scale_floor: float,
                           scale=None) -> float:
    """max over states and intervals of |RK4(x_i) - x_{i+1}| / max(max |x_j|, scale_floor); inf if
    the integration leaves the finite numbers.  ``step`` is :func:`rk4_step_function`'s; ``scale``
    (one per state) replaces the scale of fun's own nodes (a segment checked with the whole's)."""
    K1 = fun.K + 1
    X0 = fun.Z[:, ::K1]                                 # interval starts
    X1 = np.hstack([fun.Z[:, K1::K1], fun.x_end[:, None]])
    with np.errstate(all="ignore"):
        x = np.array(step(X0, np.diff(fun.mesh)[None, :], np.atleast_1d(np.asarray(p, float)), theta))
    if scale is None:
        scale = np.maximum(np.max(np.abs(fun.node_values()), axis=1), scale_floor)
    return float(np.nanmax(np.abs(x - X1) / scale[:, None])) if np.all(np.isfinite(x)) else math.inf
