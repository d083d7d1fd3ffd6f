"""The layout of the collocation NLP: which decision variable and which constraint row is which.

The row and column labels are what a user reads in `kinetic-bvp jacobian` output and in a
failed solve's "worst residual" message. So they must name the variable that really sits in each
column and the equation that really sits in each row. The checks here are independent of how
the labels are built: a decision vector is packed with a distinct code in every slot. For the
rows, the residuals of a linear test problem are evaluated with one slot disturbed at a time.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from kinetic_bvp.bvp.collocation import Collocation

from kinetic_bvp.bvp.problem import BVP

NX, N, K = 2, 3, 2


def _bvp():
    # a' = P b, b' = -a (an oscillator of frequency P); a(0) = 0, b(0) = 1, a(1) = 0.5
    return BVP(n_x=NX, n_p=1, n_theta=1,
               f=lambda x, p, th: [p[0] * x[1], -x[0]],
               bc_a=lambda x, p, th: [x[0], x[1] - 1.0], bc_b=lambda x, p, th: [x[0] - 0.5],
               x_names=("a", "b"), p_names=("P",), eq_names=("a'", "b'"),
               bc_a_names=("a(0)", "b(0)"), bc_b_names=("a(1)",))


@pytest.fixture(scope="module", params=["map", "sx"])
def col(request):
    return Collocation(_bvp(), N, K, "legendre", formulation=request.param)


def _code(q, i, r):
    return 1000.0 * (q + 1) + 10.0 * i + r


def test_the_formulation_is_what_was_asked_for(col):
    assert col.formulation in ("map", "sx")
    assert isinstance(col.w_sym, ca.MX if col.formulation == "map" else ca.SX)


def test_column_labels_name_what_pack_puts_there(col):
    Z = np.array([[_code(q, i, r) for i in range(N) for r in range(K + 1)] for q in range(NX)])
    x_end = np.array([-1.0, -2.0])
    w = col.encode(np.hstack([Z, x_end[:, None]]), [-99.0], np.ones(NX), np.ones(1))
    labels = col.column_labels()
    assert len(labels) == len(w) == col.n_w
    names = ["a", "b"]
    for k, (name, i, r) in enumerate(labels):
        if i == -1:
            want = -99.0                                   # the unknown parameter
        elif i == N:
            want = x_end[names.index(name)]                # the state at t = 1
        else:
            want = _code(names.index(name), i, r)
        assert w[k] == want, (k, (name, i, r), w[k])


def test_row_labels_name_the_equation_each_row_holds(col):
    """Disturb one state value at one node of the linear problem and see which rows move: a
    collocation row (i, j) of state q reacts to X_ij of q (its time derivative and, through
    f, the other state at the same node); bc_a reacts only to x(0), bc_b only to a(1)."""
    labels = col.row_labels()
    assert len(labels) == col.n_g
    assert labels[:2] == [("bc_a", "a(0)", 0, 0), ("bc_a", "b(0)", 0, 0)]
    assert labels[-1] == ("bc_b", "a(1)", N, 0)
    h = np.full(N, 1.0 / N)
    P = col.parameters([0.0], h, np.ones(NX), np.ones(1))
    rng = np.random.default_rng(0)
    w0 = rng.normal(size=col.n_w)
    g0 = np.asarray(col.g_fun(w0, P)).ravel()
    cols = col.column_labels()
    for k, (name, i, r) in enumerate(cols):
        w = w0.copy()
        w[k] += 1.0
        moved = np.nonzero(np.abs(np.asarray(col.g_fun(w, P)).ravel() - g0) > 1e-12)[0]
        if name == "P":           # the parameter enters every collocation row of a' (f = P b)
            assert {labels[m][:2] for m in moved} == {("collocation", "a'")}
            assert len(moved) == N * K
            continue
        for m in moved:
            kind, eq, ii, jj = labels[m]
            if kind == "bc_a":
                assert (i, r) == (0, 0) and eq == f"{name}(0)", (cols[k], labels[m])
            elif kind == "bc_b":
                assert i == N and name == "a", (cols[k], labels[m])
            elif kind == "collocation":
                # row (ii, jj) holds sum_r C_rj X_ir/h - f(X_ijj): it sees the nodes of interval ii
                assert i == ii and name in ("a", "b"), (cols[k], labels[m])
            else:                                          # continuity of interval ii
                assert i == ii or (i == ii + 1 and r == 0) or (i == N and ii == N - 1), (cols[k], labels[m])
        # the derivative row of this very state at this node (if a collocation node) must move
        if i < N and r >= 1:
            own = labels.index(("collocation", name + "'", i, r))
            assert own in moved, (cols[k], "does not move its own collocation row")


def test_equidistribute_gives_n_intervals_of_equal_error_share():
    """The documented rule: density err_i^(1/order)/h_i, floored at 0.05 of its h-weighted mean;
    the new mesh has exactly n_intervals intervals, the same ends, and every new interval holds
    1/n of the integral of the density (computed here as a piecewise-linear distribution)."""
    from kinetic_bvp.bvp.mesh import equidistribute
    rng = np.random.default_rng(4)
    mesh = np.concatenate([[0.0], np.sort(rng.uniform(0, 1, 11)), [1.0]])
    err = 10.0 ** rng.uniform(-12, -2, len(mesh) - 1)
    err[3] = 0.0                                          # the floor must apply here
    for n in (5, 12, 31):
        new = equidistribute(mesh, err, 4, n)
        assert len(new) == n + 1 and new[0] == 0.0 and new[-1] == 1.0 and np.all(np.diff(new) > 0)
        h = np.diff(mesh)
        dens = np.maximum(err, 1e-300) ** 0.25 / h
        dens = np.maximum(dens, 0.05 * np.sum(dens * h) / np.sum(h))
        F = np.concatenate([[0.0], np.cumsum(dens * h)])
        shares = np.diff(np.interp(new, mesh, F))
        assert np.allclose(shares, F[-1] / n, rtol=1e-10)


def test_default_names_and_the_build_time():
    # names are for diagnostics (the BVP docstring): without them, x0.., p0.., x0'.., bc_a0.., bc_b0..
    import time
    b = BVP(n_x=2, n_p=1, n_theta=0, f=lambda x, p, th: [p[0] * x[1], -x[0]],
            bc_a=lambda x, p, th: [x[0], x[1] - 1.0], bc_b=lambda x, p, th: [x[0] - 0.5])
    assert (b.x_names, b.p_names, b.eq_names) == (["x0", "x1"], ["p0"], ["x0'", "x1'"])
    assert (b.bc_a_names, b.bc_b_names) == (["bc_a0", "bc_a1"], ["bc_b0"])
    t0 = time.perf_counter()
    c = Collocation(b, 4, 2, "legendre")
    assert 0.0 < c.build_time <= time.perf_counter() - t0
    assert c.column_labels()[-1] == ("p0", -1, -1)


def test_gauss_legendre_is_numpys_and_hands_out_copies():
    # the cached quadrature (mesh.gauss_legendre): numpy's nodes and weights, integrating x^(2n-1)
    # exactly, and a caller that writes into its arrays cannot change the next caller's
    import numpy as np
    from kinetic_bvp.bvp.mesh import gauss_legendre
    for n in (1, 4, 6):
        x, w = gauss_legendre(n)
        xr, wr = np.polynomial.legendre.leggauss(n)
        assert np.array_equal(x, xr) and np.array_equal(w, wr)
        assert abs(np.sum(w * x ** (2 * n - 2)) - 2.0 / (2 * n - 1)) < 1e-14
        x[:] = 0.0
        w[:] = 0.0
        assert np.array_equal(gauss_legendre(n)[0], xr) and np.array_equal(gauss_legendre(n)[1], wr)
