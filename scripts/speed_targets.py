"""The speed targets of issue 16, each row against its baseline measured in the same run.

    python scripts/speed_targets.py -o output/speed_targets        # about 2-3 minutes
    python scripts/work_precision.py --quick -o output/wp_quick     # runs this too

Rows (ratios > 1: kinetic_bvp faster):

1. **warm chain** -- 25 deg, hold-up 10 -> 12.5 in steps of 0.5, each case warm from the previous one
   through the Python API (``InclineSolver.solve(theta, warm=...)``: predictor, Newton, adaptive
   mesh, verification), against ``scipy.integrate.solve_bvp`` on the same chain (each solve started
   from the previous solution) at tol 1e-6; both on the smoothed model (scipy has no exact
   interfaces; branch_width 0.01, chain_width 0.02).  Median time per case, and the largest true
   error in H and U against references (Gauss-Legendre degree 6 on 100 intervals fitted to the defect,
   checked against 60 intervals to 1e-9).
   The same chain on the exact-interface default model is shown for kinetic_bvp alone.
2. **cold** -- 25 and 28 deg at hold-up 10: a fresh solver (symbolic build included) against
   solve_bvp from the same dense-core guess at tol 1e-6.
3. **Fig. 1 end to end** -- ``kinetic-bvp run`` on the three shipped Fig. 1 files, one process each,
   total wall time with a warm compile cache, and with an empty one.
4. **generic core** -- ``kinetic_bvp.bvp.solve_bvp`` against ``scipy.integrate.solve_bvp`` on seven
   standard problems with exact solutions (Cash's T2, T6, T9, T20, T21, viscous Burgers, Bratu) at
   eps = 0.05, cold (from the straight line, build included) and warm (from the solution at
   eps = 0.06, the builds reused); each at tol 1e-3 .. 1e-9, the time at true error 1e-6 read off the
   work-precision line by log-log interpolation between the two runs that bracket it (the fastest run
   when every run is more accurate: :func:`at_error`).  True error:
   max over y, y' of max |y_h - y| / (1 + max |y|) on 2001 points.
5. **scale** -- the Newton path's warm re-solve at 3,000 and 10,000 intervals (growth of the time per
   iteration against the growth of the size, and the peak memory at 10,000), and the IPOPT path's
   peak memory at 10,000 over its build and initialisation (``max_iter`` 0), a lower bound of its
   peak (994 MB against 1,249-1,333 MB over the whole solve, which takes 60-110 s more and would put
   ``--quick`` over its 3 minutes: ``work_precision.py --sections scaling``).  Each size in
   its own process (``work_precision.SCALING_CHILD``; the 10,000-interval one measures the Newton path's
   peak before it builds IPOPT), the peak as the process's ``VmHWM``.

Times are minima over ``--repeats`` runs after one untimed run, except the cold rows (one run, a
fresh solver each) and the Fig. 1 rows (one run).  The machine is shared: ratios, not absolute times,
are the measure.  The compile cache is the user's (``KINETIC_BVP_CACHE_DIR`` to change it); the
script fills it first (``KINETIC_BVP_COMPILE=sync`` on the kernels it uses), except for the
empty-cache Fig. 1 row, which uses a fresh folder.
"""
from __future__ import annotations

import argparse
import csv
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
MATERIAL = dict(restitution=0.60, chain_constant=0.50, bumpiness=math.pi / 3)
CHAIN = np.arange(10.0, 12.51, 0.5)
TOLS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9)


def best_of(fn, repeats):
    """(min wall time over ``repeats`` runs after one untimed run, the last result)."""
    out = fn()
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


# ---------------------------------------------------------------------------
# 1-2. the incline
# ---------------------------------------------------------------------------
def smoothed():
    from kinetic_bvp.physics.model import ModelOptions
    return ModelOptions(branch_width=0.01, chain_width=0.02)


def theta_of(incl, hold):
    from kinetic_bvp.scenes.incline import problem as inc
    return inc.theta_vector(incl, hold, **MATERIAL)


def reference(base, sol, th):
    """(H, U) of the degree-6 solution on 100 intervals fitted to sol's defect, checked against the
    same on 60 intervals: they must agree to 1e-9 (they agree to about 1e-11).  Newton's own residual
    test is not required to pass: near the free surface some rows stall at max |g| ~ 1e-8 with steps
    below 1e-12 (rounding in rows with large coefficients), where H and U are settled to 1e-11."""
    from kinetic_bvp.bvp.mesh import equidistribute
    from kinetic_bvp.scenes.incline.solution import Solution
    from kinetic_bvp.scenes.incline.solver import InclineSolver, Numerics
    ref = getattr(reference, "solver", None)
    if ref is None:
        ref = reference.solver = InclineSolver(base.options, Numerics(degree=6, method="newton", ipopt_tol=1e-12))
    err, _ = base.defect_per_interval(sol.fun, sol.H, th, sol.stats["x_scale"])
    out = []
    for n in (100, 60):
        f, H, st = ref.solve_on_mesh(th, equidistribute(sol.fun.mesh, err, 7, n), sol.fun, sol.H)
        if not (np.isfinite(H) and st["residual"] < 1e-6):
            raise RuntimeError(f"reference at {th}: {st['status']} (max |g| = {st['residual']:.3g}, {st['worst']})")
        out.append((H, Solution.from_mesh(th, f, H, ref, {}).U))
    (H, U), (H2, U2) = out
    if max(abs(H - H2) / H, abs(U - U2) / abs(U)) > 1e-9:
        raise RuntimeError(f"reference at {th}: 100 and 60 intervals differ by more than 1e-9 ({out})")
    return H, U


def incline_rows(repeats):
    from kinetic_bvp.scenes.incline import starts as gs
    from kinetic_bvp.scenes.incline import problem as inc
    from kinetic_bvp.scenes.incline.solver import InclineSolver
    from kinetic_bvp.studies import baseline as bl
    rows = []
    base = InclineSolver(smoothed())
    ths = [theta_of(25.0, h) for h in CHAIN]
    first = base.solve(ths[0])
    refs = [reference(base, s, th) for s, th in zip(chain(base, first, ths), ths)]

    def ours():
        return chain(base, first, ths)

    def theirs():
        prev, out = bl.scipy_solve(ths[0], base.options, start=first, tol=1e-6), []
        for th in ths[1:]:
            prev = bl.scipy_solve(th, base.options, start=prev, tol=1e-6)
            out.append(prev)
        return out
    ours()
    t_ours, t_theirs = [], []
    for _ in range(repeats):
        sols = chain(base, first, ths, times=t_ours)
        res = theirs()
        t_theirs += [r.wall_time_s for r in res]
    e_ours = max(max(abs(s.H - H) / H, abs(s.U - U) / abs(U)) for s, (H, U) in zip(sols[1:], refs[1:]))
    ok_t = all(r.status == 0 for r in res)
    e_theirs = max(max(abs(r.H - H) / H, abs(r.U - U) / abs(U)) for r, (H, U) in zip(res, refs[1:])) if ok_t else math.nan
    rows.append(row("warm chain, 25 deg, hold-up 10.5-12.5 (median per case)", np.median(t_ours), e_ours,
                    np.median(t_theirs), e_theirs, ">= 20x (aim 50x)", 20.0))
    exact = InclineSolver()
    f0 = exact.solve(ths[0])
    chain(exact, f0, ths)
    t_ex = []
    chain(exact, f0, ths, times=t_ex)
    rows.append(row("  the same chain, exact interfaces (default model)", np.median(t_ex), math.nan,
                    math.nan, math.nan, "(no scipy counterpart)", None))
    for incl in (25.0, 28.0):
        th = theta_of(incl, 10.0)
        t0 = time.perf_counter()
        s = InclineSolver(smoothed()).solve(th)
        t_c = time.perf_counter() - t0
        H, U = reference(base, s, th) if s.converged else (math.nan, math.nan)
        e_c = max(abs(s.H - H) / H, abs(s.U - U) / abs(U)) if s.converged else math.nan
        tn = np.linspace(0.0, 1.0, 101)
        X, H0 = gs.dense_core_guess(th, base.options, tn)
        r = bl.scipy_solve(th, base.options, start=(tn, inc.to_solver(X, base.options, True), H0), tol=1e-6)
        e_r = max(abs(r.H - H) / H, abs(r.U - U) / abs(U)) if r.status == 0 else math.nan
        rr = row(f"cold, {incl:g} deg, hold-up 10 (build included)", t_c if s.converged else math.nan, e_c,
                 r.wall_time_s if r.status == 0 else math.nan, e_r, ">= 1x; converge where scipy does not",
                 1.0, note="" if r.status == 0 else f"solve_bvp failed: {r.message}")
        if r.status != 0:
            rr["met"] = bool(s.converged)              # the target where scipy does not converge
        rows.append(rr)
    return rows


def chain(solver, first, ths, times=None):
    out, prev = [first], first
    for th in ths[1:]:
        t0 = time.perf_counter()
        prev = solver.solve(th, warm=prev, cold_fallback=False)
        if times is not None:
            times.append(time.perf_counter() - t0)
        if not prev.converged:
            raise RuntimeError(f"warm chain: {prev.message}")
        out.append(prev)
    return out


# ---------------------------------------------------------------------------
# 5. scale
# ---------------------------------------------------------------------------
def scaling_child(N, ipopt=False, ipopt_max_iter=None):
    """The RESULT dict of work_precision.SCALING_CHILD at N intervals (Gauss-Legendre degree 3)."""
    import json
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import work_precision as wp
    cmd = [sys.executable, "-c", wp.SCALING_CHILD, str(N), "legendre", "3", "1" if ipopt else "0"]
    if ipopt_max_iter is not None:
        cmd.append(str(int(ipopt_max_iter)))
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
    if not line:
        raise RuntimeError(f"scaling child at N = {N} failed: {p.stderr[-800:]}")
    return json.loads(line[0][7:])


def scale_rows():
    # one 10,000-interval child for both paths: its Newton peak is taken before IPOPT is built
    a, b = scaling_child(3000), scaling_child(10000, ipopt=True, ipopt_max_iter=0)
    c = b
    per_a, per_b = a["newton_s"] / a["newton_iterations"], b["newton_s"] / b["newton_iterations"]
    growth = (per_b / per_a) / (b["n_unknowns"] / a["n_unknowns"])
    mb = "{:.0f} MB".format
    return [
        {"row": "scale, Newton path: time per iteration, 3,000 -> 10,000 intervals", "ours_s": per_b, "err_ours": math.nan,
         "baseline_s": per_a, "err_baseline": math.nan, "ratio": f"{growth:.2f} of linear",
         "target": "linear (<= 1.2 of linear)", "met": bool(growth <= 1.2),
         "note": f"{a['newton_iterations']} and {b['newton_iterations']} iterations; build {b['build_s']:.2f} s at 10,000"},
        {"row": "scale, Newton path: peak memory at 10,000 intervals", "ours_s": mb(b["peak_rss_newton_mb"]),
         "err_ours": math.nan, "baseline_s": math.nan, "err_baseline": math.nan, "ratio": "",
         "target": "< 500 MB", "met": bool(b["peak_rss_newton_mb"] < 500.0), "note": ""},
        {"row": "scale, IPOPT path: peak memory at 10,000 intervals, a lower bound (build and initialisation)",
         "ours_s": mb(c["peak_rss_mb"]), "err_ours": math.nan, "baseline_s": math.nan, "err_baseline": math.nan,
         "ratio": "", "target": "< 500 MB", "met": bool(c["peak_rss_mb"] < 500.0),
         "note": f"nlpsol build {c['ipopt_build_s']:.0f} s (CasADi's derivatives of the mapped graph), then "
                 "MUMPS on the KKT system; the whole solve peaks higher (1,333 MB on 2026-12-24: "
                 "work_precision.py --sections scaling, 60-110 s more than this row)"},
    ]


# ---------------------------------------------------------------------------
# 3. Fig. 1 end to end
# ---------------------------------------------------------------------------
def fig1_rows():
    exe = Path(sys.executable).parent / "kinetic-bvp"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "kinetic_bvp.cli"]
    files = sorted((ROOT / "configs").glob("fig1_*.yaml"))

    def run_all(env):
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            for f in files:
                p = subprocess.run(cmd + ["run", str(f), "-o", out], capture_output=True, text=True, env=env)
                if p.returncode != 0:
                    raise RuntimeError(f"kinetic-bvp run {f.name}: {p.stderr[-500:]}")
            return time.perf_counter() - t0
    env = {k: v for k, v in os.environ.items() if k != "KINETIC_BVP_COMPILE"}     # the user's default, auto
    run_all({**env, "KINETIC_BVP_COMPILE": "sync"})          # fills the cache
    warm = run_all(env)
    with tempfile.TemporaryDirectory() as empty:
        cold = run_all({**env, "KINETIC_BVP_CACHE_DIR": empty})
    vm = run_all({**env, "KINETIC_BVP_COMPILE": "off"})
    return [row("Fig. 1 end to end, 3 x kinetic-bvp run, warm compile cache", warm, math.nan, vm, math.nan,
                "< 3 s", None, note=f"baseline: the VM only (KINETIC_BVP_COMPILE=off); empty cache: {cold:.2f} s",
                absolute=3.0)]


# ---------------------------------------------------------------------------
# 4. the generic core against scipy
# ---------------------------------------------------------------------------
def problems():
    """(name, fun(x, y, eps) numpy+CasADi, bc(ya, yb, eps), a, b, exact(x, eps) -> (y, y'), guess(x) -> y)."""
    from kinetic_bvp.bvp.problems import BURGERS_SHOCK, PROBLEMS
    out = []
    for p in list(PROBLEMS.values()) + [BURGERS_SHOCK]:
        def fun(x, y, th, p=p):
            F = p.F(x if p.uses_x else None, y[0], y[1], th[0])
            if y.dtype != object:            # numpy (scipy's call): some F return a CasADi DM there
                F = np.broadcast_to(np.asarray(F, float).ravel(), y[0].shape)
            return np.vstack([y[1], F])

        def bc(ya, yb, th, p=p):
            ga, gb = p.bc(th[0])
            return np.array([ya[0] - ga, yb[0] - gb])

        def exact(x, eps, p=p):
            y, z = p.exact_fn(x, eps)
            return np.broadcast_to(y, x.shape), np.broadcast_to(z, x.shape)

        def guess(x, p=p):
            return p.guess((x - p.a) / (p.b - p.a), 0.05)[:2]
        out.append((p.name, fun, bc, p.a, p.b, exact, guess))
    # Bratu, y'' + lambda e^y = 0, y(0) = y(1) = 0, lambda = 1 + 10 eps (lower branch), exact in closed form
    from scipy.optimize import brentq

    def bratu_q(lam):
        return brentq(lambda q: 2.0 * (q / (2.0 * math.cosh(q / 4.0))) ** 2 - lam, 1e-9, 4.7987, xtol=1e-15)

    def bratu_fun(x, y, th):
        return np.vstack([y[1], -(1.0 + 10.0 * th[0]) * np.exp(y[0])])

    def bratu_exact(x, eps):
        q = bratu_q(1.0 + 10.0 * eps)
        c = np.cosh((x - 0.5) * q / 2.0)
        return -2.0 * np.log(c / math.cosh(q / 4.0)), -q * np.tanh((x - 0.5) * q / 2.0)
    out.append(("Bratu", bratu_fun, lambda ya, yb, th: np.array([ya[0], yb[0]]), 0.0, 1.0, bratu_exact,
                lambda x: np.zeros((2, x.size))))
    return out


def true_error(sol_fn, exact, a, b, eps):
    x = np.linspace(a, b, 2001)
    Y = np.asarray(sol_fn(x))[:2]
    y, z = exact(x, eps)
    return max(float(np.max(np.abs(Y[0] - y)) / (1 + np.max(np.abs(y)))),
               float(np.max(np.abs(Y[1] - z)) / (1 + np.max(np.abs(z)))))


def at_error(points, target=1e-6):
    """Time to reach true error ``target`` from (error, time) points: log-log interpolation between
    the two runs that bracket it; if every run is more accurate than ``target``, the fastest run (an
    upper bound: that solver cannot be made cheaper by loosening tol); NaN if none reaches it."""
    pts = sorted((e, t) for e, t in points if np.isfinite(e) and np.isfinite(t) and e > 0)
    for (e1, t1), (e2, t2) in zip(pts, pts[1:]):
        if e1 <= target <= e2:
            if e1 == e2:
                return min(t1, t2)
            s = (math.log(target) - math.log(e1)) / (math.log(e2) - math.log(e1))
            return math.exp(math.log(t1) + s * (math.log(t2) - math.log(t1)))
    below = [t for e, t in pts if e <= target]
    return min(below) if below and all(e <= target for e, _ in pts) else math.nan


def generic_rows(repeats, eps=0.05, eps_warm=0.06):
    import warnings
    from scipy.integrate import solve_bvp as sp_solve
    from kinetic_bvp.bvp import solve_bvp as kb_solve
    rows, detail = [], []
    for name, fun, bc, a, b, exact, guess in problems():
        x0 = np.linspace(a, b, 33)
        y0 = guess(x0)
        sp_fun = (lambda e: (lambda x, y: np.asarray(fun(x, y, [e]), float)))
        sp_bc = (lambda e: (lambda ya, yb: np.asarray(bc(ya, yb, [e]), float)))
        pts = {("ours", "cold"): [], ("ours", "warm"): [], ("scipy", "cold"): [], ("scipy", "warm"): []}
        for tol in TOLS:
            # cold: a new problem each time (ours builds its NLPs)
            t0 = time.perf_counter()
            r = kb_solve(fun, bc, x0, y0, tol=tol, max_nodes=20000, theta=[eps])
            t_c = time.perf_counter() - t0
            e = true_error(r.sol, exact, a, b, eps) if r.status == 0 else math.nan
            pts[("ours", "cold")].append((e, t_c))
            r0 = kb_solve(fun, bc, x0, y0, tol=tol, max_nodes=20000, theta=[eps_warm])
            ws = r0.generic.workspace if r0.status == 0 else None
            if ws is not None:
                t_w, rw = best_of(lambda: kb_solve(fun, bc, x0, y0, tol=tol, max_nodes=20000, theta=[eps],
                                                   warm=r0, workspace=ws), repeats)
                e = true_error(rw.sol, exact, a, b, eps) if rw.status == 0 else math.nan
                pts[("ours", "warm")].append((e, t_w))
            with warnings.catch_warnings(), np.errstate(all="ignore"):
                warnings.simplefilter("ignore")
                t_s, s = best_of(lambda: sp_solve(sp_fun(eps), sp_bc(eps), x0, y0, tol=tol, max_nodes=200000), repeats)
                e = true_error(s.sol, exact, a, b, eps) if s.status == 0 else math.nan
                pts[("scipy", "cold")].append((e, t_s))
                s0 = sp_solve(sp_fun(eps_warm), sp_bc(eps_warm), x0, y0, tol=tol, max_nodes=200000)
                if s0.status == 0:
                    t_sw, sw = best_of(lambda: sp_solve(sp_fun(eps), sp_bc(eps), s0.x, s0.y, tol=tol,
                                                        max_nodes=200000), repeats)
                    e = true_error(sw.sol, exact, a, b, eps) if sw.status == 0 else math.nan
                    pts[("scipy", "warm")].append((e, t_sw))
            for (who, mode), p in pts.items():
                if p and len(p) == TOLS.index(tol) + 1:
                    detail.append({"problem": name, "solver": who, "mode": mode, "tol": tol,
                                   "true_error": p[-1][0], "time_s": p[-1][1]})
        at = {k: at_error(v) for k, v in pts.items()}
        rows.append({"problem": name, **{f"{w}_{m}_s": at[(w, m)] for (w, m) in at}})
    return rows, detail


# ---------------------------------------------------------------------------
def row(what, ours, err_ours, base, err_base, target, ratio_target, note="", absolute=None):
    ratio = base / ours if ours and np.isfinite(ours) and np.isfinite(base) else math.nan
    if absolute is not None:
        met = ours < absolute
    elif ratio_target is None:
        met = None
    else:
        met = bool(np.isfinite(ratio) and ratio >= ratio_target)
    return {"row": what, "ours_s": ours, "err_ours": err_ours, "baseline_s": base, "err_baseline": err_base,
            "ratio": ratio, "target": target, "met": met, "note": note}


def fmt(v, kind="t"):
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "**no**"
    if isinstance(v, str):
        return v
    if not np.isfinite(v):
        return "-"
    if kind == "t":
        return f"{1e3 * v:.1f} ms" if v < 1 else f"{v:.2f} s"
    if kind == "r":
        return f"{v:.1f}x"
    return f"{v:.1e}"


def write_csv(path, rows):
    if not rows:
        return
    keys = list(dict.fromkeys(k for r in rows for k in r))
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, keys)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", default="output/speed_targets")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sections", default="incline,fig1,generic,scale")
    args = ap.parse_args(argv)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    secs = args.sections.split(",")
    os.environ.setdefault("KINETIC_BVP_COMPILE", "sync")     # the kernels compiled before timing
    rows = []
    if "incline" in secs:
        rows += incline_rows(args.repeats)
    if "fig1" in secs:
        rows += fig1_rows()
    gen = []
    if "generic" in secs:
        gen, detail = generic_rows(args.repeats)
        write_csv(out / "generic_detail.csv", detail)
        write_csv(out / "generic.csv", gen)
        for mode, target in (("cold", 1.0), ("warm", 3.0)):
            ours = np.array([g[f"ours_{mode}_s"] for g in gen])
            theirs = np.array([g[f"scipy_{mode}_s"] for g in gen])
            ok = np.isfinite(ours) & np.isfinite(theirs)
            med = float(np.median(theirs[ok] / ours[ok])) if ok.any() else math.nan
            r = row(f"generic core, {mode}: median over {int(ok.sum())} of {len(gen)} problems of scipy time / ours "
                    "at true error 1e-6", math.nan, math.nan, math.nan, math.nan,
                    f">= {target:g}x", target)
            r["ratio"], r["met"] = med, bool(np.isfinite(med) and med >= target)
            rows.append(r)
    if "scale" in secs:
        rows += scale_rows()
    write_csv(out / "targets.csv", rows)
    lines = ["| row | kinetic_bvp | error | baseline | error | ratio | target | met | note |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append("| " + " | ".join([r["row"], fmt(r["ours_s"]), fmt(r["err_ours"], "e"), fmt(r["baseline_s"]),
                                         fmt(r["err_baseline"], "e"), fmt(r["ratio"], "r"), r["target"],
                                         fmt(r["met"]), r["note"]]) + " |")
    if gen:
        lines += ["", "| problem | ours cold | scipy cold | ours warm | scipy warm |", "|---|---|---|---|---|"]
        for g in gen:
            lines.append(f"| {g['problem']} | {fmt(g['ours_cold_s'])} | {fmt(g['scipy_cold_s'])} | "
                         f"{fmt(g['ours_warm_s'])} | {fmt(g['scipy_warm_s'])} |")
    text = "\n".join(lines)
    print(text)
    (out / "targets.md").write_text(text + "\n")
    print(f"\nwrote {out}/targets.md, targets.csv ({time.perf_counter() - t_all:.0f} s)")


if __name__ == "__main__":
    main()
