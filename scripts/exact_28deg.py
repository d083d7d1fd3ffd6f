"""The steady solutions at 28 deg in the exact model (issue 14, item 4): the families, where they
end, and their smoothed counterparts.

For the paper's material (e = 0.6, c = 0.5, psi = pi/3) at 28 deg:

1. family B (dense base): the default solve at hold-up 10 (the smoothed start reached from the
   dense 22-deg flow, then sharpened), followed in hold-up down to 3 and up to 24 in the exact
   model itself (``InclineSolver.continue_exact``: the stacked problem, its segments re-read
   after every step);
2. family A (collisional base): the default solve at hold-up 6, whose base layer is collisional,
   followed the same way;
3. the piecewise reading: the exact piecewise solution at 25 deg, hold-up 10, followed in
   inclination to 28 deg, then in hold-up;
4. at hold-up 10, each family's smoothed counterpart at widths 1e-2, 1e-3, 1e-4 (branch_width w,
   chain_width 2 w; the consistent blend exists only at 1e-2), Newton from the exact solution.

A family ends where its continuation stops (the step falls below 1/4096 of a unit hold-up step):
a fold estimate between the last hold-up reached and the next.  Prints the tables of
docs/model.md; writes OUT/exact_28deg.json.

    python scripts/exact_28deg.py [-o output/exact_28deg]
"""
from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from kinetic_bvp.io.files import atomic_write_text
from kinetic_bvp.physics import model as mdl
from kinetic_bvp.scenes.incline.exact import branch_name
from kinetic_bvp.scenes.incline.problem import theta_vector
from kinetic_bvp.scenes.incline.solver import InclineSolver, Numerics


def th(incl, hold):
    return theta_vector(incl, hold, 0.6, 0.5, math.pi / 3)


def row(sol, family, reading):
    pr = sol.profiles
    return {"family": family, "reading": reading, "holdup": sol.holdup, "inclination_deg": sol.inclination_deg,
            "outcome": str(sol.outcome), "H": sol.H, "U": sol.U, "nu_base": float(pr["nu"][0]),
            "base": branch_name(sol.segments[0], sol.options) if sol.segments else "smoothed",
            "pinned_base_weight": sol.stats.get("pinned_base_weight"),
            "segments": sol.stats.get("segments_text", "")}


def follow_family(solver, sol, holdups, family, reading, echo, keep):
    """Rows of the family through ``holdups`` (in order from sol's), and the fold estimate; the
    solutions at hold-up 10 go into ``keep[family]``."""
    rows, cur, fold = [row(sol, family, reading)], sol, None
    if sol.holdup == 10.0:
        keep[family] = sol
    echo(rows[-1])
    for h in holdups:
        new, walk = solver.continue_exact(cur, th(28.0, h))
        if new is None or not new.converged:
            h0 = cur.holdup
            reached = h0 * (h / h0) ** walk.reached            # the hold-up is followed geometrically
            fold = {"between": [h0, h], "reached_holdup": reached, "status": walk.status}
            echo(f"  {family}: continuation {h0:g} -> {h:g} stopped at hold-up {reached:.4f} ({walk.status})")
            break
        rows.append(row(new, family, reading))
        echo(rows[-1])
        cur = new
        if new.holdup == 10.0:
            keep[family] = new
    return rows, fold


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--out", default="output/exact_28deg")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    say = lambda r: print(r if isinstance(r, str) else  # noqa: E731
                          f"  {r['family']} {r['reading']} hold-up {r['holdup']:g}: {r['outcome']} H={r['H']:.6f} "
                          f"U={r['U']:.6f} nu(0)={r['nu_base']:.4f} base {r['base']}"
                          + (f" pinned (w = {r['pinned_base_weight']:.4f})" if r.get('pinned_base_weight') is not None else "")
                          + f"; {r['segments']}", flush=True)
    num = Numerics(time_limit_s=60.0)
    cons = InclineSolver(mdl.ModelOptions(), num)
    out = {"families": {}, "folds": {}, "smoothed": []}
    exact10 = {}
    down, up = list(range(9, 2, -1)), list(range(11, 25))
    # B: the default solve; A: the same case with the mesh refined to defect_tol 1e-6, whose
    # smoothed start lands on the other solution (docs/model.md: which one a solve reaches depends
    # on the path); each is then followed with the default numerics
    tight = InclineSolver(mdl.ModelOptions(), replace(num, defect_tol=1e-6))
    starts = {"B": cons.solve(th(28.0, 10.0)), "A": tight.solve(th(28.0, 10.0))}
    for fam, s in starts.items():
        assert s.converged, s.message
        print(f"family {fam}: start at hold-up {s.holdup:g}: base {branch_name(s.segments[0], s.options)}")
    for fam, s in starts.items():
        if fam == "A":             # on the default numerics' mesh sizes from here
            s, _ = cons.continue_exact(s, s.theta)
        h0 = int(round(s.holdup))
        rows_d, fold_d = follow_family(cons, s, [h for h in range(h0 - 1, 2, -1)], fam, "consistent", say, exact10)
        rows_u, fold_u = follow_family(cons, s, [h for h in range(h0 + 1, 25)], fam, "consistent", say, exact10)
        out["families"][fam] = sorted(rows_d + rows_u[1:], key=lambda r: r["holdup"])
        out["folds"][fam] = {"down": fold_d, "up": fold_u}
    # the piecewise reading, from 25 deg
    pw = InclineSolver(mdl.ModelOptions(branch_blend="piecewise"), num)
    s25 = pw.solve(th(25.0, 10.0))
    s28, walk = pw.continue_exact(s25, th(28.0, 10.0)) if s25.converged else (None, None)
    if s28 is not None and s28.converged:
        say(row(s28, "P", "piecewise"))
        rows_d, fold_d = follow_family(pw, s28, down, "P", "piecewise", say, exact10)
        rows_u, fold_u = follow_family(pw, s28, up, "P", "piecewise", say, exact10)
        out["families"]["P"] = sorted(rows_d + rows_u[1:], key=lambda r: r["holdup"])
        out["folds"]["P"] = {"down": fold_d, "up": fold_u}
    else:
        print(f"  piecewise: 25 -> 28 deg at hold-up 10 stopped at {getattr(walk, 'reached', 0):.4f} of the path "
              f"({getattr(walk, 'status', s25.message)})")
        out["folds"]["P"] = {"inclination": {"reached": getattr(walk, "reached", None),
                                             "status": getattr(walk, "status", None)}}
    # smoothed counterparts at hold-up 10
    for fam in out["families"]:
        src = exact10.get(fam)
        if src is None:
            continue
        for reading, widths in (("piecewise", (1e-2, 1e-3, 1e-4)), ("consistent", (1e-2,))):
            for w in widths:
                opts = replace(mdl.ModelOptions(), branch_blend=reading, branch_width=w, chain_width=2 * w)
                sm = InclineSolver(opts, num).solve(th(28.0, 10.0), warm=src, cold_fallback=False)
                out["smoothed"].append({"family": fam, "reading": reading, "width": w, "outcome": str(sm.outcome),
                                        "H": sm.H, "U": sm.U, "nu_base": float(sm.profiles["nu"][0]) if sm.fun is not None else None})
                print(f"  smoothed from {fam} exact, {reading} w={w:g}: {sm.outcome} H={sm.H:.6f} U={sm.U:.6f}")
    d = Path(a.out)
    d.mkdir(parents=True, exist_ok=True)
    atomic_write_text(d / "exact_28deg.json", json.dumps(out, indent=1, default=float))
    print(f"written {d / 'exact_28deg.json'} in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
