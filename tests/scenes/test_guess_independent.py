"""The cold-start guesses of guess.py against independent computations (issue 17: survivors).

* The shot trajectory: the same downward initial-value problem in the partial hold-up V, from
  the top state of (39)-(41), integrated by scipy's DOP853 with the independent right-hand side
  of ``tests/_independent.py`` (``rhs_V``). The package's own RK4 must agree to its truncation
  error, and halving its step must cut that error ~16x (order 4).
* The dense-core guess: the hydrostatic pressure of (29), (31) with p_top of (39), S = p tan theta,
  and T = p/phi(nu_c) of eq. (2), checked at every node.
* The shot profile: V falls linearly from the hold-up at the top to 0 at the base.

Tolerances. On the thin case below (22 deg, hold-up 1), RK4 with 800 steps has a relative error
~1e-8 (measured against DOP853 at rtol 1e-12), so a bound of 1e-6 leaves a factor 100. A wrong
RK4 coefficient drops the method to order 1 or 2. The order is judged from two step sizes: a
fourth-order method gives an error ratio 2^4 = 16 when the step is halved (15-17 measured on
this case; thicker or steeper cases are stiff near the top and not yet asymptotic at these
steps), so anything in 10-25 passes, and order 2 (ratio 4) or order 3 (ratio 8) fails.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import _independent as ind
from kinetic_bvp.io import config as cfg
from kinetic_bvp.scenes.incline import starts as gs
from kinetic_bvp.physics import model as mdl

OPTS = ind.smoothed_options()   # the options the starts are built with (the smoothed start)


def _theta(incl, hold):
    return cfg.theta_of(cfg.resolve({"scene": "incline", "name": "x", "inclination_deg": incl,
                                     "holdup": hold})[0])


def _independent_top_state(nu_top, incl_deg, e=0.6, c=0.5):
    """(S, u, nu, Q, T) at the free surface: p = 0.037 (39), T = p/phi (2), S = p tan (40),
    Q = -p T^1/2 tan^2 (41)."""
    th = math.radians(incl_deg)
    p = 0.037
    phi = ind.numeric_model()["mat"](nu_top, 1.0, 0.0, e, c)["phi"]
    T = p / phi
    return [p * math.tan(th), 0.0, nu_top, -p * math.sqrt(T) * math.tan(th) ** 2, T], th


def _independent_base(nu_top, incl_deg, hold):
    x0, th = _independent_top_state(nu_top, incl_deg)
    rhs = ind.numeric_model()["rhs_V"]
    sol = solve_ivp(lambda V, x: rhs(V, x, th, 0.6, 0.5), (hold, 0.0), x0 + [0.0, 0.0],
                    method="DOP853", rtol=1e-12, atol=1e-14)
    assert sol.success, sol.message
    S, u, nu, Q, T, y, _ = sol.y[:, -1]
    return np.array([S, u, nu, Q, T, -y])       # y was counted from the top (0) downwards


CASE = (22.0, 1.0)          # a thin flow: shooting is well conditioned over this hold-up


@pytest.fixture(scope="module")
def nu_top():
    """A top volume fraction whose trajectory reaches the base alive (found by the package's
    scan; any live value would do: the comparison holds for each trajectory)."""
    v = gs.find_top_fraction(_theta(*CASE), OPTS, n_steps=200, n_grid=40, rounds=2)
    assert v is not None
    return v


def test_shot_trajectory_is_the_independent_initial_value_problem(nu_top):
    want = _independent_base(nu_top, *CASE)
    errs = []
    for n in (400, 800):
        _, x, _, _ = gs.shoot_from_top(np.array([nu_top]), _theta(*CASE), OPTS, n)
        got = x[:, 0]
        errs.append(np.max(np.abs(got - want) / np.maximum(np.abs(want), 1e-3)))
    assert errs[1] < 1e-6, errs
    assert 10 < errs[0] / errs[1] < 25, f"order {math.log2(errs[0] / errs[1]):.2f}, not 4: {errs}"


def test_failed_trajectories_are_nan_whole_and_live_ones_physical():
    th = _theta(28.0, 20.0)        # a thick, steep flow: shots above nu_top ~0.23 die (test_guess)
    grid = np.linspace(0.005, 0.595, 60)
    r, x, _, _ = gs.shoot_from_top(grid, th, OPTS, 200)
    dead = ~np.isfinite(r)
    assert dead.any() and (~dead).any()               # both kinds occur on this scan
    assert np.all(np.isnan(x[:, dead]))
    live = x[:, ~dead]
    assert np.all(np.isfinite(live)) and np.all(live[2] > 0) and np.all(live[2] < 0.6)
    assert np.all(live[4] > 1e-6)


def test_shot_profile_has_the_hold_up_falling_linearly_to_the_base(nu_top):
    t = np.linspace(0, 1, 11)
    X, H = gs.shot_profile(_theta(*CASE), OPTS, nu_top, t, n_steps=200)
    want = _independent_base(nu_top, *CASE)
    assert H == pytest.approx(want[5], rel=1e-4)       # the depth: s at V = 0
    assert X[5, 0] == pytest.approx(0.0, abs=1e-9) and X[5, -1] == pytest.approx(CASE[1], rel=1e-9)
    assert np.all(np.diff(X[5]) > 0)


@pytest.mark.parametrize("incl,hold", [(22.0, 3.0), (26.0, 12.0)])
def test_dense_core_guess_is_hydrostatic(incl, hold):
    th = math.radians(incl)
    t = np.linspace(0, 1, 21)
    X, H = gs.dense_core_guess(_theta(incl, hold), OPTS, t)
    S, u, nu, Q, T, V = X
    nu_c = nu[0]
    assert np.all(nu == nu_c) and H == pytest.approx(hold / nu_c, rel=1e-12)
    assert np.allclose(V, nu_c * t * H, rtol=1e-12)
    p = math.cos(th) * (hold - V) + 0.037                 # (29), (31), with p_top of (39)
    assert np.allclose(S, math.tan(th) * p, rtol=1e-12)
    phi = ind.numeric_model()["mat_np"](nu, T, S, 0.6, 0.5)["phi"]
    assert np.allclose(T, p / phi, rtol=1e-10)
    assert np.all(Q == 0) and np.all(np.diff(u) > 0) and u[0] == pytest.approx(math.sqrt(T[0]))
    # du/dy = S / (eta(nu, T)): the shear-stress relation with the independent model's viscosity
    # (trapezoidal rule, as the guess integrates it)
    mu = ind.numeric_model()["mat_np"](nu, T, S, 0.6, 0.5)["mu"]
    y = t * H
    want = math.sqrt(T[0]) + np.concatenate([[0.0], np.cumsum(0.5 * (S / mu)[1:] * np.diff(y)
                                                              + 0.5 * (S / mu)[:-1] * np.diff(y))])
    assert np.allclose(u, want, rtol=1e-10)


def test_shot_base_velocity_meets_the_slip_condition(nu_top):
    # u_base of shoot_from_top is the slip velocity of (36)-(37) at the shot base state: the
    # package's own base residual of the slip condition vanishes there
    _, x, _, u_base = gs.shoot_from_top(np.array([nu_top]), _theta(*CASE), OPTS, 200)
    S, u, nu, Q, T, V = x[:, 0]
    xb = np.array([S, u_base[0], nu, Q, T, 0.0])
    slip = mdl.base_residuals(xb, _theta(*CASE), OPTS)[0]
    assert abs(slip) < 1e-12 * max(1.0, abs(S))
    assert u_base[0] > 0


# ---------------------------------------------------------------------------
# The scan of find_top_fraction with a scripted residual (its documented zoom rule)
# ---------------------------------------------------------------------------
def _scripted(monkeypatch, residual):
    """shoot_from_top replaced by residual(grid) (NaN = a dead trajectory); returns the grids."""
    grids = []

    def fake(grid, *a, **k):
        grid = np.asarray(grid, float)
        grids.append(grid)
        r = residual(grid)
        return r, None, None, None
    monkeypatch.setattr(gs, "shoot_from_top", fake)
    return grids


def _dx(n=40):
    return (0.595 - 0.005) / (n - 1)


def test_scan_zooms_on_the_upper_edge_of_the_live_range(monkeypatch):
    grids = _scripted(monkeypatch, lambda g: np.where(g < 0.3, 1.0, np.nan))
    assert gs.find_top_fraction(_theta(*CASE), OPTS, n_grid=40, rounds=2) is None
    g0, g1 = grids
    last = np.where(g0 < 0.3)[0][-1]
    assert g1[0] == pytest.approx(g0[last] - 8 * _dx()) and g1[-1] == pytest.approx(g0[last + 1])


def test_scan_zooms_on_the_lower_edge_when_the_top_is_alive(monkeypatch):
    grids = _scripted(monkeypatch, lambda g: np.where(g > 0.3, 1.0, np.nan))
    assert gs.find_top_fraction(_theta(*CASE), OPTS, n_grid=40, rounds=2) is None
    g0, g1 = grids
    first = np.where(g0 > 0.3)[0][0]
    assert g1[0] == pytest.approx(g0[first - 1]) and g1[-1] == pytest.approx(g0[first] + 8 * _dx())


def test_scan_of_one_dead_trajectory_below_the_top(monkeypatch):
    """Only the last grid point is dead: the live range ends one point below the top, so the zoom
    is [last live - 8 dx, the top]."""
    grids = _scripted(monkeypatch, lambda g: np.where(g < 0.594, 1.0, np.nan))
    gs.find_top_fraction(_theta(*CASE), OPTS, n_grid=40, rounds=2)
    g0, g1 = grids
    assert g1[0] == pytest.approx(g0[-2] - 8 * _dx()) and g1[-1] == pytest.approx(g0[-1])


def test_scan_gives_up_when_all_live_without_a_root_or_all_dead(monkeypatch):
    grids = _scripted(monkeypatch, lambda g: 1.0 + 0 * g)
    assert gs.find_top_fraction(_theta(*CASE), OPTS, n_grid=40, rounds=3) is None
    assert len(grids) == 1                                 # nothing to zoom on: no second scan
    grids = _scripted(monkeypatch, lambda g: np.nan + 0 * g)
    assert gs.find_top_fraction(_theta(*CASE), OPTS, n_grid=40, rounds=3) is None
    assert len(grids) == 1


def test_scan_refines_the_first_sign_change(monkeypatch):
    """A residual with roots at 0.2 and 0.4: the scan covers (0.005, nu_singular - 0.005), finds the
    first sign change, and refine_bracket narrows it 3 times by 32 around that root."""
    grids = _scripted(monkeypatch, lambda g: (g - 0.2) * (g - 0.4))
    got = gs.find_top_fraction(_theta(*CASE), OPTS, n_grid=40, rounds=2)
    assert grids[0][0] == pytest.approx(0.005) and grids[0][-1] == pytest.approx(0.595)
    width = _dx() / 32 ** 3                                # the final bracket
    assert abs(got - 0.2) <= 0.5 * width + 1e-15
    assert len(grids) == 1 + 3 and all(len(g) == 33 for g in grids[1:])


def test_a_dead_first_trajectory_does_not_fake_a_sign_change(monkeypatch):
    """Dead shots (NaN) below 0.05, then a single root at 0.3: the sign change is looked for
    between neighbouring live shots only."""
    _scripted(monkeypatch, lambda g: np.where(g < 0.05, np.nan, g - 0.3))
    got = gs.find_top_fraction(_theta(*CASE), OPTS, n_grid=40, rounds=2)
    assert abs(got - 0.3) <= 0.5 * _dx() / 32 ** 3 + 1e-15


def test_a_trajectory_that_leaves_the_physical_range_stays_dead(monkeypatch):
    """A right-hand side that drives nu past the singularity (finite all the way) must give a
    dead (all-NaN) trajectory: once out of (0, nu_singular), always out."""
    def fake_rhs(x, theta, opts):
        one = np.ones_like(x[2])
        return [0 * one, 0 * one, -one, 0 * one, 0 * one, 0 * one], None   # nu grows downwards
    monkeypatch.setattr(gs.mdl, "rhs_y", fake_rhs)
    r, x, _, _ = gs.shoot_from_top(np.array([0.5]), _theta(*CASE), OPTS, 100)
    assert np.all(np.isnan(x[:, 0])) and np.isnan(r[0])
