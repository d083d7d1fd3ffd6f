"""Constitutive relations of the extended kinetic theory (Jenkins & Berzi, eqs 2-16, 18-20, 33).

Every function here is one formula of the paper, named after what it is, with
its equation number.  All of them work on numpy arrays and on CasADi symbols
(see :mod:`kinetic_bvp.physics.backend`).  Arguments are dimensional quantities in any
consistent unit system; the solver uses particle diameter d, gravity g and the
material density rho_s as units, so that rho = nu there.

Two branches (paper, text around eqs 2 and 15):

* **collisional (dilute) branch**, nu < 0.49: Garzo & Dufty (1999) coefficients
  without the c* terms, Carnahan-Starling G, dissipation over the diameter d;
* **dense branch**, 0.49 <= nu < 0.60: the same relations "in the limit that the
  terms proportional to 1/G are small compared to unity", Torquato's modified G
  (singular at 0.60), and dissipation over the chain length L.

Where we follow ``shared/paper/NOTES.md`` instead of the printed paper, the
docstring says so; ``tests/physics/test_derivations.py`` checks each such correction.
"""
from __future__ import annotations

import math

from . import backend as bk

SQRT_PI = math.sqrt(math.pi)

#: Volume fraction at which the paper switches from the dilute to the dense branch.
NU_SWITCH = 0.49
#: Volume fraction at which the dense-branch G is singular (eq. after 15).
NU_SINGULAR = 0.60
#: Coefficient of the modified Torquato radial distribution (eq. after 15).
TORQUATO_COEFFICIENT = 0.63


# ---------------------------------------------------------------------------
# Radial distribution functions (G = nu * g0)
# ---------------------------------------------------------------------------
def radial_G_carnahan_starling(nu):
    """G = nu (1 - nu/2) / (1 - nu)^3, Carnahan & Starling (text after eq. 2)."""
    return nu * (1.0 - nu / 2.0) / (1.0 - nu) ** 3


def radial_G_carnahan_starling_derivative(nu):
    """dG/dnu of :func:`radial_G_carnahan_starling`: (1 + nu - nu^2/2) / (1 - nu)^4."""
    return (1.0 + nu - nu * nu / 2.0) / (1.0 - nu) ** 4


def radial_G_torquato(nu, nu_singular=NU_SINGULAR, coefficient=TORQUATO_COEFFICIENT):
    """G = 0.63 nu / (0.60 - nu), modified Torquato form of the dense branch (text after eq. 15)."""
    return coefficient * nu / (nu_singular - nu)


def radial_G_torquato_derivative(nu, nu_singular=NU_SINGULAR, coefficient=TORQUATO_COEFFICIENT):
    """dG/dnu of :func:`radial_G_torquato`: 0.63 * 0.60 / (0.60 - nu)^2."""
    return coefficient * nu_singular / (nu_singular - nu) ** 2


# ---------------------------------------------------------------------------
# Dimensionless coefficients
# ---------------------------------------------------------------------------
def F_factor(G, e):
    """F = (1 + e)/2 + 1/(4G) (text after eq. 2); p = 4 rho G F T."""
    return (1.0 + e) / 2.0 + 1.0 / (4.0 * G)


def F_factor_dense(e):
    """F = (1 + e)/2: :func:`F_factor` without its 1/G term (dense limit, text before eq. 19)."""
    return (1.0 + e) / 2.0


def J_viscosity(G, e):
    """Shear-viscosity coefficient J of eq. (5) (collisional branch)."""
    num = (5.0 + 2.0 * (1.0 + e) * (3.0 * e - 1.0) * G) * (5.0 + 4.0 * (1.0 + e) * G)
    den = (24.0 - 6.0 * (1.0 - e) ** 2 - 5.0 * (1.0 - e * e)) * G * G
    return (1.0 + e) / 2.0 + (math.pi / 32.0) * num / den


def J_viscosity_dense(e):
    """J = (1+e)/2 + (pi/4)(3e-1)(1+e)^2 / [24 - (1-e)(11-e)] (dense branch, text after eq. 15).

    It is the large-G limit of :func:`J_viscosity` (checked in the tests).
    """
    return (1.0 + e) / 2.0 + (math.pi / 4.0) * (3.0 * e - 1.0) * (1.0 + e) ** 2 / (
        24.0 - (1.0 - e) * (11.0 - e))


def M_conductivity(G, e):
    """Conductivity coefficient M of eq. (8) (collisional branch)."""
    num = (5.0 + 3.0 * G * (1.0 + e) ** 2 * (2.0 * e - 1.0)) * (5.0 + 6.0 * G * (1.0 + e))
    den = (1.0 + e) * (16.0 - 7.0 * (1.0 - e)) * G * G
    return (1.0 + e) / 2.0 + (9.0 * math.pi / 144.0) * num / den


def M_conductivity_dense(e):
    """M = (1+e)/2 + (9 pi/8)(2e-1)(1+e)^2 / [16 - 7(1-e)] (dense branch, text after eq. 15)."""
    return (1.0 + e) / 2.0 + (9.0 * math.pi / 8.0) * (2.0 * e - 1.0) * (1.0 + e) ** 2 / (
        16.0 - 7.0 * (1.0 - e))


def N_density_flux(nu, G, nu_dlnG, e, leading_order=False):
    """Coefficient N of the density-gradient energy flux, eq. (10) as corrected in NOTES.md.

    ``nu_dlnG`` is nu (ln G)_nu = nu G_nu / G.  NOTES.md (verified in
    ``tests/physics/test_derivations.py``) corrects two OCR slips of the printed (10):
    the first bracket is [5 + 3 G (1+e)^2 (2e-1)] (the same bracket as in M),
    and the second term is G [1 + nu (ln G)_nu] (1+e) e, the bracket closing
    before (1+e) e.  With ``leading_order=True`` the 5 + ... brackets keep only
    their terms proportional to G, the paper's dense-branch rule applied to eta.
    """
    five = 0.0 if leading_order else 5.0
    a = five + 6.0 * G * (1.0 + e)
    b = five + 3.0 * G * (1.0 + e) ** 2 * (2.0 * e - 1.0)
    brace = (20.0 * nu_dlnG * b / (48.0 - 21.0 * (1.0 - e))
             - G * (1.0 + nu_dlnG) * (1.0 + e) * e)
    return ((96.0 / 25.0) * (1.0 - e) / (1.0 + e) * (nu / G) * a * brace
            / (16.0 + 3.0 * (1.0 - e)))


# ---------------------------------------------------------------------------
# Stresses, fluxes and dissipation
# ---------------------------------------------------------------------------
def pressure(rho, G, F, T):
    """p = 4 rho G F T, eq. (2); with F = (1+e)/2 it is eq. (15), p = 2 (1+e) rho G T."""
    return 4.0 * rho * G * F * T


def viscosity(p, d, F, T, J):
    """Shear viscosity mu = (2J / (5 pi^1/2)) p d / (F T^1/2), eq. (4); S = mu u' (eq. 3)."""
    return (2.0 * J / (5.0 * SQRT_PI)) * p * d / (F * bk.sqrt(T))


def conductivity(p, d, F, T, M):
    """Conductivity kappa = (M / pi^1/2) p d / (F T^1/2), eq. (7); Q = -kappa T' - eta nu' (eq. 6)."""
    return (M / SQRT_PI) * p * d / (F * bk.sqrt(T))


def density_flux_coefficient(p, T, F, G, d, nu, N):
    """eta = (25 pi^1/2 / 128) (p T^1/2 / (4 F G)) (d / nu^2) N, eq. (9)."""
    return (25.0 * SQRT_PI / 128.0) * p * bk.sqrt(T) / (4.0 * F * G) * d / (nu * nu) * N


def collisional_dissipation(rho, G, L, e, T):
    """Gamma = (12 / pi^1/2) (rho G / L) (1 - e^2) T^3/2, eq. (11) with L = d, eq. (16) with L the chain length."""
    return (12.0 / SQRT_PI) * rho * G / L * (1.0 - e * e) * T ** 1.5


# ---------------------------------------------------------------------------
# Friction through an effective coefficient of restitution (eqs 12-14)
# ---------------------------------------------------------------------------
def rotational_energy_ratio(beta0):
    """R = 2 (1 + beta0) / (14 - 5 (1 + beta0)), eq. (12) (Herbst et al., infinite friction)."""
    return 2.0 * (1.0 + beta0) / (14.0 - 5.0 * (1.0 + beta0))


def frictional_dissipation(rho, G, d, e, beta0, T):
    """Rate of dissipation of translational energy of rough spheres, eq. (13)."""
    b = (1.0 + beta0) / 7.0
    R = rotational_energy_ratio(beta0)
    return (48.0 / SQRT_PI) * rho * G / d * (
        (1.0 - e * e) / 4.0 + b - b * b * (1.0 + 2.5 * R)) * T ** 1.5


def effective_restitution(e, beta0):
    """Effective coefficient of restitution from normal e and tangential beta0, eq. (14).

    (1 - e_eff^2)/4 = (1 - e^2)/4 + (1+beta0)/7 - ((1+beta0)/7)^2 [1 + 5(1+beta0)/(14 - 5(1+beta0))].
    """
    b = (1.0 + beta0) / 7.0
    quarter = (1.0 - e * e) / 4.0 + b - b * b * (1.0 + 5.0 * (1.0 + beta0) / (14.0 - 5.0 * (1.0 + beta0)))
    return bk.sqrt(1.0 - 4.0 * quarter)


# ---------------------------------------------------------------------------
# Chain length (eqs 18, 20, 24, 33)
# ---------------------------------------------------------------------------
def chain_length_from_shear(d, c, G, shear_rate, T):
    """L = (d/2) c G^1/3 d u' / T^1/2, eq. (18) (planar shear)."""
    return 0.5 * d * c * G ** (1.0 / 3.0) * d * shear_rate / bk.sqrt(T)


def chain_length_from_stress_ratio(d, c, G, e, J, stress_ratio):
    """L = d (5 pi^1/2 / (8J)) (1+e) c G^1/3 S/p, eq. (20) and the second case of (33)."""
    return d * (5.0 * SQRT_PI / (8.0 * J)) * (1.0 + e) * c * G ** (1.0 / 3.0) * stress_ratio


def chain_length_criterion(c, G, e, J):
    """15 (1 - e^2) c^2 G^2/3 / (8J): the switch of (33); L = d where it is <= 1.

    It is (L/d)^3 of eq. (24), the chain length of a flow in local energy balance.
    """
    return 15.0 * (1.0 - e * e) * c * c * G ** (2.0 / 3.0) / (8.0 * J)
