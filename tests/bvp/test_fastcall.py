"""kinetic_bvp.bvp.fastcall: CasADi functions called through their buffers give the plain call's
outputs bit for bit (dense matrices column-major, sparse ones with their structure), raise as it
does, and refuse sparse inputs."""
import casadi as ca
import numpy as np
import pytest
import scipy.sparse as sps

from kinetic_bvp.bvp.fastcall import BufferedCall, buffered


def _function():
    x, y = ca.MX.sym("x", 4), ca.MX.sym("y", 2)
    A = ca.vertcat(ca.horzcat(x[0], 2 * x[1], 0), ca.horzcat(x[2] * y[0], x[3], y[1]))   # 2 x 3, not symmetric
    S = ca.jacobian(ca.vertcat(x[0] * x[1], ca.sin(x[2]), y[0] * x[3], x[0]), x)           # sparse 4 x 4
    return ca.Function("f", [x, y], [ca.sin(x) * y[0], A, S, ca.dot(x, x)])


def test_the_outputs_are_the_plain_calls_bit_for_bit():
    f = _function()
    x, y = np.array([0.3, -1.2, 2.5, 0.7]), np.array([1.5, -0.25])
    plain = f(x, y)
    fast = buffered(f)(x, y)
    assert fast[0].shape == (4,) and np.array_equal(fast[0], np.array(plain[0]).ravel())
    assert fast[1].shape == (2, 3) and np.array_equal(fast[1], np.array(plain[1]))   # column-major order kept
    assert sps.issparse(fast[2]) and fast[2].nnz == plain[2].nnz()
    assert np.array_equal(fast[2].toarray(), np.array(plain[2]))
    assert fast[3].shape == (1,) and fast[3][0] == float(plain[3])
    # the outputs are copies: the next call does not change them
    before = fast[0].copy()
    buffered(f)(2 * x, y)
    assert np.array_equal(fast[0], before)


def test_one_call_object_per_function():
    f, g = _function(), _function()
    assert buffered(f) is buffered(f) and buffered(f) is not buffered(g)


def test_errors_raise_as_in_the_plain_call():
    J, r = ca.MX.sym("J", ca.Sparsity.dense(3, 3)), ca.MX.sym("r", 3)
    f = ca.Function("solve", [J, r], [ca.solve(J, r, "csparse")])
    with pytest.raises(RuntimeError):
        f(np.full((3, 3), np.nan), np.ones(3))
    with pytest.raises(RuntimeError):
        buffered(f)(np.full((3, 3), np.nan), np.ones(3))
    A = np.array([[2.0, 1.0, 0.0], [0.0, 3.0, 1.0], [1.0, 0.0, 4.0]])
    assert np.allclose(A @ buffered(f)(A, np.ones(3))[0], 1.0, rtol=0, atol=1e-14)   # a dense matrix input, column-major


def test_sparse_inputs_are_refused():
    s = ca.MX.sym("s", ca.Sparsity.diag(3))
    with pytest.raises(ValueError, match="dense inputs"):
        BufferedCall(ca.Function("f", [s], [2 * s]))


def test_a_changed_output_does_not_change_the_next_one():
    # the CSC structure is a fresh copy per call: eliminating zeros of one output in place (its
    # index arrays change) leaves the next call's matrix whole
    f = _function()
    x, y = np.array([0.3, -1.2, 2.5, 0.7]), np.array([1.5, -0.25])
    S = buffered(f)(x, y)[2]
    S.data[:] = 0.0
    S.eliminate_zeros()
    assert np.array_equal(buffered(f)(x, y)[2].toarray(), np.array(f(x, y)[2]))


def test_the_cache_lets_a_dead_function_go():
    import gc
    from kinetic_bvp.bvp import fastcall
    import weakref
    f = _function()
    buffered(f)
    assert f in fastcall._CALLS
    alive = weakref.ref(f)
    del f
    gc.collect()
    # the function itself is gone (the cache held it weakly); counting the cache's entries instead
    # was flaky: other tests' dead functions go in the same collection
    assert alive() is None


def test_a_one_column_dense_output_is_a_matrix_again():
    # dg/dtheta with one theta and theta-dependent boundary rows is dense n x 1: the call gives it
    # 1-D, as_csc gives the matrix the callers index by column
    from kinetic_bvp.bvp.fastcall import as_csc
    x = ca.MX.sym("x", 3)
    f = ca.Function("f", [x], [ca.vertcat(x[0], 2 * x[1], 3 * x[2])])
    out = buffered(f)(np.array([1.0, 2.0, 3.0]))[0]
    assert out.shape == (3,)
    D = as_csc(out, f.size_out(0))
    assert D.shape == (3, 1) and np.array_equal(D[:, [0]].toarray().ravel(), [1.0, 4.0, 9.0])
    S = as_csc(buffered(_function())(np.ones(4), np.ones(2))[2], (4, 4))
    assert S.shape == (4, 4) and S.nnz == np.array(_function()(np.ones(4), np.ones(2))[2]).astype(bool).sum()
