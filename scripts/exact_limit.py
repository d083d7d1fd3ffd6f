"""The smoothed switches tend to the exact interfaces as their width goes to 0 (issue 14, item 5).

For each case and reading, the exact-interface solution (the default: model.branch_width = 0,
model.chain_width = 0) against the smoothed model at widths w = 1e-2 .. 1e-4 (branch_width = w,
chain_width = 2 w), all with numerics.defect_tol = 1e-6 so that the discretisation error (below
1e-9 in H and U) does not hide the model's.  Printed: the relative gaps in H and U and the observed
rate log10(gap(10 w) / gap(w)) per decade.  The consistent blend has no limit below w ~ 0.0045 at
e = 0.6 (its p/T stops increasing with nu, docs/model.md), so for that reading only w = 1e-2 and
5e-3 are shown, against the exact consistent interface.

    python scripts/exact_limit.py [--out output/exact_limit.json]
"""
from __future__ import annotations

import argparse
import json
import math
import time

from kinetic_bvp import solve_case

CASES = [("configs/fig1_25deg.yaml", 25.0, 10.0), ("configs/fig1_25deg.yaml", 25.0, 4.0),
         ("configs/fig1_28deg.yaml", 28.0, 10.0)]
TIGHT = {"numerics.defect_tol": 1e-6}


def gaps(case, incl, hold, reading, widths):
    base = dict(inclination_deg=incl, holdup=hold, **TIGHT, **{"model.branch_blend": reading})
    ex = solve_case(case, **base)
    rows = []
    if not ex.converged:
        return ex, [{"width": None, "outcome": ex.outcome, "message": ex.message}]
    for w in widths:
        s = solve_case(case, **base, **{"model.branch_width": w, "model.chain_width": 2 * w})
        rows.append({"width": w, "outcome": str(s.outcome), "H": s.H, "U": s.U,
                     "gap_H": abs(s.H - ex.H) / ex.H, "gap_U": abs(s.U - ex.U) / ex.U})
    return ex, rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="output/exact_limit.json")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    out = []
    print("| case | reading | exact H | exact U | width | gap H | gap U | rate H | rate U |")
    print("|---|---|---|---|---|---|---|---|---|")
    for case, incl, hold in CASES:
        for reading, widths in (("piecewise", (1e-2, 1e-3, 1e-4)), ("consistent", (1e-2, 5e-3))):
            ex, rows = gaps(case, incl, hold, reading, widths)
            prev = None
            for r in rows:
                if r.get("width") is None:
                    print(f"| {incl:g} deg, {hold:g} | {reading} | {r['outcome']} | | | | | | |")
                    continue
                rate = ["", ""]
                if prev is not None and r["outcome"] == "converged":
                    d = math.log10(prev["width"] / r["width"])
                    rate = [f"{math.log10(prev[k] / r[k]) / d:.2f}" if r[k] > 0 else "" for k in ("gap_H", "gap_U")]
                print(f"| {incl:g} deg, {hold:g} | {reading} | {ex.H:.9f} | {ex.U:.9f} | {r['width']:g} | "
                      f"{r['gap_H']:.2e} | {r['gap_U']:.2e} | {rate[0]} | {rate[1]} |" if r["outcome"] == "converged"
                      else f"| {incl:g} deg, {hold:g} | {reading} | {ex.H:.9f} | {ex.U:.9f} | {r['width']:g} | "
                           f"{r['outcome']} | | | |")
                prev = r if r["outcome"] == "converged" else prev
            out.append({"case": case, "inclination_deg": incl, "holdup": hold, "reading": reading,
                        "exact": {"outcome": str(ex.outcome), "H": ex.H, "U": ex.U,
                                  "segments": ex.stats.get("segments_text")}, "smoothed": rows})
    from pathlib import Path
    from kinetic_bvp.io.files import atomic_write_text
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(a.out, json.dumps(out, indent=1))
    print(f"written {a.out} in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
