"""Existence map of steady incline flows in the (inclination, hold-up) plane (issue 5, item 1).

For the paper's material (e = 0.60, c = 0.50, psi = pi/3) by default: a grid of inclinations
18..35 deg and log-spaced hold-ups 1..100, walked by continuation from the dense 22-deg flow
(:func:`kinetic_bvp.studies.envelope.existence_map`), other steady solutions found by shooting at thin
hold-ups and followed over the grid.  Writes ``OUT/existence_map.csv`` (resumable: a rerun
skips the points done), ``OUT/existence_map.png`` and, with ``--docs``, a small copy at
``docs/img/existence_map.png``.

    python scripts/existence_map.py -o output/existence_map --docs
    python scripts/existence_map.py -o output/existence_map --plot-only --docs    # figure from the CSV
    python scripts/existence_map.py -o output/existence_map --plot-only --fold-curves output/folds/fold_curves.csv

The map uses the solver's Newton-only path by default (``--method newton``): the IPOPT fallback
on small continuation steps costs 5-7 s per attempt at a fold (about 36 s per failed point)
without moving where continuation stops; ``--method auto`` uses the shipped default.
"""
from __future__ import annotations

import argparse
import math
import time
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from kinetic_bvp.studies import envelope as env  # noqa: E402
from kinetic_bvp.io import files as io  # noqa: E402

STYLE = {  # label -> (colour, marker, legend text)
    "dense": ("#1a9641", "o", "dense core"),
    "near_jamming": ("#2b83ba", "o", "near jamming (max nu > 0.599)"),
    "chain_reaches_depth": ("#7b3294", "o", "chain length >= depth"),
    "collisional_base": ("#fdae61", "o", "dense core, collisional base"),
    "dilute": ("#e6c700", "o", "dilute (mostly nu < 0.49)"),
    "fold": ("#d7191c", "X", "dense branch ended (fold)"),
    "no_start": ("#222222", "x", "no start (cold)"),
    "time_limit": ("#888888", "s", "time limit"),
    "not_verified": ("#ff00ff", "D", "not verified"),
    "solver_failed": ("#ff00ff", "v", "solver failed"),
    "continuation_failed": ("#d7191c", "P", "continuation failed"),
    "solver_error": ("#ff00ff", "*", "solver error"),
}


def _material(csv_path: Path) -> dict:
    """The map's material, from the walk's state file beside the CSV (the paper's if absent)."""
    import json
    st = csv_path.parent / f"{csv_path.stem}_state.json"
    try:
        return dict(json.loads(st.read_text())["material"])
    except (OSError, ValueError, KeyError):
        return dict(restitution=0.60, chain_constant=0.50, bumpiness=math.pi / 3)


def _fold_curves(path: Path | None) -> dict:
    """{curve name: array of (hold-up, fold inclination, is the branch's end)} of ``scripts/folds.py
    --curves`` in (inclination, hold-up), or {}: the junction curve is the dense branch's end from
    hold-up 2.31 up, the smooth-fold curve while its base is dense (docs/envelope.md)."""
    if path is None or not Path(path).exists():
        return {}
    import csv
    out = {}
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            if r["parameter"] != "holdup" or not r["fold_inclination_deg"]:
                continue
            v = float(r["value"])
            end = v >= 2.31 if r["curve"].endswith("junction") else "< 0.49" not in r["note"]
            out.setdefault(r["curve"], []).append((v, float(r["fold_inclination_deg"]), end))
    return {k: np.array(sorted(v)) for k, v in out.items()}


def plot(csv_path: Path, png: Path, docs_png: Path | None = None, fold_curve: Path | None = None):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = env.read_map_csv(csv_path)
    fig, ax = plt.subplots(figsize=(8.4, 5.2), dpi=110)
    seen = set()
    for r in rows:
        b, lab = int(r["branch"]), r["label"]
        x, y = float(r["inclination_deg"]), float(r["holdup"])
        col, mk, text = STYLE.get(lab, ("#ff00ff", "?", lab))
        if b == 0:
            kw = dict(s=70 if mk in "oX" else 45, zorder=3)
        else:            # other steady solutions at the same point: small markers to the right
            x += 0.22 + 0.18 * (b - 1)
            kw = dict(s=22, zorder=4, edgecolors="k", linewidths=0.4)
        lbl = text if (lab, b > 0) not in seen else None
        if b > 0 and lbl:
            lbl = f"{text} [other solution]"
        seen.add((lab, b > 0))
        ax.scatter([x], [y], c=col, marker=mk, label=lbl, **kw)
    folds = sorted((float(r["fold_inclination_deg"]), float(r["fold_holdup"])) for r in rows
                   if r["label"] == "fold" and r.get("fold_inclination_deg"))
    if folds:
        f = np.array(folds)
        ax.scatter(f[:, 0], f[:, 1], marker="|", c="#d7191c", s=60, zorder=5,
                   label="where continuation stopped (fold estimate)")
    drawn = False
    for name, c in _fold_curves(fold_curve).items():
        end = c[:, 2] > 0
        ax.plot(c[:, 1], c[:, 0], ":", color="#d7191c", lw=1.1, zorder=6,
                label=None if drawn else "located fold curves where they are not the branch's end")
        ax.plot(c[end, 1], c[end, 0], "-", color="#d7191c", lw=1.8, zorder=7,
                label=None if drawn else "the dense branch's fold, located (scripts/folds.py)")
        drawn = True
    mat = _material(csv_path)
    bound = env.dense_core_max_inclination_deg(mat["restitution"], mat["chain_constant"])
    if rows and bound <= max(float(r["inclination_deg"]) for r in rows) + 1.0:
        ax.axvline(bound, color="#555555", ls="--", lw=1.0, zorder=1,
                   label=f"eq. (26): no dense core above {bound:.1f} deg")
    ax.set_yscale("log")
    ax.set_xlabel("inclination (deg)")
    ax.set_ylabel("hold-up (particle diameters)")
    ax.set_title(f"Steady solutions, e = {mat['restitution']:.2f}, c = {mat['chain_constant']:.2f}, "
                 f"psi = {mat['bumpiness']:.3f} (large: reached from 22 deg; small: other solutions)", fontsize=8.5)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.tight_layout()
    io.atomic_savefig(fig, png)
    if docs_png is not None:
        fig.set_dpi(80)
        io.atomic_savefig(fig, docs_png, dpi=80)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--outdir", default="output/existence_map")
    ap.add_argument("--inclination", nargs=3, type=float, default=[18, 35, 18], metavar=("MIN", "MAX", "N"))
    ap.add_argument("--holdup", nargs=3, type=float, default=[1, 100, 12], metavar=("MIN", "MAX", "N"))
    ap.add_argument("--restitution", type=float, default=0.60)
    ap.add_argument("--chain-constant", type=float, default=0.50)
    ap.add_argument("--bumpiness", type=float, default=math.pi / 3)
    ap.add_argument("--method", default="newton", choices=["newton", "auto", "ipopt"])
    ap.add_argument("--time-limit", type=float, default=30.0, help="numerics.time_limit_s per solve")
    ap.add_argument("--no-other-branches", action="store_true")
    ap.add_argument("--shoot-max-holdup", type=float, default=6.0)
    ap.add_argument("--fresh", action="store_true", help="ignore an earlier CSV (no resume)")
    ap.add_argument("--plot-only", action="store_true")
    ap.add_argument("--docs", action="store_true", help="also write docs/img/existence_map.png")
    ap.add_argument("--fold-curves", type=Path, default=None,
                    help="fold_curves.csv of scripts/folds.py --curves: drawn on the map")
    ap.add_argument("-q", "--quiet", action="store_true")
    a = ap.parse_args(argv)
    out = Path(a.outdir)
    csv_path = out / "existence_map.csv"
    t0 = time.perf_counter()
    if not a.plot_only:
        from kinetic_bvp.scenes.incline.solver import InclineSolver, Numerics
        incl = np.linspace(a.inclination[0], a.inclination[1], int(a.inclination[2]))
        hold = np.geomspace(a.holdup[0], a.holdup[1], int(a.holdup[2]))
        hold = [float(f"{h:.4g}") for h in hold]
        solver = InclineSolver(numerics=Numerics(time_limit_s=a.time_limit, method=a.method))
        res = env.existence_map([float(f"{x:.4g}") for x in incl], hold, a.restitution, a.chain_constant,
                                a.bumpiness, solver=solver, csv_path=csv_path,
                                other_branches=not a.no_other_branches, shoot_max_holdup=a.shoot_max_holdup,
                                resume=not a.fresh, echo=None if a.quiet else print)
        print(f"map: {res.solved} solves this run, {res.skipped} rows from an earlier run, "
              f"{time.perf_counter() - t0:.0f} s")
    rows = env.read_map_csv(csv_path)
    main_rows = [r for r in rows if r["branch"] == "0"]
    print("reached from the dense 22-deg flow (branch 0):", dict(Counter(r["label"] for r in main_rows)))
    others = [r for r in rows if r["branch"] != "0"]
    print(f"other steady solutions: {len(others)} at {len({(r['inclination_deg'], r['holdup']) for r in others})} "
          "points:", dict(Counter(r["label"] for r in others)))
    plot(csv_path, out / "existence_map.png", ROOT / "docs" / "img" / "existence_map.png" if a.docs else None,
         a.fold_curves)
    print(f"wrote {csv_path} and {out / 'existence_map.png'}" + (" and docs/img/existence_map.png" if a.docs else "")
          + f"; total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
