"""The fit on exact interfaces (issue 14): a case's collocation system is the stacked problem of its
segments, its depth average the sum over the segments, and a segment that vanishes as the
parameters move is followed through in the exact model."""
import numpy as np
import pytest

from kinetic_bvp.studies import fit
from kinetic_bvp.studies.runner import solver_for

SPEC = {"name": "exact", "base": {"restitution": 0.60, "chain_constant": 0.50, "bumpiness": "pi/3"},
        "free": {"bumpiness": {"bounds": [0.5, 1.5]}},
        # 27 deg at H/d = 26: at psi = pi/3 a base layer of 0.013 d has L = d (L_20 < 1 there);
        # it vanishes for psi above 1.0508
        "data": {"points": [{"id": "thin_base_layer", "inclination_deg": 27.0, "H_over_d": 26.0,
                             "U": 12.0, "U_sigma": 0.6}]},
        "compare": None}


@pytest.fixture(scope="module")
def case():
    spec = fit.resolve_fit_spec(SPEC)
    solver = solver_for(dict(spec.base, inclination_deg=25.0, holdup=1.0))
    (sol,) = fit.solve_points(solver, spec, spec.parameters())
    assert sol.converged, sol.message
    (state,) = fit.case_states(solver, spec, [sol])
    return spec, solver, sol, state


def test_a_fit_uses_the_exact_interfaces_of_its_base(case):
    spec, solver, sol, state = case
    assert spec.base["model"]["branch_width"] == 0 and spec.base["model"]["chain_width"] == 0
    assert solver.exact and state.labels == (1, 2, 1, 0) and not state.pinned
    assert 0 < state.p[1] * state.H < 0.05          # the thin base layer with L = d


def test_the_joint_nlp_holds_the_depth_average_of_the_stacked_segments(case):
    # the NLP's lifted U (the sum over the segments of L_j times the integral of u_j) is the
    # solution's own U at the start: an interface length left out would be off by the top layer's share
    spec, solver, sol, state = case
    nlp = fit.FitNLP(solver, spec, [state], spec.parameters())
    assert abs(nlp.model0[0] / sol.U - 1) < 1e-9
    assert abs(nlp.model0[0] / state.vals[1] - 1) < 1e-10      # vals: at the polished root


def test_a_segment_that_vanishes_in_a_step_is_followed_through(case):
    # psi = 1.06: the base layer with L = d is gone; the re-solved state has the new segments, the
    # imposed depth, and the flow of a solve at the same hold-up by the normal path (continuation
    # of the smoothed start from the first solution, then sharpened)
    spec, solver, sol, state = case
    params = dict(spec.parameters(), bumpiness=1.06)
    new = fit.solve_state(solver, spec, spec.points[0], params, state, state.holdup)
    assert new is not None and new.labels == (2, 1, 0)
    assert abs(new.H - 26.0) < 1e-9 and fit.same_topology(solver, new)
    fresh = solver.solve(new.theta, warm=sol)
    assert fresh.converged and fresh.segments == [2, 1, 0]
    assert abs(new.vals[1] / fresh.U - 1) < 1e-6 and abs(new.H / fresh.H - 1) < 1e-6
    # on the old segments such a solve is refused, not taken as a layer of negative thickness
    p = state.p.copy()
    p[1] = -1e-6
    assert fit.same_topology(solver, state) and not fit.same_topology(solver, state.moved(state.fun, p, state.theta,
                                                                                           state.holdup))
