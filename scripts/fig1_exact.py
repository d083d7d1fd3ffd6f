"""Fig. 1's cases with the branch switch as an exact interface (issue 14, item 6: before/after).

Every case of configs/fig1_*.yaml is solved as shipped (the smoothed default, continuation chains
of ``kinetic-bvp run``), then with the exact interface in both readings from that solution
(:func:`kinetic_bvp.scenes.incline.exact.exact_interface_solution`).  Writes ``OUT/fig1_exact.csv``
(atomically) and prints the largest relative changes per inclination.

    python scripts/fig1_exact.py -o output/fig1_exact
"""
import argparse
import csv
import io
import math
import time
from pathlib import Path

from kinetic_bvp.io import config as cfg
from kinetic_bvp.io import files as kio
from kinetic_bvp.scenes.incline.exact import depth_average_velocity, exact_interface_solution
from kinetic_bvp.studies.runner import solve_incline_cases

COLUMNS = ("inclination_deg", "holdup", "H_default", "U_default", "H_consistent", "U_consistent",
           "status_consistent", "H_piecewise", "U_piecewise", "status_piecewise", "interfaces_consistent")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-o", "--outdir", default="output/fig1_exact")
    ap.add_argument("--piecewise-max-inclination", type=float, default=26.0,
                    help="the piecewise reading only up to this inclination: from the consistent start at "
                         "28 deg its Newton does not converge and a failed attempt costs about 100 s")
    a = ap.parse_args(argv)
    out = Path(a.outdir)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    t0 = time.perf_counter()
    for f in sorted(Path("configs").glob("fig1_*.yaml")):
        cases = cfg.load_cases(f)
        sols = solve_incline_cases(cases)
        for case, sol in zip(cases, sols):
            row = {"inclination_deg": case["inclination_deg"], "holdup": case["holdup"],
                   "H_default": sol.H, "U_default": sol.U}
            for reading in ("consistent", "piecewise"):
                skip = reading == "piecewise" and case["inclination_deg"] > a.piecewise_max_inclination
                r = exact_interface_solution(sol, reading) if sol.converged and not skip else None
                ok = r is not None and r.success
                row[f"H_{reading}"] = float(r.p[0]) if ok else math.nan
                row[f"U_{reading}"] = depth_average_velocity(r) if ok else math.nan
                row[f"status_{reading}"] = r.status if r is not None else ("skipped" if skip else "no start")
                if reading == "consistent":
                    row["interfaces_consistent"] = " ".join(f"{v:.6f}" for v in r.interfaces) if ok else ""
            rows.append(row)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS)
    w.writeheader()
    w.writerows(rows)
    kio.atomic_write_text(out / "fig1_exact.csv", buf.getvalue())
    print(f"{len(rows)} cases in {time.perf_counter() - t0:.0f} s; wrote {out / 'fig1_exact.csv'}")
    print("| inclination | cases | max rel change H (consistent) | U (consistent) | H (piecewise) | U (piecewise) | not solved (c / p) |")
    print("|---|---|---|---|---|---|---|")
    for incl in sorted({r["inclination_deg"] for r in rows}):
        rs = [r for r in rows if r["inclination_deg"] == incl]

        def mx(k, d):
            v = [abs(r[k] - r[d]) / abs(r[d]) for r in rs if math.isfinite(r[k])]
            return f"{max(v):.1e}" if v else "-"
        nc = sum(1 for r in rs if not math.isfinite(r["H_consistent"]))
        npw = sum(1 for r in rs if not math.isfinite(r["H_piecewise"]))
        print(f"| {incl:g}° | {len(rs)} | {mx('H_consistent', 'H_default')} | {mx('U_consistent', 'U_default')} | "
              f"{mx('H_piecewise', 'H_default')} | {mx('U_piecewise', 'U_default')} | {nc} / {npw} |")


if __name__ == "__main__":
    main()
