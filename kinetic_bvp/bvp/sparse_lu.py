"""The sparse LU of a collocation Jacobian: one factorisation shared by Newton's iterations, the
continuation predictor, the error-oriented acceptance test and the algebraic error check.

SuperLU (scipy) in the natural order: the unknowns are already ordered interval by interval, so
the Jacobian is block-banded with a border of parameter columns, and partial pivoting keeps the
fill inside the band (38,858 nonzeros in the factors of the incline's 2,407-unknown Jacobian of
15,619; a fill-reducing column order makes it no sparser and the factorisation 3x slower).  The
factors stay with the :class:`~kinetic_bvp.bvp.collocation.Collocation` that made them, so the
predictor at a solution reuses the LU that Newton's last iterate left, and one process keeps one
LU per mesh size, not one in a CasADi rootfinder and another in the predictor's solve (issue 16:
peak memory at 10,000 intervals).

Without scipy (it is a declared dependency, but a stripped environment may lack it) the callers fall
back to CasADi's csparse (:func:`available`).
"""
from __future__ import annotations

import numpy as np

__all__ = ["available", "factorise"]


def available() -> bool:
    """Whether scipy's sparse LU can be imported."""
    try:
        import scipy.sparse.linalg  # noqa: F401
    except ImportError:
        return False
    return True


def factorise(A):
    """SuperLU of the square scipy sparse matrix A in its own (natural) order, or None where A is
    exactly singular to SuperLU or has a non-finite entry."""
    from scipy.sparse.linalg import splu
    A = A.tocsc()
    if not np.all(np.isfinite(A.data)):
        return None
    try:
        return splu(A, permc_spec="NATURAL")
    except RuntimeError:               # "Factor is exactly singular"
        return None
