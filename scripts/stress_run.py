"""Stress run over the envelope (issues 5 and 15): random cases, each converged and verified, or
beyond a located end of the branch followed from the anchor, or failed with a named outcome and
message, none running past a hard per-case limit.

Cases are drawn (seeded, reproducible) uniformly in inclination 18-35 deg, restitution
0.30-0.95, chain_constant 0.2-1.0, bumpiness pi/12-pi/2 and log-uniformly in hold-up 1-100.
They are ordered along a greedy nearest-neighbour tour of the normalised parameter space and
solved in worker processes (:class:`kinetic_bvp.studies.envelope.IsolatedRunner`):

* ``--mode paths`` (the default, issue 15): each worker solves the anchor (the paper's material
  at 22 deg, hold-up 5) and reaches every case by a path of one-parameter legs
  (:func:`kinetic_bvp.scenes.incline.paths.reach`) from the nearest solution it has reached
  (a case, or the last point before a located end); a path that ends at a located fold, junction
  or edge gives ``beyond_fold`` with its coordinates (the columns ``fold_*``); a path that fails
  without one is retried from the nearest verified solution and from the anchor;
* ``--mode neighbours`` (issue 5): a warm start from the nearest converged case within
  ``--warm-radius``, else a cold start.

Each case runs under the solver's soft limit (numerics.time_limit_s) and a hard limit after which
the worker is killed and replaced.  The results CSV is rewritten atomically after every case; a
rerun skips the cases already in it.

    python scripts/stress_run.py -o output/stress_run                 # 500 cases, 2 workers, 30 s / 60 s
    python scripts/stress_run.py -o output/stress_run --report        # counts from the CSV only
    python scripts/stress_run.py -o output/stress_run --retry hard_timeout,solver_error   # solve those again
"""
from __future__ import annotations

import argparse
import csv
import io as _io
import json
import math
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from kinetic_bvp.studies import envelope as env  # noqa: E402
from kinetic_bvp.io import files as io  # noqa: E402

COLUMNS = ("id",) + env.CASE_KEYS + ("outcome", "label", "converged", "H_over_d", "U_over_sqrt_gd", "nu_max",
                                     "nu_base", "L_max", "wall_time_s", "elapsed_s", "solver_time_s", "start",
                                     "worker", "nu_core", "dense_core_max_deg", "dense_core_possible", "checks",
                                     "fold_parameter", "fold_value", "fold_kind", "fold_change_on_halving",
                                     "reason", "message", "legs")
KNOWN = {"converged", "solver_failed", "not_verified", "continuation_failed", "no_start", "time_limit",
         "solver_error", "hard_timeout", "invalid", "beyond_fold"}


def draw_cases(n: int, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    u = rng.random((n, 5))
    out = []
    for k in range(n):
        out.append({"id": f"c{k:04d}",
                    "inclination_deg": round(18.0 + 17.0 * u[k, 0], 4),
                    "holdup": round(float(math.exp(math.log(100.0) * u[k, 1])), 4),
                    "restitution": round(0.30 + 0.65 * u[k, 2], 4),
                    "chain_constant": round(0.2 + 0.8 * u[k, 3], 4),
                    "bumpiness": round(math.pi / 12 + (math.pi / 2 - math.pi / 12) * u[k, 4], 5)})
    return out


def read_rows(path: Path) -> dict:
    if not path.exists():
        return {}
    with path.open(newline="") as fh:
        return {r["id"]: r for r in csv.DictReader(fh)}


def write_rows(path: Path, rows: dict, order: list[str]):
    buf = _io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for k in order:
        if k in rows:
            r = rows[k]
            w.writerow([_fmt(r.get(c)) for c in COLUMNS])
    io.atomic_write_text(path, buf.getvalue())


def _fmt(v):
    return env.format_cell(v, 8)


def report(rows: dict, cases: list[dict], wall: float | None = None):
    vals = list(rows.values())
    print(f"\n{len(vals)} of {len(cases)} cases done" + (f" in {wall:.0f} s this run" if wall is not None else ""))
    print("per outcome:", dict(sorted(Counter(r["outcome"] for r in vals).items(), key=lambda x: -x[1])))
    print("per label:  ", dict(sorted(Counter(r["label"] for r in vals).items(), key=lambda x: -x[1])))
    bad = [r for r in vals if r["outcome"] not in KNOWN or (r["outcome"] != "converged" and not r.get("message"))
           or (r["outcome"] == "converged" and not all(_finite(r.get(k)) for k in ("H_over_d", "U_over_sqrt_gd")))
           or (r["outcome"] == "converged" and str(r.get("converged")) != "True")
           or (r["outcome"] != "converged" and (str(r.get("converged")) == "True" or _finite(r.get("H_over_d"))))]
    print("rows breaking the contract (unknown outcome, failure without message, non-finite converged, "
          f"failure showing a depth): {len(bad)}")
    for r in bad[:10]:
        print("  ", r["id"], r["outcome"], r.get("message", "")[:120])
    t = [float(r["elapsed_s"]) for r in vals if r.get("elapsed_s")]
    if t:
        print(f"per-case wall time: median {np.median(t):.2f} s, 90% {np.percentile(t, 90):.1f} s, max {max(t):.1f} s, "
              f"sum {sum(t):.0f} s")
    print("10 slowest cases:")
    for r in sorted(vals, key=lambda r: -float(r.get("elapsed_s") or 0))[:10]:
        print(f"  {r['id']}: {float(r['inclination_deg']):.2f} deg, hold-up {float(r['holdup']):.3g}, "
              f"e {float(r['restitution']):.3f}, c {float(r['chain_constant']):.3f}, "
              f"psi {float(r['bumpiness']):.3f}: {float(r['elapsed_s']):.1f} s, {r['outcome']} ({r['label']}), "
              f"{r.get('start', '')}")
    edges = {"inclination_deg": [18, 22, 26, 28.2, 31, 35], "holdup": [1, 3, 10, 30, 100],
             "restitution": [0.30, 0.5, 0.7, 0.85, 0.95], "chain_constant": [0.2, 0.4, 0.6, 0.8, 1.0],
             "bumpiness": [math.pi / 12, 0.6, 0.9, 1.2, math.pi / 2]}
    print("converged / cases by parameter bin:")
    for k, e in edges.items():
        cells = []
        for lo, hi in zip(e[:-1], e[1:]):
            sel = [r for r in vals if lo <= float(r[k]) <= hi + 1e-12 and not float(r[k]) == hi != e[-1]]
            cells.append(f"[{lo:.3g}, {hi:.3g}]: {sum(r['outcome'] == 'converged' for r in sel)}/{len(sel)}")
        print(f"  {k:15s} " + "  ".join(cells))
    if vals and "dense_core_possible" in vals[0]:
        print("outcome against the a-priori expectation (eq. 26: can a dense core balance the slope?):")
        for flag, name in (("True", "dense core possible"), ("False", "no dense core possible")):
            sel = [r for r in vals if str(r.get("dense_core_possible")) == flag]
            print(f"  {name:24s} {len(sel):4d} cases: "
                  + ", ".join(f"{k} {v}" for k, v in sorted(Counter(r["outcome"] for r in sel).items(),
                                                           key=lambda x: -x[1])))
    ends = [r for r in vals if r["outcome"] == "beyond_fold"]
    if ends:
        print("beyond_fold by the kind of end and the parameter of the leg it ends:",
              dict(sorted(Counter((r.get("fold_kind"), r.get("fold_parameter")) for r in ends).items(),
                          key=lambda x: -x[1])))
        ch = [float(r["fold_change_on_halving"]) for r in ends
              if r.get("fold_kind") in ("junction", "fold") and _finite(r.get("fold_change_on_halving"))]
        if ch:
            print(f"folds and junctions: change of the located value when the mesh is halved: median "
                  f"{np.median(ch):.1e}, max {max(ch):.1e} ({len(ch)} of them)")
        inc = [r for r in ends if r.get("fold_parameter") == "inclination_rad"]
        print(f"ends in the last leg (the inclination at the case's own material and hold-up): {len(inc)} of "
              f"{len(ends)}")
    warm = [r for r in vals if str(r.get("start", "")).startswith("warm")]
    if warm:
        print(f"warm-started: {len(warm)} ({sum(r['outcome'] == 'converged' for r in warm)} converged); cold: "
              f"{len(vals) - len(warm)} ({sum(r['outcome'] == 'converged' for r in vals if r not in warm)} converged)")


def _finite(v):
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--outdir", default="output/stress_run")
    ap.add_argument("-n", "--cases", type=int, default=500)
    ap.add_argument("--seed", type=int, default=20265)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--soft", type=float, default=30.0, help="numerics.time_limit_s (s)")
    ap.add_argument("--hard", type=float, default=60.0, help="hard per-case limit: the worker is killed (s)")
    ap.add_argument("--warm-radius", type=float, default=0.35,
                    help="warm start from the nearest converged case within this normalised distance (0: cold)")
    ap.add_argument("--mode", default="paths", choices=["paths", "neighbours"],
                    help="paths: each case by a path of one-parameter legs from the nearest solution reached from "
                         "the anchor, ending at the case or at a located fold (issue 15); neighbours: warm start "
                         "from the nearest converged case within --warm-radius, else a cold start (issue 5)")
    ap.add_argument("--method", default="auto", choices=["auto", "newton", "ipopt"])
    ap.add_argument("--limit", type=int, default=None, help="solve at most this many new cases in this run")
    ap.add_argument("--retry", default="", metavar="OUTCOMES",
                    help="comma-separated outcomes to solve again on resume (e.g. hard_timeout,solver_error)")
    ap.add_argument("--report", action="store_true", help="only print the counts of the CSV")
    a = ap.parse_args(argv)
    out = Path(a.outdir)
    out.mkdir(parents=True, exist_ok=True)
    spec = {"cases": a.cases, "seed": a.seed, "soft_s": a.soft, "hard_s": a.hard, "warm_radius": a.warm_radius,
            "method": a.method, "mode": a.mode, "ranges": {"inclination_deg": [18, 35], "holdup": [1, 100], "restitution": [0.30, 0.95],
                                           "chain_constant": [0.2, 1.0], "bumpiness": ["pi/12", "pi/2"]}}
    spec_path, csv_path = out / "stress_spec.json", out / "stress_results.csv"
    if a.report:                       # read only: the cases of the stored spec, nothing written
        if not spec_path.exists():
            sys.exit(f"{spec_path} not found: nothing to report")
        spec = json.loads(spec_path.read_text())
        cases = env.order_cases(draw_cases(int(spec["cases"]), int(spec["seed"])))
        report(read_rows(csv_path), cases)
        return
    if spec_path.exists() and csv_path.exists():
        old = json.loads(spec_path.read_text())
        if old != spec:
            sys.exit(f"{out} holds a run with another spec ({old}); use another -o or delete it")
    io.atomic_write_json(spec_path, spec)
    cases = env.order_cases(draw_cases(a.cases, a.seed))
    order = [c["id"] for c in cases]
    rows = read_rows(csv_path)
    retry = {x.strip() for x in a.retry.split(",") if x.strip()}
    todo = [c for c in cases if c["id"] not in rows or rows[c["id"]].get("outcome") in retry]
    if a.limit is not None:
        todo = todo[:a.limit]
    print(f"{len(cases)} cases, {len(rows)} done in an earlier run, {len(todo)} to solve "
          f"({a.workers} workers, soft {a.soft:g} s, hard {a.hard:g} s)", flush=True)
    t0 = time.perf_counter()
    n = [0]

    def on_result(row):
        rows[row["id"]] = row
        write_rows(csv_path, rows, order)
        n[0] += 1
        el = time.perf_counter() - t0
        print(f"[{n[0]}/{len(todo)}] {row['id']} {row['inclination_deg']:.2f} deg h {row['holdup']:.3g} "
              f"e {row['restitution']:.2f} c {row['chain_constant']:.2f} psi {row['bumpiness']:.2f}: "
              f"{row['outcome']} ({row['label']}) {row.get('elapsed_s', 0):.1f} s | {el:.0f} s elapsed, "
              f"ETA {el / n[0] * (len(todo) - n[0]):.0f} s", flush=True)

    runner = env.IsolatedRunner(workers=a.workers, soft_s=a.soft, hard_s=a.hard, numerics={"method": a.method},
                                warm_radius=a.warm_radius, by_paths=a.mode == "paths")
    runner.run(todo, on_result)
    report(read_rows(csv_path), cases, time.perf_counter() - t0)


if __name__ == "__main__":
    main()
