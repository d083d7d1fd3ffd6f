"""The reference data of reference.py against NOTES.md ("Reference data"), typed again here.

Pouliquen (1999) flow rule U/(g H)^1/2 = beta H/h_stop with beta = 0.136; h_stop law of Forterre &
Pouliquen (2003): h_stop = L (tan th2 - tan th)/(tan th - tan th1), th1 = 20.9 deg, th2 = 32.76
deg, L = 0.825 mm, d = 0.5 mm. NOTES.md gives h_stop/d of about 18 at 22 deg, which is checked
too (to its two digits).
"""
import math

import numpy as np
import pytest

from kinetic_bvp.physics import reference as ref

BETA, TH1, TH2, L_MM, D_MM = 0.136, 20.9, 32.76, 0.825, 0.5


def _h_stop(th_deg):
    t, t1, t2 = (math.tan(math.radians(a)) for a in (th_deg, TH1, TH2))
    return (L_MM / D_MM) * (t2 - t) / (t - t1)


def test_h_stop_is_the_forterre_pouliquen_law():
    for th in (21.5, 22.0, 25.0, 28.0, 32.0):
        assert ref.h_stop_over_d(th) == pytest.approx(_h_stop(th), rel=1e-12)
    assert ref.h_stop_over_d(22.0) == pytest.approx(18, abs=0.5)       # NOTES.md: "about 18"
    assert np.all(np.isinf(ref.h_stop_over_d(np.array([TH1, 20.0, 10.0]))))   # no flow at or below th1


def test_flow_rule_is_pouliquen_s_and_nan_below_h_stop():
    for th in (22.0, 25.0, 28.0):
        hs = _h_stop(th)
        H = np.array([0.5 * hs, hs, 1.5 * hs, 3 * hs])
        U = ref.pouliquen_velocity(H, th)
        # U/(g d)^1/2 = (U/(g H)^1/2) (H/d)^1/2 = beta (H/h_stop) (H/d)^1/2
        assert np.all(np.isnan(U[:2]))                       # no steady flow at or below h_stop
        assert np.allclose(U[2:], BETA * H[2:] / hs * np.sqrt(H[2:]), rtol=1e-12)
