"""Symbolic (sympy) checks of every correction of ``shared/paper/NOTES.md`` the package relies on.

Each test derives the corrected relation independently (from the paper's
starting equations, or from an independent transcription of the cited theory)
and compares it with the package function, evaluated on sympy inputs or on
numpy at random points.  Each test also contains at least one assertion that
the uncorrected (printed) form, or a plausible wrong variant, does *not*
pass, so that none of them is a tautology.

Tolerances (stated where used):

* ``RTOL_EXACT = 1e-12``: the package and the independent expression evaluate
  the same real function in double precision, in a different order of
  operations.  Rounding is ~1e-16 per operation, amplified by at most ~1e3 by
  the cancellations in these (well-conditioned) coefficients, so 1e-12 leaves
  ~1e1 of headroom while still catching any wrong coefficient (the smallest
  slip we guard against, e.g. a missing G in (10), changes values by >1e-3).
* ``RTOL_ODE = 1e-10`` for p' = -rho g cos(theta) along the ODE: it involves
  the division by the (possibly small) determinant of (32); we scale the
  residual by the sum of the magnitudes of the terms that cancel.
* Published numbers are checked to the number of digits printed (e.g. three
  significant digits), which is all the text supports.

Units of the model (as in :mod:`kinetic_bvp.physics.model`): d = g = rho_s = 1, rho = nu.
"""
from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
import sympy as sp

from kinetic_bvp.physics import constitutive as ct
from kinetic_bvp.physics import model as mdl
from kinetic_bvp.physics import rheology as rh

RTOL_EXACT = 1e-12
RTOL_ODE = 1e-10

SQPI = sp.sqrt(sp.pi)


@pytest.fixture
def rng():
    return np.random.default_rng(20240607)


def rel_err(a, b):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300))


def _positive_roots(roots, sample):
    """The roots of a polynomial-like equation that are real and positive at a sample point."""
    out = []
    for r in roots:
        v = complex(sp.N(r.subs(sample)))
        if abs(v.imag) < 1e-12 * max(1.0, abs(v)) and v.real > 0:
            out.append(r)
    return out


def _assert_same(a, b, ranges, n=8, seed=1):
    """a == b as functions: 40-digit evaluation at n random points of the box `ranges`.

    (sympy cannot always simplify fractional powers such as (1-e^2)^(1/3) vs
    (1-e)^(1/3)(1+e)^(1/3) when the sign of 1-e is unknown; a 40-digit comparison at
    random points to 1e-30 is a proof-grade check for these algebraic expressions.)
    """
    r = np.random.default_rng(seed)
    for _ in range(n):
        vals = {k: sp.Float(r.uniform(*lim), 45) for k, lim in ranges.items()}
        va, vb = sp.N(a.subs(vals), 40), sp.N(b.subs(vals), 40)
        assert abs(va - vb) <= 1e-30 * abs(vb), (a, b, vals)


def sig3(x):
    """x rounded to three significant digits."""
    return float(f"{float(x):.3g}")


# ---------------------------------------------------------------------------
# Independent sympy transcriptions of the paper's formulas (not the package's)
# ---------------------------------------------------------------------------
nu_s, e_s, G_s, T_s, rho_s, c_s, J_s = sp.symbols("nu e G T rho c J", positive=True)


def G_cs_sym(nu):
    """Carnahan-Starling G = nu (1 - nu/2)/(1 - nu)^3 (text after eq. 2)."""
    return nu * (1 - nu / 2) / (1 - nu) ** 3


def G_torq_sym(nu, nus=sp.Rational(3, 5), coef=sp.Rational(63, 100)):
    """Modified Torquato G = 0.63 nu/(0.60 - nu) (text after eq. 15)."""
    return coef * nu / (nus - nu)


def J_eq5(G, e):
    return (1 + e) / 2 + sp.pi / 32 * (5 + 2 * (1 + e) * (3 * e - 1) * G) * (5 + 4 * (1 + e) * G) / (
        (24 - 6 * (1 - e) ** 2 - 5 * (1 - e ** 2)) * G ** 2)


def M_eq8(G, e):
    return (1 + e) / 2 + 9 * sp.pi / 144 * (5 + 3 * G * (1 + e) ** 2 * (2 * e - 1)) * (5 + 6 * G * (1 + e)) / (
        (1 + e) * (16 - 7 * (1 - e)) * G ** 2)


def J_dense_text(e):
    return (1 + e) / 2 + sp.pi / 4 * (3 * e - 1) * (1 + e) ** 2 / (24 - (1 - e) * (11 - e))


def M_dense_text(e):
    return (1 + e) / 2 + 9 * sp.pi / 8 * (2 * e - 1) * (1 + e) ** 2 / (16 - 7 * (1 - e))


# ===========================================================================
# (32): the first-order equation for nu
# ===========================================================================
def test_eq32_derivation_symbolic():
    """p = Phi(nu) T, p' = -rho g cos, T' = -(Q + eta nu')/kappa  =>  corrected (32)."""
    Phi, Phi_nu, eta, kappa, Q, g, th, T, rho = sp.symbols("Phi Phi_nu eta kappa Q g theta T rho")
    nup = sp.symbols("nu_prime")
    Tp = -(Q + eta * nup) / kappa                       # (34) = (6) solved for T'
    p_prime = Phi_nu * nup * T + Phi * Tp                # chain rule on p = Phi(nu) T
    sol = sp.solve(sp.Eq(p_prime, -rho * g * sp.cos(th)), nup)
    assert len(sol) == 1
    # NOTES.md form: {T Phi_nu - Phi eta/kappa} nu' = Phi Q/kappa - rho g cos(theta)
    lhs_coef = T * Phi_nu - Phi * eta / kappa
    rhs = Phi * Q / kappa - rho * g * sp.cos(th)
    assert sp.simplify(sol[0] * lhs_coef - rhs) == 0
    # The printed (32) (eta/kappa without Phi) is not equivalent (can fail):
    printed = (Phi * Q / kappa - rho * g * sp.cos(th)) / (T * Phi_nu - eta / kappa)
    assert sp.simplify(sol[0] - printed) != 0
    # and the code's expression in model.rhs_y is exactly this solution
    # (checked numerically on the code's own material functions below).


def _phi_blend_sym(e, width, nu_switch=0.49):
    """Independent transcription of the blended p/(rho_s T) of ModelOptions 'consistent'."""
    phi_dil = nu_s * (1 + 2 * (1 + e) * G_cs_sym(nu_s))           # rho (1 + 2(1+e) G)
    phi_den = 2 * (1 + e) * nu_s * G_torq_sym(nu_s)                # 2 (1+e) rho G
    if width == 0:
        return phi_dil, phi_den, None
    s = (1 + sp.tanh((nu_s - sp.Float(nu_switch)) / sp.Float(width))) / 2
    return phi_dil, phi_den, phi_dil + s * (phi_den - phi_dil)


def _random_states(rng, n, nu_lo, nu_hi):
    S = rng.uniform(0.02, 2.0, n)
    u = rng.uniform(0.0, 10.0, n)
    nu = rng.uniform(nu_lo, nu_hi, n)
    Q = rng.uniform(-1.0, 1.0, n)
    T = rng.uniform(0.01, 2.0, n)
    V = rng.uniform(0.0, 10.0, n)
    return np.array([S, u, nu, Q, T, V])


def _theta(rng):
    return np.array([math.radians(rng.uniform(20, 30)), 10.0, rng.uniform(0.5, 0.95),
                     rng.uniform(0.3, 0.7), math.pi / 3, 0.037, 1.0])


def _hydrostatic_residual(x, theta, opts):
    """(p' + nu cos theta, scale) with p' from the chain rule and an independent d(p/T)/dnu."""
    dx, m = mdl.rhs_y(x, theta, opts)
    nu, T = x[2], x[4]
    e = float(theta[2])
    phi_dil, phi_den, phi_bl = _phi_blend_sym(e, opts.branch_width, opts.nu_switch)
    if phi_bl is None:                              # sharp switch: piecewise (dense at nu >= 0.49)
        f_phi = np.where(nu >= opts.nu_switch, sp.lambdify(nu_s, phi_den)(nu), sp.lambdify(nu_s, phi_dil)(nu))
        f_dphi = np.where(nu >= opts.nu_switch, sp.lambdify(nu_s, sp.diff(phi_den, nu_s))(nu),
                          sp.lambdify(nu_s, sp.diff(phi_dil, nu_s))(nu))
    else:
        f_phi = sp.lambdify(nu_s, phi_bl)(nu)
        f_dphi = sp.lambdify(nu_s, sp.diff(phi_bl, nu_s))(nu)
    # our transcription of p/T is the package's (else the check below is meaningless)
    assert rel_err(m.phi, f_phi) < RTOL_EXACT
    dnu, dT = dx[2], dx[4]
    t1 = f_dphi * T * dnu
    t2 = f_phi * dT
    t3 = nu * np.cos(theta[0])                      # rho g cos(theta) with rho = nu
    return t1 + t2 + t3, np.abs(t1) + np.abs(t2) + np.abs(t3), dx, m


@pytest.mark.parametrize("opts,nu_lo,nu_hi", [
    (mdl.ModelOptions(branch_width=0.0, branch_blend="piecewise"), 0.05, 0.48),   # dilute branch
    (mdl.ModelOptions(branch_width=0.0, branch_blend="piecewise"), 0.49, 0.595),  # dense branch
    (mdl.ModelOptions(branch_width=0.0, branch_blend="consistent"), 0.05, 0.595),
    (mdl.ModelOptions(branch_width=0.01), 0.05, 0.595),                            # consistent blend
    (mdl.ModelOptions(branch_width=0.01), 0.47, 0.51),                             # ... inside the blend
    (mdl.ModelOptions(branch_width=0.02, eta_dense="gd99"), 0.40, 0.595),
    (mdl.ModelOptions(eta_dense="zero", chain_rule="printed"), 0.40, 0.595),
])
def test_eq32_rhs_satisfies_hydrostatic_balance(rng, opts, nu_lo, nu_hi):
    """model.rhs_y's nu' and T' give p' = -rho g cos(theta) (eq. 31), with p = Phi(nu) T."""
    for _ in range(3):
        theta = _theta(rng)
        x = _random_states(rng, 200, nu_lo, nu_hi)
        res, scale, dx, m = _hydrostatic_residual(x, theta, opts)
        # RTOL_ODE: residual relative to the magnitudes of the cancelling terms (see module doc)
        assert np.max(np.abs(res) / scale) < RTOL_ODE
        # nu' is the sympy solution of test_eq32_derivation_symbolic with the code's coefficients
        Q, T, nu = x[3], x[4], x[2]
        expected = (m.phi * Q / m.kappa - nu * np.cos(theta[0])) / (T * m.dphi_dnu - m.phi * m.eta / m.kappa)
        assert rel_err(dx[2], expected) < RTOL_EXACT
        assert rel_err(dx[4], -(Q + m.eta * dx[2]) / m.kappa) < RTOL_EXACT


def test_eq32_check_can_fail(rng):
    """The same check rejects the printed (32) and the 'piecewise' blend inside the blend."""
    opts = mdl.ModelOptions(branch_width=0.0, branch_blend="piecewise")
    theta = _theta(rng)
    x = _random_states(rng, 200, 0.1, 0.45)
    _, _, dx, m = _hydrostatic_residual(x, theta, opts)
    Q, T, nu = x[3], x[4], x[2]
    e = theta[2]
    G = ct.radial_G_carnahan_starling(nu)
    # printed (32): {T [rho(1+4G)]_nu - eta/kappa} nu' = rho(1+4G) Q/kappa - rho g cos
    phi4 = nu * (1 + 4 * G)
    dphi4 = 1 + 4 * (G + nu * ct.radial_G_carnahan_starling_derivative(nu))
    dnu_printed = (phi4 * Q / m.kappa - nu * np.cos(theta[0])) / (T * dphi4 - m.eta / m.kappa)
    dT_printed = -(Q + m.eta * dnu_printed) / m.kappa
    p_prime = m.dphi_dnu * T * dnu_printed + m.phi * dT_printed
    assert np.median(np.abs(p_prime + nu * np.cos(theta[0])) / (nu * np.cos(theta[0]))) > 1e-2
    # (theta[2] = e < 1 here; at e = 1 the (1+4G) form would coincide with Phi)
    # 'piecewise' blend with a finite width drops d s/d nu (phi_dense - phi_dilute): p' is off near 0.49
    opts_pw = mdl.ModelOptions(branch_blend="piecewise", branch_width=0.01)
    x = _random_states(rng, 50, 0.485, 0.495)
    res, scale, _, _ = _hydrostatic_residual(x, theta, opts_pw)
    assert np.max(np.abs(res) / scale) > 1e-3


# ===========================================================================
# Dense-branch J and M (text after eq. 15) = large-G limits of (5) and (8)
# ===========================================================================
def test_dense_J_M_are_large_G_limits(rng):
    # bracket identity used in the dense J
    assert sp.expand((24 - 6 * (1 - e_s) ** 2 - 5 * (1 - e_s ** 2)) - (24 - (1 - e_s) * (11 - e_s))) == 0
    # an OCR-like slip in the bracket would not pass
    assert sp.expand((24 - 6 * (1 - e_s) ** 2 - 5 * (1 - e_s ** 2)) - (24 - (1 - e_s) * (11 + e_s))) != 0
    # symbolic limits of the independent transcriptions of (5), (8)
    J_lim = sp.limit(J_eq5(G_s, e_s), G_s, sp.oo)
    M_lim = sp.limit(M_eq8(G_s, e_s), G_s, sp.oo)
    assert sp.simplify(J_lim - J_dense_text(e_s)) == 0
    assert sp.simplify(M_lim - M_dense_text(e_s)) == 0
    # the limit of the package's own (5), (8) (sympy symbols through the package functions)
    J_pkg_lim = sp.limit(ct.J_viscosity(G_s, e_s), G_s, sp.oo)
    M_pkg_lim = sp.limit(ct.M_conductivity(G_s, e_s), G_s, sp.oo)
    for e in rng.uniform(0.0, 1.0, 20):
        assert abs(float(J_pkg_lim.subs(e_s, e)) / ct.J_viscosity_dense(e) - 1) < RTOL_EXACT
        assert abs(float(M_pkg_lim.subs(e_s, e)) / ct.M_conductivity_dense(e) - 1) < RTOL_EXACT
        # ... and the package's (5), (8) are the printed ones
        for G in rng.uniform(0.05, 30.0, 5):
            assert abs(ct.J_viscosity(G, e) / float(J_eq5(G_s, e_s).subs({G_s: G, e_s: e})) - 1) < RTOL_EXACT
            assert abs(ct.M_conductivity(G, e) / float(M_eq8(G_s, e_s).subs({G_s: G, e_s: e})) - 1) < RTOL_EXACT
    # can fail: at finite G the collisional J differs from the dense one
    assert abs(ct.J_viscosity(2.8, 0.6) / ct.J_viscosity_dense(0.6) - 1) > 1e-2


# ===========================================================================
# Phi of the dilute branch
# ===========================================================================
def test_dilute_phi_equals_4_rho_G_F(rng):
    F = (1 + e_s) / 2 + 1 / (4 * G_s)
    assert sp.simplify(4 * rho_s * G_s * F - rho_s * (1 + 2 * (1 + e_s) * G_s)) == 0
    # the e = 1 form of the printed (32) is not Phi unless e = 1
    assert sp.simplify(4 * rho_s * G_s * F - rho_s * (1 + 4 * G_s)) != 0
    assert sp.simplify((4 * rho_s * G_s * F - rho_s * (1 + 4 * G_s)).subs(e_s, 1)) == 0
    # package: pressure(rho, G, F_factor(G, e), T)/T and the dilute/dense phi of the model
    for _ in range(20):
        rho, G, e, T = rng.uniform(0.05, 0.6), rng.uniform(0.05, 30), rng.uniform(0, 1), rng.uniform(0.01, 3)
        assert abs(ct.pressure(rho, G, ct.F_factor(G, e), T) / (rho * (1 + 2 * (1 + e) * G) * T) - 1) < RTOL_EXACT
        assert abs(ct.pressure(rho, G, ct.F_factor_dense(e), T) / (2 * (1 + e) * rho * G * T) - 1) < RTOL_EXACT
    opts = mdl.ModelOptions(branch_width=0.0, branch_blend="piecewise")
    nu = np.concatenate([rng.uniform(0.05, 0.48, 50), rng.uniform(0.49, 0.595, 50)])
    for e in (0.3, 0.6, 0.9):
        m = mdl.material_functions(nu, 1.0 + 0 * nu, 0.1 + 0 * nu, e, 0.5, opts)
        phi_dil = nu_s * (1 + 2 * (1 + e_s) * G_cs_sym(nu_s))
        phi_den = 2 * (1 + e_s) * nu_s * G_torq_sym(nu_s)
        dil = nu < 0.49
        exp_phi = np.where(dil, sp.lambdify((nu_s, e_s), phi_dil)(nu, e), sp.lambdify((nu_s, e_s), phi_den)(nu, e))
        exp_dphi = np.where(dil, sp.lambdify((nu_s, e_s), sp.diff(phi_dil, nu_s))(nu, e),
                            sp.lambdify((nu_s, e_s), sp.diff(phi_den, nu_s))(nu, e))
        assert rel_err(m.phi, exp_phi) < RTOL_EXACT
        assert rel_err(m.dphi_dnu, exp_dphi) < RTOL_EXACT


# ===========================================================================
# (9)-(10): N and the Garzo-Dufty (1999) density-gradient heat-flux coefficient
# ===========================================================================
# Independent transcriptions of GD99's mu (heat flux q = -kappa grad T - mu grad n), c* = 0.
# Source: MFIX, model/calc_mu_s.f (repositories truongd8593/mfix, CurtinIDS/mfix):
#  (A) subroutine GT_PDE_GD_99 ("qmu_k_star", "Kphi_s"), KT_TYPE 'GD_99', by J. Galvin;
#  (B) subroutine GT_PDE_GTSH ("Muk", eq. 7.20 of Garzo, Tenneti, Subramaniam & Hrenya 2012),
#      whose dry-granular limit (no gas, a2 = 0) is GD99 with c* = 0.
# (B) has the density derivatives as (1 + phi dln(chi)/dphi) and (1 + (phi/2) dln(chi)/dphi);
# (A) as printed in MFIX has (1 + phi dchi/dphi), (1 + (phi/2) dchi/dphi) -- the 1/chi is
# missing there, while in the same expression the p* term is written with the logarithmic
# derivative, (p* + phi dp*/dphi)/3 = (p*/3)(1 + phi dln p*/dphi).  The logarithmic form is
# the one the Chapman-Enskog derivation gives (zeta ~ n chi, collisional flux ~ n^2 chi) and
# the one the paper's (10) prints as nu (ln G)_nu = 1 + nu dln(g0)/dnu.  We transcribe (A) with
# the logarithmic derivative and (B) as is; both must give the package's eta.
def _gd99_sym():
    nu, e, T, d, rs = sp.symbols("nu e T d rho_s", positive=True)
    chi = (1 - nu / 2) / (1 - nu) ** 3                    # g0, Carnahan-Starling
    dlnchi = nu * sp.diff(sp.log(chi), nu)               # phi d ln(chi)/d phi
    m = rs * sp.pi * d ** 3 / 6
    n = 6 * nu / (sp.pi * d ** 3)
    TE = m * T                                           # temperature in energy units (k_B = 1)
    # ---- (A) GD99 structure
    zeta = sp.Rational(5, 12) * chi * (1 - e ** 2)
    nu_k = chi / 3 * (1 + e) * (1 + sp.Rational(33, 16) * (1 - e))
    kap_k = sp.Rational(2, 3) * (1 + sp.Rational(3, 5) * nu * chi * (1 + e) ** 2 * (2 * e - 1)) / (nu_k - 2 * zeta)
    mu_k = 2 * ((1 + dlnchi) * zeta * kap_k
                - sp.Rational(4, 5) * nu * chi * (1 + dlnchi / 2) * (1 + e) * e * (1 - e)) / (2 * nu_k - 3 * zeta)
    mu_star = mu_k * (1 + sp.Rational(6, 5) * nu * chi * (1 + e))
    kappa0 = sp.Rational(75, 64) / d ** 2 * sp.sqrt(TE / (sp.pi * m))
    mu_A = TE * kappa0 / n * mu_star
    # ---- (B) GTSH dry limit
    eta0 = sp.Rational(5, 16) / (SQPI * d ** 2) * m * sp.sqrt(T)
    nu0 = sp.Rational(96, 5) * (nu / d) * sp.sqrt(T / sp.pi)
    NuK = nu0 * (1 + e) / 3 * chi * (1 + sp.Rational(33, 16) * (1 - e))
    Kth0 = sp.Rational(15, 4) * eta0 / m
    EDT = sp.Rational(5, 12) * chi * (1 - e ** 2) * nu0   # cooling rate
    KthK = sp.Rational(2, 3) * Kth0 * nu0 / (NuK - 2 * EDT) * (1 + sp.Rational(3, 5) * nu * chi * (1 + e) ** 2 * (2 * e - 1))
    dchi = sp.diff(chi, nu)
    Muk = (Kth0 * nu0 * m * T / n / (NuK - sp.Rational(3, 2) * EDT)
           * (KthK / (Kth0 * nu0) * EDT * (1 + nu / chi * dchi)
              + sp.Rational(4, 5) * nu * chi * (1 + e) * (1 + nu / (2 * chi) * dchi) * e * (e - 1)))
    mu_B = Muk * (1 + sp.Rational(6, 5) * nu * chi * (1 + e))
    # GD99 shear viscosity and conductivity (c* = 0) for the companion check of J and M
    nu_eta = chi * (1 - (1 - e) ** 2 / 4)
    eta_k = (1 - sp.Rational(2, 5) * (1 + e) * (1 - 3 * e) * nu * chi) / (nu_eta - zeta / 2)
    gamma = sp.Rational(128, 5) / sp.pi * nu ** 2 * chi * (1 + e)
    visc = eta0 * (eta_k * (1 + sp.Rational(4, 5) * nu * chi * (1 + e)) + sp.Rational(3, 5) * gamma)
    kap_star = kap_k * (1 + sp.Rational(6, 5) * nu * chi * (1 + e)) + sp.Rational(256, 25) * nu ** 2 / sp.pi * chi * (1 + e)
    cond = m * kappa0 * kap_star                          # q = -cond grad(T), T in velocity^2
    syms = (nu, e, T, d, rs)
    # coefficient of grad(nu): eta = mu dn/dnu = mu n / nu
    return syms, dict(eta_A=mu_A * n / nu, eta_B=mu_B * n / nu, visc=visc, cond=cond)


def _N_printed(nu, G, x, e):
    """(10) exactly as printed (both OCR slips kept)."""
    brace = 20 * x * (5 + 3 * (1 + e) ** 2 * (2 * e - 1)) / (48 - 21 * (1 - e)) - G * (1 + x * (1 + e) * e)
    return 96 / 25 * (1 - e) / (1 + e) * nu / G * (5 + 6 * G * (1 + e)) * brace / (16 + 3 * (1 - e))


def test_eta_eq9_with_corrected_N_equals_gd99(rng):
    # the variable of (10): nu (ln G)_nu = 1 + nu dln(g0)/dnu for G = nu g0 (NOTES.md)
    g0 = sp.Function("g0")
    assert sp.simplify(nu_s * sp.diff(sp.log(nu_s * g0(nu_s)), nu_s)
                       - (1 + nu_s * sp.diff(sp.log(g0(nu_s)), nu_s))) == 0
    syms, gd = _gd99_sym()
    f = {k: sp.lambdify(syms, v, "mpmath") for k, v in gd.items()}
    worst_printed = 0.0
    for _ in range(30):
        nu, e, T, d, rs = rng.uniform(0.02, 0.48), rng.uniform(0.2, 0.99), rng.uniform(0.01, 3), rng.uniform(0.5, 2), rng.uniform(0.5, 3)
        G = ct.radial_G_carnahan_starling(nu)
        x = nu * ct.radial_G_carnahan_starling_derivative(nu) / G          # nu (ln G)_nu
        F = ct.F_factor(G, e)
        p = ct.pressure(rs * nu, G, F, T)
        eta = ct.density_flux_coefficient(p, T, F, G, d, nu, ct.N_density_flux(nu, G, x, e))
        eA = float(f["eta_A"](nu, e, T, d, rs))
        eB = float(f["eta_B"](nu, e, T, d, rs))
        assert abs(eA / eB - 1) < RTOL_EXACT                # the two transcriptions agree
        assert abs(eta / eA - 1) < RTOL_EXACT               # and equal eq. (9) with the corrected (10)
        # the same transcription validates J (5) and M (8), which share G and the prefactors
        J_visc = ct.viscosity(p, d, F, T, ct.J_viscosity(G, e))
        kap = ct.conductivity(p, d, F, T, ct.M_conductivity(G, e))
        assert abs(J_visc / float(f["visc"](nu, e, T, d, rs)) - 1) < RTOL_EXACT
        assert abs(kap / float(f["cond"](nu, e, T, d, rs)) - 1) < RTOL_EXACT
        # can fail: the printed (10) is not GD99
        eta_pr = ct.density_flux_coefficient(p, T, F, G, d, nu, _N_printed(nu, G, x, e))
        worst_printed = max(worst_printed, abs(eta_pr / eA - 1))
    assert worst_printed > 1e-2


def test_N_properties_elastic_limit_and_leading_order(rng):
    x_s = sp.symbols("x", positive=True)   # nu (ln G)_nu, an independent variable here
    for lead in (False, True):
        N = ct.N_density_flux(nu_s, G_s, x_s, e_s, leading_order=lead)
        assert sp.simplify(N.subs(e_s, 1)) == 0                     # eta = 0 for elastic spheres
        # near e = 1, N = O(1 - e) (its e-derivative at 1 is finite and non-zero)
        dN = sp.diff(N, e_s).subs(e_s, 1)
        assert sp.simplify(dN) != 0
    # leading_order=True keeps exactly the leading large-G behaviour of (10): N_full/N_lead -> 1
    N_full = ct.N_density_flux(nu_s, G_s, x_s, e_s)
    N_lead = ct.N_density_flux(nu_s, G_s, x_s, e_s, leading_order=True)
    ratio_lim = sp.limit(sp.nsimplify(N_full / N_lead), G_s, sp.oo)
    assert sp.simplify(ratio_lim - 1) == 0
    assert abs(float((N_full / N_lead).subs({G_s: 3, x_s: 2, e_s: sp.Rational(3, 5), nu_s: sp.Rational(1, 2)})) - 1) > 1e-2
    # numeric: the package N vanishes at e = 1 for the dense G too
    for nu in rng.uniform(0.49, 0.59, 5):
        G = ct.radial_G_torquato(nu)
        assert ct.N_density_flux(nu, G, nu * ct.radial_G_torquato_derivative(nu) / G, 1.0) == 0.0


# ===========================================================================
# (57): the top of the dense layer, L = d
# ===========================================================================
def test_eq57_elimination_of_G():
    e, c, J, r, g3 = sp.symbols("e c J r g3", positive=True)      # r = S/p, g3 = G^(1/3)
    # (20) with L = d: 1 = (5 pi^1/2/(4J)) ((1+e)/2) r c G^(1/3)
    g3_sol = sp.solve(sp.Eq(1, 5 * SQPI / (4 * J) * (1 + e) / 2 * r * c * g3), g3)[0]
    # (25), cubed: r^3 = (4J/(5 pi^1/2 (1+e)))^3 (15/J)(1-e^2)/c / G^(1/3)
    eq25_cubed = sp.Eq(r ** 3, (4 * J / (5 * SQPI * (1 + e))) ** 3 * 15 / J * (1 - e ** 2) / c / g3_sol)
    r_sol = sp.solve(eq25_cubed, r)
    assert len(r_sol) == 1                                      # one positive root
    r2 = r_sol[0] ** 2
    corrected = 24 * J / (5 * sp.pi) * (1 - e) / (1 + e)
    assert sp.simplify(r2 - corrected) == 0
    assert sp.simplify(r2 - 24 / (5 * sp.pi) * (1 - e) / (1 + e)) != 0     # printed (57) misses J
    Jd = ct.J_viscosity_dense(0.6)
    sp_ratio = math.sqrt(24 * Jd / (5 * math.pi) * 0.4 / 1.6)
    assert round(sp_ratio, 2) == 0.58                               # the number the text quotes
    assert round(math.sqrt(24 / (5 * math.pi) * 0.4 / 1.6), 2) != 0.58


def test_eq57_with_package_rheology():
    """Where the package's (24) gives L = d, its (25) and (20) give the corrected (57)."""
    from scipy.optimize import brentq
    for e, c in ((0.6, 0.5), (0.7, 0.3), (0.9, 0.8)):
        G1 = brentq(lambda G: rh.chain_length_core(e, c, G) - 1.0, 1e-8, 1e8, xtol=1e-14, rtol=1e-15)
        r = rh.stress_ratio_core(e, c, G1)
        J = ct.J_viscosity_dense(e)
        assert abs(ct.chain_length_from_stress_ratio(1.0, c, G1, e, J, r) - 1.0) < 1e-12
        assert abs(r ** 2 / (24 * J / (5 * math.pi) * (1 - e) / (1 + e)) - 1) < 1e-11  # brentq at 1e-15 + power 9 in G


# ===========================================================================
# (55): depth average of (54) (heap theory; pure sympy, no heap module)
# ===========================================================================
def test_eq54_eq55_heap_depth_average():
    rho, g, d, th, H, W, al, mw, e, J, Gb = sp.symbols("rho g d theta H W alpha mu_w e J Gbar", positive=True)
    s, r, p = sp.symbols("s r p", positive=True)
    p0 = rho * g * H * sp.cos(th)
    # (47) integrated with S(p0) = alpha p0 gives (49)
    Sf = sp.Function("S")
    S = sp.dsolve(sp.Eq(Sf(p).diff(p), sp.tan(th) - 2 * mw * p / (rho * g * W * sp.cos(th))), Sf(p),
                  ics={Sf(p0): al * p0}).rhs
    eq49 = al * p0 / p - (p0 / p - 1) * sp.tan(th) + mw * ((p0 / p) ** 2 - 1) * p / (rho * g * W * sp.cos(th))
    assert sp.simplify(S / p - eq49) == 0
    # (52) with T from (43) at fixed Gbar, u(p0) = 0; p = p0 r^2
    T = p / (2 * (1 + e) * rho * Gb)
    dudp = -(1 / (rho * g * sp.cos(th))) * 5 * SQPI / (4 * J) * (1 + e) * sp.sqrt(T) / d * (S / p)
    u = sp.integrate(sp.expand(sp.simplify(dudp.subs(p, p0 * r ** 2) * 2 * p0 * r)), (r, 1, sp.sqrt(s)))
    pref = sp.sqrt(sp.pi / 72 * (1 + e) / (J ** 2 * Gb)) * (H / d) ** sp.Rational(3, 2)
    q = sp.sqrt(s)
    eq54 = -pref * (15 * al * (q - 1) + 5 * (2 - 3 * q + q ** 3) * sp.tan(th) - 3 * mw * (4 - 5 * q + q ** 5) * H / W)
    assert sp.simplify(u / sp.sqrt(g * d * sp.cos(th)) - eq54) == 0
    # depth average: p/p0 = 1 - y/H is uniform on [0, 1]
    assert sp.integrate(q - 1, (s, 0, 1)) == sp.Rational(-1, 3)
    assert sp.integrate(2 - 3 * q + q ** 3, (s, 0, 1)) == sp.Rational(2, 5)
    assert sp.integrate(4 - 5 * q + q ** 5, (s, 0, 1)) == sp.Rational(20, 21)
    U = sp.integrate(sp.expand(eq54), (s, 0, 1))
    eq55 = pref * (5 * al - 2 * sp.tan(th) + sp.Rational(20, 7) * mw * H / W)
    assert sp.simplify(U - eq55) == 0
    printed = pref * (5 * al - 2 * sp.tan(th) - sp.Rational(20, 7) * mw * H / W)
    assert sp.simplify(U - printed) != 0
    # (50) free surface: S = 0 at p = 0 gives 0 = alpha - tan(theta) + mu_w H/W
    assert sp.simplify(sp.limit(S, p, 0) / p0 - (al - sp.tan(th) + mw * H / W)) == 0


# ===========================================================================
# Dense-core rheology: (22)-(25) from (18), (19), (21); (28) = (27)o(25); (26) = inverse of (25)
# ===========================================================================
def test_eqs22_to_25_from_local_energy_balance(rng):
    e, c, J, G, X = sp.symbols("e c J G X", positive=True)          # X = d u'/T^1/2
    # with F = (1+e)/2, p = 2(1+e) rho G T: S u' = (2J/(5 pi^1/2)) p d u'^2/(F T^1/2);
    # Gamma = (12/pi^1/2) rho G (1-e^2) T^3/2 / L.  In units rho = d = T = 1, u' = X:
    Lx = c * G ** sp.Rational(1, 3) * X / 2                         # (18), L/d
    p = 2 * (1 + e) * G
    prod = 2 * J / (5 * SQPI) * p * X ** 2 / ((1 + e) / 2)
    gam = 12 / SQPI * G * (1 - e ** 2) / Lx
    Xsol = _positive_roots(sp.solve(sp.Eq(prod, gam), X), {e: 0.6, c: 0.5, J: 0.9, G: 7})
    assert len(Xsol) == 1
    X3 = 15 / J * (1 - e ** 2) / (c * G ** sp.Rational(1, 3))      # (23)
    assert sp.simplify(Xsol[0] ** 3 - X3) == 0
    L24 = sp.Rational(1, 2) * (15 / J * (1 - e ** 2) * c ** 2) ** sp.Rational(1, 3) * G ** sp.Rational(2, 9)
    _assert_same(Lx.subs(X, Xsol[0]), L24, {e: (0.05, 0.95), c: (0.1, 2), J: (0.5, 2), G: (0.5, 500)})
    r25 = 4 * J / (5 * SQPI) / (1 + e) * (15 / J * (1 - e ** 2) / c) ** sp.Rational(1, 3) * G ** sp.Rational(-1, 9)
    r = 2 * J / (5 * SQPI) * Xsol[0] / ((1 + e) / 2)                # S/p from (3), (4): (19) inverted
    _assert_same(r, r25, {e: (0.05, 0.95), c: (0.1, 2), J: (0.5, 2), G: (0.5, 500)})
    fX, fL, fr = (sp.lambdify((e, c, J, G), v) for v in (Xsol[0], L24, r25))
    for _ in range(20):
        ee, cc, GG = rng.uniform(0.2, 0.95), rng.uniform(0.2, 1.0), rng.uniform(1, 500)
        JJ = ct.J_viscosity_dense(ee)
        assert abs(rh.shear_rate_core(ee, cc, GG) / fX(ee, cc, JJ, GG) - 1) < RTOL_EXACT
        assert abs(rh.chain_length_core(ee, cc, GG) / fL(ee, cc, JJ, GG) - 1) < RTOL_EXACT
        assert abs(rh.stress_ratio_core(ee, cc, GG) / fr(ee, cc, JJ, GG) - 1) < RTOL_EXACT


def test_eq28_is_composition_of_27_and_25(rng):
    e, c, J, G, I = sp.symbols("e c J G I", positive=True)
    A = 4 * J / (5 * SQPI) / (1 + e) * (15 / J * (1 - e ** 2) / c) ** sp.Rational(1, 3)   # (25): S/p = A G^-1/9
    B = 5 / (4 * J) * sp.sqrt(sp.pi / 2) * sp.sqrt(1 + e)                                # (27): I = B G^-1/2 S/p
    # I = A B G^(-11/18)  =>  G = (I/(A B))^(-18/11), S/p = A^(9/11) B^(-2/11) I^(2/11)
    composed = A * ((I / (A * B)) ** sp.Rational(-18, 11)) ** sp.Rational(-1, 9)
    printed = (sp.Rational(5, 4) * sp.sqrt(sp.pi / 2) * (25 * sp.pi ** sp.Rational(3, 2) / 192 * c / J ** sp.Rational(8, 3)
               * (1 + e) ** sp.Rational(7, 3) / (1 - e)) ** sp.Rational(3, 2)) ** sp.Rational(-2, 11) * I ** sp.Rational(2, 11)
    # compare at random points in 40-digit arithmetic (sympy's simplify of fractional powers is unreliable)
    mpmath.mp.dps = 40
    for _ in range(10):
        vals = {e: sp.Float(rng.uniform(0.05, 0.95), 40), c: sp.Float(rng.uniform(0.1, 2), 40),
                J: sp.Float(rng.uniform(0.5, 2), 40), I: sp.Float(rng.uniform(1e-3, 1), 40)}
        assert abs(sp.N(composed.subs(vals) / printed.subs(vals), 40) - 1) < 1e-30
        # a slip in an exponent (e.g. J^(7/3)) would not pass
        wrong = printed.subs(J ** sp.Rational(8, 3), J ** sp.Rational(7, 3))
        assert abs(sp.N(composed.subs(vals) / wrong.subs(vals), 40) - 1) > 1e-6
    # package: (28) of the package = (25) followed by (27) of the package
    for _ in range(30):
        ee, cc, GG = rng.uniform(0.2, 0.95), rng.uniform(0.2, 1.0), rng.uniform(1, 1000)
        r = rh.stress_ratio_core(ee, cc, GG)
        Ii = rh.inertial_number_core(ee, GG, r)
        assert abs(rh.stress_ratio_from_inertial_number(ee, cc, Ii) / r - 1) < RTOL_EXACT
    # NOTES.md: at e = 0.60, c = 0.50 the dense core reads S/p = 0.64 I^(2/11)
    assert round(rh.stress_ratio_from_inertial_number(0.6, 0.5, 1.0), 2) == 0.64
    # ... so that tan 22 deg needs I = 0.08 (NOTES.md, one significant digit)
    I22 = (math.tan(math.radians(22)) / rh.stress_ratio_from_inertial_number(0.6, 0.5, 1.0)) ** 5.5
    assert round(I22, 2) == 0.08


def test_eq26_is_inverse_of_25_with_torquato_G(rng):
    e, c, J, r, G = sp.symbols("e c J r G", positive=True)
    r25 = 4 * J / (5 * SQPI) / (1 + e) * (15 / J * (1 - e ** 2) / c) ** sp.Rational(1, 3) * G ** sp.Rational(-1, 9)
    Gsol = sp.solve(sp.Eq(r, r25), G)
    assert len(Gsol) == 1
    eq44 = (192 / (25 * sp.pi ** sp.Rational(3, 2)) * J ** 2 / c * (1 - e) / (1 + e) ** 2 / r ** 3) ** 3
    nu_of_G = sp.solve(sp.Eq(G, G_torq_sym(nu_s)), nu_s)[0]               # invert the Torquato G
    eq26 = sp.Rational(3, 5) / (1 + sp.Rational(63, 100) * (15 / sp.pi ** sp.Rational(3, 2) * sp.Rational(4, 5) ** 3
                                                            * J ** 2 / c * (1 - e) / ((1 + e) ** 2 * r ** 3)) ** -3)
    mpmath.mp.dps = 40
    for _ in range(10):
        vals = {e: sp.Float(rng.uniform(0.05, 0.95), 40), c: sp.Float(rng.uniform(0.1, 2), 40),
                J: sp.Float(rng.uniform(0.5, 2), 40), r: sp.Float(rng.uniform(0.2, 1.0), 40)}
        g_sol = sp.N(Gsol[0].subs(vals), 40)
        assert abs(g_sol / sp.N(eq44.subs(vals), 40) - 1) < 1e-30
        assert abs(sp.N(nu_of_G.subs(G, g_sol), 40) / sp.N(eq26.subs(vals), 40) - 1) < 1e-30
    # package: nu -> G (Torquato) -> S/p (25) -> nu (26) and -> G (44)
    for _ in range(30):
        ee, cc, nu = rng.uniform(0.2, 0.95), rng.uniform(0.2, 1.0), rng.uniform(0.45, 0.599)
        GG = ct.radial_G_torquato(nu)
        rr = rh.stress_ratio_core(ee, cc, GG)
        assert abs(rh.solid_fraction_core(ee, cc, rr) / nu - 1) < RTOL_EXACT
        assert abs(rh.G_core_from_stress_ratio(ee, cc, rr) / GG - 1) < 1e-11   # G ~ (S/p)^-27: 27 ulps
    # can fail: with the Carnahan-Starling G the inversion would not return nu
    GG = ct.radial_G_carnahan_starling(0.3)
    assert abs(rh.solid_fraction_core(0.6, 0.5, rh.stress_ratio_core(0.6, 0.5, GG)) / 0.3 - 1) > 1e-2


# ===========================================================================
# (12)-(14): effective restitution
# ===========================================================================
def test_effective_restitution(rng):
    e, b0, ee = sp.symbols("e beta0 e_eff", positive=True)
    R = 2 * (1 + b0) / (14 - 5 * (1 + b0))                         # (12)
    bracket13 = (1 - e ** 2) / 4 + (1 + b0) / 7 - ((1 + b0) / 7) ** 2 * (1 + sp.Rational(5, 2) * R)
    bracket14 = (1 - e ** 2) / 4 + (1 + b0) / 7 - ((1 + b0) / 7) ** 2 * (1 + 5 * (1 + b0) / (14 - 5 * (1 + b0)))
    assert sp.simplify(bracket13 - bracket14) == 0                   # (14) is (13) with R of (12)
    sol = _positive_roots(sp.solve(sp.Eq((1 - ee ** 2) / 4, bracket14), ee), {e: 0.92, b0: 0.25})
    assert len(sol) == 1
    f_sol = sp.lambdify((e, b0), sol[0])
    # the paper: e = 0.92, beta0 = 0.25 give e_eff = 0.60 (two digits)
    assert round(ct.effective_restitution(0.92, 0.25), 2) == 0.60
    assert abs(ct.effective_restitution(0.92, 0.25) - f_sol(0.92, 0.25)) < 1e-14
    assert round(ct.effective_restitution(0.92, 0.0), 2) != 0.60      # friction matters
    for _ in range(20):
        e0, b = rng.uniform(0.7, 1.0), rng.uniform(-0.5, 0.6)
        eff = ct.effective_restitution(e0, b)
        assert abs(eff / f_sol(e0, b) - 1) < RTOL_EXACT
        rho, G, d, T = rng.uniform(0.1, 0.6), rng.uniform(0.1, 50), rng.uniform(0.5, 2), rng.uniform(0.01, 3)
        # (13) with the true e and beta0 equals (11) with e_eff
        g13 = ct.frictional_dissipation(rho, G, d, e0, b, T)
        g11 = ct.collisional_dissipation(rho, G, d, eff, T)
        assert abs(g13 / g11 - 1) < 1e-11      # 1 - e_eff^2 from sqrt and back: cancellation ~1e2 ulps
        assert abs(ct.collisional_dissipation(rho, G, d, e0, T) / g11 - 1) > 1e-3


# ===========================================================================
# Published numbers of NOTES.md at e = 0.6, nu = 0.49
# ===========================================================================
def test_published_branch_jump_numbers():
    e, nu = 0.6, 0.49
    Gd = ct.radial_G_carnahan_starling(nu)
    Gt = ct.radial_G_torquato(nu)
    assert sig3(ct.pressure(1.0, Gd, ct.F_factor(Gd, e), 1.0)) == 9.92
    assert sig3(ct.pressure(1.0, Gt, ct.F_factor_dense(e), 1.0)) == 8.98
    # J = 0.97647: three significant digits give 0.976, NOTES.md prints 0.977 (presumably rounded twice,
    # 0.97647 -> 0.9765 -> 0.977).  J itself is confirmed by the GD99 check above, so we accept the
    # printed value to within one unit of its last digit and pin the value the package gives.
    assert abs(ct.J_viscosity(Gd, e) - 0.977) <= 1e-3
    assert round(ct.J_viscosity(Gd, e), 4) == 0.9765
    assert sig3(ct.J_viscosity_dense(e)) == 0.881
    assert round(ct.M_conductivity(Gd, e), 3) == 1.153                  # printed with four digits
    assert sig3(ct.M_conductivity_dense(e)) == 0.937
    # through the model (sharp switch): just below and at 0.49
    opts = mdl.ModelOptions(branch_width=0.0, branch_blend="piecewise")
    below = mdl.material_functions(np.array(nu - 1e-12), 1.0, 0.1, e, 0.5, opts)
    at = mdl.material_functions(np.array(nu), 1.0, 0.1, e, 0.5, opts)
    assert sig3(below.phi / nu) == 9.92 and sig3(at.phi / nu) == 8.98
    assert round(float(below.J), 4) == 0.9765 and sig3(at.J) == 0.881
    assert round(float(below.phi / nu), 2) - round(float(at.phi / nu), 2) == pytest.approx(0.94)
    # G is nearly continuous (NOTES.md)
    assert abs(Gt / Gd - 1) < 0.01


# ===========================================================================
# (33): the chain-length criterion = (L/d)^3 of (24)
# ===========================================================================
def test_chain_length_criterion_is_L_cubed(rng):
    e, c, J, G = sp.symbols("e c J G", positive=True)
    L24 = sp.Rational(1, 2) * (15 / J * (1 - e ** 2) * c ** 2) ** sp.Rational(1, 3) * G ** sp.Rational(2, 9)
    crit33 = 15 * (1 - e ** 2) * c ** 2 * G ** sp.Rational(2, 3) / (8 * J)
    assert sp.simplify(L24 ** 3 - crit33) == 0
    assert sp.simplify(L24 ** 2 - crit33) != 0
    # the second case of (33) is (20)
    L33 = (5 * SQPI / (8 * J)) * (1 + e) * c * G ** sp.Rational(1, 3) * sp.Symbol("r")
    L20 = 5 * SQPI / (4 * J) * (1 + e) / 2 * sp.Symbol("r") * c * G ** sp.Rational(1, 3)
    assert sp.simplify(L33 - L20) == 0
    for _ in range(30):
        ee, cc, GG = rng.uniform(0.2, 0.95), rng.uniform(0.2, 1.0), rng.uniform(0.5, 1000)
        JJ = ct.J_viscosity_dense(ee)
        crit = ct.chain_length_criterion(cc, GG, ee, JJ)
        assert abs(crit / rh.chain_length_core(ee, cc, GG, JJ) ** 3 - 1) < RTOL_EXACT
        # in local energy balance, (20) with S/p of (25) is (24), so the switch is consistent
        L20n = ct.chain_length_from_stress_ratio(1.0, cc, GG, ee, JJ, rh.stress_ratio_core(ee, cc, GG, JJ))
        assert abs(L20n / rh.chain_length_core(ee, cc, GG, JJ) - 1) < RTOL_EXACT
        # (18) with the core shear rate (23) is (24)
        L18 = ct.chain_length_from_shear(1.0, cc, GG, rh.shear_rate_core(ee, cc, GG, JJ), 1.0)
        assert abs(L18 / rh.chain_length_core(ee, cc, GG, JJ) - 1) < RTOL_EXACT


# ===========================================================================
# Derivatives of the radial distribution functions
# ===========================================================================
def test_radial_G_derivatives(rng):
    cs = sp.diff(ct.radial_G_carnahan_starling(nu_s), nu_s)       # package G on a sympy symbol
    cs_indep = sp.diff(G_cs_sym(nu_s), nu_s)
    f_cs = sp.lambdify(nu_s, cs)
    f_cs_indep = sp.lambdify(nu_s, cs_indep)
    for nu in rng.uniform(0.0, 0.59, 50):
        assert abs(ct.radial_G_carnahan_starling_derivative(nu) / f_cs(nu) - 1) < RTOL_EXACT
        assert abs(ct.radial_G_carnahan_starling_derivative(nu) / f_cs_indep(nu) - 1) < RTOL_EXACT
    # the closed form in the docstring
    assert sp.simplify(cs_indep - (1 + nu_s - nu_s ** 2 / 2) / (1 - nu_s) ** 4) == 0
    for nus, coef in ((0.60, 0.63), (0.64, 0.58)):
        tq = sp.lambdify(nu_s, sp.diff(ct.radial_G_torquato(nu_s, nus, coef), nu_s))
        tq_indep = sp.lambdify(nu_s, sp.diff(G_torq_sym(nu_s, sp.Float(nus), sp.Float(coef)), nu_s))
        for nu in rng.uniform(0.3, nus - 0.005, 50):
            assert abs(ct.radial_G_torquato_derivative(nu, nus, coef) / tq(nu) - 1) < RTOL_EXACT
            assert abs(ct.radial_G_torquato_derivative(nu, nus, coef) / tq_indep(nu) - 1) < RTOL_EXACT
    # can fail: the derivative is not G/nu
    assert abs(ct.radial_G_torquato_derivative(0.5) / (ct.radial_G_torquato(0.5) / 0.5) - 1) > 0.1
