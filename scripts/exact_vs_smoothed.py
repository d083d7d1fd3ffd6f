"""Fig. 1 on the exact interfaces (the default since issue 14) against the former smoothed default.

Solves the three shipped Fig. 1 files twice, the way ``kinetic-bvp figures`` does (chains in
hold-up): with the default (model.branch_width = 0, model.chain_width = 0: exact interfaces, the
consistent reading) and with the switches smoothed as the default was before (branch_width 0.01,
chain_width 0.02).  Prints H and U of every case, the relative change, the segments of the exact
solution, and the largest change per inclination; writes OUT/exact_vs_smoothed.csv.

    python scripts/exact_vs_smoothed.py [-o output/exact_vs_smoothed]
"""
from __future__ import annotations

import argparse
import csv
import io
import time
from pathlib import Path

from kinetic_bvp.io import config as cfg
from kinetic_bvp.io.files import atomic_write_text
from kinetic_bvp.studies.runner import solve_incline_cases

ROOT = Path(__file__).resolve().parents[1]
SMOOTHED = ["model.branch_width=0.01", "model.chain_width=0.02"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--out", default="output/exact_vs_smoothed")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows = []
    for deg in (22, 25, 28):
        path = ROOT / "configs" / f"fig1_{deg}deg.yaml"
        exact = solve_incline_cases(cfg.load_cases(path))
        smooth = solve_incline_cases(cfg.load_cases(path, SMOOTHED))
        for e, s in zip(exact, smooth):
            rows.append({"inclination_deg": deg, "holdup": e.holdup, "H_smoothed": s.H, "H_exact": e.H,
                         "dH": (e.H - s.H) / s.H, "U_smoothed": s.U, "U_exact": e.U, "dU": (e.U - s.U) / s.U,
                         "outcomes": f"{s.outcome}/{e.outcome}", "segments": e.stats.get("segments_text", ""),
                         "base": ("collisional" if e.segments and e.segments[0] == 0 else
                                  f"pinned (w = {e.stats['pinned_base_weight']:.4f})"
                                  if e.stats.get("pinned_base_weight") is not None else "dense")})
    print("| inclination | hold-up | H smoothed | H exact | change | U smoothed | U exact | change | base | segments |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['inclination_deg']} | {r['holdup']:g} | {r['H_smoothed']:.6f} | {r['H_exact']:.6f} | {r['dH']:+.2e} | "
              f"{r['U_smoothed']:.6f} | {r['U_exact']:.6f} | {r['dU']:+.2e} | {r['base']} | {r['segments']} |")
    for deg in (22, 25, 28):
        sel = [r for r in rows if r["inclination_deg"] == deg]
        h = max(sel, key=lambda r: abs(r["dH"]))
        u = max(sel, key=lambda r: abs(r["dU"]))
        print(f"{deg} deg: {len(sel)} cases ({sum(r['outcomes'] == 'converged/converged' for r in sel)} converged in both); "
              f"largest change in H {h['dH']:+.2e} (hold-up {h['holdup']:g}), in U {u['dU']:+.2e} (hold-up {u['holdup']:g})")
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "exact_vs_smoothed.csv", buf.getvalue())
    print(f"written {out / 'exact_vs_smoothed.csv'} in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
