"""The verification guards of :meth:`Solution.finalize` shown to guard (issue 17, item 3).

Every check is violated on purpose, one at a time, by a solution built from a real converged one
(25 deg, hold-up 10: ``solve_case("configs/fig1_25deg.yaml", holdup=10)``).  Its collocation
polynomial (``MeshFunction``), parameters or stored NLP residuals are copied, perturbed, and a new
``Solution`` is built with ``Solution.from_mesh`` and finalized, exactly as the solver builds one.
Where no physical perturbation trips one check alone, the quantity that check reads (a profile
entry, the stored residual vector ``g``) or the check's value is replaced.  Each test asserts the
solution is not reported converged, that ``failed_checks`` and the message name the check and the
limit, and the outcome (``not_verified`` or ``solver_failed``).

The tests also show that each check compares independent quantities (the shear balance against
the quadrature of nu, the hold-up balance and the pressure balance against the hold-up
parameter, the re-integration by RK4 from the interval starts), and they pin the limits: a limit
loosened 100 times, a default ``verify_tol`` loosened 100 times, or a NaN-unsafe comparison
(``v > lim`` for ``not (v <= lim)``) fails a test here.
"""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from kinetic_bvp.scenes.incline import problem as inc
from kinetic_bvp import solve_case
from kinetic_bvp.bvp.mesh import MeshFunction
from kinetic_bvp.scenes.incline.solution import Solution
from kinetic_bvp.scenes.incline.solver import Numerics

ROOT = Path(__file__).resolve().parents[2]
CASE = ROOT / "configs" / "fig1_25deg.yaml"
S, U, CHI, Q, LNT, V = range(6)          # solver states (inc.TRANSFORMED_NAMES)

# The limits of Solution.finalize for the defaults of Numerics (kinetic_bvp/scenes/incline/solver.py), written out
# on purpose: a changed default or limit must fail a test here, not be followed by it.
#   Numerics.ipopt_tol = 1e-10, Numerics.defect_tol = 1e-3 (also in configs/fig1_25deg.yaml),
#   Numerics.verify_tol = 1e-6.
LIMITS = {
    "nlp_residual": 1e-8,        # max(1e-8, 10 * ipopt_tol) = max(1e-8, 1e-9)
    "boundary_residual": 1e-8,   # the same
    "defect": 1e-2,              # 10 * defect_tol
    "shear_balance": 1e-6,       # verify_tol
    "pressure_balance": 1e-5,    # max(verify_tol, 1e-5)
    "holdup_balance": 1e-6,      # verify_tol
    "reintegration": 1e-4,       # a constant of finalize
}
CHECKS = tuple(LIMITS)


@pytest.fixture(scope="module")
def base():
    sol = solve_case(CASE, holdup=10)
    assert sol.converged, sol.message
    return sol


def _copy_stats(st):
    out = dict(st)
    out["g"] = np.array(st["g"], float, copy=True)
    out["x_scale"] = np.array(st["x_scale"], float, copy=True)
    return out


def rebuild(base, Z=None, x_end=None, H=None, theta=None, stats=None, edit=None, finalize=True):
    """A new Solution from (copies of) the base solution's mesh function, H, parameters and stats,
    with the given replacements; ``edit(sol)`` runs after ``from_mesh`` and before ``finalize``."""
    f = base.fun
    fun = MeshFunction(f.mesh.copy(), f.tau.copy(), np.array(f.Z if Z is None else Z, float, copy=True),
                       np.array(f.x_end if x_end is None else x_end, float, copy=True))
    st = _copy_stats(base.stats) if stats is None else stats
    args = (base.theta.copy() if theta is None else theta, fun)
    if base.segments is None:
        sol = Solution.from_mesh(*args, base.H if H is None else H, base.solver, st)
    else:                  # exact interfaces (the default): the same segments
        sol = Solution.from_segments(*args, base.ends, base.segments, base.H if H is None else H, base.solver, st)
    if edit is not None:
        edit(sol)
    if finalize:
        sol.finalize()
    return sol


def assert_fails(sol, names, outcome="not_verified"):
    """Not converged, with exactly ``names`` failed, each named with its limit in the message."""
    assert not sol.converged and sol.outcome == outcome, (sol.outcome, sol.message)
    assert set(sol.failed_checks) == set(names), (sol.failed_checks, sol.checks)
    assert sol.message.startswith("the solver (newton) converged but the solution failed verification")
    for n in names:
        if n == "physical_range":
            assert "nu or T outside the physical range" in sol.message
        else:
            assert f"{n} = " in sol.message and f"> {LIMITS[n]:.0e}" in sol.message, sol.message
    summ = sol.summary()
    assert summ["converged"] is False and summ["outcome"] == outcome
    json.dumps(summ, allow_nan=False)                       # strict JSON, NaN written as null


def _with_check(monkeypatch, name, value):
    """Solution.verify as it is, then the value of one check replaced (its computation "broken")."""
    orig = Solution.verify

    def verify(self):
        c = orig(self)
        setattr(c, name, value)
        return c
    monkeypatch.setattr(Solution, "verify", verify)


# ---------------------------------------------------------------------------
def test_limits_come_from_the_numerics_defaults(base):
    nm = Numerics()
    assert (nm.ipopt_tol, nm.defect_tol, nm.verify_tol) == (1e-10, 1e-3, 1e-6)
    assert base.solver.numerics == nm                     # the shipped case uses the defaults
    assert LIMITS["nlp_residual"] == max(1e-8, 10 * nm.ipopt_tol)
    assert LIMITS["defect"] == 10 * nm.defect_tol
    assert LIMITS["shear_balance"] == LIMITS["holdup_balance"] == nm.verify_tol
    assert LIMITS["pressure_balance"] == max(nm.verify_tol, 1e-5)


def test_an_unperturbed_copy_verifies_with_margin(base):
    sol = rebuild(base)
    assert sol.converged and sol.outcome == "converged" and sol.failed_checks == ()
    assert sol.message.startswith("converged and verified")
    for k in CHECKS:        # every perturbation below starts at least 10x inside every limit
        assert getattr(sol.checks, k) <= LIMITS[k] / 10, (k, getattr(sol.checks, k))
    assert (sol.H, sol.U) == (base.H, base.U)


# ---------------------------------------------------------------------------
# One check at a time, from a perturbed real solution
# ---------------------------------------------------------------------------
def _row(base, kind):
    labels = base.stats["collocation"].row_labels()
    rows = [i for i, lab in enumerate(labels) if lab[0] == kind]
    return rows[len(rows) // 2]


def test_nlp_residual_alone(base):
    st = _copy_stats(base.stats)
    r = _row(base, "collocation")                       # an interior collocation row
    st["g"][r] = 3 * LIMITS["nlp_residual"]
    sol = rebuild(base, stats=st)
    assert_fails(sol, ["nlp_residual"])
    assert sol.checks.boundary_residual == base.checks.boundary_residual
    assert sol.checks.worst.startswith("collocation row of")
    assert "numerics.ipopt_tol" in sol.message             # the hint for an algebraic residual


@pytest.mark.parametrize("end", ["base", "top"])
def test_boundary_residual(base, end):
    # the NLP residual is the max over every row, boundary rows included: a boundary residual
    # above the (equal) limit is always an NLP residual above it too
    st = _copy_stats(base.stats)
    r = 0 if end == "base" else len(st["g"]) - 1
    st["g"][r] = -3 * LIMITS["boundary_residual"]
    sol = rebuild(base, stats=st)
    assert_fails(sol, ["nlp_residual", "boundary_residual"])
    assert sol.checks.boundary_residual == pytest.approx(3 * LIMITS["boundary_residual"])
    assert sol.checks.worst.startswith("bc_a row" if end == "base" else "bc_b row")


def test_defect_alone(base):
    # S at one interior collocation point of one interval: that interval's polynomial no longer
    # solves the ODE between its nodes; the interval starts (RK4), the end values (balances) and
    # the profiles of nu and T are untouched
    K1 = base.fun.K + 1
    Z = base.fun.Z.copy()
    i = int(np.searchsorted(base.fun.mesh, 0.5)) - 1      # the interval at half depth (in the dense core)
    Z[S, i * K1 + 2] *= 1.0004
    sol = rebuild(base, Z=Z)
    assert_fails(sol, ["defect"])
    # between the limit and 10x it: a limit loosened 100x would pass this solution
    assert LIMITS["defect"] < sol.checks.defect < 10 * LIMITS["defect"]


def test_shear_balance_alone(base):
    # S at the free surface (the end value of the polynomial) moved by 3x the limit of S(0)
    xe = base.fun.x_end.copy()
    xe[S] += 3 * LIMITS["shear_balance"] * base.profiles["S"][0]
    sol = rebuild(base, x_end=xe)
    assert_fails(sol, ["shear_balance"])
    assert sol.checks.shear_balance == pytest.approx(3 * LIMITS["shear_balance"], rel=1e-3)


def test_shear_balance_compares_with_the_quadrature_of_nu(base):
    # nu scaled by 1.01 with S and V untouched: S(0) - S(H) no longer equals sin(theta) times the
    # integral of nu.  A check against the hold-up parameter (or the state V) would see nothing:
    # S(0) - S(H) = holdup sin(theta) holds for S untouched (a linear invariant of the scheme)
    X = inc.to_physical(base.fun.node_values(), base.solver.options, base.solver.numerics.transformed)
    X[2] *= 1.01
    Xs = inc.to_solver(X, base.solver.options, base.solver.numerics.transformed)
    sol = rebuild(base, Z=Xs[:, :-1], x_end=Xs[:, -1])
    assert not sol.converged and sol.outcome == "not_verified"
    assert "shear_balance" in sol.failed_checks
    assert sol.checks.shear_balance > LIMITS["shear_balance"]
    assert sol.checks.shear_balance == pytest.approx(0.01, rel=0.05)
    th = sol.theta[0]
    pr = sol.profiles
    assert abs(pr["S"][0] - pr["S"][-1] - sol.holdup * math.sin(th)) / pr["S"][0] < 1e-9   # the invariant


def test_holdup_balance_alone_against_the_parameter(base):
    # the hold-up parameter moved by 3x the limit: nu, S and the state V untouched.  This also
    # shows that the shear balance does not compare with the hold-up parameter (it would fail too)
    # and that the hold-up balance does not compare with the state V (it would pass)
    th = base.theta.copy()
    th[1] *= 1 + 3 * LIMITS["holdup_balance"]
    sol = rebuild(base, theta=th)
    assert_fails(sol, ["holdup_balance"])
    assert sol.checks.holdup_balance == pytest.approx(3 * LIMITS["holdup_balance"], rel=1e-3)
    assert sol.checks.pressure_balance < LIMITS["pressure_balance"]


def test_pressure_balance_alone(base):
    # p at the free surface: the profile the check reads (p is not a state; moving it through T or
    # nu at the surface would also move the RK4 re-integration above its limit)
    def edit(sol):
        sol.profiles["p"] = sol.profiles["p"].copy()
        sol.profiles["p"][-1] += 3 * LIMITS["pressure_balance"] * sol.profiles["p"][0]
    sol = rebuild(base, edit=edit)
    assert_fails(sol, ["pressure_balance"])
    assert sol.checks.pressure_balance == pytest.approx(3 * LIMITS["pressure_balance"], rel=1e-3)


def test_pressure_balance_compares_with_the_holdup_parameter(base):
    # the parameter moved by 5x the pressure limit, the profiles untouched: p(0) - p(H) is still
    # cos(theta) times the integral of nu, which a check against that integral would accept
    th = base.theta.copy()
    th[1] *= 1 + 5 * LIMITS["pressure_balance"]
    sol = rebuild(base, theta=th)
    assert_fails(sol, ["pressure_balance", "holdup_balance"])


def test_reintegration_alone(base):
    # a jump in u between two intervals (u from interval 51 on shifted by 2e-3 of max|u|): the
    # ODE for u does not involve u, so every polynomial still solves it (defect unchanged) and
    # no balance involves u; only RK4 from the start of interval 50 lands 2e-3 away from the next start
    K1 = base.fun.K + 1
    Z, xe = base.fun.Z.copy(), base.fun.x_end.copy()
    d = 2e-3 * np.max(np.abs(base.fun.node_values()[U]))
    Z[U, 51 * K1:] += d
    xe[U] += d
    sol = rebuild(base, Z=Z, x_end=xe)
    assert_fails(sol, ["reintegration"])
    assert sol.checks.defect == pytest.approx(base.checks.defect, rel=1e-6)
    # the mismatch is the jump itself (relative to the state scale): RK4 measures it independently
    assert sol.checks.reintegration == pytest.approx(2e-3, rel=0.01)
    # between the limit and 100x it: a limit loosened 100x passes this solution
    assert LIMITS["reintegration"] < sol.checks.reintegration < 100 * LIMITS["reintegration"]


@pytest.mark.parametrize("where", ["nu_zero", "nu_singular", "T_zero"])
def test_physical_range_alone(base, where):
    def edit(sol):
        k = len(sol.profiles["nu"]) // 2
        key = "T" if where == "T_zero" else "nu"
        sol.profiles[key] = sol.profiles[key].copy()
        sol.profiles[key][k] = {"nu_zero": 0.0, "nu_singular": sol.solver.options.nu_singular, "T_zero": 0.0}[where]
    sol = rebuild(base, edit=edit)
    assert_fails(sol, ["physical_range"])


def test_solver_failure_is_not_converged_whatever_the_checks(base):
    st = _copy_stats(base.stats)
    st["success"] = False
    st["attempts"] = [("newton", "Maximum_Iterations_Exceeded", 20, 0.1)]
    st["iterations"] = 20
    sol = rebuild(base, stats=st)
    assert not sol.converged and sol.outcome == "solver_failed"
    assert sol.failed_checks == ()             # every check passes: only the solver's flag failed
    assert sol.message.startswith("the solver did not converge (newton: Maximum_Iterations_Exceeded) after 20 "
                                  "iterations; largest residual")
    assert base.checks.worst in sol.message
    # no success flag at all is a failure too
    st = _copy_stats(base.stats)
    del st["success"]
    assert rebuild(base, stats=st).outcome == "solver_failed"


# ---------------------------------------------------------------------------
# NaN: every comparison is NaN-safe
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", CHECKS)
def test_a_nan_check_fails(base, monkeypatch, name):
    _with_check(monkeypatch, name, math.nan)
    sol = rebuild(base)
    assert_fails(sol, [name])
    assert f"{name} = nan > {LIMITS[name]:.0e}" in sol.message


def test_a_nan_in_the_states_fails(base):
    K1 = base.fun.K + 1
    Z = base.fun.Z.copy()
    Z[CHI, 30 * K1 + 1] = math.nan
    sol = rebuild(base, Z=Z)
    assert not sol.converged and sol.outcome == "not_verified"
    assert {"defect", "physical_range"} <= set(sol.failed_checks)
    Z = base.fun.Z.copy()
    Z[U, 30 * K1] = math.nan                            # an interval start: RK4 is not finite
    sol = rebuild(base, Z=Z)
    assert not sol.converged and "reintegration" in sol.failed_checks
    assert sol.checks.reintegration == math.inf


def test_a_nan_depth_fails_every_check(base):
    sol = rebuild(base, H=math.nan)
    assert not sol.converged and sol.outcome == "not_verified"
    # the residuals come from the solve's g; every other check is left NaN and fails
    assert set(sol.failed_checks) == set(CHECKS) - {"nlp_residual", "boundary_residual"}
    s = sol.summary()
    assert s["H_over_d"] is None and s["checks"]["defect"] is None
    json.dumps(s, allow_nan=False)


def test_a_nan_residual_vector_fails(base):
    st = _copy_stats(base.stats)
    st["g"][:] = math.nan
    sol = rebuild(base, stats=st)
    assert_fails(sol, ["nlp_residual", "boundary_residual"])


# ---------------------------------------------------------------------------
# The limits, exactly: half the limit passes, twice the limit fails
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("factor", [0.5, 2.0])
@pytest.mark.parametrize("name", CHECKS)
def test_each_limit_is_the_documented_one(base, monkeypatch, name, factor):
    value = factor * LIMITS[name]
    _with_check(monkeypatch, name, value)
    sol = rebuild(base)
    if factor < 1:
        assert sol.converged and sol.outcome == "converged", sol.message
    else:
        assert_fails(sol, [name])
        assert f"{name} = {value:.2e} > {LIMITS[name]:.0e}" in sol.message


def test_piecewise_blend_drops_only_the_pressure_balance(base, monkeypatch):
    # finalize skips the pressure balance for branch_blend = piecewise (p/T jump at the switch);
    # every other check stays
    import copy
    import dataclasses
    _with_check(monkeypatch, "pressure_balance", 1.0)
    sol = rebuild(base, finalize=False)
    sol.solver = copy.copy(base.solver)
    sol.solver.options = dataclasses.replace(base.solver.options, branch_blend="piecewise")
    sol.finalize()
    assert sol.converged, sol.message
    _with_check(monkeypatch, "holdup_balance", 1.0)
    sol = rebuild(base, finalize=False)
    sol.solver = copy.copy(base.solver)
    sol.solver.options = dataclasses.replace(base.solver.options, branch_blend="piecewise")
    sol.finalize()
    assert sol.outcome == "not_verified" and sol.failed_checks == ("holdup_balance",)


# ---------------------------------------------------------------------------
# The guards inside the solver: unverified solutions are re-solved, then reported as such
# ---------------------------------------------------------------------------
def test_solver_resolves_a_discretisation_failure_then_reports_it(monkeypatch):
    monkeypatch.setattr(Solution, "reintegration_mismatch", lambda self, substeps=None: 1.0)
    sol = solve_case(ROOT / "configs" / "fig1_22deg.yaml", holdup=3)
    assert not sol.converged and sol.outcome == "not_verified"
    assert sol.failed_checks == ("reintegration",)
    assert "reintegration = 1.00e+00 > 1e-04" in sol.message
    n0 = sol.fun.N // 4
    assert f"(re-solved with every interval halved: {2 * n0} intervals: success; {4 * n0} intervals: success)" \
        in sol.message


def test_solver_does_not_resolve_an_algebraic_failure(monkeypatch):
    _with_check(monkeypatch, "nlp_residual", 1.0)
    sol = solve_case(ROOT / "configs" / "fig1_22deg.yaml", holdup=3)
    assert not sol.converged and sol.outcome == "not_verified" and sol.failed_checks == ("nlp_residual",)
    assert "re-solved" not in sol.message and "numerics.ipopt_tol" in sol.message


# ---------------------------------------------------------------------------
# Gaps found by mutation testing (docs/mutation.md, "solution.py")
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("factor,passes", [(1.0, True), (1.05, False)])
@pytest.mark.parametrize("name", CHECKS)
def test_each_limit_is_exact_and_inclusive(base, monkeypatch, name, factor, passes):
    # a value at the limit passes (the message says "> limit" for a failure), 5 % above it fails:
    # the limits of LIMITS, pinned to better than 5 % (the factor-2 test above pins them to 2x)
    value = factor * LIMITS[name]
    _with_check(monkeypatch, name, value)
    sol = rebuild(base)
    if passes:
        assert sol.converged and sol.outcome == "converged", sol.message
    else:
        assert_fails(sol, [name])


def test_the_residual_limit_follows_a_looser_ipopt_tol(base, monkeypatch):
    # max(1e-8, 10 * ipopt_tol): with ipopt_tol = 1e-8 the NLP and boundary residual limit is 1e-7
    import copy
    import dataclasses
    for value, passes in ((1e-7, True), (1.05e-7, False)):
        _with_check(monkeypatch, "nlp_residual", value)
        sol = rebuild(base, finalize=False)
        sol.solver = copy.copy(base.solver)
        sol.solver.numerics = dataclasses.replace(base.solver.numerics, ipopt_tol=1e-8)
        sol.finalize()
        if passes:
            assert sol.converged, sol.message
        else:
            assert not sol.converged and sol.failed_checks == ("nlp_residual",)
            assert "nlp_residual = 1.05e-07 > 1e-07" in sol.message


def test_a_refinalized_solution_earns_converged_again(base):
    # finalize resets converged first: a converged solution whose solver flag is then found false
    # is not converged after a second finalize
    sol = rebuild(base)
    assert sol.converged
    sol.stats["success"] = False
    sol.finalize()
    assert not sol.converged and sol.outcome == "solver_failed"
    assert sol.summary()["converged"] is False


def test_a_fresh_solution_is_not_run():
    sol = Solution()
    assert sol.theta is None and sol.fun is None and sol.solver is None
    assert math.isnan(sol.H) and math.isnan(sol.U) and math.isnan(sol.wall_time_s)
    assert sol.converged is False and sol.outcome == "not_run" and sol.message == ""
    assert sol.profiles == {} and sol.stats == {} and sol.failed_checks == ()
    assert all(math.isnan(v) for k, v in sol.checks.as_dict().items() if k != "worst")
    s = sol.summary()                    # its summary is strict JSON, not a TypeError
    assert s["converged"] is False and s["outcome"] == "not_run"
    assert s["holdup"] is None and s["inclination_deg"] is None and s["H_over_d"] is None
    json.dumps(s, allow_nan=False)


def test_the_summary_of_a_failure(base):
    # a solve that never produced a mesh function (Solution.failure): no depth, velocity, flow rate,
    # mesh or iterations, but the case's parameters; strict JSON
    sol = Solution.failure(base.theta.copy(), base.solver, "time_limit", "out of time", 1.5)
    s = sol.summary()
    assert (s["H_over_d"], s["U_over_sqrt_gd"], s["flow_rate"], s["mesh_intervals"]) == (None,) * 4
    assert s["iterations"] == 0 and s["converged"] is False
    assert (s["outcome"], s["message"], s["wall_time_s"]) == ("time_limit", "out of time", 1.5)
    assert s["inclination_deg"] == pytest.approx(25.0, rel=1e-12) and s["holdup"] == 10.0
    json.dumps(s, allow_nan=False)
    # the iteration count: the total over the refinements if there is one, else the last solve's
    sol.stats = {"iterations": 7}
    assert sol.summary()["iterations"] == 7
    sol.stats = {"iterations": 7, "iterations_total": 19}
    assert sol.summary()["iterations"] == 19


def test_the_summary_of_a_converged_solution_names_its_case(base):
    # configs/fig1_25deg.yaml: 25 deg (degrees(radians(25)) round trip: rel 1e-12), hold-up 10
    s = base.summary()
    assert base.inclination_deg == pytest.approx(25.0, rel=1e-12)
    assert s["inclination_deg"] == pytest.approx(25.0, rel=1e-12) and s["holdup"] == 10.0
    assert s["mesh_intervals"] == base.fun.N == len(base.fun.mesh) - 1
    assert s["iterations"] == base.stats["iterations_total"] > 0


def test_the_worst_residual_is_located_in_d(base):
    # the label of the largest NLP residual gives the height y/d of the start of its interval: the
    # profile's y_over_d there (node i (K+1) of the profiles is the start of interval i)
    st = _copy_stats(base.stats)
    r = _row(base, "collocation")
    st["g"][r] = 3 * LIMITS["nlp_residual"]
    sol = rebuild(base, stats=st)
    kind, name, i, _ = base.stats["collocation"].row_labels()[r]
    y = base.profiles["y_over_d"][i * (base.fun.K + 1)]
    assert 0 < i < base.fun.N and 1.0 < y < base.H
    assert sol.checks.worst == f"{kind} row of '{name}' at y/d = {y:.3g} (interval {i})"
