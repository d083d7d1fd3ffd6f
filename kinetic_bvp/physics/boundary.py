"""Boundary conditions: Richman's bumpy base (eqs 36-38) and the free surface (eqs 39-41).

All quantities dimensional in any consistent units (the solver uses d, g, rho_s).
"""
from __future__ import annotations

import math

from . import backend as bk


# ---------------------------------------------------------------------------
# Bumpy base (Richman 1988, with the effective restitution coefficient)
# ---------------------------------------------------------------------------
def bumpiness_from_spacing(s_over_d):
    """psi from sin(psi) = (d + s)/(2d) for equal flow and base spheres (text after eq. 37)."""
    return math.asin(0.5 * (1.0 + s_over_d))


def base_B(G, leading_order=False):
    """B = [1 + 5/(8G)] pi / (2^1/2 12) (text after eq. 37); without the 5/(8G) term if leading_order."""
    one = 1.0 if leading_order else 1.0 + 5.0 / (8.0 * G)
    return one * math.pi / (math.sqrt(2.0) * 12.0)


def base_slip_coefficient(J, F, B, psi):
    """f of eq. (37): the slip coefficient of the bumpy base."""
    s2 = bk.sin(psi) ** 2
    c = bk.cos(psi)
    return (3.0 / (2.0 ** 2.5 * J) * (2.0 ** 1.5 * J - 5.0 * F * (1.0 + B) * s2)
            / (2.0 * (1.0 - c) / s2 - c) + 5.0 * F / (math.sqrt(2.0) * J))


def base_h(psi):
    """h = 2 (1 - cos psi) / sin^2 psi (text after eq. 38)."""
    return 2.0 * (1.0 - bk.cos(psi)) / bk.sin(psi) ** 2


def base_dissipation(p, T, e, psi):
    """D = (2/pi)^1/2 p T^1/2 h (1 - e), the collisional dissipation at the base (eq. 38)."""
    return math.sqrt(2.0 / math.pi) * p * bk.sqrt(T) * base_h(psi) * (1.0 - e)


def base_slip_residual(u, T, S, p, f):
    """u/T^1/2 - (pi/2)^1/2 f S/p: zero by the tangential momentum balance at the base, eq. (36)."""
    return u / bk.sqrt(T) - math.sqrt(math.pi / 2.0) * f * S / p


def base_energy_residual(S, u, Q, D, p, T):
    """(S u - Q - D)/(p T^1/2): zero by the energy balance at the base, eq. (38), made dimensionless."""
    return (S * u - Q - D) / (p * bk.sqrt(T))


# ---------------------------------------------------------------------------
# Free surface (top of the flow)
# ---------------------------------------------------------------------------
def top_pressure(rho_s, g, d, coefficient=0.037):
    """p = 0.037 rho_s g d at the top, eq. (39) with rho = rho_s nu (NOTES.md); no cos(theta), as printed."""
    return coefficient * rho_s * g * d


def top_shear_residual(S, p, theta):
    """S/p - tan(theta): zero by eq. (40), S = p tan(theta)."""
    return S / p - bk.tan(theta)


def top_energy_flux(p, T, theta, coefficient=1.0):
    """Q = -coefficient p T^1/2 tan^2(theta), eq. (41) (coefficient 1 as printed)."""
    return -coefficient * p * bk.sqrt(T) * bk.tan(theta) ** 2
