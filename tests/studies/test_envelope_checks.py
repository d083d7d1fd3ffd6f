"""Fast checks of kinetic_bvp.studies.envelope on hand-built inputs (issue 17, item 6: mutation score).

What is asserted comes from the module's docstrings, docs/envelope.md and the paper's
eq. (26) as coded in kinetic_bvp.physics.rheology, never from the module's own output:

* ``classify``: the label precedence and thresholds of the docstring (L/d >= H/d;
  max nu within ``near_jamming_tol`` = 1e-3 of 0.60; less than half of the depth above the
  0.49 switch; nu(0) below the switch), the failure labels and the edge named in a reason;
* ``expectation``: eq. (26) at S/p = tan(theta) and the bound where it reaches the switch;
* the existence map's walk (cold start nearest the seed, flood fill by continuation without
  cold fallback, each pair once, cold starts where no neighbour converged, resume), with a
  fake solver that records what it is asked;
* ``shooting_roots`` on a fake residual, ``case_vector`` / ``order_cases``, ``result_row``;
* the worker loop and ``IsolatedRunner`` with a fake solver (the runner's workers are forked
  here so that they see the fake; the real runner spawns, which is checked too).

One real solve (fig1_25deg at hold-up 10, ~1 s) backs the save / load / resume checks.
"""
import copy
import math
import multiprocessing as mp
import os
import types

import numpy as np
import pytest

import kinetic_bvp
from kinetic_bvp.studies import envelope as env
from kinetic_bvp.scenes.incline import problem as inc
from kinetic_bvp.physics import model as mdl
from kinetic_bvp.physics import rheology as rh
from kinetic_bvp.scenes.incline import solver as solver_mod
from kinetic_bvp.scenes.incline.solution import Checks, Solution

OPTS = mdl.ModelOptions()
PAPER = dict(restitution=0.60, chain_constant=0.50, bumpiness=math.pi / 3)


def theta(incl, hold, e=0.6, c=0.5, psi=math.pi / 3):
    return inc.theta_vector(incl, hold, e, c, psi)


def fake_converged(nu, T=None, L=None, u=None, y=None, H=None, holdup=2.0, th=None, solver=None):
    """A Solution-like converged object with the node profiles given (what classify reads)."""
    nu = np.asarray(nu, float)
    n = nu.size
    if y is None:
        H = 2.0 if H is None else H
        y = np.linspace(0.0, H, n)
    y = np.asarray(y, float)
    H = float(y[-1]) if H is None else H
    s = types.SimpleNamespace()
    s.converged, s.outcome, s.message, s.wall_time_s = True, "converged", "", 0.1
    s.fun = object()
    s.H, s.U = H, 1.0
    s.theta = theta(22.0, holdup) if th is None else th
    s.holdup = float(s.theta[1])
    s.solver = solver or types.SimpleNamespace(options=OPTS)
    s.checks = Checks(nlp_residual=1e-12, boundary_residual=1e-12, defect=1e-5, shear_balance=1e-9,
                      pressure_balance=1e-9, holdup_balance=1e-9, reintegration=1e-7)
    s.profiles = {"y_over_d": y, "nu": nu,
                  "T": np.linspace(0.2, 0.05, n) if T is None else np.asarray(T, float),
                  "L_over_d": np.full(n, 1.2) if L is None else np.asarray(L, float),
                  "u": np.linspace(0.5, 2.0, n) if u is None else np.asarray(u, float)}
    return s


def failure(outcome, message, th=None, solver=None):
    return Solution.failure(theta(28.5, 10.0) if th is None else th,
                            solver or types.SimpleNamespace(options=OPTS), outcome, message, 0.5)


# ---------------------------------------------------------------------------
# classify: converged solutions (thresholds of the module docstring / docs/envelope.md "Labels")
# ---------------------------------------------------------------------------
def test_converged_labels_follow_the_documented_thresholds():
    dense = fake_converged([0.58] * 11)
    d = env.classify(dense)
    assert d.label == "dense" and d.flags == ("dense",) and d.converged and d.outcome == "converged"
    # nu(0) below the 0.49 switch under a dense core
    assert env.classify(fake_converged([0.45] + [0.58] * 10)).label == "collisional_base"
    assert env.classify(fake_converged([0.49] + [0.58] * 10)).label == "dense"      # at the switch: dense
    # less than half of the depth above the switch: dilute (even with a collisional base)
    d = env.classify(fake_converged([0.3] * 6 + [0.55] * 5))
    assert d.label == "dilute" and "collisional_base" not in d.flags
    # exactly half of the depth above the switch is not "less than half"
    assert env.classify(fake_converged([0.55, 0.55, 0.3], y=[0.0, 1.0, 2.0])).label == "dense"
    assert env.classify(fake_converged([0.55, 0.30, 0.3], y=[0.0, 1.0, 2.0])).label == "dilute"


def test_near_jamming_is_within_1e_3_of_the_singularity():
    # docs/envelope.md: near_jamming = max nu within 1e-3 of 0.60 (the default near_jamming_tol)
    inside = fake_converged([0.58] * 5 + [0.60 - 0.95e-3] + [0.58] * 5)
    outside = fake_converged([0.58] * 5 + [0.60 - 1.05e-3] + [0.58] * 5)
    assert env.classify(inside).label == "near_jamming"
    assert env.classify(outside).label == "dense"
    assert env.classify(outside, near_jamming_tol=2e-3).label == "near_jamming"
    assert env.classify(inside, near_jamming_tol=0.5e-3).label == "dense"


def test_chain_reaching_the_depth_takes_precedence_and_all_flags_are_kept():
    H = 1.7
    nu = [0.5995] * 11
    d = env.classify(fake_converged(nu, L=np.full(11, H), H=H))          # L/d >= H/d (equal counts)
    assert d.label == "chain_reaches_depth" and set(d.flags) == {"chain_reaches_depth", "near_jamming"}
    assert env.classify(fake_converged(nu, L=np.full(11, 0.99 * H), H=H)).label == "near_jamming"
    d = env.classify(fake_converged([0.3] * 11, L=np.full(11, 5.0), H=H))
    assert d.label == "chain_reaches_depth" and "dilute" in d.flags


def test_profile_metrics_are_the_documented_features():
    y = np.array([0.0, 1.0, 4.0])
    s = fake_converged([0.45, 0.55, 0.52], T=[0.1, 0.3, 0.2], L=[1.0, 2.5, 1.5], u=[0.7, 1.0, 1.2],
                       y=y, holdup=2.0, th=theta(22.0, 2.0))
    m = env.profile_metrics(s)
    assert m["nu_max"] == 0.55 and m["nu_min"] == 0.45 and m["nu_base"] == 0.45 and m["nu_top"] == 0.52
    assert m["T_base"] == 0.1 and m["T_top"] == 0.2 and m["T_max"] == 0.3
    assert m["y_T_max"] == pytest.approx(1.0 / 4.0)            # height of max T over the depth
    assert m["L_max"] == 2.5 and m["slip"] == 0.7 and m["holdup"] == 2.0
    assert m["dense_fraction"] == pytest.approx(3.0 / 4.0)     # the part of the depth above 0.49
    assert m["expansion"] == pytest.approx(4.0 / 2.0)          # H / hold-up
    # a failure: no number but the hold-up asked for; one without parameters: nothing at all
    f = env.profile_metrics(failure("solver_failed", "x"))
    assert f["holdup"] == 10.0 and all(math.isnan(v) for k, v in f.items() if k != "holdup")
    assert all(math.isnan(v) for v in env.profile_metrics(Solution()).values())


def test_a_converged_result_with_non_finite_values_is_invalid():
    s = fake_converged([0.58] * 11)
    s.U = math.nan
    d = env.classify(s)
    assert d.label == "invalid" and d.outcome == "invalid" and not d.converged and d.flags == ("invalid",)
    assert d.metrics["holdup"] == 2.0 and math.isnan(d.metrics["H"]) and math.isnan(d.metrics["nu_max"])
    s = fake_converged([0.58] * 11)
    s.profiles["T"][3] = np.inf
    assert env.classify(s).label == "invalid"


# ---------------------------------------------------------------------------
# classify: failures
# ---------------------------------------------------------------------------
def test_failure_labels_by_outcome():
    assert env.classify(failure("continuation_failed", "step too small at path parameter 0.3")).label == "fold"
    assert env.classify(failure("continuation_failed", "ended at a fold")).label == "fold"
    assert env.classify(failure("continuation_failed", "Newton diverged")).label == "continuation_failed"
    for outcome in ("no_start", "time_limit", "hard_timeout", "solver_failed", "not_verified", "solver_error"):
        d = env.classify(failure(outcome, "something"))
        assert d.label == outcome and d.outcome == outcome and d.flags == (outcome,) and not d.converged
    assert env.classify(failure("", "")).label == "not_run"
    d = env.classify(failure("solver_failed", "IPOPT: Infeasible_Problem_Detected"))
    assert d.reason.startswith("numerical: IPOPT: Infeasible_Problem_Detected")
    assert env.classify(failure("solver_error", "")).reason.startswith("numerical: solver_error")
    assert env.classify(failure("hard_timeout", "")).reason.startswith("the worker exceeded the hard time limit")
    # a failure shows no number of its iterate, only the hold-up asked for
    m = env.classify(failure("solver_failed", "x")).metrics
    assert m["holdup"] == 10.0 and math.isnan(m["H"]) and math.isnan(m["fold_inclination_deg"])


def test_no_start_reason_says_what_was_tried():
    def reason(msg):
        return env.classify(failure("no_start", msg, th=theta(22.0, 5.0))).reason
    assert "stopped at a fold" in reason("continuation: step too small")
    assert "shooting from the free surface found no solution" in reason("No shooting root in the grid")
    assert "dense-core guess did not converge" in reason("Newton did not converge")
    r = reason("nothing useful")
    assert "(no start could be built)" in r and "()" not in r


def test_failure_reason_ends_with_the_expectation_of_eq26():
    d = env.classify(failure("time_limit", "time limit of 1 s reached", th=theta(35.0, 5.0)))
    ex = env.expectation(theta(35.0, 5.0))
    assert d.reason.endswith("Expected: " + ex["text"] + ".")
    assert d.metrics["dense_core_possible"] is False and d.metrics["nu_core"] == ex["nu_core"]
    s = Solution()                                   # no parameters: no expectation, still a reason
    s.outcome, s.message = "solver_error", "boom"
    d = env.classify(s)
    assert d.label == "solver_error" and "Expected" not in d.reason and "nu_core" not in d.metrics


def test_fold_estimate_is_linear_in_inclination_and_geometric_in_holdup():
    # docstring of fold_estimate: the path parameter reached, inclination linear, hold-up geometric
    near = fake_converged([0.58] * 11, th=theta(28.0, 1.0))
    beyond = failure("continuation_failed", "step too small at path parameter 0.5", th=theta(28.5, 4.0))
    f = env.fold_estimate(beyond, near)
    assert f[0] == pytest.approx(28.25) and f[1] == pytest.approx(2.0) and f[2] == 0.5
    assert f[3] == pytest.approx(28.0) and f[4] == pytest.approx(1.0)
    d = env.classify(beyond, neighbour=near)
    assert d.metrics["fold_inclination_deg"] == pytest.approx(28.25) and d.metrics["fold_holdup"] == pytest.approx(2.0)
    assert "at about 28.25 deg, hold-up 2" in d.reason
    assert env.fold_estimate(beyond, None) is None
    assert env.fold_estimate(failure("continuation_failed", "step too small"), near) is None


def _fold_reason(neighbour, incl, hold, outcome="continuation_failed", msg="step too small at path parameter 0.2"):
    return env.classify(failure(outcome, msg, th=theta(incl, hold)), neighbour=neighbour).reason


def test_fold_reason_names_the_edge_the_neighbour_approached():
    dense = fake_converged([0.50] + [0.57] * 10, L=np.full(11, 1.05), th=theta(28.0, 2.0), holdup=2.0)
    # steeper (any positive step) or thinner at the same slope: a dense flow loosens toward the fold
    assert "loosens toward the fold" in _fold_reason(dense, 28.5, 2.0)
    assert "loosens toward the fold" in _fold_reason(dense, 28.0, 1.5)
    r = _fold_reason(dense, 28.5, 2.0)
    assert "its base at the 0.49 switch" in r and "enhancement of the dissipation is nearly lost" in r
    # gentler, or thicker at the same slope: the flow does not loosen; nothing stands out here
    for incl, hold in ((27.5, 2.0), (27.5, 1.5), (28.0, 3.0)):
        r = _fold_reason(dense, incl, hold)
        assert "loosens" not in r and r.startswith("the branch of steady solutions followed from the converged "
                                                   "neighbour ends (a fold)")
    # toward arrest (gentler) next to the singularity, or with chains close to the depth
    jam = fake_converged([0.5999] * 11, th=theta(18.0, 2.0))
    assert "approaches arrest" in _fold_reason(jam, 17.5, 2.0)
    assert "approaches arrest" not in _fold_reason(jam, 18.5, 2.0)
    chains = fake_converged([0.58] * 11, L=np.full(11, 1.7), H=2.0, th=theta(18.0, 1.0))
    assert "force chains approach the flow depth" in _fold_reason(chains, 17.5, 1.0)
    # a dilute, expanded flow (H/hold-up > 5): it accelerates with the slope only if steeper
    dil = fake_converged([0.1] * 11, H=20.0, th=theta(28.0, 2.0), holdup=2.0)
    assert "accelerates" in _fold_reason(dil, 28.5, 2.0)
    r = _fold_reason(dil, 27.5, 2.0)
    assert "accelerates" not in r and "dilute branch folds back" in r
    # the edge is named only for a failure on the path from a converged neighbour
    assert "loosens" in _fold_reason(dense, 28.5, 2.0, "time_limit", "time limit from the converged neighbour")
    assert "loosens" not in _fold_reason(dense, 28.5, 2.0, "time_limit", "time limit of 8 s reached")
    unconv = failure("solver_failed", "x", th=theta(28.0, 2.0))
    assert "loosens" not in _fold_reason(unconv, 28.5, 2.0)


# ---------------------------------------------------------------------------
# expectation: eq. (26) at S/p = tan(theta) (kinetic_bvp.physics.rheology)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("incl,e,c", [(22.0, 0.6, 0.5), (35.0, 0.6, 0.5), (12.0, 0.6, 0.5), (22.0, 0.95, 0.5)])
def test_expectation_is_eq26_at_the_slope(incl, e, c):
    ex = env.expectation(theta(incl, 5.0, e, c))
    nu = rh.solid_fraction_core(e, c, math.tan(math.radians(incl)), nu_singular=0.60, coefficient=0.63)
    assert ex["nu_core"] == pytest.approx(nu, rel=1e-12)
    # the dense core is possible up to the slope at which eq. (26) gives the 0.49 switch
    assert ex["dense_core_possible"] == (nu >= 0.49)
    assert ex["dense_core_max_inclination_deg"] == pytest.approx(env.dense_core_max_inclination_deg(e, c))
    if nu < 0.49:
        assert ex["text"].startswith("no dense steady flow is expected here")
        # docstring: for the paper's material the homogeneous bound is 34.8 deg
        assert ("homogeneous_max_inclination_deg" in ex) and (e != 0.6 or
                                                              abs(ex["homogeneous_max_inclination_deg"] - 34.8) < 0.05)
    elif 0.60 - nu < 1e-3:
        assert "close to arrest" in ex["text"] and "homogeneous_max_inclination_deg" not in ex
    else:
        assert ex["text"].startswith("a dense core is possible here") and "homogeneous_max_inclination_deg" not in ex


def test_dense_core_bound_for_the_documented_materials():
    # docs/envelope.md: 31.8 deg (e 0.60, c 0.50), 34.7 (0.30, 0.50), 24.5 (0.95, 0.20), 14.9 (0.95, 1.0)
    for (e, c), deg in {(0.6, 0.5): 31.8, (0.3, 0.5): 34.7, (0.95, 0.2): 24.5, (0.95, 1.0): 14.9}.items():
        assert abs(env.dense_core_max_inclination_deg(e, c) - deg) < 0.06
        assert env.expectation(theta(deg - 0.1, 5.0, e, c))["dense_core_possible"]
        assert not env.expectation(theta(deg + 0.1, 5.0, e, c))["dense_core_possible"]


def test_case_expectation_fields_and_out_of_range_cases():
    c = dict(id="a", inclination_deg=35.0, holdup=5.0, **PAPER)
    ex = env.expectation(theta(35.0, 5.0))
    assert env.case_expectation(c) == {"nu_core": ex["nu_core"], "dense_core_max_deg":
                                       ex["dense_core_max_inclination_deg"], "dense_core_possible": False,
                                       "expected": ex["text"]}
    bad = env.case_expectation({k: v for k, v in c.items() if k != "restitution"})
    assert math.isnan(bad["nu_core"]) and bad["dense_core_possible"] is None
    assert bad["expected"].startswith("no expectation (KeyError")


# ---------------------------------------------------------------------------
# shooting_roots on a fake residual (module docstring: sign changes between live trajectories)
# ---------------------------------------------------------------------------
def test_shooting_roots_are_sign_changes_between_live_trajectories(monkeypatch):
    seen = []

    def fake_shoot(nu_top, th, opts, n_steps, keep_path=False):
        g = np.atleast_1d(np.asarray(nu_top, float))
        seen.append(g)
        r = (g - 1e-3) * (g - 0.3) * (g - 0.45)
        r[(g > 0.1) & (g < 0.2)] = np.nan           # dead trajectories
        r[(g > 0.1) & (g < 0.15)] *= -1             # a sign flip hidden among dead ones: no root
        return r, None, None, None
    monkeypatch.setattr(env.gs, "shoot_from_top", fake_shoot)
    roots = env.shooting_roots(theta(28.0, 3.0), OPTS, n_log=40, n_lin=100)
    assert len(roots) == 3
    assert roots[0] == pytest.approx(1e-3, rel=1e-3)
    assert roots[1] == pytest.approx(0.3, abs=1e-4) and roots[2] == pytest.approx(0.45, abs=1e-4)
    grid = seen[0]
    # docstring: from nu_top_min, logarithmic up to 0.005, linear above (to just below nu_singular)
    assert grid[0] == pytest.approx(1e-6) and grid[-1] == pytest.approx(0.595)
    low = grid[grid <= 0.005]
    assert np.allclose(np.diff(np.log(low)), np.log(0.005 / 1e-6) / 39)
    monkeypatch.setattr(env.gs, "shoot_from_top",
                        lambda g, *a, **k: (np.full(np.size(g), np.nan), None, None, None))
    assert env.shooting_roots(theta(28.0, 3.0), OPTS, n_log=10, n_lin=10) == []


# ---------------------------------------------------------------------------
# MapResult, CSV cells
# ---------------------------------------------------------------------------
def test_map_result_main_and_other_branches():
    rows = {(0, 0, 0): "a", (0, 0, 2): "c", (0, 0, 1): "b", (1, 0, 1): "x", (0, 1, 1): "y"}
    res = env.MapResult(rows, [22.0, 23.0], [3.0, 5.0])
    assert res.main(0, 0) == "a" and res.main(1, 0) is None
    assert res.others(0, 0) == ["b", "c"] and res.others(1, 0) == ["x"] and res.others(1, 1) == []


def test_format_cell():
    assert env.format_cell(1.0 / 3.0) == "0.3333333333" and env.format_cell(2.5, digits=2) == "2.5"
    assert env.format_cell(math.nan) == "" and env.format_cell(math.inf) == "" and env.format_cell(None) == ""
    assert env.format_cell(3) == "3" and env.format_cell("dense") == "dense"


# ---------------------------------------------------------------------------
# The existence map's walk, with a fake solver
# ---------------------------------------------------------------------------
class MapSolver:
    """Records every solve; converges where ``ok(inclination, hold-up, warm)`` says so."""

    def __init__(self, ok=lambda incl, hold, warm: True, real=None):
        self.ok, self.calls, self.real = ok, [], real
        self.options = real.solver.options if real is not None else OPTS
        self.numerics = real.solver.numerics if real is not None else None

    def solve(self, th, warm=None, cold_fallback=True):
        incl, hold = round(math.degrees(th[0]), 9), float(th[1])
        self.calls.append(dict(incl=incl, hold=hold, warm=warm, cold_fallback=cold_fallback, theta=np.array(th)))
        res = self.ok(incl, hold, warm)
        if isinstance(res, Exception):
            raise res
        if not res:
            return Solution.failure(th, self, "continuation_failed" if warm is not None else "no_start",
                                    "step too small at path parameter 0.250", 0.01)
        if self.real is not None:
            s = copy.copy(self.real)
            s.theta, s.solver = np.array(th, float), self
            return s
        return fake_converged([0.58] * 11, H=1.7 * hold, th=np.array(th, float), solver=self)


def _at(th):
    return round(math.degrees(th[0]), 9), float(th[1])


def test_map_cold_start_nearest_the_seed_then_flood_fill_outward():
    incl, hold = [21.0, 22.0, 23.0], [1.0, 4.9, 5.6]
    sv = MapSolver()
    res = env.existence_map(incl, hold, solver=sv, other_branches=False)
    first, rest = sv.calls[0], sv.calls[1:]
    # the cold start is at the grid point nearest the default seed (22 deg, hold-up 5)
    assert first["warm"] is None and (first["incl"], first["hold"]) == (22.0, 4.9)
    # the paper's material by default (docs/envelope.md: e = 0.60, c = 0.50, psi = pi/3)
    for c in sv.calls:
        assert list(c["theta"][2:5]) == pytest.approx([0.6, 0.5, math.pi / 3])
    # every other point by continuation from a converged 4-neighbour, no cold fallback
    pos = {(a, b): (i, j) for i, a in enumerate(incl) for j, b in enumerate(hold)}
    for c in rest:
        assert c["warm"] is not None and c["cold_fallback"] is False and c["warm"].converged
        (i, j), (a, b) = pos[(c["incl"], c["hold"])], pos[_at(c["warm"].theta)]
        assert abs(i - a) + abs(j - b) == 1
    # outward from the seed: grid distances of the points solved never decrease
    dist = [abs(pos[(c["incl"], c["hold"])][0] - 1) + abs(pos[(c["incl"], c["hold"])][1] - 1) for c in sv.calls]
    assert dist == sorted(dist)
    assert len(sv.calls) == 9 == res.solved and res.skipped == 0
    assert {(c["incl"], c["hold"]) for c in sv.calls} == set(pos)
    assert all(r["outcome"] == "converged" and r["label"] == "dense" and r["branch"] == 0 for r in res.rows.values())
    assert res.main(1, 1)["via"] == "cold start" and res.main(0, 1)["via"] == "warm from 22@4.9"


def test_map_seed_and_material_are_honoured():
    sv = MapSolver()
    env.existence_map([20.0, 25.0], [1.0, 4.0], restitution=0.3, chain_constant=0.2, bumpiness=math.pi / 2,
                      solver=sv, seed=(24.0, 1.2), other_branches=False)
    assert sv.calls[0]["warm"] is None and (sv.calls[0]["incl"], sv.calls[0]["hold"]) == (25.0, 1.0)
    assert all(list(c["theta"][2:5]) == pytest.approx([0.3, 0.2, math.pi / 2]) for c in sv.calls)


def test_map_failures_each_pair_once_and_cold_starts_where_no_neighbour_converged():
    # 23 deg never converges: 24 deg is reached only by a cold start, and 23 deg is then tried
    # once more from 24 deg (a new pair); 25 deg beyond is reached from 24 deg
    sv = MapSolver(ok=lambda incl, hold, warm: incl != 23.0)
    res = env.existence_map([22.0, 23.0, 24.0, 25.0], [5.0], solver=sv, other_branches=False)
    seq = [(c["incl"], None if c["warm"] is None else _at(c["warm"].theta)[0]) for c in sv.calls]
    assert seq[:2] == [(22.0, None), (23.0, 22.0)]
    assert (24.0, None) in seq and (23.0, 24.0) in seq and (25.0, 24.0) in seq
    assert len(seq) == len(set(seq)) == 5 and res.solved == 5
    r23 = res.main(1, 0)
    assert r23["outcome"] == "continuation_failed" and r23["label"] == "fold"
    assert r23["tried"] == "22@5;24@5"
    # fold estimate from the path parameter 0.25 of a 1-deg step (last tried: from 24 deg)
    assert r23["fold_inclination_deg"] == pytest.approx(23.75)
    assert res.main(2, 0)["via"] == "cold start (no converged neighbour)"
    assert res.main(3, 0)["outcome"] == "converged"


def test_map_a_crashing_solve_is_recorded_and_the_walk_goes_on():
    def ok(incl, hold, warm):
        return RuntimeError("boom") if incl == 23.0 else True
    sv = MapSolver(ok=ok)
    res = env.existence_map([22.0, 23.0], [5.0, 6.0], solver=sv, other_branches=False)
    r = res.main(1, 0)
    assert r["outcome"] == "solver_error" and r["label"] == "solver_error" and "boom" in r["reason"]
    assert res.main(0, 1)["outcome"] == "converged" and res.main(1, 1)["outcome"] == "solver_error"


def test_map_other_branches_by_shooting_keep_only_distinct_depths(monkeypatch):
    sv = MapSolver()
    H0 = 1.7 * 3.0                                              # the fake's branch-0 depth at hold-up 3

    def fake_roots(th, options):
        assert float(th[1]) <= 6.0                               # shot only at thin hold-ups
        return [0.16, 1e-3, 2e-3, 5e-3]

    def fake_shot(solver, th, nu_top):
        if nu_top == 5e-3:
            raise RuntimeError("bad root")
        H = {0.16: H0 * (1 + 1e-4), 1e-3: 40.0, 2e-3: 40.0 * (1 - 1e-4)}[nu_top]
        return fake_converged([0.1] * 11, H=H, th=np.array(th, float), solver=sv)
    monkeypatch.setattr(env, "shooting_roots", fake_roots)
    monkeypatch.setattr(env, "solve_from_shot", fake_shot)
    res = env.existence_map([22.0], [3.0, 10.0], solver=sv)
    others = res.others(0, 0)
    assert len(others) == 1 and others[0]["branch"] == 1 and others[0]["label"] == "dilute"
    assert others[0]["via"] == "shooting, nu_top = 0.001" and others[0]["H_over_d"] == 40.0
    assert res.others(0, 1) == []


def test_map_keeps_at_most_two_other_branches_by_default(monkeypatch):
    # docs/envelope.md: "other steady solutions at the same point (branches 1, 2)"
    sv = MapSolver()
    monkeypatch.setattr(env, "shooting_roots", lambda th, options: [1e-4, 1e-3, 1e-2, 0.1])
    monkeypatch.setattr(env, "solve_from_shot", lambda solver, th, nu_top: fake_converged(
        [0.1] * 11, H=100.0 * (1 + nu_top), th=np.array(th, float), solver=sv))
    res = env.existence_map([22.0], [3.0], solver=sv)
    assert [r["branch"] for r in res.others(0, 0)] == [1, 2]


# ---------------------------------------------------------------------------
# One real solution: save / load, and the map's resume
# ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def real():
    sol = kinetic_bvp.solve_case("configs/fig1_25deg.yaml", holdup=10)
    assert sol.converged, sol.message
    return sol


def test_saved_solution_loads_back_as_a_converged_warm_start(tmp_path, real):
    p = tmp_path / "s.npz"
    env.save_solution(p, real)
    s = env.load_solution(p, real.solver)
    assert s.converged is True and s.outcome == "converged"
    assert np.array_equal(s.theta, real.theta) and s.H == real.H
    assert np.allclose(s.profiles["nu"], real.profiles["nu"])
    assert env.load_solution(tmp_path / "missing.npz", real.solver) is None
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    assert env.load_solution(tmp_path / "bad.npz", real.solver) is None


def test_map_resume_reads_rows_and_solutions_back(tmp_path, real):
    p = tmp_path / "map.csv"
    sv = MapSolver(real=real)
    res = env.existence_map([22.0], [4.9, 5.6], solver=sv, csv_path=p, other_branches=False)
    assert len(sv.calls) == 2 == res.solved and len(env.read_map_csv(p)) == 2
    assert sorted(x.name for x in (tmp_path / "map_solutions").iterdir()) == ["0_0_0.npz", "0_1_0.npz"]
    # same grid: nothing to do
    sv2 = MapSolver(real=real)
    again = env.existence_map([22.0], [4.9, 5.6], solver=sv2, csv_path=p, other_branches=False)
    assert sv2.calls == [] and again.solved == 0 and again.skipped == 2
    assert again.main(0, 1)["outcome"] == "converged"
    # a wider grid: only the new points are solved, continued from the solutions read back
    sv3 = MapSolver(real=real)
    wide = env.existence_map([22.0, 23.0], [4.9, 5.6], solver=sv3, csv_path=p, other_branches=False)
    assert sorted((c["incl"], c["hold"]) for c in sv3.calls) == [(23.0, 4.9), (23.0, 5.6)]
    last = sv3.calls[-1]
    assert (last["incl"], last["hold"]) == (23.0, 5.6)
    assert _at(last["warm"].theta) == (22.0, 5.6) and last["warm"].converged      # inclination first
    assert wide.solved == 2 and wide.skipped == 2 and len(env.read_map_csv(p)) == 4
    # a fresh start solves everything again
    sv4 = MapSolver(real=real)
    env.existence_map([22.0], [4.9, 5.6], solver=sv4, csv_path=p, other_branches=False, resume=False)
    assert len(sv4.calls) == 2


def test_map_resume_does_not_try_a_pair_again(tmp_path, real, monkeypatch):
    # each (point, neighbour) pair is tried once, also across a rerun (the walk's state is on disk)
    p = tmp_path / "map.csv"

    def ok(incl, hold, warm):
        return incl != 23.0 or warm is None       # 23 deg fails by continuation
    env.existence_map([22.0, 23.0], [5.0], solver=MapSolver(ok, real=real), csv_path=p, other_branches=False)
    sv = MapSolver(ok, real=real)
    res = env.existence_map([22.0, 23.0], [5.0], solver=sv, csv_path=p, other_branches=False)
    assert sv.calls == [] and res.main(1, 0)["label"] == "fold"
    # branch 1: found by shooting at 22 deg, its continuation to 23 deg fails (not a row, but state)
    q = tmp_path / "map2.csv"
    monkeypatch.setattr(env, "shooting_roots", lambda th, options: [1e-3] if th[0] < math.radians(22.5) else [])

    def shot(solver, th, nu_top):
        s = copy.copy(real)
        s.theta, s.solver, s.H = np.array(th, float), solver, 2 * real.H
        return s
    monkeypatch.setattr(env, "solve_from_shot", shot)
    sv = MapSolver(ok, real=real)
    res = env.existence_map([22.0, 23.0], [5.0], solver=sv, csv_path=q)
    assert len(res.others(0, 0)) == 1 and res.others(1, 0) == []
    assert [(c["incl"], c["warm"] is not None) for c in sv.calls] == [(22.0, False), (23.0, True), (23.0, True)]
    sv = MapSolver(ok, real=real)
    env.existence_map([22.0, 23.0], [5.0], solver=sv, csv_path=q)
    assert sv.calls == []


# ---------------------------------------------------------------------------
# Cases: normalised coordinates, tour, result rows
# ---------------------------------------------------------------------------
def test_case_vector_maps_the_stress_run_ranges_to_the_unit_cube():
    # scripts/stress_run.py: inclination 18-35 deg, hold-up 1-100, restitution 0.30-0.95,
    # chain_constant 0.2-1.0, bumpiness pi/12-pi/2
    lo = dict(inclination_deg=18.0, holdup=1.0, restitution=0.30, chain_constant=0.2, bumpiness=math.pi / 12)
    hi = dict(inclination_deg=35.0, holdup=100.0, restitution=0.95, chain_constant=1.0, bumpiness=math.pi / 2)
    assert np.allclose(env.case_vector(lo), 0.0, atol=1e-12) and np.allclose(env.case_vector(hi), 1.0)


def test_order_cases_is_a_nearest_neighbour_tour_from_the_paper_case():
    def c(i, incl, hold):
        return dict(id=i, inclination_deg=incl, holdup=hold, **PAPER)
    cases = [c("far", 35.0, 100.0), c("mid", 28.0, 20.0), c("next", 23.0, 5.0), c("near", 22.0, 5.5)]
    assert [x["id"] for x in env.order_cases(cases)] == ["near", "next", "mid", "far"]
    start = c("s", 35.0, 90.0)
    assert [x["id"] for x in env.order_cases(cases, start=start)] == ["far", "mid", "next", "near"]
    assert env.order_cases([]) == []


def test_result_row_carries_case_expectation_diagnosis_and_checks():
    case = dict(id="k1", inclination_deg=22.0, holdup=2.0, extra="no", **PAPER)
    s = fake_converged([0.58] * 11, th=theta(22.0, 2.0))
    s.message = "converged\non 50 intervals"
    d = env.classify(s)
    row = env.result_row(case, s, d, "cold", 1.5)
    assert {k: row[k] for k in ("id",) + env.CASE_KEYS} == {k: case[k] for k in ("id",) + env.CASE_KEYS}
    assert "extra" not in row
    assert row["nu_core"] == env.case_expectation(case)["nu_core"] and row["dense_core_possible"] is True
    assert row["converged"] is True and row["label"] == "dense" and row["outcome"] == "converged"
    assert row["H_over_d"] == s.H and row["nu_max"] == 0.58 and row["start"] == "cold" and row["wall_time_s"] == 1.5
    assert row["message"] == "converged on 50 intervals" and row["reason"] == d.reason
    assert row["check_values"] == s.checks.as_dict()
    assert "nlp 1.0e-12" in row["checks"] and "rk4 1.0e-07" in row["checks"]
    # a converged solve the diagnosis rejects is not reported converged, and shows no checks
    s.profiles["nu"][2] = np.nan
    bad = env.result_row(case, s, env.classify(s), "cold", 1.0)
    assert bad["converged"] is False and bad["label"] == "invalid" and bad["checks"] == ""


# ---------------------------------------------------------------------------
# The worker loop and the isolated runner, with a fake solver
# ---------------------------------------------------------------------------
class WorkerSolver:
    """Stands for InclineSolver(options, numerics) in the worker: converges below 30 deg,
    raises at exactly 33 deg."""

    def __init__(self, options=None, numerics=None):
        self.options, self.numerics, self.calls = options, numerics, []

    def solve(self, th, warm=None, cold_fallback=True):
        self.calls.append((_at(th), warm, cold_fallback))
        incl = math.degrees(th[0])
        if abs(incl - 33.0) < 1e-9:
            raise RuntimeError("boom")
        if incl >= 30.0:
            return Solution.failure(th, self, "no_start", "no shooting root", 0.01)
        s = fake_converged([0.58] * 11, th=np.array(th, float), solver=self)
        if abs(incl - 29.0) < 1e-9:
            s.profiles["nu"][4] = np.nan           # "converged" with a NaN: invalid
        return s


def _case(cid, incl, hold, **material):
    return dict(id=cid, inclination_deg=float(incl), holdup=float(hold), **dict(PAPER, **material))


def _serve(worker, cases):
    """The rows the pool's worker process would send back: the worker's handler on each case in turn."""
    return [worker(c) for c in cases]


def test_worker_warm_starts_from_the_nearest_converged_case(monkeypatch):
    made = []

    def make(*a, **k):
        made.append(WorkerSolver(*a, **k))
        return made[-1]
    monkeypatch.setattr(solver_mod, "InclineSolver", make)
    cases = [_case("a", 22.0, 5.0), _case("b", 22.5, 5.0), _case("c", 31.0, 50.0), _case("d", 31.2, 50.0),
             _case("e", 22.4, 5.0), _case("f", 33.0, 5.0), _case("g", 29.0, 50.0), _case("h", 29.1, 50.0)]
    out = _serve(env._Worker({"time_limit_s": 2.0}, {}, 0.35, 400), cases)
    assert len(made) == 1                                             # one solver for all the cases
    assert made[0].numerics.time_limit_s == 2.0
    rows = {v["id"]: v for v in out}
    assert len(out) == 8 and all(v["worker"] == os.getpid() and v["elapsed_s"] >= 0 for v in out)
    assert rows["a"]["start"] == "cold"
    assert rows["b"]["start"].startswith("warm from a (distance ")
    assert rows["c"]["start"] == "cold"                               # farther than warm_radius
    assert rows["d"]["start"] == "cold" and rows["d"]["label"] == "no_start"   # failures are no warm start
    assert rows["e"]["start"].startswith("warm from b (")             # the nearest of a and b
    calls = {c[0]: c for c in made[0].calls}
    assert calls[(22.5, 5.0)][1].theta[0] == pytest.approx(math.radians(22.0))
    assert all(c[2] is True for c in made[0].calls)                   # with a cold fallback
    f = rows["f"]
    assert f["outcome"] == "solver_error" and "RuntimeError: boom" in f["reason"] and f["converged"] is False
    assert rows["a"]["converged"] is True and rows["a"]["label"] == "dense"
    assert rows["g"]["label"] == "invalid" and rows["g"]["converged"] is False
    assert rows["h"]["start"] == "cold"                               # an invalid solution is no warm start


def test_worker_keeps_only_the_last_converged_cases(monkeypatch):
    made = []
    monkeypatch.setattr(solver_mod, "InclineSolver", lambda *a: made.append(WorkerSolver(*a)) or made[-1])
    out = _serve(env._Worker({}, {}, 0.35, 1), [_case("a", 22.0, 5.0), _case("b", 24.0, 5.0), _case("c", 22.1, 5.0)])
    rows = {v["id"]: v for v in out}                                # keep = 1: only b is kept
    assert rows["c"]["start"].startswith("warm from b (")
    out = _serve(env._Worker({}, {}, 0.0, 400), [_case("a", 22.0, 5.0), _case("b", 22.1, 5.0)])
    assert [v["start"] for v in out] == ["cold", "cold"]             # warm_radius 0: always cold


def test_runner_spawns_and_checks_its_limits():
    r = env.IsolatedRunner(workers=0, soft_s=1.0, hard_s=2.0, numerics={"method": "newton"}, options={"branch_width": 0.02})
    assert r.ctx.get_start_method() == "spawn" and r.workers == 1
    assert r.numerics == {"method": "newton", "time_limit_s": 1.0} and r.options == {"branch_width": 0.02}
    with pytest.raises(ValueError, match="must exceed"):
        env.IsolatedRunner(soft_s=5.0, hard_s=5.0)


def _forked_runner(monkeypatch, **kw):
    # the workers are forked (not spawned) so that they see the fake solver patched in here
    monkeypatch.setattr(solver_mod, "InclineSolver", WorkerSolver)
    r = env.IsolatedRunner(**kw)
    r.ctx = mp.get_context("fork")
    return r


def _gone(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_runner_kills_and_replaces_a_hung_worker(monkeypatch):
    r = _forked_runner(monkeypatch, workers=1, soft_s=0.5, hard_s=1.0, warm_radius=0.0)
    seen = []

    def on_result(row):
        seen.append((row["id"], _gone(row["worker"])))
    rows = r.run([dict(_case("hung", 22, 5), _sleep_s=6.0), _case("after", 22, 5)], on_result)
    by = {x["id"]: x for x in rows}
    h = by["hung"]
    assert h["outcome"] == "hard_timeout" and h["label"] == "hard_timeout" and h["converged"] is False
    assert 1.0 <= h["elapsed_s"] < 5.0 and "killed" in h["message"]    # well before its 6-s sleep ends
    assert "Expected: a dense core is possible" in h["reason"] and h["dense_core_possible"] is True
    assert seen[0] == ("hung", True)                            # killed before it is reported
    a = by["after"]
    assert a["outcome"] == "converged" and a["worker"] != h["worker"] and a["elapsed_s"] >= 0
    assert [x["id"] for x in rows] == ["hung", "after"] == [s[0] for s in seen]


def test_runner_two_workers_return_every_case(monkeypatch):
    r = _forked_runner(monkeypatch, workers=2, soft_s=5.0, hard_s=10.0)
    cases = [_case(f"c{i}", 20 + i, 5) for i in range(5)]
    rows = r.run(cases)
    assert sorted(x["id"] for x in rows) == [c["id"] for c in cases]
    assert {x["id"]: x["outcome"] for x in rows} == {"c0": "converged", "c1": "converged", "c2": "converged",
                                                     "c3": "converged", "c4": "converged"}
    assert len({x["worker"] for x in rows}) <= 2
    assert all(_gone(x["worker"]) for x in rows)                # no worker left behind (stopped and joined)


def test_runner_gives_up_when_workers_die_before_taking_a_case(monkeypatch):
    from kinetic_bvp.execution import pool
    r = _forked_runner(monkeypatch, workers=1, soft_s=1.0, hard_s=2.0)
    monkeypatch.setattr(env, "_Worker", lambda *a: os._exit(3))
    starts = []
    start = pool.WorkerPool._start

    def counted(self):
        starts.append(1)
        if len(starts) > 20:
            raise AssertionError("workers restarted without end")
        return start(self)
    monkeypatch.setattr(pool.WorkerPool, "_start", counted)
    with pytest.raises(RuntimeError, match="died or hung before taking a task"):
        r.run([_case("x", 22, 5)])
    assert len(starts) == 4                    # 1 + 3 replacements: more than 3 per worker give up


def test_a_map_without_its_state_file_says_so_when_resumed(tmp_path):
    # an interrupted write (the CSV first, the state JSON second) or a deleted state file: the
    # refusal must name the missing file, not a "material None"
    p = tmp_path / "map.csv"
    env.existence_map([22.0], [5.0], solver=MapSolver(ok=lambda *a: False), csv_path=p, other_branches=False)
    (tmp_path / "map_state.json").unlink()
    with pytest.raises(ValueError, match="no readable map_state.json beside it, so its material is unknown"):
        env.existence_map([22.0], [5.0], solver=MapSolver(ok=lambda *a: False), csv_path=p, other_branches=False)


def test_an_end_at_an_unverified_start_or_an_edge_is_a_weak_statement():
    # the runner confirms such ends from the nearest verified solution (stress-run case c0179: a path
    # from a point just before another case's fold ended 3.7e-6 rad from its start; the case converged
    # from another start in the run before)
    import numpy as np
    from kinetic_bvp.scenes.incline.paths import End, Reached
    from kinetic_bvp.studies.envelope import _weak_end

    def reached(kind, value, legs):
        e = End(0, value, kind, np.zeros(7), 1.0, 0.0, 1, (1, 0))
        return Reached(None, legs=legs, end=e)
    leg = [(0, 0.47225, 0.38438, "ends", 7, 0.1)]
    assert _weak_end(reached("fold", 0.4722463, leg)) == "an end at the start"
    assert _weak_end(reached("fold", 0.4500000, leg)) == ""            # well inside the leg
    assert _weak_end(reached("edge", 0.4500000, leg)) == "an edge"
    two = [(4, 1.0, 0.9, "ok", 1, 0.1)] + leg                           # the end on a later leg
    assert _weak_end(reached("junction", 0.4722463, two)) == ""


def test_a_start_before_the_anchor_has_a_share_of_the_time_left(monkeypatch):
    # stress-run case c0225: the path from a nearer start walked 24-30 s of the 30-s limit and the
    # anchor's path (3 s in another run) got nothing; a start before the last now has START_SHARE of
    # the time left, its time limit is not the case's, and the anchor's path gets the rest; a leg
    # that stops unlocated is walked twice only from the last start
    import time
    from kinetic_bvp.scenes.incline import paths
    from kinetic_bvp.scenes.incline.paths import Reached
    seen = []

    def fake_reach(sv, sol, th, deadline=None, second_pass=True):
        seen.append((sol.name, deadline - time.perf_counter(), sv._deadline == deadline, second_pass))
        if sol.name == "near":
            return Reached(None, reason="the time limit stopped the leg", timed_out=True)
        return Reached(types.SimpleNamespace(name="solved"), reason="")
    monkeypatch.setattr(paths, "reach", fake_reach)
    pw = env._PathWorker({}, {}, 0.0, 10)
    anchor, near = (types.SimpleNamespace(name=n, converged=True) for n in ("anchor", "near"))
    pw.done = [(np.zeros(5), "anchor", anchor), (np.ones(5), "c0295", near)]
    sv = types.SimpleNamespace(_deadline=None)
    deadline = time.perf_counter() + 30.0
    r, k, tried = pw._reach(sv, None, np.ones(5), deadline)
    assert [s[0] for s in seen] == ["near", "anchor"] and r.solution.name == "solved" and k == 0
    (_, left_near, same_near, twice_near), (_, left_anchor, same_anchor, twice_anchor) = seen
    assert left_near == pytest.approx(env.START_SHARE * 30.0, abs=0.5) and left_anchor == pytest.approx(30.0, abs=0.5)
    assert same_near and same_anchor and sv._deadline == deadline      # the walks see the same limit
    assert (twice_near, twice_anchor) == (False, True)
    assert len(tried) == 1 and "its share of the time limit" in tried[0]
    # the case's own limit passed: the next start is not tried
    seen.clear()
    r, k, tried = pw._reach(sv, None, np.ones(5), time.perf_counter() - 1.0)
    assert [s[0] for s in seen] == ["near"] and r.timed_out and r.solution is None
