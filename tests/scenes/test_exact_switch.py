"""The incline's switches as exact interfaces, the default (issue 14): the segments, the two
readings of the branch switch at nu = 0.49, the chain-length switch, the width -> 0 limit of the
smoothed models, and mesh halving.  25 deg, hold-up 10: a dense flow with chains up to 16.6 d, a
dense layer with L = d above it and a thin collisional layer at the top."""
import json

import pytest

from kinetic_bvp import solve_case
from kinetic_bvp.io import config as cfg
from kinetic_bvp.scenes.incline.exact import halving_change

CASE = "configs/fig1_25deg.yaml"
AT = dict(inclination_deg=25.0, holdup=10.0)
TIGHT = {"numerics.defect_tol": 1e-6}       # the discretisation error below 1e-9: the gaps are the model's


@pytest.fixture(scope="module")
def exact():
    sol = solve_case(CASE, **AT)
    assert sol.converged, sol.message
    return sol


def test_the_default_is_exact_interfaces_in_the_consistent_reading(exact):
    assert exact.options.branch_width == 0 and exact.options.chain_width == 0
    assert exact.options.branch_blend == "consistent"
    # dense with chains (L = L_20 > d), dense with L = d, collisional at the top
    assert exact.segments == [2, 1, 0]
    chain, branch = exact.interfaces()
    # the chain switch: every state continuous, and L_20 = d there (rule max: L continuous)
    assert chain["nu_below"] == pytest.approx(chain["nu_above"], abs=1e-12) and abs(chain["p_jump"]) < 1e-12
    assert chain["L_below"] == pytest.approx(1.0, abs=1e-10) and chain["L_above"] == 1.0
    # the branch switch: p continuous, nu jumps from 0.49 (dense side) to the collisional value
    # with the same p/T (0.4783 at e = 0.6)
    assert branch["nu_below"] == pytest.approx(0.49, abs=1e-12)
    assert branch["nu_above"] == pytest.approx(0.47828, abs=1e-4)
    assert abs(branch["p_jump"]) < 1e-12 * branch["p_below"]
    # the global balances hold across both interfaces
    c = exact.checks
    assert c.pressure_balance < 1e-8 and c.shear_balance < 1e-9 and c.holdup_balance < 1e-9
    # and summary.json says so
    sw = json.loads(json.dumps(exact.summary()))["switch"]
    assert sw["form"] == "exact interfaces" and sw["reading"] == "consistent"
    assert [s["branch"] for s in sw["segments"]] == ["dense, L = L_20", "dense, L = d", "collisional"]
    assert sw["segments"][1]["from_y_over_d"] == pytest.approx(chain["y_over_d"], abs=1e-12)


def test_the_piecewise_reading_keeps_nu_continuous_and_reports_the_pressure_jump():
    sol = solve_case(CASE, **AT, **{"model.branch_blend": "piecewise"})
    assert sol.converged, sol.message
    branch = sol.interfaces()[-1]
    assert branch["nu_below"] == pytest.approx(0.49, abs=1e-12) and branch["nu_above"] == pytest.approx(0.49, abs=1e-12)
    # p jumps with p/T: at e = 0.6, 8.98 (dense) against 9.92 (collisional) at 0.49
    assert 0.10 < branch["p_jump"] / branch["p_below"] < 0.11
    # which the pressure balance sees and reports (it is not a check of this reading)
    assert sol.checks.pressure_balance == pytest.approx(branch["p_jump"] / sol.profiles["p"][0], rel=1e-6)
    # the two readings are different models: 1e-3 apart in H
    assert abs(sol.H / solve_case(CASE, **AT).H - 1) > 5e-4


@pytest.mark.parametrize("reading", ["consistent", "piecewise"])
def test_halving_the_mesh_changes_H_and_U_by_less_than_1e_8(exact, reading):
    sol = exact if reading == "consistent" else solve_case(CASE, **AT, **{"model.branch_blend": reading})
    dH, dU = halving_change(sol)
    assert 0 < dH < 1e-8 and 0 < dU < 1e-8, (dH, dU)       # a re-solve (not 0), within the target


def test_the_smoothed_piecewise_blend_tends_to_the_exact_piecewise_interface():
    # branch_width = w, chain_width = 2 w against both sharp; measured (scripts/exact_limit.py):
    # H 5.0e-5, 2.2e-7, 2.3e-8 and U 4.6e-4, 2.6e-6, 1.6e-7 at w = 1e-2, 1e-3, 1e-4: a rate of
    # 2.3 over the first decade, 1.0 over the second (the blend's error is first order in w once
    # the blend lies inside the layers of the flow).  A wrong interface condition or a switch on
    # the wrong side leaves a gap that does not fall with w.
    piece = {"model.branch_blend": "piecewise"}
    ex = solve_case(CASE, **AT, **TIGHT, **piece)
    gaps = []
    for w in (1e-2, 1e-3, 1e-4):
        s = solve_case(CASE, **AT, **TIGHT, **piece, **{"model.branch_width": w, "model.chain_width": 2 * w})
        assert s.converged and s.segments is None, s.message
        gaps.append((abs(s.H / ex.H - 1), abs(s.U / ex.U - 1)))
    for k in (0, 1):
        assert gaps[0][k] > 30 * gaps[1][k] and gaps[1][k] > 5 * gaps[2][k], gaps
    assert gaps[2][0] < 1e-7 and gaps[2][1] < 1e-6, gaps


def test_the_former_smoothed_default_is_near_the_exact_consistent_interface(exact):
    # the consistent blend has no limit below w ~ 0.0045 (its p/T stops increasing with nu): the
    # former default, w = 0.01 (chain_width 0.02), is 2e-5 from the exact consistent interface in H and U
    s = solve_case(CASE, **AT, **{"model.branch_width": 0.01, "model.chain_width": 0.02})
    assert 1e-6 < abs(s.H / exact.H - 1) < 1e-4 and 1e-6 < abs(s.U / exact.U - 1) < 1e-4


def test_a_switch_that_leaves_the_flow_is_dropped_and_a_pinned_one_reported():
    # 18 deg, hold-up 100: the smoothed start has L_20 crossing d 0.005 d below the surface; solved
    # for, that layer shrinks past the surface, and without it L_20 < d again in the top 0.005 d: the
    # chain switch is pinned at the surface, which the summary states
    sol = solve_case(CASE, inclination_deg=18.0, holdup=100.0)
    assert sol.converged, sol.message
    assert sol.segments == [2]
    assert [p["segments"] for p in sol.stats["topology_passes"]] == [[2, 1], [2]]
    assert "pinned" in sol.summary()["switch"]["pinned"] and "free surface" in sol.summary()["switch"]["pinned"]


def test_continuation_in_the_exact_model_agrees_with_solves_and_follows_a_vanishing_layer(exact):
    # InclineSolver.continue_exact follows the stacked problem itself: to hold-up 4 it agrees with a
    # fresh solve (smoothed start, then sharpened) to 1e-10; to 22 deg the collisional top layer
    # vanishes on the way (at 22 deg nu >= 0.49 to the surface) and the path goes on without it
    from kinetic_bvp.scenes.incline.problem import theta_vector
    import math
    s = exact.solver
    th4 = theta_vector(25, 4, 0.6, 0.5, math.pi / 3)
    b, walk = s.continue_exact(exact, th4)
    c = s.solve(th4)
    assert b.converged and walk.ok and b.segments == c.segments == [2, 1, 0]
    assert abs(b.H / c.H - 1) < 1e-10 and abs(b.U / c.U - 1) < 1e-10
    th22 = theta_vector(22, 10, 0.6, 0.5, math.pi / 3)
    d, walk = s.continue_exact(exact, th22)
    assert d is not None and d.converged and d.segments == [2, 1], walk.status
    assert abs(d.H / s.solve(th22).H - 1) < 1e-10


def test_a_base_on_the_switch_is_solved_as_a_pinned_base():
    # 28 deg, hold-up 5: the smoothed start's base sits inside the blend (nu(0) within 0.02 of 0.49);
    # the exact problem has no classical solution on that family (a dense base would need
    # nu(0) < 0.49), and the generalised one has nu(0) = 0.49 with the base conditions on the blend
    # weight w of the dense branch, an unknown in [0, 1]: measured w = 0.8659, H = 9.360682
    sol = solve_case("configs/fig1_28deg.yaml", holdup=5)
    assert sol.converged, sol.message
    assert sol.profiles["nu"][0] == pytest.approx(0.49, abs=1e-12)
    w = sol.stats["pinned_base_weight"]
    assert 0.8 < w < 0.95
    sw = sol.summary()["switch"]
    assert sw["pinned_base"]["dense_weight"] == w and sw["segments"][0]["branch"] == "dense, L = d"
    # it is the continuation of the dense-base family: followed down from hold-up 7 in the exact
    # model, the base reaches the switch near hold-up 6 and stays pinned, its weight falling
    B7 = solve_case("configs/fig1_28deg.yaml", holdup=7)
    assert B7.stats.get("pinned_base_weight") is None and B7.profiles["nu"][0] > 0.4925
    b5, walk = B7.solver.continue_exact(B7, sol.theta)
    assert b5.converged and abs(b5.H / sol.H - 1) < 1e-9 and abs(b5.stats["pinned_base_weight"] - w) < 1e-8
    # the halving check holds on the pinned problem too
    dH, dU = halving_change(sol)
    assert dH < 1e-8 and dU < 1e-8


@pytest.mark.slow
def test_the_smoothed_solutions_tend_to_the_pinned_base():
    # 28 deg, hold-up 10, the piecewise reading: continued from the exact solution at 25 deg, the
    # base is pinned (w = 0.8925); the smoothed piecewise blends started from it tend to it at first
    # order in w (measured gaps in H 2.2e-3, 2.1e-4, 2.1e-5 at w = 1e-2, 1e-3, 1e-4): the pinned base
    # is the limit of the smoothed problems.  A pinned base with the wrong blend (say, the weight
    # ignored) has no such limit.
    import math
    from dataclasses import replace
    from kinetic_bvp.physics.model import ModelOptions
    from kinetic_bvp.scenes.incline.problem import theta_vector
    from kinetic_bvp.scenes.incline.solver import InclineSolver, Numerics
    num = Numerics(time_limit_s=120.0)
    pw = InclineSolver(ModelOptions(branch_blend="piecewise"), num)
    s25 = pw.solve(theta_vector(25, 10, 0.6, 0.5, math.pi / 3))
    p28, walk = pw.continue_exact(s25, theta_vector(28, 10, 0.6, 0.5, math.pi / 3))
    assert p28 is not None and p28.converged, walk.status
    w = p28.stats["pinned_base_weight"]
    assert 0.85 < w < 0.95 and p28.profiles["nu"][0] == pytest.approx(0.49, abs=1e-12)
    gaps = []
    for width in (1e-3, 1e-4):
        opts = replace(ModelOptions(), branch_blend="piecewise", branch_width=width, chain_width=2 * width)
        sm = InclineSolver(opts, num).solve(p28.theta, warm=p28, cold_fallback=False)
        assert sm.converged, sm.message
        gaps.append(abs(sm.H / p28.H - 1))
    assert gaps[0] > 5 * gaps[1] and gaps[1] < 1e-4, gaps


def test_a_layer_thinner_than_thin_layer_is_tried_by_newton_alone_then_dropped():
    # 25 deg, hold-up 11, c = 0.42, psi = 1.25: the smoothed start ends in a collisional top layer of
    # 0.004 d that the exact problem cannot hold.  Newton alone tries it (IPOPT took 24 s to find it
    # infeasible), then the layer is dropped; the two-segment solution has no crossing left
    from kinetic_bvp.scenes.incline import exact as ex
    sol = solve_case(CASE, inclination_deg=25.0, holdup=11.0, chain_constant=0.42, bumpiness=1.25)
    assert sol.converged and sol.segments == [2, 1], sol.message
    first, second = sol.stats["topology_passes"]
    assert first["segments"] == [2, 1, 0] and 1.0 - first["interfaces"][-1] < ex.THIN_LAYER
    assert first["method"] == "newton" and first["status"] != "success"
    assert second["segments"] == [2, 1] and second["status"] == "success"


def test_an_exact_solution_that_fails_reintegration_is_solved_again_on_the_halved_stacked_mesh():
    # 25 deg, hold-up 100: on 50 intervals per segment the defect passes (6e-4 < 1e-3) but the RK4
    # re-integration of the 169-d dense segment misses by 1.7e-2; with every interval of the stacked
    # mesh halved it verifies (as the single-mesh solver does with an unverified solution)
    sol = solve_case(CASE, inclination_deg=25.0, holdup=100.0)
    assert sol.converged and sol.segments == [2, 1, 0], sol.message
    sizes = [h[0] for h in sol.stats["history"]]
    assert sizes[-1] == 2 * sizes[-2] and sol.stats["stacked"].fun.N == sizes[-1]
    assert sol.checks.reintegration < 1e-4 and sol.stats["topology_passes"][-1]["segments"] == [2, 1, 0]
