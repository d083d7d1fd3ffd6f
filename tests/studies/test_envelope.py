"""A sample of the envelope, edges included (issue 5): each case either converges and passes
verification or fails with a named outcome and a reason; never NaN presented as converged,
never a hang (a soft limit in the solver and a hard limit that kills the worker process).

The cases and what the existence map (docs/envelope.md) says about them:
corners of (inclination, hold-up) 18/35 deg x 1/100 for the paper's material (18 deg: steady,
near jamming, thin ones with chains reaching the depth; 35 deg: no steady solution, above
both the dense branch's fold at ~28 deg and the divergence of the dilute branch at ~34 deg),
28 deg next to the fold, and the extremes of e, c and psi.
"""
import math

import numpy as np
import pytest

from kinetic_bvp.studies import envelope as env
from kinetic_bvp.scenes.incline import problem as inc
from kinetic_bvp.scenes.incline.solution import Solution
from kinetic_bvp.scenes.incline.solver import InclineSolver, Numerics
import _independent as ind

SOFT_S, HARD_S = 8.0, 40.0
PAPER = dict(restitution=0.60, chain_constant=0.50, bumpiness=math.pi / 3)
OUTCOMES = {"converged", "solver_failed", "not_verified", "continuation_failed", "no_start", "time_limit", "beyond_fold",
            "solver_error", "hard_timeout"}


def case(cid, incl, hold, expect=None, **material):
    c = dict(PAPER, **material)
    return dict(id=cid, inclination_deg=float(incl), holdup=float(hold), expect=expect, **c)


CASES = [
    case("corner_18_1", 18, 1, "converged"),          # chain length above the depth (L/d 5.3, H/d 1.7)
    case("corner_18_100", 18, 100, "converged"),      # near jamming: max nu within 3e-4 of 0.60
    case("corner_35_1", 35, 1, "failed"),
    case("corner_35_100", 35, 100, "failed"),
    case("fold_28_10", 28, 10, "converged"),          # 0.1 deg below the dense branch's fold
    case("e_030", 22, 5, "converged", restitution=0.30),
    case("e_095", 22, 5, None, restitution=0.95),     # shooting finds no thin steady flow: expected to fail
    case("c_020", 25, 10, "converged", chain_constant=0.2),
    case("c_100", 22, 10, None, chain_constant=1.0),
    case("psi_pi2", 22, 5, "converged", bumpiness=math.pi / 2),
    case("psi_pi12", 22, 5, None, bumpiness=math.pi / 12),   # nearly level base: expected to fail
]


@pytest.fixture(scope="module")
def results():
    runner = env.IsolatedRunner(workers=2, soft_s=SOFT_S, hard_s=HARD_S, warm_radius=0.0)
    rows = runner.run([{k: v for k, v in c.items() if k != "expect"} for c in CASES])
    return {r["id"]: r for r in rows}


@pytest.mark.slow
@pytest.mark.parametrize("c", CASES, ids=[c["id"] for c in CASES])
def test_case_converges_verified_or_fails_with_a_reason(results, c):
    r = results[c["id"]]
    assert r["outcome"] in OUTCOMES, r
    # the solver keeps its own (soft) limit: one Newton solve and the verification may follow the
    # last deadline check, well under a second here, so twice the limit means it was not kept;
    # the hard kill is the backstop and must not be needed for this sample
    assert r["outcome"] != "hard_timeout" and r["solver_time_s"] <= 2 * SOFT_S, r
    assert r["elapsed_s"] <= HARD_S + 5.0                  # never a hang
    if r["outcome"] == "converged":
        assert r["converged"] is True and r["label"] in env.CONVERGED_LABELS
        assert math.isfinite(r["H_over_d"]) and math.isfinite(r["U_over_sqrt_gd"]) and r["H_over_d"] > 0
        ch = r["check_values"]
        assert ch["nlp_residual"] < 1e-8 and ch["boundary_residual"] < 1e-8
        assert ch["holdup_balance"] < 1e-6 and ch["shear_balance"] < 1e-6 and ch["pressure_balance"] < 1e-5
        assert ch["reintegration"] < 1e-4
    else:
        assert r["converged"] is False and r["label"] in env.FAILURE_LABELS
        assert r["message"].strip() and r["reason"].strip()
        assert not (isinstance(r.get("H_over_d"), float) and math.isfinite(r["H_over_d"]))  # no number shown
    if c["expect"] == "converged":
        assert r["outcome"] == "converged", r["message"]
    elif c["expect"] == "failed":
        assert r["outcome"] != "converged", r


def test_edge_labels(results):
    assert results["corner_18_1"]["label"] == "chain_reaches_depth"
    assert results["corner_18_100"]["label"] == "near_jamming"
    assert results["fold_28_10"]["nu_base"] < 0.50          # the base approaches the 0.49 switch at the fold


@pytest.fixture(scope="module")
def solver():
    return InclineSolver(ind.smoothed_options(), numerics=Numerics(time_limit_s=SOFT_S, method="newton"))


@pytest.mark.slow
def test_classify_a_fold_names_where_and_why(solver):
    near = solver.solve(inc.theta_vector(28.0, 10.0, 0.6, 0.5, math.pi / 3))
    assert near.converged, near.message
    beyond = solver.solve(inc.theta_vector(28.5, 10.0, 0.6, 0.5, math.pi / 3), warm=near, cold_fallback=False)
    d = env.classify(beyond, neighbour=near)
    assert beyond.outcome == "continuation_failed" and d.label == "fold"
    assert 28.0 < d.metrics["fold_inclination_deg"] < 28.3          # the fold is at ~28.1 deg
    assert "fold" in d.reason and "nu(0)" in d.reason


def test_classify_failure_without_neighbour():
    s = Solution.failure(inc.theta_vector(30, 5, 0.6, 0.5, 1.0), None, "time_limit", "time limit of 1 s reached", 1.0)
    d = env.classify(s)
    assert d.label == "time_limit" and d.reason and not d.converged
    assert "Expected: a dense core is possible" in d.reason


def test_a_converged_solution_with_a_nan_is_invalid(solver):
    sol = solver.solve(inc.theta_vector(22.0, 5.0, 0.6, 0.5, math.pi / 3))
    assert sol.converged and env.classify(sol).label == "dense"
    sol.profiles["T"] = sol.profiles["T"].copy()
    sol.profiles["T"][7] = np.nan
    d = env.classify(sol)
    assert d.label == "invalid" and d.outcome == "invalid" and not d.converged
    assert not math.isfinite(d.metrics["H"])                # no number shown for it


def test_ipopt_budget_follows_the_deadline_and_ends_with_the_solve():
    import time
    s = InclineSolver(ind.smoothed_options(), numerics=Numerics(time_limit_s=60.0))
    assert s._ipopt_wall_budget() == 60.0                    # no solve running: the full limit
    for left in (50.0, 7.3, 0.5):
        s._deadline = time.perf_counter() + left
        b = s._ipopt_wall_budget()
        assert 0.84 * left <= b <= left                      # the 2^(1/4) ladder: at most 16 % below
    s._deadline = time.perf_counter() + 0.05
    assert s._ipopt_wall_budget() == 0.0
    s._deadline = None
    sol = s.solve(inc.theta_vector(22.0, 5.0, 0.6, 0.5, math.pi / 3))
    assert sol.converged and s._deadline is None            # a later solve_on_mesh has no stale deadline


def test_unverified_solution_is_resolved_on_halved_meshes():
    # degree 2 on 12 intervals with refinement off (defect_tol 10): the first solution fails the
    # balances and the RK4 re-integration; halving the intervals twice (48) makes it pass
    th = inc.theta_vector(22.0, 5.0, 0.6, 0.5, math.pi / 3)
    sol = InclineSolver(ind.smoothed_options(), numerics=Numerics(intervals=12, degree=2, defect_tol=10.0)).solve(th)
    assert sol.converged and sol.fun.N == 48, sol.message
    assert [h[0] for h in sol.stats["history"]] == [12, 24, 48]
    bad = InclineSolver(ind.smoothed_options(), numerics=Numerics(intervals=4, degree=2, defect_tol=10.0)).solve(th)
    assert bad.outcome == "not_verified" and "reintegration" in bad.failed_checks
    assert "re-solved with every interval halved" in bad.message


@pytest.mark.slow
def test_dilute_branch_by_shooting(solver):
    # 28 deg, hold-up 3: above the dense branch's fold the only steady flow is dilute (H/d ~ 45)
    th = inc.theta_vector(28.0, 3.0, 0.6, 0.5, math.pi / 3)
    roots = env.shooting_roots(th, solver.options, n_log=40, n_lin=100)
    assert len(roots) == 1 and roots[0] < 5e-3
    sol = env.solve_from_shot(solver, th, roots[0])
    assert sol is not None and sol.converged, sol and sol.message
    d = env.classify(sol)
    assert d.label == "dilute" and d.metrics["expansion"] > 10 and np.all(np.isfinite(sol.profiles["nu"]))


def test_existence_map_small_grid_and_resume(tmp_path, solver):
    p = tmp_path / "map.csv"
    res = env.existence_map([22.0, 23.0], [3.0, 5.0], solver=solver, csv_path=p, other_branches=False)
    assert len(res.rows) == 4 and all(r["outcome"] == "converged" for r in res.rows.values())
    assert (tmp_path / "map_solutions").is_dir() and len(env.read_map_csv(p)) == 4
    again = env.existence_map([22.0, 23.0], [3.0, 5.0], solver=solver, csv_path=p, other_branches=False)
    assert again.solved == 0 and again.skipped == 4
    before = p.read_text()
    with pytest.raises(ValueError, match="material"):       # another material: refuse, do not mix
        env.existence_map([22.0, 23.0], [3.0, 5.0], restitution=0.7, solver=solver, csv_path=p,
                          other_branches=False)
    with pytest.raises(ValueError, match="off this grid"):  # another grid: refuse, do not drop rows
        env.existence_map([22.0], [3.0], solver=solver, csv_path=p, other_branches=False)
    assert p.read_text() == before


@pytest.mark.slow
def test_a_hung_worker_is_killed_and_replaced():
    runner = env.IsolatedRunner(workers=1, soft_s=1.0, hard_s=3.0, warm_radius=0.0)
    hung = dict(case("hung", 22, 5), _sleep_s=600)
    rows = runner.run([{k: v for k, v in c.items() if k != "expect"} for c in (hung, case("after", 22, 5))])
    by = {r["id"]: r for r in rows}
    assert by["hung"]["outcome"] == "hard_timeout" and 3.0 <= by["hung"]["elapsed_s"] < 10.0
    assert "killed" in by["hung"]["message"]
    assert by["after"]["outcome"] == "converged" and by["after"]["worker"] != by["hung"]["worker"]


def test_dense_core_bound_is_where_eq26_reaches_the_switch():
    from kinetic_bvp.physics import model as mdl
    from kinetic_bvp.physics import rheology as rh
    opts = ind.smoothed_options()
    for e, c in ((0.6, 0.5), (0.95, 1.0), (0.3, 0.2), (0.8, 0.6)):
        th = env.dense_core_max_inclination_deg(e, c, opts)
        nu = rh.solid_fraction_core(e, c, math.tan(math.radians(th)), nu_singular=opts.nu_singular,
                                    coefficient=opts.torquato_coefficient)
        assert abs(nu - opts.nu_switch) < 1e-12
    # more elastic grains or longer chains dissipate less: a dense core balances only gentler slopes
    assert env.dense_core_max_inclination_deg(0.95, 1.0) < env.dense_core_max_inclination_deg(0.6, 0.5) \
        < env.dense_core_max_inclination_deg(0.3, 0.2)
    assert abs(env.dense_core_max_inclination_deg(0.6, 0.5) - 31.76) < 0.01


def test_failure_reason_says_what_is_expected(results):
    paper35 = results["corner_35_1"]
    assert paper35["dense_core_possible"] is False and "no dense steady flow is expected" in paper35["reason"]
    ex = env.expectation(inc.theta_vector(22.0, 5.0, 0.95, 0.5, math.pi / 3))
    assert not ex["dense_core_possible"] and ex["nu_core"] < 0.49
    assert env.expectation(inc.theta_vector(22.0, 5.0, 0.6, 0.5, math.pi / 3))["dense_core_possible"]


@pytest.mark.slow
def test_run_summary_and_command_line_carry_the_diagnosis(tmp_path):
    import json
    from kinetic_bvp.studies import runner
    lines = []
    failed = 0
    for incl in (22, 35):
        cfg = tmp_path / f"c{incl}.yaml"
        cfg.write_text(f"scene: incline\nname: t{incl}\ninclination_deg: {incl}\nholdup: 5\nrestitution: 0.6\n"
                       "chain_constant: 0.5\nbumpiness: pi/3\nnumerics:\n  time_limit_s: 5\n")
        failed += runner.run_file(cfg, tmp_path / "out", echo=lines.append)
    assert failed == 1
    sums = [json.loads(p.read_text()) for p in sorted((tmp_path / "out").rglob("summary.json"))]
    by = {s["case"]["inclination_deg"]: s for s in sums}
    assert by[22]["diagnosis"]["label"] == "dense" and by[22]["converged"]
    d35 = by[35]["diagnosis"]
    assert not by[35]["converged"] and d35["label"] in env.FAILURE_LABELS
    assert "no dense core can balance the slope" in d35["reason"]
    assert any("why:" in ln and "31.8 deg" in ln for ln in lines)


def test_shooting_stops_at_the_deadline():
    import time
    from kinetic_bvp.scenes.incline import starts as gs
    from kinetic_bvp.physics import model as mdl
    th = inc.theta_vector(25.0, 8.7, 0.48, 0.79, 0.29)
    with pytest.raises(gs.ShootingTimeout):
        gs.find_top_fraction(th, ind.smoothed_options(), n_steps=2100, deadline=time.perf_counter() - 1.0)
