"""Natural-parameter continuation: one path, one predictor, one step control.

A solve at a hard parameter value theta is reached from an easy one along :class:`Path`
theta(s), s in [0, 1] ([1]_ Ch. 8; Cash, Moore & Wright's automatic continuation for singular
perturbations).  :func:`follow` steps in s: each step is predicted (:func:`tangent_predictor`,
the implicit-function-theorem tangent, or the previous solution itself) and corrected by the
nonlinear solve of :class:`~kinetic_bvp.bvp.newton.Workspace`; the step grows after an easy step
and halves after a failure (the step is rejected), and the path stops below ``min_step``.
Pseudo-arclength continuation through folds, and fold location, are :mod:`kinetic_bvp.bvp.arclength`.

.. [1] U. M. Ascher, R. M. M. Mattheij, R. D. Russell, *Numerical Solution of Boundary Value
       Problems for Ordinary Differential Equations*, SIAM, 1995.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .mesh import MeshFunction, mesh_nodes


class Path:
    """theta(s) from ``theta_from`` (s = 0) to ``theta_to`` (s = 1): linear in every component but
    those in ``geometric`` (a boolean mask; default: every component whose two ends have the same
    sign), which are interpolated geometrically, exp(log a + s (log b - log a))."""

    def __init__(self, theta_from, theta_to, geometric=None):
        self.a = np.atleast_1d(np.asarray(theta_from, float))
        self.b = np.atleast_1d(np.asarray(theta_to, float))
        geo = (self.a * self.b) > 0 if geometric is None else np.asarray(geometric, bool)
        self.geometric = geo & ((self.a * self.b) > 0)
        self.la = np.log(np.abs(self.a[self.geometric]))
        self.lb = np.log(np.abs(self.b[self.geometric]))

    def __call__(self, s: float) -> np.ndarray:
        if s == 0.0 or s == 1.0:              # the ends exactly, not to rounding
            return (self.a if s == 0.0 else self.b).copy()
        th = self.a + s * (self.b - self.a)
        sign = np.sign(self.a[self.geometric])
        th[self.geometric] = sign * np.exp(self.la + s * (self.lb - self.la))
        return th

    @property
    def span(self) -> float:
        """The largest |log(b / a)| of the geometric components (0 without any)."""
        return float(np.max(np.abs(self.lb - self.la))) if self.la.size else 0.0


@dataclass(frozen=True)
class StepControl:
    """Step in s: ``first``; times ``grow`` (at most 1) after a step of at most ``easy_iterations``
    iterations; halved after a failure; the path stops below ``min_step`` or after ``max_steps``.
    ``hold_after_rejection``: the step that follows a rejected one is not grown, even if easy
    (the usual rule of step-size control after a rejection: a step that has just been halved
    and succeeded is not doubled straight back to the size that failed)."""

    first: float = 1.0
    grow: float = 2.0
    easy_iterations: int = 4
    min_step: float = 1.0 / 1024
    max_steps: int = 200
    hold_after_rejection: bool = False


@dataclass
class PathResult:
    """Outcome of :func:`follow`: ``status`` "ok", "step too small", "too many steps" or
    "time limit"; ``state`` the (fun, p, info) at ``reached`` (the end when ok); ``record`` one
    (s, status, iterations) per attempted step; ``failed`` the info of the last failed step."""

    status: str
    reached: float
    state: tuple
    steps: int
    record: list = field(default_factory=list)
    failed: dict | None = None

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def follow(path: Path, state: tuple, step: Callable, control: StepControl = StepControl(),
           after_step: Callable | None = None, deadline: float | None = None) -> PathResult:
    """Continue ``state`` = (fun, p, info), a solution at path(0), to path(1).

    ``step(state, s_from, s_to, ds)`` returns the corrected (fun, p, info) at path(s_to);
    ``after_step(state, s)`` may re-solve an accepted step (a mesh fitted to the new solution)
    and returns the state to go on from.  ``deadline``: a ``time.perf_counter()`` value.
    """
    s, ds, steps, record, failed = 0.0, control.first, 0, [], None
    rejected = False           # the last attempted step was rejected
    while s < 1.0 - 1e-12:
        if steps >= control.max_steps:
            return PathResult("too many steps", s, state, steps, record, failed)
        if deadline is not None and time.perf_counter() > deadline:
            return PathResult("time limit", s, state, steps, record, failed)
        steps += 1
        s_try = min(1.0, s + ds)
        new = step(state, s, s_try, ds)
        info = new[2]
        record.append((s_try, info["status"], info["iterations"]))
        if info["success"]:
            easy = info["iterations"] <= control.easy_iterations
            state, s = (after_step(new, s_try) if after_step is not None else new), s_try
            if easy and not (rejected and control.hold_after_rejection):
                ds = min(1.0, ds * control.grow)
            rejected = False
        else:
            failed, rejected = info, True
            ds *= 0.5
            if ds < control.min_step:
                return PathResult("step too small", s, state, steps, record, failed)
    return PathResult("ok", 1.0, state, steps, record, failed)


def tangent_predictor(ws, fun: MeshFunction, p, theta_from, theta_to):
    """The solution at theta_to to first order from ``fun`` (with unknowns p) at theta_from.

    dw = -(dg/dw)^-1 dg/dtheta (theta_to - theta_from) on fun's mesh (implicit-function
    theorem, :meth:`~kinetic_bvp.bvp.collocation.Collocation.tangent`), scaled as
    :class:`~kinetic_bvp.bvp.newton.Workspace` scales its solves.  Returns (fun, p), or the
    solution itself (zeroth order) if the tangent is not finite.
    """
    col = ws.collocation(fun.N)
    if len(fun.tau) != len(col.tau) or not np.allclose(fun.tau, col.tau):
        vals = fun(mesh_nodes(fun.mesh, col.tau))     # another degree or scheme: resample
        fun = MeshFunction(fun.mesh, col.tau, vals[:, :-1], vals[:, -1])
    vals = fun.node_values()
    xs, ps = col.scales(vals, p, ws.policy.scale_floor)
    w = col.encode(vals, p, xs, ps)
    h = np.diff(fun.mesh)
    P0 = col.parameters(theta_from, h, xs, ps)
    P1 = col.parameters(theta_to, h, xs, ps)
    dw = col.tangent(w, P0, P1 - P0)
    if not np.all(np.isfinite(dw)):
        return fun, np.asarray(p, float)
    f2, p2 = col.decode(w + dw, fun.mesh, xs, ps)
    return MeshFunction(fun.mesh, fun.tau, f2.Z, f2.x_end), p2
