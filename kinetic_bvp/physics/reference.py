"""Reference measurements used for comparison (see shared/paper/NOTES.md for the sources).

Pouliquen (1999), Phys. Fluids 11, 542: flow rule U/(g H)^1/2 = beta H/h_stop(theta),
beta = 0.136, with the h_stop law as fitted by Forterre & Pouliquen (2003),
J. Fluid Mech. 486, 21: h_stop = L (tan th2 - tan th)/(tan th - tan th1),
th1 = 20.9 deg, th2 = 32.76 deg, L = 0.825 mm for d = 0.5 mm glass beads (L/d = 1.65).
The Froude number here is U/(g H)^1/2 (no cos theta), as in Pouliquen (1999).
"""
from __future__ import annotations

import math

import numpy as np

POULIQUEN_BETA = 0.136
THETA1_DEG = 20.9
THETA2_DEG = 32.76
L_OVER_D = 1.65


def h_stop_over_d(inclination_deg):
    """h_stop/d(theta) of Forterre & Pouliquen (2003); infinite at or below theta1."""
    t = np.tan(np.radians(inclination_deg))
    t1, t2 = math.tan(math.radians(THETA1_DEG)), math.tan(math.radians(THETA2_DEG))
    return np.where(t > t1, L_OVER_D * (t2 - t) / np.maximum(t - t1, 1e-300), np.inf)


def pouliquen_velocity(H_over_d, inclination_deg):
    """U/(g d)^1/2 = beta (H/d)^3/2 / (h_stop/d), valid for H > h_stop (NaN below: no steady flow)."""
    H = np.asarray(H_over_d, float)
    hs = h_stop_over_d(inclination_deg)
    return np.where(H > hs, POULIQUEN_BETA * H ** 1.5 / hs, np.nan)
