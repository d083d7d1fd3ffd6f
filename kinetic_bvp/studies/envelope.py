"""The envelope of steady incline flows: physical diagnosis of solutions and failures, the
existence map in the (inclination, hold-up) plane, other branches by shooting, and runs of
many cases in worker processes with a hard per-case time limit.

* The labels of its points come from the incline scene's diagnosis,
  :func:`~kinetic_bvp.scenes.incline.diagnosis.classify` and
  :func:`~kinetic_bvp.scenes.incline.diagnosis.expectation` (imported here by those names).
* :func:`shooting_roots` / :func:`solve_from_shot`: every solution of a thin flow by
  shooting from the free surface on a grid of the top volume fraction that reaches down to
  1e-6 (the dilute branches have nu_top ~ 1e-3 .. 1e-4), each refined and verified by the
  collocation solver.
* :func:`existence_map` walks a grid of (inclination, hold-up) by continuation from the
  dense 22-deg flow (flood fill over the 4 neighbours, warm starts without cold fallback,
  cold starts where no neighbour converged), then looks for other steady solutions by
  shooting at thin hold-ups and follows them over the grid; rows are written to a CSV
  atomically after every point, solutions to ``.npz`` files, and a rerun resumes.
* :class:`IsolatedRunner` solves a list of cases in worker processes (spawned), each case
  under the solver's soft limit (``numerics.time_limit_s``) and a hard wall-clock limit
  after which the worker is killed and replaced; each worker warm-starts a case from the
  nearest converged case it has solved (``cold_fallback=True``).

See ``docs/envelope.md`` for the map of the paper's material and what limits existence at
each edge.
"""
from __future__ import annotations

import concurrent.futures as cf
import csv
import io as _io
import json
import math
import os
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import planner
from ..execution.pool import WorkerLost, WorkerPool, WorkerStartupError, spawn_context
from ..scenes.incline import starts as gs
from ..scenes.incline.diagnosis import (CONVERGED_LABELS, FAILURE_LABELS, Diagnosis, classify, expectation,  # noqa: F401
                                        dense_core_max_inclination_deg, fold_estimate,
                                        homogeneous_max_inclination_deg, profile_metrics)
from ..scenes.incline import problem as inc
from ..io import files as io
from ..physics import model as mdl
from ..status import Status

MATERIAL_KEYS = ("restitution", "chain_constant", "bumpiness")
CASE_KEYS = ("inclination_deg", "holdup") + MATERIAL_KEYS


# ---------------------------------------------------------------------------
def shooting_roots(theta, options: mdl.ModelOptions, n_steps: int | None = None, n_log: int = 120,
                   n_lin: int = 600, nu_top_min: float = 1e-6) -> list[float]:
    """Every top volume fraction whose downward trajectory meets the base conditions.

    The base energy residual of :func:`guess.shoot_from_top` is scanned on a grid that is
    logarithmic from ``nu_top_min`` to 0.005 (the dilute branches) and linear above; each
    sign change between live trajectories is refined by bisection on sub-grids.  Only
    reliable for thin flows (hold-up up to ~6): the dense root's bracket shrinks roughly
    exponentially with the hold-up (the dense core is a saddle).
    """
    hold = float(mdl.unpack_parameters(theta)["holdup"])
    n_steps = n_steps or int(200 * hold) + 400
    grid = np.unique(np.concatenate([np.geomspace(nu_top_min, 0.005, n_log),
                                     np.linspace(0.005, options.nu_singular - 0.005, n_lin)]))
    r, _, _, _ = gs.shoot_from_top(grid, theta, options, n_steps)
    ok, sg = np.isfinite(r), np.sign(r)
    roots = []
    for i in np.where(ok[:-1] & ok[1:] & (sg[:-1] != sg[1:]))[0]:
        roots.append(gs.refine_bracket(theta, options, grid[i], grid[i + 1], n_steps, rounds=4))
    return roots


def solve_from_shot(solver, theta, nu_top: float, n_steps: int | None = None):
    """A verified solution from the shot trajectory with top volume fraction ``nu_top``, or None.

    The trajectory is interpolated onto the solver's initial graded mesh, solved by
    collocation (:meth:`InclineSolver.solve_on_mesh`), then handed to
    :meth:`InclineSolver.solve` as a warm start at the same parameters (refinement and
    verification).  Returns the :class:`Solution` (converged or not) or None if the shot or
    the first collocation solve failed.
    """
    from ..scenes.incline.solution import Solution
    theta = np.asarray(theta, float)
    hold = float(mdl.unpack_parameters(theta)["holdup"])
    n_steps = n_steps or int(200 * hold) + 400
    fun, H2, st = solver.solve_from_profile(
        theta, lambda tn: gs.shot_profile(theta, solver.options, nu_top, tn, n_steps), method="auto")
    if fun is None or not st["success"]:
        return None
    anchor = Solution.from_mesh(theta, fun, H2, solver, {"status": "anchor"})
    return solver.solve(theta, warm=anchor, cold_fallback=False)


# ---------------------------------------------------------------------------
# Saving solutions (resume of the map)
# ---------------------------------------------------------------------------
def save_solution(path, sol):
    """The warm-start content of a converged solution (theta, mesh function, H) as .npz (atomic)."""
    buf = _io.BytesIO()
    f = sol.fun
    np.savez(buf, theta=np.asarray(sol.theta, float), mesh=f.mesh, tau=f.tau, Z=f.Z, x_end=f.x_end,
             H=np.array([sol.H]))
    io.atomic_write_bytes(path, buf.getvalue())


def load_solution(path, solver):
    """A :class:`Solution` usable as a warm start, from :func:`save_solution`'s file (or None)."""
    from ..bvp.mesh import MeshFunction
    from ..scenes.incline.solution import Solution
    import zipfile
    try:
        with np.load(path) as d:
            fun = MeshFunction(d["mesh"], d["tau"], d["Z"], d["x_end"])
            theta, H = np.array(d["theta"]), float(d["H"][0])
        s = Solution.from_mesh(theta, fun, H, solver, {"status": "loaded"})
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None
    s.converged, s.outcome = True, Status.CONVERGED
    return s


# ---------------------------------------------------------------------------
# The existence map
# ---------------------------------------------------------------------------
MAP_COLUMNS = ("inclination_deg", "holdup", "branch", "outcome", "label", "flags", "H_over_d",
               "U_over_sqrt_gd", "nu_max", "nu_base", "nu_top", "T_base", "L_max", "dense_fraction",
               "expansion", "fold_inclination_deg", "fold_holdup", "wall_time_s", "via", "tried", "reason",
               "message")


def format_cell(v, digits: int = 10) -> str:
    """A CSV cell: floats to ``digits`` significant digits, NaN/inf and None as empty."""
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.{digits}g}"
    return "" if v is None else str(v)



def _key(incl, hold):
    return f"{incl:g}@{hold:g}"


@dataclass
class MapResult:
    rows: dict                      # (i, j, branch) -> row dict
    incl_grid: list
    holdup_grid: list
    wall_time_s: float = 0.0
    solved: int = 0
    skipped: int = 0

    def main(self, i, j):
        return self.rows.get((i, j, 0))

    def others(self, i, j):
        return [r for (a, b, k), r in sorted(self.rows.items()) if a == i and b == j and k > 0]


def read_map_csv(path) -> list[dict]:
    p = Path(path)
    if not p.exists():
        return []
    with p.open(newline="") as fh:
        return list(csv.DictReader(fh))


def existence_map(incl_grid, holdup_grid, restitution: float = 0.60, chain_constant: float = 0.50,
                  bumpiness: float = math.pi / 3, solver=None, numerics=None, csv_path=None,
                  seed=(22.0, 5.0), other_branches: bool = True, shoot_max_holdup: float = 6.0,
                  max_branches: int = 3, resume: bool = True, echo=None) -> MapResult:
    """Walk the (inclination, hold-up) grid by continuation; see the module docstring.

    Phase 1 (branch 0): a cold start at the grid point nearest ``seed``, then a flood fill:
    every point with a converged 4-neighbour is solved by continuation from it
    (``solver.solve(theta, warm=neighbour, cold_fallback=False)``, neighbours along the
    inclination first), each (point, neighbour) pair tried once, until nothing changes;
    points no converged neighbour reaches get a cold start, and any success there restarts
    the flood.  Phase 2 (``other_branches``): at hold-ups up to ``shoot_max_holdup`` every
    shooting root (:func:`shooting_roots`) is solved, and kept as branch 1, 2, ... if its
    depth differs from every solution already at the point (relative 1e-3); these are then
    followed over the grid by continuation from neighbours on the same branch number.

    ``csv_path``: rows (``MAP_COLUMNS``) are written atomically after every point, the
    converged solutions to ``<stem>_solutions/*.npz`` and the walk's state to
    ``<stem>_state.json``; with ``resume`` a rerun skips what is done.
    Returns a :class:`MapResult`.
    """
    from ..scenes.incline.solver import InclineSolver, Numerics
    t_start = time.perf_counter()
    echo = echo or (lambda s: None)
    solver = solver or InclineSolver(numerics=numerics or Numerics(time_limit_s=30.0))
    incl_grid = [float(x) for x in incl_grid]
    holdup_grid = [float(x) for x in holdup_grid]
    ni, nj = len(incl_grid), len(holdup_grid)
    mat = dict(restitution=restitution, chain_constant=chain_constant, bumpiness=bumpiness)

    def theta(i, j):
        return inc.theta_vector(incl_grid[i], holdup_grid[j], restitution, chain_constant, bumpiness)

    rows: dict = {}
    sols: dict = {}
    tried: dict = {}              # (i, j, branch) -> set of source keys tried
    state = {"cold_done": [], "shot_done": [], "material": mat}
    res = MapResult(rows, incl_grid, holdup_grid)
    csv_path = Path(csv_path) if csv_path is not None else None
    sol_dir = state_path = None
    if csv_path is not None:
        sol_dir = csv_path.parent / f"{csv_path.stem}_solutions"
        state_path = csv_path.parent / f"{csv_path.stem}_state.json"
        if resume:
            index = {(_key(a, b)): (ii, jj) for ii, a in enumerate(incl_grid) for jj, b in enumerate(holdup_grid)}
            old_rows = read_map_csv(csv_path)
            try:
                old_mat = json.loads(state_path.read_text()).get("material") if old_rows else mat
            except (OSError, ValueError):
                old_mat = None
            off = [r for r in old_rows if _key(float(r["inclination_deg"]), float(r["holdup"])) not in index]
            if old_rows and (old_mat != mat or off):
                why = (f"material {old_mat} (this run: {mat})" if old_mat != mat else
                       f"{len(off)} points off this grid (e.g. {off[0]['inclination_deg']} deg, hold-up "
                       f"{off[0]['holdup']})")
                if old_mat is None:         # an interrupted write, or a deleted state file
                    why = f"no readable {state_path.name} beside it, so its material is unknown"
                raise ValueError(f"{csv_path} holds a map with {why}; resuming would mix or drop its rows. "
                                 "Write to another folder, or pass resume=False (--fresh) to start over.")
            for r in old_rows:
                k = index.get(_key(float(r["inclination_deg"]), float(r["holdup"])))
                if k is None:
                    continue
                b = int(r["branch"])
                rows[(k[0], k[1], b)] = r
                if r["outcome"] == Status.CONVERGED:
                    s = load_solution(sol_dir / f"{k[0]}_{k[1]}_{b}.npz", solver)
                    if s is not None:
                        sols[(k[0], k[1], b)] = s
            try:
                st = json.loads(state_path.read_text())
                if st.get("material") == mat:
                    state.update(st)
                    for kk, v in st.get("tried", {}).items():
                        a, c, b = (int(x) for x in kk.split("_"))
                        tried[(a, c, b)] = set(v)
            except (OSError, ValueError):
                pass
            res.skipped = len(rows)
            if rows:
                echo(f"resumed: {len(rows)} rows from {csv_path}")

    def write():
        if csv_path is None:
            return
        buf = _io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(MAP_COLUMNS)
        for k in sorted(rows):
            r = rows[k]
            w.writerow([format_cell(r.get(c)) for c in MAP_COLUMNS])
        io.atomic_write_text(csv_path, buf.getvalue())
        state["tried"] = {f"{a}_{c}_{b}": sorted(v) for (a, c, b), v in tried.items()}
        io.atomic_write_json(state_path, state)

    def record(i, j, b, sol, via, neighbour=None):
        d = classify(sol, neighbour)
        m = d.metrics
        row = {"inclination_deg": incl_grid[i], "holdup": holdup_grid[j], "branch": b,
               "outcome": d.outcome, "label": d.label, "flags": "|".join(d.flags),
               "H_over_d": m["H"], "U_over_sqrt_gd": m["U"], "nu_max": m["nu_max"], "nu_base": m["nu_base"],
               "nu_top": m["nu_top"], "T_base": m["T_base"], "L_max": m["L_max"],
               "dense_fraction": m["dense_fraction"], "expansion": m["expansion"],
               "fold_inclination_deg": m.get("fold_inclination_deg", math.nan),
               "fold_holdup": m.get("fold_holdup", math.nan),
               "wall_time_s": float(sol.wall_time_s), "via": via,
               "tried": ";".join(sorted(tried.get((i, j, b), ()))), "reason": d.reason,
               "message": (sol.message or "").replace("\n", " ")}
        rows[(i, j, b)] = row
        if d.converged:
            sols[(i, j, b)] = sol
            if sol_dir is not None:
                save_solution(sol_dir / f"{i}_{j}_{b}.npz", sol)
        res.solved += 1
        write()
        echo(f"{incl_grid[i]:5.2f} deg, hold-up {holdup_grid[j]:7.3f}, branch {b}: {d.label:20s} "
             f"({sol.wall_time_s:.2f} s, {via})")
        return row

    def neighbours(i, j):
        # along the inclination first (rows of constant hold-up), then along the hold-up
        return planner.grid_neighbours(i, j, (ni, nj))

    def safe_solve(th, warm=None, cold_fallback=True):
        from ..scenes.incline.solution import Solution
        try:
            return solver.solve(th, warm=warm, cold_fallback=cold_fallback)
        except Exception as err:  # noqa: BLE001 - one point's crash must not stop the map
            return Solution.failure(th, solver, Status.SOLVER_ERROR, f"{type(err).__name__}: {err}", math.nan)

    def converged(i, j, b):
        r = rows.get((i, j, b))
        return r is not None and r["outcome"] == Status.CONVERGED and (i, j, b) in sols

    def distinct(i, j, sol):
        for (a, c, k), s in sols.items():
            if a == i and c == j and abs(s.H - sol.H) <= 1e-3 * max(abs(s.H), 1e-9):
                return False
        return True

    def flood(b, accept=None):
        """Continuation passes over the grid on branch b until no new point converges."""
        si, sj = (int(np.argmin([abs(x - seed[0]) for x in incl_grid])),
                  int(np.argmin([abs(math.log(x / seed[1])) for x in holdup_grid])))
        changed = True
        while changed:
            changed = False
            for i, j in planner.flood_order((ni, nj), (si, sj)):
                if converged(i, j, b):
                    continue
                for a, c in neighbours(i, j):
                    if not converged(a, c, b):
                        continue
                    src = _key(incl_grid[a], holdup_grid[c])
                    t = tried.setdefault((i, j, b), set())
                    if src in t:
                        continue
                    t.add(src)
                    warm = sols[(a, c, b)]
                    sol = safe_solve(theta(i, j), warm=warm, cold_fallback=False)
                    ok = sol.converged and (accept is None or accept(i, j, sol))
                    if sol.converged and not ok:
                        continue          # landed on a solution already recorded at this point
                    prev = rows.get((i, j, b))
                    if ok or (b == 0 and (prev is None or prev["outcome"] != Status.CONVERGED)):
                        record(i, j, b, sol, f"warm from {src}", neighbour=warm)
                    else:
                        write()           # the tried pair is state too
                    if ok:
                        changed = True
                        break

    # ---- phase 1: branch 0 from the dense 22-deg flow
    si = int(np.argmin([abs(x - seed[0]) for x in incl_grid]))
    sj = int(np.argmin([abs(math.log(x / seed[1])) for x in holdup_grid]))
    if (si, sj, 0) not in rows:
        record(si, sj, 0, safe_solve(theta(si, sj)), "cold start")
    while True:
        flood(0)
        new = False
        for i in range(ni):
            for j in range(nj):
                if converged(i, j, 0) or any(converged(a, c, 0) for a, c in neighbours(i, j)):
                    continue
                k = _key(incl_grid[i], holdup_grid[j])
                if k in state["cold_done"]:
                    continue
                state["cold_done"].append(k)
                sol = safe_solve(theta(i, j))
                record(i, j, 0, sol, "cold start (no converged neighbour)")
                new |= sol.converged
        if not new:
            break

    # ---- phase 2: other branches (shooting at thin hold-ups, then continuation)
    if other_branches:
        for i in range(ni):
            for j in range(nj):
                if holdup_grid[j] > shoot_max_holdup:
                    continue
                k = _key(incl_grid[i], holdup_grid[j])
                if k in state["shot_done"]:
                    continue
                t0 = time.perf_counter()
                roots = shooting_roots(theta(i, j), solver.options)
                for r in roots:
                    nb = 1 + sum(1 for (a, c, kk) in rows if a == i and c == j and kk > 0)
                    if nb >= max_branches:
                        break
                    try:
                        sol = solve_from_shot(solver, theta(i, j), r)
                    except Exception as err:  # noqa: BLE001 - one root's crash must not stop the map
                        echo(f"shooting root nu_top = {r:.3g} at {k}: {type(err).__name__}: {err}")
                        sol = None
                    if sol is None or not sol.converged or not distinct(i, j, sol):
                        continue
                    record(i, j, nb, sol, f"shooting, nu_top = {r:.3g}")
                state["shot_done"].append(k)
                write()
                echo(f"shooting at {k}: {len(roots)} root(s) in {time.perf_counter() - t0:.1f} s")
        for b in range(1, max_branches):
            if any(k[2] == b for k in rows):
                flood(b, accept=lambda i, j, s: distinct(i, j, s))
    res.wall_time_s = time.perf_counter() - t_start
    return res


# ---------------------------------------------------------------------------
# Cases in worker processes with a hard time limit
# ---------------------------------------------------------------------------
def case_vector(case: dict) -> np.ndarray:
    """Normalised coordinates of a case in the envelope (for nearest-neighbour warm starts)."""
    return np.array([(case["inclination_deg"] - 18.0) / 17.0,
                     math.log(case["holdup"]) / math.log(100.0),
                     (case["restitution"] - 0.30) / 0.65,
                     (case["chain_constant"] - 0.2) / 0.8,
                     (case["bumpiness"] - math.pi / 12) / (5 * math.pi / 12)])


def order_cases(cases: list[dict], start=None) -> list[dict]:
    """A greedy nearest-neighbour tour of the cases (:func:`planner.nearest_tour` in :func:`case_vector` coordinates),
    from the case nearest ``start`` (default: the paper's case at 22 deg, hold-up 5)."""
    if not cases:
        return []
    start = start or dict(inclination_deg=22.0, holdup=5.0, restitution=0.6, chain_constant=0.5,
                          bumpiness=math.pi / 3)
    return [cases[k] for k in planner.nearest_tour(np.array([case_vector(c) for c in cases]), case_vector(start))]


def case_expectation(case: dict, options: mdl.ModelOptions | None = None) -> dict:
    """:func:`expectation` for a case dict, as result-row fields (``nu_core``, ``dense_core_max_deg``,
    ``dense_core_possible``, ``expected``)."""
    try:
        ex = expectation(inc.theta_vector(case["inclination_deg"], case["holdup"], case["restitution"],
                                          case["chain_constant"], case["bumpiness"]), options)
    except (ArithmeticError, ValueError, KeyError, TypeError) as err:   # outside the formulas' range
        return {"nu_core": math.nan, "dense_core_max_deg": math.nan, "dense_core_possible": None,
                "expected": f"no expectation ({type(err).__name__}: {err})"}
    return {"nu_core": ex["nu_core"], "dense_core_max_deg": ex["dense_core_max_inclination_deg"],
            "dense_core_possible": ex["dense_core_possible"], "expected": ex["text"]}


def result_row(case: dict, sol, diag: Diagnosis, start: str, wall: float) -> dict:
    m = diag.metrics
    row = {k: case.get(k) for k in ("id",) + CASE_KEYS}
    row.update(case_expectation(case, getattr(getattr(sol, "solver", None), "options", None)))
    row.update(outcome=diag.outcome, label=diag.label, converged=bool(sol.converged and diag.converged),
               H_over_d=m["H"],
               U_over_sqrt_gd=m["U"], nu_max=m["nu_max"], nu_base=m["nu_base"], L_max=m["L_max"],
               wall_time_s=wall, solver_time_s=float(sol.wall_time_s), start=start,
               reason=diag.reason, message=(sol.message or "").replace("\n", " "))
    row["check_values"] = {k: (float(v) if isinstance(v, float) else v) for k, v in sol.checks.as_dict().items()}
    if row["converged"]:
        c = sol.checks
        row["checks"] = (f"nlp {c.nlp_residual:.1e}, bc {c.boundary_residual:.1e}, defect {c.defect:.1e}, "
                         f"p {c.pressure_balance:.1e}, V {c.holdup_balance:.1e}, rk4 {c.reintegration:.1e}")
    else:
        row["checks"] = ""
    return row



def _error_row(case: dict, options_kw: dict, err: Exception, wall: float) -> dict:
    """The row of a case whose solve raised: ``solver_error``, with the exception and its traceback."""
    row = {k: case.get(k) for k in ("id",) + CASE_KEYS}
    row.update(case_expectation(case, mdl.ModelOptions(**options_kw)))
    row.update(outcome=Status.SOLVER_ERROR, label=Status.SOLVER_ERROR, converged=False, wall_time_s=wall,
               start="", reason=f"numerical: {type(err).__name__}: {err}", message=traceback.format_exc(limit=3))
    return row


class _Worker:
    """The state of one worker process (built by :class:`~kinetic_bvp.execution.pool.WorkerPool` in
    the worker): one solver, and the converged cases it solved, to warm-start the next case from
    the nearest of them (:func:`planner.nearest_within`)."""

    def __init__(self, numerics_kw: dict, options_kw: dict, warm_radius: float, keep: int):
        self.numerics_kw, self.options_kw, self.warm_radius, self.keep = numerics_kw, options_kw, warm_radius, keep
        self.solver = None
        self.done = []                      # (vector, case id, Solution)

    def __call__(self, case: dict) -> dict:
        from ..scenes.incline.solution import Solution
        from ..scenes.incline.solver import InclineSolver, Numerics
        t0 = time.perf_counter()
        if case.get("_sleep_s"):             # test hook (tests/studies/test_envelope.py): a case that hangs
            time.sleep(float(case["_sleep_s"]))
        try:
            if self.solver is None:
                self.solver = InclineSolver(mdl.ModelOptions(**self.options_kw), Numerics(**self.numerics_kw))
            sv = self.solver
            th = inc.theta_vector(case["inclination_deg"], case["holdup"], case["restitution"],
                                  case["chain_constant"], case["bumpiness"])
            v = case_vector(case)
            warm, start = None, "cold"
            k, dk = planner.nearest_within(v, [x for x, _, _ in self.done], self.warm_radius)
            if k is not None:
                warm, start = self.done[k][2], f"warm from {self.done[k][1]} (distance {dk:.2f})"
            try:
                sol = sv.solve(th, warm=warm, cold_fallback=True)
            except Exception as err:  # noqa: BLE001 - reported as solver_error
                sol = Solution.failure(th, sv, Status.SOLVER_ERROR,
                                       f"{type(err).__name__}: {err} | {traceback.format_exc(limit=3)}",
                                       time.perf_counter() - t0)
            diag = classify(sol, warm)
            if sol.converged and diag.converged:
                self.done.append((v, case.get("id"), sol))
                if len(self.done) > self.keep:
                    self.done.pop(0)
            row = result_row(case, sol, diag, start, time.perf_counter() - t0)
        except Exception as err:  # noqa: BLE001
            row = _error_row(case, self.options_kw, err, time.perf_counter() - t0)
        row.update(elapsed_s=time.perf_counter() - t0, worker=os.getpid())
        return row


class _PathWorker:
    """The state of one worker of a run by paths (:mod:`kinetic_bvp.scenes.incline.paths`): one
    solver, the anchor (the paper's material, :data:`~kinetic_bvp.scenes.incline.paths.ANCHOR`,
    solved cold once) and the verified solutions reached from it, cases and the last solution
    before each located fold; a case is reached by :func:`paths.reach` from the nearest of them."""

    def __init__(self, numerics_kw: dict, options_kw: dict, warm_radius: float, keep: int):
        self.numerics_kw, self.options_kw, self.keep = numerics_kw, options_kw, keep
        self.solver, self.anchor, self.done = None, None, []

    def _keep(self, sol, name):
        self.done.append((case_vector(case_of(sol.theta)), name, sol))
        if len(self.done) > self.keep:
            self.done.pop(1)                 # the anchor stays

    def _starts(self, v) -> list:
        """Indices of the starts tried in turn: the nearest kept solution; if it is an unverified
        point before an end, the nearest verified one too; then the anchor."""
        d = [np.linalg.norm(x - v) for x, _, _ in self.done]
        order = [int(np.argmin(d))]
        verified = [i for i in np.argsort(d) if getattr(self.done[i][2], "converged", False)]
        if verified and verified[0] not in order:
            order.append(int(verified[0]))
        if 0 not in order:
            order.append(0)                    # the anchor
        return order

    def _reach(self, sv, th, v, deadline: float):
        """:func:`paths.reach` the case ``th`` from the starts in turn (:meth:`_starts`) until one
        converges, ends beyond a located end, or the case's ``deadline`` passes.  A start before the
        last has :data:`START_SHARE` of the time left, so a long walk from a nearer start does not
        starve the anchor's path (stress-run case c0225: 24-30 s on a path from c0295, whose leg in
        e stopped unlocated); a leg that stops unlocated is walked a second time only from the last
        start.  Returns (Reached, index of its start in ``done``, [why each earlier path failed])."""
        from ..scenes.incline import paths
        tried = []
        order = self._starts(v)
        for i, k in enumerate(order):
            last = i == len(order) - 1
            now = time.perf_counter()
            mine = deadline if last else min(deadline, now + START_SHARE * (deadline - now))
            sv._deadline = mine               # kept inside the legs' walks too
            try:
                r = paths.reach(sv, self.done[k][2], th, deadline=mine, second_pass=last)
            finally:
                sv._deadline = deadline
            if r.solution is not None or r.beyond_fold or (r.timed_out and (last or time.perf_counter() > deadline)):
                break
            tried.append(f"from {self.done[k][1]}: {r.reason}"
                         + (f" (its share of the time limit, {mine - now:.3g} s)" if r.timed_out else ""))
        return r, k, tried

    def __call__(self, case: dict) -> dict:
        from ..scenes.incline import paths
        from ..scenes.incline.solution import Solution
        from ..scenes.incline.solver import InclineSolver, Numerics
        t0 = time.perf_counter()
        th = inc.theta_vector(case["inclination_deg"], case["holdup"], case["restitution"],
                              case["chain_constant"], case["bumpiness"])
        try:
            if self.solver is None:
                self.solver = InclineSolver(mdl.ModelOptions(**self.options_kw), Numerics(**self.numerics_kw))
            sv = self.solver
            if self.anchor is None:
                a = sv.solve(inc.theta_vector(**paths.ANCHOR))
                if not a.converged:
                    raise RuntimeError(f"the anchor ({paths.case_text(a.theta)}) did not converge: {a.message}")
                self.anchor = a
                self._keep(a, "anchor")
            v = case_vector(case)
            deadline = t0 + float(self.numerics_kw.get("time_limit_s", 60.0))
            sv._deadline = deadline          # kept inside the legs' walks too (reset in the finally below)
            r, k, tried = self._reach(sv, th, v, deadline)
            start_sol, start = self.done[k][2], f"path from {self.done[k][1]}"
            if (r.beyond_fold and _weak_end(r) and not getattr(start_sol, "converged", False)
                    and time.perf_counter() < deadline):
                # an end reached from an unverified point next to another end, where it is an edge or
                # lies at the start itself, is the weakest of the statements: confirmed from the
                # nearest verified solution (_weak_end)
                d = [np.linalg.norm(x - v) for x, _, _ in self.done]
                ver = [i for i in np.argsort(d) if getattr(self.done[i][2], "converged", False)]
                if ver:
                    r2 = paths.reach(sv, self.done[ver[0]][2], th, deadline=deadline)
                    if r2.solution is not None or r2.beyond_fold:
                        tried.append(f"from {self.done[k][1]}: {r.reason} (not taken: {_weak_end(r)} reached from "
                                     "an unverified start, confirmed from a verified one)")
                        r, k = r2, int(ver[0])
                        start_sol, start = self.done[k][2], f"path from {self.done[k][1]}"
            if tried and (r.solution is not None or r.beyond_fold):
                start += f" (after {len(tried)} other path(s): " + "; ".join(tried) + ")"
            legs = "; ".join(f"{mdl.PARAMETER_NAMES[q]} {a_:.5g}->{b_:.5g} {st} ({n} steps, {s:.2f} s)"
                             for q, a_, b_, st, n, s in r.legs)
            if r.solution is not None:
                sol = r.solution
            elif r.beyond_fold:
                sol = Solution.failure(th, sv, Status.BEYOND_FOLD,
                                       f"no steady solution on the branch followed from the anchor along the path "
                                       f"below (another path may reach another branch): {r.reason}; the case "
                                       f"({paths.case_text(th)}) lies beyond it. Path: {legs}",
                                       time.perf_counter() - t0)
            else:
                how = Status.TIME_LIMIT if r.timed_out else Status.CONTINUATION_FAILED
                sol = Solution.failure(th, sv, how, "every path failed without a located end: "
                                       + "; ".join(tried) + f". Last path: {legs}", time.perf_counter() - t0)
            diag = classify(sol, None)
            if sol.converged and diag.converged:
                self._keep(sol, case.get("id"))
            elif r.near_end is not None and r.end.kind != "divergence":
                # a start next to the end, for the cases beyond it; not next to a divergence, where
                # the depth is thousands of d and every walk away from it is long (case c0377 used
                # its 30 s on a path from c0084's)
                self._keep(r.near_end, f"{case.get('id')} (before the end)")
            row = result_row(case, sol, diag, start, time.perf_counter() - t0)
            row["legs"] = legs
            if r.end is not None:
                row.update(fold_parameter=mdl.PARAMETER_NAMES[r.end.k],
                           fold_value=(math.degrees(r.end.value) if r.end.k == mdl.P.inclination_rad
                                       else r.end.value),
                           fold_kind=r.end.kind, fold_change_on_halving=r.end.change_on_halving)
        except Exception as err:  # noqa: BLE001
            row = _error_row(case, self.options_kw, err, time.perf_counter() - t0)
        finally:
            if self.solver is not None:
                self.solver._deadline = None
        row.update(elapsed_s=time.perf_counter() - t0, worker=os.getpid())
        return row


#: the share of the time left to a case that a path from a start before the last (the anchor) may use
START_SHARE = 0.5

#: an end within this fraction of its leg from the start, on the first leg of a path (where it stopped), lies "at the start"
END_AT_START = 1e-3


def _weak_end(r) -> str:
    """Why the located end of ``r`` (a :class:`~kinetic_bvp.scenes.incline.paths.Reached` beyond a
    fold) is a weak statement when its start was an unverified point next to another end, or "":
    an edge (a change of segments continuation did not pass; in a first full run 9 of the 10 cases
    whose outcome differed between runs were such), or an end at the start itself, on the path's
    first leg, where it stopped (the start sat on the other side of a fold from the case: in the 2026-12-24 runs 5 and 7
    such cases, one of which converged from another start in the other run)."""
    if r.end is None:
        return ""
    if r.end.kind == "edge":
        return "an edge"
    if len(r.legs) == 1:
        _, a, b, *_ = r.legs[0]
        if abs(r.end.value - a) <= END_AT_START * abs(b - a):
            return "an end at the start"
    return ""


def case_of(theta) -> dict:
    """The case dict of a parameter vector (inverse of :func:`~kinetic_bvp.scenes.incline.problem.theta_vector`)."""
    th = np.asarray(theta, float)
    return {"inclination_deg": math.degrees(th[mdl.P.inclination_rad]), "holdup": float(th[mdl.P.holdup]),
            "restitution": float(th[mdl.P.restitution]), "chain_constant": float(th[mdl.P.chain_constant]),
            "bumpiness": float(th[mdl.P.bumpiness])}


class IsolatedRunner:
    """Solve cases in ``workers`` spawned processes with a hard per-case wall-clock limit.

    Each case runs under the solver's soft limit ``soft_s`` (``numerics.time_limit_s``); if a
    worker has not answered ``hard_s`` seconds after it received a case, it is killed and
    replaced, and the case is reported as ``hard_timeout`` (the pool is
    :class:`~kinetic_bvp.execution.pool.WorkerPool`).  Workers warm-start a case from
    the nearest converged case they solved (:func:`case_vector` distance <= ``warm_radius``),
    with a cold fallback.  ``run(cases, on_result)`` returns the result rows in completion
    order and calls ``on_result(row)`` after each case.
    """

    def __init__(self, workers: int = 2, soft_s: float = 60.0, hard_s: float = 90.0, numerics: dict | None = None,
                 options: dict | None = None, warm_radius: float = 0.35, keep: int = 400,
                 startup_s: float = 120.0, by_paths: bool = False):
        if hard_s <= soft_s:
            raise ValueError(f"hard_s = {hard_s:g} must exceed soft_s = {soft_s:g}")
        self.workers, self.soft_s, self.hard_s = max(1, int(workers)), float(soft_s), float(hard_s)
        self.numerics = dict(numerics or {}, time_limit_s=self.soft_s)
        self.options = dict(options or {})
        self.warm_radius, self.keep, self.startup_s = warm_radius, keep, startup_s
        self.ctx = spawn_context()
        self.by_paths = bool(by_paths)

    def _lost_row(self, case: dict, err: WorkerLost) -> dict:
        """The row of a case whose worker died or overran the hard limit."""
        late = "hard limit" in err.how
        row = {k: case.get(k) for k in ("id",) + CASE_KEYS}
        row.update(case_expectation(case, mdl.ModelOptions(**self.options)))
        how = f"exceeded the hard limit of {self.hard_s:g} s" if late else "crashed"
        row.update(outcome=Status.HARD_TIMEOUT if late else Status.SOLVER_ERROR,
                   label=Status.HARD_TIMEOUT if late else Status.SOLVER_ERROR, converged=False,
                   wall_time_s=err.elapsed_s, elapsed_s=err.elapsed_s, start="", worker=err.pid,
                   reason=f"the worker {how} (soft limit {self.soft_s:g} s) and was "
                          f"killed; the case was not finished. Expected: {row['expected']}.",
                   message=f"worker {how}; killed and replaced")
        return row

    def run(self, cases: list[dict], on_result=None) -> list[dict]:
        out = []
        pool = WorkerPool(_PathWorker if self.by_paths else _Worker, (self.numerics, self.options, self.warm_radius, self.keep),
                          workers=min(self.workers, max(1, len(cases))), hard_s=self.hard_s,
                          startup_s=self.startup_s, ctx=self.ctx)
        try:
            futs = {}
            for case in cases:
                f = pool.submit(case)
                futs[f] = case
            for f in cf.as_completed(futs):
                case = futs[f]
                try:
                    row = f.result()
                except WorkerLost as err:
                    row = self._lost_row(case, err)
                except WorkerStartupError as err:
                    raise RuntimeError(str(err)) from None
                out.append(row)
                if on_result:
                    on_result(row)
        except BaseException:
            pool.terminate()
            raise
        finally:
            pool.shutdown(wait=True)
        return out
