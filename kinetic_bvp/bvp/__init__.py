"""The generic collocation BVP core: knows no granular flow (issue 13).

:func:`solve_bvp` is the scipy-compatible entry point: the same arguments and result fields as
``scipy.integrate.solve_bvp``, with ``fun`` and ``bc`` written once in numpy ufunc style and
evaluated on CasADi symbols, so the collocation Jacobian is exact and block-banded.  The adaptive
algorithm is :func:`kinetic_bvp.bvp.driver.solve_generic` (error estimate by Richardson extrapolation
on a halved mesh plus the algebraic check, de Boor mesh selection, continuation in ``theta``);
its docstring gives the references.

    from kinetic_bvp.bvp import solve_bvp
    res = solve_bvp(fun, bc, x, y, tol=1e-6)
    res.status, res.message, res.sol(0.5), res.error_estimate
"""
from __future__ import annotations

from .solve import STATUS_MESSAGES, BVPResult, solve_bvp

__all__ = ["solve_bvp", "BVPResult", "STATUS_MESSAGES"]
