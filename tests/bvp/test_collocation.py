"""The generic collocation core on a problem with an exact solution: convergence orders."""
import math

import casadi as ca
import numpy as np
import pytest

from kinetic_bvp.bvp.collocation import Collocation, collocation_matrices

from kinetic_bvp.bvp.mesh import MeshFunction

from kinetic_bvp.bvp.problem import BVP


def eigen_bvp():
    """y'' + lam y = 0, y(0) = 0, y'(0) = 1, y(1) = 0: lam = pi^2 (unknown parameter), y = sin(pi t)/pi."""
    return BVP(n_x=2, n_p=1, n_theta=1,
               f=lambda x, p, th: [x[1], -p[0] * x[0]],
               bc_a=lambda x, p, th: [x[0], x[1] - 1.0],
               bc_b=lambda x, p, th: [x[0]],
               x_names=("y", "dy"), p_names=("lam",))


def solve(col, N, method="newton"):
    mesh = np.linspace(0, 1, N + 1)
    h = np.diff(mesh)
    tn = MeshFunction(mesh, col.tau, np.zeros((2, N * (col.K + 1))), np.zeros(2)).nodes()
    X = np.vstack([np.sin(3 * tn) / 3, np.cos(3 * tn)])      # a rough start
    xs, ps = np.array([1.0, 1.0]), np.array([10.0])
    w0 = col.encode(X, [9.0], xs, ps)
    P = col.parameters([0.0], h, xs, ps)
    if method == "newton":
        w = np.array(col.solver("newton")(w0, P)).ravel()
    else:
        lb, ub = col.bounds(xs, ps)
        w = np.array(col.solver("ipopt")(x0=w0, p=P, lbg=0, ubg=0, lbx=lb, ubx=ub)["x"]).ravel()
    fun, p = col.decode(w, mesh, xs, ps)
    return fun, p[0]


def growth_bvp():
    """y' = p y, y(0) = 1, y(1) = e^2: p = 2 (unknown parameter), y = exp(2 t)."""
    return BVP(n_x=1, n_p=1, n_theta=1, f=lambda x, p, th: [p[0] * x[0]],
               bc_a=lambda x, p, th: [x[0] - 1.0], bc_b=lambda x, p, th: [x[0] - math.exp(2.0)])


def solve_growth(scheme, K, N):
    col = Collocation(growth_bvp(), N, K, scheme)
    mesh = np.linspace(0, 1, N + 1)
    tn = MeshFunction(mesh, col.tau, np.zeros((1, N * (K + 1))), np.zeros(1)).nodes()
    X = (1 + 6.4 * tn)[None, :]
    w0 = col.encode(X, [1.5], np.ones(1), np.ones(1))
    w = np.array(col.solver("newton")(w0, col.parameters([0.0], np.diff(mesh), [1.0], [1.0]))).ravel()
    fun, p = col.decode(w, mesh, np.ones(1), np.ones(1))
    return fun, p[0]


@pytest.mark.parametrize("scheme,K,order", [("radau", 1, 1), ("radau", 2, 3), ("radau", 3, 5),
                                            ("legendre", 1, 2), ("legendre", 2, 4), ("legendre", 3, 6)])
def test_observed_order_of_the_unknown_parameter(scheme, K, order):
    # Radau IIA collocation is of order 2K-1, Gauss-Legendre of order 2K at the mesh points;
    # here the error of the unknown parameter p inherits it.  Observed order from
    # N = 8 -> 16 must be within 0.3 of the theory (asymptotic regime: ph = 1/8).
    errs = [abs(solve_growth(scheme, K, N)[1] - 2.0) for N in (8, 16)]
    observed = math.log2(errs[0] / errs[1])
    assert abs(observed - order) < 0.3, (errs, observed)


def test_stage_order_of_the_profile():
    # Between mesh points the polynomial is accurate to the stage order K+1 (error ~ h^(K+1)).
    t = np.linspace(0, 1, 401)
    errs = []
    for N in (8, 16):
        fun, _ = solve_growth("radau", 3, N)
        errs.append(np.max(np.abs(fun(t)[0] - np.exp(2 * t))))
    assert abs(math.log2(errs[0] / errs[1]) - 4) < 0.5, errs


def test_profile_error_and_ipopt_path_agree():
    bvp = eigen_bvp()
    col = Collocation(bvp, 16, 3, "radau")
    fun_n, lam_n = solve(col, 16, "newton")
    fun_i, lam_i = solve(col, 16, "ipopt")
    t = np.linspace(0, 1, 101)
    exact = np.sin(math.pi * t) / math.pi
    assert np.max(np.abs(fun_n(t)[0] - exact)) < 1e-6        # stage order K+... of the polynomial
    assert abs(lam_n - lam_i) < 1e-9


def test_jacobian_is_block_banded():
    # Variables and constraints are ordered interval by interval: apart from the column of
    # the unknown parameter, no row of interval i touches a variable of interval i+2 or i-1.
    bvp = eigen_bvp()
    N, K = 6, 2
    col = Collocation(bvp, N, K, "legendre")
    sp = col.jacobian_function().sparsity_out(0)
    rows, cols = np.array(sp.get_triplet())
    block = bvp.n_x * (K + 1)
    lam_col = col.n_w - 1
    keep = cols != lam_col
    r_int = np.clip((rows[keep] - 2) // block, 0, N - 1)    # 2 base conditions first
    c_int = np.minimum(cols[keep] // block, N)
    assert np.all(c_int - r_int >= 0) and np.all(c_int - r_int <= 1)


def test_collocation_matrices_integrate_polynomials_exactly():
    for scheme in ("radau", "legendre"):
        for K in (1, 2, 3, 4, 5):
            tau, C, D, B = collocation_matrices(K, scheme)
            for q in range(K + 1):
                vals = tau ** q
                assert abs(vals @ D - 1.0) < 1e-12
                assert abs(vals @ B - 1.0 / (q + 1)) < 1e-12
                assert np.allclose(vals @ C, q * tau ** max(q - 1, 0) if q else 0 * tau, atol=1e-10)


@pytest.mark.parametrize("formulation", ["map", "sx"])
def test_theta_jacobian_and_tangent_are_the_implicit_function_theorem(formulation):
    # theta enters f and both boundary conditions: the assembled dg/dtheta must be AD's on the whole
    # graph, and tangent() must be -J^-1 (dg/dP dP) solved densely (a wrong block order, a missing
    # boundary row or a sign would show)
    bvp = BVP(n_x=2, n_p=1, n_theta=2, f=lambda x, p, th: [x[1], -th[0] * x[0] + th[1] * p[0]],
              bc_a=lambda x, p, th: [x[0] - th[1], x[1] - 0.5 * th[0]],
              bc_b=lambda x, p, th: [x[0] * th[0] - 1.0])
    col = Collocation(bvp, 5, 2, "legendre", formulation=formulation)
    rng = np.random.default_rng(3)
    w = rng.standard_normal(col.n_w)
    P = np.concatenate([[1.3, 0.4], rng.uniform(0.1, 0.3, 5), [1.0, 2.0], [1.5]])
    theta = col.P_sym[:2]
    ad = ca.Function("ad", [col.w_sym, col.P_sym], [ca.jacobian(col.g_sym, theta)])(w, P)
    np.testing.assert_allclose(np.array(col.theta_jacobian()(w, P)), np.array(ad), rtol=1e-12, atol=1e-12)
    dP = np.zeros(col.n_par)
    dP[:2] = [0.01, -0.02]
    J = np.array(col.jacobian_function()(w, P))
    dense = -np.linalg.solve(J, np.array(ad) @ dP[:2])
    np.testing.assert_allclose(col.tangent(w, P, dP), dense, rtol=1e-9, atol=1e-12)
    # a change of the mesh too (not theta alone): the forward derivative of g in all of P, not
    # the theta kernel times the step
    dP[2:7] = 0.01 * rng.standard_normal(5)
    dgdP = ca.Function("adP", [col.w_sym, col.P_sym], [ca.jacobian(col.g_sym, col.P_sym)])(w, P)
    np.testing.assert_allclose(col.tangent(w, P, dP), -np.linalg.solve(J, np.array(dgdP) @ dP),
                               rtol=1e-9, atol=1e-12)
