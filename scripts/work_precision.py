"""Work-precision study of the incline solver, against scipy's solve_bvp (issue 4).

    python scripts/work_precision.py -o output/work_precision [--smoke] [--repeats 3]
    python scripts/work_precision.py --quick -o output/wp_quick     # issue 16's target rows, < 3 min

Sections (each writes a CSV in the output folder, prints a markdown table, and
``report.md`` collects them; ``work_precision.png`` is the error-against-time plot):

1. references: the benchmark cases (22, 25, 28 deg; a thin, a medium and a thick
   flow each) solved by Gauss-Legendre collocation of degree 6 (order 12) on the
   default solver's adapted mesh, then on that mesh with every interval halved,
   twice; the successive changes of H and U are the evidence of convergence.
2. study: scheme (Legendre, Radau) x degree 1-5 x mesh size, on meshes that
   equidistribute the reference's defect (what the solver's own refinement does),
   for two solution paths, Newton (CasADi rootfinder) and IPOPT, each timed warm
   (the NLP built; tangent predictor from the solution at the neighbouring hold-up
   on the same mesh, then the solve) and cold (a fresh solver: symbolic build +
   the package's cold start from the dense-core guess with continuation, on the
   graded initial mesh of N intervals, no refinement).
3. baseline: scipy.integrate.solve_bvp on the same model (kinetic_bvp.studies.baseline),
   tol 1e-2 .. 1e-8, warm from the neighbouring hold-up's solution and cold from the
   same dense-core guess, on the same cases in the same run.
4. defaults: the adaptive solver (what a user runs) for candidate numerics,
   error and time per case; the shipped default is chosen from this table.
5. scaling: warm Newton and IPOPT solves on 100 .. 10,000 intervals, build time,
   time per Newton iteration and peak memory (each size in its own process).
6. fig1: the whole Fig. 1 sweep (three angles, >= 20 hold-ups each) from a fresh
   process with the shipped case files, wall time including the symbolic build.

Times are minima over ``--repeats`` runs after a warm-up run (cold runs: minimum
over two).  Ratios are taken between rows of the same run; the machine is shared.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from kinetic_bvp.scenes.incline import problem as inc
from kinetic_bvp.physics import model as mdl
from kinetic_bvp.bvp.mesh import MeshFunction
from kinetic_bvp.scenes.incline.solver import InclineSolver, Numerics
from kinetic_bvp.scenes.incline.solution import Solution

sys.path.insert(0, str(Path(__file__).resolve().parent))
from speed_targets import best_of as timed  # noqa: E402  (min over repeats after a warm-up run)

ROOT = Path(__file__).resolve().parent.parent
CASES = {22.0: (3.0, 10.0, 24.0), 25.0: (3.0, 10.0, 24.0), 28.0: (6.0, 10.0, 24.0)}
COLD_SIZES = (25, 100, 400)  # mesh sizes of the cold runs in the study
NEIGHBOUR_STEP = 1.0          # warm starts come from the solution at hold-up - 1
MATERIAL = dict(restitution=0.60, chain_constant=0.50, bumpiness=math.pi / 3)


def theta_of(incl, hold):
    return inc.theta_vector(incl, hold, **MATERIAL)


# ---------------------------------------------------------------------------
# error measures
# ---------------------------------------------------------------------------
def profiles_of(fun: MeshFunction, H: float, opts, transformed=True, n=201):
    """nu, u, T of a collocation solution on y/H in [0, 1] (n points)."""
    t = np.linspace(0.0, 1.0, n)
    X = inc.to_physical(fun(t), opts, transformed)
    return {"nu": X[2], "u": X[1], "T": X[4]}


class Reference:
    def __init__(self, incl, hold, H, U, prof):
        self.incl, self.hold, self.H, self.U, self.prof = incl, hold, H, U, prof

    def errors(self, H, U, prof):
        """Relative errors of H, U; max-norm errors of nu, u, T relative to each profile's maximum."""
        out = {"err_H": abs(H - self.H) / self.H, "err_U": abs(U - self.U) / abs(self.U)}
        for k in ("nu", "u", "T"):
            out[f"err_{k}"] = float(np.max(np.abs(prof[k] - self.prof[k])) / np.max(np.abs(self.prof[k])))
        out["err"] = max(out["err_H"], out["err_U"])
        return out


def depth_average(fun, H, solver):
    s = Solution.from_mesh(np.zeros(len(mdl.PARAMETER_NAMES)) + 1.0, fun, H, solver, {})
    return s.U


def solution_U(solver, theta, fun, H):
    return Solution.from_mesh(theta, fun, H, solver, {}).U


# ---------------------------------------------------------------------------
# 1. references
# ---------------------------------------------------------------------------
def halve(mesh):
    return np.sort(np.concatenate([mesh, 0.5 * (mesh[1:] + mesh[:-1])]))


def build_references(base: InclineSolver, rows):
    ref_solver = InclineSolver(base.options, Numerics(degree=6, scheme="legendre", method="newton", ipopt_tol=1e-13))
    refs, neighbours = {}, {}
    for incl, holds in CASES.items():
        # as runner.solve_incline_cases does: the chain starts cold at hold-up 10 and goes both
        # ways, so that at 28 deg the references are the solution Fig. 1 follows (docs/model.md)
        need = sorted({h for hold in holds for h in (hold - NEIGHBOUR_STEP, hold)} | {10.0})
        start = base.solve(theta_of(incl, 10.0))
        solved = {10.0: start}
        for seq in ([h for h in need if h > 10.0], [h for h in need if h < 10.0][::-1]):
            warm = start
            for h in seq:
                warm = solved[h] = base.solve(theta_of(incl, h), warm=warm, cold_fallback=False)
        for h, s in solved.items():
            if not s.converged:
                raise RuntimeError(f"reference start {incl}/{h} did not converge: {s.message}")
        for hold in holds:
            neighbours[(incl, hold)] = solved[hold - NEIGHBOUR_STEP]
            sol = solved[hold]
            th = theta_of(incl, hold)
            # degree 6 from 100 intervals fitted to the default solution's defect, halved twice:
            # coarse enough that round-off (which grows like 1/h) stays below the change
            from kinetic_bvp.bvp.mesh import equidistribute
            err, _ = base.defect_per_interval(sol.fun, sol.H, th, sol.stats["x_scale"])
            mesh = equidistribute(sol.fun.mesh, err, 7, 100)
            fun, H = sol.fun, sol.H
            hist = []
            for level in range(3):
                f2, H2, st = ref_solver.solve_on_mesh(th, mesh, fun, H)
                if not st["success"]:
                    raise RuntimeError(f"reference {incl}/{hold} on {len(mesh) - 1} intervals: {st['status']} {st['attempts']} max|g| = {np.nanmax(np.abs(st['g'])):.3g}")
                U2 = solution_U(ref_solver, th, f2, H2)
                hist.append((len(mesh) - 1, H2, U2))
                fun, H = f2, H2
                mesh = halve(mesh)
            (n1, H1, U1), (n2, H2_, U2_), (n3, H3, U3) = hist
            rows.append({"inclination_deg": incl, "holdup": hold, "intervals": n3, "H_over_d": H3,
                         "U_over_sqrt_gd": U3, "dH_last": abs(H3 - H2_) / H3, "dU_last": abs(U3 - U2_) / abs(U3),
                         "dH_prev": abs(H2_ - H1) / H3, "dU_prev": abs(U2_ - U1) / abs(U3)})
            refs[(incl, hold)] = Reference(incl, hold, H3, U3, profiles_of(fun, H3, base.options))
            refs[(incl, hold)].fun = fun
            refs[(incl, hold)].sol = sol
    return refs, neighbours


# ---------------------------------------------------------------------------
# 2. study
# ---------------------------------------------------------------------------
def study_meshes(ref_case, base, degree, Ns):
    """Meshes of N intervals equidistributing the default solution's defect (order degree + 1)."""
    from kinetic_bvp.bvp.mesh import equidistribute
    sol = ref_case.sol
    err, _ = base.defect_per_interval(sol.fun, sol.H, sol.theta, sol.stats["x_scale"])
    return {N: equidistribute(sol.fun.mesh, err, degree + 1, N) for N in Ns}


def warm_solve(solver, theta, theta_nb, nb_fun, nb_H, mesh, method):
    fun0, H0 = solver.predict(nb_fun, nb_H, theta_nb, theta)
    return solver.solve_on_mesh(theta, mesh, fun0, H0, method=method)


def run_study(base, refs, neighbours, rows, schemes, degrees, Ns, methods, repeats, cold_cases,
              study_cases):
    for scheme in schemes:
        for K in degrees:
            solver = InclineSolver(base.options, Numerics(degree=K, scheme=scheme))
            for (incl, hold), ref in refs.items():
                if (incl, hold) not in study_cases:
                    continue
                th, th_nb = theta_of(incl, hold), theta_of(incl, hold - NEIGHBOUR_STEP)
                nb = neighbours[(incl, hold)]
                meshes = study_meshes(ref, base, K, Ns)
                for N, mesh in meshes.items():
                    # the neighbour on this mesh (not timed): what a chain has in hand
                    fnb, Hnb, st = solver.solve_on_mesh(th_nb, mesh, nb.fun, nb.H, method="newton")
                    if not st["success"]:
                        fnb, Hnb, st = solver.solve_on_mesh(th_nb, mesh, nb.fun, nb.H, method="ipopt")
                    for method in methods:
                        row = {"section": "study", "scheme": scheme, "degree": K, "intervals": N,
                               "method": method, "inclination_deg": incl, "holdup": hold}
                        if not st["success"]:
                            rows.append(dict(row, mode="warm", status=f"neighbour failed: {st['status']}"))
                            continue
                        rep = 1 if (method == "ipopt" and N > 100) else repeats
                        t, (f, H, s2) = timed(lambda: warm_solve(solver, th, th_nb, fnb, Hnb, mesh, method), rep)
                        r = dict(row, mode="warm", time_s=t, status=s2["status"], iterations=s2["iterations"])
                        if s2["success"]:
                            r.update(ref.errors(H, solution_U(solver, th, f, H), profiles_of(f, H, base.options)))
                        rows.append(r)
                        print(_line(r), flush=True)
                    # cold: fresh solver (build) + cold start on the graded mesh of N intervals
                    if (incl, hold) not in cold_cases or N not in COLD_SIZES:
                        continue
                    for method in methods:
                        if method == "ipopt" and N > 100:
                            continue      # IPOPT along a whole continuation path: minutes per point
                        nm = Numerics(degree=K, scheme=scheme, intervals=N, max_refinements=0,
                                      method=method, time_limit_s=30.0)

                        def cold():
                            s = InclineSolver(base.options, nm)
                            return s, s.solve(th)
                        t, (sv, sol) = timed(cold, 1)
                        r = {"section": "study", "scheme": scheme, "degree": K, "intervals": N,
                             "method": method, "inclination_deg": incl, "holdup": hold, "mode": "cold",
                             "time_s": t, "status": sol.outcome,
                             "final_intervals": sol.fun.N if sol.fun is not None else None}
                        if sol.fun is not None and np.isfinite(sol.H):
                            r.update(ref.errors(sol.H, sol.U, profiles_of(sol.fun, sol.H, base.options)))
                        rows.append(r)
                        print(_line(r), flush=True)


def _line(r):
    e = r.get("err")
    return (f"  {r.get('section')}: {r.get('scheme', '')} K={r.get('degree', '')} N={r.get('intervals', '')} "
            f"{r.get('method', '')} {r.get('mode', '')} {r.get('inclination_deg')}/{r.get('holdup')}: "
            f"t={r.get('time_s', math.nan):.4f}s err={e if e is None else f'{e:.2e}'} {r.get('status')}")


# ---------------------------------------------------------------------------
# 3. baseline
# ---------------------------------------------------------------------------
def run_baseline(base, refs, neighbours, rows, tols, repeats, cold_cases):
    from kinetic_bvp.studies import baseline as bl
    from kinetic_bvp.scenes.incline import starts as gs
    from kinetic_bvp.bvp.mesh import mesh_nodes
    from kinetic_bvp.scenes.incline.solver import graded_mesh
    for (incl, hold), ref in refs.items():
        th = theta_of(incl, hold)
        nb = neighbours[(incl, hold)]
        for tol in tols:
            t, res = timed(lambda: bl.scipy_solve(th, base.options, start=nb, tol=tol), repeats)
            r = {"section": "baseline", "method": "solve_bvp", "tol": tol, "mode": "warm",
                 "inclination_deg": incl, "holdup": hold, "time_s": t, "status": res.status,
                 "intervals": res.n_nodes - 1, "iterations": res.niter}
            if res.status == 0:
                pr = bl.profiles_on_grid(res, np.linspace(0, 1, 201))
                r.update(ref.errors(res.H, res.U, pr))
            rows.append(r)
            print(_line(r), flush=True)
            if (incl, hold) not in cold_cases:
                continue
            mesh = graded_mesh(100, 0.5)
            tn = np.linspace(0.0, 1.0, 101)
            X, H0 = gs.dense_core_guess(th, base.options, tn)
            Xs = inc.to_solver(X, base.options, True)
            t, res = timed(lambda: bl.scipy_solve(th, base.options, start=(tn, Xs, H0), tol=tol), 1)
            r = {"section": "baseline", "method": "solve_bvp", "tol": tol, "mode": "cold",
                 "inclination_deg": incl, "holdup": hold, "time_s": t, "status": res.status,
                 "intervals": res.n_nodes - 1, "iterations": res.niter}
            if res.status == 0:
                pr = bl.profiles_on_grid(res, np.linspace(0, 1, 201))
                r.update(ref.errors(res.H, res.U, pr))
            rows.append(r)
            print(_line(r), flush=True)


# ---------------------------------------------------------------------------
# 4. defaults: the adaptive solver as a user runs it
# ---------------------------------------------------------------------------
def run_defaults(base, refs, neighbours, rows, candidates, repeats):
    for cand in candidates:
        nm = Numerics(**cand)
        for (incl, hold), ref in refs.items():
            th = theta_of(incl, hold)
            nb = neighbours[(incl, hold)]
            solver = InclineSolver(base.options, nm)
            # the neighbour solved by this solver (not timed), then the warm re-solve timed
            snb = solver.solve(theta_of(incl, hold - NEIGHBOUR_STEP), warm=nb)
            t, sol = timed(lambda: solver.solve(th, warm=snb, cold_fallback=False), repeats)
            r = {"section": "defaults", **{f"num_{k}": v for k, v in cand.items()}, "mode": "warm",
                 "inclination_deg": incl, "holdup": hold, "time_s": t, "status": sol.outcome,
                 "intervals": sol.fun.N if sol.fun is not None else None}
            if sol.converged:
                r.update(ref.errors(sol.H, sol.U, profiles_of(sol.fun, sol.H, base.options)))
            rows.append(r)
            tc, (sv, solc) = timed(lambda: (lambda s: (s, s.solve(th)))(InclineSolver(base.options, nm)), 1)
            rc = dict(r, mode="cold", time_s=tc, status=solc.outcome,
                      intervals=solc.fun.N if solc.fun is not None else None)
            for k in [k for k in rc if k.startswith("err")]:
                rc.pop(k)
            if solc.converged:
                rc.update(ref.errors(solc.H, solc.U, profiles_of(solc.fun, solc.H, base.options)))
            rows.append(rc)
            print(f"  defaults {cand} {incl}/{hold}: warm {t:.4f}s cold {tc:.3f}s err {r.get('err')} "
                  f"{sol.outcome}/{solc.outcome}", flush=True)


# ---------------------------------------------------------------------------
# 5. scaling (each size in its own process, for its peak memory)
# ---------------------------------------------------------------------------
SCALING_CHILD = r"""
import json, math, resource, sys, time
import numpy as np
from kinetic_bvp.scenes.incline import problem as inc
from kinetic_bvp.scenes.incline.solver import InclineSolver, Numerics, graded_mesh
N, scheme, K, do_ipopt = int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), sys.argv[4] == "1"
ipopt_max_iter = int(sys.argv[5]) if len(sys.argv) > 5 else None      # speed_targets' scale row: 0


def peak_mb():
    # this process's peak resident memory: VmHWM, the high-water mark of its own address space.
    # Not ru_maxrss: a child started by vfork/exec inherits the parent's peak in it (a 575-MB row
    # in speed_targets, whose parent had run the other sections; the 100-1,000-interval rows all
    # 149 MB, the parent's own)
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

th0 = inc.theta_vector(25, 9, 0.6, 0.5, math.pi / 3)
th = inc.theta_vector(25, 10, 0.6, 0.5, math.pi / 3)
from kinetic_bvp.physics.model import ModelOptions
SMOOTHED = ModelOptions(branch_width=0.01, chain_width=0.02)   # one mesh (the scaling study)
base = InclineSolver(SMOOTHED)
nb = base.solve(th0)
sv = InclineSolver(SMOOTHED, numerics=Numerics(degree=K, scheme=scheme))
if ipopt_max_iter is not None:      # 0: IPOPT's initialisation only (its first KKT factorisation)
    from dataclasses import replace
    sv.workspace.policy = replace(sv.workspace.policy, ipopt_max_iter=ipopt_max_iter)
mesh = graded_mesh(N, 0.5)
t0 = time.perf_counter(); col = sv.collocation(N); t_col = time.perf_counter() - t0
t0 = time.perf_counter(); col.jacobian_assembly(); col.numeric()[0]; col.numeric()[2]   # Newton's functions
t_rf = time.perf_counter() - t0
f0, H0, st0 = sv.solve_on_mesh(th0, mesh, nb.fun, nb.H, method="newton")
best, it = math.inf, None
for _ in range(3):
    t0 = time.perf_counter()
    fp, Hp = sv.predict(f0, H0, th0, th)
    f, H, st = sv.solve_on_mesh(th, mesh, fp, Hp, method="newton")
    best = min(best, time.perf_counter() - t0); it = st["iterations"]
out = {"intervals": N, "scheme": scheme, "degree": K, "n_unknowns": col.n_w, "build_s": t_col + t_rf,
       "newton_s": best, "newton_iterations": it, "newton_status": st["status"],
       "peak_rss_newton_mb": peak_mb()}
if do_ipopt:
    wall = sv._ipopt_wall_budget()           # the options of the solve below (its solver is this one)
    t0 = time.perf_counter(); col.solver("ipopt", sv.workspace.ipopt_options(wall)); out["ipopt_build_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    fp, Hp = sv.predict(f0, H0, th0, th)
    f, H, st = sv.solve_on_mesh(th, mesh, fp, Hp, method="ipopt")
    out.update(ipopt_s=time.perf_counter() - t0, ipopt_iterations=st["iterations"], ipopt_status=st["status"])
out["peak_rss_mb"] = peak_mb()   # with IPOPT
print("RESULT " + json.dumps(out))
"""


def run_scaling(rows, sizes, scheme, K, ipopt_max):
    for N in sizes:
        cmd = [sys.executable, "-c", SCALING_CHILD, str(N), scheme, str(K), "1" if N <= ipopt_max else "0"]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
        line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
        if not line:
            print(p.stdout[-2000:], p.stderr[-2000:])
            rows.append({"section": "scaling", "intervals": N, "status": "child failed"})
            continue
        r = {"section": "scaling", **json.loads(line[0][7:])}
        rows.append(r)
        print(f"  scaling N={N}: build {r['build_s']:.3f}s newton {r['newton_s']:.4f}s "
              f"({r['newton_iterations']} it) ipopt {r.get('ipopt_s', math.nan):.3f}s peak {r['peak_rss_mb']:.0f} MB",
              flush=True)


# ---------------------------------------------------------------------------
# 6. the Fig. 1 sweep from a fresh process
# ---------------------------------------------------------------------------
FIG1_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
from kinetic_bvp.io import config as cfg
from kinetic_bvp.studies.runner import solve_incline_cases
t_import = time.perf_counter() - t0
cases = []
for f in sys.argv[1:]:
    cases += cfg.load_cases(f)
t1 = time.perf_counter()
sols = solve_incline_cases(cases)
t2 = time.perf_counter()
print("RESULT " + json.dumps({"cases": len(cases), "converged": sum(s.converged for s in sols),
      "solve_s": t2 - t1, "import_s": t_import,
      "per_angle": {c["name"]: 0 for c in cases}}))
"""


def run_fig1(rows, repeats):
    files = [str(p) for p in sorted((ROOT / "configs").glob("fig1_*.yaml"))]
    best = None
    for _ in range(max(1, repeats)):
        p = subprocess.run([sys.executable, "-c", FIG1_CHILD] + files, capture_output=True, text=True,
                           timeout=1800)
        line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
        if not line:
            print(p.stdout[-2000:], p.stderr[-2000:])
            return
        r = json.loads(line[0][7:])
        if best is None or r["solve_s"] < best["solve_s"]:
            best = r
    best.pop("per_angle", None)
    rows.append({"section": "fig1", **best})
    print(f"  fig1 sweep: {best['cases']} cases, {best['converged']} converged, "
          f"{best['solve_s']:.2f} s (build included; imports {best['import_s']:.2f} s)", flush=True)


# ---------------------------------------------------------------------------
# report
# ---------------------------------------------------------------------------
def write_csv(path, rows):
    keys = []
    for r in rows:
        for k in r:
            if k not in keys:
                keys.append(k)
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


def plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), sharey=True)
    for ax, mode in zip(axes, ("warm", "cold")):
        groups = {}
        for r in rows:
            if r.get("mode") != mode or r.get("err") is None or not r.get("time_s"):
                continue
            if r["section"] == "study":
                key = f"{r['method']} {r['scheme']} K={r['degree']}"
                x = r["intervals"]
            elif r["section"] == "baseline":
                if r.get("holdup") != 10.0:      # the study's cases only: the medians compare alike
                    continue
                key = "solve_bvp"
                x = -math.log10(r["tol"])
            else:
                continue
            groups.setdefault(key, {}).setdefault(x, []).append((r["time_s"], max(r["err"], 1e-16)))
        for key, pts in sorted(groups.items()):
            xs = sorted(pts)
            # median over the benchmark cases of time and error at each mesh size / tolerance
            t = [np.median([p[0] for p in pts[x]]) for x in xs]
            e = [np.median([p[1] for p in pts[x]]) for x in xs]
            style = "k-o" if key == "solve_bvp" else ("-" if key.startswith("newton") else "--")
            ax.loglog(t, e, style, label=key, lw=2.5 if key == "solve_bvp" else 1.2, ms=3)
        ax.axhline(1e-6, color="grey", lw=0.8, ls=":")
        ax.set_xlabel(f"{mode} run time per case (s), median over cases")
        ax.set_title(f"{mode}: max(rel. error of H, U), hold-up 10 at 22/25/28 deg")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("relative error (median over cases)")
    axes[1].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def md_table(rows, cols):
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = []
        for c in cols:
            v = r.get(c)
            cells.append(f"{v:.3g}" if isinstance(v, float) else ("" if v is None else str(v)))
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", default="output/work_precision")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true",
                    help="only the target rows of issue 16, each against its baseline in the same run "
                         "(scripts/speed_targets.py; under 3 minutes)")
    ap.add_argument("--smoke", action="store_true", help="every section on a small grid (a smoke run)")
    ap.add_argument("--sections", default="study,baseline,defaults,scaling,fig1",
                    help="comma-separated; the references are always computed")
    ap.add_argument("--report-only", action="store_true", help="rebuild report.md and the plot from the CSVs")
    args = ap.parse_args(argv)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    if args.quick:
        import speed_targets
        speed_targets.main(["-o", str(out), "--repeats", str(args.repeats)])
        return
    args.quick = args.smoke          # the small grid below
    sections = args.sections.split(",")
    if args.report_only:
        report(out)
        return
    # the smoothed model (branch_width 0.01, chain_width 0.02): scipy's solve_bvp, the baseline, has
    # no exact interfaces, and both sides of a comparison must solve the same model (issue 16
    # measures the exact default against it)
    from kinetic_bvp.physics.model import ModelOptions
    base = InclineSolver(ModelOptions(branch_width=0.01, chain_width=0.02))
    t_all = time.perf_counter()
    ref_rows = []
    print("1. references", flush=True)
    refs, neighbours = build_references(base, ref_rows)
    write_csv(out / "references.csv", ref_rows)
    print(md_table(ref_rows, ["inclination_deg", "holdup", "intervals", "H_over_d", "U_over_sqrt_gd",
                              "dH_prev", "dU_prev", "dH_last", "dU_last"]), flush=True)
    # the full (scheme x degree x N x method) grid on the medium flow of each angle; the
    # baseline and the default numerics on all nine cases
    study_cases = {(22.0, 10.0), (25.0, 10.0), (28.0, 10.0)}
    if args.quick:
        degrees, Ns, cold_cases = [3], [25, 100], {(25.0, 10.0)}
        tols = [1e-3, 1e-6]
    else:
        degrees, Ns, cold_cases = [1, 2, 3, 4, 5], [12, 25, 50, 100, 200, 400, 800], {(22.0, 10.0), (25.0, 10.0),
                                                                                     (28.0, 10.0)}
        tols = [1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8]
    for sec, title in (("study", "2. study"), ("baseline", "3. baseline (scipy solve_bvp)"),
                       ("defaults", "4. defaults"), ("scaling", "5. scaling"), ("fig1", "6. fig1 sweep")):
        if sec not in sections:
            continue
        print(title, flush=True)
        rows = []
        if sec == "study":
            run_study(base, refs, neighbours, rows, ["legendre", "radau"], degrees, Ns, ["newton", "ipopt"],
                      args.repeats, cold_cases, study_cases)
        elif sec == "baseline":
            run_baseline(base, refs, neighbours, rows, tols, args.repeats, cold_cases)
        elif sec == "defaults":
            cands = [dict(degree=3, scheme="legendre", defect_tol=1e-3, intervals=50),     # shipped
                     dict(degree=3, scheme="radau", defect_tol=1e-6, intervals=100),      # former default
                     dict(degree=3, scheme="radau", defect_tol=1e-3, intervals=50),
                     dict(degree=2, scheme="legendre", defect_tol=1e-3, intervals=50),
                     dict(degree=4, scheme="legendre", defect_tol=1e-3, intervals=50),
                     dict(degree=4, scheme="legendre", defect_tol=1e-2, intervals=50),
                     dict(degree=3, scheme="legendre", defect_tol=1e-4, intervals=50)]
            run_defaults(base, refs, neighbours, rows, cands[:2] if args.quick else cands, args.repeats)
        elif sec == "scaling":
            sizes = [100, 1000] if args.quick else [100, 300, 1000, 3000, 10000]
            run_scaling(rows, sizes, base.numerics.scheme, base.numerics.degree, ipopt_max=10000)
        elif sec == "fig1":
            run_fig1(rows, 1 if args.quick else 2)
        write_csv(out / f"{sec}.csv", rows)
    report(out)
    print(f"wrote {out}/*.csv, work_precision.png, report.md ({time.perf_counter() - t_all:.0f} s)")


def read_csv(path):
    if not path.exists():
        return []
    out = []
    with open(path) as fh:
        for r in csv.DictReader(fh):
            row = {}
            for k, v in r.items():
                if v in ("", None):
                    row[k] = None
                    continue
                try:
                    f = float(v)
                    row[k] = int(f) if k in ("degree", "intervals", "iterations") and f.is_integer() else f
                except ValueError:
                    row[k] = v
            out.append(row)
    return out


def best_at(rows, tol=1e-6):
    """Per (case, label): the fastest run whose H and U errors are both <= tol."""
    best = {}
    for r in rows:
        if r.get("err") is None or r["err"] > tol or r.get("time_s") is None:
            continue
        if r["section"] == "study":
            label = f"{r['method']} {r['mode']}"
        elif r["section"] == "baseline":
            label = f"solve_bvp {r['mode']}"
        elif (r["section"] == "defaults" and r.get("num_scheme") == "legendre" and r.get("num_degree") == 3
              and r.get("num_defect_tol") == 1e-3):
            label = f"shipped {r['mode']}"
        else:
            continue
        key = ((r["inclination_deg"], r["holdup"]), label)
        if key not in best or r["time_s"] < best[key]["time_s"]:
            best[key] = r
    return best


def report(out: Path):
    """report.md and work_precision.png from the CSVs in ``out`` (also: --report-only)."""
    ref_rows = read_csv(out / "references.csv")
    rows = []
    for sec in ("study", "baseline", "defaults", "scaling", "fig1"):
        rows += read_csv(out / f"{sec}.csv")
    plot(rows, out / "work_precision.png")
    lines = ["# Work-precision report", "", "## References (degree-6 Gauss-Legendre, successive halvings)", "",
             md_table(ref_rows, ["inclination_deg", "holdup", "intervals", "H_over_d", "U_over_sqrt_gd",
                                 "dH_prev", "dU_prev", "dH_last", "dU_last"]), ""]
    best = best_at(rows)
    cases = sorted({k[0] for k in best})
    labels = ["newton warm", "ipopt warm", "newton cold", "ipopt cold", "shipped warm", "shipped cold",
              "solve_bvp warm", "solve_bvp cold"]
    tab = []
    for c in cases:
        r = {"case": f"{c[0]:g} deg / {c[1]:g}"}
        for lab in labels:
            b = best.get((c, lab))
            if b is None:
                r[lab] = "not reached"
            elif lab.startswith("solve_bvp"):
                r[lab] = f"{b['time_s'] * 1e3:.1f} ms (tol {b['tol']:g})"
            elif lab.startswith("shipped"):
                r[lab] = f"{b['time_s'] * 1e3:.1f} ms (N={b.get('intervals')})"
            else:
                r[lab] = f"{b['time_s'] * 1e3:.1f} ms ({b.get('scheme')} K={b.get('degree')} N={b.get('intervals')})"
        nw, sb = best.get((c, "newton warm")), best.get((c, "solve_bvp warm"))
        r["solve_bvp warm / newton warm"] = f"{sb['time_s'] / nw['time_s']:.1f}" if nw and sb else ""
        dw = best.get((c, "shipped warm"))
        r["solve_bvp warm / shipped warm"] = f"{sb['time_s'] / dw['time_s']:.1f}" if dw and sb else ""
        nc, sc = best.get((c, "newton cold")), best.get((c, "solve_bvp cold"))
        r["newton cold / solve_bvp cold"] = f"{nc['time_s'] / sc['time_s']:.2f}" if nc and sc else ""
        tab.append(r)
    lines += ["## Fastest run reaching a relative error of 1e-6 in H and U, per case", "",
              md_table(tab, ["case"] + labels + ["solve_bvp warm / newton warm", "solve_bvp warm / shipped warm",
                                                 "newton cold / solve_bvp cold"]), ""]
    for sec, cols in (("study", ["scheme", "degree", "intervals", "method", "mode", "inclination_deg",
                                 "holdup", "time_s", "err_H", "err_U", "err_nu", "err_u", "err_T", "status"]),
                      ("baseline", ["tol", "mode", "inclination_deg", "holdup", "time_s", "intervals",
                                    "err_H", "err_U", "err_nu", "err_u", "err_T", "status"]),
                      ("defaults", None), ("scaling", None), ("fig1", None)):
        sel = [r for r in rows if r.get("section") == sec]
        if not sel:
            continue
        if cols is None:
            cols = []
            for r in sel:
                cols += [k for k in r if k not in cols and k != "section"]
        lines += [f"## {sec}", "", md_table(sel, cols), ""]
    tmp = out / "report.md.tmp"
    tmp.write_text("\n".join(lines))
    os.replace(tmp, out / "report.md")


if __name__ == "__main__":
    main()
