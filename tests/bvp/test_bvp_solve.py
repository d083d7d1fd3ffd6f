"""kinetic_bvp.bvp.solve_bvp: scipy's interface, checked against closed-form solutions, scipy
itself, and each input error it must name.

Every expected value here has an independent source: a closed form (Bratu, the Sturm-Liouville
eigenvalue 2 pi, the periodic forced oscillator, the Lane-Emden n = 5 solution), or
scipy.integrate.solve_bvp on the same problem.  The error measure is the one ``tol`` bounds:
max_j |y_h,j - y_j| / (1 + max |y_j|) (the docstring of kinetic_bvp.bvp.driver).
"""
import math

import numpy as np
import pytest

from kinetic_bvp.bvp import STATUS_MESSAGES, BVPResult, solve_bvp
from kinetic_bvp.bvp.problems import PROBLEMS


def scaled_error(res, exact, a, b, m=401):
    xx = np.linspace(a, b, m)
    Y = exact(xx)
    return float(np.max(np.abs(res.sol(xx) - Y) / (1.0 + np.max(np.abs(Y), axis=1, keepdims=True))))


# -- Bratu: y'' + exp(y) = 0, y(0) = y(1) = 0 (scipy's first example) ---------------
def bratu_fun(x, y):
    return np.vstack((y[1], -np.exp(y[0])))


def bratu_bc(ya, yb):
    return np.array([ya[0], yb[0]])


def bratu_exact(x):
    """The lower branch y = -2 ln(cosh((x - 1/2) c/2) / cosh(c/4)), c = sqrt(2) cosh(c/4) (smaller root)."""
    c = 1.0
    for _ in range(100):                       # fixed point: contracts to the smaller root
        c = math.sqrt(2.0) * math.cosh(c / 4.0)
    y = -2.0 * np.log(np.cosh((x - 0.5) * c / 2.0) / math.cosh(c / 4.0))
    yp = -c * np.tanh((x - 0.5) * c / 2.0)
    return np.vstack([y, yp])


@pytest.mark.parametrize("tol", [1e-4, 1e-8])
def test_bratu_lower_branch_to_the_tolerance(tol):
    x = np.linspace(0, 1, 5)
    res = solve_bvp(bratu_fun, bratu_bc, x, np.zeros((2, x.size)), tol=tol)
    assert res.status == 0 and res.success, res.message
    assert res.message.startswith(STATUS_MESSAGES[0])
    err = scaled_error(res, bratu_exact, 0, 1)
    assert err <= tol
    # the estimate is honest: not far below the true error (Richardson: est/true -> 1)
    assert res.error_estimate >= err / 1.5
    # the result's fields mean what scipy's mean
    assert res.x[0] == 0.0 and res.x[-1] == 1.0 and np.all(np.diff(res.x) > 0)
    assert res.y.shape == (2, res.x.size) and res.yp.shape == res.y.shape
    np.testing.assert_allclose(res.y, res.sol(res.x), atol=0)
    np.testing.assert_allclose(res.yp, np.vstack((res.y[1], -np.exp(res.y[0]))), rtol=1e-12)
    # the polynomial's derivative converges one order slower (h^K) than its values (h^(K+1))
    np.testing.assert_allclose(res.sol(res.x, 1), res.yp, atol=1e-4 if tol < 1e-6 else 1e-2)
    assert res.rms_residuals.shape == (res.x.size - 1,)
    assert res.niter > 0 and res["status"] == res.status and res.p is None


def test_same_answer_as_scipy():
    scipy_bvp = pytest.importorskip("scipy.integrate").solve_bvp
    x = np.linspace(0, 1, 5)
    y = np.zeros((2, x.size))
    ours = solve_bvp(bratu_fun, bratu_bc, x, y, tol=1e-9)
    theirs = scipy_bvp(bratu_fun, bratu_bc, x, y, tol=1e-9)
    assert ours.success and theirs.success
    assert np.max(np.abs(ours.sol(theirs.x) - theirs.y)) < 1e-7      # both within ~1e-8 of exact


def test_scalar_argument_of_sol_and_bad_derivative_order():
    x = np.linspace(0, 1, 5)
    res = solve_bvp(bratu_fun, bratu_bc, x, np.zeros((2, x.size)), tol=1e-6)
    assert res.sol(0.5).shape == (2,)
    with pytest.raises(ValueError, match="nu = 2"):
        res.sol(0.5, 2)


# -- unknown parameter: y'' + k^2 y = 0, y(0) = y(1) = 0, y'(0) = k (scipy's second example) --
def test_unknown_parameter_is_the_eigenvalue_two_pi():
    def fun(x, y, p):
        return np.vstack((y[1], -p[0] ** 2 * y[0]))

    def bc(ya, yb, p):
        return np.array([ya[0], yb[0], ya[1] - p[0]])
    x = np.linspace(0, 1, 5)
    y = np.zeros((2, x.size))
    y[0, 1], y[0, 3] = 1, -1
    res = solve_bvp(fun, bc, x, y, p=[6], tol=1e-8)
    assert res.success, res.message
    assert abs(res.p[0] - 2 * math.pi) < 1e-8
    exact = lambda s: np.vstack([np.sin(2 * math.pi * s), 2 * math.pi * np.cos(2 * math.pi * s)])  # noqa: E731
    assert scaled_error(res, exact, 0, 1) <= 1e-8


# -- conditions that couple the ends, on an interval that is not [0, 1] ---------------
def test_periodic_conditions_on_zero_to_two_pi():
    # y'' - y = cos x with y, y' periodic: the only solution is y = -cos(x)/2
    def fun(x, y):
        return np.vstack((y[1], y[0] + np.cos(x)))

    def bc(ya, yb):
        return np.array([ya[0] - yb[0], ya[1] - yb[1]])
    x = np.linspace(0, 2 * math.pi, 9)
    res = solve_bvp(fun, bc, x, np.zeros((2, x.size)), tol=1e-8)
    assert res.success, res.message
    exact = lambda s: np.vstack([-np.cos(s) / 2, np.sin(s) / 2])  # noqa: E731
    assert scaled_error(res, exact, 0, 2 * math.pi) <= 1e-8
    assert abs(res.x[-1] - 2 * math.pi) == 0.0


def test_x_dependent_rhs_on_a_shifted_interval():
    # y' = 2 x y on [1, 2], y(1) = 1: y = exp(x^2 - 1)
    res = solve_bvp(lambda x, y: 2 * x * y, lambda ya, yb: np.array([ya[0] - 1.0]),
                    np.linspace(1, 2, 4), np.ones((1, 4)), tol=1e-9)
    assert res.success, res.message
    assert scaled_error(res, lambda s: np.exp(s ** 2 - 1)[None, :], 1, 2) <= 1e-9


@pytest.mark.parametrize("a", [0.0, 1.0])
def test_singular_term_lane_emden(a):
    # y'' + (2/(x - a)) y' + y^5 = 0 on [a, a + 1], y'(a) = 0, y(a + 1) = sqrt(3/4):
    # y = (1 + (x - a)^2/3)^(-1/2) (scipy's S example at a = 0; the singular term is S y / (x - a))
    S = np.array([[0, 0], [0, -2]])
    x = np.linspace(a, a + 1, 5)
    y = np.empty((2, x.size))
    y[0], y[1] = math.sqrt(0.75), -1e-4
    res = solve_bvp(lambda x, y: np.vstack((y[1], -y[0] ** 5)),
                    lambda ya, yb: np.array([ya[1], yb[0] - math.sqrt(0.75)]), x, y, S=S, tol=1e-8)
    assert res.success, res.message
    exact = lambda s: np.vstack([(1 + s ** 2 / 3) ** -0.5, -(s / 3) * (1 + s ** 2 / 3) ** -1.5])  # noqa: E731
    assert scaled_error(res, lambda x: exact(x - a), a, a + 1) <= 1e-8


# -- the tolerance and what rounding allows ------------------------------------------
def sine_problem(tol):
    x = np.linspace(0, 1, 5)
    return solve_bvp(lambda x, y: np.vstack((y[1], -y[0])),
                     lambda ya, yb: np.array([ya[0], yb[0] - math.sin(1.0)]), x, np.zeros((2, 5)), tol=tol)


def test_a_tolerance_below_rounding_is_a_failure_not_success():
    # the true error cannot fall below ~1e-13 here (measured 1.6e-13 on 256 intervals), while the
    # halved-mesh difference can: tol 1e-14 was reported met at 18 x the true error before
    res = sine_problem(1e-14)
    assert res.status == 7 and not res.success
    assert "rounding" in res.message and "Ask for tol >=" in res.message
    exact = lambda s: np.vstack([np.sin(s), np.cos(s)])  # noqa: E731
    assert scaled_error(res, exact, 0, 1) > 1e-14         # the failure is real
    ok = sine_problem(1e-10)
    assert ok.status == 0 and scaled_error(ok, exact, 0, 1) <= 1e-10


def test_bc_tol_is_checked():
    x = np.linspace(0, 1, 5)
    res = solve_bvp(bratu_fun, bratu_bc, x, np.zeros((2, 5)), tol=1e-6, bc_tol=1e-300)
    assert res.status == 3 and "bc_tol" in res.message


# -- continuation in theta: Cash's problems through this entry point ------------------
@pytest.mark.parametrize("name", ["T2_boundary_layer", "T6_turning_point"])
def test_cash_problem_by_continuation_in_theta(name):
    pb = PROBLEMS[name]
    fun, bc = pb.scipy_form()
    x = np.linspace(pb.a, pb.b, 33)
    y = pb.guess((x - pb.a) / (pb.b - pb.a), 0.1)[:2]
    res = solve_bvp(fun, bc, x, y, tol=1e-6, theta=[1e-4], theta_start=[0.1])
    assert res.success, res.message
    assert res.theta[0] == 1e-4
    exact = lambda s: np.vstack(pb.exact_fn(s, 1e-4))  # noqa: E731
    assert scaled_error(res, exact, pb.a, pb.b, 4001) <= 1e-6
    # a warm restart at the same theta reuses the solution and the builds: no continuation
    again = solve_bvp(fun, bc, x, y, tol=1e-6, theta=[1e-4], warm=res)
    assert again.success and again.generic.continuation_steps == 0
    assert again.generic.workspace is res.generic.workspace


def test_a_warm_start_in_a_new_theta_goes_on_from_the_solved_result():
    # a result that met its tolerance at theta_start, on this workspace, is the start of the
    # continuation as it is: no re-solve or redistribution at theta_start (3 of the 7 collocation
    # solves of such a warm solve before), and the answer still meets tol against the exact solution
    pb = PROBLEMS["T2_boundary_layer"]
    fun, bc = pb.scipy_form()
    x = np.linspace(pb.a, pb.b, 33)
    y = pb.guess((x - pb.a) / (pb.b - pb.a), 0.06)[:2]
    first = solve_bvp(fun, bc, x, y, tol=1e-6, theta=[0.06])
    assert first.success, first.message
    res = solve_bvp(fun, bc, x, y, tol=1e-6, theta=[0.05], warm=first)
    assert res.success and res.generic.workspace is first.generic.workspace, res.message
    whats = [h["what"] for h in res.generic.history]
    assert "start" not in whats and "redistribute" not in whats and whats[0] == "continuation", whats
    exact = lambda s: np.vstack(pb.exact_fn(s, 0.05))  # noqa: E731
    assert scaled_error(res, exact, pb.a, pb.b, 4001) <= 1e-6
    # a result that did not meet its tolerance is solved again from the start
    loose = solve_bvp(fun, bc, x, y, tol=1e-6, theta=[0.06], max_nodes=40)
    assert not loose.success
    again = solve_bvp(fun, bc, x, y, tol=1e-6, theta=[0.05], warm=loose, max_nodes=20000)
    assert again.generic.history[0]["what"] == "start"


def test_continuation_limit_is_status_6():
    pb = PROBLEMS["T20_corner_layer"]
    fun, bc = pb.scipy_form()
    x = np.linspace(pb.a, pb.b, 33)
    res = solve_bvp(fun, bc, x, pb.guess((x - pb.a) / (pb.b - pb.a), 0.1)[:2], tol=1e-6,
                    theta=[1e-4], theta_start=[0.1], max_steps=1)
    assert res.status == 6 and "continuation" in res.message and not res.success
    assert res.theta[0] > 1e-4


def test_mesh_limit_is_status_1():
    pb = PROBLEMS["T2_boundary_layer"]
    fun, bc = pb.scipy_form()
    x = np.linspace(0, 1, 33)
    res = solve_bvp(fun, bc, x, pb.guess(x, 0.1)[:2], tol=1e-6, theta=[1e-4], theta_start=[0.1],
                    max_nodes=41)
    assert res.status == 1 and not res.success


# -- bad input: a ValueError that names the input -------------------------------------
X5 = np.linspace(0, 1, 5)
Y5 = np.zeros((2, 5))


@pytest.mark.parametrize("kwargs, match", [
    (dict(x=[0, 0.5, 0.5, 1, 2]), "strictly increasing"),
    (dict(x=[0, 1, 0.5, 2, 3]), r"x\[1\] = 1"),
    (dict(x=[[0, 1]]), "x must be 1-D"),
    (dict(x=[0.0]), "at least 2"),
    (dict(x=[0, np.nan, 1, 2, 3]), "x must be finite"),
    (dict(y=np.zeros((2, 4))), r"y must have shape \(n, 5\)"),
    (dict(y=np.zeros(5)), "y must be 2-D"),
    (dict(y=np.full((2, 5), np.inf)), "y must be finite"),
    (dict(y=[["a"] * 5] * 2), "real numbers"),
    (dict(tol=0.0), "tol = 0.0 must be a positive finite number"),
    (dict(tol=-1e-6), "tol = -1e-06"),
    (dict(tol=math.nan), "tol = nan"),
    (dict(tol=math.inf), "tol = inf"),
    (dict(tol="1e-6"), "tol = '1e-6'"),
    (dict(bc_tol=0), "bc_tol = 0"),
    (dict(max_nodes=3), "max_nodes = 3 must be a whole number >= len"),
    (dict(max_nodes=10.5), "max_nodes = 10.5"),
    (dict(verbose=3), "verbose = 3"),
    (dict(degree=0), "degree = 0"),
    (dict(scheme="gauss"), "scheme = 'gauss'"),
    (dict(S=np.eye(3)), r"S must have shape \(2, 2\)"),
])
def test_bad_arguments_name_the_input(kwargs, match):
    args = dict(fun=bratu_fun, bc=bratu_bc, x=X5, y=Y5)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        solve_bvp(**args)


def test_wrong_shapes_of_fun_and_bc_outputs():
    with pytest.raises(ValueError, match=r"fun\(x, y\) returned shape \(3, 1\); expected \(2, 1\)"):
        solve_bvp(lambda x, y: np.vstack((y[1], y[0], y[0])), bratu_bc, X5, Y5)
    with pytest.raises(ValueError, match=r"bc\(ya, yb\) returned shape \(3,\); expected \(2,\)"):
        solve_bvp(bratu_fun, lambda ya, yb: np.array([ya[0], yb[0], ya[1]]), X5, Y5)
    # with p the count is n + k: a missing condition for the parameter is named
    with pytest.raises(ValueError, match=r"returned shape \(2,\); expected \(3,\)"):
        solve_bvp(lambda x, y, p: np.vstack((y[1], -p[0] * y[0])), lambda ya, yb, p: np.array([ya[0], yb[0]]),
                  X5, Y5, p=[1.0])


def test_wrong_number_of_arguments_says_how_fun_is_called():
    with pytest.raises(ValueError, match=r"called as fun\(x, y, p\)"):
        solve_bvp(bratu_fun, lambda ya, yb, p: np.array([ya[0], yb[0], p[0]]), X5, Y5, p=[1.0])
    with pytest.raises(ValueError, match="fun must be callable"):
        solve_bvp(None, bratu_bc, X5, Y5)


def test_structurally_singular_conditions_are_refused():
    # the same condition twice, and a condition that uses nothing: no solution is determined
    with pytest.raises(ValueError, match="structurally singular.*rank 1 < n \\+ k = 2"):
        solve_bvp(bratu_fun, lambda ya, yb: np.array([ya[0], 2 * ya[0]]), X5, Y5)
    with pytest.raises(ValueError, match="structurally singular"):
        solve_bvp(bratu_fun, lambda ya, yb: np.array([ya[0], 1.0]), X5, Y5)


def test_a_branch_on_values_cannot_be_traced_and_says_what_to_do():
    def fun(x, y):
        return np.vstack((y[1], -y[0] if y[0] > 0 else y[0]))
    with pytest.raises(ValueError, match="casadi.if_else"):
        solve_bvp(fun, bratu_bc, X5, Y5)


def test_workspace_of_another_problem_is_refused():
    res = solve_bvp(bratu_fun, bratu_bc, X5, Y5, tol=1e-4)
    with pytest.raises(ValueError, match="another problem"):
        solve_bvp(lambda x, y: np.vstack((y[1], -2 * np.exp(y[0]))), bratu_bc, X5, Y5,
                  workspace=res.generic.workspace)
    with pytest.raises(ValueError, match="warm must be an earlier BVPResult"):
        solve_bvp(bratu_fun, bratu_bc, X5, Y5, warm="previous")
    assert isinstance(res, BVPResult)


def test_a_condition_on_the_parameter_alone():
    # y' = p, y(0) = 0, p = 2 (a row of bc that uses neither end): y = 2 x
    res = solve_bvp(lambda x, y, p: p[0] + 0 * y, lambda ya, yb, p: np.array([ya[0], p[0] - 2.0]),
                    np.linspace(0, 1, 3), np.zeros((1, 3)), p=[1.0], tol=1e-8)
    assert res.success, res.message
    assert abs(res.p[0] - 2.0) < 1e-12
    assert np.max(np.abs(res.sol(np.linspace(0, 1, 11))[0] - 2 * np.linspace(0, 1, 11))) < 1e-10


# -- from the mutation survivors of bvp/solve.py --------------------------------------
def shifted_problem(**kw):
    # y' = 2 x y on [1, 2], y(1) = 1: y = exp(x^2 - 1), y' = 2 x y
    return solve_bvp(lambda x, y: 2 * x * y, lambda ya, yb: np.array([ya[0] - 1.0]),
                     np.linspace(1, 2, 4), np.ones((1, 4)), tol=1e-9, **kw)


def test_results_on_a_shifted_interval_are_in_x():
    res = shifted_problem()
    assert res.success, res.message
    xs = np.linspace(1, 2, 7)
    # the derivative is d/dx (the polynomial is in t = (x - a)/(b - a)): 2 x exp(x^2 - 1)
    np.testing.assert_allclose(res.sol(xs, 1)[0], 2 * xs * np.exp(xs ** 2 - 1), rtol=1e-6)
    assert 1.0 < res.x[1] and res.x[-2] < 2.0
    np.testing.assert_allclose(res.y[0], np.exp(res.x ** 2 - 1), rtol=1e-9)
    np.testing.assert_allclose(res.yp[0], 2 * res.x * res.y[0], rtol=1e-12)


def rms_by_hand(res, f, degree=3):
    """The documented measure, from res.sol alone: midpoints between 0, the Gauss points, 1."""
    g = np.polynomial.legendre.leggauss(degree)[0]
    local = np.concatenate([[0.0], 0.5 * (g + 1.0), [1.0]])
    mid = 0.5 * (local[:-1] + local[1:])
    out = []
    for xa, xb in zip(res.x[:-1], res.x[1:]):
        xm = xa + (xb - xa) * mid
        fv = f(xm, res.sol(xm))
        out.append(np.sqrt(np.mean(((res.sol(xm, 1) - fv) / (1 + np.abs(fv))) ** 2)))
    return np.array(out)


def test_rms_residuals_are_the_documented_measure():
    # on [0, 2 pi] (b - a != 1) and on [1, 2] with x in f
    def fun(x, y):
        return np.vstack((y[1], y[0] + np.cos(x)))
    res = solve_bvp(fun, lambda ya, yb: np.array([ya[0] - yb[0], ya[1] - yb[1]]),
                    np.linspace(0, 2 * math.pi, 9), np.zeros((2, 9)), tol=1e-6)
    # the residual is a difference of O(1) terms: the two evaluations agree to ~1e-13 absolute
    np.testing.assert_allclose(res.rms_residuals, rms_by_hand(res, fun), rtol=1e-4, atol=1e-12)
    sh = shifted_problem()
    np.testing.assert_allclose(sh.rms_residuals, rms_by_hand(sh, lambda x, y: 2 * x * y), rtol=1e-4, atol=1e-12)
    assert np.all(res.rms_residuals > 0)


def test_two_nodes_and_the_extreme_degrees_are_allowed():
    res = solve_bvp(lambda x, y: 2 * x * y, lambda ya, yb: np.array([ya[0] - 1.0]),
                    [1.0, 2.0], np.ones((1, 2)), tol=1e-8)
    assert res.success, res.message
    for degree, tol in ((1, 1e-3), (9, 1e-9)):          # midpoint rule (order 2) .. order 10
        r = solve_bvp(lambda x, y: 2 * x * y, lambda ya, yb: np.array([ya[0] - 1.0]),
                      np.linspace(1, 2, 4), np.ones((1, 4)), tol=tol, degree=degree)
        assert r.success, (degree, r.message)
        assert abs(r.sol(1.5)[0] - math.exp(1.25)) <= tol * (1 + math.exp(3))
    with pytest.raises(ValueError, match="degree = 10"):
        shifted_problem(degree=10)


def test_a_defaulted_extra_argument_of_fun_is_not_counted():
    res = solve_bvp(lambda x, y, scale=1.0: scale * 2 * x * y, lambda ya, yb: np.array([ya[0] - 1.0]),
                    np.linspace(1, 2, 4), np.ones((1, 4)), tol=1e-8)
    assert res.success, res.message


def test_defaults_are_scipys_and_the_drivers():
    import inspect
    scipy_bvp = pytest.importorskip("scipy.integrate").solve_bvp
    from kinetic_bvp.bvp.driver import solve_generic
    ours = inspect.signature(solve_bvp).parameters
    theirs = inspect.signature(scipy_bvp).parameters
    for name in ("tol", "max_nodes", "verbose", "bc_tol", "p", "S"):
        assert ours[name].default == theirs[name].default, name
    driver = inspect.signature(solve_generic).parameters
    for name in ("max_refinements", "max_steps", "min_step", "degree", "scheme"):
        assert ours[name].default == driver[name].default, name


def test_theta_start_needs_theta():
    with pytest.raises(ValueError, match="theta_start is given without theta"):
        solve_bvp(bratu_fun, bratu_bc, X5, Y5, theta_start=[1.0])
    with pytest.raises(ValueError, match="theta_start has shape"):
        solve_bvp(lambda x, y, th: bratu_fun(x, y), lambda ya, yb, th: bratu_bc(ya, yb), X5, Y5,
                  theta=[1.0], theta_start=[1.0, 2.0])


def test_a_given_workspace_is_used():
    first = solve_bvp(bratu_fun, bratu_bc, X5, Y5, tol=1e-6)
    ws = first.generic.workspace
    again = solve_bvp(bratu_fun, bratu_bc, X5, Y5, tol=1e-6, workspace=ws)
    assert again.success and again.generic.workspace is ws


def test_an_unsolvable_start_is_status_2_with_the_guess_returned():
    res = solve_bvp(bratu_fun, bratu_bc, X5, np.full((2, 5), 1e300), tol=1e-6)
    assert res.status == 2 and not res.success and "not solved" in res.message
    assert np.all(np.isnan(res.rms_residuals))


@pytest.mark.slow
def test_supersensitive_shock_is_status_5_or_2_not_success():
    from kinetic_bvp.bvp.problems import BURGERS_SHOCK
    fun, bc = BURGERS_SHOCK.scipy_form()
    x = np.linspace(-1, 1, 33)
    res = solve_bvp(fun, bc, x, BURGERS_SHOCK.guess((x + 1) / 2, 0.1)[:2], tol=1e-6, theta=[0.05], max_nodes=20001,
                    theta_start=[0.1])
    assert res.status == {2: 2, 5: 5}[res.generic.status] and not res.success
    if res.status == 5:
        assert res.message.startswith("The collocation system is too ill-conditioned")


@pytest.mark.parametrize("generic, ours", [(1, 1), (2, 2), (3, 6), (4, 4), (5, 5)])
def test_driver_statuses_map_to_the_documented_ones(monkeypatch, generic, ours):
    # the driver's statuses (kinetic_bvp.bvp.driver) against this entry point's table (docs/bvp.md)
    import kinetic_bvp.bvp.solve as sv
    from kinetic_bvp.bvp.result import GenericResult

    def fake(bvp, guess, tol, theta, **kw):
        return GenericResult(status=generic, message=f"driver status {generic}", fun=None, p=np.zeros(0),
                             theta=np.asarray(theta, float), tol=tol)
    monkeypatch.setattr(sv, "solve_generic", fake)
    res = solve_bvp(bratu_fun, bratu_bc, X5, Y5, tol=1e-6)
    assert res.status == ours and not res.success and res.message == f"driver status {generic}"


def test_an_entry_that_is_not_a_number_or_expression_is_named():
    with pytest.raises(ValueError, match=r"fun\(x, y\) returned an entry of type str"):
        solve_bvp(lambda x, y: np.array([[y[1, 0]], ["zero"]], dtype=object), bratu_bc, X5, Y5)
    # plain numbers are fine entries: y'' = 0 with y(0) = 0, y(1) = 1 is y = x
    res = solve_bvp(lambda x, y: np.array([[y[1, 0]], [0.0]], dtype=object), lambda ya, yb: np.array([ya[0], yb[0] - 1]),
                    X5, Y5, tol=1e-8)
    assert res.success and abs(res.sol(0.3)[0] - 0.3) < 1e-12
