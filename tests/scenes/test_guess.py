"""Shooting from the free surface (kinetic_bvp/scenes/incline/starts.py): the scan's zoom, its deadline, its failures."""
import time

import numpy as np
import pytest

from kinetic_bvp.io import config as cfg
from kinetic_bvp.scenes.incline import starts as gs
from kinetic_bvp.physics import model as mdl
import _independent as ind


def _theta(incl, hold):
    return cfg.theta_of(cfg.resolve({"scene": "incline", "name": "x", "inclination_deg": incl, "holdup": hold})[0])


def test_scan_without_a_sign_change_zooms_on_the_upper_edge_of_the_live_range(monkeypatch):
    """At 28 deg, hold-up 20 the first scan of nu_top sees no sign change of the base residual: the
    trajectories shot from nu_top above ~0.23 die (nu reaches the singularity), and the roots sit
    near that separatrix.  The next scan must then cover [last live - 8 dx, first dead], the
    documented zoom (a zoom on the wrong edge, or a missing one, fails here)."""
    grids = []
    orig = gs.shoot_from_top

    def spy(grid, *a, **k):
        out = orig(grid, *a, **k)
        grids.append((np.array(grid), np.array(out[0])))
        return out
    monkeypatch.setattr(gs, "shoot_from_top", spy)
    gs.find_top_fraction(_theta(28, 20), ind.smoothed_options(), n_steps=400, n_grid=40, rounds=2)
    assert len(grids) == 2
    (g0, r0), (g1, _) = grids
    live = np.where(np.isfinite(r0))[0]
    assert 0 < live[-1] < len(g0) - 1                 # a live range ending inside the scan
    dx = g0[1] - g0[0]
    assert g1[0] == pytest.approx(max(g0[live[-1]] - 8 * dx, g0[0]))
    assert g1[-1] == pytest.approx(g0[live[-1] + 1])


def test_shooting_stops_at_its_deadline():
    with pytest.raises(gs.ShootingTimeout, match="time limit"):
        gs.find_top_fraction(_theta(22, 3), ind.smoothed_options(), deadline=time.perf_counter() - 1.0)


def test_shooting_guess_is_none_without_a_root(monkeypatch):
    monkeypatch.setattr(gs, "find_top_fraction", lambda *a, **k: None)
    assert gs.shooting_guess(_theta(22, 3), ind.smoothed_options(), np.linspace(0, 1, 5)) is None
