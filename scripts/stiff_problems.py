"""The generic collocation driver on classical singularly perturbed BVPs with exact solutions.

For every problem of ``kinetic_bvp.bvp.problems.PROBLEMS`` (Cash's bvpT2, T6, T9, T20, T21) and every
eps, solve with ``solve_generic`` by continuation from the problem's eps_start, then compare the
error against the exact solution with the solver's own estimate.  Prints a markdown table and
writes a CSV.

    /work/venv/bin/python scripts/stiff_problems.py [--tol 1e-6] [--eps 1e-2 1e-3 1e-4]
        [--scheme legendre|radau] [--degree 3] [--burgers] [-o output/stiff_problems.csv]
    /work/venv/bin/python scripts/stiff_problems.py --shishkin     # Radau vs Gauss on a fixed mesh

Columns: N = mesh intervals of the returned solution; true = max_j |y_h,j - y_j| / (1 + |y_j|)
(all states, 9 points per interval, scale per interval: the estimate's measure); est = the
solver's estimate (extrapolated discretisation error + next Newton correction); ratio = est /
true; defect = the largest relative residual |y_h' - f| / (1 + |f|) between collocation points
(scipy ``solve_bvp``'s control quantity, shown for comparison: it is not an error estimate);
time = wall time of the whole solve (continuation, NLP builds, estimate).
"""
from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path


import numpy as np  # noqa: E402

from kinetic_bvp.bvp.mesh import MeshFunction, mesh_nodes  # noqa: E402
from kinetic_bvp.bvp.error import scaled_error  # noqa: E402
from kinetic_bvp.bvp.newton import Workspace  # noqa: E402
from kinetic_bvp.bvp.problems import BURGERS_SHOCK, PROBLEMS  # noqa: E402

COLUMNS = ["problem", "cash", "kind", "eps", "tol", "scheme", "degree", "status", "intervals",
           "true_max_error", "estimated_error", "ratio", "algebraic_error", "inverse_jacobian_norm",
           "fine_true_error", "defect", "continuation_steps", "refinements", "iterations",
           "wall_time_s"]


def run(problem, eps, tol, scheme, degree):
    ws = Workspace(problem.bvp, degree, scheme)
    t0 = time.perf_counter()
    res = problem.solve(eps, tol, degree=degree, scheme=scheme, workspace=ws)
    wall = time.perf_counter() - t0
    true = problem.true_error(res) if res.fun is not None else math.nan
    fine = problem.true_error(res, fun=res.fine) if res.fine is not None else math.nan
    est = res.error_estimate
    return res, [problem.name, problem.cash, problem.kind, eps, tol, scheme, degree, res.status,
                 res.n_intervals, true, est, est / true if true > 0 else math.nan, res.algebraic_error,
                 res.inverse_jacobian_norm, fine, res.defect, res.continuation_steps, res.refinements,
                 res.iterations, wall]


def shishkin(eps=1e-4, sizes=(32, 64, 128), degree=3):
    """T2 (layer at x = 1) on a fixed Shishkin mesh (half the intervals in [1 - tau, 1],
    tau = 2 (K+1) eps ln N), Radau IIA against Gauss-Legendre: the error in the estimate's measure."""
    pb = PROBLEMS["T2_boundary_layer"]
    print(f"T2 at eps = {eps:g} on Shishkin meshes, K = {degree}: max error (all states)\n")
    print("| N | Radau: all states | Radau: max abs error of y | Gauss: all states | Gauss: max abs error of y |")
    print("|---|---|---|---|---|")
    for n in sizes:
        tau_s = min(0.5, 2 * (degree + 1) * eps * np.log(n))
        mesh = np.concatenate([np.linspace(0, 1 - tau_s, n // 2 + 1), np.linspace(1 - tau_s, 1, n // 2 + 1)[1:]])
        errs = []
        for scheme in ("radau", "legendre"):
            ws = Workspace(pb.bvp, degree, scheme)
            col = ws.collocation(n)
            nodes = mesh_nodes(mesh, col.tau)
            start = MeshFunction(mesh, col.tau, np.zeros((2, len(nodes) - 1)), np.zeros(2))
            fun, _, info = ws.solve_on_mesh([eps], mesh, start, [], method="newton")
            t = np.linspace(0.0, 1.0, 20001)
            ok = info["success"]
            errs += [float(scaled_error(fun, lambda t: pb.exact(t, eps)).max()) if ok else math.nan,
                     float(np.max(np.abs(fun(t)[0] - pb.exact(t, eps)[0]))) if ok else math.nan]
        print(f"| {n} | {errs[0]:.2e} | {errs[1]:.2e} | {errs[2]:.2e} | {errs[3]:.2e} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tol", type=float, default=1e-6)
    ap.add_argument("--eps", type=float, nargs="+", default=[1e-2, 1e-3, 1e-4])
    ap.add_argument("--scheme", default="legendre", choices=("legendre", "radau"))
    ap.add_argument("--degree", type=int, default=3)
    ap.add_argument("--problems", nargs="+", default=list(PROBLEMS), choices=list(PROBLEMS))
    ap.add_argument("--burgers", action="store_true",
                    help="also run the supersensitive Burgers shock (a negative control)")
    ap.add_argument("--shishkin", action="store_true",
                    help="only the fixed-mesh comparison of Radau and Gauss-Legendre on T2")
    ap.add_argument("-o", "--output", default="output/stiff_problems.csv")
    args = ap.parse_args(argv)
    if args.shishkin:
        shishkin()
        return
    problems = [PROBLEMS[n] for n in args.problems] + ([BURGERS_SHOCK] if args.burgers else [])
    rows, messages = [], []
    print(f"tol = {args.tol:g}, {args.scheme} collocation, K = {args.degree}\n")
    print("| problem | eps | status | N | true max error | estimated error | est/true | defect | time (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for pb in problems:
        for eps in args.eps:
            res, row = run(pb, eps, args.tol, args.scheme, args.degree)
            rows.append(row)
            r = dict(zip(COLUMNS, row))
            print(f"| {pb.name} ({pb.cash}) | {eps:g} | {res.status} | {r['intervals']} | "
                  f"{r['true_max_error']:.2e} | {r['estimated_error']:.2e} | {r['ratio']:.3g} | "
                  f"{r['defect']:.1e} | {r['wall_time_s']:.2f} |", flush=True)
            if res.status != 0:
                messages.append(f"{pb.name}, eps = {eps:g}: status {res.status}: {res.message}")
    for m in messages:
        print("\n" + m)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        w.writerows([[repr(v) if isinstance(v, float) else v for v in r] for r in rows])
    print(f"\nwrote {args.output}")


if __name__ == "__main__":
    main()
