"""Less travelled paths of the incline solver: the predictor across degrees, the step cap of
continuation, an expectation that cannot be formed, empty evaluations."""
import math

import numpy as np
import pytest

from kinetic_bvp.io import config as cfg
from kinetic_bvp.physics import model as mdl
from kinetic_bvp.scenes.incline.solver import InclineSolver, Numerics


@pytest.fixture(scope="module")
def solved():
    sv = InclineSolver(mdl.ModelOptions(), Numerics())
    th = cfg.theta_of(cfg.resolve({"scene": "incline", "name": "x", "inclination_deg": 22, "holdup": 10})[0])
    sol = sv.solve(th)
    assert sol.converged
    return sv, th, sol


def test_tangent_predictor_resamples_a_solution_of_another_degree(solved):
    """A degree-3 solution handed to a degree-2 solver is resampled onto its nodes before the
    tangent step; the prediction for a nearby hold-up lies within first-order distance of the
    degree-2 solution there (the zeroth-order start is 10x farther)."""
    sv3, th, sol = solved
    sv2 = InclineSolver(mdl.ModelOptions(), Numerics(degree=2))
    th2 = np.array(th, float)
    th2[mdl.PARAMETER_NAMES.index("holdup")] = 10.5
    fun_p, H_p = sv2.predict(sol.fun, sol.H, th, th2)
    assert len(sol.fun.tau) != len(sv2.collocation(sol.fun.N).tau)
    assert np.allclose(fun_p.tau, sv2.collocation(sol.fun.N).tau)
    target = sv2.solve(th2)
    assert target.converged
    assert abs(H_p - target.H) < 0.1 * abs(sol.H - target.H)


def test_continuation_reports_the_step_cap(solved):
    """With one step allowed and a target beyond what a first step reaches, continuation stops
    with 'too many steps' and the path parameter it reached, never a solution."""
    sv, th, sol = solved
    far = np.array(th, float)
    far[0] = math.radians(28.0)
    far[mdl.PARAMETER_NAMES.index("holdup")] = 3.0
    fun, H, st, path = sv.continuation(th, sol, far, max_steps=1)
    if fun is not None:          # the first full step happened to converge: nothing to cap
        pytest.skip("the single step reached the target")
    assert st["status"] == "too many steps (max 1)" and 0.0 <= st["reached"] < 1.0 and len(path) == 1


def test_an_expectation_that_cannot_be_formed_rules_nothing_out(monkeypatch, solved):
    sv, th, _ = solved
    from kinetic_bvp.scenes.incline import diagnosis as envelope

    def boom(*a, **k):
        raise ArithmeticError("planted")
    monkeypatch.setattr(envelope, "expectation", boom)
    assert sv._beyond_dense_core(th) is None


def test_rhs_on_no_points_is_empty(solved):
    sv, th, sol = solved
    out = sv.rhs_numpy(th)(np.zeros((6, 0)), sol.H)
    assert out.shape == (6, 0)
