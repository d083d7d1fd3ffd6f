"""The problem: a first-order two-point BVP on t in [0, 1] as CasADi functions.

x'(t) = f(x, p, theta) on t in [0, 1], with unknown parameters p, known parameters theta, and
separated boundary conditions bc_a(x(0), p, theta) = 0, bc_b(x(1), p, theta) = 0 (n_x + n_p
conditions).  :func:`kinetic_bvp.bvp.solve_bvp` reformulates a problem on [a, b] with general
boundary conditions into this form.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import casadi as ca


@dataclass
class BVP:
    """A first-order two-point BVP on t in [0, 1] (see module docstring).

    ``f``, ``bc_a`` and ``bc_b`` take CasADi column vectors (x, p, theta) and
    return a list or column of expressions.  Names are used in diagnostics.
    """

    n_x: int
    n_p: int
    n_theta: int
    f: Callable
    bc_a: Callable
    bc_b: Callable
    x_names: Sequence[str] = ()
    p_names: Sequence[str] = ()
    eq_names: Sequence[str] = ()
    bc_a_names: Sequence[str] = ()
    bc_b_names: Sequence[str] = ()
    lbx: Sequence[float] | None = None
    ubx: Sequence[float] | None = None
    lbp: Sequence[float] | None = None
    ubp: Sequence[float] | None = None
    name: str = "bvp"
    _functions: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        self.x_names = list(self.x_names) or [f"x{i}" for i in range(self.n_x)]
        self.p_names = list(self.p_names) or [f"p{i}" for i in range(self.n_p)]
        self.eq_names = list(self.eq_names) or [f"x{i}'" for i in range(self.n_x)]
        x = ca.SX.sym("x", self.n_x)
        p = ca.SX.sym("p", self.n_p)
        th = ca.SX.sym("theta", self.n_theta)
        out = self.f(x, p, th)
        fx = out if isinstance(out, ca.SX) else ca.vertcat(*out)
        ga = ca.vertcat(*self.bc_a(x, p, th))
        gb = ca.vertcat(*self.bc_b(x, p, th))
        if ga.numel() + gb.numel() != self.n_x + self.n_p:
            raise ValueError(f"{self.name}: {ga.numel()} + {gb.numel()} boundary conditions for "
                             f"{self.n_x} states and {self.n_p} unknown parameters")
        self.bc_a_names = list(self.bc_a_names) or [f"bc_a{i}" for i in range(ga.numel())]
        self.bc_b_names = list(self.bc_b_names) or [f"bc_b{i}" for i in range(gb.numel())]
        if (len(self.bc_a_names), len(self.bc_b_names)) != (ga.numel(), gb.numel()):
            raise ValueError(f"{self.name}: {len(self.bc_a_names)} + {len(self.bc_b_names)} names for "
                             f"{ga.numel()} + {gb.numel()} boundary conditions")
        self.n_a = ga.numel()
        self.rhs = ca.Function("rhs", [x, p, th], [fx], ["x", "p", "theta"], ["dxdt"])
        self.bca = ca.Function("bc_a", [x, p, th], [ga])
        self.bcb = ca.Function("bc_b", [x, p, th], [gb])

    @property
    def kernels(self):
        """This problem's :class:`~kinetic_bvp.bvp.compiled.KernelGroup`: the numeric functions that
        compile together (the one-interval functions of each degree and scheme, ``rhs``, the RK4 step)."""
        if "_group" not in self._functions:
            from .compiled import KernelGroup
            self._functions["_group"] = KernelGroup(self.name)
        return self._functions["_group"]

    def rhs_kernel(self):
        """f as a compiled kernel (numeric evaluation on nx x M arrays: defects, checks)."""
        return self.kernels.kernel("rhs", lambda: self.rhs)

    def rk4_kernel(self):
        """One classical RK4 step (x, dt, p, theta) -> x(t + dt) as a compiled kernel."""
        def build():
            x0, dt = ca.SX.sym("x0", self.n_x), ca.SX.sym("dt")
            p, th = ca.SX.sym("p", self.n_p), ca.SX.sym("theta", self.n_theta)
            k1 = self.rhs(x0, p, th)
            k2 = self.rhs(x0 + 0.5 * dt * k1, p, th)
            k3 = self.rhs(x0 + 0.5 * dt * k2, p, th)
            k4 = self.rhs(x0 + dt * k3, p, th)
            return ca.Function("rk4_step", [x0, dt, p, th], [x0 + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)])
        return self.kernels.kernel("rk4_step", build)
