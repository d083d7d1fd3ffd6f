"""A Solution is saved and read back without its solver, and a read-back solution warm-starts a
neighbour (issue 13, item 4).  The expected values are the solution's own before saving (a round
trip must be exact) and a cold solve of the neighbour (an independent path to the same answer)."""
import json
import math

import numpy as np
import pytest

from kinetic_bvp import solve_case
from kinetic_bvp.scenes.incline.solution import Solution

CASE = "configs/fig1_25deg.yaml"


@pytest.fixture(scope="module")
def solved():
    sol = solve_case(CASE, holdup=10)
    assert sol.converged, sol.message
    return sol


def test_round_trip_is_exact_and_needs_no_solver(solved, tmp_path):
    path = solved.save(tmp_path / "s.npz")
    back = Solution.load(path)
    assert back.solver is None
    assert back.H == solved.H and back.U == solved.U and back.flow_rate == solved.flow_rate
    for k, v in solved.profiles.items():
        np.testing.assert_array_equal(back.profiles[k], v)
    assert back.converged and back.outcome == "converged" and back.message == solved.message
    assert back.options == solved.options and back.numerics == solved.numerics
    a, b = solved.summary(), back.summary()
    assert json.dumps(a, sort_keys=True, default=str) == json.dumps(b, sort_keys=True, default=str)
    assert [p.name for p in tmp_path.iterdir()] == ["s.npz"]       # written atomically: no temp left


def test_read_back_solution_warm_starts_a_neighbour(solved, tmp_path):
    back = Solution.load(solved.save(tmp_path / "s.npz"))
    warm = solve_case(CASE, warm=back, holdup=11)
    cold = solve_case(CASE, holdup=11)
    assert warm.converged and cold.converged
    assert abs(warm.H - cold.H) <= 1e-8 * cold.H and abs(warm.U - cold.U) <= 1e-8 * cold.U
    assert warm.stats.get("continuation_path")                     # it did continue from back


def test_a_failed_solution_round_trips(solved, tmp_path):
    sol = Solution.failure(solved.theta, solved.solver, "time_limit", "numerics.time_limit_s reached", 1.5)
    back = Solution.load(sol.save(tmp_path / "f.npz"))
    assert back.outcome == sol.outcome and back.message == sol.message and not back.converged
    assert back.fun is None and np.isnan(back.H)


def test_warm_must_be_converged_and_of_the_same_numerics(solved):
    with pytest.raises(ValueError, match="other model options or numerics"):
        solve_case(CASE, warm=solved, holdup=11, **{"numerics.intervals": 60})
    with pytest.raises(ValueError, match="warm must be a converged Solution"):
        solve_case(CASE, warm=Solution(), holdup=11)


def test_a_file_that_is_not_a_solution_is_refused(tmp_path):
    p = tmp_path / "other.npz"
    np.savez(p, meta=np.array(json.dumps({"format": "something else"})))
    with pytest.raises(ValueError, match="not a kinetic_bvp solution file"):
        Solution.load(p)


def test_an_empty_solution_round_trips_and_nan_checks_stay_nan(tmp_path):
    # a Solution never solved has no options, numerics or polynomial: save and load keep it so,
    # and checks that were NaN (not computed) come back as NaN floats, with worst still a string
    back = Solution.load(Solution().save(tmp_path / "e.npz"))
    assert back.options is None and back.numerics is None and back.fun is None and not back.converged
    assert all(isinstance(v, float) and math.isnan(v) for k, v in back.checks.as_dict().items() if k != "worst")
    assert back.checks.worst == ""
