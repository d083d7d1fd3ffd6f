"""The scipy solve_bvp baseline (issue 4) agrees with the collocation solver on the same model."""
import math

import numpy as np
import pytest

from kinetic_bvp.studies import baseline as bl
from kinetic_bvp.scenes.incline.problem import theta_vector
from kinetic_bvp.physics.model import ModelOptions
from kinetic_bvp.scenes.incline.solver import InclineSolver, Numerics
import _independent as ind

# solve_bvp at tol 1e-6 from a coarse start and the collocation solution (tight settings:
# defect 1e-6, Radau 3, error ~1e-10; the shipped defaults aim at 1e-6) agree to a few 1e-9 in H and 1e-8 in U on these cases (transformed states;
# physical states give a few 1e-7 in U); 1e-6 leaves room across platforms.
REL = 1e-6


@pytest.fixture(scope="module")
def colloc():
    solver = InclineSolver(ind.smoothed_options(), numerics=Numerics(degree=3, scheme="radau", intervals=100, defect_tol=1e-6))
    sols = {}
    for key in [(22, 3), (25, 3)]:
        sols[key] = solver.solve(theta_vector(key[0], key[1], 0.6, 0.5, math.pi / 3))
    sols[(25, 4)] = solver.solve(theta_vector(25, 4, 0.6, 0.5, math.pi / 3), warm=sols[(25, 3)])
    for s in sols.values():
        assert s.converged, s.message
    return sols


@pytest.mark.parametrize("key", [(22, 3), (25, 4)])
@pytest.mark.parametrize("jacobian", ["fd", "casadi"])
def test_agrees_with_collocation_from_a_coarse_perturbed_start(colloc, key, jacobian):
    sol = colloc[key]
    t = np.linspace(0.0, 1.0, 31)                 # coarse, equispaced: solve_bvp has to refine
    y = sol.fun(t) * (1.0 + 0.01 * np.sin(7.0 * t))[None, :]
    res = bl.scipy_solve(sol.theta, ind.smoothed_options(), (t, y, 1.03 * sol.H), tol=1e-6, jacobian=jacobian)
    assert res.success and res.status == 0, res.message
    assert res.n_nodes > len(t) and res.niter >= 1 and res.wall_time_s > 0
    assert abs(res.H / sol.H - 1.0) < REL
    assert abs(res.U / sol.U - 1.0) < REL
    grid = np.linspace(0.0, 1.0, 101)
    a, b = bl.profiles_on_grid(res, t=grid), bl.profiles_on_grid(sol, t=grid)
    for name in ("nu", "u", "T"):
        assert np.max(np.abs(a[name] - b[name])) < 1e-5 * np.max(np.abs(b[name])), name


def test_warm_start_from_a_solution_and_physical_states(colloc):
    sol = colloc[(25, 4)]
    for transformed in (True, False):
        res = bl.scipy_solve(sol.theta, ind.smoothed_options(), sol, tol=1e-6, transformed=transformed)
        assert res.success, res.message
        assert res.niter <= 2                     # started on the converged collocation solution
        assert abs(res.H / sol.H - 1.0) < REL and abs(res.U / sol.U - 1.0) < REL
        # the result can start the next solve (here the same case, in the other state set)
        again = bl.scipy_solve(sol.theta, ind.smoothed_options(), res, tol=1e-6, transformed=not transformed)
        assert again.success and abs(again.H / sol.H - 1.0) < REL


def test_neighbouring_holdup_and_simple_cold_start(colloc):
    target = colloc[(25, 4)]
    warm = bl.scipy_solve(target.theta, ind.smoothed_options(), colloc[(25, 3)], tol=1e-6,
                          nodes=np.linspace(0.0, 1.0, 51))
    assert warm.success, warm.message
    assert abs(warm.H / target.H - 1.0) < REL and abs(warm.U / target.U - 1.0) < REL
    cold = bl.scipy_solve(target.theta, ind.smoothed_options(), bl.hydrostatic_guess(target.theta), tol=1e-6)
    assert cold.success, cold.message
    assert abs(cold.H / target.H - 1.0) < REL and abs(cold.U / target.U - 1.0) < REL


def test_failures_are_reported_not_raised(colloc):
    sol = colloc[(22, 3)]
    t = np.linspace(0.0, 1.0, 11)
    res = bl.scipy_solve(sol.theta, ind.smoothed_options(), (t, sol.fun(t), sol.H), tol=1e-8, max_nodes=15)
    assert not res.success and res.status == 1
    assert "nodes" in res.message
    # a start that makes the model blow up (NaN everywhere): reported, not raised
    bad = bl.scipy_solve(sol.theta, ind.smoothed_options(), (t, np.full((6, len(t)), np.nan), sol.H), tol=1e-6)
    assert not bad.success and bad.status != 0 and bad.message
    # the summary is plain data
    assert set(bl.STATUS_MESSAGES) >= {res.status, bad.status}
    assert res.summary()["status"] == 1
