"""Results: of the generic driver (:class:`GenericResult`) and of ``solve_bvp`` (:class:`BVPResult`)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .mesh import MeshFunction

STATUS_MESSAGES = {
    0: "The algorithm converged to the desired accuracy.",
    1: "The maximum number of mesh nodes is exceeded.",
    2: "The collocation system was not solved (Newton, then IPOPT, failed).",
    3: "The boundary conditions are not satisfied to bc_tol.",
    4: "The maximum number of mesh refinements is spent before the tolerance is met.",
    5: "The collocation system is too ill-conditioned for the tolerance.",
    6: "The continuation in theta stopped before the target.",
    7: "The tolerance is below the accuracy that rounding errors allow for this problem.",
}

#: Statuses of :func:`~kinetic_bvp.bvp.driver.solve_generic` (its docstring says what each means);
#: :data:`STATUS_MESSAGES` are those of :func:`~kinetic_bvp.bvp.solve_bvp`, scipy's codes first.
DRIVER_MESSAGES = {
    0: "The estimated error is at or below the tolerance.",
    1: "The maximum number of mesh intervals is reached before the tolerance is met.",
    2: "The collocation system was not solved.",
    3: "The continuation in theta stopped before the target.",
    4: "The maximum number of mesh refinements is spent before the tolerance is met.",
    5: "The collocation system is too ill-conditioned for the tolerance.",
}


@dataclass
class GenericResult:
    """Outcome of :func:`~kinetic_bvp.bvp.driver.solve_generic`.

    ``fun`` is the returned collocation solution on t in [0, 1] (``None`` only
    if nothing was ever solved), ``p`` its unknown parameters, ``theta`` the
    parameters it solves (the target unless the continuation stopped).
    ``error_estimate`` is the estimated error of ``fun`` in the measure of the
    driver's docstring (NaN when not estimated): ``discretization_error`` (the
    extrapolated halved-mesh difference; ``interval_error`` per interval) plus
    ``algebraic_error`` (the next Newton correction), with
    ``inverse_jacobian_norm`` an estimate of ||J^-1||_inf (scaled variables).
    ``fine``/``p_fine`` are the halved-mesh solution, ``defect`` the largest
    relative residual |x_h' - f| / (1 + |f|) between collocation points (for
    comparison only), ``history`` one dict per collocation solve.
    """

    status: int
    message: str
    fun: MeshFunction | None
    p: np.ndarray
    theta: np.ndarray
    tol: float
    error_estimate: float = math.nan
    discretization_error: float = math.nan
    algebraic_error: float = math.nan
    inverse_jacobian_norm: float = math.nan
    interval_error: np.ndarray | None = None
    fine: MeshFunction | None = None
    p_fine: np.ndarray | None = None
    defect: float = math.nan
    continuation_steps: int = 0
    refinements: int = 0
    history: list = field(default_factory=list)
    wall_time_s: float = 0.0

    @property
    def success(self) -> bool:
        return self.status == 0

    @property
    def n_intervals(self) -> int:
        return self.fun.N if self.fun is not None else 0

    @property
    def iterations(self) -> int:
        """Newton (and IPOPT) iterations of all the solves."""
        return int(sum(max(h["iterations"], 0) for h in self.history))


@dataclass
class BVPResult:
    """Outcome of :func:`solve_bvp`; the fields scipy's ``solve_bvp`` result has, plus our own.

    ``sol(x, nu=0)``: the solution (``nu=1``: its x-derivative) at ``x``, shape (n, len(x)), or
    (n,) at a scalar.  ``x``: the final mesh nodes; ``y``, ``yp``: the solution and f there.
    ``rms_residuals``: per mesh interval, the rms of the relative residual
    |y_h' - f(x, y_h)| / (1 + |f|) sampled between the collocation points (scipy's measure; for
    information, ``tol`` bounds ``error_estimate``).  ``niter``: Newton (and IPOPT) iterations of
    all solves.  ``error_estimate``: estimated error of ``y`` in the measure ``tol`` bounds (NaN when
    not estimated).  ``theta``: the parameters solved for (the target unless the continuation
    stopped).  ``generic``: the driver's full result (history, parts of the estimate).
    """

    sol: object
    p: np.ndarray | None
    x: np.ndarray
    y: np.ndarray
    yp: np.ndarray
    rms_residuals: np.ndarray
    niter: int
    status: int
    message: str
    success: bool
    error_estimate: float = math.nan
    theta: np.ndarray | None = None
    generic: GenericResult | None = field(default=None, repr=False)

    def __getitem__(self, key):          # scipy's result is an OptimizeResult (a dict) too
        return getattr(self, key)


class _Solution:
    """Callable solution on [a, b]: the collocation polynomial of the state y (not the helpers)."""

    def __init__(self, fun: MeshFunction, a: float, b: float, n: int):
        self.fun, self.a, self.b, self.n = fun, a, b, n

    def __call__(self, x, nu: int = 0):
        if nu not in (0, 1):
            raise ValueError(f"nu = {nu!r}: only the solution (0) and its derivative (1) are available")
        xa = np.asarray(x, float)
        t = (np.atleast_1d(xa) - self.a) / (self.b - self.a)
        v = self.fun(t, derivative=bool(nu))[: self.n]
        if nu:
            v = v / (self.b - self.a)
        return v[:, 0] if xa.ndim == 0 else v
