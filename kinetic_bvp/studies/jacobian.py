"""Diagnostics of the collocation system's Jacobian and of the solution's defect.

:func:`jacobian_report` builds the collocation NLP of an incline case
(:meth:`InclineSolver.collocation`), evaluates the constraint Jacobian dg/dw
(:meth:`Collocation.jacobian_function`, CasADi AD, scaled variables and scaled
equations exactly as the solver sees them) at

* ``at="guess"``: the solver's first cold start for the case, the dense-core
  guess (:func:`guess.dense_core_guess`) at the case's own parameters on the
  graded initial mesh (``numerics.intervals``, ``numerics.grading``), with the
  solver's variable scales (max |x| per state).
* ``at="solution"``: the converged solution (:meth:`InclineSolver.solve`) on its
  final, adapted mesh with the solver's variable scales of that mesh (and H
  scaled by itself).

and reports size, nnz, the block-banded structure (bandwidths without the dense
H column), the structural rank (``casadi.sprank``; scipy's ``structural_rank``
as a cross-check), a condition number (2-norm by ``numpy.linalg.cond`` on the
dense matrix if n <= 6000, else a 1-norm estimate ``||J||_1 ||J^-1||_1`` with
``scipy.sparse.linalg.onenormest`` on an LU factorisation), the largest relative
discrepancy between the AD Jacobian and central finite differences (columns
grouped by a greedy colouring of the sparsity, so 2 x colours evaluations of g),
and the rows (equation, depth) and columns (state, depth) carrying the smallest
singular vectors (dense SVD if n <= 6000, else inverse iteration on J^T J with
the LU factors).

:func:`residual_figure` plots the per-equation defect of a solution against depth.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from ..io import config as cfg
from ..scenes import scene_of
from ..scenes.incline import starts as gs
from ..scenes.incline import problem as inc
from ..io import files as io
from ..bvp.mesh import graded_mesh, mesh_nodes
from ..physics import model as mdl

DENSE_LIMIT = 6000


# ---------------------------------------------------------------------------
def _first_case(case_or_path, overrides=()):
    if isinstance(case_or_path, dict):
        case = case_or_path
        if "id" in case and "numerics" in case and "model" in case:
            return case                                   # already resolved
        cases = cfg.resolve(cfg.apply_overrides(case, overrides))
    else:
        cases = cfg.load_cases(case_or_path, overrides)
    if not scene_of(cases[0]).bvp:
        raise cfg.CaseError("the Jacobian report is for incline cases (a heap case has no BVP)")
    return cases[0]


def _state_at_guess(solver, theta):
    """(col, w, P, mesh, H, theta used, note) at the solver's cold start (see module docstring).
    With exact interfaces the first system solved is the smoothed start's (``solver.companion``)."""
    if getattr(solver, "exact", False):
        col, w, P, mesh, H, th, note = _state_at_guess(solver.companion, theta)
        return col, w, P, mesh, H, th, (note + f" (the smoothed start of the exact interfaces: switch blended "
                                        f"over {solver.numerics.homotopy_width:g})")
    nm = solver.numerics
    mesh = graded_mesh(nm.intervals, nm.grading)
    col = solver.collocation(nm.intervals)
    tn = mesh_nodes(mesh, col.tau)
    th = np.array(theta, float)
    note = "dense-core guess at the case's parameters (the solver's first cold start) on the graded initial mesh"
    g = gs.dense_core_guess(th, solver.options, tn)
    X, H0 = g
    X = inc.to_solver(X, solver.options, nm.transformed)
    xs, ps = col.scales(X, [H0], solver.workspace.policy.scale_floor)
    w = col.encode(X, [H0], xs, ps)
    P = col.parameters(th, np.diff(mesh), xs, ps)
    return col, w, P, mesh, float(H0), th, note


def _state_at_solution(solver, theta, sol=None):
    sol = sol if sol is not None else solver.solve(theta)
    if sol.fun is None:
        raise RuntimeError(f"the case did not solve ({sol.outcome}): {sol.message}")
    if sol.segments is not None:                  # the stacked problem of the exact interfaces
        sk = sol.stats["stacked"]
        labels, fun, p = sk.labels, sk.fun, sk.p
        col = solver.interfaces.workspace(labels, sk.pinned).collocation(fun.N)
        w = col.encode(fun.node_values(), p, sk.x_scale, sk.p_scale)
        P = col.parameters(sol.theta, np.diff(fun.mesh), sk.x_scale, sk.p_scale)
        note = (f"converged solution ({sol.outcome}) with exact interfaces: {len(labels)} segments stacked "
                f"({sol.stats.get('segments_text', '')}), each on the final mesh of {fun.N} intervals")
        return col, w, P, fun.mesh, float(sol.H), np.asarray(sol.theta), note, sol
    fun = sol.fun
    col = solver.collocation(fun.N)
    xs = np.asarray(sol.stats.get("x_scale"), float)
    ps = np.array([max(sol.H, 1e-2)])
    w = col.encode(fun.node_values(), [sol.H], xs, ps)
    P = col.parameters(sol.theta, np.diff(fun.mesh), xs, ps)
    note = f"converged solution ({sol.outcome}) on its final mesh of {fun.N} intervals"
    return col, w, P, fun.mesh, float(sol.H), np.asarray(sol.theta), note, sol


def to_scipy(J):
    """casadi DM (sparse) -> scipy.sparse.csc_matrix with the same structural pattern."""
    import scipy.sparse as sps
    r, c = J.sparsity().get_triplet()
    return sps.csc_matrix((np.array(J.nonzeros(), float), (np.array(r, int), np.array(c, int))), shape=J.shape)


def color_columns(Js) -> list[np.ndarray]:
    """Greedy colouring: groups of columns that share no row (for compressed finite differences)."""
    import scipy.sparse as sps
    Jc = sps.csc_matrix(Js)
    Jr = sps.csr_matrix(Js)
    n = Jc.shape[1]
    color = np.full(n, -1)
    for j in range(n):
        rows = Jc.indices[Jc.indptr[j]:Jc.indptr[j + 1]]
        used = set()
        for r in rows:
            used.update(color[Jr.indices[Jr.indptr[r]:Jr.indptr[r + 1]]].tolist())
        k = 0
        while k in used:
            k += 1
        color[j] = k
    return [np.flatnonzero(color == k) for k in range(color.max() + 1)]


def fd_jacobian(g, w, Js, rel_step=None):
    """Central-difference Jacobian of g at w on the sparsity of Js (compressed by column colouring)."""
    import scipy.sparse as sps
    eps = rel_step or np.finfo(float).eps ** (1.0 / 3.0)
    Jc = sps.csc_matrix(Js)
    rows_out, cols_out, vals = [], [], []
    for group in color_columns(Js):
        step = eps * np.maximum(1.0, np.abs(w[group]))
        wp, wm = w.copy(), w.copy()
        wp[group] += step
        wm[group] -= step
        d = (g(wp) - g(wm))
        for j, hj in zip(group, step):
            rows = Jc.indices[Jc.indptr[j]:Jc.indptr[j + 1]]
            rows_out.append(rows)
            cols_out.append(np.full(len(rows), j))
            vals.append(d[rows] / (2.0 * hj))
    return sps.csc_matrix((np.concatenate(vals), (np.concatenate(rows_out), np.concatenate(cols_out))),
                          shape=Js.shape)


def _depths(col, mesh, H, ends=None):
    """y/d of every row and every column (None for the H column).  ``ends``: the segment ends of a
    stacked problem (:mod:`kinetic_bvp.bvp.stacked`), whose names carry their segment as '[j]'."""
    from ..bvp.stacked import forward, segment_of
    h = np.diff(mesh)
    tau = col.tau

    def y(t, name):
        if ends is None:
            return t * H
        j = segment_of(name) or 0
        L = ends[j + 1] - ends[j]
        return (ends[j] + L * t if forward(j) else ends[j + 1] - L * t) * H

    rows = []
    for kind, name, i, j in col.row_labels():
        if kind in ("bc_a", "bc_b") and ends is not None and name.startswith("interface "):
            rows.append(float(ends[int(name.split()[1].rstrip(":"))]) * H)
            continue
        if kind == "bc_a":
            t = 0.0
        elif kind == "bc_b":
            t = 1.0
        elif kind == "continuity":
            t = mesh[i + 1]
        else:
            t = mesh[i] + h[i] * tau[j]
        rows.append(y(t, name) if kind not in ("bc_a", "bc_b") or ends is None else
                    (0.0 if name in col.bvp.bc_a_names[:3] and kind == "bc_a" else H))
    cols = []
    for name, i, r in col.column_labels():
        if i < 0:
            cols.append(None)
        elif i == col.N:
            cols.append(y(1.0, name))
        else:
            cols.append(y(mesh[i] + h[i] * tau[r], name))
    return rows, cols


def _bandwidths(Js, n_border):
    """Lower / upper bandwidth and block bandwidth (in interval blocks) without the last n_border columns."""
    import scipy.sparse as sps
    C = sps.coo_matrix(Js)
    keep = C.col < Js.shape[1] - n_border
    r, c = C.row[keep], C.col[keep]
    return int(np.max(r - c)), int(np.max(c - r))


def _smallest_singular(Js, dense_limit=DENSE_LIMIT, iters=30):
    """(sigma_min, left vector u, right vector v, cond, method, cond_1_estimate).

    The singular pair comes from inverse iteration on J^T J with a sparse LU
    (cheap at any size); the condition number is ``numpy.linalg.cond`` (2-norm,
    singular values of the dense matrix) if n <= dense_limit, else the 1-norm
    estimate ``||J||_1 ||J^-1||_1`` (scipy ``onenormest``), which is always reported too.
    """
    import scipy.sparse.linalg as spla
    n = Js.shape[0]
    lu = spla.splu(Js.tocsc())
    solve, solve_t = lu.solve, (lambda b: lu.solve(b, trans="T"))
    inv = spla.LinearOperator(Js.shape, matvec=solve, rmatvec=solve_t, dtype=float)
    cond1 = float(spla.onenormest(Js) * spla.onenormest(inv))
    v = np.random.default_rng(0).standard_normal(n)
    v /= np.linalg.norm(v)
    for _ in range(iters):                      # inverse iteration on J^T J: v -> J^-1 J^-T v
        v = solve(solve_t(v))
        v /= np.linalg.norm(v)
    Jv = Js @ v
    sigma = float(np.linalg.norm(Jv))
    u = Jv / sigma                              # J v = sigma u
    if n <= dense_limit:
        cond = float(np.linalg.cond(Js.toarray()))
        how = "2-norm, numpy.linalg.cond of the dense matrix"
    else:
        cond = cond1
        how = "1-norm estimate ||J||_1 ||J^-1||_1 (scipy onenormest, sparse LU)"
    return sigma, u, v, cond, how, cond1


def jacobian_report(case_or_path, at: str = "solution", overrides=(), fd: bool = True, top: int = 8,
                    solver=None, solution=None, dense_limit: int = DENSE_LIMIT) -> dict:
    """Structure, rank, conditioning and an AD / finite-difference check of the collocation Jacobian.

    Returns a JSON-serialisable dict plus ``matrix`` (scipy.sparse.csc_matrix, scaled
    variables and equations), ``casadi_matrix`` (the casadi DM) and, at the solution,
    ``solution`` (the :class:`~kinetic_bvp.scenes.incline.solution.Solution`).  See the module docstring.
    """
    from . import runner
    if at not in ("solution", "guess"):
        raise ValueError(f"at must be 'solution' or 'guess', not {at!r}")
    import scipy.sparse.csgraph as csgraph
    import casadi as ca
    t0 = time.perf_counter()
    case = _first_case(case_or_path, overrides)
    solver = solver or runner.solver_for(case)
    theta = cfg.theta_of(case)
    sol = None
    if at == "guess":
        col, w, P, mesh, H, th, note = _state_at_guess(solver, theta)
    else:
        col, w, P, mesh, H, th, note, sol = _state_at_solution(solver, theta, solution)
    ends = None if sol is None or sol.segments is None else sol.ends
    Jdm = col.jacobian_function()(w, P)
    Js = to_scipy(Jdm)
    n, m = Js.shape
    n_border = col.bvp.n_p
    lower, upper = _bandwidths(Js, n_border)
    g = np.array(col.g_fun(w, P)).ravel()
    rows_y, cols_y = _depths(col, mesh, H, ends)
    rlab, clab = col.row_labels(), col.column_labels()
    sp = Jdm.sparsity()
    rep = {
        "case": case.get("name", "case") + "/" + case.get("id", ""),
        "at": at, "point": note,
        "inclination_deg": math.degrees(th[mdl.P.inclination_rad]), "holdup": float(th[mdl.P.holdup]),
        "intervals": col.N, "degree": col.K, "scheme": col.scheme,
        "rows": int(n), "columns": int(m), "unknowns": int(col.n_w),
        "nnz_structural": int(sp.nnz()), "nnz_numeric": int(np.count_nonzero(Js.data)),
        "density": sp.nnz() / float(n * m),
        "block_size": int(col.block),
        "lower_bandwidth": lower, "upper_bandwidth": upper,
        "border_columns": [c[0] for c in clab[-n_border:]],
        "border_nnz": int(Js[:, m - n_border:].nnz),
        "structural_rank": int(ca.sprank(sp)),
        "structural_rank_scipy": int(csgraph.structural_rank(Js.tocsr())),
        "residual_max": float(np.max(np.abs(g))),
    }
    rep["full_structural_rank"] = rep["structural_rank"] == rep["unknowns"]
    if fd:
        tf = time.perf_counter()
        Jfd = fd_jacobian(lambda x: np.array(col.g_fun(x, P)).ravel(), w, Js)
        D = (Jfd - Js).tocoo()
        A = abs(Js).tocoo()
        ref = np.asarray(A.tocsc()[D.row, D.col]).ravel()
        scale = np.max(np.abs(Js.data))
        rel = np.abs(D.data) / np.maximum(ref, 1e-8 * scale) if D.nnz else np.zeros(1)
        k = int(np.argmax(rel)) if D.nnz else 0
        rep["ad_vs_fd"] = {
            "max_abs": float(np.max(np.abs(D.data))) if D.nnz else 0.0,
            "max_rel_normwise": float(np.max(np.abs(D.data)) / scale) if D.nnz else 0.0,
            "max_rel_entrywise": float(rel[k]),
            "where": (f"row {_row_text(rlab[D.row[k]], rows_y[D.row[k]])}, column "
                      f"{_col_text(clab[D.col[k]], cols_y[D.col[k]])}") if D.nnz else "",
            "colours": len(color_columns(Js)), "step": "eps^(1/3) max(1, |w_j|), central",
            "time_s": time.perf_counter() - tf,
        }
    try:
        sigma, u, v, cond, how, cond1 = _smallest_singular(Js, dense_limit)
        rep["condition_number"] = cond
        rep["condition_method"] = how
        rep["condition_1norm_estimate"] = cond1
        rep["sigma_min"] = sigma
        # where the smallest singular pair lives, summed by equation and by variable (sum of squares = 1)
        by_eq, by_var = {}, {}
        for i, ui in enumerate(u):
            key = f"{rlab[i][0]}: {rlab[i][1]}" if rlab[i][0].startswith("bc") else rlab[i][1]
            by_eq[key] = by_eq.get(key, 0.0) + float(ui * ui)
        for j, vj in enumerate(v):
            by_var[clab[j][0]] = by_var.get(clab[j][0], 0.0) + float(vj * vj)
        rep["ill_conditioning_by_equation"] = dict(sorted(by_eq.items(), key=lambda kv: -kv[1]))
        rep["ill_conditioning_by_variable"] = dict(sorted(by_var.items(), key=lambda kv: -kv[1]))
        ir = np.argsort(-np.abs(u))[:top]
        ic = np.argsort(-np.abs(v))[:top]
        rep["ill_conditioning_rows"] = [
            {"row": int(i), "kind": rlab[i][0], "equation": rlab[i][1], "interval": int(rlab[i][2]),
             "y_over_d": _fl(rows_y[i]), "weight": float(abs(u[i]))} for i in ir]
        rep["ill_conditioning_columns"] = [
            {"column": int(j), "variable": clab[j][0], "interval": int(clab[j][1]), "y_over_d": _fl(cols_y[j]),
             "weight": float(abs(v[j]))} for j in ic]
    except Exception as err:  # noqa: BLE001 - singular matrix: say so
        rep["condition_number"] = math.inf
        rep["condition_method"] = f"failed: {type(err).__name__}: {err}"
    rep["time_s"] = time.perf_counter() - t0
    rep["matrix"] = Js
    rep["casadi_matrix"] = Jdm
    rep["_col"], rep["_mesh"], rep["_H"] = col, mesh, H
    if sol is not None:
        rep["solution"] = sol
        rep["outcome"] = sol.outcome
    return rep


def _fl(v):
    return None if v is None else float(v)


def _row_text(lab, y):
    return f"{lab[0]} '{lab[1]}' at y/d = {y:.4g}"


def _col_text(lab, y):
    return f"'{lab[0]}'" + ("" if y is None else f" at y/d = {y:.4g}")


def json_part(rep: dict) -> dict:
    """The JSON-serialisable part of a report (no matrices or solver objects)."""
    return {k: v for k, v in rep.items() if not k.startswith("_") and k not in ("matrix", "casadi_matrix", "solution")}


def sparsity_figure(rep: dict, path, zoom_blocks: int = 3):
    """Spy plot of the Jacobian: whole matrix and a zoom on the first interval blocks."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    Js = rep["matrix"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 5.2))
    ms = max(0.05, min(2.0, 300.0 / Js.shape[0]))
    ax[0].spy(Js, markersize=ms, color="k")
    ax[0].set_title(f"{rep['rows']} x {rep['columns']}, nnz {rep['nnz_structural']} ({rep['at']})", fontsize=9)
    b = rep["block_size"] * zoom_blocks + 6
    ax[1].spy(Js[:b, :b].toarray() != 0, markersize=3, color="k")
    ax[1].set_title(f"first {zoom_blocks} interval blocks (block {rep['block_size']})", fontsize=9)
    fig.suptitle(f"{rep['case']}: bandwidth l={rep['lower_bandwidth']} u={rep['upper_bandwidth']} "
                 f"+ dense column {', '.join(rep['border_columns'])}; cond ~ {rep.get('condition_number', math.nan):.2e}",
                 fontsize=9)
    fig.tight_layout()
    io.atomic_savefig(fig, path, dpi=120)
    plt.close(fig)
    return Path(path)


def residual_figure(solution, path, tol: float | None = None):
    """Per-equation relative defect (max over each interval) of a solution against depth y/d."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    sv = solution.solver
    fun = solution.fun
    if fun is None:
        raise ValueError(f"no collocation polynomial to evaluate ({solution.outcome})")
    xs = solution.stats.get("x_scale")
    xs = np.ones(fun.Z.shape[0]) if xs is None else np.asarray(xs)
    _, per_state = sv.defect_per_interval(fun, solution.H, solution.theta, xs)
    y = 0.5 * (fun.mesh[:-1] + fun.mesh[1:]) * solution.H
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    names = sv.bvp.eq_names
    for q in range(per_state.shape[0]):
        lab = f"{names[q]} ({sv.bvp.x_names[q]})"
        if not np.any(per_state[q] > 0):
            ax.plot([], [], lw=1.0, label=lab + ": exactly 0")     # e.g. a linear equation, solved exactly
            continue
        ax.semilogx(np.where(per_state[q] > 0, per_state[q], np.nan), y, lw=1.0, label=lab)
    tol = sv.numerics.defect_tol if tol is None else tol
    ax.axvline(tol, color="k", ls=":", lw=1, label=f"defect_tol {tol:g}")
    ax.set_xlabel("relative defect, max per interval")
    ax.set_ylabel("y/d")
    ax.set_title(f"{solution.inclination_deg:g} deg, hold-up {solution.holdup:g}: {solution.outcome}, "
                 f"{fun.N} intervals", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    io.atomic_savefig(fig, path, dpi=120)
    plt.close(fig)
    return Path(path)


def summary_text(rep: dict) -> str:
    lines = [f"{rep['case']} at the {rep['at']}: {rep['point']}",
             f"  {rep['rows']} x {rep['columns']} ({rep['intervals']} intervals, K = {rep['degree']}, "
             f"{rep['scheme']}), nnz {rep['nnz_structural']} (density {rep['density']:.2e})",
             f"  block-banded: blocks of {rep['block_size']}, lower/upper bandwidth {rep['lower_bandwidth']}/"
             f"{rep['upper_bandwidth']} without the dense column(s) {rep['border_columns']} ({rep['border_nnz']} nnz)",
             f"  structural rank {rep['structural_rank']} of {rep['unknowns']} unknowns"
             + (" (full)" if rep["full_structural_rank"] else " (DEFICIENT)"),
             f"  condition number {rep.get('condition_number', math.nan):.3e} [{rep.get('condition_method')}]",
             f"  max |g| {rep['residual_max']:.2e}"]
    if "ad_vs_fd" in rep:
        a = rep["ad_vs_fd"]
        lines.append(f"  AD vs central FD: max rel (normwise) {a['max_rel_normwise']:.2e}, entrywise "
                     f"{a['max_rel_entrywise']:.2e} at {a['where']} ({a['colours']} colours)")
    if rep.get("ill_conditioning_rows"):
        eq = ", ".join(f"{k} {v:.2f}" for k, v in list(rep["ill_conditioning_by_equation"].items())[:3])
        var = ", ".join(f"{k} {v:.2f}" for k, v in list(rep["ill_conditioning_by_variable"].items())[:3])
        lines.append(f"  smallest singular value {rep['sigma_min']:.3e}; its left vector by equation: {eq}; "
                     f"right vector by variable: {var}")
        lines.append("  smallest singular vector, largest row weights:")
        for r in rep["ill_conditioning_rows"][:5]:
            y = "" if r["y_over_d"] is None else f" y/d = {r['y_over_d']:.4g}"
            lines.append(f"    {r['kind']:<11} {r['equation']:<16}{y}  |u| = {r['weight']:.3f}")
        lines.append("  largest column weights:")
        for c in rep["ill_conditioning_columns"][:5]:
            y = "" if c["y_over_d"] is None else f" y/d = {c['y_over_d']:.4g}"
            lines.append(f"    {c['variable']:<6}{y}  |v| = {c['weight']:.3f}")
    return "\n".join(lines)


def run_jacobian(case_path, outdir, overrides=(), at: str = "both", echo=print,
                 dense_limit: int = DENSE_LIMIT) -> dict:
    """The ``kinetic-bvp jacobian`` command: reports, spy plots, residual figure, jacobian.json."""
    case = _first_case(case_path, overrides)
    outdir = io.prepare_output_dir(outdir)
    from . import runner
    solver = runner.solver_for(case)
    where = ("guess", "solution") if at == "both" else (at,)
    out = {"case": case, "reports": {}}
    ok = True
    for a in where:
        try:
            rep = jacobian_report(case, at=a, solver=solver, dense_limit=dense_limit)
        except RuntimeError as err:
            echo(f"{a}: {err}")
            out["reports"][a] = {"error": str(err)}
            ok = False
            continue
        echo(summary_text(rep))
        png = sparsity_figure(rep, outdir / f"jacobian_{a}_sparsity.png")
        echo(f"  wrote {png}")
        js = json_part(rep)
        js["sparsity_png"] = png.name
        if "solution" in rep:
            sol = rep["solution"]
            if sol.fun is not None:
                rp = residual_figure(sol, outdir / "residuals.png")
                js["residual_png"] = rp.name
                echo(f"  wrote {rp}")
            ok = ok and sol.converged
        ok = ok and rep["full_structural_rank"]
        out["reports"][a] = js
    out["ok"] = ok
    io.atomic_write_json(outdir / "jacobian.json", out)
    echo(f"wrote {outdir / 'jacobian.json'}")
    return out
