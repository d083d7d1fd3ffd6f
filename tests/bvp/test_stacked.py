"""Segments stacked with alternating direction (kinetic_bvp.bvp.stacked): a piecewise-smooth
problem with a known solution keeps the full order of Gauss-Legendre collocation (2K = 6 at the
mesh nodes) when its switch is an interface, and the conversions are exact."""
import math

import numpy as np
import pytest

from kinetic_bvp.bvp.newton import Workspace
from kinetic_bvp.bvp.problem import BVP
from kinetic_bvp.bvp.problems import SwitchedOscillator
from kinetic_bvp.bvp.stacked import forward, split, stack, stacked_bvp, unstack

P = SwitchedOscillator()


def _workspace():
    def branch(sign):
        return BVP(n_x=2, n_p=0, n_theta=1, f=lambda x, p, th: [x[1], sign * x[0]],
                   bc_a=lambda x, p, th: [x[0]], bc_b=lambda x, p, th: [x[0] - P.yb])
    # continuity of y and y', and the switch y = 1 at the interface
    bvp = stacked_bvp([branch(1), branch(-1)], lambda j, yl, yr, p, th: [yr[0] - yl[0], yr[1] - yl[1], yl[0] - 1.0])
    return Workspace(bvp, 3, "legendre")


def _solve(ws, N):
    mesh = np.linspace(0.0, 1.0, N + 1)
    start = stack(lambda t, j: np.vstack([1.3 * t, 1.3 + 0 * t]), mesh, ws.collocation(N).tau, [0.0, 0.7, 1.0], 2)
    f, p, info = ws.solve_on_mesh([0.0], mesh, start, [0.7], "newton")
    assert info["success"], info["status"]
    return f, p


def test_interface_and_order_six_at_the_nodes():
    ws = _workspace()
    errs = []
    for N in (4, 8, 16):
        f, p = _solve(ws, N)
        pieces, whole, ends = unstack(f, p, 2, 0)
        assert abs(p[0] - P.xi) < 1e-10 * (4 / N) ** 6 + 1e-13
        # the nodes of every segment in physical x (its own end included)
        errs.append(max(np.abs(q(q.mesh) - P.exact(q.mesh)).max() for q in pieces))
    orders = [math.log2(a / b) for a, b in zip(errs[:-1], errs[1:])]
    # measured: 6.0, 6.0 (a kink inside an interval would give 2)
    assert min(orders) > 5.5, (errs, orders)


def test_unstack_split_and_stack_are_exact_conversions():
    ws = _workspace()
    f, p = _solve(ws, 8)
    pieces, whole, ends = unstack(f, p, 2, 0)
    assert ends[0] == 0.0 and ends[-1] == 1.0 and ends[1] == pytest.approx(P.xi, abs=1e-11)   # N = 8: 1.3e-12
    # the backward segment read from its end: its polynomial is the stacked one at s = 1 - local
    s = np.linspace(0, 1, 37)
    for j, q in enumerate(pieces):
        L = ends[j + 1] - ends[j]
        t = ends[j] + L * s if forward(j) else ends[j + 1] - L * s
        assert np.allclose(q(t), f(s)[2 * j:2 * j + 2], rtol=0, atol=1e-12)
    # split of the concatenation gives the same pieces, end values included
    for a, b in zip(split(whole, ends), pieces):
        assert np.array_equal(a.mesh, b.mesh) and np.allclose(a.Z, b.Z, atol=0) and np.allclose(a.x_end, b.x_end, atol=1e-12)
    # and stacking the pieces back gives the stacked node values
    again = stack(lambda t, j: pieces[j](t), f.mesh, f.tau, ends, 2)
    assert np.allclose(again.node_values(), f.node_values(), atol=1e-12)


def test_branches_of_different_shape_are_refused():
    a = BVP(n_x=2, n_p=0, n_theta=1, f=lambda x, p, th: [x[1], x[0]],
            bc_a=lambda x, p, th: [x[0]], bc_b=lambda x, p, th: [x[0] - 1.0])
    b = BVP(n_x=1, n_p=0, n_theta=1, f=lambda x, p, th: [x[0]],
            bc_a=lambda x, p, th: [], bc_b=lambda x, p, th: [x[0] - 1.0])
    with pytest.raises(ValueError, match="same states"):
        stacked_bvp([a, b], lambda j, yl, yr, p, th: [])
