"""The bumpy-base BVP: residuals, balance laws, independent re-integration, mesh independence,
the dense core against the local rheology, the CLI."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from kinetic_bvp.scenes.incline import problem as inc
from kinetic_bvp.physics import rheology as rh
from kinetic_bvp.scenes.incline.solution import Solution
from kinetic_bvp.scenes.incline.solver import InclineSolver


@pytest.fixture(scope="module")
def solver():
    return InclineSolver()


@pytest.fixture(scope="module")
def thin25(solver):
    sol = solver.solve(inc.theta_vector(25, 4, 0.6, 0.5, math.pi / 3))
    assert sol.converged, sol.message
    return sol


@pytest.fixture(scope="module")
def thick25(solver, thin25):
    sol = solver.solve(inc.theta_vector(25, 20, 0.6, 0.5, math.pi / 3), warm=thin25)
    assert sol.converged, sol.message
    return sol


def test_residuals_below_tolerance(thin25):
    c = thin25.checks
    assert c.nlp_residual < 1e-8          # IPOPT/Newton tolerance 1e-10 on scaled equations
    assert c.boundary_residual < 1e-8
    assert c.defect < 10 * thin25.solver.numerics.defect_tol   # met after refinement (10x slack)


def test_global_balances(thin25):
    pr, V, th = thin25.profiles, thin25.holdup, math.radians(25)
    # S + V sin(theta) is a linear invariant: collocation conserves it to round-off
    assert abs(pr["S"][0] - pr["S"][-1] - V * math.sin(th)) < 1e-9 * pr["S"][0]
    # p is not a state (p = Phi(nu) T): its balance holds only up to the discretisation error
    assert abs(pr["p"][0] - pr["p"][-1] - V * math.cos(th)) < 1e-6 * pr["p"][0]
    assert abs(thin25.integrate_state(2) - V) < 1e-9 * V
    # and the top pressure is the one of eq. (39)
    assert abs(pr["p"][-1] - 0.037) < 1e-9


def test_independent_reintegration_with_an_adaptive_integrator(thin25):
    # scipy's Radau (rtol 1e-10) from the solution's values, in pieces of the depth (integrating the
    # whole depth in one go is ill-posed: the dense core is a saddle of the ODE), compared with
    # the collocation polynomial at the piece ends.  With exact interfaces (the default) the pieces
    # end at the interfaces too, and each is integrated with its own segment's right-hand side
    # (numpy, the package's rhs_y with that branch fixed): nu jumps at the branch switch.
    from kinetic_bvp.scenes.incline.exact import branch_options
    theta, H = thin25.theta, thin25.H
    X = np.vstack([thin25.profiles[k] for k in ("S", "u", "nu", "Q", "T", "V")])
    scale = np.maximum(np.max(np.abs(X), axis=1), 1e-2)
    worst, n_pieces = 0.0, 0
    for f, b in thin25.pieces():
        opts = thin25.options if b is None else branch_options(thin25.options, b)
        rhs = inc.numpy_rhs_y(theta, opts)
        lo, hi = f.mesh[0], f.mesh[-1]
        edges = np.linspace(lo, hi, max(2, int(round(8 * (hi - lo))) + 1))
        for a, c in zip(edges[:-1], edges[1:]):
            x0 = inc.to_physical(f(np.array([a])), thin25.options, True)[:, 0]
            sol = solve_ivp(lambda y, x: rhs(x[:, None])[:, 0], (a * H, c * H), x0, method="Radau",
                            rtol=1e-10, atol=1e-12)
            x1 = inc.to_physical(f.x_end[:, None] if c == hi else f(np.array([c])), thin25.options, True)[:, 0]
            worst = max(worst, float(np.max(np.abs(sol.y[:, -1] - x1) / scale)))
            n_pieces += 1
    assert len(thin25.pieces()) == 3 and n_pieces >= 9      # 25 deg, hold-up 4: three segments
    assert worst < 1e-5, worst


def test_mesh_independence_of_H_and_U(thin25, solver):
    # the criterion: relative change below 1e-4 between the mesh and one twice as fine;
    # with exact interfaces (issue 14) 1e-8: the stacked problem solved again on its halved mesh
    from kinetic_bvp.scenes.incline.exact import halving_change
    dH, dU = halving_change(thin25)
    assert dH < 1e-8 and dU < 1e-8, (dH, dU)


def test_dense_core_approaches_the_local_rheology(thin25, thick25):
    # In the core the full solution is close to local energy balance (eqs 21-26); conduction
    # makes it differ, less so for a thicker flow. Compare G at mid-depth with eq. (44).
    G_core = rh.G_core_from_stress_ratio(0.6, 0.5, math.tan(math.radians(25)))
    errs = []
    for sol in (thin25, thick25):
        i = int(np.argmin(np.abs(sol.profiles["y_over_d"] - 0.5 * sol.H)))
        nu = sol.profiles["nu"][i]
        G = 0.63 * nu / (0.6 - nu)
        errs.append(abs(G - G_core) / G_core)
    assert errs[1] < errs[0] or errs[1] < 0.02
    assert errs[1] < 0.15, errs


def test_dense_core_obeys_the_inertial_number_law(thick25):
    # eq. (28): S/p = k(e, c) I^(2/11); in the core S/p = tan(theta) exactly (29, 31, 40), and the
    # shear rate of the solution gives I = d u' / (p/rho)^1/2. Conduction of fluctuation energy
    # makes the core differ from local balance, at the per-cent level in I for this depth.
    pr = thick25.profiles
    i = int(np.argmin(np.abs(pr["y_over_d"] - 0.5 * thick25.H)))
    t = pr["y_over_d"][i] / thick25.H
    du = thick25.fun(np.array([t]), derivative=True)[1, 0] / thick25.H   # u is not transformed
    I = du / math.sqrt(pr["p"][i] / pr["nu"][i])
    predicted = rh.stress_ratio_from_inertial_number(0.6, 0.5, I)
    assert abs(predicted - math.tan(math.radians(25))) / math.tan(math.radians(25)) < 0.02


def test_velocity_is_monotone_and_positive(thin25):
    u = thin25.profiles["u"]
    assert u[0] > 0 and np.all(np.diff(u) > -1e-12)


@pytest.mark.slow
def test_cli_run_writes_results_and_reports_failure(tmp_path):
    case = tmp_path / "c.yaml"
    case.write_text("inclination_deg: 22\nholdup: [3]\nname: c\n")
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "kinetic_bvp.cli", "run", str(case), "-o", str(out),
                        "--set", "holdup=3.5"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    d = out / "c" / "holdup_3.5"
    summ = json.loads((d / "summary.json").read_text())
    for k in ("H_over_d", "U_over_sqrt_gd", "holdup", "inclination_deg", "converged", "outcome", "message",
              "max_residual", "iterations", "wall_time_s", "mesh_intervals", "degree", "case"):
        assert k in summ
    assert summ["converged"] and summ["case"]["holdup"] == 3.5
    header = (d / "profile.csv").read_text().splitlines()[0]
    assert header == "y_over_d,u,nu,T,S,p,Q,L_over_d,V"
    # by default one overview per case file, no per-case plot and no sensitivities (issue 13, item 6)
    assert not (d / "profiles.png").exists() and (out / "c" / "overview.png").stat().st_size > 1000
    assert summ["sensitivities"] == {"available": False,
                                     "message": "not computed: ask for them with kinetic-bvp run --sensitivities"}
    r = subprocess.run([sys.executable, "-m", "kinetic_bvp.cli", "run", str(case), "-o", str(out),
                        "--set", "holdup=3.5", "--plots", "--sensitivities"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (d / "profiles.png").stat().st_size > 1000
    assert json.loads((d / "summary.json").read_text())["sensitivities"]["available"] is True
    bad = subprocess.run([sys.executable, "-m", "kinetic_bvp.cli", "run", str(case), "-o", str(out),
                          "--set", "holdup_x=3"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "did you mean 'holdup'" in bad.stderr


def test_python_api_and_heap_scene_through_the_cli(tmp_path):
    from kinetic_bvp import solve_case
    sol = solve_case({"inclination_deg": 22, "holdup": 3}, holdup=3.2)
    assert sol.converged and abs(sol.holdup - 3.2) < 1e-12
    assert abs(sol.integrate_state(2) - 3.2) < 1e-9
    out = tmp_path / "heap"
    case = tmp_path / "h.yaml"
    case.write_text("scene: heap\nname: h\ninclination_deg: [25, 31]\nwidth_over_d: 100\n")
    r = subprocess.run([sys.executable, "-m", "kinetic_bvp.cli", "run", str(case), "-o", str(out),
                        "--set", "width_over_d=50"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1                      # 31 deg is beyond the (57) limit: reported, not hidden
    ok = json.loads((out / "h" / "inclination_deg_25" / "summary.json").read_text())
    for k in ("H_over_d", "U_over_sqrt_gd_cos", "flow_rate", "H_over_d_exact_G", "U_over_sqrt_gd_cos_exact_G",
              "flow_rate_exact_G", "outcome", "message", "case"):
        assert k in ok
    assert ok["converged"] and ok["case"]["width_over_d"] == 50
    bad = json.loads((out / "h" / "inclination_deg_31" / "summary.json").read_text())
    assert bad["outcome"] == "beyond_dense_limit" and "(57)" in bad["message"]
