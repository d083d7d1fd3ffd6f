"""The incline with the branch switch at nu = nu_switch as an exact interface (issue 14; not yet
the default, and not yet wired into InclineSolver).

:func:`exact_interface_solution` gives the generic core's piecewise solver
(:func:`kinetic_bvp.bvp.piecewise.solve_piecewise_bvp`) the incline's two branches -- the model
with the switch moved out of reach, dense everywhere or collisional everywhere -- and the switch
nu - nu_switch; the base and top conditions use the model with a sharp switch (their states lie
on one side of it).  Two readings of the interface:

* ``piecewise``: all six solver states continuous, so p jumps with p/T (the paper's piecewise ODE);
* ``consistent``: S, u, Q, T and V continuous and p/T too, so nu jumps; the dense side sits at
  nu_switch.

The start is a converged (smoothed) solution of the same case; its sign changes of nu - nu_switch
give the first topology.  ``scripts/incline_exact_switch.py`` compares the result with the
smoothed models at decreasing widths (docs/model.md).
"""
from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import casadi as ca
import numpy as np

from ...bvp.piecewise import piecewise_callable, solve_piecewise_bvp
from ...physics import model as mdl
from ...physics.model import ModelOptions
from .problem import make_bvp


def scipy_form(bvp):
    """``f(x, y, p, theta)`` of a collocation BVP for :func:`~kinetic_bvp.bvp.solve_bvp` (CasADi scalars)."""
    def f(x, y, p, theta):
        X = ca.vertcat(*[y[q, 0] for q in range(bvp.n_x)])
        out = bvp.rhs(X, ca.vertcat(*p), ca.vertcat(*theta))
        return [out[q] for q in range(bvp.n_x)]
    return f


@lru_cache(maxsize=8)
def _branch_models(opts: ModelOptions):
    """(forced options, BVPs) of one model: the collocational (0) and dense (1) branch everywhere
    (the switch moved out of reach, sharp) and the sharp model for the base and top conditions.
    Cached: a study calls this for every case of one model, and each BVP is a symbolic build."""
    forced = {b: replace(opts, branch_width=0.0, branch_blend="piecewise", nu_switch=v)
              for b, v in ((0, 2.0), (1, -1.0))}
    bvps = {b: make_bvp(o) for b, o in forced.items()}
    return forced, bvps, make_bvp(replace(opts, branch_width=0.0, branch_blend="piecewise"))


def _phi(chi, theta, o: ModelOptions):
    """p/T of the branch of ``o`` at the transformed volume fraction chi (numpy or CasADi)."""
    nu = o.nu_singular * (1.0 - np.exp(-chi))
    return mdl.material_functions(nu, 1.0 + 0.0 * nu, 0.0 * nu, float(theta[mdl.P.restitution]),
                                  float(theta[mdl.P.chain_constant]), o).phi


def exact_interface_solution(sol, reading: str = "piecewise", tol: float = 1e-8):
    """The exact-interface solution from the smoothed ``sol`` (its own model options).  ``reading``:
    "piecewise" (all six states continuous) or "consistent" (S, u, Q, T, V continuous, p/T too, so
    nu jumps: the dense side sits at nu_switch)."""
    opts = sol.options
    forced, bvps, sharp = _branch_models(opts)
    nus, nsw = opts.nu_singular, opts.nu_switch
    theta = np.asarray(sol.theta, float)

    def switch(y, p=None):
        return nus * (1.0 - np.exp(-y[2])) - nsw

    def bc(ya, yb, p, th):
        P, TH = ca.vertcat(*p), ca.vertcat(*th)
        a = sharp.bca(ca.vertcat(*ya), P, TH)
        b = sharp.bcb(ca.vertcat(*yb), P, TH)
        return [a[i] for i in range(a.numel())] + [b[i] for i in range(b.numel())]
    jump = None
    if reading == "consistent":
        def dense_left(yl, yr, p, th):           # dense below, collisional above
            cont = [yr[q] - yl[q] for q in (0, 1, 3, 4, 5)]
            return cont + [_phi(yr[2], theta, forced[0]) - _phi(yl[2], theta, forced[1]), switch(yl)]

        def dense_right(yl, yr, p, th):          # collisional below, dense above
            cont = [yr[q] - yl[q] for q in (0, 1, 3, 4, 5)]
            return cont + [_phi(yr[2], theta, forced[1]) - _phi(yl[2], theta, forced[0]), switch(yr)]
        jump = {(1, 0): dense_left, (0, 1): dense_right}
    elif reading != "piecewise":
        raise ValueError(f"reading must be 'piecewise' or 'consistent', not {reading!r}")
    return solve_piecewise_bvp((scipy_form(bvps[0]), scipy_form(bvps[1])), switch, bc, sol.fun.nodes(),
                               sol.fun.node_values(), p=[sol.H], theta=theta, tol=tol, max_nodes=20000, jump=jump)


def depth_average_velocity(r) -> float:
    """U = int_0^1 u dt of an exact-interface result (trapezoids on 40,000 intervals: 1e-10 here)."""
    return _U(r.sol)


def _U(sol) -> float:
    t = np.linspace(0, 1, 40001)
    return float(np.trapezoid(sol(t)[1], t))


def interface_report(r, theta, opts: ModelOptions | None = None) -> list:
    """Per interface of an exact-interface result: its position y/H, and the volume fraction and the
    pressure p = (p/T)(nu) T on either side.  In the piecewise reading p jumps by
    (p/T)_dense(0.49) - (p/T)_dilute(0.49) times T, which the y-momentum balance cannot see; in the
    consistent reading it is continuous.  Each entry: dict(t, nu_left, nu_right, p_left, p_right, p_jump)."""
    opts = opts or ModelOptions()
    forced, _, _ = _branch_models(opts)
    out = []
    for k, t in enumerate(r.interfaces):
        sides = []
        for dt, b in ((-1e-13, r.branches[k]), (1e-13, r.branches[k + 1])):
            y = r.sol([t + dt])[:, 0]
            nu, T = opts.nu_singular * (1.0 - np.exp(-y[2])), np.exp(y[4])
            sides.append((float(nu), float(_phi(np.array([y[2]]), theta, forced[b])[0]) * float(T)))
        (nl, pl), (nr, pr) = sides
        out.append({"t": float(t), "nu_left": nl, "nu_right": nr, "p_left": pl, "p_right": pr, "p_jump": pr - pl})
    return out


def halving_change(r) -> tuple:
    """(relative change of H, of U) when the stacked problem is solved again on its final mesh with
    every interval halved: the discretisation error of H and U, to first order."""
    from ...bvp.mesh import halved
    gen = r.stacked.generic
    f, p, info = gen.workspace.solve_on_mesh(gen.theta, halved(gen.fun.mesh), gen.fun, gen.p)
    if not info["success"]:
        return float("inf"), float("inf")
    H0, H1 = float(r.p[0]), float(p[0])
    m = len(r.branches)
    U1 = _U(piecewise_callable(f, np.concatenate([[0.0], np.asarray(p[1:m], float), [1.0]]), 6))
    U0 = depth_average_velocity(r)
    return abs(H1 - H0) / abs(H0), abs(U1 - U0) / abs(U0)
