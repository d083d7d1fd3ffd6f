"""Classical singularly perturbed test problems with exact solutions (J. R. Cash's BVP test set).

:data:`PROBLEMS` holds five problems of the set (linear and nonlinear, boundary and interior
layers) that measure how good the driver's error estimate is (``tests/bvp/test_stiff.py``,
``scripts/stiff_problems.py``, ``docs/stiff.md``); :data:`BURGERS_SHOCK` is a negative control
that must be reported as ill-conditioned (status 5).  Each :class:`StiffProblem` is written
once: as a :class:`~kinetic_bvp.bvp.problem.BVP` on t in [0, 1] (:attr:`StiffProblem.bvp`) and in
scipy's form (:meth:`StiffProblem.scipy_form`), and :meth:`StiffProblem.solve` runs it through
:func:`kinetic_bvp.bvp.solve_bvp`.

References: J. R. Cash, "BVP test problems" (bvpT1..bvpT33),
https://archimede.uniba.it/~bvpsolvers/testsetbvpsolvers/ ; J. G. L. Laforgue, R. E. O'Malley,
"Shock layer movement for Burgers' equation", SIAM J. Appl. Math. 55 (1995) 332-347.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from .error import scaled_error
from .mesh import MeshFunction
from .problem import BVP
from .result import GenericResult

_erf = np.vectorize(math.erf, otypes=[float])


def _sech2(u):
    """sech(u)^2 without overflow."""
    e = np.exp(-2.0 * np.abs(u))
    return 4.0 * e / (1.0 + e) ** 2


def _logcosh(u, lib=np):
    """log(cosh(u)) without overflow: |u| + log1p(exp(-2|u|)) - log 2."""
    a = lib.fabs(u) if lib is ca else np.abs(u)
    return a + lib.log1p(lib.exp(-2.0 * a)) - math.log(2.0)


@dataclass
class StiffProblem:
    """A singularly perturbed second-order BVP y'' = F(x, y, y', eps) on [a, b] with an exact solution.

    As a first-order BVP on t in [0, 1] (x = a + (b - a) t) the states are (y, y')
    and, for a non-autonomous F, x itself (appended because :class:`~kinetic_bvp.bvp.problem.BVP`'s f
    has no independent variable; x' = b - a, x(0) = a, which collocation
    reproduces exactly).  theta = [eps].
    """

    name: str
    cash: str                      # problem number in Cash's test set
    kind: str                      # e.g. "linear, boundary layer"
    equation: str
    a: float
    b: float
    F: Callable                    # (x, y, z, eps) -> y'' (CasADi expressions)
    bc: Callable                   # eps -> (y(a), y(b))
    exact_fn: Callable             # (x, eps) -> (y, y') numpy
    layer: str                     # where and how wide
    uses_x: bool = True
    eps_start: float = 0.1
    _bvp: BVP | None = field(default=None, repr=False)

    @property
    def bvp(self) -> BVP:
        if self._bvp is None:
            self._bvp = self._make()
        return self._bvp

    def _make(self) -> BVP:
        a, L, F, bc = self.a, self.b - self.a, self.F, self.bc

        def f(X, p, th):
            x = X[2] if self.uses_x else None
            out = [L * X[1], L * F(x, X[0], X[1], th[0])]
            return out + [L] if self.uses_x else out

        def bc_a(X, p, th):
            out = [X[0] - bc(th[0])[0]]
            return out + [X[2] - a] if self.uses_x else out

        def bc_b(X, p, th):
            return [X[0] - bc(th[0])[1]]
        names = ("y", "dy/dx", "x") if self.uses_x else ("y", "dy/dx")
        return BVP(n_x=3 if self.uses_x else 2, n_p=0, n_theta=1, f=f, bc_a=bc_a, bc_b=bc_b,
                   x_names=names, eq_names=tuple(n + "'" for n in names), name=self.name)

    def x_of(self, t):
        return self.a + (self.b - self.a) * np.asarray(t, float)

    def exact(self, t, eps):
        """Exact states at t in [0, 1]: (n_x, M)."""
        x = self.x_of(t)
        y, z = self.exact_fn(x, eps)
        rows = [np.broadcast_to(y, x.shape), np.broadcast_to(z, x.shape)]
        return np.vstack(rows + [x] if self.uses_x else rows)

    def guess(self, t, eps=None):
        """The straight line between the boundary values at eps (default eps_start)."""
        eps = self.eps_start if eps is None else eps
        ya, yb = (float(v) for v in self.bc(eps))
        x = self.x_of(t)
        rows = [ya + (yb - ya) * (x - self.a) / (self.b - self.a),
                np.full_like(x, (yb - ya) / (self.b - self.a))]
        return np.vstack(rows + [x] if self.uses_x else rows)

    def scipy_form(self):
        """``fun(x, y, theta)`` and ``bc(ya, yb, theta)`` of the problem for
        :func:`kinetic_bvp.bvp.solve_bvp` (theta = [eps]), written once for numpy and CasADi."""
        F, bc = self.F, self.bc

        def fun(x, y, theta):
            return np.array([[y[1, 0]], [F(x[0] if self.uses_x else None, y[0, 0], y[1, 0], theta[0])]],
                            dtype=object)

        def bcs(ya, yb, theta):
            ga, gb = bc(theta[0])
            return np.array([ya[0] - ga, yb[0] - gb], dtype=object)
        return fun, bcs

    def solve(self, eps, tol=1e-6, guess=None, n_intervals=32, max_intervals=20000, **kw) -> GenericResult:
        """Solve at eps through :func:`kinetic_bvp.bvp.solve_bvp`, by continuation from
        ``eps_start`` on ``n_intervals`` (or from a previous result, ``guess``); returns the
        driver's result (``GenericResult``: the fields the tests of the estimate read).

        The states solve_bvp builds are those of :attr:`bvp` (y, y', and x when F uses x), on
        the same t in [0, 1], so this is the same collocation system as ``solve_generic(self.bvp, ...)``.
        """
        from .solve import solve_bvp
        fun, bcs = self.scipy_form()
        x = self.x_of(np.linspace(0.0, 1.0, n_intervals + 1))
        if guess is None:
            eps0 = max(self.eps_start, eps)
            kw.setdefault("theta_start", [eps0])
            y = self.guess((x - self.a) / (self.b - self.a), eps0)[:2]
        else:
            y = np.zeros((2, x.size))
            kw["warm"] = guess
        res = solve_bvp(fun, bcs, x, y, tol=tol, max_nodes=max_intervals + 1, theta=[eps], **kw)
        return res.generic

    def true_error(self, res: GenericResult, n_sample: int = 9, fun: MeshFunction | None = None) -> float:
        """max_j |y_h,j - y_j| / (1 + |y_j|) at the sample points of the mesh (the estimate's measure)."""
        fun = res.fun if fun is None else fun
        eps = float(res.theta[0])
        return float(scaled_error(fun, lambda t: self.exact(t, eps), n_sample).max())


def _t2_exact(x, eps):
    d = -np.expm1(-1.0 / eps)
    ex = np.exp((x - 1.0) / eps)
    return (1.0 - ex) / d, -ex / (eps * d)


def _t6_exact(x, eps):
    r = math.sqrt(2.0 * eps)
    E1 = math.erf(1.0 / r)
    return (np.cos(np.pi * x) + _erf(x / r) / E1,
            -np.pi * np.sin(np.pi * x) + math.sqrt(2.0 / (math.pi * eps)) * np.exp(-x ** 2 / (2 * eps)) / E1)


def _t9_exact(x, eps):
    return 1.0 / (eps + x ** 2), -2.0 * x / (eps + x ** 2) ** 2


X0_T20 = 0.745


def _t20_exact(x, eps):
    u = (x - X0_T20) / eps
    return 1.0 + eps * _logcosh(u), np.tanh(u)


def _t21_exact(x, eps):
    y = np.exp(-x / math.sqrt(eps))
    return y, -y / math.sqrt(eps)


PROBLEMS: dict[str, StiffProblem] = {p.name: p for p in [
    StiffProblem(
        "T2_boundary_layer", "bvpT2", "linear, boundary layer",
        "eps y'' = y',  y(0) = 1, y(1) = 0", 0.0, 1.0,
        F=lambda x, y, z, eps: z / eps, bc=lambda eps: (1.0, 0.0), exact_fn=_t2_exact,
        layer="at x = 1, width eps", uses_x=False),
    StiffProblem(
        "T6_turning_point", "bvpT6", "linear, interior layer (turning point)",
        "eps y'' + x y' = -eps pi^2 cos(pi x) - pi x sin(pi x),  y(-1) = -2, y(1) = 0", -1.0, 1.0,
        F=lambda x, y, z, eps: (-x * z - eps * math.pi ** 2 * ca.cos(math.pi * x)
                                - math.pi * x * ca.sin(math.pi * x)) / eps,
        bc=lambda eps: (-2.0, 0.0), exact_fn=_t6_exact,
        layer="at x = 0, width sqrt(eps): y = cos(pi x) + erf(x/sqrt(2 eps))/erf(1/sqrt(2 eps))"),
    StiffProblem(
        "T9_interior_peak", "bvpT9", "linear, interior peak layer",
        "(eps + x^2) y'' + 4 x y' + 2 y = 0,  y(-1) = y(1) = 1/(1 + eps)", -1.0, 1.0,
        F=lambda x, y, z, eps: -(4.0 * x * z + 2.0 * y) / (eps + x ** 2),
        bc=lambda eps: (1.0 / (1.0 + eps), 1.0 / (1.0 + eps)), exact_fn=_t9_exact,
        layer="at x = 0, width sqrt(eps), height 1/eps: y = 1/(eps + x^2)"),
    StiffProblem(
        "T20_corner_layer", "bvpT20", "nonlinear, interior (corner/shock) layer",
        "eps y'' + (y')^2 = 1,  y(0) = 1 + eps ln cosh(-0.745/eps), y(1) = 1 + eps ln cosh(0.255/eps)",
        0.0, 1.0,
        F=lambda x, y, z, eps: (1.0 - z ** 2) / eps,
        bc=lambda eps: (1.0 + eps * _logcosh(-X0_T20 / eps, ca if isinstance(eps, (ca.SX, ca.MX)) else np),
                        1.0 + eps * _logcosh((1.0 - X0_T20) / eps, ca if isinstance(eps, (ca.SX, ca.MX)) else np)),
        exact_fn=_t20_exact,
        layer="at x = 0.745, width eps: y' = tanh((x - 0.745)/eps), a viscous shock of y'",
        uses_x=False),
    StiffProblem(
        "T21_nonlinear_boundary_layer", "bvpT21", "nonlinear, boundary layer",
        "eps y'' = y + y^2 - exp(-2 x/sqrt(eps)),  y(0) = 1, y(1) = exp(-1/sqrt(eps))", 0.0, 1.0,
        F=lambda x, y, z, eps: (y + y ** 2 - ca.exp(-2.0 * x / ca.sqrt(eps))) / eps,
        bc=lambda eps: (1.0, (ca.exp(-1.0 / ca.sqrt(eps)) if isinstance(eps, (ca.SX, ca.MX))
                              else math.exp(-1.0 / math.sqrt(eps)))),
        exact_fn=_t21_exact,
        layer="at x = 0, width sqrt(eps): y = exp(-x/sqrt(eps))"),
]}


def _burgers_exact(x, eps):
    u = x / (2.0 * eps)
    return -np.tanh(u), -_sech2(u) / (2.0 * eps)


def _tanh(v):
    return ca.tanh(v) if isinstance(v, (ca.SX, ca.MX)) else math.tanh(v)


#: A negative control: the steady viscous Burgers shock.  Its position is fixed by the boundary
#: values only through terms of size exp(-1/(2 eps)) (the translation mode y' is exponentially
#: small at both ends), so the collocation Jacobian is nearly singular already at eps ~ 0.05
#: ("supersensitive", Laforgue & O'Malley, SIAM J. Appl. Math. 55 (1995) 332-347).  The driver
#: must say so (status 5, or a failed solve) instead of returning a shifted shock as converged.
BURGERS_SHOCK = StiffProblem(
    "Burgers_shock", "-", "nonlinear, interior shock (supersensitive)",
    "eps y'' = y y',  y(-1) = tanh(1/(2 eps)) = -y(1)", -1.0, 1.0,
    F=lambda x, y, z, eps: y * z / eps,
    bc=lambda eps: (_tanh(1.0 / (2.0 * eps)), -_tanh(1.0 / (2.0 * eps))),
    exact_fn=_burgers_exact,
    layer="at x = 0, width eps: y = -tanh(x/(2 eps))", uses_x=False)


# ---------------------------------------------------------------------------
# A piecewise-smooth problem with an exact solution (kinetic_bvp.bvp.piecewise)
# ---------------------------------------------------------------------------
class SwitchedOscillator:
    """y'' = y where y < 1, y'' = -y where y > 1, y(0) = 0, y(1) = ``yb``: A sinh x up to the switch
    at xi (A sinh xi = 1), then cos(x - xi) + A cosh(xi) sin(x - xi); A and xi from the two
    conditions (Newton to 1e-15).  Smooth on each side, y'' jumps at xi.  As
    :func:`~kinetic_bvp.bvp.piecewise.solve_piecewise_bvp` takes it: :attr:`funs`, :meth:`switch`,
    :meth:`bc`, and a start :meth:`guess`."""

    def __init__(self, yb: float = 1.3):
        self.yb = yb
        A, xi = 1.5, 0.6
        for _ in range(50):
            F = np.array([A * math.sinh(xi) - 1.0, math.cos(1 - xi) + A * math.cosh(xi) * math.sin(1 - xi) - yb])
            J = np.array([[math.sinh(xi), A * math.cosh(xi)],
                          [math.cosh(xi) * math.sin(1 - xi),
                           math.sin(1 - xi) + A * math.sinh(xi) * math.sin(1 - xi)
                           - A * math.cosh(xi) * math.cos(1 - xi)]])
            A, xi = np.array([A, xi]) - np.linalg.solve(J, F)
        self.A, self.xi = float(A), float(xi)
        self.funs = (lambda x, y: [y[1], y[0]], lambda x, y: [y[1], -y[0]])

    @staticmethod
    def switch(y, p=None):
        return y[0] - 1.0

    def bc(self, ya, yb):
        return [ya[0], yb[0] - self.yb]

    def exact(self, x):
        x = np.asarray(x, float)
        A, xi = self.A, self.xi
        y1 = np.where(x < xi, A * np.sinh(x), np.cos(x - xi) + A * np.cosh(xi) * np.sin(x - xi))
        y2 = np.where(x < xi, A * np.cosh(x), -np.sin(x - xi) + A * np.cosh(xi) * np.cos(x - xi))
        return np.vstack([y1, y2])

    def uniform_mesh_error(self, res, N: int):
        """(largest error at the mesh nodes, in physical x, and the interface) when the stacked
        problem of a :func:`~kinetic_bvp.bvp.piecewise.solve_piecewise_bvp` result ``res`` with two
        segments is solved again on a uniform mesh of N intervals (no adaptation: for observed orders)."""
        gen = res.stacked.generic
        f, p, info = gen.workspace.solve_on_mesh(gen.theta, np.linspace(0, 1, N + 1), gen.fun, gen.p)
        if not info["success"]:
            raise RuntimeError(f"the stacked problem on {N} uniform intervals was not solved: {info['status']}")
        xi = float(p[-1])
        s = np.linspace(0, 1, N + 1)
        Y = f(s)[:4]
        err = max(np.abs(Y[:2] - self.exact(xi * s)).max(), np.abs(Y[2:4] - self.exact(xi + (1 - xi) * s)).max())
        return float(err), xi

    def guess(self, slope=None, n: int = 11):
        """The straight line y = slope x (default: through the boundary values) on n points."""
        slope = self.yb if slope is None else slope
        x = np.linspace(0, 1, n)
        return x, np.vstack([slope * x, slope * np.ones_like(x)])
