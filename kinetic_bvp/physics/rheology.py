"""Local rheology of the dense core (Jenkins & Berzi, eqs 21-28).

Where the production of fluctuation energy balances its dissipation locally
(the algebraic energy balance, eq. 21), the dense-branch constitutive relations
fix the stress ratio S/p, the chain length L and the volume fraction nu as
functions of one another and of the inertial number I = d u' / (p/rho)^1/2.
These relations serve as the physically built initial guess of the BVP, as a
check of the BVP's dense core, and in the heap-flow theory (eq. 44).
"""
from __future__ import annotations

import math

from . import backend as bk
from .constitutive import NU_SINGULAR, SQRT_PI, TORQUATO_COEFFICIENT, J_viscosity_dense


def shear_rate_core(e, c, G, J=None):
    """d u' / T^1/2 from (d u'/T^1/2)^3 = (15/J)(1 - e^2)/(c G^1/3), eq. (23)."""
    J = J_viscosity_dense(e) if J is None else J
    return (15.0 / J * (1.0 - e * e) / (c * G ** (1.0 / 3.0))) ** (1.0 / 3.0)


def chain_length_core(e, c, G, J=None):
    """L/d = (1/2) [(15/J)(1 - e^2) c^2]^1/3 G^2/9, eq. (24)."""
    J = J_viscosity_dense(e) if J is None else J
    return 0.5 * (15.0 / J * (1.0 - e * e) * c * c) ** (1.0 / 3.0) * G ** (2.0 / 9.0)


def stress_ratio_core(e, c, G, J=None):
    """S/p = (4J / (5 pi^1/2)) (1/(1+e)) [(15/J)(1 - e^2)/c]^1/3 G^-1/9, eq. (25)."""
    J = J_viscosity_dense(e) if J is None else J
    return (4.0 * J / (5.0 * SQRT_PI) / (1.0 + e)
            * (15.0 / J * (1.0 - e * e) / c) ** (1.0 / 3.0) * G ** (-1.0 / 9.0))


def G_core_from_stress_ratio(e, c, stress_ratio, J=None):
    """G = [(192 / (25 pi^3/2)) (J^2/c) (1-e)/(1+e)^2 (p/S)^3]^3, eq. (44): (25) inverted."""
    J = J_viscosity_dense(e) if J is None else J
    return (192.0 / (25.0 * math.pi ** 1.5) * J * J / c * (1.0 - e) / (1.0 + e) ** 2
            / stress_ratio ** 3) ** 3


def solid_fraction_core(e, c, stress_ratio, J=None, nu_singular=NU_SINGULAR,
                        coefficient=TORQUATO_COEFFICIENT):
    """nu = 0.60 {1 + 0.63 [(15/pi^3/2)(4/5)^3 (J^2/c)(1-e)/((1+e)^2 (S/p)^3)]^-3}^-1, eq. (26)."""
    J = J_viscosity_dense(e) if J is None else J
    x = (15.0 / math.pi ** 1.5 * (4.0 / 5.0) ** 3 * J * J / c * (1.0 - e)
         / ((1.0 + e) ** 2 * stress_ratio ** 3))
    return nu_singular / (1.0 + coefficient * x ** -3.0)


def inertial_number_core(e, G, stress_ratio, J=None):
    """I = d u'/(p/rho)^1/2 = (5/(4J)) (pi/2)^1/2 ((1+e)/G)^1/2 S/p, eq. (27)."""
    J = J_viscosity_dense(e) if J is None else J
    return 5.0 / (4.0 * J) * math.sqrt(math.pi / 2.0) * bk.sqrt((1.0 + e) / G) * stress_ratio


def stress_ratio_from_inertial_number(e, c, inertial_number, J=None):
    """S/p = {(5/4)(pi/2)^1/2 [(25 pi^3/2/192) c (1+e)^7/3 / (J^8/3 (1-e))]^3/2}^-2/11 I^2/11, eq. (28)."""
    J = J_viscosity_dense(e) if J is None else J
    inner = 25.0 * math.pi ** 1.5 / 192.0 * c * (1.0 + e) ** (7.0 / 3.0) / (J ** (8.0 / 3.0) * (1.0 - e))
    prefactor = (1.25 * math.sqrt(math.pi / 2.0) * inner ** 1.5) ** (-2.0 / 11.0)
    return prefactor * inertial_number ** (2.0 / 11.0)
