"""The incline scene's change of states, nu = 0.60 (1 - e^-chi) and T = e^lnT (incline.py).

Expected values are closed forms of that map (typed again here) and finite differences; no
solve is needed, so each test runs in milliseconds.  Tolerances: the map and its inverse are a
few elementary functions each (rounding ~1e-16 relative, amplified near nu = 0.6 by
1/(0.6 - nu) up to ~1e3 for the states drawn), hence 1e-12; the central differences of step
h = 1e-6 have truncation error ~h^2 f''' ~ 1e-12 relative and rounding ~1e-16/h = 1e-10, hence
1e-7.
"""
from __future__ import annotations

import numpy as np
import pytest

from kinetic_bvp.scenes.incline import problem as inc
from kinetic_bvp.physics import model as mdl

OPTS = mdl.ModelOptions()
NU_S = 0.60                          # the singular volume fraction of (15), NOTES.md / paper text


def _physical(rng, n=200):
    X = rng.normal(size=(6, n))
    X[2] = rng.uniform(1e-3, NU_S * (1 - 1e-4), n)         # 0 < nu < 0.60
    X[4] = 10.0 ** rng.uniform(-5, 1, n)                    # T > 0
    return X


def test_the_map_is_the_documented_one_and_inverts():
    rng = np.random.default_rng(5)
    X = _physical(rng)
    Y = inc.to_solver(X, OPTS, True)
    assert np.allclose(Y[2], -np.log(1 - X[2] / NU_S), rtol=1e-12, atol=0)
    assert np.allclose(Y[4], np.log(X[4]), rtol=1e-12, atol=1e-300)
    for i in (0, 1, 3, 5):                                  # S, u, Q, V are not transformed
        assert np.array_equal(Y[i], X[i])
    back = inc.to_physical(Y, OPTS, True)
    assert np.allclose(back, X, rtol=1e-12, atol=0)
    chi = rng.uniform(0, 30, 50)
    Z = np.vstack([chi * 0, chi * 0, chi, chi * 0, np.log(chi + 1), chi * 0])
    assert np.allclose(inc.to_physical(Z, OPTS, True)[2], NU_S * (1 - np.exp(-chi)), rtol=1e-12)


def test_the_map_leaves_its_argument_alone():
    """A caller's array (a guess, a stored profile) must not change when it is converted."""
    X = _physical(np.random.default_rng(6))
    keep = X.copy()
    Y = inc.to_solver(X, OPTS, True)
    assert np.array_equal(X, keep)
    keepY = Y.copy()
    inc.to_physical(Y, OPTS, True)
    assert np.array_equal(Y, keepY)


def test_untransformed_states_pass_through():
    X = _physical(np.random.default_rng(7))
    assert inc.to_solver(X, OPTS, False) is X and inc.to_physical(X, OPTS, False) is X
    dx = list(np.arange(6.0))
    assert inc.solver_derivative(X[:, 0], dx, OPTS, False) == dx


def test_a_volume_fraction_at_the_singularity_maps_to_a_finite_chi():
    """nu = 0.60 (or a rounding above it, e.g. an interpolated guess) is clipped just below the
    singularity, so chi is finite and large instead of inf/NaN."""
    X = _physical(np.random.default_rng(8), n=3)
    X[2] = [NU_S, NU_S * (1 + 1e-15), 0.7]
    chi = inc.to_solver(X, OPTS, True)[2]
    assert np.all(np.isfinite(chi)) and np.all(chi > 25.0)   # nu within 1e-11 of 0.60


def test_solver_derivative_is_the_derivative_of_the_map():
    """chi' = nu'/(0.60 - nu) and (ln T)' = T'/T: checked by central differences of to_solver
    along a straight path x(s) = x0 + s dx in the physical states."""
    rng = np.random.default_rng(9)
    X = _physical(rng, n=20)
    h = 1e-6
    for k in range(X.shape[1]):
        x0 = X[:, k]
        dx = rng.normal(size=6) * np.array([1, 1, 0.01, 1, 0.01 * x0[4], 1])
        got = inc.solver_derivative(x0, list(dx), OPTS, True)
        fd = (inc.to_solver((x0 + h * dx)[:, None], OPTS, True)
              - inc.to_solver((x0 - h * dx)[:, None], OPTS, True))[:, 0] / (2 * h)
        assert np.allclose(got, fd, rtol=1e-7, atol=1e-9), (k, got, fd)


@pytest.mark.parametrize("transformed", [True, False])
def test_bounds_keep_the_states_physical(transformed):
    """IPOPT's bounds: with the map, chi >= 0 (nu >= 0) is the only state bound, T > 0 and
    nu < 0.60 hold by construction; without it, 0 <= nu <= 0.60 and T >= 0 are bounds."""
    bvp = inc.make_bvp(OPTS, transformed=transformed)
    lb, ub = np.asarray(bvp.lbx, float), np.asarray(bvp.ubx, float)
    assert lb[2] == 0.0
    if transformed:
        assert np.all(np.delete(lb, 2) == -np.inf) and np.all(ub == np.inf)
    else:
        assert ub[2] == NU_S and lb[4] == 0.0
        assert np.all(np.delete(lb, [2, 4]) == -np.inf) and np.all(np.delete(ub, 2) == np.inf)
    assert bvp.lbp[0] > 0                                   # the depth H stays positive


def test_the_default_bvp_uses_the_transformed_states():
    """make_bvp's documented default: states (S, u, chi, Q, ln T, V)."""
    assert list(inc.make_bvp(OPTS).x_names) == list(inc.TRANSFORMED_NAMES)


def test_theta_vector_defaults_are_the_case_file_defaults():
    """theta_vector's top_pressure and top_flux_coefficient defaults are those a case file gets
    (docs/inputs.md: 0.037 of eq. (39), 1 of eq. (41)), and the order is PARAMETER_NAMES'."""
    from kinetic_bvp.io import config as cfg
    case = cfg.resolve({"scene": "incline", "inclination_deg": 25.0, "holdup": 5.0})[0]
    got = inc.theta_vector(25.0, 5.0, case["restitution"], case["chain_constant"], case["bumpiness"])
    assert np.array_equal(got, cfg.theta_of(case))
    assert got[mdl.PARAMETER_NAMES.index("top_pressure")] == 0.037
    assert got[mdl.PARAMETER_NAMES.index("top_flux_coefficient")] == 1.0
