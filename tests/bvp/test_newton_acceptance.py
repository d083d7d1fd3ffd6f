"""The acceptance test of a Newton iterate (kinetic_bvp.bvp.newton, Workspace._small): a residual
that rounding keeps above both floors is accepted when the Newton correction, the iterate's error
estimate, is below newton_tol (error-oriented, Deuflhard), and only then.

The problem: y'' = -y, y(0) = 0, y(1) = sin 1, with the right-hand side written as
-((B + y)^2 - B^2 - y^2) / (2B), which is -y exactly but rounds at eps B^2 / (2B) ~ 1e-9 for B near
2e7, while its Jacobian (1, by AD) carries no trace of that: the |J| |w| floor does not see it."""
import math

import numpy as np
import pytest

from kinetic_bvp.bvp import newton as nw
from kinetic_bvp.bvp.mesh import MeshFunction, mesh_nodes
from kinetic_bvp.bvp.newton import Workspace
from kinetic_bvp.bvp.problem import BVP

N = 20
BS = np.geomspace(1e7, 1e8, 13)


@pytest.fixture(scope="module")
def setup():
    bvp = BVP(n_x=2, n_p=0, n_theta=1,
              f=lambda x, p, th: [x[1], -((th[0] + x[0]) ** 2 - th[0] ** 2 - x[0] ** 2) / (2 * th[0])],
              bc_a=lambda x, p, th: [x[0]], bc_b=lambda x, p, th: [x[0] - math.sin(1.0)])
    ws = Workspace(bvp)
    mesh = np.linspace(0.0, 1.0, N + 1)
    t = mesh_nodes(mesh, ws.collocation(N).tau)
    vals = 1.01 * np.vstack([np.sin(t), np.cos(t)])
    start = MeshFunction(mesh, ws.collocation(N).tau, vals[:, :-1], vals[:, -1])
    ref, _, st = ws.solve_on_mesh([1.0], mesh, start, np.zeros(0), method="newton")   # B = 1: no rounding
    assert st["success"] and st["residual"] < 1e-12
    return ws, mesh, start, ref


def solves(setup):
    ws, mesh, start, ref = setup
    out = []
    for B in BS:
        f, _, st = ws.solve_on_mesh([B], mesh, start, np.zeros(0), method="newton")
        out.append((st["success"], st["residual"], np.max(np.abs(f.node_values() - ref.node_values()))))
    return out


def test_a_residual_at_its_rounding_floor_is_accepted_on_its_newton_correction(setup):
    out = solves(setup)
    assert all(ok for ok, _, _ in out), out
    # accepted iterates are the solution to the rounding of f (eps B ~ 2e-8 at most, times |J^-1| ~ 0.1)
    assert max(d for _, _, d in out) < 1e-8
    # and the residual is never above the verification's limit
    assert max(r for _, r, _ in out) <= nw.ERROR_ORIENTED_MAX_RESIDUAL


def test_without_the_error_oriented_test_some_of_these_fail(setup, monkeypatch):
    # the premise of the test above: at least one B rounds above both residual floors (measured:
    # B = 2.2e7, |g| = 1.6e-9 against 10 newton_tol = 1e-9), so it is the correction that accepts it
    monkeypatch.setattr(nw, "ERROR_ORIENTED_MAX_RESIDUAL", -1.0)
    out = solves(setup)
    failed = [r for ok, r, _ in out if not ok]
    assert failed and min(failed) > 10 * nw.SolvePolicy().newton_tol
