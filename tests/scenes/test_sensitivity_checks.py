"""Checks of kinetic_bvp/scenes/incline/sensitivity.py against its documented behaviour (module and function
docstrings, docs/fit.md "Sensitivities", docs/numerics.md), written for the mutation run of issue 17.

* the quadrature of :func:`depth_integrals` / :func:`velocity_segments` on hand-made decision
  vectors whose integrals are known in closed form (U = int_0^1 u dt, q = H int_0^1 u nu dt);
* the refusals of :func:`mesh_jacobian` / :func:`theta_jacobian` (ValueError when the root is not
  recovered or the case is not converged);
* the eq. (14) chain rule for e_n and beta_0, with d e_eff / d e_n derived by hand from eq. (14);
* the layout of the summary block (derivatives[Y][X] = dY/dX, None without the true restitutions).
"""
import copy
import math
import time

import numpy as np
import pytest
from scipy.integrate import quad

from kinetic_bvp.scenes.incline import problem as inc
from kinetic_bvp.physics import model as mdl
from kinetic_bvp.scenes.incline import sensitivity as sens
from kinetic_bvp.bvp.mesh import MeshFunction
from kinetic_bvp.physics.constitutive import effective_restitution
from kinetic_bvp.scenes.incline.solver import InclineSolver

NU_SINGULAR = 0.6            # nu_singular of the default ModelOptions (docs/numerics.md: nu = 0.60 (1 - e^-chi))
BETA0 = 0.25


def _normal_for_effective(e_eff, beta0):
    """e_n with effective_restitution(e_n, beta0) = e_eff: eq. (14) solved for e_n by hand,
    e_n^2 = e_eff^2 + 4 [b - b^2 (1 + 5(1+beta0)/(14 - 5(1+beta0)))], b = (1 + beta0)/7."""
    b = (1.0 + beta0) / 7.0
    return math.sqrt(e_eff ** 2 + 4.0 * (b - b * b * (1.0 + 5.0 * (1.0 + beta0) / (14.0 - 5.0 * (1.0 + beta0)))))


from test_sensitivity import case25, solver  # noqa: E402,F401  (the same 25 deg, hold-up 6 case)
import _independent as ind


# ---------------------------------------------------------------------------
# the quadrature on hand-made decision vectors
# ---------------------------------------------------------------------------
MESH = np.array([0.0, 0.1, 0.3, 0.6, 1.0])          # non-uniform, so a shifted node map shows
XS = np.array([3.0, 2.0, 0.5, 4.0, 1.5, 5.0])       # distinct state scales (S, u, nu/chi, Q, T, V)
H_PHYS, H_SCALE = 7.0, 3.5                          # the scaled H entry is 2


def u_exact(t):
    return 1.0 + t * t                              # degree 2 <= K = 3: the collocation polynomial is exact


def nu_linear(t):
    return 0.3 + 0.2 * t


def chi_linear(t):
    return 0.5 + 1.5 * t


@pytest.fixture(scope="module")
def col4(solver):
    return solver.collocation(len(MESH) - 1)


def _w(col, third_state):
    """Scaled decision vector with u = 1 + t^2, the third state given, the others distinct constants."""
    tn = np.append((MESH[:-1, None] + np.diff(MESH)[:, None] * col.tau[None, :]).ravel(), 1.0)
    X = np.vstack([np.full_like(tn, 11.0), u_exact(tn), third_state(tn), np.full_like(tn, -13.0),
                   np.full_like(tn, 17.0), np.full_like(tn, 19.0)])
    return col.encode(X, [H_PHYS], XS, np.array([H_SCALE]))


def _evaluate(col, w, transformed):
    H, U, q = sens.depth_integrals(col, w, np.diff(MESH), XS, np.array([H_SCALE]), NU_SINGULAR, transformed)
    return float(H), float(U), float(q)


def test_depth_integrals_physical_states(col4):
    H, U, q = _evaluate(col4, _w(col4, nu_linear), transformed=False)
    assert H == pytest.approx(H_PHYS, rel=1e-14)
    # U = int_0^1 (1 + t^2) dt = 4/3; q = H int_0^1 (1 + t^2)(0.3 + 0.2 t) dt = H (0.3 + 0.1 + 0.1 + 0.05)
    assert U == pytest.approx(4.0 / 3.0, rel=1e-13)
    assert q == pytest.approx(H_PHYS * 0.55, rel=1e-13)


def test_depth_integrals_transformed_states(col4):
    # with transformed states the third state is chi and nu = nu_singular (1 - exp(-chi)) (module docstring
    # of incline / docs/numerics.md); reference by scipy's adaptive quadrature of the exact integrand
    H, U, q = _evaluate(col4, _w(col4, chi_linear), transformed=True)
    ref = quad(lambda t: u_exact(t) * NU_SINGULAR * (1.0 - math.exp(-chi_linear(t))), 0.0, 1.0,
               epsabs=0, epsrel=1e-13)[0]
    assert U == pytest.approx(4.0 / 3.0, rel=1e-13)
    assert q == pytest.approx(H_PHYS * ref, rel=1e-9)     # chi is linear: its interpolant is exact


def test_depth_integrals_with_symbolic_mesh_and_scales(col4):
    # "h, xs and ps may be numbers or symbols": the same numbers through CasADi symbols
    import casadi as ca
    w = ca.MX.sym("w", col4.n_w)
    h, xs, ps = ca.MX.sym("h", col4.N), ca.MX.sym("xs", 6), ca.MX.sym("ps", 1)
    f = ca.Function("f", [w, h, xs, ps], list(sens.depth_integrals(col4, w, h, xs, ps, NU_SINGULAR, False)))
    out = [float(v) for v in f(_w(col4, nu_linear), np.diff(MESH), XS, [H_SCALE])]
    assert out == pytest.approx([H_PHYS, 4.0 / 3.0, H_PHYS * 0.55], rel=1e-13)


def test_velocity_segments_are_the_interval_integrals_of_u(col4):
    # "int of u over each mesh interval in t (1 x N, sums to U)": int_a^b (1 + t^2) dt = (b - a) + (b^3 - a^3)/3
    seg = np.array(sens.velocity_segments(col4, _w(col4, nu_linear), np.diff(MESH), XS)).ravel()
    a, b = MESH[:-1], MESH[1:]
    assert seg == pytest.approx((b - a) + (b ** 3 - a ** 3) / 3.0, rel=1e-13)
    assert seg.sum() == pytest.approx(4.0 / 3.0, rel=1e-13)


# ---------------------------------------------------------------------------
# the cached functions and the refusals
# ---------------------------------------------------------------------------
def test_functions_are_built_once_per_collocation(col4):
    s = InclineSolver(ind.smoothed_options())                              # a fresh collocation object: not in the cache yet
    col = s.collocation(3)
    t0 = time.perf_counter()
    funs = sens._functions(s, col)
    elapsed = time.perf_counter() - t0
    assert 0.0 <= funs["build_time"] <= elapsed       # a duration, measured inside the call
    assert sens._functions(s, col) is funs            # "(cached)"
    # the Newton correction, the integrals and their theta-Jacobian in one function (docs/fit.md)
    assert funs["F"].size_out(1) == (3, 1) and funs["F"].size_out(2) == (3, col.bvp.n_theta)


def test_a_mesh_function_that_is_not_a_root_is_refused(solver, case25):
    fun = case25.fun
    moved = MeshFunction(fun.mesh, fun.tau, fun.Z * (1 + 1e-3), fun.x_end * (1 + 1e-3))
    with pytest.raises(ValueError, match="not recovered"):
        sens.mesh_jacobian(solver, moved, case25.H, case25.theta)
    # a solution farther off, and one on which the system cannot even be evaluated: reported as the
    # same ValueError (the docstring's), not as CasADi's RuntimeError
    far = MeshFunction(fun.mesh, fun.tau, fun.Z * 1.3, fun.x_end * 1.3)
    with pytest.raises(ValueError, match="not recovered"):
        sens.mesh_jacobian(solver, far, case25.H, case25.theta)
    broken = MeshFunction(fun.mesh, fun.tau, fun.Z * np.nan, fun.x_end)
    with pytest.raises(ValueError, match="not recovered"):
        sens.mesh_jacobian(solver, broken, case25.H, case25.theta)


def test_an_unverified_solution_with_a_polynomial_is_refused(case25):
    sol = copy.copy(case25)
    sol.converged, sol.outcome = False, "not_verified"      # has a fun, but is not converged
    with pytest.raises(ValueError, match="not converged"):
        sens.theta_jacobian(sol)
    block = sens.sensitivities(sol)
    assert block["available"] is False and "not_verified" in block["message"]


# ---------------------------------------------------------------------------
# the summary block
# ---------------------------------------------------------------------------
def test_block_layout_and_eq14_chain_rule(case25):
    e = float(case25.theta[mdl.PARAMETER_NAMES.index("restitution")])
    en = _normal_for_effective(e, BETA0)
    assert float(effective_restitution(en, BETA0)) == pytest.approx(e, rel=1e-12)   # the inversion is right
    block = sens.sensitivities(case25, {"normal_restitution": en, "tangential_restitution": BETA0})
    vals, J, shift = sens.theta_jacobian(case25)
    assert block["available"] is True and block["method"] == sens.METHOD
    assert block["values"] == pytest.approx({"H_over_d": case25.H, "U_over_sqrt_gd": case25.U,
                                             "flow_rate": case25.flow_rate}, rel=1e-12)
    assert block["mesh_intervals"] == case25.fun.N and 0.0 <= block["root_shift"] < 1e-9
    assert 0.0 <= block["wall_time_s"] < 5.0
    # eq. (14): e_eff^2 = e_n^2 - 4 (terms in beta_0 only), so d e_eff / d e_n = e_n / e_eff
    de_den = en / e
    h = 1e-6                                        # d e_eff / d beta_0 by central differences of eq. (14)
    de_db0 = (float(effective_restitution(en, BETA0 + h)) - float(effective_restitution(en, BETA0 - h))) / (2 * h)
    for qi, qname in enumerate(sens.QUANTITIES):
        d = block["derivatives"][qname]
        for k, pname in enumerate(mdl.PARAMETER_NAMES):
            if pname == "inclination_rad":
                assert d["inclination_deg"] == pytest.approx(J[qi, k] * math.pi / 180.0, rel=1e-14)
                assert "inclination_rad" not in d
            else:
                assert d[pname] == J[qi, k]
        assert d["normal_restitution"] == pytest.approx(d["restitution"] * de_den, rel=1e-10)
        assert d["tangential_restitution"] == pytest.approx(d["restitution"] * de_db0, rel=1e-7)
    assert "through eq. (14)" in block["units"]["normal_restitution"]
    assert "through eq. (14)" in block["units"]["tangential_restitution"]


@pytest.mark.parametrize("case", [None, {"normal_restitution": 0.9}, {"tangential_restitution": 0.1}])
def test_true_restitutions_need_both_entries(case25, case):
    # "With case giving normal_restitution and tangential_restitution ... otherwise those entries are None"
    block = sens.sensitivities(case25, case)
    assert block["available"] is True
    for qname in sens.QUANTITIES:
        d = block["derivatives"][qname]
        assert d["normal_restitution"] is None and d["tangential_restitution"] is None
        assert math.isfinite(d["restitution"])
    assert block["units"]["normal_restitution"].startswith("not available")
