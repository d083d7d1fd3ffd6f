"""Exact interfaces against smoothed switches on a piecewise-smooth BVP with a known solution.

y'' = y where y < 1, y'' = -y where y > 1, y(0) = 0, y(1) = 1.3 (``bvp.problems.SwitchedOscillator``).
Prints (1) the error at the mesh nodes of the exact-interface solution on uniform meshes and the
observed order; (2) solve_bvp at tol 1e-8 on the tanh-blended problem at widths 1e-2, 1e-3, 1e-4:
its distance from the exact solution and the nodes it needed, against the exact-interface solve.

    python scripts/piecewise_study.py
"""
import math
import time

import numpy as np

from kinetic_bvp.bvp import solve_bvp
from kinetic_bvp.bvp.piecewise import solve_piecewise_bvp
from kinetic_bvp.bvp.problems import SwitchedOscillator


def main():
    T = SwitchedOscillator(1.3)
    x, y = T.guess()
    t0 = time.perf_counter()
    r = solve_piecewise_bvp(T.funs, T.switch, T.bc, x, y, tol=1e-8)
    t_exact = time.perf_counter() - t0
    xs = np.linspace(0, 1, 4001)
    err_exact = np.abs(r.sol(xs) - T.exact(xs)).max()
    print("exact interfaces on uniform meshes (Gauss-Legendre, K = 3):")
    print("| N | max error at the nodes | order | interface error |\n|---|---|---|---|")
    prev = None
    for N in (2, 4, 8, 16):
        e, xi = T.uniform_mesh_error(r, N)
        o = "" if prev is None else f"{math.log2(prev / e):.2f}"
        print(f"| {N} | {e:.2e} | {o} | {abs(xi - T.xi):.1e} |")
        prev = e
    print("\nsolve_bvp, tol 1e-8:")
    print("| model | max error against the exact solution | mesh nodes | wall time (s) |\n|---|---|---|---|")
    print(f"| exact interfaces | {err_exact:.1e} | {len(r.stacked.x)} | {t_exact:.2f} |")
    for w in (1e-2, 1e-3, 1e-4):
        def fun(x_, y_, w=w):
            sig = 0.5 * (1.0 + np.tanh((y_[0] - 1.0) / w))
            return np.array([y_[1], y_[0] * (1.0 - 2.0 * sig)], dtype=object)
        t0 = time.perf_counter()
        res = solve_bvp(fun, lambda ya, yb: np.array([ya[0], yb[0] - T.yb], dtype=object), x, y, tol=1e-8,
                        max_nodes=50000)
        dt = time.perf_counter() - t0
        e = np.abs(res.sol(xs) - T.exact(xs)).max()
        print(f"| tanh blend, width {w:g} | {e:.1e} (status {res.status}) | {len(res.x)} | {dt:.2f} |")


if __name__ == "__main__":
    main()
