"""Verification independent of the collocation: classical RK4 from each mesh node to the next.

A collocation solution that solved its equations can still be wrong between the nodes (a layer the
mesh under-resolves, a wrong branch of a switch).  :func:`reintegration_mismatch` integrates the ODE
itself from every interval's start across the interval by classical Runge-Kutta (order 4, with
``substeps`` steps: independent of the collocation scheme and of its degree) and compares the end
with the next node value, relative to the state's scale.  All intervals in one call of a CasADi
function (:class:`RK4Steps`: the compiled one-step kernel repeated and mapped over the mesh).
"""
from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from .mesh import MeshFunction
from .problem import BVP


class RK4Steps:
    """(x0: n_x x N, h: 1 x N, p, theta) -> x after ``substeps`` classical RK4 steps of length
    h/substeps on each interval: the problem's one-step kernel (compiled when it can be,
    :meth:`~kinetic_bvp.bvp.problem.BVP.rk4_kernel`) applied ``substeps`` times and mapped over
    the N intervals, one CasADi call for the whole mesh."""

    def __init__(self, bvp: BVP, substeps: int):
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        self.bvp, self.substeps = bvp, int(substeps)
        self.kernel = bvp.rk4_kernel()
        self._maps: dict = {}

    def __call__(self, x0, h, p, theta):
        x0 = np.asarray(x0, float)
        h = np.asarray(h, float).reshape(1, -1)
        n = x0.shape[1]
        f = self.kernel.function()
        key = (n, id(f))
        if key not in self._maps:
            self._maps = {k: v for k, v in self._maps.items() if k[1] == id(f)}
            xs, dts = ca.MX.sym("x0", f.size_in(0)), ca.MX.sym("dt")
            ps, ths = ca.MX.sym("p", f.size_in(2)), ca.MX.sym("theta", f.size_in(3))
            x1 = xs
            for _ in range(self.substeps):
                x1 = f(x1, dts, ps, ths)
            self._maps[key] = ca.Function("rk4_steps", [xs, dts, ps, ths], [x1]).map(n)
        t0 = time.perf_counter()
        out = self._maps[key](x0, h / self.substeps, p, theta)
        if not self.kernel.compiled:
            self.bvp.kernels.spent(time.perf_counter() - t0)
        return out


def rk4_step_function(bvp: BVP, substeps: int) -> RK4Steps:
    """The :class:`RK4Steps` of ``bvp`` with ``substeps`` steps per interval."""
    return RK4Steps(bvp, substeps)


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
