"""The incline with an exact interface at nu = 0.49 (kinetic_bvp.scenes.incline.exact, issue 14):
the smoothed models approach it as their width goes to 0, and each reading is the limit of its
own blend.  25 deg, hold-up 10: a dense flow with a thin collisional layer at the top."""
import pytest

from kinetic_bvp import solve_case
from kinetic_bvp.scenes.incline.exact import depth_average_velocity, exact_interface_solution

CASE = dict(inclination_deg=25.0, holdup=10.0)


@pytest.fixture(scope="module")
def start():
    sol = solve_case("configs/fig1_25deg.yaml", **CASE)
    assert sol.converged
    return sol


@pytest.mark.slow
def test_the_piecewise_blend_tends_to_the_exact_piecewise_interface(start):
    r = exact_interface_solution(start, "piecewise")
    assert r.success and r.branches == [1, 0], r.message
    H, U = float(r.p[0]), depth_average_velocity(r)
    gaps = []
    for w in (1e-2, 1e-3, 1e-4):
        s = solve_case("configs/fig1_25deg.yaml", **CASE, **{"model.branch_blend": "piecewise",
                                                             "model.branch_width": w})
        assert s.converged, s.message
        gaps.append((abs(s.H - H) / H, abs(s.U - U) / U))
    # measured: H 5.9e-5, 3.2e-7, 2.2e-8; U 4.8e-4, 2.8e-6, 1.5e-7 (the last near the blend's own
    # discretisation error): the gap falls with the width, at least tenfold over the first decade
    for k in (0, 1):
        assert gaps[0][k] > 10 * gaps[1][k] and gaps[1][k] > gaps[2][k], gaps
    assert gaps[2][0] < 1e-6 and gaps[2][1] < 1e-5, gaps


@pytest.mark.slow
def test_the_default_blend_is_near_the_exact_consistent_interface(start):
    r = exact_interface_solution(start, "consistent")
    assert r.success and r.branches == [1, 0], r.message
    H, U = float(r.p[0]), depth_average_velocity(r)
    # the shipped default (consistent blend, width 0.01) is 1.5e-5 in H and 9e-6 in U from it,
    # the piecewise reading 1e-3 and 7e-3 away: the two readings are different models
    assert abs(start.H - H) / H < 1e-4 and abs(start.U - U) / U < 1e-4
    p = exact_interface_solution(start, "piecewise")
    assert abs(float(p.p[0]) - H) / H > 5e-4


@pytest.mark.slow
def test_interfaces_report_the_pressure_jump_and_meshes_are_resolved(start):
    from kinetic_bvp.scenes.incline.exact import halving_change, interface_report
    for reading in ("piecewise", "consistent"):
        r = exact_interface_solution(start, reading)
        (itf,) = interface_report(r, start.theta)
        assert itf["nu_left"] == pytest.approx(0.49, abs=1e-10)          # the dense side sits at 0.49
        if reading == "piecewise":
            # nu continuous, p jumps with p/T: at e = 0.6 (p/T) is 9.92 collisional, 8.98 dense
            assert itf["nu_right"] == pytest.approx(0.49, abs=1e-10)
            assert 0.10 < itf["p_jump"] / itf["p_left"] < 0.11
        else:
            # p continuous, nu jumps down to where the collisional p/T equals the dense one at 0.49
            assert abs(itf["p_jump"]) < 1e-10 * itf["p_left"] and itf["nu_right"] < 0.485
        dH, dU = halving_change(r)
        assert 0 < dH < 1e-8 and 0 < dU < 1e-8, (reading, dH, dU)       # issue 14, item 5 (a re-solve, not 0)
