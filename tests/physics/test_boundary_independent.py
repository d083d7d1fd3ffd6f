"""Independent tests of the boundary conditions (36)-(41) (issue 17, items 1 and 7).

Source of every expected value (none is taken from the package's own output):

* the printed forms of (36)-(41) and of B, h, D after (37)-(38), typed again as sympy
  expressions in ``tests/_independent.py`` (which does not import the package), with
  NOTES.md's reading of (39) (rho = rho_s nu, so p = 0.037 rho_s g d at the top);
* closed forms derived here by sympy from those printed forms: the psi -> 0 expansion
  f = 2/psi^2 - 5 sqrt(2) B F/(2J) + O(psi^2), h = 2/(1 + cos psi), the G -> infinity
  limit of B;
* an independent kinetic calculation: the energy a Maxwellian gas loses at a flat wall
  (half-range integral), for the flat-wall limit of D;
* for the solved case, the depth integral of the energy balance (33) by Gauss-Legendre
  quadrature of the solution's profiles with the independent Gamma of eq. (16), and the
  independent D of (38) -- not the package's residual functions.

Tolerances (derived where used):

* ``RTOL = 1e-12`` for the same real function evaluated in double precision two ways:
  about 20 operations of 1.1e-16 each, amplified by at most ~1e2 by the cancellation in
  the denominator h - cos(psi) of (37) (for psi >= 0.2 it is >= 0.01 against terms of
  order 1); 1e-12 leaves a factor ~50 while a wrong coefficient changes values by > 1e-3.
* model-level residuals (``model.base_residuals``, ``model.top_residuals``) at a state built
  to satisfy the independent conditions: ``RTOL_MODEL = 1e-11``; the residuals are
  differences of O(1) dimensionless numbers built from the blended material functions
  (tanh blend, rational functions of G with G up to ~100), ~1e2 operations.
"""
from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import sympy as sp

import _independent as ind
from kinetic_bvp.physics import boundary as bc
from kinetic_bvp.scenes.incline import problem as inc
from kinetic_bvp.physics import model as mdl

RTOL = 1e-12
RTOL_MODEL = 1e-11

J_, F_, B_, G_, p_, T_, S_, u_, Q_ = sp.symbols("J F B G p T S u Q", positive=True)
PSI, E, TH = ind.psi, ind.e, ind.theta


@pytest.fixture
def rng():
    return np.random.default_rng(1717)


def _ref(expr, syms, points, digits=30):
    """Evaluate a sympy expression at points (list of tuples) with `digits` significant digits."""
    return np.array([float(sp.N(expr.subs(dict(zip(syms, pt))), digits)) for pt in points])


def _casadi(fun, points):
    """Evaluate a package function on CasADi SX scalars (its symbolic path), at points."""
    n = len(points[0])
    xs = [ca.SX.sym(f"a{i}") for i in range(n)]
    f = ca.Function("f", xs, [fun(*xs)])
    return np.array([float(f(*pt)) for pt in points])


# ===========================================================================
# (37): the slip coefficient f, and B with its 5/(8G) term
# ===========================================================================
def test_slip_coefficient_f_is_the_printed_eq37(rng):
    """bc.base_slip_coefficient == f of the printed (37), on numpy and on CasADi SX.

    Independent source: the printed formula typed in sympy (``_independent.f_eq37``),
    evaluated to 30 digits, and a rearranged form proved equal by sympy (with
    2(1 - cos)/sin^2 = 2/(1 + cos), the denominator is (1 - cos)(2 + cos)/(1 + cos)).
    """
    f_printed = ind.f_eq37(J_, F_, B_, PSI)
    c = sp.cos(PSI)
    f_rearranged = (3 * (1 + c) * (2 ** sp.Rational(3, 2) * J_ - 5 * F_ * (1 + B_) * sp.sin(PSI) ** 2)
                    / (2 ** sp.Rational(5, 2) * J_ * (1 - c) * (2 + c)) + 5 * F_ / (sp.sqrt(2) * J_))
    assert sp.simplify(sp.trigsimp(f_printed - f_rearranged)) == 0
    pts = [tuple(rng.uniform(lo, hi) for lo, hi in ((0.6, 5.0), (0.8, 3.0), (0.19, 1.0), (0.2, 1.5)))
           for _ in range(25)]
    ref = _ref(f_rearranged, (J_, F_, B_, PSI), pts)
    # scale: the sum of the magnitudes of the two terms of (37) (f itself can pass through 0)
    scale = _ref(sp.Abs(f_rearranged - 5 * F_ / (sp.sqrt(2) * J_)) + 5 * F_ / (sp.sqrt(2) * J_),
                 (J_, F_, B_, PSI), pts)
    got = np.array([bc.base_slip_coefficient(*pt) for pt in pts])
    got_ca = _casadi(bc.base_slip_coefficient, pts)
    assert np.max(np.abs(got - ref) / scale) < RTOL
    assert np.max(np.abs(got_ca - ref) / scale) < RTOL


def test_B_has_its_5_over_8G_term_and_its_large_G_limit(rng):
    """B = [1 + 5/(8G)] pi/(2^1/2 12) (after 37); leading_order is its G -> infinity limit.

    Independent source: the printed B in sympy; the limit by sympy.  The difference
    B(G) - B(infinity) = 5 pi/(96 2^1/2 G) pins the coefficient 5/8 itself.
    """
    B_printed = ind.B_base(G_)
    B_inf = sp.limit(B_printed, G_, sp.oo)
    assert sp.simplify(B_inf - sp.pi / (12 * sp.sqrt(2))) == 0
    G = rng.uniform(0.05, 200.0, 30)
    ref = _ref(B_printed, (G_,), [(g,) for g in G])
    got = np.array([bc.base_B(g) for g in G])
    assert np.max(np.abs(got / ref - 1)) < RTOL
    assert np.max(np.abs(_casadi(bc.base_B, [(g,) for g in G]) / ref - 1)) < RTOL
    assert abs(bc.base_B(G[0], leading_order=True) / float(B_inf) - 1) < RTOL
    # the 1/G term itself, relative to its own size (not swamped by the constant part)
    diff = got - float(B_inf)
    assert np.max(np.abs(diff * G / float(5 * sp.pi / (96 * sp.sqrt(2))) - 1)) < 1e-9


def test_h_and_base_dissipation_D_of_eq38(rng):
    """h = 2(1 - cos psi)/sin^2 psi = 2/(1 + cos psi) and D = (2/pi)^1/2 p T^1/2 h (1 - e).

    Independent source: the printed forms in sympy, 30 digits; the identity by sympy.
    """
    assert sp.simplify(ind.h_eq38(PSI) - 2 / (1 + sp.cos(PSI))) == 0
    psi = rng.uniform(0.2, 1.5, 20)
    assert np.max(np.abs(np.array([bc.base_h(x) for x in psi]) * (1 + np.cos(psi)) / 2 - 1)) < RTOL
    pts = [(rng.uniform(0.01, 20), rng.uniform(1e-3, 2), rng.uniform(0.3, 0.99), rng.uniform(0.2, 1.5))
           for _ in range(20)]
    D = ind.D_eq38(p_, T_, PSI, E)
    ref = _ref(D, (p_, T_, E, PSI), pts)
    got = np.array([bc.base_dissipation(*pt) for pt in pts])
    assert np.max(np.abs(got / ref - 1)) < RTOL
    assert np.max(np.abs(_casadi(bc.base_dissipation, pts) / ref - 1)) < RTOL


def test_base_residual_functions_of_eq36_and_eq38(rng):
    """(36) and (38) residuals: zero at the printed relations, and linear with the right slope.

    Independent source: u = (pi/2)^1/2 f S/p T^1/2 (36) and Q = S u - D (38) computed here;
    a perturbation du of u must give du/T^1/2, a perturbation dQ must give -dQ/(p T^1/2)
    (the documented scaling of the residuals; a sign or scaling slip fails).
    """
    for _ in range(20):
        S, p, T, f, D = (rng.uniform(0.01, 3), rng.uniform(0.01, 3), rng.uniform(1e-3, 2),
                         rng.uniform(0.5, 5), rng.uniform(0.0, 1))
        u = math.sqrt(math.pi / 2) * f * S / p * math.sqrt(T)
        assert abs(bc.base_slip_residual(u, T, S, p, f)) < RTOL * (u / math.sqrt(T))
        du = 1e-3 * u
        assert abs(bc.base_slip_residual(u + du, T, S, p, f) / (du / math.sqrt(T)) - 1) < 1e-9
        Q = S * u - D
        scale = (abs(S * u) + abs(Q) + D) / (p * math.sqrt(T))
        assert abs(bc.base_energy_residual(S, u, Q, D, p, T)) < RTOL * scale
        dQ = 1e-3 * (abs(Q) + D + 1e-3)
        got = bc.base_energy_residual(S, u, Q + dQ, D, p, T)
        assert abs(got / (-dQ / (p * math.sqrt(T))) - 1) < 1e-8


# ===========================================================================
# The base conditions as the model applies them: which G, F, B at which nu
# ===========================================================================
BASE_POINTS = [0.30, 0.45, 0.485, 0.49, 0.495, 0.53, 0.58]


@pytest.mark.parametrize("base_dense", ["leading", "full"])
@pytest.mark.parametrize("e,psi", [(0.6, math.pi / 3), (0.85, 1.0)])
def test_model_base_residuals_use_the_branch_G_at_the_base(base_dense, e, psi):
    """model.base_residuals vanish at a base state built from the independent (36)-(38).

    The state: S, nu, T chosen; u from (36) with f of (37), Q from (38), with J, F, B of
    the branch the base volume fraction is in -- Carnahan-Starling G in B and F below 0.49,
    the dense G above (F = (1+e)/2 and B without 5/(8G) for "leading", both 1/G terms with
    the dense G for "full"), blended by the documented tanh of width 0.01 in between --
    from ``_independent`` (no package formula).  V(0) = 0.
    Can fail: at nu = 0.30 a base built with the dense G in B and F (the bug "the dilute
    base uses the dense G") must give a slip residual above 1e-3; asserted below.
    """
    opts = ind.smoothed_options(base_dense=base_dense)
    model = ind.numeric_model(base_dense)
    theta = inc.theta_vector(25.0, 10.0, e, 0.5, psi)
    th = float(theta[0])
    for nu0 in BASE_POINTS:
        T0 = 0.05
        S0 = 0.47 * model["mat"](nu0, T0, 1.0, e, 0.5)["p"]      # S/p ~ tan(25 deg)
        u0, Q0 = model["base"](nu0, T0, S0, th, e, 0.5, psi)
        r = mdl.base_residuals(np.array([S0, u0, nu0, Q0, T0, 0.0]), theta, opts)
        scale = u0 / math.sqrt(T0)
        assert abs(r[0]) < RTOL_MODEL * scale, (nu0, r)
        assert abs(r[1]) < RTOL_MODEL * (abs(S0 * u0) + abs(Q0)) / (model["mat"](nu0, T0, S0, e, 0.5)["p"]
                                                                      * math.sqrt(T0)), (nu0, r)
        assert r[2] == 0.0
    # the contrast: the dilute base computed with the dense G (and F, B from it)
    G_t = 0.63 * 0.30 / (0.60 - 0.30)
    J_d = float(ind.J_eq5(ind.G_dilute(sp.Float(0.30))).subs(ind.e, e))
    F_wrong = (1 + e) / 2 + 1 / (4 * G_t)
    B_wrong = (1 + 5 / (8 * G_t)) * math.pi / (12 * math.sqrt(2))
    p0 = model["mat"](0.30, 0.05, 1.0, e, 0.5)["p"]
    f_wrong = float(ind.f_eq37(J_d, F_wrong, B_wrong, psi))
    u_wrong = math.sqrt(0.05) * math.sqrt(math.pi / 2) * f_wrong * 0.47
    r = mdl.base_residuals(np.array([0.47 * p0, u_wrong, 0.30, 0.0, 0.05, 0.0]), theta, opts)
    assert abs(r[0]) > 1e-3 * u_wrong / math.sqrt(0.05)


# ===========================================================================
# (39)-(41): the free surface
# ===========================================================================
def test_top_condition_functions_eq39_to_41(rng):
    """p_top = 0.037 rho_s g d (39, rho = rho_s nu), S/p = tan(theta) (40), Q = -p T^1/2 tan^2 (41).

    Independent source: the printed forms; the scaling of (39) in each of rho_s, g, d.
    """
    for _ in range(10):
        rho_s, g, d = rng.uniform(0.5, 3, 3)
        assert abs(bc.top_pressure(rho_s, g, d) / (0.037 * rho_s * g * d) - 1) < RTOL
        assert abs(bc.top_pressure(rho_s, g, d, coefficient=0.05) / (0.05 * rho_s * g * d) - 1) < RTOL
        p, T, th = rng.uniform(0.01, 2), rng.uniform(1e-3, 2), rng.uniform(0.2, 0.7)
        assert abs(bc.top_shear_residual(p * math.tan(th), p, th)) < RTOL
        assert abs(bc.top_shear_residual(1.01 * p * math.tan(th), p, th) / (0.01 * math.tan(th)) - 1) < 1e-9
        q = -p * math.sqrt(T) * math.tan(th) ** 2
        assert abs(bc.top_energy_flux(p, T, th) / q - 1) < RTOL
        assert abs(bc.top_energy_flux(p, T, th, coefficient=0.7) / (0.7 * q) - 1) < RTOL
    pts = [(rng.uniform(0.01, 2), rng.uniform(1e-3, 2), rng.uniform(0.2, 0.7)) for _ in range(10)]
    ref = np.array([-p * math.sqrt(T) * math.tan(th) ** 2 for p, T, th in pts])
    assert np.max(np.abs(_casadi(bc.top_energy_flux, pts) / ref - 1)) < RTOL


@pytest.mark.parametrize("p_top,coef", [(0.037, 1.0), (0.05, 0.7)])
def test_model_top_residuals_vanish_at_the_independent_top_state(p_top, coef):
    """model.top_residuals == 0 at the state that satisfies (39)-(41) and V(H) = hold-up.

    Independent source: T_top = p_top / Phi(nu_top) with the independent p/T of eq. (2)
    (dilute, Carnahan-Starling), (15) (dense) or their blend; S = p tan(theta), Q = -coef p T^1/2
    tan^2(theta).  Can fail: the same state with the (39) coefficient changed by 1 % gives
    a pressure residual of 1 %.
    """
    opts = ind.smoothed_options()
    model = ind.numeric_model()
    theta = inc.theta_vector(27.0, 8.0, 0.6, 0.5, math.pi / 3, top_pressure=p_top, top_flux_coefficient=coef)
    th = float(theta[0])
    for nu_top in (0.05, 0.25, 0.45, 0.49, 0.52, 0.57):
        phi = model["mat"](nu_top, 1.0, 0.0, 0.6, 0.5)["phi"]
        T = p_top / phi
        x = np.array([p_top * math.tan(th), 3.0, nu_top, -coef * p_top * math.sqrt(T) * math.tan(th) ** 2, T, 8.0])
        r = mdl.top_residuals(x, theta, opts)
        assert np.max(np.abs(r)) < RTOL_MODEL, (nu_top, r)
        r_wrong = mdl.top_residuals(x, inc.theta_vector(27.0, 8.0, 0.6, 0.5, math.pi / 3, 1.01 * p_top, coef),
                                    opts)
        assert abs(abs(r_wrong[0]) - 0.01 / 1.01) < 1e-9


# ===========================================================================
# Limits: psi -> 0 (unbounded slip, flat wall), e -> 1
# ===========================================================================
def test_slip_is_unbounded_as_psi_goes_to_zero():
    """f psi^2 -> 2 and the slip ratio u/T^1/2 -> +infinity as psi -> 0 (flat, frictionless wall).

    Independent source: sympy's series of the printed (37),
    f = 2/psi^2 + c0 + c2 psi^2 + O(psi^4), c0 = -5 sqrt(2) B F/(2J).
    Tolerance at psi on f psi^2: 2 |c2| psi^4 (the first neglected term, times 2 for the
    O(psi^6) rest) plus the rounding of the printed form: cos(psi) carries an absolute error
    eps/2, so 1 - cos(psi) ~ psi^2/2 and h carry eps/psi^2, and the denominator
    h - cos(psi) ~ 3 psi^2/4 then a relative error (4/3) eps/psi^4; times 2 (f psi^2 ~ 2) and
    a factor 4 of headroom: 11 eps/psi^4.  Checked down to psi = 0.01 (rounding 2.4e-7);
    below that only the growth is checked.
    """
    series = sp.series(ind.f_eq37(J_, F_, B_, PSI), PSI, 0, 4).removeO()
    assert sp.simplify(series.coeff(PSI, -2) - 2) == 0
    c0 = sp.simplify(series.coeff(PSI, 0))
    c2 = sp.simplify(series.coeff(PSI, 2))
    assert sp.simplify(c0 + 5 * sp.sqrt(2) * B_ * F_ / (2 * J_)) == 0
    # the dense base at e = 0.6 (J of the dense branch, F = (1+e)/2, B without 5/(8G))
    vals = {J_: float(ind.J_DENSE.subs(E, 0.6)), F_: 0.8, B_: math.pi / (12 * math.sqrt(2))}
    c0n, c2n = float(c0.subs(vals)), float(c2.subs(vals))
    last = 0.0
    eps = np.finfo(float).eps
    for psi in (0.3, 0.1, 3e-2, 1e-2, 3e-3, 1e-3, 1e-4):
        f = bc.base_slip_coefficient(vals[J_], vals[F_], vals[B_], psi)
        if psi >= 1e-2:
            tol = 2 * abs(c2n) * psi ** 4 + 11 * eps / psi ** 4
            assert abs(f * psi ** 2 - (2 + c0n * psi ** 2)) < tol, (psi, f)
        assert f > last                     # grows monotonically as psi decreases
        last = f
    assert last > 1e8                       # 2/psi^2 = 2e8 at psi = 1e-4
    # through the model: the slip ratio u/T^1/2 that zeroes (36) diverges, with the sign of S/p
    # (dense base, nu = 0.55: the blend weight is 1 - 1e-26, so J, F, B are the dense ones above)
    opts = ind.smoothed_options()
    S0, nu0, T0 = 2.0, 0.55, 0.04
    p0 = ind.numeric_model()["mat"](nu0, T0, S0, 0.6, 0.5)["p"]
    last = 0.0
    for psi in (0.5, 0.1, 0.03, 0.01):
        r0 = mdl.base_residuals(np.array([S0, 0.0, nu0, 0.1, T0, 0.0]),
                                inc.theta_vector(25.0, 10.0, 0.6, 0.5, psi), opts)[0]
        k = -r0                              # residual = u/T^1/2 - k, so at u = 0 it is -k
        assert k > last > -1.0
        last = k
        k_series = math.sqrt(math.pi / 2) * (2 / psi ** 2 + c0n) * S0 / p0
        assert abs(k / k_series - 1) < 2 * abs(c2n) * psi ** 4 + 11 * eps / psi ** 4 + 1e-12, psi


def test_flat_wall_limit_of_the_base_dissipation():
    """psi -> 0: h -> 1 and D -> (2/pi)^1/2 p T^1/2 (1 - e), the flat-wall value.

    Independent source: the rate at which a Maxwellian gas (p = rho T) loses energy at a
    flat wall of restitution e, integrated here by sympy over the half-range of normal
    velocities: rho (1 - e^2)/2 (2/pi)^1/2 T^3/2.  Richman's theory is for nearly elastic
    grains; the two agree to leading order in 1 - e (ratio 2/(1+e), proved below).
    Tolerance: h = 1 + psi^2/4 + psi^4/24 + ... (sympy series): at psi = 1e-3 the
    package's h - 1 - psi^2/4 must be below psi^4/24 plus the rounding of 1 - cos(psi)
    (eps/(psi^2/2) relative, times the O(1) factor 2).
    """
    cn, rho, Tn = sp.symbols("c_n rho T", positive=True)
    maxwell = sp.exp(-cn ** 2 / (2 * Tn)) / sp.sqrt(2 * sp.pi * Tn)
    loss = sp.integrate(rho * cn * maxwell * (1 - E ** 2) / 2 * cn ** 2, (cn, 0, sp.oo))
    D_flat = sp.limit(ind.D_eq38(rho * Tn, Tn, PSI, E), PSI, 0)
    assert sp.simplify(D_flat / loss - 2 / (1 + E)) == 0
    assert sp.limit(D_flat / loss, E, 1) == 1
    assert sp.series(ind.h_eq38(PSI), PSI, 0, 6).removeO() == 1 + PSI ** 2 / 4 + PSI ** 4 / 24
    psi = 1e-3
    eps = np.finfo(float).eps
    assert abs(bc.base_h(psi) - 1 - psi ** 2 / 4) < psi ** 4 / 24 + 4 * eps / (psi ** 2 / 2)
    p, T, e = 0.7, 0.03, 0.6
    D = bc.base_dissipation(p, T, e, psi)
    assert abs(D / (math.sqrt(2 / math.pi) * p * math.sqrt(T) * (1 - e)) - 1) < psi ** 2 / 4 * 1.01 + 1e-9


def test_base_dissipation_vanishes_for_elastic_grains_and_is_a_loss():
    """e -> 1: D = 0 exactly, D/(1-e) does not depend on e, D > 0 for e < 1; Su = Q + D.

    Independent source: D of (38) is linear in (1 - e) with a positive prefactor for
    0 < psi < pi/2 (h > 0).  Through the model: with Q = S u (all the slip work enters the
    flow as fluctuation energy) the energy residual of (38) is 0 for e = 1 and -D/(p T^1/2) < 0
    for e < 1, i.e. energy is lost at the base.
    """
    p, T, psi = 0.9, 0.05, math.pi / 3
    assert bc.base_dissipation(p, T, 1.0, psi) == 0.0
    ref = math.sqrt(2 / math.pi) * p * math.sqrt(T) * 2 / (1 + math.cos(psi))
    for e in (0.3, 0.6, 0.9, 0.99, 1 - 1e-6):
        D = bc.base_dissipation(p, T, e, psi)
        assert D > 0
        assert abs(D / (1 - e) / ref - 1) < 1e-9     # 1 - e computed in floating point: eps/(1-e)
    opts = ind.smoothed_options()
    model = ind.numeric_model()
    S0, nu0, T0 = 4.0, 0.55, 0.05
    for e in (1.0, 0.9, 0.6):
        theta = inc.theta_vector(25.0, 10.0, e, 0.5, psi)
        u0 = 1.3
        r = mdl.base_residuals(np.array([S0, u0, nu0, S0 * u0, T0, 0.0]), theta, opts)[1]
        p0 = model["mat"](nu0, T0, S0, e, 0.5)["p"]
        expected = -math.sqrt(2 / math.pi) * 2 / (1 + math.cos(psi)) * (1 - e)
        assert abs(r - expected) < 1e-12 * (S0 * u0 / (p0 * math.sqrt(T0))), (e, r, expected)


# ===========================================================================
# A solved case closes the energy budget, with the base flux of (38)
# ===========================================================================
@pytest.fixture(scope="module", params=["exact", "smoothed"])
def solved25(request):
    """25 deg, hold-up 10: the default (exact interfaces: three segments, the dense core with and
    without chains and the collisional top) and the smoothed model; the checks below evaluate the
    independent model with the same switches (sharp at Gauss points, which lie inside segments)."""
    from kinetic_bvp import solve_case
    extra = {} if request.param == "exact" else {"model.branch_width": 0.01, "model.chain_width": 0.02}
    sol = solve_case(str(Path(__file__).resolve().parents[2] / "configs" / "fig1_25deg.yaml"), holdup=10, **extra)
    sol.independent = ind.numeric_model(sharp=request.param == "exact")
    assert (sol.segments is not None and len(sol.segments) == 3) == (request.param == "exact")
    return sol


def _gauss_profiles(sol, n=8):
    """Physical states at n Gauss-Legendre points per mesh interval of the solution's
    collocation polynomial, and the quadrature weights in y (numpy only)."""
    xg, wg = np.polynomial.legendre.leggauss(n)
    Z = sol.fun.evaluate_local(0.5 * (xg + 1.0))            # solver states, nx x N x n
    S, u, chi, Q, lnT, V = Z
    nu, T = ind.physical_from_solver(chi, lnT)
    w = sol.H * np.diff(sol.fun.mesh)[:, None] * 0.5 * wg[None, :]
    return dict(S=S, u=u, nu=nu, Q=Q, T=T), w


def test_solved_case_closes_the_energy_budget_with_the_base_flux(solved25):
    """Depth integral of (33) with the base condition (38), by independent quadrature.

    Integrating Q' = S u' - Gamma (33) over the depth, with S u' = (S u)' + nu sin(theta) u
    (29), and eliminating S(0) u(0) by (38), S u = Q + D:

        sin(theta) int nu u dy  +  [S u - Q](H)  =  int Gamma dy  +  D(0)

    (gravity's power plus what the top delivers = dissipation in the bulk and at the base).
    Independent sources: 8-point Gauss-Legendre quadrature per mesh interval of the
    solution's profiles; Gamma from eq. (16) with the chain length of (20)/(33) and D from
    (38), both from ``_independent``; nothing from the package's residuals or its
    ``integrate_state``.  The same identity gives Q(0) by quadrature, compared with
    S u - D at the base and with the solution's Q(0).

    Tolerance 1e-8 relative to the budget: the solver accepts residuals of its (scaled)
    equations and boundary conditions up to 1e-8 (verification limit); the quadrature
    itself is converged (4, 8 and 12 points agree to 1e-14) and the measured closure is
    1.4e-12.  A 1e-6 relative slip in D(0) (8 % of the budget here) already shows up.
    """
    sol = solved25
    assert sol.converged, (sol.outcome, sol.message)
    e, c, psi, th = 0.6, 0.5, math.pi / 3, math.radians(25.0)
    model = sol.independent
    prof, w = _gauss_profiles(sol)
    gamma = model["mat_np"](prof["nu"], prof["T"], prof["S"], e, c)["gamma"]
    work = math.sin(th) * float(np.sum(w * prof["nu"] * prof["u"]))
    bulk = float(np.sum(w * gamma))
    pr = sol.profiles
    S0, u0, nu0, T0 = pr["S"][0], pr["u"][0], pr["nu"][0], pr["T"][0]
    p0 = model["mat"](nu0, T0, S0, e, c)["p"]
    D0 = float(ind.D_eq38(sp.Float(p0), sp.Float(T0), sp.Float(psi), sp.Float(e)))
    top = pr["S"][-1] * pr["u"][-1] - pr["Q"][-1]
    budget = bulk + D0
    assert abs(work + top - budget) < 1e-8 * budget, (work, top, bulk, D0)
    # the energy flux at the base by quadrature, against (38) and against the solution's Q(0)
    Q0_quad = pr["Q"][-1] - pr["S"][-1] * pr["u"][-1] + S0 * u0 - work + bulk
    assert abs(Q0_quad - (S0 * u0 - D0)) < 1e-8 * budget
    assert abs(Q0_quad - pr["Q"][0]) < 1e-8 * budget
    # every term matters at this level (the check is not dominated by one of them)
    assert min(D0, top, abs(pr["Q"][0])) > 1e-3 * budget
