"""The folds of the paper's dense branch, located exactly (issue 15): in the hold-up at 28 deg and in
the inclination at hold-up 10, for the paper's material (e = 0.60, c = 0.50, psi = pi/3), exact
interfaces in the consistent reading (the default).

    python scripts/folds.py                 # about 35 s; prints the table of docs/envelope.md
    python scripts/folds.py --curves -o output/folds   # and the fold curves (CSV, 65 s; docs/envelope.md)

On this branch the fold is not a smooth turning point of one collocation system: the dense flow's
base loosens to the 0.49 switch and pins there (its dense weight w falls from 1 to 0), and the
flow with a collisional base layer (solution A of docs/model.md) thins that layer to nothing; the
two families meet where w = 0 and the layer is empty, and both lie on the same side of it.  The
fold is therefore the junction, located by :func:`kinetic_bvp.bvp.arclength.locate_where` (Newton
on the pinned problem with w = 0 imposed and the parameter free), from the pinned solution reached
by :meth:`InclineSolver.continue_exact`.  Its discretisation error is measured by locating it again
on the mesh with every interval halved; that both families end there is checked by continuing A
(a cold solve at defect_tol 1e-6 lands on it) towards the junction and one step past it.
"""
from __future__ import annotations

import argparse
import csv
import io as io_text
import math
import time
from pathlib import Path

from kinetic_bvp import solve_case
from kinetic_bvp.bvp import arclength as al
from kinetic_bvp.bvp.mesh import halved
from kinetic_bvp.physics import model as mdl
from kinetic_bvp.scenes.incline.folds import junction_curve
from kinetic_bvp.scenes.incline.problem import theta_vector
from kinetic_bvp.io import files as io

CASE = "configs/fig1_28deg.yaml"
MATERIAL = (0.6, 0.5, math.pi / 3)


def junction(sol, k: int):
    """(lambda*, the junction's H, |change| on the halved mesh, Newton steps) from a pinned solution."""
    sk = sol.stats["stacked"]
    assert sk.pinned, "the solution must have its base pinned at the switch"
    ws = sol.solver.interfaces.workspace(sk.labels, sk.pinned)
    m = len(sk.labels)
    a = al.locate_where(ws, sk.fun, sk.p, sol.theta, k, m, 0.0)
    f2, p2, st = ws.solve_on_mesh(sol.theta, halved(sk.fun.mesh), sk.fun, sk.p, "newton")
    b = al.locate_where(ws, f2, p2, sol.theta, k, m, 0.0)
    assert a.converged and b.converged, (a.message, b.message)
    return a.lam, float(a.p[0]), abs(b.lam - a.lam), a.iterations, sk.labels


def thin_fold(V: float = 1.52):
    """The smooth fold of the thin flow at hold-up V: the dense branch continued in the exact model
    to just below it (segments dense with L = d, collisional), then locate_fold."""
    from kinetic_bvp.scenes.incline.exact import volume_fraction
    s0 = solve_case("configs/fig1_25deg.yaml", inclination_deg=25.0, holdup=V)
    cur, gone = s0, None
    for inc in (26.9, 26.92, 26.93):
        nxt, _ = s0.solver.continue_exact(cur, theta_vector(inc, V, *MATERIAL))
        if 2 in cur.segments and 2 not in nxt.segments:
            gone = inc
        cur = nxt
    sk = cur.stats["stacked"]
    ws = s0.solver.interfaces.workspace(sk.labels, sk.pinned)
    f = al.locate_fold(ws, sk.fun, sk.p, cur.theta, mdl.P.inclination_rad)
    f2, p2, _ = ws.solve_on_mesh(cur.theta, halved(sk.fun.mesh), sk.fun, sk.p, "newton")
    g = al.locate_fold(ws, f2, p2, cur.theta, mdl.P.inclination_rad)
    assert f.converged and g.converged, (f.message, g.message)
    # where the four-segment problem turned back (its chain layer of zero thickness)
    four, _ = s0.solver.continue_exact(s0, theta_vector(26.9, V, *MATERIAL))
    sk4 = four.stats["stacked"]
    f4 = al.locate_fold(s0.solver.interfaces.workspace(sk4.labels, sk4.pinned), sk4.fun, sk4.p, four.theta,
                        mdl.P.inclination_rad)
    nu0 = float(volume_fraction(f.fun.node_values()[:6, :1], s0.solver.options, s0.solver.numerics.transformed)[0])
    th = cur.theta.copy()
    th[mdl.P.inclination_rad] = f.lam
    return {"fold": f, "halved": g, "labels": sk.labels, "nu0": nu0, "ws": ws, "theta": th,
            "chain_gone_deg": math.degrees(f4.lam), "gone_between": gone, "solver": s0.solver}


#: the second parameter of each fold curve (from the junction at hold-up 10): its name, its index in
#: theta, the values up and down from the paper's, and how a value is printed
CURVES = {
    "holdup": (mdl.P.holdup, [12.33, 15.0, 18.74, 23.0, 28.48, 35.0, 43.29, 53.0, 65.79, 80.0, 100.0],
               [8.111, 6.5, 5.337, 4.3, 3.511, 3.0, 2.31, 1.9, 1.52, 1.25, 1.0]),
    "restitution": (mdl.P.restitution, [0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95], [0.55, 0.5, 0.45, 0.4, 0.35, 0.3]),
    "chain_constant": (mdl.P.chain_constant, [0.6, 0.7, 0.8, 0.9, 1.0], [0.45, 0.4, 0.35, 0.3, 0.25, 0.2]),
}


def curves(b18, out: Path):
    """The fold curves from the junction at hold-up 10 in (inclination, X) for X in CURVES, and the
    smooth fold of thin flows in (inclination, hold-up) from hold-up 1.52: CSV rows.  A point of the
    junction curve is the branch's end for hold-ups >= 2.31 (checked there, docs/envelope.md); a
    point of the smooth-fold curve while its base is dense (nu(0) >= 0.49)."""
    from kinetic_bvp.scenes.incline.exact import volume_fraction
    sk = b18.stats["stacked"]
    rows = []
    thin = thin_fold()
    for values in ([1.7, 1.9, 2.1, 2.2, 2.31], [1.4, 1.25, 1.1, 1.0]):
        pts = al.fold_curve(thin["ws"], thin["fold"], thin["theta"], mdl.P.inclination_rad, mdl.P.holdup, values)
        for a, f in (pts if values[0] > 1.52 else pts[1:]):
            nu0 = float(volume_fraction(f.fun.node_values()[:6, :1], thin["solver"].options,
                                        thin["solver"].numerics.transformed)[0])
            rows.append({"curve": "inclination-holdup-smooth", "parameter": "holdup", "value": a,
                         "fold_inclination_deg": math.degrees(f.lam), "H_over_d": float(f.p[0]),
                         "segments": " ".join(map(str, thin["labels"])),
                         "note": f"nu(0) = {nu0:.4f}" + ("" if nu0 >= 0.49 else " < 0.49: not a flow with a dense base")})
    for name, (k, up, down) in CURVES.items():
        t = time.perf_counter()
        for values in (up, down):
            pts = junction_curve(b18.solver, sk.labels, sk.fun, sk.p, b18.theta, mdl.P.inclination_rad, k, values)
            for q in (pts if values is up else pts[1:]):
                rows.append({"curve": f"inclination-{name}-junction", "parameter": name, "value": q["value"],
                             "fold_inclination_deg": None if q["located"] is None else math.degrees(q["located"]),
                             "H_over_d": q.get("H"), "segments": " ".join(map(str, q.get("segments", []))),
                             "note": q.get("message", "")})
        print(f"fold curve in (inclination, {name}): {time.perf_counter() - t:.1f} s")
    keys = ["curve", "parameter", "value", "fold_inclination_deg", "H_over_d", "segments", "note"]
    rows = [{k: r.get(k) for k in keys} for r in rows]
    rows.sort(key=lambda r: (r["curve"], r["value"]))
    out.mkdir(parents=True, exist_ok=True)
    buf = io_text.StringIO()
    w = csv.DictWriter(buf, keys)
    w.writeheader()
    w.writerows(rows)
    io.atomic_write_text(out / "fold_curves.csv", buf.getvalue())
    print("| curve | value | fold inclination (deg) | H/d there | segments | note |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        f = r["fold_inclination_deg"]
        print(f"| {r['curve']} | {r['value']:g} | {'-' if f is None else f'{f:.6f}'} | "
              f"{'-' if r['H_over_d'] is None else format(r['H_over_d'], '.4f')} | {r['segments']} | {r['note']} |")
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--curves", action="store_true", help="also the fold curves (inclination, X), X in "
                    + ", ".join(CURVES))
    ap.add_argument("-o", "--out", type=Path, default=Path("output/folds"))
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows = []
    # 1. in the inclination at hold-up 10: B from 28 deg to 28.18 (its base pinned from 28.035 on)
    b = solve_case(CASE, inclination_deg=28.0, holdup=10.0)
    s = b.solver
    b18, _ = s.continue_exact(b, theta_vector(28.18, 10.0, *MATERIAL))
    lam, H, dl, it, labels = junction(b18, mdl.P.inclination_rad)
    deg = math.degrees(lam)
    a = solve_case(CASE, inclination_deg=28.0, holdup=10.0, **{"numerics.defect_tol": 1e-6})
    near, _ = a.solver.continue_exact(a, theta_vector(deg - 1e-4, 10.0, *MATERIAL))
    past, _ = a.solver.continue_exact(near, theta_vector(deg + 1e-3, 10.0, *MATERIAL))
    rows.append(("inclination at hold-up 10", f"{deg:.10f} deg", H, math.degrees(dl), it,
                 f"A's base layer {near.ends[1] * near.H:.2e} d at {deg - 1e-4:.6f} deg; "
                 f"continuation past the fold: {'none' if past is None else past.segments}"))
    # 2. in the hold-up at 28 deg: B from hold-up 10 down to 3.2 (pinned from about 6.1)
    cur = b
    for v in (4.0, 3.6, 3.4, 3.3, 3.2):   # the chain segment vanishes near 3.25: the junction has (1, 0)
        cur, _ = s.continue_exact(cur, theta_vector(28.0, v, *MATERIAL))
    lam, H, dl, it, labels = junction(cur, mdl.P.holdup)
    rows.append(("hold-up at 28 deg", f"{lam:.10f}", H, dl, it, f"segments at the junction: {list(labels)}"))
    # 3. a thin flow, hold-up 1.52: the dense branch keeps a dense base (nu(0) = 0.52); its chain
    # layer vanishes at 26.9068 deg (the two crossings of the chain switch merge: a change of
    # segments, where the four-segment problem turns back, not a fold of the flow) and it goes on
    # with L = d everywhere to a smooth fold, located by the minimally augmented Newton
    thin = thin_fold()
    f, g = thin["fold"], thin["halved"]
    rows.append(("inclination at hold-up 1.52 (thin)", f"{math.degrees(f.lam):.10f} deg", float(f.p[0]),
                 math.degrees(abs(g.lam - f.lam)), f.iterations,
                 f"smooth fold of segments {list(thin['labels'])}, nu(0) = {thin['nu0']:.4f}; the chain layer "
                 f"vanished at {thin['chain_gone_deg']:.4f} deg on the way"))
    print("| fold | located at | H/d there | change on the halved mesh | Newton steps | check |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]:.6f} | {r[3]:.1e} | {r[4]} | {r[5]} |")
    if args.curves:
        curves(b18, args.out)
    print(f"({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
