"""The incline with the branch switch at nu = 0.49 as an exact interface (issue 14, a first study).

The collocation core's piecewise solver (kinetic_bvp.bvp.piecewise) is given the incline's two
branches -- the model with the switch moved out of reach, dense everywhere or collisional
everywhere -- and the switch nu - nu_switch; the base and top conditions use the model with a
sharp switch (their states lie on one side of it).  All six solver states are continuous at an
interface: the "piecewise" reading of the issue (p jumps with p/T).  The start is the default
(smoothed, consistent-blend) solution.  The same cases are solved with the piecewise blend at
widths 1e-2, 1e-3, 1e-4 by the incline solver, to see the smoothed solutions approach the exact
one.

    python scripts/incline_exact_switch.py [--cases 22:10,25:10,25:4]
"""
import argparse
import math
import time

from kinetic_bvp import solve_case
from kinetic_bvp.scenes.incline.exact import (depth_average_velocity, exact_interface_solution, halving_change,
                                              interface_report)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="22:10,25:10,25:4")
    a = ap.parse_args(argv)
    print("| case | model | H/d | U/(gd)^1/2 | interfaces (y/H) | branches | nodes | time (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for item in a.cases.split(","):
        incl, hold = (float(v) for v in item.split(":"))
        base = solve_case("configs/fig1_25deg.yaml", inclination_deg=incl, holdup=hold)
        print(f"| {incl:g}°, {hold:g} | default (consistent, width 0.01) | {base.H:.8f} | {base.U:.8f} | | | {base.fun.N} | |")
        for w in (0.005,):          # the consistent blend is only defined down to about 0.0045 at e = 0.6
            s = solve_case("configs/fig1_25deg.yaml", inclination_deg=incl, holdup=hold,
                           **{"model.branch_width": w})
            print(f"| | consistent blend, width {w:g} | {s.H:.8f} | {s.U:.8f} | | | {s.fun.N if s.fun else '-'} "
                  f"({s.outcome}) | |")
        for w in (1e-2, 1e-3, 1e-4):
            t0 = time.perf_counter()
            s = solve_case("configs/fig1_25deg.yaml", inclination_deg=incl, holdup=hold, warm=None,
                           **{"model.branch_blend": "piecewise", "model.branch_width": w})
            print(f"| | piecewise blend, width {w:g} | {s.H:.8f} | {s.U:.8f} | | | {s.fun.N if s.fun else '-'} "
                  f"({s.outcome}) | {time.perf_counter() - t0:.2f} |")
        for reading in ("piecewise", "consistent"):
            t0 = time.perf_counter()
            r = exact_interface_solution(base, reading)
            H = float(r.p[0]) if r.p is not None else math.nan
            print(f"| | **exact interface, {reading}** (status {r.status}) | {H:.8f} | {depth_average_velocity(r):.8f} | "
                  f"{', '.join(f'{v:.6f}' for v in r.interfaces)} | {r.branches} | {len(r.stacked.x)} | "
                  f"{time.perf_counter() - t0:.2f} |")
            if r.success:
                dH, dU = halving_change(r)
                jumps = "; ".join(f"nu {i['nu_left']:.4f} -> {i['nu_right']:.4f}, p {i['p_left']:.6g} -> {i['p_right']:.6g}"
                                  for i in interface_report(r, base.theta))
                print(f"| | (every interval halved: H changes {dH:.1e}, U {dU:.1e}; at the interfaces: {jumps or 'none'}) "
                      "| | | | | | |")


if __name__ == "__main__":
    main()
