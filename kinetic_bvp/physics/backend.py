"""Array back end: one set of math functions for CasADi symbols and numpy arrays.

Every physics formula in :mod:`kinetic_bvp` is written once, in terms of the
functions below, so that the same code builds a CasADi ``SX``/``MX`` expression
(for the collocation NLP) and evaluates on ``numpy`` arrays (for plots, the scipy
baseline and tests).  The rule is simple: if any argument is a CasADi object the
CasADi function is used, otherwise the numpy one.

We do not call numpy ufuncs on CasADi objects: CasADi 3.8 changed that behaviour
(casadi issue #2959) and we pin the behaviour ourselves here instead.

CasADi is not imported here: an argument can only be a CasADi object if some other module
imported CasADi first, so a numpy-only user (the heap theory, the CLI's help) never loads it.
"""
from __future__ import annotations

import sys

import numpy as np


def is_symbolic(*args) -> bool:
    """True if any argument is a CasADi SX, MX or DM object."""
    ca = sys.modules.get("casadi")
    return ca is not None and any(isinstance(a, (ca.SX, ca.MX, ca.DM)) for a in args)


def _pick(np_fun, ca_name):
    def f(*args):
        return getattr(sys.modules["casadi"], ca_name)(*args) if is_symbolic(*args) else np_fun(*args)
    f.__name__ = np_fun.__name__
    f.__doc__ = f"``{np_fun.__name__}`` for numpy arrays and CasADi symbols alike."
    return f


sqrt = _pick(np.sqrt, "sqrt")
exp = _pick(np.exp, "exp")
log = _pick(np.log, "log")
log1p = _pick(np.log1p, "log1p")
tanh = _pick(np.tanh, "tanh")
cos = _pick(np.cos, "cos")
sin = _pick(np.sin, "sin")
tan = _pick(np.tan, "tan")
fabs = _pick(np.abs, "fabs")
fmax = _pick(np.maximum, "fmax")
fmin = _pick(np.minimum, "fmin")


def where(cond, a, b):
    """``cond ? a : b`` elementwise (``casadi.if_else`` or ``numpy.where``)."""
    if is_symbolic(cond, a, b):
        return sys.modules["casadi"].if_else(cond, a, b)
    return np.where(cond, a, b)


def smooth_step(x, width):
    """Smooth Heaviside 0.5 (1 + tanh(x / width)); a sharp step if width == 0.

    ``width`` is a plain float (a structural option, fixed when a model is built).
    """
    if width == 0:
        return where(x >= 0, 1.0 + 0.0 * x, 0.0 * x)
    return 0.5 * (1.0 + tanh(x / width))


def smooth_step_derivative(x, width):
    """d/dx of :func:`smooth_step` (zero almost everywhere for a sharp step)."""
    if width == 0:
        return 0.0 * x
    t = tanh(x / width)
    return 0.5 * (1.0 - t * t) / width


def softplus(x, width):
    """Smooth max(0, x): width * log(1 + exp(x / width)); exactly max(0, x) if width == 0.

    Written in the overflow-free form max(x, 0) + w log1p(exp(-|x| / w)).
    """
    if width == 0:
        return fmax(x, 0.0)
    return fmax(x, 0.0) + width * log1p(exp(-fabs(x) / width))
