"""The fold of the paper's dense branch in the inclination at hold-up 10 (issue 15; scripts/folds.py):
the dense flow B pins its base at the 0.49 switch and its dense weight falls to 0, the flow A with
a collisional base layer thins it to nothing, and the two meet there from the same side: the
junction, located by Newton with the weight imposed (bvp.arclength.locate_where), is the fold."""
import math

import pytest

from kinetic_bvp import solve_case
from kinetic_bvp.bvp import arclength as al
from kinetic_bvp.bvp.mesh import halved
from kinetic_bvp.physics import model as mdl
from kinetic_bvp.scenes.incline.problem import theta_vector

CASE = "configs/fig1_28deg.yaml"
MAT = (0.6, 0.5, math.pi / 3)


@pytest.fixture(scope="module")
def fold():
    b = solve_case(CASE, inclination_deg=28.0, holdup=10.0)
    pinned, _ = b.solver.continue_exact(b, theta_vector(28.18, 10.0, *MAT))
    sk = pinned.stats["stacked"]
    ws = b.solver.interfaces.workspace(sk.labels, sk.pinned)
    j = al.locate_where(ws, sk.fun, sk.p, pinned.theta, mdl.P.inclination_rad, len(sk.labels), 0.0)
    return pinned, ws, j


def test_the_pinned_family_ends_where_its_dense_weight_reaches_zero(fold):
    pinned, ws, j = fold
    sk = pinned.stats["stacked"]
    assert sk.pinned and 0.05 < sk.p[len(sk.labels)] < 0.5          # B at 28.18 deg: weight 0.19
    assert j.converged and j.iterations <= 6 and j.residual < 1e-10
    assert j.p[len(sk.labels)] == pytest.approx(0.0, abs=1e-14)
    deg = math.degrees(j.lam)
    assert 28.19 < deg < 28.23
    # the discrete problem's junction, not the mesh's: halving every interval moves it by < 1e-9
    f2, p2, _ = ws.solve_on_mesh(pinned.theta, halved(sk.fun.mesh), sk.fun, sk.p, "newton")
    j2 = al.locate_where(ws, f2, p2, pinned.theta, mdl.P.inclination_rad, len(sk.labels), 0.0)
    assert abs(j2.lam / j.lam - 1) < 1e-9


def test_the_collisional_base_family_ends_at_the_same_point_from_the_same_side(fold):
    # A (a collisional base layer; the cold solve at defect_tol 1e-6 lands on it) continued to just
    # below the junction has a layer of ~2.4 d per degree left and the junction's depth; past the
    # junction neither family continues: a fold
    _, _, j = fold
    deg = math.degrees(j.lam)
    a = solve_case(CASE, inclination_deg=28.0, holdup=10.0, **{"numerics.defect_tol": 1e-6})
    assert a.converged and a.segments[0] == 0
    near, walk = a.solver.continue_exact(a, theta_vector(deg - 1e-3, 10.0, *MAT))
    assert near is not None and near.segments[0] == 0, walk.status
    layer = near.ends[1] * near.H
    assert 1e-4 < layer < 1e-2
    assert abs(near.H / float(j.p[0]) - 1) < 1e-3
    past, _ = a.solver.continue_exact(near, theta_vector(deg + 1e-3, 10.0, *MAT))
    assert past is None
