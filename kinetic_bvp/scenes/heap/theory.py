"""Algebraic theory of dense flow over an erodible heap between frictional sidewalls.

Jenkins & Berzi, section "Algebraic Theory", eqs (42)-(57), with the corrections
of ``shared/paper/NOTES.md`` (each one checked in ``tests/scenes/test_heap.py``):

* (42), (54), (55): ``cos(phi)`` is an OCR slip for ``cos(theta)``;
* (55): the last term of the bracket is ``+ (20/7) mu_w H/W``, not ``-``: it is
  the depth average of (54), whose three brackets average to -1/3, 2/5 and 20/21;
* (57): ``(S/p)^2 = (24 J / (5 pi)) (1-e)/(1+e)``; the factor J is missing in the
  print.  With it, S/p = 0.580 at e = 0.6, the number the text quotes (the printed
  form gives 0.618).

Units and variables
-------------------
d = g = 1 (rho cancels).  Depths are in diameters d, velocities in
(g d cos theta)^1/2, the flow rate per unit width in d (g d cos theta)^1/2.  The
natural coordinate through the layer is ``s = p/p0 = (H - y)/H`` (eq. 42 with
p0 = rho g H cos theta): s = 1 at the base of the flowing layer (y = 0, where
the material is at yield) and s = 0 at the free surface (y = H).

Two velocity fields are provided:

* the paper's closed form (54)-(56), with G frozen at G-bar, the value of (44) at
  the mean stress ratio (53);
* the "exact-G" integral of (52): G follows the local S/p of (49) through (44)
  and T follows (43) with that local G.  It is evaluated by Gauss-Legendre
  quadrature in t = s^1/2 (the integrand is then analytic on [0, 1]).

With H from (50), S/p = tan(theta) - (tan(theta) - alpha) s is linear in s, from
tan(theta) at the surface to alpha at the base; the ratio of the exact-G to the
closed-form velocities therefore depends on tan(theta), alpha, e and c only, not on
the width W.

The measured law of Jop, Forterre & Pouliquen (2005), tan(theta) = mu_s + mu_w h/W,
and the mu(I) law of Jop, Forterre & Pouliquen (2006) are included for comparison.
"""
from __future__ import annotations

import math

import numpy as np

from ...physics import backend as bk
from ...physics.constitutive import NU_SINGULAR, SQRT_PI, TORQUATO_COEFFICIENT, J_viscosity_dense
from ...physics.rheology import G_core_from_stress_ratio
from ...status import Status

# ---------------------------------------------------------------------------
# Parameters of the paper's Fig. 3 and reference data (NOTES.md)
# ---------------------------------------------------------------------------
#: Sidewall friction coefficient used by the paper for Fig. 3.
MU_W_PAPER = 0.25
#: Yield stress ratio at the base of the flowing layer used by the paper for Fig. 3.
ALPHA_PAPER = 0.40
#: Effective coefficient of restitution and chain constant c of the paper.
RESTITUTION_PAPER = 0.60
CHAIN_CONSTANT_PAPER = 0.50
#: Solid fraction assumed in the flow rate (56).
SOLID_FRACTION_HEAP = 0.60

#: mu(I) of the glass beads (Jop, Forterre & Pouliquen 2006, via NOTES.md).
MU_S_JOP = math.tan(math.radians(20.9))
MU_2_JOP = math.tan(math.radians(32.76))
I0_JOP = 0.279

#: Channel widths W/d used for Fig. 3.  The paper does not name its three widths
#: and we could not retrieve Jop et al. (2005) itself; these span the range of
#: widths that paper is recalled to cover (about 20 to 600 d), log-spaced
#: (sqrt(20 * 600) = 110 ~ 100).  See docs/heap.md.
FIGURE3_WIDTHS = (20.0, 100.0, 600.0)

#: Default Gauss-Legendre order of the exact-G quadrature (error far below 1e-12:
#: see :func:`exact_G_quadrature_error` and the tests).
N_QUADRATURE = 48

OUTCOMES = (Status.CONVERGED, Status.NO_FLOW, Status.BEYOND_DENSE_LIMIT, Status.QUADRATURE_UNCONVERGED)


class HeapInputError(ValueError):
    """A heap case outside the range of the theory.

    Attributes: ``key`` (the input name, e.g. ``'inclination_deg'``), ``value``,
    ``allowed`` (a text description of the allowed range) and ``outcome`` (the
    failure class reported by :func:`solve_heap` with ``on_invalid='report'``).
    """

    def __init__(self, key, value, allowed, reason, outcome=Status.INVALID_INPUT):
        self.key, self.value, self.allowed, self.outcome = key, value, allowed, outcome
        super().__init__(f"{key} = {value!r} is out of range; allowed: {allowed}. {reason}")


# ---------------------------------------------------------------------------
# The closed-form theory, eqs (42)-(57)
# ---------------------------------------------------------------------------
def pressure_profile(depth_over_d):
    """p/(rho g d cos theta) = (H - y)/d, eq. (42) (with cos theta for the printed cos phi)."""
    return depth_over_d


def temperature_profile(p_over_p0, H_over_d, G, e):
    """T/(g d cos theta) = p/(2 (1+e) rho G) = s H / (2 (1+e) G), eq. (43); s = p/p0."""
    return p_over_p0 * H_over_d / (2.0 * (1.0 + e) * G)


def flow_depth(tan_theta, width_over_d, mu_w=MU_W_PAPER, alpha=ALPHA_PAPER):
    """H/d from the free-surface condition (50): 0 = alpha - tan(theta) + mu_w H/W.

    H/W = (tan(theta) - alpha)/mu_w.
    """
    return width_over_d * (tan_theta - alpha) / mu_w


def stress_ratio_profile(p_over_p0, tan_theta, alpha, mu_w, H_over_W):
    """S/p through the layer, eq. (49), s = p/p0, p/(rho g W cos theta) = s H/W.

    S/p = alpha/s - (1/s - 1) tan(theta) + mu_w (1/s^2 - 1) s H/W, evaluated in the
    algebraically identical, cancellation-free grouping
    S/p = (alpha - tan(theta) + mu_w H/W)/s + tan(theta) - mu_w (H/W) s,
    whose first term vanishes when the free-surface condition (50) holds.
    """
    surface_residual = alpha - tan_theta + mu_w * H_over_W
    return surface_residual / p_over_p0 + tan_theta - mu_w * H_over_W * p_over_p0


def mean_stress_ratio(tan_theta, mu_w, H_over_W):
    """Depth-averaged stress ratio, eq. (53): tan(theta) - (mu_w/2) H/W (assumes (50))."""
    return tan_theta - 0.5 * mu_w * H_over_W


def G_bar(tan_theta, mu_w, H_over_W, e=RESTITUTION_PAPER, c=CHAIN_CONSTANT_PAPER):
    """G-bar: G of eq. (44) evaluated at the mean stress ratio of eq. (53)."""
    return G_core_from_stress_ratio(e, c, mean_stress_ratio(tan_theta, mu_w, H_over_W))


def solid_fraction_from_G(G, nu_singular=NU_SINGULAR, coefficient=TORQUATO_COEFFICIENT):
    """nu from the dense-branch G = 0.63 nu/(0.60 - nu) (text after eq. 15), inverted."""
    return nu_singular * G / (coefficient + G)


def shear_rate_profile(p_over_p0, H_over_d, stress_ratio, G, e=RESTITUTION_PAPER):
    """du/dy in (g cos theta / d)^1/2: (5 pi^1/2 / (4J)) (1+e) T^1/2 S/p / d, eq. (51).

    T from (43) with the given G (G-bar for the closed form, the local G for exact-G).
    """
    J = J_viscosity_dense(e)
    T = temperature_profile(p_over_p0, H_over_d, G, e)
    return 5.0 * SQRT_PI / (4.0 * J) * (1.0 + e) * bk.sqrt(T) * stress_ratio


def velocity_prefactor(G, e=RESTITUTION_PAPER):
    """[pi (1+e) / (72 J^2 G)]^1/2, the prefactor of (54) and (55)."""
    J = J_viscosity_dense(e)
    return bk.sqrt(math.pi * (1.0 + e) / (72.0 * J * J * G))


def velocity_profile(p_over_p0, H_over_d, tan_theta, alpha, mu_w, H_over_W,
                     e=RESTITUTION_PAPER, c=CHAIN_CONSTANT_PAPER, G=None):
    """u/(g d cos theta)^1/2 at s = p/p0, eq. (54) (cos theta for the printed cos phi).

    u = -[pi (1+e)/(72 J^2 G)]^1/2 (H/d)^3/2 {15 alpha (s^1/2 - 1)
        + 5 (2 - 3 s^1/2 + s^3/2) tan(theta) - 3 mu_w (4 - 5 s^1/2 + s^5/2) H/W},
    the integral of (52) from u(p0) = 0 with G = G-bar (eqs 44, 53) unless G is given.
    """
    if G is None:
        G = G_bar(tan_theta, mu_w, H_over_W, e, c)
    r = bk.sqrt(p_over_p0)
    brace = (15.0 * alpha * (r - 1.0)
             + 5.0 * (2.0 - 3.0 * r + r ** 3) * tan_theta
             - 3.0 * mu_w * (4.0 - 5.0 * r + r ** 5) * H_over_W)
    return -velocity_prefactor(G, e) * H_over_d ** 1.5 * brace


def depth_averaged_velocity(H_over_d, tan_theta, alpha, mu_w, H_over_W,
                            e=RESTITUTION_PAPER, c=CHAIN_CONSTANT_PAPER, G=None):
    """U/(g d cos theta)^1/2 = (1/H) int_0^H u dy, eq. (55) as corrected in NOTES.md.

    U = [pi (1+e)/(72 J^2 G)]^1/2 (H/d)^3/2 (5 alpha - 2 tan(theta) + (20/7) mu_w H/W):
    the sign of the last term is + (the print has -); the depth averages of the
    three brackets of (54) are -1/3, 2/5 and 20/21.  G = G-bar unless given.
    """
    if G is None:
        G = G_bar(tan_theta, mu_w, H_over_W, e, c)
    bracket = 5.0 * alpha - 2.0 * tan_theta + (20.0 / 7.0) * mu_w * H_over_W
    return velocity_prefactor(G, e) * H_over_d ** 1.5 * bracket


def flow_rate(H_over_d, U, solid_fraction=SOLID_FRACTION_HEAP):
    """q/(d (g d cos theta)^1/2) = 0.60 (H/d) U/(g d cos theta)^1/2, eq. (56)."""
    return solid_fraction * H_over_d * U


def tan_theta_max(e=RESTITUTION_PAPER):
    """Largest S/p = tan(theta) of the dense theory, eq. (57) as corrected in NOTES.md.

    (S/p)^2 = (24 J / (5 pi)) (1-e)/(1+e): eliminating G between (20) with L = d and
    (25).  Above it the chain length at the free surface (where S/p = tan theta) is
    shorter than a diameter.  0.580 at e = 0.6.
    """
    J = J_viscosity_dense(e)
    return bk.sqrt(24.0 * J / (5.0 * math.pi) * (1.0 - e) / (1.0 + e))


def chain_length_at_stress_ratio(stress_ratio, e=RESTITUTION_PAPER):
    """L/d in local energy balance at a given S/p: (20) with G from (25), i.e. (tan_max/(S/p))^2.

    The elimination behind (57): L/d = (24 J/(5 pi)) (1-e)/(1+e) / (S/p)^2.
    """
    return (tan_theta_max(e) / stress_ratio) ** 2


# ---------------------------------------------------------------------------
# Exact-G: G follows the local S/p through (44)
# ---------------------------------------------------------------------------
def _check_free_surface(tan_theta, alpha, mu_w, H_over_W):
    residual = np.asarray(alpha - tan_theta + mu_w * H_over_W, dtype=float)
    if np.any(np.abs(residual) > 1e-9):
        raise HeapInputError(
            "H_over_W", H_over_W, "H/W = (tan(theta) - alpha)/mu_w (eq. 50)",
            "The exact-G integral needs the free-surface condition (50): otherwise S/p "
            "diverges at the surface and so does the integrand.")


def _exact_G_integrand(t, tan_theta, alpha, mu_w, H_over_W, e, c):
    """(S/p) G^-1/2 at s = t^2: the part of du/dp of (52) that varies with the local G."""
    sp = stress_ratio_profile(t * t, tan_theta, alpha, mu_w, H_over_W)
    return sp / np.sqrt(G_core_from_stress_ratio(e, c, sp))


def _exact_G_prefactor(H_over_d, e):
    """(5 pi^1/2/(4J)) ((1+e)/2)^1/2 (H/d)^3/2: (52) with T of (43), in units of (g d cos theta)^1/2."""
    J = J_viscosity_dense(e)
    return 5.0 * SQRT_PI / (4.0 * J) * math.sqrt((1.0 + e) / 2.0) * H_over_d ** 1.5


def velocity_profile_exact_G(p_over_p0, H_over_d, tan_theta, alpha, mu_w, H_over_W,
                             e=RESTITUTION_PAPER, c=CHAIN_CONSTANT_PAPER, n=N_QUADRATURE):
    """u/(g d cos theta)^1/2 at s = p/p0 from (52) with the local G of (44) and (49), T from (43).

    With p-hat = p/(rho g d cos theta) = s H, (52) reads
    du/dp-hat = -(5 pi^1/2/(4J)) ((1+e)/2)^1/2 p-hat^1/2 (S/p) G^-1/2, u(p0) = 0, so
    u(s) = (5 pi^1/2/(4J)) ((1+e)/2)^1/2 H^3/2 int_s^1 s'^1/2 (S/p)(s') G(s')^-1/2 ds'.
    With s' = t^2 the integral is int_sqrt(s)^1 2 t^2 (S/p) G^-1/2 dt, done by n-point
    Gauss-Legendre quadrature (the integrand is analytic in t).  Needs (50).
    """
    _check_free_surface(tan_theta, alpha, mu_w, H_over_W)
    s = np.asarray(p_over_p0, dtype=float)
    a = np.sqrt(s)[..., None]
    x, w = np.polynomial.legendre.leggauss(n)
    t = a + (1.0 - a) * (x + 1.0) / 2.0
    f = 2.0 * t * t * _exact_G_integrand(t, tan_theta, alpha, mu_w, H_over_W, e, c)
    integral = ((1.0 - a[..., 0]) / 2.0) * np.sum(w * f, axis=-1)
    return _exact_G_prefactor(H_over_d, e) * integral


def depth_averaged_velocity_exact_G(H_over_d, tan_theta, alpha, mu_w, H_over_W,
                                    e=RESTITUTION_PAPER, c=CHAIN_CONSTANT_PAPER,
                                    n=N_QUADRATURE):
    """U/(g d cos theta)^1/2 = (1/H) int_0^H u dy for the exact-G velocity of (52).

    dy = -H ds, so U = int_0^1 u(s) ds = K int_0^1 ds int_s^1 g(s') ds'
    = K int_0^1 s' g(s') ds' (order of integration exchanged), with
    g = s^1/2 (S/p) G^-1/2 and K the prefactor of :func:`velocity_profile_exact_G`.
    With s' = t^2: U = K int_0^1 2 t^4 (S/p) G^-1/2 dt (Gauss-Legendre, n points).
    Needs (50).
    """
    _check_free_surface(tan_theta, alpha, mu_w, H_over_W)
    x, w = np.polynomial.legendre.leggauss(n)
    t = (x + 1.0) / 2.0
    f = 2.0 * t ** 4 * _exact_G_integrand(t, tan_theta, alpha, mu_w, H_over_W, e, c)
    return _exact_G_prefactor(H_over_d, e) * 0.5 * np.sum(w * f)


def exact_G_quadrature_error(tan_theta, alpha, mu_w, H_over_W, e=RESTITUTION_PAPER,
                             c=CHAIN_CONSTANT_PAPER, n=N_QUADRATURE):
    """Relative change of the exact-G U between n and 2n Gauss-Legendre points (error estimate)."""
    u1 = depth_averaged_velocity_exact_G(1.0, tan_theta, alpha, mu_w, H_over_W, e, c, n)
    u2 = depth_averaged_velocity_exact_G(1.0, tan_theta, alpha, mu_w, H_over_W, e, c, 2 * n)
    return abs(u1 - u2) / abs(u2)


# ---------------------------------------------------------------------------
# Measurements
# ---------------------------------------------------------------------------
def jop2005_flow_depth(tan_theta, width_over_d, mu_s=MU_S_JOP, mu_w=MU_W_PAPER):
    """h/d from the measured law of Jop, Forterre & Pouliquen (2005): tan(theta) = mu_s + mu_w h/W.

    mu_s = tan 20.9 deg for these glass beads (NOTES.md); mu_w as in the model (0.25)
    unless given.  Negative below mu_s (no flow): callers mask it.
    """
    return width_over_d * (tan_theta - mu_s) / mu_w


def jop2006_friction(inertial_number, mu_s=MU_S_JOP, mu_2=MU_2_JOP, I0=I0_JOP):
    """mu(I) = mu_s + (mu_2 - mu_s)/(I0/I + 1), Jop, Forterre & Pouliquen (2006)."""
    return mu_s + (mu_2 - mu_s) / (I0 / inertial_number + 1.0)


# ---------------------------------------------------------------------------
# Range of validity and the case solver
# ---------------------------------------------------------------------------
def inclination_range_deg(alpha=ALPHA_PAPER, e=RESTITUTION_PAPER):
    """(lowest, highest) inclination in degrees: flow needs tan(theta) > alpha (50) and
    tan(theta) <= tan_theta_max(e) (57).  The lower bound is exclusive."""
    return math.degrees(math.atan(alpha)), math.degrees(math.atan(tan_theta_max(e)))


def check_heap_inputs(inclination_deg, width_over_d, mu_w=MU_W_PAPER, alpha=ALPHA_PAPER,
                      restitution=RESTITUTION_PAPER, chain_constant=CHAIN_CONSTANT_PAPER):
    """Raise :class:`HeapInputError` (a ValueError) if a heap case is outside the theory."""
    def number(key, value):
        try:
            return float(value)
        except (TypeError, ValueError):
            raise HeapInputError(key, value, "a real number", "") from None

    def positive(key, value):
        if not (math.isfinite(number(key, value)) and value > 0):
            raise HeapInputError(key, value, "a finite number > 0", "")
    positive("width_over_d", width_over_d)
    positive("mu_w", mu_w)
    positive("alpha", alpha)
    positive("chain_constant", chain_constant)
    if not 0.0 < number("restitution", restitution) < 1.0:
        raise HeapInputError("restitution", restitution, "0 < e < 1",
                             "The dense theory needs inelastic collisions (e < 1).")
    if not 0.0 < number("inclination_deg", inclination_deg) < 90.0:
        raise HeapInputError("inclination_deg", inclination_deg, "0 < inclination < 90 deg", "")
    lo, hi = inclination_range_deg(alpha, restitution)
    tmax = float(tan_theta_max(restitution))
    allowed = f"{lo:.4g} < inclination_deg <= {hi:.4g} (alpha < tan(theta) <= {tmax:.4f})"
    if alpha >= tmax:
        raise HeapInputError(
            "alpha", alpha, f"alpha < tan_theta_max = {tmax:.4f} (eq. 57, e = {restitution})",
            "No inclination satisfies both the yield condition at the base and the dense limit.")
    t = math.tan(math.radians(inclination_deg))
    if t <= alpha:
        raise HeapInputError(
            "inclination_deg", inclination_deg, allowed,
            f"tan(theta) = {t:.4f} <= alpha = {alpha}: the base stress ratio alpha is not "
            f"exceeded, so there is no flow (eq. 50 gives H/W = (tan(theta) - alpha)/mu_w <= 0).",
            outcome=Status.NO_FLOW)
    if t > tmax:
        raise HeapInputError(
            "inclination_deg", inclination_deg, allowed,
            f"tan(theta) = {t:.4f} exceeds the limit of eq. (57), tan(theta_max) = {tmax:.4f} "
            f"(e = {restitution}): the chain length at the free surface, where S/p = tan(theta), "
            f"would be shorter than one diameter and the dense theory does not apply there "
            f"(a dilute layer would sit on top).", outcome=Status.BEYOND_DENSE_LIMIT)


def _real_or_nan(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")


def solve_heap(inclination_deg, width_over_d, mu_w=MU_W_PAPER, alpha=ALPHA_PAPER,
               restitution=RESTITUTION_PAPER, chain_constant=CHAIN_CONSTANT_PAPER,
               solid_fraction=SOLID_FRACTION_HEAP, n_quadrature=N_QUADRATURE,
               on_invalid="raise") -> dict:
    """Heap flow between sidewalls: depth, mean velocity and flow rate, closed form and exact-G.

    Units d = g = 1; velocities in (g d cos theta)^1/2, q in d (g d cos theta)^1/2.
    Returns a dict with H_over_d (eq. 50), U_over_sqrt_gd_cos (55), flow_rate (56),
    the same three for the exact-G integral (H is the same), tan_theta_max (57),
    outcome and message, plus diagnostics (tan_theta, mean stress ratio (53), G_bar,
    nu_bar, chain lengths at the surface and base, the quadrature error estimate and
    the relative difference exact-G vs closed form).

    A case outside the theory (tan(theta) <= alpha: no flow; tan(theta) above (57))
    raises :class:`HeapInputError`, a ValueError naming the key, value and allowed
    range.  With ``on_invalid='report'`` those two cases return NaN values with
    outcome 'no_flow' or 'beyond_dense_limit' instead; other bad inputs always raise.
    """
    if on_invalid not in ("raise", "report"):
        raise ValueError(f"on_invalid must be 'raise' or 'report', not {on_invalid!r}")
    e, c = restitution, chain_constant
    nan = float("nan")
    th, ef = _real_or_nan(inclination_deg), _real_or_nan(e)    # checked below: no TypeError here
    result = dict(inclination_deg=inclination_deg, width_over_d=width_over_d, mu_w=mu_w,
                  alpha=alpha, restitution=e, chain_constant=c,
                  tan_theta=math.tan(math.radians(th)) if math.isfinite(th) else nan,
                  tan_theta_max=float(tan_theta_max(ef)) if 0 < ef < 1 else nan,
                  H_over_d=nan, U_over_sqrt_gd_cos=nan, flow_rate=nan,
                  H_over_d_exact_G=nan, U_over_sqrt_gd_cos_exact_G=nan, flow_rate_exact_G=nan)
    try:
        check_heap_inputs(inclination_deg, width_over_d, mu_w, alpha, e, c)
    except HeapInputError as err:
        if on_invalid == "raise" or err.outcome not in (Status.NO_FLOW, Status.BEYOND_DENSE_LIMIT):
            raise
        result.update(outcome=err.outcome, message=str(err))
        return result

    t = result["tan_theta"]
    H = float(flow_depth(t, width_over_d, mu_w, alpha))
    HW = H / width_over_d
    Gb = float(G_bar(t, mu_w, HW, e, c))
    U = float(depth_averaged_velocity(H, t, alpha, mu_w, HW, e, c, G=Gb))
    U_ex = float(depth_averaged_velocity_exact_G(H, t, alpha, mu_w, HW, e, c, n_quadrature))
    qerr = float(exact_G_quadrature_error(t, alpha, mu_w, HW, e, c, n_quadrature))
    outcome, message = Status.CONVERGED, "ok"
    if not (qerr < 1e-10 and math.isfinite(U_ex)):
        outcome = Status.QUADRATURE_UNCONVERGED
        message = (f"exact-G quadrature with n = {n_quadrature} changes by {qerr:.2e} "
                   f"(relative) when n is doubled; increase n_quadrature")
    result.update(
        H_over_d=H, U_over_sqrt_gd_cos=U, flow_rate=float(flow_rate(H, U, solid_fraction)),
        H_over_d_exact_G=H, U_over_sqrt_gd_cos_exact_G=U_ex,
        flow_rate_exact_G=float(flow_rate(H, U_ex, solid_fraction)),
        stress_ratio_mean=float(mean_stress_ratio(t, mu_w, HW)), G_bar=Gb,
        nu_bar=float(solid_fraction_from_G(Gb)),
        chain_length_surface=float(chain_length_at_stress_ratio(t, e)),
        chain_length_base=float(chain_length_at_stress_ratio(alpha, e)),
        quadrature_error=qerr, relative_difference_exact_G=(U_ex - U) / U,
        outcome=outcome, message=message)
    return result
