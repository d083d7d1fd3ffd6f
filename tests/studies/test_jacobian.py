"""Jacobian diagnostics: AD against finite differences, structural rank, block-banded structure, files."""
import json
from pathlib import Path

import numpy as np
import pytest

from kinetic_bvp.io import config as cfg
from kinetic_bvp.studies import jacobian as jc
from kinetic_bvp.studies import runner

ROOT = Path(__file__).resolve().parents[2]
# tolerances of the AD / central-difference comparison (step eps^(1/3) ~ 6e-6 on scaled variables):
# normwise |J_ad - J_fd|_max / |J_ad|_max, and entrywise relative to |J_ad_ij| (floor 1e-8 |J|_max)
FD_NORMWISE_TOL = 1e-6
FD_ENTRYWISE_TOL = 1e-4


#: the single-mesh system of the smoothed switches (the default's exact interfaces stack segments:
#: test_report_of_exact_interfaces_is_the_stacked_system below)
SMOOTHED = ["model.branch_width=0.01", "model.chain_width=0.02"]


@pytest.fixture(scope="module")
def case():
    return cfg.load_cases(ROOT / "configs" / "fig1_22deg.yaml", ["holdup=3"] + SMOOTHED)[0]


def test_report_of_exact_interfaces_is_the_stacked_system():
    # the default: at 22 deg, hold-up 3 the chain-length switch splits the dense flow in two
    # segments, stacked into one system with H and the interface as border columns
    case = cfg.load_cases(ROOT / "configs" / "fig1_22deg.yaml", ["holdup=3"])[0]
    rep = jc.jacobian_report(case, at="solution", dense_limit=0)
    sol = rep["solution"]
    m = len(sol.segments)
    assert m == 2 and rep["border_columns"] == ["H", "xi_1"]
    assert rep["unknowns"] == rep["intervals"] * 4 * 6 * m + 6 * m + m == rep["structural_rank"]
    assert rep["ad_vs_fd"]["max_rel_normwise"] < FD_NORMWISE_TOL
    assert rep["residual_max"] <= 1e-8 and 1 < rep["condition_number"] < 1e12
    # the interface rows sit at the interface's height
    rows_y, _ = jc._depths(rep["_col"], rep["_mesh"], rep["_H"], sol.ends)
    k = [i for i, lab in enumerate(rep["_col"].row_labels()) if lab[1].startswith("interface 1")]
    assert len(k) == 7 and all(abs(rows_y[i] - sol.ends[1] * sol.H) < 1e-12 for i in k)


@pytest.fixture(scope="module")
def solver(case):
    return runner.solver_for(case)


@pytest.fixture(scope="module")
def at_solution(case, solver):
    return jc.jacobian_report(case, at="solution", solver=solver, dense_limit=0)


def test_ad_matches_finite_differences_at_the_guess(case, solver):
    rep = jc.jacobian_report(case, at="guess", solver=solver, dense_limit=0)
    assert rep["intervals"] == case["numerics"]["intervals"]
    assert rep["ad_vs_fd"]["max_rel_normwise"] < FD_NORMWISE_TOL
    assert rep["ad_vs_fd"]["max_rel_entrywise"] < FD_ENTRYWISE_TOL
    assert rep["residual_max"] > 1e-8                    # a guess, not a solution
    assert rep["full_structural_rank"]


def test_structural_rank_and_structure_at_the_solution(at_solution):
    rep = at_solution
    assert rep["outcome"] == "converged" and rep["residual_max"] < 1e-8
    assert rep["structural_rank"] == rep["unknowns"] == rep["rows"] == rep["columns"]
    assert rep["structural_rank_scipy"] == rep["unknowns"]
    assert rep["ad_vs_fd"]["max_rel_normwise"] < FD_NORMWISE_TOL
    assert rep["ad_vs_fd"]["max_rel_entrywise"] < FD_ENTRYWISE_TOL
    # block-banded: without the H column the band stays within about one interval block
    assert rep["lower_bandwidth"] < rep["block_size"] and rep["upper_bandwidth"] < rep["block_size"]
    J = rep["matrix"]
    assert J.shape == (rep["rows"], rep["columns"]) and J.nnz == rep["nnz_structural"]
    assert rep["border_columns"] == ["H"] and rep["border_nnz"] > rep["intervals"]
    assert np.isfinite(rep["condition_number"]) and rep["condition_number"] > 1
    # the smallest singular pair: J v = sigma u with unit vectors
    u = np.array([r["weight"] for r in rep["ill_conditioning_rows"]])
    assert np.all(u[:-1] >= u[1:]) and rep["sigma_min"] > 0
    assert abs(sum(rep["ill_conditioning_by_variable"].values()) - 1) < 1e-9
    row = rep["ill_conditioning_rows"][0]
    assert 0 <= row["y_over_d"] <= rep["_H"] * (1 + 1e-12)


def test_sparse_condition_estimate_agrees_with_the_dense_one(at_solution):
    # on a slice that is cheap densely: the leading 600 x 600 block (square, banded, invertible)
    A = at_solution["matrix"][:600, :600].tocsc()
    sigma, u, v, cond, how, cond1 = jc._smallest_singular(A, dense_limit=10_000)
    dense = np.linalg.svd(A.toarray(), compute_uv=False)
    assert abs(sigma - dense[-1]) < 1e-6 * dense[-1]
    assert abs(cond - dense[0] / dense[-1]) < 1e-6 * cond
    # the 1-norm condition number is within a factor n of the 2-norm one
    assert cond / 600 <= cond1 <= 600 * cond


def test_files_and_residual_figure(tmp_path, at_solution):
    png = jc.residual_figure(at_solution["solution"], tmp_path / "res.png")
    assert png.stat().st_size > 1000
    png = jc.sparsity_figure(at_solution, tmp_path / "spy.png")
    assert png.stat().st_size > 1000
    js = json.loads(json.dumps(jc.json_part(at_solution), default=str))
    assert js["structural_rank"] == at_solution["unknowns"] and "matrix" not in js
    assert not list(tmp_path.glob(".*.tmp"))
