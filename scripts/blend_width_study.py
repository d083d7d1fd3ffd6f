"""Study of the smoothing of the non-smooth points (docs/numerics.md).

For a few cases, solves the BVP with the branch blend width w (nu = 0.49 switch) and the
chain-length smoothing width decreasing, for both blend readings, and prints a table of
H/d and U/(g d)^1/2 with their change from the previous width.

    python scripts/blend_width_study.py [-o output/blend_width_study.csv]
"""
from __future__ import annotations

import argparse
import math
import time

from pathlib import Path


from kinetic_bvp.scenes.incline import problem as inc  # noqa: E402
from kinetic_bvp.io import files as io  # noqa: E402
from kinetic_bvp.physics.model import ModelOptions  # noqa: E402
from kinetic_bvp.scenes.incline.solver import InclineSolver, Numerics  # noqa: E402

CASES = [(22.0, 8.0), (25.0, 8.0), (28.0, 8.0)]
STUDIES = {
    "consistent": [0.04, 0.02, 0.01, 0.0075, 0.006],
    "piecewise": [0.04, 0.02, 0.01, 0.005, 0.0025, 0.00125],
}
CHAIN_WIDTHS = [0.08, 0.04, 0.02, 0.01, 0.005]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("-o", "--output", default="output/blend_width_study.csv")
    args = ap.parse_args()
    rows = []
    num = Numerics(max_intervals=6400)
    for incl, hold in CASES:
        theta = inc.theta_vector(incl, hold, 0.6, 0.5, math.pi / 3)
        for blend, widths in list(STUDIES.items()) + [("chain_width", CHAIN_WIDTHS)]:
            prev, prevH, prevU = None, None, None
            for w in widths:
                if blend == "chain_width":      # the branch switch blended as the former default
                    opts = ModelOptions(chain_width=w, branch_width=0.01)
                else:                           # the chain rule smoothed as the former default
                    opts = ModelOptions(branch_blend=blend, branch_width=w, chain_width=0.02)
                sv = InclineSolver(opts, num)
                t0 = time.perf_counter()
                sol = sv.solve(theta, warm=prev) if prev is not None else sv.solve(theta)
                if sol.converged:
                    dH = abs(sol.H - prevH) / sol.H if prevH else float("nan")
                    dU = abs(sol.U - prevU) / sol.U if prevU else float("nan")
                    prev, prevH, prevU = sol, sol.H, sol.U
                else:
                    dH = dU = float("nan")
                rows.append([incl, hold, blend, w, sol.outcome, sol.H, sol.U, dH, dU,
                             sol.fun.N if sol.fun is not None else 0, time.perf_counter() - t0])
                print(f"{incl:5.1f} {hold:5.1f} {blend:11s} w={w:<8g} {sol.outcome:12s} H={sol.H:.7g} "
                      f"U={sol.U:.7g} dH={dH:.2e} dU={dU:.2e} N={rows[-1][-2]}", flush=True)
    io.write_csv(args.output, ["inclination_deg", "holdup", "study", "width", "outcome", "H_over_d",
                               "U_over_sqrt_gd", "rel_change_H", "rel_change_U", "intervals", "wall_s"], rows)
    print("wrote", args.output)


if __name__ == "__main__":
    main()
