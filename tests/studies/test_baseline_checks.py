"""Checks of kinetic_bvp/studies/baseline.py against its documented behaviour (module, class and function
docstrings), written for the mutation run of issue 17.

* the problem handed to solve_bvp: at the collocation points of a converged collocation solution
  its right-hand side is the polynomial's own t-derivative (the collocation equations), and its
  boundary residuals vanish at the ends; CasADi's Jacobians agree with central differences of it;
* the starting-point conversions of :func:`start_nodes` (nu = 0.60 (1 - e^-chi), T = e^(ln T));
* :func:`hydrostatic_guess`'s formulas (eq. 39 top pressure, hydrostatic p, Coulomb S, ...);
* the quadrature of U (exact for a cubic), :func:`profiles_on_grid`'s grid rules;
* the outcome rules of :func:`scipy_solve` (status 4 for a non-physical success, -1 for an
  exception, solve_bvp's own status otherwise), partly with a stand-in for solve_bvp.
"""
import math
import warnings
from types import SimpleNamespace

import numpy as np
import pytest

from kinetic_bvp.studies import baseline as bl
from kinetic_bvp.physics import model as mdl
from kinetic_bvp.bvp.mesh import MeshFunction
from kinetic_bvp.scenes.incline.problem import theta_vector
from kinetic_bvp.scenes.incline.solution import Solution
from kinetic_bvp.scenes.incline.solver import InclineSolver, Numerics

NU_S = 0.6                     # nu_singular of the default ModelOptions: nu = 0.60 (1 - exp(-chi))
OPTS = mdl.ModelOptions()


def to_phys(Y):
    """Physical states from (S, u, chi, Q, ln T, V), written from the module docstring."""
    X = np.array(Y, float, copy=True)
    X[2] = NU_S * (1.0 - np.exp(-X[2]))
    X[4] = np.exp(X[4])
    return X


def to_chi(X):
    Y = np.array(X, float, copy=True)
    Y[2] = -np.log(1.0 - Y[2] / NU_S)
    Y[4] = np.log(Y[4])
    return Y


@pytest.fixture(scope="module")
def sol():
    # 22 deg, hold-up 3 (the solver's anchor case) converges on its initial 20-interval mesh
    s = InclineSolver(numerics=Numerics(intervals=20)).solve(theta_vector(22, 3, 0.6, 0.5, math.pi / 3))
    assert s.converged, s.message
    return s


def _collocation_points(fun):
    h = np.diff(fun.mesh)
    return (fun.mesh[:-1, None] + h[:, None] * fun.tau[None, 1:]).ravel()


# ---------------------------------------------------------------------------
# the problem
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("transformed", [True, False])
def test_problem_is_the_collocation_solvers_problem(sol, transformed):
    fun, H = sol.fun, sol.H
    tc = _collocation_points(fun)
    Y, dY = fun(tc), fun(tc, derivative=True)          # solver states and their t-derivatives
    if not transformed:                                # chain rule: nu' = 0.6 e^-chi chi', T' = T (ln T)'
        dY = dY.copy()
        dY[2] = NU_S * np.exp(-Y[2]) * dY[2]
        dY[4] = np.exp(Y[4]) * dY[4]
        Y = to_phys(Y)
    f, bc = bl.numpy_problem(sol.theta, OPTS, transformed)
    got = f(tc, Y, np.array([H]))
    assert got.shape == Y.shape
    scale = np.max(np.abs(dY), axis=1, keepdims=True) + 1.0
    assert np.all(np.abs(got - dY) <= 1e-7 * scale)                    # fun = H dY/dy = dY/dt
    assert np.allclose(f(tc, Y, np.array([2 * H])), 2 * got, rtol=1e-14, atol=0)
    ends = fun(np.array([0.0, 1.0]))
    if not transformed:
        ends = to_phys(ends)
    r = bc(ends[:, 0], ends[:, 1], np.array([H]))
    assert r.shape == (7,) and np.max(np.abs(r)) < 1e-7                # 3 base + 4 top conditions
    # the last top condition is V(1) = hold-up (here 3): moving V(1) by 0.3 moves that residual only
    yb = ends[:, 1].copy()
    yb[5] += 0.3
    dr = bc(ends[:, 0], yb, np.array([H])) - r
    assert abs(dr[6]) > 1e-3 and np.max(np.abs(dr[:6])) < 1e-12
    ya = ends[:, 0].copy()                             # and V(0) = 0 is the last base condition
    ya[5] += 0.3
    dr = bc(ya, ends[:, 1], np.array([H])) - r
    assert abs(dr[2]) > 1e-3 and np.max(np.abs(np.delete(dr, 2))) < 1e-12


def test_transformed_states_are_the_default(sol):
    # module docstring: "with transformed (default) (S, u, chi, Q, ln T, V)"
    t = np.linspace(0.0, 1.0, 5)
    Y, p = sol.fun(t), np.array([sol.H])
    f_default, _ = bl.numpy_problem(sol.theta, OPTS)
    f_true, _ = bl.numpy_problem(sol.theta, OPTS, True)
    assert np.array_equal(f_default(t, Y, p), f_true(t, Y, p))
    jd, _ = bl.casadi_jacobians(sol.theta, OPTS)
    jt, _ = bl.casadi_jacobians(sol.theta, OPTS, True)
    assert np.array_equal(jd(t, Y, p)[0], jt(t, Y, p)[0])


@pytest.mark.parametrize("transformed", [True, False])
def test_casadi_jacobians_agree_with_central_differences(sol, transformed):
    options = mdl.ModelOptions(branch_width=0.011)           # a key no other test has built
    t = np.linspace(0.0, 1.0, 7)
    Y = sol.fun(t)
    if not transformed:
        Y = to_phys(Y)
    p = np.array([sol.H])
    f, bc = bl.numpy_problem(sol.theta, options, transformed)
    fun_jac, bc_jac = bl.casadi_jacobians(sol.theta, options, transformed)
    key = (options, transformed)
    assert 0.0 < bl.casadi_jacobians.build_time == bl._JACOBIANS[key][4] < 60.0      # this build's time
    assert bl.casadi_jacobians(sol.theta, options, transformed) is not None and bl._JACOBIANS[key][4] == \
        bl.casadi_jacobians.build_time                                               # cached: not rebuilt
    dfdy, dfdp = fun_jac(t, Y, p)
    assert dfdy.shape == (6, 6, len(t)) and dfdp.shape == (6, 1, len(t))
    for j in range(6):
        hj = 1e-6 * max(1.0, np.max(np.abs(Y[j])))
        Yp, Ym = Y.copy(), Y.copy()
        Yp[j] += hj
        Ym[j] -= hj
        fd = (f(t, Yp, p) - f(t, Ym, p)) / (2 * hj)
        assert np.allclose(dfdy[:, j, :], fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(fd))), j
    fdp = (f(t, Y, p * (1 + 1e-6)) - f(t, Y, p * (1 - 1e-6))) / (2e-6 * p[0])
    assert np.allclose(dfdp[:, 0, :], fdp, rtol=1e-7)
    ya, yb = Y[:, 0], Y[:, -1]
    dya, dyb, dp = bc_jac(ya, yb, p)
    assert dya.shape == dyb.shape == (7, 6) and dp.shape == (7, 1) and not np.any(dp)
    for j in range(6):
        e = np.zeros(6)
        e[j] = 1e-6 * max(1.0, abs(ya[j]), abs(yb[j]))
        fa = (bc(ya + e, yb, p) - bc(ya - e, yb, p)) / (2 * e[j])
        fb = (bc(ya, yb + e, p) - bc(ya, yb - e, p)) / (2 * e[j])
        assert np.allclose(dya[:, j], fa, rtol=1e-5, atol=1e-8) and np.allclose(dyb[:, j], fb, rtol=1e-5, atol=1e-8)
    assert not np.any(dya[3:]) and not np.any(dyb[:3])       # rows 0-2 at the base, 3-6 at the top


# ---------------------------------------------------------------------------
# starting points
# ---------------------------------------------------------------------------
def test_start_from_a_solution_or_a_mesh_function(sol):
    fun, H = sol.fun, sol.H
    x, y, h = bl.start_nodes(sol)
    assert np.array_equal(x, fun.mesh) and np.allclose(y, fun(fun.mesh), rtol=1e-15) and h == H
    nodes = np.linspace(0.0, 1.0, 9)
    x, y, _ = bl.start_nodes(sol, OPTS, transformed=False, nodes=nodes)
    assert np.array_equal(x, nodes) and np.allclose(y, to_phys(fun(nodes)), rtol=1e-13)
    x, y, h = bl.start_nodes((fun, H), None, False)
    assert np.array_equal(x, fun.mesh) and np.allclose(y, to_phys(fun(fun.mesh)), rtol=1e-13) and h == H
    # a solution's states are in its solver's transformation: here a stand-in with physical states
    phys = MeshFunction(fun.mesh, fun.tau, to_phys(fun.Z), to_phys(fun.x_end[:, None])[:, 0])
    stub = SimpleNamespace(fun=phys, H=H, solver=SimpleNamespace(numerics=SimpleNamespace(transformed=False)))
    x, y, _ = bl.start_nodes(stub, OPTS, transformed=True)
    assert np.allclose(y, to_chi(phys(fun.mesh)), rtol=1e-12)
    no_solver = SimpleNamespace(fun=fun, H=H, solver=None)      # then the default: transformed states
    assert np.allclose(bl.start_nodes(no_solver, OPTS, True)[1], fun(fun.mesh), rtol=1e-15)
    with pytest.raises(ValueError, match="no solution"):
        bl.start_nodes(Solution.failure(sol.theta, sol.solver, "no_start", "nothing", 0.0))


def test_start_from_node_arrays_and_results():
    x = np.array([0.0, 0.25, 1.0])
    X = np.array([[1.0, 0.8, 0.0], [0.5, 1.0, 2.0], [0.55, 0.5, 0.1],
                  [0.1, -0.2, 0.3], [1e-3, 2e-3, 4e-3], [0.0, 1.0, 3.0]])       # physical states
    Y = to_chi(X)
    xs, ys, H = bl.start_nodes((x, Y, 5.0))            # default: transformed in and out, unchanged
    assert np.array_equal(xs, x) and np.allclose(ys, Y, rtol=1e-15) and H == 5.0
    _, yp, _ = bl.start_nodes((x, Y, 5.0), None, transformed=False)
    assert np.allclose(yp, X, rtol=1e-12)
    _, yt, _ = bl.start_nodes([x, X, 5.0], None, transformed=True, start_transformed=False)
    assert np.allclose(yt, Y, rtol=1e-12)
    _, same, _ = bl.start_nodes((x, X, 5.0), None, transformed=False, start_transformed=False)
    assert np.allclose(same, X, rtol=1e-15)
    nodes = np.array([0.0, 0.125, 0.5, 1.0])             # linear interpolation of the node arrays
    xs, ys, _ = bl.start_nodes((x, X, 5.0), None, False, nodes=nodes, start_transformed=False)
    assert np.array_equal(xs, nodes)
    assert np.allclose(ys[:, 1], 0.5 * (X[:, 0] + X[:, 1])) and np.allclose(ys[:, 2], X[:, 1] + (X[:, 2] - X[:, 1]) / 3)
    # a BaselineResult starts the next solve in its own state set
    res = bl.BaselineResult(theta=np.zeros(7), options=OPTS, transformed=False, tol=1e-6, jacobian="fd",
                            H=4.0, x=x, y=X)
    xs, ys, H = bl.start_nodes(res, OPTS, transformed=True)
    assert np.array_equal(xs, x) and np.allclose(ys, Y, rtol=1e-12) and H == 4.0
    with pytest.raises(ValueError, match="solve_bvp raised"):
        bl.start_nodes(bl.BaselineResult(theta=np.zeros(7), options=OPTS, transformed=True, tol=1e-6, jacobian="fd"))
    for bad in ({"x": x}, (x, X), (x, X, 1.0, 2.0), 3.0):
        with pytest.raises(TypeError, match="start must be"):
            bl.start_nodes(bad)


def test_hydrostatic_guess_formulas():
    theta = theta_vector(25, 4, 0.6, 0.5, math.pi / 3)
    th = math.radians(25)
    t, Y, H = bl.hydrostatic_guess(theta, n_nodes=11, nu0=0.55, u_base=0.5)
    assert np.allclose(t, np.linspace(0.0, 1.0, 11)) and Y.shape == (6, 11)
    X = to_phys(Y)                                           # transformed solver states
    p = 0.037 + 4 * math.cos(th) * (1.0 - t)                 # eq. (39) top pressure + the hold-up's weight
    phi = np.asarray(mdl.material_functions(np.full(11, 0.55), np.ones(11), p * math.tan(th), 0.6, 0.5, OPTS).phi)
    assert np.allclose(X[0], p * math.tan(th), rtol=1e-12)   # Coulomb S = p tan(theta)
    assert np.allclose(X[1], 0.5 * (1.0 + t), rtol=1e-12)    # u from u_base to 2 u_base
    assert np.allclose(X[2], 0.55, rtol=1e-12)
    assert np.all(X[3] == 0.0)                               # Q = 0
    assert np.allclose(X[4], p / phi, rtol=1e-12)            # T = p / (p/T)(nu0)
    assert np.allclose(X[5], 4 * t, rtol=1e-12, atol=0)      # V = hold-up t
    assert H == pytest.approx(4 / 0.55, rel=1e-14)           # H = hold-up / nu0
    t, Y, H = bl.hydrostatic_guess(theta)                    # the signature's defaults: 41 nodes, 0.58, u_base 1
    X = to_phys(Y)
    assert len(t) == 41 and np.allclose(X[2], 0.58) and np.allclose(X[1], 1.0 + t) and H == pytest.approx(4 / 0.58)


# ---------------------------------------------------------------------------
# quadrature and profiles
# ---------------------------------------------------------------------------
def _cubic_sol(t):
    t = np.atleast_1d(t)
    return np.vstack([5 + 0 * t, 1 + t + t ** 2 + t ** 3, 1.0 + 0 * t, -t, np.log(2.0) + 0 * t, 3 * t])


def test_depth_average_is_exact_for_a_cubic():
    x = np.array([0.0, 0.1, 0.35, 0.7, 1.0])
    assert bl._depth_average_u(_cubic_sol, x) == pytest.approx(1 + 1 / 2 + 1 / 3 + 1 / 4, rel=1e-14)


def test_profiles_on_grid_rules():
    res = bl.BaselineResult(theta=np.zeros(7), options=OPTS, transformed=True, tol=1e-6, jacobian="fd",
                            H=4.0, U=2.0, sol=_cubic_sol)
    prof = bl.profiles_on_grid(res)
    assert np.array_equal(prof["t"], np.linspace(0.0, 1.0, 201))          # default: 201 equispaced t
    assert prof["H"] == 4.0 and prof["U"] == 2.0 and np.allclose(prof["y_over_d"], 4.0 * prof["t"])
    prof = bl.profiles_on_grid(res, y=[-1.0, 1.0, 2.0, 6.0])              # y in diameters, clipped to [0, H]
    assert np.allclose(prof["t"], [0.0, 0.25, 0.5, 1.0]) and np.allclose(prof["y_over_d"], [0, 1, 2, 4])
    assert np.allclose(prof["nu"], NU_S * (1 - math.exp(-1.0))) and np.allclose(prof["T"], 2.0)
    assert np.allclose(prof["u"], 1 + prof["t"] + prof["t"] ** 2 + prof["t"] ** 3) and set(mdl.STATE_NAMES) <= set(prof)
    prof = bl.profiles_on_grid(res, t=[-0.5, 0.5, 1.5])
    assert np.allclose(prof["t"], [0.0, 0.5, 1.0])
    assert np.allclose(res.physical([-0.5, 2.0]), to_phys(_cubic_sol(np.array([0.0, 1.0]))))
    with pytest.raises(ValueError, match="no solution"):
        bl.profiles_on_grid(bl.BaselineResult(theta=np.zeros(7), options=OPTS, transformed=True, tol=1e-6,
                                              jacobian="fd", message="boom"))


def test_profiles_of_a_collocation_solution(sol):
    prof = bl.profiles_on_grid(sol, y=[0.0, sol.H / 2, 2 * sol.H])
    assert np.allclose(prof["t"], [0.0, 0.5, 1.0]) and prof["H"] == sol.H and prof["U"] == sol.U
    assert np.allclose(prof["nu"], to_phys(sol.fun(prof["t"]))[2], rtol=1e-14)


# ---------------------------------------------------------------------------
# scipy_solve's outcomes
# ---------------------------------------------------------------------------
def test_a_real_solve_meets_its_tolerance(sol):
    res = bl.scipy_solve(sol.theta, None, sol, tol=1e-4, jacobian="casadi")
    assert res.success and res.status == 0 and res.message
    # solve_bvp's tol bounds the RMS residual of every interval (module docstring)
    assert 0.0 < res.max_rms_residual <= 1e-4 and res.n_nodes == len(res.x) >= len(sol.fun.mesh)
    assert res.niter >= 1 and 0.0 < res.wall_time_s < 30.0
    assert res.extra["jacobian_build_time_s"] == bl.casadi_jacobians.build_time
    assert abs(res.H / sol.H - 1) < 1e-4 and abs(res.U / sol.U - 1) < 1e-3
    assert res.summary()["tol"] == 1e-4 and res.summary()["jacobian"] == "casadi"
    with pytest.raises(ValueError, match="jacobian must be"):
        bl.scipy_solve(sol.theta, None, sol, jacobian="exact")


def test_an_exception_inside_solve_bvp_is_reported():
    theta = theta_vector(22, 3, 0.6, 0.5, math.pi / 3)
    x = np.array([0.0, 0.5, 0.4, 1.0])                  # not increasing: solve_bvp raises ValueError
    res = bl.scipy_solve(theta, None, (x, np.ones((6, 4)), 5.0))
    assert res.status == -1 and res.success is False and res.sol is None and res.x is None
    assert res.message.startswith(bl.STATUS_MESSAGES[-1] + ": ValueError")
    assert res.niter == 0 and res.n_nodes == 0 and 0.0 <= res.wall_time_s < 5.0 and math.isnan(res.H)
    # solve_bvp's codes 0-3 and the two added here
    assert set(bl.STATUS_MESSAGES) == {0, 1, 2, 3, 4, -1}
    for code, word in ((0, "converged"), (1, "nodes"), (2, "singular"), (3, "bc_tol"), (4, "non-physical"),
                       (-1, "exception")):
        assert word in bl.STATUS_MESSAGES[code]


def _fake_solve_bvp(monkeypatch, Xphys, H=0.5, success=True, status=0, warn=False):
    """solve_bvp replaced by a stand-in returning physical states Xphys on 5 nodes (transformed=False)."""
    calls = []

    def fake(fun, bc, x, y, p=None, **kw):
        calls.append(dict(kw, p=p, x=x, y=y))
        if warn:
            warnings.warn("overflow in the stand-in", RuntimeWarning)
        xs = np.linspace(0.0, 1.0, Xphys.shape[1])

        def s(t):
            return np.vstack([np.interp(t, xs, row) for row in Xphys])
        return SimpleNamespace(status=status, message="stand-in message", niter=3, x=xs, y=Xphys, sol=s,
                               p=np.array([H]), rms_residuals=np.array([1e-7, 3e-7, 2e-7, 0.0]), success=success)
    monkeypatch.setattr(bl, "solve_bvp", fake)
    return calls


GOOD = np.array([[1.0, 0.8, 0.6, 0.4, 0.2],         # S
                 [0.5, 0.6, 0.7, 0.8, 0.9],         # u
                 [0.58, 0.5, 0.3, 0.1, 0.01],       # nu in (0, 0.60)
                 [-1.0, -0.5, 0.0, 1.0, 2.0],       # Q of either sign
                 [0.01, 0.02, 0.05, 0.1, 0.5],      # T > 0 (below 1)
                 [0.0, 0.5, 1.0, 1.5, 2.0]])        # V from 0 to the hold-up
THETA = theta_vector(22, 2, 0.6, 0.5, math.pi / 3)
START = (np.linspace(0.0, 1.0, 5), GOOD, 0.5)


def test_solve_bvp_gets_the_documented_arguments_and_a_physical_success(monkeypatch):
    calls = _fake_solve_bvp(monkeypatch, GOOD)
    res = bl.scipy_solve(THETA, None, START, transformed=False, start_transformed=False)
    assert res.success is True and res.status == 0 and res.message == "stand-in message"
    assert res.H == 0.5 and res.niter == 3 and res.n_nodes == 5 and res.max_rms_residual == 3e-7
    assert res.U == pytest.approx(0.7, rel=1e-12)          # int of the piecewise-linear u, 0.5 .. 0.9
    kw = calls[0]
    assert kw["tol"] == 1e-6 and kw["max_nodes"] == 20000 and kw["bc_tol"] is None and kw["verbose"] == 0
    assert list(kw["p"]) == [0.5] and "fun_jac" not in kw and np.allclose(kw["y"], GOOD)
    res = bl.scipy_solve(THETA, None, START, start_transformed=False)    # default: transformed states
    assert res.transformed is True and np.allclose(calls[1]["y"], to_chi(GOOD))
    bl.scipy_solve(THETA, None, START, transformed=False, start_transformed=False, jacobian="casadi",
                   tol=1e-5, bc_tol=1e-4, max_nodes=99, verbose=2)
    kw = calls[2]
    assert callable(kw["fun_jac"]) and callable(kw["bc_jac"])
    assert (kw["tol"], kw["bc_tol"], kw["max_nodes"], kw["verbose"]) == (1e-5, 1e-4, 99, 2)


def test_warnings_inside_solve_bvp_stay_inside(monkeypatch):
    _fake_solve_bvp(monkeypatch, GOOD, warn=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                     # a warning that escaped would be an exception
        res = bl.scipy_solve(THETA, None, START, transformed=False, start_transformed=False)
    assert res.success and res.status == 0


@pytest.mark.parametrize("where, value, why", [
    ((2, 1), 0.6, "nu outside"),          # nu must stay below nu_singular = 0.60
    ((2, 4), 0.0, "nu outside"),          # ... and above 0
    ((4, 2), 0.0, "nu outside"),          # T > 0
    ((4, 3), -0.1, "nu outside"),
    ((1, 2), math.nan, "NaN or inf"),
    (None, 0.0, "nu outside"),            # H = 0
])
def test_a_non_physical_success_is_status_4(monkeypatch, where, value, why):
    X = GOOD.copy()
    H = 0.5
    if where is None:
        H = value
    else:
        X[where] = value
    _fake_solve_bvp(monkeypatch, X, H=H)
    res = bl.scipy_solve(THETA, None, START, transformed=False, start_transformed=False)
    assert res.success is False and res.status == 4
    assert res.message.startswith(bl.STATUS_MESSAGES[4]) and "stand-in message" in res.message and why in res.message


def test_solve_bvp_failures_keep_their_own_status(monkeypatch):
    bad = GOOD.copy()
    bad[2, 0] = 0.7
    for X in (GOOD, bad):                 # physical or not: scipy's failure is what is reported
        _fake_solve_bvp(monkeypatch, X, success=False, status=1)
        res = bl.scipy_solve(THETA, None, START, transformed=False, start_transformed=False)
        assert res.success is False and res.status == 1 and res.message == "stand-in message"
