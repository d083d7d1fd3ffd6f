"""Numeric calls of CasADi functions on numpy arrays without DM conversions.

A CasADi :class:`~casadi.Function` called from Python converts every input to a ``DM`` and every
output back through Python lists (``DM.nonzeros()``, ``DM.full()`` go element by element): at the
incline's stacked problems of 2,414 unknowns that costs more than the compiled evaluation itself
(the Jacobian with its residual and theta-derivative: 3.3 ms a call as numpy arrays, against
0.6 ms through the buffers below).  :class:`BufferedCall` evaluates through the function's
zero-copy buffers (``Function.buffer()``: inputs and outputs bound once to numpy arrays as
memoryviews), and returns dense outputs as numpy arrays and sparse ones as scipy CSC matrices
(their structure computed once).  Errors raise ``RuntimeError`` as a plain call does (csparse on
a NaN, say).  Not re-entrant: one instance per function and thread (the solvers here are
single-threaded; parallel runs use processes).  Not for functions with a linear solve inside: a
buffer checks out a memory of its own, and with it the solver's factors (the predictor's solve
through a buffer: 90 MB more at 10,000 intervals).
"""
from __future__ import annotations

import weakref

import numpy as np

__all__ = ["BufferedCall", "buffered", "as_csc"]


class BufferedCall:
    """``f(*args)`` for the CasADi function ``f`` (dense inputs) through its buffers.  Returns the
    list of outputs: dense ones as numpy arrays (an n x 1 output as a 1-D array: a caller that
    expects a matrix with possibly one column reshapes it), sparse ones as
    ``scipy.sparse.csc_matrix`` (fresh copies, structure included: the buffers are reused by the
    next call)."""

    def __init__(self, f):
        import casadi as ca
        self.name = f.name()        # not f itself: the cache (buffered) is keyed weakly on it
        for i in range(f.n_in()):
            if not f.sparsity_in(i).is_dense():
                raise ValueError(f"BufferedCall needs dense inputs; input {i} of {f.name()!r} is sparse")
        self.buf, self._eval = f.buffer()
        self.args = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self.res = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self.args):
            self.buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self.buf.set_res(i, memoryview(r))
        self.layout = []
        for i in range(f.n_out()):
            sp: ca.Sparsity = f.sparsity_out(i)
            shape = (sp.size1(), sp.size2())
            if sp.is_dense():
                self.layout.append((shape, None))
            else:
                colind, row = sp.get_ccs()
                self.layout.append((shape, (np.asarray(row, np.int32), np.asarray(colind, np.int32))))

    def raw(self, *args) -> list:
        """Evaluate and return the output buffers themselves (each output's nonzeros, column-major):
        no copies, overwritten by the next call."""
        for a, x in zip(self.args, args):
            a[:] = np.asarray(x, float).ravel(order="F")
        self._eval()
        if self.buf.ret():
            raise RuntimeError(f"evaluation of CasADi function {self.name!r} failed (status {self.buf.ret()})")
        return self.res

    def __call__(self, *args):
        import scipy.sparse as sps
        self.raw(*args)
        out = []
        for r, (shape, ccs) in zip(self.res, self.layout):
            if ccs is None:
                out.append(r.copy() if shape[1] == 1 else r.reshape(shape, order="F").copy())
            else:
                out.append(sps.csc_matrix((r.copy(), ccs[0].copy(), ccs[1].copy()), shape=shape))
        return out


_CALLS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def buffered(f) -> BufferedCall:
    """The (cached) :class:`BufferedCall` of ``f``, kept while ``f`` is alive."""
    call = _CALLS.get(f)
    if call is None:
        call = _CALLS[f] = BufferedCall(f)
    return call


def as_csc(x, shape):
    """An output of :class:`BufferedCall` that is a matrix as a scipy CSC matrix of ``shape`` (a dense
    output comes back as a numpy array, 1-D when it has one column)."""
    import scipy.sparse as sps
    if sps.issparse(x):
        return x
    return sps.csc_matrix(np.asarray(x, float).reshape(shape, order="F"))
