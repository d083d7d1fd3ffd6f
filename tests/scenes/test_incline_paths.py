"""Paths to any case from the anchor and what ends them (issue 15; kinetic_bvp.scenes.incline.paths).

The planned legs; the branch of the paper's material followed through its ends: the corner fold at
hold-up 10 (the junction of scripts/folds.py, 28.2140180892 deg) and the smooth fold of the thin
flows (hold-up 1.52, 26.9337850326 deg), each located to 1e-6 relative and stable under halving of
the mesh; the other solution at 28 deg found round the fold; a cold solve beyond the fold answers
``beyond_fold`` with the fold's coordinates."""
import math

import numpy as np
import pytest

from kinetic_bvp import solve_case
from kinetic_bvp.physics import model as mdl
from kinetic_bvp.scenes.incline import paths
from kinetic_bvp.scenes.incline.problem import theta_vector
from kinetic_bvp.status import Status

P = mdl.P
MAT = (0.6, 0.5, math.pi / 3)
CASE = "configs/fig1_28deg.yaml"


def from_anchor(*case):
    """paths.reach the case (inclination deg, hold-up, e, c, psi) from the anchor, the paper's
    material at 22 deg and hold-up 5, as the stress runner does from its first start."""
    a = solve_case(CASE, inclination_deg=22.0, holdup=5.0)
    return paths.reach(a.solver, a, theta_vector(*case))


def test_legs_step_away_from_the_fold_first_and_end_in_the_inclination():
    a = theta_vector(22.0, 5.0, 0.6, 0.5, math.pi / 3)
    b = theta_vector(30.0, 50.0, 0.4, 0.8, 0.5)
    legs = paths.plan(a, b)
    assert [k for k, _ in legs] == [P.holdup, P.restitution, P.bumpiness, P.chain_constant, P.inclination_rad]
    assert legs[-1][1] == pytest.approx(math.radians(30.0))
    # a lower target inclination is walked first (away from the fold); nothing that does not move
    legs = paths.plan(b, a)
    assert [k for k, _ in legs] == [P.inclination_rad, P.chain_constant, P.bumpiness, P.restitution, P.holdup]
    assert paths.plan(a, a) == []
    # a material that moves towards the fold is walked at a lower inclination: eq. (26)'s bound for
    # e = 0.9, c = 0.5 is 22.668 deg, so down to 22.668 - 6 deg first, then back up last
    c = theta_vector(25.0, 5.0, 0.9, 0.5, math.pi / 3)
    low = paths.safe_inclination(a, c)
    assert math.degrees(low) == pytest.approx(22.667834 - 6.0, abs=1e-5)
    legs = paths.plan(a, c, low)
    assert legs[0] == (P.inclination_rad, low) and legs[-1] == (P.inclination_rad, pytest.approx(math.radians(25.0)))
    assert paths.safe_inclination(c, a) is None           # e falling: away from the fold, no detour


@pytest.fixture(scope="module")
def dense_28():
    b = solve_case(CASE, inclination_deg=28.0, holdup=10.0)
    assert b.converged and b.segments[0] != 0
    return b


def test_a_path_past_the_fold_ends_at_the_located_junction(dense_28):
    b = dense_28
    r = paths.reach(b.solver, b, theta_vector(29.0, 10.0, *MAT))
    assert r.solution is None and r.beyond_fold
    end = r.end
    assert end.kind == "junction" and end.k == P.inclination_rad
    # scripts/folds.py's value (docs/envelope.md), to 1e-6 relative, and its discretisation error
    assert math.degrees(end.value) == pytest.approx(28.2140180892, rel=1e-6)
    assert 0.0 < end.change_on_halving < 1e-8               # the mesh halved moves it, by round-off
    assert "28.214018 deg" in r.reason and "corner fold" in r.reason
    # the walk's last point lies before the end, on the same side as the start
    assert r.near_end.theta[P.inclination_rad] < end.value


def test_the_solver_deadline_stops_a_path_inside_its_leg(dense_28, monkeypatch):
    # the case's soft limit holds inside the legs' walks (continue_exact passes solver._deadline to
    # follow): a deadline already past stops the one leg at its start, says so, and no end is located
    import time
    b = dense_28
    located = []
    monkeypatch.setattr(paths, "locate_end", lambda *a, **k: located.append(a) or None)
    b.solver._deadline = time.perf_counter()
    try:
        r = paths.reach(b.solver, b, theta_vector(29.0, 10.0, *MAT))
    finally:
        b.solver._deadline = None
    assert r.timed_out and r.solution is None and not r.beyond_fold and not located
    assert [leg[3] for leg in r.legs] == ["time limit"] and "time limit stopped the leg" in r.reason


def test_a_deadline_that_passes_outside_a_walk_is_reported_as_the_time_limit(dense_28, monkeypatch):
    # the deadline can pass while an end is located (or in depth_divergence's walks): the path then
    # stops without a located end, and reach says it was the time limit, not the branch.  The walk
    # itself runs without a deadline (solver._deadline None) and one walk only, so nothing but
    # reach's own check can see the deadline, which passes inside the (slowed) location
    import time
    b = dense_28
    deadline = time.perf_counter() + 4.0

    def slow_locate(*a, **k):
        while time.perf_counter() <= deadline:
            time.sleep(0.01)
        return None
    monkeypatch.setattr(paths, "locate_end", slow_locate)
    monkeypatch.setattr(paths, "depth_divergence", lambda *a, **k: None)
    monkeypatch.setattr(paths, "MIN_STEPS", (1.0 / 4096,))
    r = paths.reach(b.solver, b, theta_vector(29.0, 10.0, *MAT), deadline=deadline)
    assert [leg[3] for leg in r.legs] == ["step too small"]          # the walk ended on its own
    assert r.timed_out and r.solution is None and not r.beyond_fold, r.reason
    assert "time limit" in r.reason


@pytest.fixture(scope="module")
def nearest_u20():
    # numerics.select_by: every solution round the ends of the default's branch is looked for, and
    # the one with U nearest 20 is returned
    s = solve_case(CASE, inclination_deg=28.0, holdup=10.0, **{"numerics.select_by": "U", "numerics.select_value": 20})
    assert s.converged
    return s


def test_the_other_solution_at_28_deg_is_found_round_the_fold(dense_28, nearest_u20):
    b, a = dense_28, nearest_u20
    summ = a.summary()["solutions"]
    assert summ["found"] == 2 and [r["returned"] for r in summ["list"]] == [False, True]
    assert "junction at 28.214018 deg" in summ["list"][1]["found"] and "U nearest 20" in summ["rule"]
    assert summ["list"][0]["H_over_d"] == pytest.approx(b.H, rel=1e-9)       # the default solve's first
    assert np.isclose(summ["list"][1]["U_over_sqrt_gd"], a.U)
    # the flow with a collisional base layer: deeper and faster than the dense-based default
    assert a.segments[0] == 0 and b.segments[0] != 0
    assert a.H > b.H and a.U > b.U
    # the same solution as the cold solve that lands on it (tests/scenes/test_incline_folds.py)
    ref = solve_case(CASE, inclination_deg=28.0, holdup=10.0, **{"numerics.defect_tol": 1e-6})
    assert ref.segments[0] == 0
    assert a.H == pytest.approx(ref.H, rel=1e-5) and a.U == pytest.approx(ref.U, rel=1e-4)


def test_the_thin_flows_end_at_a_smooth_fold_located_exactly():
    s = solve_case(CASE, inclination_deg=26.5, holdup=1.52)
    assert s.converged
    r = paths.reach(s.solver, s, theta_vector(27.5, 1.52, *MAT))
    assert r.beyond_fold and r.end.kind == "fold"
    assert math.degrees(r.end.value) == pytest.approx(26.9337850326, rel=1e-6)
    assert 0.0 < r.end.change_on_halving < 1e-8


def test_a_cold_solve_beyond_the_fold_names_it(monkeypatch):
    # 33 deg is beyond the dense-core bound of eq. (26) (31.8 deg): the cold start only shoots, within
    # its short budget (1 s here), and fails; the path from the anchor, in what is left of
    # numerics.time_limit_s, then ends at the junction, and the outcome says so with its coordinates
    from kinetic_bvp.scenes.incline import solver as S
    monkeypatch.setattr(S, "HOPELESS_COLD_START_S", 1.0)
    beyond = solve_case(CASE, inclination_deg=33.0, holdup=10.0)
    assert beyond.outcome == Status.BEYOND_FOLD and not beyond.converged
    assert "28.214018 deg" in beyond.message and "beyond it" in beyond.message
    assert beyond.fun is None and not np.isfinite(beyond.H)


def test_a_dense_core_that_loosens_to_the_switch_ends_its_branch_at_an_edge():
    # e 0.449, c 0.899, psi 0.826 (stress-run case c0420 at hold-up 9.19): going up in inclination
    # the dense core's volume fraction falls to the 0.49 switch throughout, just below the bound of
    # eq. (26) for this material (28.650 deg); no fold, and no neighbouring topology goes on
    from kinetic_bvp.scenes.incline.diagnosis import dense_core_max_inclination_deg
    a = solve_case(CASE, inclination_deg=22.0, holdup=5.0)
    mat = (0.4494, 0.8988, 0.82578)
    r = paths.reach(a.solver, a, theta_vector(31.872, 9.188, *mat))
    assert r.beyond_fold and r.end.kind == "edge" and r.end.k == P.inclination_rad
    bound = dense_core_max_inclination_deg(mat[0], mat[1])
    assert 0.0 < bound - math.degrees(r.end.value) < 0.1
    assert r.end.change_on_halving < 1e-7                  # the bisection's bracket (rad)
    assert "segment's interior reaches a switch" in r.reason


def test_full_newton_steps_from_a_continuation_start_converge_where_the_damped_ones_creep(dense_28):
    # numerics.md: CasADi's Newton damps a step that raises the residual; from the 28-deg solution
    # moved to 28.05 deg (zeroth order) full steps converge in a few iterations
    b = dense_28
    sk = b.stats["stacked"]
    ws = b.solver.interfaces.workspace(sk.labels, sk.pinned)
    th = theta_vector(28.05, 10.0, *MAT)
    _, _, full = ws.solve_on_mesh(th, sk.fun.mesh, sk.fun, sk.p, "newton", max_iter=10, line_search=False)
    assert full["success"] and full["iterations"] <= 6
    _, _, damped = ws.solve_on_mesh(th, sk.fun.mesh, sk.fun, sk.p, "newton", max_iter=10)
    assert not damped["success"]              # the damped iteration has not converged in 10


def test_a_path_goes_through_the_point_where_a_segment_vanishes_at_its_familys_fold():
    # stress-run case c0325: going up in inclination the chain segment inside the dense core
    # (segments dense L = d / L_20 / L = d / collisional) shrinks to nothing at a fold of that family
    # (27.352 deg, its width 5e-7 there); the family without it goes on from that point, to a smooth
    # fold of its own 0.007 deg further, which ends the branch (before: continuation_failed)
    r = from_anchor(30.472, 2.6778, 0.6325, 0.5143, 1.2582)
    assert r.beyond_fold and r.end.kind == "fold" and r.end.vanishing is None, r.reason
    assert "through 1 point(s) where a segment vanishes" in r.legs[-1][3]
    passed = float(r.legs[-1][3].split("fold of its family: ")[1].rstrip(")"))
    assert 27.35 < math.degrees(passed) < math.degrees(r.end.value) < 27.37
    assert r.end.change_on_halving < 1e-8


def test_a_dense_core_near_random_close_packing_is_followed():
    # stress-run case c0049: chain constant 0.5 -> 0.24 at hold-up 63 makes the whole depth one
    # dense segment with chains at nu = 0.5996; Newton's residual stagnates at 1.5e-9 there (the
    # energy balance's production and dissipation nearly cancel), accepted on its correction of
    # 6e-12 (tests/bvp/test_newton_acceptance.py); before: continuation_failed at c = 0.370
    r = from_anchor(19.8667, 63.4808, 0.7096, 0.2409, 1.12351)
    assert r.solution is not None and r.solution.converged, r.reason
    assert float(np.max(r.solution.profiles["nu"])) > 0.599


def test_a_branch_whose_depth_diverges_ends_there():
    # stress-run case c0060 (e 0.692, c 0.964, psi 0.577, hold-up 6.29): going up in inclination a
    # collisional layer dilates without bound (H/d 11 at 19.4 deg, 108 at 23.3 deg); the walk
    # approaches the inclination where H diverges, refitting H ~ (lambda* - lambda)^-a on the way,
    # and the case (34.8 deg) lies beyond it (before: continuation_failed)
    r = from_anchor(34.793, 6.2926, 0.6923, 0.9639, 0.5774)
    assert r.beyond_fold and r.end.kind == "divergence", r.reason
    assert math.degrees(r.end.value) == pytest.approx(23.628, abs=2e-3)
    assert 0.9 < r.end.exponent < 1.2 and r.end.H > 1000 and r.end.change_on_halving < 1e-6
    assert "depth diverges" in r.reason
    assert r.near_end.theta[P.inclination_rad] < r.end.value        # where the walk stopped: before it


@pytest.mark.slow
@pytest.mark.stress
def test_a_fold_of_the_coarse_path_meshes_does_not_hide_a_divergence():
    # stress-run case c0046: the walk up in inclination stops at 21.288 deg (H/d 677), where its
    # meshes (refitted only at path_defect_factor x defect_tol) fold: at H/d 794 on 50 intervals,
    # no fold on 200 up to H/d 10,000.  depth_divergence approaches lambda* on meshes fitted to
    # defect_tol, and from where a walk stopped short when an estimate overshot (before: no end
    # located, continuation_failed)
    r = from_anchor(29.6355, 9.9367, 0.7294, 0.9604, 0.52508)
    assert r.beyond_fold and r.end.kind == "divergence", r.reason
    assert math.degrees(r.end.value) == pytest.approx(21.340, abs=1e-3)
    assert r.end.H > 1e4 and 0.9 < r.end.exponent < 1.2


def test_a_junction_whose_layer_family_needs_full_newton_steps_is_located():
    # stress-run case c0304 (e 0.510, c 0.595, psi 0.732, hold-up 3.88): the pinned base's weight
    # reaches 0 at 26.536 deg; the family with a collisional base layer of 0 there solves with full
    # Newton steps (8) where the damped ones crept past their 20 iterations, so layer_family now
    # tries those first: its layer runs back, a corner fold (before: continuation_failed)
    r = from_anchor(31.8497, 3.8751, 0.5104, 0.5954, 0.73165)
    assert r.beyond_fold and r.end.kind == "junction", r.reason
    assert math.degrees(r.end.value) == pytest.approx(26.536085, abs=1e-5)
    assert r.end.change_on_halving < 1e-8


def test_a_failed_remedy_of_a_step_is_not_retried_from_the_same_point(monkeypatch):
    # stress-run case c0083 (20.41 deg, hold-up 31.5, e 0.700, c 0.614, psi 0.629): a step of the walk
    # predicts a thin segment to nothing; dropping it fails there, and the shorter steps from the same
    # point do not try it again (the step is halved); the case still converges
    from kinetic_bvp.bvp import continuation as cont
    from kinetic_bvp.scenes.incline import exact
    records = []
    follow = cont.follow

    def recording(path, state, step, *args, **kw):
        res = follow(path, state, step, *args, **kw)
        records.append(res.record)
        return res
    monkeypatch.setattr(exact, "follow", recording)
    r = from_anchor(20.4068, 31.524, 0.7005, 0.6138, 0.62939)
    assert r.solution is not None and r.solution.converged, r.reason
    skipped = [(i, j) for i, rec in enumerate(records) for j, x in enumerate(rec) if "(not retried: drop)" in x[1]]
    assert skipped, records
    for i, j in skipped:        # a failed step just before it, from the same point (a longer step)
        assert j > 0 and not records[i][j - 1][1].startswith("success") and records[i][j - 1][0] > records[i][j][0]


def test_a_branch_rising_almost_vertically_is_followed_by_arclength_to_its_fold():
    # stress-run case c0301 (24.2 deg, hold-up 22.7, e 0.909, c 0.665, psi 1.535): going up in
    # inclination the chain core vanishes at 16.0692 deg and the family dense | collisional goes on
    # from there, but almost vertically (H/d 41.3 -> 43.2 within 0.0016 deg): natural steps of 2^-12
    # of the leg fail, the fold's Newton from there does not reach it, and pseudo-arclength steps
    # find the fold at 16.0728 deg (before: continuation_failed 3.5e-5 rad past the vanishing point)
    r = from_anchor(24.2127, 22.7182, 0.9087, 0.6651, 1.53505)
    assert r.beyond_fold and r.end.kind == "fold" and r.end.vanishing is None, r.reason
    assert math.degrees(r.end.value) == pytest.approx(16.072758, abs=1e-5)
    assert r.end.segments == (1, 0) and r.end.change_on_halving < 1e-8 and r.end.H > 43.0


@pytest.mark.slow
@pytest.mark.stress
def test_a_junction_under_a_thin_segment_is_passed_closer_to_it():
    # stress-run case c0285 (33.4 deg, hold-up 93.6, e 0.690, c 0.739, psi 1.441): the pinned base's
    # weight reaches 0 at 25.769 deg under a dense segment of 0.0013 of the depth; a collisional layer
    # started 1e-3 of the leg beyond the junction would be thicker than that segment, so the layer
    # family is started closer (1e-4 of the leg), and the branch goes on to a fold at 25.7718 deg
    # where a segment vanishes (before: continuation_failed at the junction)
    r = from_anchor(33.4143, 93.6151, 0.6901, 0.7392, 1.44085)
    assert r.beyond_fold and r.end.kind == "fold", r.reason
    assert "through 1 point(s) where a segment appears or vanishes" in r.legs[-1][3]
    passed = float(r.legs[-1][3].split("appears or vanishes: ")[1].rstrip(")"))
    assert 25.768 < math.degrees(passed) < math.degrees(r.end.value) == pytest.approx(25.771811, abs=1e-5)


def test_the_family_without_a_vanishing_segment_has_a_bounded_ipopt(monkeypatch):
    # c0325 again (its family without the chain segment needs IPOPT, 0.7 s): with no time for IPOPT the
    # vanishing fold is the end, and its message says that it was the budget, not the family, that ran out
    monkeypatch.setattr(paths, "PAST_IPOPT_S", 0.0)
    r = from_anchor(30.472, 2.6778, 0.6325, 0.5143, 1.2582)
    assert r.beyond_fold and r.end.kind == "fold" and r.end.vanishing is not None, r.reason
    assert "did not solve within 0 s" in r.reason and "time limit" in r.reason


def test_a_vanishing_fold_not_passed_for_lack_of_time_is_the_time_limit_not_an_end(monkeypatch):
    # c0325 again: if the case's deadline passes while the family without the segment is being solved,
    # the fold is not reported as the end of the branch
    import time
    a = solve_case(CASE, inclination_deg=22.0, holdup=5.0)

    def out_of_time(solver, end, value):
        solver._deadline = time.perf_counter() - 1.0
        return None
    monkeypatch.setattr(paths, "past_vanishing", out_of_time)
    try:
        r = paths.reach(a.solver, a, theta_vector(30.472, 2.6778, 0.6325, 0.5143, 1.2582),
                        deadline=time.perf_counter() + 60.0)
    finally:
        a.solver._deadline = None
    assert r.timed_out and not r.beyond_fold and r.solution is None, r.reason
    assert "time limit" in r.legs[-1][3]


def test_a_leg_that_stops_unlocated_is_walked_again_with_the_remedies_retried():
    # stress-run case c0483: the pinned family chain | collisional loses its chain base segment (4e-5 of
    # the depth) near 24.04 deg; walks that skip retrying a failed drop at shorter steps stop there with
    # nothing located; the leg walked again with the retries ends at that vanishing fold
    r = from_anchor(32.8765, 1.1407, 0.6484, 0.9506, 0.948)
    assert r.beyond_fold and r.end.kind == "fold" and r.end.vanishing is not None, r.reason
    assert math.degrees(r.end.value) == pytest.approx(24.041164, abs=1e-5)


@pytest.mark.parametrize("skipped", [0, 2])
def test_the_second_pass_runs_only_where_the_first_skipped_a_retry(monkeypatch, skipped):
    # the second pass is the same walks with the failed remedies retried: where the memo skipped
    # none (remedies_skipped 0) it would repeat the first pass step for step, so it is not run (the
    # 611-s stress run spent much of its 160 extra seconds on such repeats); where it skipped some,
    # every walk of the leg runs again with retry_remedies on
    from types import SimpleNamespace
    from kinetic_bvp.scenes.incline import exact
    calls = []

    def fake_continue(here, target, min_step, verify, retry_remedies):
        calls.append(retry_remedies)
        return None, SimpleNamespace(steps=3, reached=0.5, status="step too small", remedies_skipped=skipped,
                                     state=(None, None, {"labels": (1,), "pin": False}))
    th = theta_vector(25.0, 10.0, *MAT)
    monkeypatch.setattr(exact, "stacked_solution", lambda solver, theta, *a: SimpleNamespace(theta=np.asarray(theta)))
    for name in ("locate_end", "depth_divergence", "arclength_end"):
        monkeypatch.setattr(paths, name, lambda *a, **k: None)
    solver = SimpleNamespace(continue_exact=fake_continue, _deadline=None)
    leg = paths.walk_leg(solver, SimpleNamespace(theta=th, H=10.0), P.inclination_rad, math.radians(26.0))
    n = len(paths.MIN_STEPS)
    first = [False] * (n - 1) + [True]                  # the finest walk of a pass retries already
    assert calls == (first + [True] * n if skipped else first)
    assert leg.solution is None and leg.end is None and leg.status == "step too small"
    assert leg.skipped == n * skipped


def test_a_junction_whose_topology_does_not_go_on_is_followed_by_the_fold_search(monkeypatch):
    # where the junction located ahead cannot be passed (past_junction finds no solution of the
    # other topology beyond it), the branch may end before it, at a fold of this family: walk_leg
    # then looks for that fold (locate_end with junction=False) and ends the leg there
    from types import SimpleNamespace
    from kinetic_bvp.scenes.incline import exact
    state = (None, None, {"labels": (2, 0), "pin": True})

    def fake_continue(here, target, min_step, verify, retry_remedies):
        return None, SimpleNamespace(steps=3, reached=0.5, status="step too small", remedies_skipped=0, state=state)
    th = theta_vector(25.0, 10.0, *MAT)
    monkeypatch.setattr(exact, "stacked_solution", lambda solver, theta, *a: SimpleNamespace(theta=np.asarray(theta)))
    junction = SimpleNamespace(kind="junction", layer=("family", 1.0), vanishing=None, pinned=True, value=0.43)
    fold = SimpleNamespace(kind="fold", layer=None, vanishing=None, pinned=True, value=0.42)
    asked = []

    def fake_locate(solver, st, t, k, value, allow_edge=True, junction=True):
        asked.append((junction, value))
        return globals_junction if junction else fold
    globals_junction = junction
    monkeypatch.setattr(paths, "locate_end", fake_locate)
    monkeypatch.setattr(paths, "past_junction", lambda solver, end, value: None)
    for name in ("depth_divergence", "arclength_end"):
        monkeypatch.setattr(paths, name, lambda *a, **k: None)
    solver = SimpleNamespace(continue_exact=fake_continue, _deadline=None)
    leg = paths.walk_leg(solver, SimpleNamespace(theta=th, H=10.0), P.inclination_rad, math.radians(26.0))
    assert asked[0] == (True, pytest.approx(math.radians(26.0)))
    assert asked[1] == (False, 0.43)           # a fold before the junction only
    assert leg.end is fold and leg.status.startswith("ends at 0.42")


@pytest.mark.parametrize("shape", ["divergence", "fold"])
def test_a_depth_that_runs_into_a_fold_is_not_called_a_divergence(monkeypatch, shape):
    # depth_divergence fits D = H / (dH/dlambda) linearly: a divergence H = C (lambda* - lambda)^-1
    # gives a = 1 and lambda*; near a fold (H = H_f - K (lambda_f - lambda)^1/2, the upper side) D
    # vanishes like a square root, the fit's a tends to 0 and the approach walks stop short of the
    # fold (which continue_exact cannot pass): taking the points reached, the estimates converge on
    # lambda_f with a ~ 1e-6, which is a fold's signature (DIVERGENCE_MIN_EXPONENT), left to
    # arclength_end.  A fake branch, so only the fit and its guards are under test
    from types import SimpleNamespace
    from kinetic_bvp.bvp import continuation
    from kinetic_bvp.scenes.incline import exact
    lam_end = 0.40                                   # lambda* or lambda_f

    def depth(lam):
        if shape == "divergence":
            return 0.5 / (lam_end - lam)
        return 2000.0 - 1.0e4 * math.sqrt(lam_end - lam)

    def slope(lam):
        return 0.5 / (lam_end - lam) ** 2 if shape == "divergence" else 0.5e4 / math.sqrt(lam_end - lam)

    def sol_at(theta):
        H = depth(theta[0])
        return SimpleNamespace(theta=np.asarray(theta, float), H=H,
                               stats={"stacked": SimpleNamespace(labels=(0, 2, 0), pinned=False, fun=SimpleNamespace(N=50),
                                                                 p=np.array([H]))})

    def fake_continue(cur, target, verify=True, path_factor=None):
        lam0, lam1 = float(cur.theta[0]), float(target[0])
        if lam1 < lam_end - 1e-9 or shape == "divergence" and lam1 < lam_end:
            return sol_at(target), SimpleNamespace(steps=5, reached=1.0)
        stop = lam_end - (lam1 - lam0) / 4096        # stopped short of the end, by its finest step
        if stop <= lam0:
            return None, SimpleNamespace(steps=1, reached=0.0, state=None)
        s = (stop - lam0) / (lam1 - lam0)
        return None, SimpleNamespace(steps=5, reached=s, state=(None, np.array([depth(stop)]),
                                                               {"labels": (0, 2, 0), "pin": False}))
    monkeypatch.setattr(continuation, "tangent_predictor",
                        lambda ws, fun, p, th0, th1: (None, np.array([depth(th0[0]) + slope(th0[0]) * (th1[0] - th0[0])])))
    monkeypatch.setattr(exact, "stacked_solution", lambda solver, theta, *a: sol_at(theta))
    solver = SimpleNamespace(continue_exact=fake_continue, interfaces=SimpleNamespace(workspace=lambda *a: None))
    th = theta_vector(22.0, 10.0, *MAT)
    th[P.inclination_rad] = lam_end - 1e-4 if shape == "divergence" else lam_end - 1e-3
    state = (None, np.array([depth(th[0])]), {"labels": (0, 2, 0), "pin": False})
    end = paths.depth_divergence(solver, state, th, P.inclination_rad, 0.5, H_start=1.0)
    if shape == "divergence":
        assert end is not None and end.kind == "divergence"
        assert end.value == pytest.approx(lam_end, abs=1e-6) and end.exponent == pytest.approx(1.0, abs=1e-3)
    else:
        assert end is None


@pytest.mark.parametrize("C, n_final", [(1e-2, 50), (1e3, 200), (1e5, 800), (1e6, 1600)])
def test_an_end_that_moves_on_halving_is_located_on_finer_meshes(monkeypatch, C, n_final):
    # _accurate: once the defect is met, the end is located on the mesh halved, and halved again while
    # it moves by more than END_CHANGE_RTOL relative (c0092: a fold in hold-up moving 3e-5 on 50
    # intervals was reported as located); a fake end whose value on N intervals is
    # 23.748 (1 + C N^-4) (order 2K = 4 at K = 2), so the change on halving is known in closed form
    from types import SimpleNamespace
    monkeypatch.setattr(paths, "relative_defect", lambda fun, f, scale: (np.zeros(fun.N), None))
    monkeypatch.setattr(paths, "_resampled", lambda ws, fun, mesh: SimpleNamespace(N=len(mesh) - 1, mesh=mesh))

    def lam(n):
        return 23.748 * (1.0 + C * float(n) ** -4)

    def locate(fun, p, t):
        return SimpleNamespace(lam=lam(fun.N), fun=fun, p=p, converged=True)
    solver = SimpleNamespace(numerics=SimpleNamespace(defect_tol=1e-3, degree=2, max_intervals=2000))
    ws = SimpleNamespace(bvp=SimpleNamespace(n_x=1), rhs=None)
    start = locate(SimpleNamespace(N=50, mesh=np.linspace(0, 1, 51)), None, None)
    th = theta_vector(25.0, 23.748, *MAT)
    j, n, change = paths._accurate(solver, ws, locate, start, th, P.holdup, None)
    assert n == n_final == j.fun.N
    if 2 * n <= 2000:           # met: the change of this mesh's end when it is halved
        assert change == pytest.approx(abs(lam(2 * n) - lam(n)), rel=1e-9)
        assert change <= paths.END_CHANGE_RTOL * j.lam
    else:                       # max_intervals first: the last change measured, reported as it is
        assert change == pytest.approx(abs(lam(n) - lam(n // 2)), rel=1e-9)
        assert change > paths.END_CHANGE_RTOL * j.lam
    if n > 50:                  # the coarser mesh before it did move by more
        assert abs(lam(n) - lam(n // 2)) > paths.END_CHANGE_RTOL * lam(n // 2)
