"""The folds of the paper's dense branch, located exactly (issue 15): in the hold-up at 28 deg and in
the inclination at hold-up 10, for the paper's material (e = 0.60, c = 0.50, psi = pi/3), exact
interfaces in the consistent reading (the default).

    python scripts/folds.py                 # about 30 s; prints the table of docs/envelope.md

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

import math
import time

from kinetic_bvp import solve_case
from kinetic_bvp.bvp import arclength as al
from kinetic_bvp.bvp.mesh import halved
from kinetic_bvp.physics import model as mdl
from kinetic_bvp.scenes.incline.problem import theta_vector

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


def main():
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
    print("| fold | located at | H/d there | change on the halved mesh | Newton steps | check |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]:.6f} | {r[3]:.1e} | {r[4]} | {r[5]} |")
    print(f"({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
