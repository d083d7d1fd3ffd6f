"""Checks of kinetic_bvp/studies/jacobian.py against its documented behaviour (module docstring,
docs/sweeps.md "kinetic-bvp jacobian"), written for the mutation run of issue 17.

The helpers (column colouring, compressed central differences, bandwidths, depths, the smallest
singular pair) are checked on small matrices and functions whose answers are known by hand; the
report on a cheap case (22 deg, hold-up 3 on 20 intervals, the solver's anchor case, which
converges on its initial mesh: n = 487, so the dense 2-norm path is taken) is checked against
numpy / scipy computations of the documented quantities; the figures are read back from the
matplotlib objects before they are saved (as in tests/scenes/test_figure_content.py).
"""
import copy
import json
import math
from pathlib import Path

import casadi as ca
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import scipy.sparse as sps  # noqa: E402
import yaml  # noqa: E402

from kinetic_bvp.io import config as cfg  # noqa: E402
from kinetic_bvp.scenes.incline import starts as gs  # noqa: E402
from kinetic_bvp.scenes.incline import problem as inc  # noqa: E402
from kinetic_bvp.studies import jacobian as jc  # noqa: E402
from kinetic_bvp.physics import model as mdl  # noqa: E402
from kinetic_bvp.studies import runner  # noqa: E402
from kinetic_bvp.bvp.mesh import mesh_nodes  # noqa: E402
from kinetic_bvp.scenes.incline.solution import Solution  # noqa: E402
from kinetic_bvp.scenes.incline.solver import graded_mesh  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
CASE_FILE = ROOT / "configs" / "fig1_22deg.yaml"
OVERRIDES = ["holdup=3", "numerics.intervals=20",       # the smoothed model's single-mesh system
             "model.branch_width=0.01", "model.chain_width=0.02"]
EPS3 = np.finfo(float).eps ** (1.0 / 3.0)      # the documented step: eps^(1/3) max(1, |w_j|), central


@pytest.fixture(scope="module")
def case():
    return cfg.load_cases(CASE_FILE, OVERRIDES)[0]


@pytest.fixture(scope="module")
def solver(case):
    return runner.solver_for(case)


@pytest.fixture(scope="module")
def sol(case, solver):
    s = solver.solve(cfg.theta_of(case))
    assert s.converged, s.message
    return s


@pytest.fixture(scope="module")
def rep(case, solver, sol):
    return jc.jacobian_report(case, at="solution", solver=solver, solution=sol)


@pytest.fixture
def saved(monkeypatch):
    """Figures handed to io.atomic_savefig (fig, path, options); none may stay open."""
    got = []
    monkeypatch.setattr(jc.io, "atomic_savefig", lambda fig, path, **kw: got.append((fig, str(path), kw)))
    before = set(plt.get_fignums())
    yield got
    assert set(plt.get_fignums()) == before, "a figure was left open"


# ---------------------------------------------------------------------------
# helpers on hand-made inputs
# ---------------------------------------------------------------------------
def test_first_case_resolves_and_refuses_heaps(case):
    assert jc._first_case(case) is case                       # already resolved: used as it is
    raw = yaml.safe_load(CASE_FILE.read_text())               # holdup is a list: the first one is taken
    first = jc._first_case(raw)
    assert first["holdup"] == raw["holdup"][0] and "id" in first and first["numerics"]["intervals"] > 0
    assert jc._first_case(raw, ["holdup=7"])["holdup"] == 7
    assert jc._first_case(CASE_FILE, OVERRIDES)["holdup"] == 3
    with pytest.raises(cfg.CaseError, match="incline"):
        jc._first_case(ROOT / "configs" / "heap_fig3.yaml")
    with pytest.raises(ValueError, match="at must be"):
        jc.jacobian_report(case, at="top")


def test_colouring_groups_columns_that_share_no_row():
    # tridiagonal 7 x 7: columns j and j+1, j+2 share a row, so greedy gives j mod 3
    T = sps.diags([np.ones(6), np.ones(7), np.ones(6)], [-1, 0, 1]).tocsc()
    groups = jc.color_columns(T)
    assert [g.tolist() for g in groups] == [[0, 3, 6], [1, 4], [2, 5]]
    assert [g.tolist() for g in jc.color_columns(sps.identity(4, format="csc"))] == [[0, 1, 2, 3]]
    # a random pattern: a partition of the columns, no two columns of a group share a row
    A = sps.random(40, 30, density=0.1, random_state=np.random.default_rng(3), format="csc")
    groups = jc.color_columns(A)
    assert sorted(np.concatenate(groups).tolist()) == list(range(30)) and all(len(g) for g in groups)
    pattern = (A != 0).astype(int)
    for g in groups:
        assert pattern[:, g].sum(axis=1).max() <= 1


def test_central_differences_use_the_documented_step():
    # g_i(w) = (w_i - c_i)^3 (+ w_{i+1} in rows 3 and 4): central differences give 3 (w_i - c_i)^2 + h_i^2
    # on the diagonal (exactly: the odd terms cancel) and 1 above it; at w_i = c_i the diagonal is
    # h_i^2 itself, so the step shows: h_i = eps^(1/3) max(1, |w_i|)
    c = np.array([0.0, 2.0, -3.0, 0.5, 0.0, 1.0])
    w = c + np.array([0.0, 0.0, 0.0, 0.2, -1.5, 0.5])
    upper = np.array([0, 0, 0, 1.0, 1.0])

    def g(x):
        return (x - c) ** 3 + np.append(upper * x[1:], 0.0)
    pattern = sps.csc_matrix(sps.diags([np.ones(6), upper], [0, 1]))
    pattern.eliminate_zeros()
    J = jc.fd_jacobian(g, w, pattern).toarray()
    h = EPS3 * np.maximum(1.0, np.abs(w))
    assert np.allclose(np.diag(J)[:3], h[:3] ** 2, rtol=1e-6, atol=0)      # the step itself, squared
    assert np.allclose(np.diag(J)[3:], 3 * (w - c)[3:] ** 2, rtol=1e-8)
    assert np.allclose(np.diag(J, 1), upper, rtol=1e-8)
    assert np.count_nonzero(np.tril(J, -1)) == 0 and np.count_nonzero(np.triu(J, 2)) == 0
    assert jc.fd_jacobian(g, w, pattern, rel_step=1e-3).toarray()[0, 0] == pytest.approx(1e-6, rel=1e-9)


def test_bandwidths_leave_out_the_border_columns():
    A = np.zeros((6, 6))
    A[np.arange(6), np.arange(6)] = 1.0
    A[4, 1] = A[0, 3] = 1.0          # lower bandwidth 3, upper 3
    A[:, 5] = 1.0                    # the border column: (0, 5) would make the upper bandwidth 5
    assert jc._bandwidths(sps.csc_matrix(A), 1) == (3, 3)
    A[5, 0] = 1.0
    assert jc._bandwidths(sps.csc_matrix(A), 1) == (5, 3)


def test_smallest_singular_pair_and_condition_numbers():
    # a permuted diagonal: singular values 0.5 .. 5, ||A||_1 = 5, ||A^-1||_1 = 2
    d = np.array([2.0, 0.5, 5.0, 1.0, 3.0])
    perm = [3, 0, 4, 1, 2]
    A = sps.csc_matrix((d, (perm, np.arange(5))), shape=(5, 5))
    sigma, u, v, cond, how, cond1 = jc._smallest_singular(A, dense_limit=5)
    assert sigma == pytest.approx(0.5, rel=1e-12)
    assert np.abs(v) == pytest.approx([0, 1, 0, 0, 0], abs=1e-10)     # column 1 carries 0.5
    assert np.abs(u) == pytest.approx([1, 0, 0, 0, 0], abs=1e-10)     # ... in row perm[1] = 0
    assert np.linalg.norm(u) == pytest.approx(1.0) and A @ v == pytest.approx(sigma * u, abs=1e-12)
    assert cond == pytest.approx(10.0, rel=1e-12) and how.startswith("2-norm")     # n <= dense_limit
    assert cond1 == pytest.approx(10.0, rel=1e-12)
    *_, cond_s, how_s, cond1_s = jc._smallest_singular(A, dense_limit=4)
    assert how_s.startswith("1-norm") and cond_s == cond1_s == pytest.approx(10.0, rel=1e-12)


def test_depths_of_rows_and_columns(solver):
    col = solver.collocation(4)
    mesh = np.array([0.0, 0.1, 0.3, 0.6, 1.0])
    H = 2.0
    rows, cols = jc._depths(col, mesh, H)
    rlab, clab = col.row_labels(), col.column_labels()
    assert len(rows) == len(rlab) and len(cols) == len(clab)
    for (kind, _, i, j), y in zip(rlab, rows):
        if kind == "bc_a":
            assert y == 0.0                                   # the base
        elif kind == "bc_b":
            assert y == H                                     # the surface
        elif kind == "continuity":
            assert y == pytest.approx(mesh[i + 1] * H)        # the end of interval i
        else:                                                 # collocation point j of interval i
            assert y == pytest.approx((mesh[i] + (mesh[i + 1] - mesh[i]) * col.tau[j]) * H)
            assert mesh[i] * H < y < mesh[i + 1] * H
    for (name, i, r), y in zip(clab, cols):
        if i < 0:
            assert y is None and name == "H"
        elif i == col.N:
            assert y == H                                     # x_end at t = 1
        else:
            assert y == pytest.approx((mesh[i] + (mesh[i + 1] - mesh[i]) * col.tau[r]) * H)
    assert cols[0] == 0.0 and cols[6] == pytest.approx(mesh[0] + 0.1 * col.tau[1] * H)


def test_text_helpers():
    assert jc._fl(None) is None and jc._fl(np.float64(2.5)) == 2.5 and type(jc._fl(np.float32(1))) is float
    assert jc._row_text(("continuity", "x-momentum (29)", 3, 4), 1.25) == "continuity 'x-momentum (29)' at y/d = 1.25"
    assert jc._col_text(("H", -1, -1), None) == "'H'"
    assert jc._col_text(("u", 2, 1), 0.5) == "'u' at y/d = 0.5"


# ---------------------------------------------------------------------------
# the report at the solution
# ---------------------------------------------------------------------------
def test_report_at_the_solution_sizes_and_structure(rep, sol, case):
    col = rep["_col"]
    N, K = sol.fun.N, sol.fun.K
    n = N * 6 * (K + 1) + 6 + 1                      # N(K+1) node values of 6 states, x(1), H
    J = rep["matrix"]
    assert rep["case"] == f"{case['name']}/{case['id']}"
    assert rep["inclination_deg"] == pytest.approx(22.0) and rep["holdup"] == 3.0
    assert rep["rows"] == rep["columns"] == rep["unknowns"] == n and rep["intervals"] == N
    assert rep["block_size"] == 6 * (K + 1) and rep["degree"] == K
    assert rep["solution"] is sol and rep["outcome"] == "converged"
    assert isinstance(rep["casadi_matrix"], ca.DM) and rep["casadi_matrix"].nnz() == rep["nnz_structural"] == J.nnz
    assert rep["nnz_numeric"] == np.count_nonzero(J.toarray())
    assert rep["density"] == pytest.approx(J.nnz / n ** 2, rel=1e-14)
    assert rep["border_nnz"] == np.count_nonzero(J.toarray()[:, -1])
    assert rep["full_structural_rank"] is True
    P = col.parameters(sol.theta, np.diff(sol.fun.mesh), sol.stats["x_scale"], [sol.H])
    w = col.encode(sol.fun.node_values(), [sol.H], sol.stats["x_scale"], [sol.H])
    assert rep["residual_max"] == pytest.approx(np.max(np.abs(np.array(col.g_fun(w, P)))), rel=1e-12)
    assert 0.0 <= rep["ad_vs_fd"]["time_s"] <= rep["time_s"] < 60.0


def test_report_ad_vs_fd_is_the_documented_measure(rep, sol):
    # docs/sweeps.md: normwise max |dJ| / max |J|; entrywise max |dJ_ij| / |J_ij| (floor 1e-8 max |J|)
    col, J = rep["_col"], rep["matrix"]
    xs = sol.stats["x_scale"]
    P = col.parameters(sol.theta, np.diff(sol.fun.mesh), xs, [sol.H])
    w = col.encode(sol.fun.node_values(), [sol.H], xs, [sol.H])
    Jfd = jc.fd_jacobian(lambda x: np.array(col.g_fun(x, P)).ravel(), w, J).toarray()
    Ja = J.toarray()
    mask = Ja != 0
    dJ = np.abs(Jfd - Ja)[mask]
    scale = np.abs(Ja).max()
    rel = dJ / np.maximum(np.abs(Ja[mask]), 1e-8 * scale)
    a = rep["ad_vs_fd"]
    assert a["max_abs"] == pytest.approx(dJ.max(), rel=1e-12)
    assert a["max_rel_normwise"] == pytest.approx(dJ.max() / scale, rel=1e-12)
    assert a["max_rel_entrywise"] == pytest.approx(rel.max(), rel=1e-12)
    assert a["colours"] == len(jc.color_columns(J))
    # "where": the row (kind, equation) and the column (state) of that largest entrywise discrepancy
    r, c = np.argwhere(mask)[np.argmax(rel)]
    rl, cl = col.row_labels()[r], col.column_labels()[c]
    assert a["where"].startswith(f"row {rl[0]} '{rl[1]}' at y/d = ") and f", column '{cl[0]}'" in a["where"]


def test_report_condition_and_smallest_singular_pair(rep):
    col, J = rep["_col"], rep["matrix"]
    s = np.linalg.svd(J.toarray(), compute_uv=False)
    assert rep["condition_method"].startswith("2-norm")                # n = 487 <= DENSE_LIMIT
    assert rep["condition_number"] == pytest.approx(s[0] / s[-1], rel=1e-6)
    assert rep["sigma_min"] == pytest.approx(s[-1], rel=1e-6)
    assert rep["condition_1norm_estimate"] >= rep["condition_number"] / rep["rows"]
    # weights summed by equation and by variable: unit vectors, so each sums to 1; largest first
    by_eq, by_var = rep["ill_conditioning_by_equation"], rep["ill_conditioning_by_variable"]
    bc = {f"bc_a: {n}" for n in mdl.BASE_CONDITIONS} | {f"bc_b: {n}" for n in mdl.TOP_CONDITIONS}
    assert set(by_eq) == set(mdl.EQUATION_NAMES) | bc
    assert set(by_var) == set(inc.TRANSFORMED_NAMES) | {"H"}
    for d in (by_eq, by_var):
        vals = list(d.values())
        assert sum(vals) == pytest.approx(1.0, abs=1e-12) and vals == sorted(vals, reverse=True)
    rows, cols = jc._depths(col, rep["_mesh"], rep["_H"])
    rlab, clab = col.row_labels(), col.column_labels()
    for key, lab, depth in (("ill_conditioning_rows", rlab, rows), ("ill_conditioning_columns", clab, cols)):
        entries = rep[key]
        assert len(entries) == 8                                        # top = 8 by default
        weights = [e["weight"] for e in entries]
        assert weights == sorted(weights, reverse=True) and 0 < weights[0] <= 1
        assert sum(x * x for x in weights) <= 1 + 1e-12
        for e in entries:
            i = e["row"] if "row" in e else e["column"]
            if "row" in e:
                assert (e["kind"], e["equation"], e["interval"]) == lab[i][:3]
            else:
                assert (e["variable"], e["interval"]) == lab[i][:2]
            assert e["y_over_d"] == depth[i]


def test_json_part_and_summary_text(rep):
    js = jc.json_part(rep)
    assert not {"matrix", "casadi_matrix", "solution"} & set(js) and not any(k.startswith("_") for k in js)
    back = json.loads(json.dumps(js))                 # plain JSON, no default= needed
    assert back["structural_rank"] == rep["unknowns"] and back["ad_vs_fd"]["colours"] == rep["ad_vs_fd"]["colours"]
    text = jc.summary_text(rep)
    lines = text.splitlines()
    assert lines[0].startswith(f"{rep['case']} at the solution")
    assert "(full)" in text and "AD vs central FD" in text and "smallest singular value" in text
    i = lines.index("  smallest singular vector, largest row weights:")
    j = lines.index("  largest column weights:")
    assert j > i + 1                                  # some rows are listed, each with its depth
    for line, r in zip(lines[i + 1:j], rep["ill_conditioning_rows"]):
        assert r["equation"] in line and "y/d = " in line        # every row has a depth
    for line, c in zip(lines[j + 1:], rep["ill_conditioning_columns"]):
        assert line.split()[0] == c["variable"] and ("y/d = " in line) == (c["y_over_d"] is not None)
    assert len(lines) > j + 1


# ---------------------------------------------------------------------------
# the report at the guess, and its degenerate branches
# ---------------------------------------------------------------------------
def test_report_at_the_guess_uses_the_solvers_cold_start(case, solver):
    # at="guess": the dense-core guess on the graded initial mesh with the scales the solver itself
    # uses for that cold start (its stats["x_scale"]; the guess has Q = 0, so Q's scale is a floor)
    rep = jc.jacobian_report(CASE_FILE, at="guess", overrides=OVERRIDES, dense_limit=0)
    th = cfg.theta_of(case)
    build = lambda tn: gs.dense_core_guess(th, solver.options, tn)        # noqa: E731
    _, _, st = solver.solve_from_profile(th, build, method="newton")
    nm = solver.numerics
    mesh = graded_mesh(nm.intervals, nm.grading)
    col = solver.collocation(nm.intervals)
    X, H0 = build(mesh_nodes(mesh, col.tau))
    X = inc.to_solver(X, solver.options, nm.transformed)
    xs = st["x_scale"]
    w = col.encode(X, [H0], xs, [H0])
    J = np.array(col.jacobian_function()(w, col.parameters(th, np.diff(mesh), xs, [H0])))
    assert rep["intervals"] == nm.intervals and rep["at"] == "guess" and "solution" not in rep
    assert np.allclose(rep["matrix"].toarray(), J, rtol=1e-12, atol=0)
    assert rep["residual_max"] > 1e-6 and "ad_vs_fd" in rep                # fd is on by default
    assert rep["condition_method"].startswith("1-norm") and rep["condition_number"] == rep["condition_1norm_estimate"]


def test_exact_agreement_and_a_failed_factorisation_are_reported(case, solver, monkeypatch):
    monkeypatch.setattr(jc, "fd_jacobian", lambda g, w, Js: Js.copy())     # FD == AD bit for bit

    def singular(*a, **k):
        raise RuntimeError("Factor is exactly singular")
    monkeypatch.setattr(jc, "_smallest_singular", singular)
    rep = jc.jacobian_report(case, at="guess", solver=solver)
    a = rep["ad_vs_fd"]
    assert a["max_abs"] == a["max_rel_normwise"] == a["max_rel_entrywise"] == 0.0 and a["where"] == ""
    assert rep["condition_number"] == math.inf
    assert rep["condition_method"] == "failed: RuntimeError: Factor is exactly singular"
    text = jc.summary_text(rep)
    assert "smallest singular value" not in text and "inf" in text
    bare = jc.jacobian_report(case, at="guess", solver=solver, fd=False)
    assert "ad_vs_fd" not in bare and "AD vs central FD" not in jc.summary_text(bare)


def test_entrywise_measure_has_a_floor_for_ad_zeros(case, solver, monkeypatch):
    # an entry that AD gives as an (explicit, structural) zero but central differences do not: its
    # relative discrepancy is taken against the floor 1e-8 max |J| (tests/studies/test_jacobian.py, FD_ENTRYWISE_TOL)
    picked = {}

    def fd(g, w, Js):
        Jfd = Js.copy().tocsc()
        i = int(np.flatnonzero(Jfd.data == 0)[0])           # the guess has Q = 0: a few AD zeros
        Jfd.data[i] = 1e-9
        picked["i"] = i
        return Jfd
    monkeypatch.setattr(jc, "fd_jacobian", fd)
    rep = jc.jacobian_report(case, at="guess", solver=solver, dense_limit=0)
    J = rep["matrix"].tocsc()
    scale = np.max(np.abs(J.data))
    a = rep["ad_vs_fd"]
    assert a["max_abs"] == 1e-9 and a["max_rel_normwise"] == pytest.approx(1e-9 / scale, rel=1e-12)
    assert a["max_rel_entrywise"] == pytest.approx(1e-9 / (1e-8 * scale), rel=1e-12)
    col = np.searchsorted(J.indptr, picked["i"], side="right") - 1
    row = J.indices[picked["i"]]
    rl, cl = rep["_col"].row_labels()[row], rep["_col"].column_labels()[col]
    assert a["where"].startswith(f"row {rl[0]} '{rl[1]}'") and f"column '{cl[0]}'" in a["where"]


def test_a_case_without_a_solution_raises(case, solver):
    failed = Solution.failure(cfg.theta_of(case), solver, "no_start", "test", 0.0)
    with pytest.raises(RuntimeError, match="did not solve"):
        jc.jacobian_report(case, at="solution", solver=solver, solution=failed)


# ---------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------
def test_sparsity_figure_shows_the_pattern_and_a_zoom(rep, saved, tmp_path):
    out = jc.sparsity_figure(rep, tmp_path / "spy.png")
    assert out == tmp_path / "spy.png"
    (fig, path, kw), = saved
    assert path == str(tmp_path / "spy.png")
    whole, zoom = fig.axes
    J = rep["matrix"]
    (pts,) = whole.lines
    assert len(pts.get_xdata()) == J.nnz                        # every structural nonzero is a marker
    assert f"{rep['rows']} x {rep['columns']}" in whole.get_title() and str(rep["nnz_structural"]) in whole.get_title()
    b = rep["block_size"] * 3 + 6                               # three interval blocks and a margin
    (zp,) = zoom.lines
    assert len(zp.get_xdata()) == np.count_nonzero(J[:b, :b].toarray())
    assert max(zp.get_xdata()) < b and max(zp.get_ydata()) < b
    assert "first 3 interval blocks" in zoom.get_title()
    assert rep["case"] in fig._suptitle.get_text() and "H" in fig._suptitle.get_text()


def test_residual_figure_plots_the_defect_against_depth(sol, saved, tmp_path):
    sv, fun = sol.solver, sol.fun
    jc.residual_figure(sol, tmp_path / "res.png")
    (fig, path, kw), = saved
    (ax,) = fig.axes
    _, per_state = sv.defect_per_interval(fun, sol.H, sol.theta, np.asarray(sol.stats["x_scale"]))
    y_mid = 0.5 * (fun.mesh[:-1] + fun.mesh[1:]) * sol.H       # the middle of each interval, in diameters
    curves = ax.lines[:-1]
    assert len(curves) == per_state.shape[0] == 6
    for q, line in enumerate(curves):
        assert np.allclose(line.get_xdata(), per_state[q], rtol=1e-12) and np.allclose(line.get_ydata(), y_mid)
        assert line.get_label().startswith(sv.bvp.eq_names[q])
    tol_line = ax.lines[-1]
    assert np.all(np.asarray(tol_line.get_xdata()) == sv.numerics.defect_tol)        # the default tolerance
    assert ax.get_xscale() == "log" and ax.get_xlabel() and ax.get_ylabel() == "y/d"
    assert sol.outcome in ax.get_title() and f"{fun.N} intervals" in ax.get_title()
    assert ax.get_legend() is not None
    # no x_scale in the stats: unit scales; an explicit tol is drawn instead of the default
    bare = copy.copy(sol)
    bare.stats = {k: v for k, v in sol.stats.items() if k != "x_scale"}
    jc.residual_figure(bare, tmp_path / "res2.png", tol=1e-7)
    (ax2,) = saved[1][0].axes
    _, ones = sv.defect_per_interval(fun, sol.H, sol.theta, np.ones(6))
    assert np.allclose(ax2.lines[0].get_xdata(), ones[0], rtol=1e-12)
    assert np.all(np.asarray(ax2.lines[-1].get_xdata()) == 1e-7)


def test_residual_figure_exact_zeros_and_missing_polynomial(sol, saved, tmp_path, monkeypatch):
    sv = copy.copy(sol.solver)
    per_state = np.full((6, sol.fun.N), 1e-5)
    per_state[3] = 0.0                        # an equation solved exactly: nothing to draw on a log axis
    per_state[0, :2] = 0.0                    # single exact zeros are left out of a curve
    monkeypatch.setattr(sv, "defect_per_interval", lambda *a: (per_state.max(axis=0), per_state))
    s = copy.copy(sol)
    s.solver = sv
    jc.residual_figure(s, tmp_path / "res.png")
    (ax,) = saved[0][0].axes
    assert len(ax.lines[3].get_xdata()) == 0 and ax.lines[3].get_label().endswith(": exactly 0")
    x0 = np.asarray(ax.lines[0].get_xdata(), float)
    assert np.all(np.isnan(x0[:2])) and np.all(x0[2:] == 1e-5)
    with pytest.raises(ValueError, match="no collocation polynomial"):
        jc.residual_figure(Solution.failure(sol.theta, sol.solver, "no_start", "test", 0.0), tmp_path / "x.png")


# ---------------------------------------------------------------------------
# the command
# ---------------------------------------------------------------------------
def _run(tmp_path, solver, monkeypatch, at, solve=None):
    if solve is not None:
        solver = copy.copy(solver)
        monkeypatch.setattr(solver, "solve", solve)
    monkeypatch.setattr(runner, "solver_for", lambda case: solver)
    said = []
    out = jc.run_jacobian(CASE_FILE, tmp_path, OVERRIDES, at=at, echo=said.append)
    return out, "\n".join(said)


def test_run_jacobian_writes_reports_and_figures(tmp_path, solver, sol, monkeypatch):
    out, said = _run(tmp_path, solver, monkeypatch, "both", solve=lambda theta: sol)
    assert out["ok"] is True and set(out["reports"]) == {"guess", "solution"}
    g, s = out["reports"]["guess"], out["reports"]["solution"]
    assert g["sparsity_png"] == "jacobian_guess_sparsity.png" and "residual_png" not in g
    assert s["sparsity_png"] == "jacobian_solution_sparsity.png" and s["residual_png"] == "residuals.png"
    for name in ("jacobian_guess_sparsity.png", "jacobian_solution_sparsity.png", "residuals.png", "jacobian.json"):
        assert (tmp_path / name).stat().st_size > 0, name
    on_disk = json.loads((tmp_path / "jacobian.json").read_text())
    assert on_disk["ok"] is True and on_disk["reports"]["solution"]["structural_rank"] == s["unknowns"]
    assert "at the guess" in said and "at the solution" in said and "AD vs central FD" in said
    assert f"wrote {tmp_path / 'jacobian.json'}" in said and f"wrote {tmp_path / 'residuals.png'}" in said
    assert f"wrote {tmp_path / 'jacobian_guess_sparsity.png'}" in said
    assert "largest column weights" in said


def test_run_jacobian_says_when_the_case_fails(tmp_path, solver, sol, monkeypatch, case, saved):
    failed = Solution.failure(cfg.theta_of(case), solver, "no_start", "nothing worked", 0.0)
    out, said = _run(tmp_path / "a", solver, monkeypatch, "solution", solve=lambda theta: failed)
    assert out["ok"] is False and "did not solve" in out["reports"]["solution"]["error"]
    assert said.startswith("solution: ") and (tmp_path / "a" / "jacobian.json").exists()
    # converged by the solver but not verified: the report is written, the run is not ok
    unverified = copy.copy(sol)
    unverified.converged, unverified.outcome = False, "not_verified"
    out, _ = _run(tmp_path / "b", solver, monkeypatch, "solution", solve=lambda theta: unverified)
    assert out["ok"] is False and out["reports"]["solution"]["outcome"] == "not_verified"


def test_run_jacobian_fails_on_a_rank_deficient_jacobian(tmp_path, solver, monkeypatch, saved):
    real = jc.jacobian_report
    monkeypatch.setattr(jc, "jacobian_report", lambda *a, **k: {**real(*a, **k), "full_structural_rank": False})
    out, said = _run(tmp_path, solver, monkeypatch, "guess")
    assert out["ok"] is False and set(out["reports"]) == {"guess"} and "(DEFICIENT)" in said
