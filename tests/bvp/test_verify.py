"""The generic re-integration check (kinetic_bvp.bvp.verify): RK4 across each interval against the
next node, relative to the state's scale."""
import math

import numpy as np

from kinetic_bvp.bvp.collocation import collocation_matrices
from kinetic_bvp.bvp.mesh import MeshFunction, mesh_nodes
from kinetic_bvp.bvp.problem import BVP
from kinetic_bvp.bvp.verify import reintegration_mismatch, rk4_step_function

# y' = p y, p the unknown, theta unused; the exact solution exp(p t)
GROWTH = BVP(n_x=1, n_p=1, n_theta=1, f=lambda x, p, th: [p[0] * x[0]],
             bc_a=lambda x, p, th: [x[0] - 1.0], bc_b=lambda x, p, th: [x[0] - math.e ** 2])


def _exact(p=2.0, n=8):
    tau = collocation_matrices(3, "legendre")[0]
    mesh = np.linspace(0.0, 1.0, n + 1)
    v = np.exp(p * mesh_nodes(mesh, tau))[None, :]
    return MeshFunction(mesh, tau, v[:, :-1], v[:, -1])


def test_the_exact_solution_passes_to_rk4_accuracy_and_a_wrong_node_is_seen():
    fun = _exact()
    step = rk4_step_function(GROWTH, 16)
    ok = reintegration_mismatch(fun, step, [2.0], [0.0], 1e-2)
    # RK4 with h = 1/128, lambda = 2: local error ~ (2h)^5/120 * e^2 per step, ~1e-10 relative
    assert ok < 1e-8
    bad = MeshFunction(fun.mesh, fun.tau, fun.Z.copy(), fun.x_end.copy())
    bad.Z[0, 4 * 4] *= 1.001                                # the start of interval 4, off by 1e-3
    scale = np.max(np.abs(bad.node_values()))
    got = reintegration_mismatch(bad, step, [2.0], [0.0], 1e-2)
    assert math.isclose(got, 1e-3 * math.exp(2 * 0.5) * math.exp(2 / 8) / scale, rel_tol=1e-3)   # grows across it
    assert reintegration_mismatch(fun, step, [2.0 * 1.01], [0.0], 1e-2) > 100 * ok      # the wrong parameter


def test_a_blow_up_is_infinite_not_nan():
    fun = _exact()
    assert reintegration_mismatch(fun, rk4_step_function(GROWTH, 2), [1e100], [0.0], 1e-2) == math.inf   # overflows
