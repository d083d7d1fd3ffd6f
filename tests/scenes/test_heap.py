"""Tests of the heap-flow theory (kinetic_bvp.scenes.heap.theory, eqs 42-57) and its figures.

Tolerances.  Closed-form identities are compared with adaptive quadrature run at
epsrel = 1e-13, so they must agree to rtol = 1e-10 (a few hundred ulps of slack for
the quadrature).  The exact-G Gauss-Legendre quadrature is analytic in t = s^1/2 and
converges geometrically (its n -> 2n change is ~1e-15); against double adaptive
quadrature we allow rtol = 1e-9.  Where a formula is shown to be *wrong* (printed
forms) we require a difference of several per cent, far above any numerical error.
"""
from __future__ import annotations

import math
import os

import numpy as np
import pytest
from scipy import integrate, optimize

from kinetic_bvp.scenes.heap import theory as heap
from kinetic_bvp.scenes.heap import figures as hf
from kinetic_bvp.physics import rheology as rh
from kinetic_bvp.physics.constitutive import J_viscosity_dense, chain_length_from_stress_ratio

QUAD = dict(epsabs=0.0, epsrel=1e-13, limit=200)
RTOL = 1e-10

# (tan theta, W/d, e, c) with H from (50); spans the range of Fig. 3 and other e, c.
CASES = [(0.42, 20.0, 0.6, 0.5), (0.5, 100.0, 0.6, 0.5), (0.58, 600.0, 0.6, 0.5),
         (0.45, 50.0, 0.8, 1.0), (0.55, 30.0, 0.4, 0.3)]


def _case(tan_theta, W, e, c, mu_w=0.25, alpha=0.40):
    H = heap.flow_depth(tan_theta, W, mu_w, alpha)
    return dict(H_over_d=H, tan_theta=tan_theta, alpha=alpha, mu_w=mu_w, H_over_W=H / W,
                e=e, c=c)


def _numerical_depth_average(profile, H):
    """(1/H) int_0^H u dy with s = p/p0 = 1 - y/H, by adaptive quadrature in y."""
    val, _ = integrate.quad(lambda y: profile(1.0 - y / H), 0.0, H, **QUAD)
    return val / H


# ---------------------------------------------------------------------------
# (49), (50), (53), (44)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("tan_theta,W,e,c", CASES)
def test_stress_ratio_profile_limits_and_mean(tan_theta, W, e, c):
    k = _case(tan_theta, W, e, c)
    args = (k["tan_theta"], k["alpha"], k["mu_w"], k["H_over_W"])
    # base at yield, free surface at tan(theta) (with 50), linear in between
    assert heap.stress_ratio_profile(1.0, *args) == pytest.approx(k["alpha"], rel=1e-14)
    assert heap.stress_ratio_profile(1e-12, *args) == pytest.approx(tan_theta, rel=1e-10)
    mean, _ = integrate.quad(lambda s: heap.stress_ratio_profile(s, *args), 0.0, 1.0, **QUAD)
    assert mean == pytest.approx(heap.mean_stress_ratio(tan_theta, k["mu_w"], k["H_over_W"]),
                                 rel=RTOL)
    # G-bar is (44) at (53): inverting with (25) returns the mean stress ratio
    Gb = heap.G_bar(tan_theta, k["mu_w"], k["H_over_W"], e, c)
    assert rh.stress_ratio_core(e, c, Gb) == pytest.approx(mean, rel=RTOL)


def test_stress_ratio_profile_is_printed_49():
    """The regrouped (49) equals the printed arrangement, also when (50) does not hold."""
    s = np.linspace(0.05, 1.0, 40)
    for tan_theta, alpha, mu_w, HW in [(0.5, 0.4, 0.25, 0.4), (0.5, 0.4, 0.25, 0.1), (0.45, 0.3, 0.1, 2.0)]:
        printed = alpha / s - (1 / s - 1) * tan_theta + mu_w * (1 / s ** 2 - 1) * s * HW
        np.testing.assert_allclose(heap.stress_ratio_profile(s, tan_theta, alpha, mu_w, HW),
                                   printed, rtol=1e-12, atol=1e-13)


def test_flow_depth_50():
    assert heap.flow_depth(0.5, 100.0, 0.25, 0.4) == pytest.approx(40.0, rel=1e-14)
    r = heap.solve_heap(26.0, 100.0)
    assert r["H_over_d"] / 100.0 == pytest.approx((math.tan(math.radians(26.0)) - 0.4) / 0.25,
                                                  rel=1e-14)


# ---------------------------------------------------------------------------
# (54) integrates (52); (55) is the depth average of (54); the sign of (55)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("tan_theta,W,e,c", CASES)
def test_velocity_54_integrates_52_with_G_bar(tan_theta, W, e, c):
    k = _case(tan_theta, W, e, c)
    H = k["H_over_d"]
    Gb = heap.G_bar(tan_theta, k["mu_w"], k["H_over_W"], e, c)

    def dudy(y):
        s = 1.0 - y / H
        sp = heap.stress_ratio_profile(s, tan_theta, k["alpha"], k["mu_w"], k["H_over_W"])
        return heap.shear_rate_profile(s, H, sp, Gb, e)

    for frac in (0.1, 0.37, 0.8, 1.0):
        u_num, _ = integrate.quad(dudy, 0.0, frac * H, **QUAD)
        u_54 = heap.velocity_profile(1.0 - frac, **k)
        assert u_54 == pytest.approx(u_num, rel=RTOL)
    assert heap.velocity_profile(1.0, **k) == 0.0  # u(p0) = 0


@pytest.mark.parametrize("tan_theta,W,e,c", CASES)
def test_depth_average_55_equals_numerical_average_of_54(tan_theta, W, e, c):
    k = _case(tan_theta, W, e, c)
    U_num = _numerical_depth_average(lambda s: heap.velocity_profile(s, **k), k["H_over_d"])
    assert heap.depth_averaged_velocity(**k) == pytest.approx(U_num, rel=RTOL)


def test_depth_average_55_without_free_surface_condition():
    """(54) and (55) hold for any H (the 1/s terms of (49) are integrable); G given explicitly."""
    k = dict(H_over_d=17.0, tan_theta=0.5, alpha=0.4, mu_w=0.25, H_over_W=0.15, e=0.6, c=0.5, G=40.0)
    U_num = _numerical_depth_average(lambda s: heap.velocity_profile(s, **k), k["H_over_d"])
    assert heap.depth_averaged_velocity(**k) == pytest.approx(U_num, rel=RTOL)


def test_bracket_averages_of_54():
    """The three brackets of (54) average to -1/3, 2/5 and 20/21 over the depth (NOTES.md)."""
    avg = lambda f: integrate.quad(f, 0.0, 1.0, **QUAD)[0]  # noqa: E731
    assert avg(lambda s: math.sqrt(s) - 1.0) == pytest.approx(-1.0 / 3.0, rel=RTOL)
    assert avg(lambda s: 2 - 3 * s ** 0.5 + s ** 1.5) == pytest.approx(2.0 / 5.0, rel=RTOL)
    assert avg(lambda s: 4 - 5 * s ** 0.5 + s ** 2.5) == pytest.approx(20.0 / 21.0, rel=RTOL)


@pytest.mark.parametrize("tan_theta,W,e,c", CASES)
def test_sign_fix_of_55(tan_theta, W, e, c):
    """With the printed '- (20/7) mu_w H/W' (55) is not the average of (54); with '+' it is."""
    k = _case(tan_theta, W, e, c)
    U_num = _numerical_depth_average(lambda s: heap.velocity_profile(s, **k), k["H_over_d"])
    Gb = heap.G_bar(tan_theta, k["mu_w"], k["H_over_W"], e, c)
    pre = heap.velocity_prefactor(Gb, e) * k["H_over_d"] ** 1.5
    printed = pre * (5 * k["alpha"] - 2 * tan_theta - (20 / 7) * k["mu_w"] * k["H_over_W"])
    corrected = pre * (5 * k["alpha"] - 2 * tan_theta + (20 / 7) * k["mu_w"] * k["H_over_W"])
    assert corrected == pytest.approx(U_num, rel=RTOL)
    assert heap.depth_averaged_velocity(**k) == pytest.approx(corrected, rel=1e-14)
    # with H from (50) the printed form is low by (40/7)(tan - alpha) / ((15 alpha + 6 tan)/7)
    assert abs(printed - U_num) / U_num > 0.05


def test_flow_rate_56():
    r = heap.solve_heap(27.0, 60.0)
    assert r["flow_rate"] == pytest.approx(0.60 * r["H_over_d"] * r["U_over_sqrt_gd_cos"], rel=1e-14)
    assert r["flow_rate_exact_G"] == pytest.approx(
        0.60 * r["H_over_d_exact_G"] * r["U_over_sqrt_gd_cos_exact_G"], rel=1e-14)


# ---------------------------------------------------------------------------
# (57): elimination of G between (20) with L = d and (25)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("e", [0.3, 0.6, 0.8, 0.95])
@pytest.mark.parametrize("c", [0.5, 1.0, 2.0])
def test_57_from_elimination_of_G(e, c):
    J = J_viscosity_dense(e)

    def L_minus_d(sp):  # (20) with G from (44) = (25) inverted, minus one diameter
        G = rh.G_core_from_stress_ratio(e, c, sp)
        return chain_length_from_stress_ratio(1.0, c, G, e, J, sp) - 1.0

    sp = optimize.brentq(L_minus_d, 0.01, 5.0, xtol=1e-15, rtol=1e-15, maxiter=200)
    assert heap.tan_theta_max(e) == pytest.approx(sp, rel=RTOL)  # independent of c
    # and the chain length (24) at that G is one diameter
    assert rh.chain_length_core(e, c, rh.G_core_from_stress_ratio(e, c, sp)) == pytest.approx(1.0, rel=RTOL)
    assert heap.chain_length_at_stress_ratio(sp, e) == pytest.approx(1.0, rel=RTOL)


def test_57_value_and_printed_form():
    e = 0.6
    assert float(heap.tan_theta_max(e)) == pytest.approx(0.58, abs=5e-4)  # the number the text quotes
    printed = math.sqrt(24 / (5 * math.pi) * (1 - e) / (1 + e))  # without J
    assert printed == pytest.approx(0.618, abs=5e-4)
    assert abs(printed - heap.tan_theta_max(e)) > 0.03


# ---------------------------------------------------------------------------
# exact G
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("alpha", [0.3, 0.4, 0.5, 0.58])
def test_exact_G_equals_closed_form_when_G_is_constant(alpha):
    """mu_w = 0 and tan(theta) = alpha: S/p = alpha throughout, G is constant, both must agree."""
    k = dict(H_over_d=37.3, tan_theta=alpha, alpha=alpha, mu_w=0.0, H_over_W=0.0, e=0.6, c=0.5)
    np.testing.assert_allclose(heap.stress_ratio_profile(np.linspace(0.01, 1, 9), alpha, alpha, 0.0, 0.0),
                               alpha, rtol=1e-15)
    assert heap.depth_averaged_velocity_exact_G(**k) == pytest.approx(
        heap.depth_averaged_velocity(**k), rel=1e-12)
    s = np.linspace(0.0, 1.0, 11)
    np.testing.assert_allclose(heap.velocity_profile_exact_G(s, **k), heap.velocity_profile(s, **k),
                               rtol=1e-12, atol=1e-14)


def test_exact_G_approaches_closed_form_as_mu_w_H_over_W_vanishes():
    """With (50), S/p = f-bar + delta (1/2 - s), delta = tan - alpha = mu_w H/W.  Since
    G^-1/2 ~ (S/p)^4.5 and u weights the depth with s^3/2, linearising
    U_exact/U_closed = int s^3/2 f^5.5 ds / (f-bar^4.5 int s^3/2 f ds) gives
    1 - (27/28) delta/f-bar + O(delta^2): G-bar at the *unweighted* mean (53) leaves a
    first-order error.  Check the coefficient as delta -> 0 (error O(delta), rtol 1e-3)."""
    for delta in (1e-4, 3e-5):
        tan_theta = 0.4 + delta
        r = heap.solve_heap(math.degrees(math.atan(tan_theta)), 100.0)
        f_bar = r["stress_ratio_mean"]
        assert r["relative_difference_exact_G"] * f_bar / delta == pytest.approx(-27 / 28, rel=1e-3)


@pytest.mark.parametrize("tan_theta,W,e,c", CASES)
def test_exact_G_quadrature_against_adaptive_quadrature(tan_theta, W, e, c):
    k = _case(tan_theta, W, e, c)
    H = k["H_over_d"]
    J = J_viscosity_dense(e)

    def dudp_hat(p_hat):  # -du/d(p-hat) from (52), T from (43) with the local G
        s = p_hat / H
        sp = heap.stress_ratio_profile(s, tan_theta, k["alpha"], k["mu_w"], k["H_over_W"])
        G = rh.G_core_from_stress_ratio(e, c, sp)
        T = heap.temperature_profile(s, H, G, e)
        return 5 * math.sqrt(math.pi) / (4 * J) * (1 + e) * math.sqrt(T) * sp

    def u(s):
        return integrate.quad(dudp_hat, s * H, H, **QUAD)[0]

    for s in (0.0, 0.2, 0.5, 0.9):
        assert heap.velocity_profile_exact_G(s, **k) == pytest.approx(u(s), rel=1e-10)
    U_num = integrate.quad(u, 0.0, 1.0, epsabs=0.0, epsrel=1e-11)[0]
    assert heap.depth_averaged_velocity_exact_G(**k) == pytest.approx(U_num, rel=1e-9)
    assert heap.exact_G_quadrature_error(tan_theta, k["alpha"], k["mu_w"], k["H_over_W"], e, c) < 1e-12


def test_exact_G_difference_independent_of_width():
    a = heap.solve_heap(28.0, 20.0)["relative_difference_exact_G"]
    b = heap.solve_heap(28.0, 600.0)["relative_difference_exact_G"]
    assert a == pytest.approx(b, rel=1e-10)
    assert a < 0  # G is larger (T smaller) towards the base, where S/p = alpha


def test_exact_G_requires_free_surface_condition():
    with pytest.raises(ValueError, match="H_over_W"):
        heap.depth_averaged_velocity_exact_G(20.0, 0.5, 0.4, 0.25, 0.1)


# ---------------------------------------------------------------------------
# Range of validity and solve_heap
# ---------------------------------------------------------------------------
def test_no_flow_raises():
    with pytest.raises(ValueError) as err:
        heap.solve_heap(21.0, 100.0)
    msg = str(err.value)
    assert "inclination_deg" in msg and "21" in msg and "no flow" in msg and "21.8" in msg
    assert err.value.key == "inclination_deg" and err.value.outcome == "no_flow"
    with pytest.raises(ValueError, match="inclination_deg"):
        heap.solve_heap(21.79, 100.0)  # tan = 0.39995 < alpha


def test_beyond_57_raises():
    with pytest.raises(ValueError) as err:
        heap.solve_heap(30.2, 100.0)
    msg = str(err.value)
    assert "inclination_deg" in msg and "30.2" in msg and "(57)" in msg and "30.12" in msg
    assert err.value.outcome == "beyond_dense_limit"
    assert heap.solve_heap(30.11, 100.0)["outcome"] == "converged"


def test_report_mode():
    r = heap.solve_heap(31.0, 100.0, on_invalid="report")
    assert r["outcome"] == "beyond_dense_limit" and math.isnan(r["flow_rate"])
    assert "inclination_deg" in r["message"]
    assert heap.solve_heap(20.0, 100.0, on_invalid="report")["outcome"] == "no_flow"
    with pytest.raises(ValueError, match="width_over_d"):  # other bad inputs always raise
        heap.solve_heap(25.0, -1.0, on_invalid="report")


@pytest.mark.parametrize("kwargs,key", [
    (dict(width_over_d=0.0), "width_over_d"), (dict(mu_w=0.0), "mu_w"),
    (dict(restitution=1.0), "restitution"), (dict(chain_constant=-1.0), "chain_constant"),
    (dict(alpha=0.6), "alpha"), (dict(inclination_deg=95.0), "inclination_deg")])
def test_invalid_inputs(kwargs, key):
    args = dict(inclination_deg=25.0, width_over_d=100.0) | kwargs
    with pytest.raises(ValueError, match=key):
        heap.solve_heap(**args)


def test_solve_heap_keys_and_range():
    keys = {"H_over_d", "U_over_sqrt_gd_cos", "flow_rate", "H_over_d_exact_G",
            "U_over_sqrt_gd_cos_exact_G", "flow_rate_exact_G", "tan_theta_max", "outcome", "message"}
    lo, hi = heap.inclination_range_deg()
    for th in np.linspace(lo + 0.01, hi, 7):
        r = heap.solve_heap(float(th), 100.0)
        assert keys <= set(r) and r["outcome"] == "converged"
        assert r["H_over_d_exact_G"] == r["H_over_d"]
        assert 0 < r["flow_rate_exact_G"] < r["flow_rate"]
        assert 1.0 - 1e-12 <= r["chain_length_surface"] <= r["chain_length_base"]
        assert 0.49 < r["nu_bar"] < 0.60  # G-bar is in the dense branch


def test_jop_laws():
    assert heap.jop2005_flow_depth(heap.MU_S_JOP, 100.0) == 0.0
    assert heap.jop2005_flow_depth(heap.MU_S_JOP + 0.025, 100.0) == pytest.approx(10.0)
    assert heap.jop2006_friction(1e-12) == pytest.approx(heap.MU_S_JOP, abs=1e-10)
    assert heap.jop2006_friction(heap.I0_JOP) == pytest.approx(0.5 * (heap.MU_S_JOP + heap.MU_2_JOP))


# ---------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------
def _is_png(path):
    with open(path, "rb") as fh:
        return fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_figure3(tmp_path):
    res = hf.figure3(tmp_path, widths=(30, 300))
    assert os.path.exists(res.path) and _is_png(res.path)
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".tmp")]
    assert {r["width_over_d"] for r in res.rows} == {30.0, 300.0}
    model = [r for r in res.rows if not math.isnan(r["flow_rate_closed_form"])]
    assert model and all(0.4 < r["tan_theta"] <= r["tan_theta_max"] + 1e-12 for r in model)
    csv_path = hf.write_rows_csv(res.rows, tmp_path / "fig3.csv")
    assert sum(1 for _ in open(csv_path)) == len(res.rows) + 1


def test_rheology_figure(tmp_path):
    res = hf.rheology_figure(tmp_path, chain_lengths=(20, 40))
    assert _is_png(res.path)
    for r in res.rows:  # the curve parametrised by G through (25), (27) is eq. (28)
        assert r["stress_ratio_eq28"] == pytest.approx(r["stress_ratio"], rel=1e-12)
        assert 0.49 - 1e-12 <= r["solid_fraction"] < 0.60
    marks = {r["marker"]: r for r in res.rows if r["marker"]}
    assert set(marks) == {"L = 1 d", "L = 20 d", "L = 40 d"}
    assert marks["L = 20 d"]["chain_length_over_d"] == pytest.approx(20.0, rel=1e-12)
    assert marks["L = 1 d"]["stress_ratio"] == pytest.approx(float(heap.tan_theta_max()), rel=1e-12)


# ---------------------------------------------------------------------------
# Gaps found by mutation testing (docs/mutation.md, "heap.py")
# ---------------------------------------------------------------------------
def test_parameters_are_the_printed_ones():
    """The paper's material and Fig. 3 parameters, and Jop et al.'s mu(I) fit, as published.

    Sources: paper (shared/paper/jenkins-berzi-dense-inclined-flows.txt) "We take e = 0.60,
    psi = pi/3, and c = 0.50" (and "the value c-hat = 0.50" after (17)); Fig. 3 "a coefficient
    of sidewall friction of 0.25 and a yield stress ratio of 0.40".  Jop, Forterre & Pouliquen
    (2006), via NOTES.md: mu_s = tan 20.9 deg, mu_2 = tan 32.76 deg, I_0 = 0.279.  The printed
    numbers are exact decimals, so they are compared exactly; the tangents to 1e-15 (an
    equivalent evaluation of tan may differ in the last ulp)."""
    assert heap.RESTITUTION_PAPER == 0.60 and heap.CHAIN_CONSTANT_PAPER == 0.50
    assert heap.MU_W_PAPER == 0.25 and heap.ALPHA_PAPER == 0.40
    assert heap.MU_S_JOP == pytest.approx(math.tan(20.9 * math.pi / 180.0), rel=1e-15)
    assert heap.MU_2_JOP == pytest.approx(math.tan(32.76 * math.pi / 180.0), rel=1e-15)
    assert heap.I0_JOP == 0.279


def test_exact_G_profile_requires_free_surface_condition():
    """velocity_profile_exact_G needs (50) too: H/W = (0.5 - 0.4)/0.25 = 0.4 there, 0.1 is refused."""
    with pytest.raises(heap.HeapInputError) as err:
        heap.velocity_profile_exact_G(0.5, 20.0, 0.5, 0.4, 0.25, 0.1)
    assert err.value.key == "H_over_W" and "(eq. 50)" in err.value.allowed
    assert np.isfinite(heap.velocity_profile_exact_G(0.5, 20.0, 0.5, 0.4, 0.25, 0.4))  # (50) holds


def _exact_G_U_adaptive(tan_theta, alpha, mu_w, HW, e, c, H=1.0):
    """U of (52) with the local G, T from (43), by nested adaptive quadrature (no Gauss rule):
    U = int_0^1 u(s) ds, u(s) = int_{sH}^{H} (-du/dp-hat) dp-hat."""
    J = J_viscosity_dense(e)

    def dudp_hat(p_hat):
        s = p_hat / H
        sp = heap.stress_ratio_profile(s, tan_theta, alpha, mu_w, HW)
        T = heap.temperature_profile(s, H, rh.G_core_from_stress_ratio(e, c, sp), e)
        return 5 * math.sqrt(math.pi) / (4 * J) * (1 + e) * math.sqrt(T) * sp

    u = lambda s: integrate.quad(dudp_hat, s * H, H, epsabs=0.0, epsrel=1e-12)[0]  # noqa: E731
    return integrate.quad(u, 0.0, 1.0, epsabs=0.0, epsrel=1e-11)[0]


def test_quadrature_error_estimate_is_the_change_from_n_to_2n_points():
    """exact_G_quadrature_error(n) = |U_n - U_2n| / |U_2n| (its docstring), and at a small n,
    where the Gauss rule is visibly unconverged, it measures the true error of U_n.

    Case: tan(theta) = 0.5, alpha = 0.4, mu_w = 0.25, H/W from (50) = 0.4, e = 0.6, c = 0.5,
    n = 3 (estimate 3.6e-3).
    * Definition: U_3 and U_6 from depth_averaged_velocity_exact_G (itself checked against
      adaptive quadrature above), at H = 30 d (the estimate is relative: H^3/2 cancels).  U is
      exact to ~1e-16 relative, so the estimate to ~1e-13: rel = 1e-9.  With 9 points instead
      of 6 the estimate moves by 1.1e-6 relative (measured), 1000x that tolerance; the product
      |U_3 - U_6| |U_6| instead of the ratio is off by a factor U^2 = 2e-3.
    * The true error: against nested adaptive quadrature (epsrel 1e-11).  Convergence is
      geometric, U_6's own error (4e-9) is 1.1e-6 of U_3's (measured), so estimate / true
      error = 1 to rel = 1e-4."""
    n = 3
    tan_theta, alpha, mu_w, e, c = 0.5, 0.4, 0.25, 0.6, 0.5
    HW = (tan_theta - alpha) / mu_w
    est = heap.exact_G_quadrature_error(tan_theta, alpha, mu_w, HW, e, c, n)
    Un = heap.depth_averaged_velocity_exact_G(30.0, tan_theta, alpha, mu_w, HW, e, c, n)
    U2n = heap.depth_averaged_velocity_exact_G(30.0, tan_theta, alpha, mu_w, HW, e, c, 2 * n)
    assert est == pytest.approx(abs(Un - U2n) / abs(U2n), rel=1e-9)
    U_ref = _exact_G_U_adaptive(tan_theta, alpha, mu_w, HW, e, c)
    U1 = heap.depth_averaged_velocity_exact_G(1.0, tan_theta, alpha, mu_w, HW, e, c, n)
    assert est == pytest.approx(abs(U1 - U_ref) / U_ref, rel=1e-4)
    assert 1e-3 < est < 1e-2            # visibly unconverged at n = 3, so the checks above bite


# Each bad input is refused by its own check, with its own allowed range and outcome (a later
# check would reject most of them too, but with another message or as no_flow/beyond the limit).
# The allowed texts are the ones check_heap_inputs documents for each check.
RANGE = "0 < inclination < 90 deg"
BAD_INPUTS = [
    (dict(restitution=0.0), "restitution", "0 < e < 1", "invalid_input"),         # elastic limit e = 0 excluded
    (dict(restitution=1.0), "restitution", "0 < e < 1", "invalid_input"),
    (dict(restitution="x"), "restitution", "a real number", "invalid_input"),
    (dict(inclination_deg=0.0), "inclination_deg", RANGE, "invalid_input"),
    (dict(inclination_deg=90.0), "inclination_deg", RANGE, "invalid_input"),
    (dict(inclination_deg=95.0), "inclination_deg", RANGE, "invalid_input"),
    (dict(inclination_deg=math.nan), "inclination_deg", RANGE, "invalid_input"),
    (dict(inclination_deg=None), "inclination_deg", "a real number", "invalid_input"),
    (dict(width_over_d="wide"), "width_over_d", "a real number", "invalid_input"),
    (dict(alpha=0.0), "alpha", "a finite number > 0", "invalid_input"),
    (dict(alpha=math.nan), "alpha", "a finite number > 0", "invalid_input"),
    (dict(chain_constant=math.inf), "chain_constant", "a finite number > 0", "invalid_input"),
]


@pytest.mark.parametrize("kwargs,key,allowed,outcome", BAD_INPUTS,
                         ids=[f"{k}={v!r}" for kw, *_ in BAD_INPUTS for k, v in kw.items()])
def test_each_bad_input_has_its_own_message(kwargs, key, allowed, outcome):
    args = dict(inclination_deg=25.0, width_over_d=100.0) | kwargs
    with pytest.raises(heap.HeapInputError) as err:
        heap.check_heap_inputs(**args)
    assert (err.value.key, err.value.allowed, err.value.outcome) == (key, allowed, outcome)
    assert str(err.value).startswith(f"{key} = {kwargs[key]!r} is out of range; allowed: {allowed}.")
    with pytest.raises(heap.HeapInputError, match=key):      # report mode raises these too
        heap.solve_heap(**args, on_invalid="report")


def test_alpha_at_the_dense_limit_leaves_no_inclination():
    """alpha = tan(theta_max) exactly: (50) needs tan(theta) > alpha, (57) tan(theta) <= tan(theta_max);
    no inclination satisfies both, so alpha itself is refused (the boundary is the code's own
    tan_theta_max, so that the comparison is exact)."""
    tmax = float(heap.tan_theta_max(0.6))
    with pytest.raises(heap.HeapInputError) as err:
        heap.check_heap_inputs(30.0, 100.0, alpha=tmax, restitution=0.6)
    assert err.value.key == "alpha" and err.value.allowed.startswith("alpha < tan_theta_max")
    heap.check_heap_inputs(30.0, 100.0, alpha=0.99 * tmax, restitution=0.6)   # tan 30 deg = 0.5774: in range


def test_no_flow_at_and_below_the_yield_ratio():
    """tan(theta) = alpha gives H = 0 from (50): no flow, the lower bound is exclusive.  A small
    positive inclination (0.5 deg, tan = 0.0087 < alpha = 0.4) is no flow too, not an invalid input."""
    alpha = math.tan(math.radians(25.0))                   # so that tan(theta) == alpha exactly
    with pytest.raises(heap.HeapInputError) as err:
        heap.check_heap_inputs(25.0, 100.0, alpha=alpha)
    assert err.value.key == "inclination_deg" and err.value.outcome == "no_flow"
    r = heap.solve_heap(0.5, 100.0, on_invalid="report")
    assert r["outcome"] == "no_flow" and math.isnan(r["H_over_d"])


def test_on_invalid_must_be_raise_or_report():
    with pytest.raises(ValueError, match="on_invalid must be 'raise' or 'report'"):
        heap.solve_heap(25.0, 100.0, on_invalid="ignore")


def test_report_mode_keeps_tan_theta_max():
    """A no-flow or beyond-the-limit result still carries tan(theta_max) of (57): 0.58 at e = 0.6,
    the number the paper's text quotes (to its two digits: abs 5e-3)."""
    for deg in (20.0, 31.0):
        r = heap.solve_heap(deg, 100.0, on_invalid="report")
        assert r["outcome"] in ("no_flow", "beyond_dense_limit")
        assert r["tan_theta_max"] == pytest.approx(0.58, abs=5e-3)


@pytest.mark.parametrize("e", [1.5, -0.5])
def test_restitution_outside_the_theory_is_refused_before_any_formula(e):
    """e outside (0, 1) is refused with the restitution message, and nothing is evaluated at it
    first: (57) at e = 1.5 is the root of a negative number (a RuntimeWarning, an error here)."""
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(heap.HeapInputError) as err:
            heap.solve_heap(25.0, 100.0, restitution=e, on_invalid="report")
    assert err.value.key == "restitution" and err.value.allowed == "0 < e < 1"
