"""Parametric sensitivities of solved cases (issue 7): CasADi's implicit-function-theorem derivatives
of H, U and the flow rate against central finite differences on the same mesh, eq. (14) for beta_0,
and the block written to summary.json by ``kinetic-bvp run``."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from kinetic_bvp.scenes.incline import problem as inc
from kinetic_bvp.physics import model as mdl
from kinetic_bvp.scenes.incline import sensitivity as sens
from kinetic_bvp.physics.constitutive import effective_restitution
from kinetic_bvp.studies.runner import run_file
from kinetic_bvp.scenes.incline.solution import Solution
from kinetic_bvp.scenes.incline.solver import InclineSolver
import _independent as ind


@pytest.fixture(scope="module")
def solver():
    return InclineSolver(ind.smoothed_options())


@pytest.fixture(scope="module")
def case25(solver):
    sol = solver.solve(inc.theta_vector(25, 6, 0.6, 0.5, math.pi / 3))
    assert sol.converged, sol.message
    return sol


def _integrals_on_mesh(solver, sol, theta):
    """(H, U, q) of the collocation solution at theta on sol's mesh (Newton from sol)."""
    fun, H, st = solver.solve_on_mesh(theta, sol.fun.mesh, sol.fun, sol.H, method="newton")
    assert st["success"], st["status"]
    s = Solution.from_mesh(theta, fun, H, solver, st)
    return np.array([s.H, s.U, s.flow_rate])


def test_integrals_are_the_solutions_own(case25):
    vals, J, shift = sens.theta_jacobian(case25)
    assert shift < 1e-9
    assert np.allclose(vals, [case25.H, case25.U, case25.flow_rate], rtol=1e-12, atol=0)
    assert J.shape == (3, len(mdl.PARAMETER_NAMES)) and np.all(np.isfinite(J))


def test_ift_derivatives_match_central_differences(solver, case25):
    _, J, _ = sens.theta_jacobian(case25)
    for k, name in enumerate(mdl.PARAMETER_NAMES):
        d = 1e-5 * max(1.0, abs(case25.theta[k]))
        tp, tm = case25.theta.copy(), case25.theta.copy()
        tp[k] += d
        tm[k] -= d
        fd = (_integrals_on_mesh(solver, case25, tp) - _integrals_on_mesh(solver, case25, tm)) / (2 * d)
        scale = np.maximum(np.abs(J[:, k]), 1e-3 * np.abs([case25.H, case25.U, case25.flow_rate]))
        assert np.all(np.abs(fd - J[:, k]) <= 1e-5 * scale), (name, fd, J[:, k])


def test_tangential_restitution_through_eq14(solver):
    en, b0 = 0.92, 0.25
    case = {"normal_restitution": en, "tangential_restitution": b0}
    e = float(effective_restitution(en, b0))
    sol = solver.solve(inc.theta_vector(25, 6, e, 0.5, math.pi / 3))
    assert sol.converged, sol.message
    block = sens.sensitivities(sol, case)
    ie = mdl.PARAMETER_NAMES.index("restitution")
    h = 1e-5
    out = []
    for b in (b0 + h, b0 - h):
        th = sol.theta.copy()
        th[ie] = float(effective_restitution(en, b))
        out.append(_integrals_on_mesh(solver, sol, th))
    fd = (out[0] - out[1]) / (2 * h)
    for q, v in zip(sens.QUANTITIES, fd):
        got = block["derivatives"][q]["tangential_restitution"]
        assert abs(got - v) <= 1e-5 * abs(v), (q, got, v)
    # and the inclination is reported per degree
    _, J, _ = sens.theta_jacobian(sol)
    assert math.isclose(block["derivatives"]["U_over_sqrt_gd"]["inclination_deg"], J[1, 0] * math.pi / 180)


def test_run_writes_sensitivities_to_the_summary(tmp_path):
    configs = Path(__file__).resolve().parents[2] / "configs"
    failures = run_file(configs / "fig1_25deg.yaml", tmp_path, ["holdup=5"], echo=lambda *a: None, sensitivities=True)
    assert failures == 0
    summary = json.loads(next(tmp_path.rglob("summary.json")).read_text())
    block = summary["sensitivities"]
    assert block["available"] and block["wall_time_s"] < 5
    for q in sens.QUANTITIES:
        d = block["derivatives"][q]
        for k in ("restitution", "chain_constant", "bumpiness", "inclination_deg", "holdup"):
            assert math.isfinite(d[k])
        assert d["tangential_restitution"] is None        # the case gives the effective e
    assert math.isclose(block["values"]["U_over_sqrt_gd"], summary["U_over_sqrt_gd"], rel_tol=1e-12)
    # a thicker flow at the same inclination: H grows with the hold-up, and U too
    assert block["derivatives"]["H_over_d"]["holdup"] > 1 and block["derivatives"]["U_over_sqrt_gd"]["holdup"] > 0


def test_no_sensitivities_for_a_failed_case(solver):
    failed = Solution.failure(inc.theta_vector(25, 6, 0.6, 0.5, 1.0), solver, "no_start", "test", 0.0)
    block = sens.sensitivities(failed)
    assert block["available"] is False and "not converged" in block["message"]
