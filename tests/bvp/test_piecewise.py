"""Piecewise-smooth BVPs with exact interfaces (kinetic_bvp.bvp.piecewise, issue 14 item 1).

The problem: y'' = y where y < 1, y'' = -y where y > 1, y(0) = 0, y(1) = 1.3.  Its solution is
A sinh x up to the switch at xi (A sinh xi = 1), then cos(x - xi) + A cosh(xi) sin(x - xi), with A
and xi from the two conditions (solved here to 1e-15).  Smooth on each side, with a jump of y''
at xi: collocation with the interface as an unknown must converge at the order of a smooth
problem; a tanh blend of the branches cannot do better than its width.
"""
import math

import numpy as np
import pytest

from kinetic_bvp.bvp.piecewise import solve_piecewise_bvp, topology

from kinetic_bvp.bvp.problems import SwitchedOscillator

P = SwitchedOscillator(1.3)
YB, A, XI = P.yb, P.A, P.xi
FUNS, SWITCH, BC, exact = P.funs, P.switch, P.bc, P.exact


def _guess(slope=None):
    return P.guess(slope)


def test_the_interface_and_the_solution_to_the_tolerance():
    assert abs(A * math.sinh(XI) - 1.0) < 1e-14 and abs(exact([1.0])[0, 0] - YB) < 1e-14
    r = solve_piecewise_bvp(FUNS, SWITCH, BC, *_guess(), tol=1e-8)
    assert r.success, r.message
    assert r.branches == [0, 1] and abs(r.interfaces[0] - XI) < 1e-10
    xs = np.linspace(0, 1, 2001)
    err = np.abs(r.sol(xs) - exact(xs)).max()
    assert err < 1e-7, err                         # the tolerance bounds a relative error of ~1e-8
    assert r.error_estimate <= 1e-8 and len(r.stacked.x) < 60


def _node_error(res, N):
    return P.uniform_mesh_error(res, N)


def test_the_convergence_order_of_a_smooth_problem_is_recovered():
    # Gauss-Legendre with K = 3 points converges at order 2K = 6 at the mesh nodes of a smooth
    # problem; with the interface an unknown, this piecewise problem does too (a bug in the
    # mapping of a segment, e.g. a missing length factor, makes it wrong at every N)
    r = solve_piecewise_bvp(FUNS, SWITCH, BC, *_guess(), tol=1e-8)
    errs = [_node_error(r, N)[0] for N in (2, 4, 8)]
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert all(o > 5.0 for o in orders), (errs, orders)
    assert abs(_node_error(r, 8)[1] - XI) < 1e-9


def test_a_smoothed_switch_is_only_as_good_as_its_width():
    # the same problem with a tanh blend of width 1e-3 solved by solve_bvp to a tight tolerance:
    # it converges to the smoothed model, 1e-5..1e-3 away from the exact one
    from kinetic_bvp.bvp import solve_bvp
    w = 1e-3

    def fun(x, y):
        sig = 0.5 * (1.0 + np.tanh((y[0] - 1.0) / w))
        return np.array([y[1], y[0] * (1.0 - 2.0 * sig)], dtype=object)
    x, y = _guess()
    res = solve_bvp(fun, lambda ya, yb: np.array([ya[0], yb[0] - YB], dtype=object), x, y, tol=1e-8,
                    max_nodes=20000)
    xs = np.linspace(0, 1, 2001)
    err_smooth = np.abs(res.sol(xs) - exact(xs)).max()
    r = solve_piecewise_bvp(FUNS, SWITCH, BC, x, y, tol=1e-8)
    err_exact = np.abs(r.sol(xs) - exact(xs)).max()
    assert err_smooth > 1e-6 and err_exact < 1e-3 * err_smooth, (err_smooth, err_exact)
    assert len(res.x) > len(r.stacked.x)           # and the blend's layer costs nodes


def test_a_crossing_the_start_did_not_have_is_found_and_solved():
    # the start y = 0.5 x never reaches the switch: one segment on branch 0; its solution does
    # cross (it must reach 1.3), so the problem is split there and solved again
    x, y = _guess(slope=0.5)
    assert topology(SWITCH, x, y)[0] == [0]
    r = solve_piecewise_bvp(FUNS, SWITCH, BC, x, y, tol=1e-8)
    assert r.success and [b for b, _ in r.passes] == [[0], [0, 1]]
    assert abs(r.interfaces[0] - XI) < 1e-10


def test_jump_conditions_replace_continuity():
    # y' jumps by a factor 2 at the interface: the solution's slope right of xi is twice the left one
    jump = lambda yl, yr, p: [yr[0] - yl[0], yr[1] - 2.0 * yl[1]]      # noqa: E731
    r = solve_piecewise_bvp(FUNS, SWITCH, BC, *_guess(), jump=jump, tol=1e-8)
    assert r.success, r.message
    xi = r.interfaces[0]
    left, right = r.sol([xi - 1e-12])[:, 0], r.sol([xi + 1e-12])[:, 0]
    assert left[0] == pytest.approx(1.0, abs=1e-9) and right[0] == pytest.approx(1.0, abs=1e-9)
    assert right[1] == pytest.approx(2.0 * left[1], rel=1e-8)
    assert abs(xi - XI) > 1e-3                     # another solution than the continuous one


def test_two_interfaces_appear_and_are_placed_exactly():
    # y'' = -12 below 1, -6 above, y(0) = y(1) = 0: by symmetry the interfaces are at 1/3 and 2/3
    # and y = 5x - 6x^2 left of 1/3.  From y = 0 (no crossing) the first solve (y'' = -12 everywhere)
    # crosses 1 twice: the problem is split into three segments and solved again
    funs = (lambda x, y: [y[1], -12.0 + 0.0 * y[0]], lambda x, y: [y[1], -6.0 + 0.0 * y[0]])
    bc = lambda ya, yb: [ya[0], yb[0]]                                     # noqa: E731
    x = np.linspace(0, 1, 11)
    r = solve_piecewise_bvp(funs, SWITCH, bc, x, np.zeros((2, 11)), tol=1e-8)
    assert r.success, r.message
    assert [b for b, _ in r.passes] == [[0], [0, 1, 0]]
    np.testing.assert_allclose(r.interfaces, [1 / 3, 2 / 3], atol=1e-10)
    xs = np.linspace(0, 1 / 3, 50)
    np.testing.assert_allclose(r.sol(xs)[0], 5 * xs - 6 * xs ** 2, atol=1e-9)


def test_the_topology_can_come_from_a_smoothed_companion():
    # from y = 0.5 x the straight line has no crossing; the companion solve (width 1e-2) has it,
    # so one stacked solve suffices
    x, y = _guess(slope=0.5)
    r = solve_piecewise_bvp(FUNS, SWITCH, BC, x, y, tol=1e-8, companion_width=1e-2)
    assert r.success and [b for b, _ in r.passes] == [[0, 1]]
    assert abs(r.passes[0][1][0] - XI) < 5e-2 and abs(r.interfaces[0] - XI) < 1e-10


def test_a_topology_still_changing_when_the_passes_are_spent_is_a_failure():
    # one pass only, from a start without the crossing: the solve is on the wrong topology, said so
    x, y = _guess(slope=0.5)
    r = solve_piecewise_bvp(FUNS, SWITCH, BC, x, y, tol=1e-8, max_passes=1)
    assert not r.success and r.status == 2 and "topology still changed after 1 solves" in r.message
    assert r.branches == [0] and r.interfaces.size == 0 and "[0, 1]" in r.message
