"""Mesh independence of the shipped Fig. 1 cases: H and U on the final adapted mesh and on a
mesh twice as fine (every interval halved), with their relative change.

    python scripts/mesh_check.py [configs/fig1_*.yaml ...] [-o output/mesh_check.csv]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


from kinetic_bvp.io import config as cfg  # noqa: E402
from kinetic_bvp.io import files as io  # noqa: E402
from kinetic_bvp.studies.runner import solve_incline_cases, solver_for  # noqa: E402
from kinetic_bvp.scenes.incline.solution import Solution  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("cases", nargs="*", default=sorted(str(p) for p in (ROOT / "configs").glob("fig1_*.yaml")))
    ap.add_argument("-o", "--output", default="output/mesh_check.csv")
    args = ap.parse_args()
    rows = []
    cache = {}
    print(f"{'deg':>4} {'holdup':>6} {'H/d':>11} {'U/(gd)^.5':>11} {'conv':>5} {'wall_s':>7} {'N':>5} "
          f"{'dH_rel':>9} {'dU_rel':>9}")
    for f in args.cases:
        cases = cfg.load_cases(f)
        sols = solve_incline_cases(cases, cache=cache)
        for c, s in sorted(zip(cases, sols), key=lambda cs: cs[0]["holdup"]):
            dH = dU = float("nan")
            if s.converged:
                sv = solver_for(c, cache)
                m = s.fun.mesh
                fine = np.sort(np.concatenate([m, 0.5 * (m[1:] + m[:-1])]))
                fun, H, st = sv.solve_on_mesh(s.theta, fine, s.fun, s.H)
                if st["success"]:
                    f2 = Solution.from_mesh(s.theta, fun, H, sv, st)
                    dH, dU = abs(H - s.H) / s.H, abs(f2.U - s.U) / s.U
            N = s.fun.N if s.fun is not None else 0
            rows.append([c["inclination_deg"], c["holdup"], s.H, s.U, s.converged, s.wall_time_s, N, dH, dU])
            print(f"{c['inclination_deg']:4g} {c['holdup']:6g} {s.H:11.6f} {s.U:11.6f} {str(s.converged):>5} "
                  f"{s.wall_time_s:7.2f} {N:5d} {dH:9.1e} {dU:9.1e}", flush=True)
    io.write_csv(args.output, ["inclination_deg", "holdup", "H_over_d", "U_over_sqrt_gd", "converged",
                               "wall_time_s", "intervals", "rel_change_H_2x", "rel_change_U_2x"], rows)
    print("wrote", args.output)


if __name__ == "__main__":
    main()
