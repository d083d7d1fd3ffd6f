"""From resolved cases to results on disk: case file -> scene -> solve -> files.

Incline cases that share model options and numerics share one
:class:`~kinetic_bvp.scenes.incline.solver.InclineSolver` (one NLP build per mesh size), and
are solved in order of hold-up, each warm-started by continuation from the
last converged neighbour.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from . import planner
from ..io import config as cfg
from ..scenes import scene_of
from ..io import files as io
from ..physics import model as mdl
from ..status import Status

# Solution, InclineSolver and Numerics (and with them CasADi) are imported on first use, so that
# heap cases and the CLI's checks stay numpy-only; ``runner.InclineSolver`` etc. still work.
_LAZY = {"InclineSolver": "..scenes.incline.solver", "Numerics": "..scenes.incline.solver",
         "Solution": "..scenes.incline.solution",
         "PROFILE_COLUMNS": "..scenes.incline.solution"}


def __getattr__(name):
    if name in _LAZY:
        import importlib
        value = getattr(importlib.import_module(_LAZY[name], __package__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _lazy(*names):
    """The named classes, from this module's globals (where a test may have replaced them)."""
    return [globals()[n] if n in globals() else __getattr__(n) for n in names]


def solver_for(case: dict, cache: dict | None = None) -> InclineSolver:
    """The solver of an incline case (shared between cases with the same model and numerics)."""
    InclineSolver, Numerics = _lazy("InclineSolver", "Numerics")
    key = json.dumps([case["model"], case["numerics"]], sort_keys=True)
    if cache is not None and key in cache:
        return cache[key]
    s = InclineSolver(mdl.ModelOptions(**case["model"]), Numerics(**case["numerics"]))
    if cache is not None:
        cache[key] = s
    return s


def solve_incline_cases(cases: list[dict], cache: dict | None = None, progress=None,
                        start_holdup: float = 10.0) -> list[Solution]:
    """Solve incline cases by continuation along hold-up.

    Cases with the same inclination, material, model and numerics form a chain: the
    one nearest ``start_holdup`` is solved first (cold start), then the chain is
    followed upward and downward from it, each case warm-started from the last
    converged neighbour.  A case whose continuation fails is reported as such (the
    branch of steady solutions ends there) and the chain goes on from the last
    converged case.

    The start at hold-up 10 fixes which solution is followed where the model has two
    (at 28 deg, hold-ups above about 4.8; docs/model.md): the cold start reaches it by
    continuation in inclination from the dense flow at 22 deg at the same hold-up.
    """
    cache = {} if cache is None else cache
    Solution, = _lazy("Solution")
    out: list[Solution | None] = [None] * len(cases)
    chain_start: dict[str, Solution] = {}
    for fam, upward, downward in planner.holdup_chains(cases, cfg.theta_of, start_holdup):
        first = None
        for direction in (upward, downward):
            warm = first
            for i in direction:
                case = cases[i]
                sv = solver_for(case, cache)
                # a chain's first case continues from the start of the chain at the next lower
                # inclination of the same material (the same path as a cold start, shorter)
                start = warm if warm is not None else chain_start.get(fam) if first is None else None
                try:
                    sol = sv.solve(cfg.theta_of(case), warm=start, cold_fallback=warm is None)
                except Exception as err:  # one case's crash must not lose the others
                    sol = Solution.failure(cfg.theta_of(case), sv, Status.SOLVER_ERROR, internal_error_text(err),
                                           math.nan)
                if sol.converged:
                    warm = sol
                    if first is None:
                        first = sol
                        chain_start[fam] = sol
                out[i] = sol
                if progress:
                    progress(case, sol)
    return out


def internal_error_text(err: BaseException) -> str:
    """An unexpected exception inside a case as a failure message; with ``--debug``
    (environment ``KINETIC_BVP_DEBUG=1``, inherited by sweep workers) the traceback is printed."""
    import os
    import sys
    import traceback
    if os.environ.get("KINETIC_BVP_DEBUG") == "1":
        traceback.print_exception(type(err), err, err.__traceback__, file=sys.stderr)
        return f"internal error: {type(err).__name__}: {err}"
    return f"internal error: {type(err).__name__}: {err} (rerun with --debug for the traceback)"


def write_incline_result(case: dict, sol: Solution, outdir: Path, plot: bool = True, folder=None,
                         extra: dict | None = None) -> Path:
    """profile.csv, summary.json (written last) and, if converged and asked for, profiles.png.

    The folder is ``outdir/<name>/<id>`` unless ``folder`` is given; ``extra`` entries are
    added to the summary (the sweep's hash and inputs).
    """
    PROFILE_COLUMNS, = _lazy("PROFILE_COLUMNS")
    d = Path(folder) if folder is not None else io.confined(outdir, case["name"], case["id"])
    d.mkdir(parents=True, exist_ok=True)
    if sol.fun is not None and sol.converged:
        io.write_csv(d / "profile.csv", PROFILE_COLUMNS, sol.profile_table().tolist())
        if plot:
            from ..scenes.incline.figures import profile_figure
            profile_figure(sol, d / "profiles.png")
        else:                  # not a stale plot of an earlier run beside the new profile
            (d / "profiles.png").unlink(missing_ok=True)
    else:                      # no stale profile of an earlier run beside a failed summary
        (d / "profile.csv").unlink(missing_ok=True)
        (d / "profiles.png").unlink(missing_ok=True)
    summary = sol.summary(case)
    summary.update(extra or {})
    if "diagnosis" not in summary:
        summary["diagnosis"] = _diagnosis(sol)
    io.atomic_write_json(d / "summary.json", summary)
    return d


def run_heap_case(case: dict) -> dict:
    """The algebraic heap-flow theory for one resolved heap case; returns its summary."""
    from ..scenes.heap import theory as heap
    try:
        with np.errstate(all="ignore"):     # extreme inputs overflow; the result is checked for finiteness
            res = heap.solve_heap(case["inclination_deg"], case["width_over_d"], mu_w=case["sidewall_friction"],
                                  alpha=case["yield_ratio"], restitution=case["restitution"],
                                  chain_constant=case["chain_constant"], on_invalid="report")
    except ValueError as err:
        res = {"outcome": getattr(err, "outcome", Status.INVALID_INPUT), "message": str(err)}
    except Exception as err:  # noqa: BLE001 - reported like a failed case, never a traceback
        res = {"outcome": Status.SOLVER_ERROR, "message": internal_error_text(err)}
    res = {k: (float(v) if isinstance(v, (np.floating, float)) and math.isfinite(v) else
               (None if isinstance(v, (np.floating, float)) else v)) for k, v in res.items()}
    res[Status.CONVERGED] = res.get("outcome") == Status.CONVERGED
    res["case"] = case
    return res


def _diagnosis(sol) -> dict:
    """The physical diagnosis of a solve (:func:`kinetic_bvp.scenes.incline.diagnosis.classify`) for summary.json:
    its label (dense, near_jamming, chain_reaches_depth, ... or the failure's class), flags,
    reason and, for every case, what the dense-core rheology expects (eq. 26)."""
    from ..scenes.incline import diagnosis
    out = {"label": None, "flags": [], "reason": "", "expected": "", "nu_core_eq26": None,
           "dense_core_max_inclination_deg": None}
    try:
        d = diagnosis.classify(sol)
        out.update(label=d.label, flags=list(d.flags), reason=d.reason)
    except Exception as err:  # noqa: BLE001 - a diagnosis must not lose the solution
        out["reason"] = f"no diagnosis: {type(err).__name__}: {err}"
    try:
        ex = diagnosis.expectation(sol.theta, sol.solver.options if sol.solver is not None else None)
        out.update(expected=ex["text"], nu_core_eq26=ex["nu_core"],
                   dense_core_max_inclination_deg=ex["dense_core_max_inclination_deg"])
    except Exception as err:  # noqa: BLE001
        out["expected"] = f"no expectation: {type(err).__name__}: {err}"
    return out


NOT_REQUESTED = {"available": False, "message": "not computed: ask for them with kinetic-bvp run --sensitivities"}


def run_file(path, outdir, overrides=(), echo=print, plots: bool = False, sensitivities: bool = False) -> int:
    """Run every case of a case file; returns the number of failed cases.

    Written: per case profile.csv and summary.json (its ``sensitivities`` entry says whether they
    were asked for), and ``<name>/overview.png`` with the profiles of every converged case of the
    file.  ``plots``: also profiles.png per converged case; ``sensitivities``: dH, dU, dq with
    respect to the parameters per converged case (:mod:`kinetic_bvp.scenes.incline.sensitivity`).
    """
    cases = cfg.load_cases(path, overrides)
    outdir = io.prepare_output_dir(outdir)
    failures = 0
    if not scene_of(cases[0]).bvp:           # the algebraic heap theory
        for case in cases:
            res = run_heap_case(case)
            d = io.confined(outdir, case["name"], case["id"])
            io.atomic_write_json(d / "summary.json", res)
            ok = res["converged"]
            failures += 0 if ok else 1
            echo(f"{case['name']}/{case['id']}: {res['outcome']}: "
                 + (f"H/d = {res.get('H_over_d')}, q = {res.get('flow_rate')}" if ok else res["message"]))
        return failures

    def progress(case, sol):
        nonlocal failures
        extra = None
        if sol.converged and sensitivities:   # dH, dU, dq w.r.t. the parameters (CasADi IFT, issue 7)
            from ..scenes.incline.sensitivity import sensitivities as dsens
            try:
                extra = {"sensitivities": dsens(sol, case)}
            except Exception as err:  # a derivative must not lose the solution
                extra = {"sensitivities": {"available": False, "message": f"{type(err).__name__}: {err}"}}
        elif sol.converged:
            extra = {"sensitivities": dict(NOT_REQUESTED)}
        diag = _diagnosis(sol)
        extra = dict(extra or {}, diagnosis=diag)
        write_incline_result(case, sol, outdir, plot=plots, extra=extra)
        if sol.converged:
            echo(f"{case['name']}/{case['id']}: converged: H/d = {sol.H:.6g}, U/(gd)^1/2 = {sol.U:.6g} "
                 f"({sol.wall_time_s:.2f} s)" + (f" [{diag['label']}]" if diag.get("label") not in (None, "dense")
                                                  else ""))
        else:
            failures += 1
            why = diag.get("reason") or ""
            if sol.message and sol.message[:60] in why:     # the reason repeats the message: say only what is new
                why = f"expected: {diag.get('expected')}" if diag.get("expected") else ""
            echo(f"{case['name']}/{case['id']}: {sol.outcome}: {sol.message}" + (f"\n    why: {why}" if why else ""))

    sols = solve_incline_cases(cases, progress=progress)
    ok = [s for s in sols if s.converged]
    if ok:
        from ..scenes.incline.figures import overview_figure
        overview_figure(ok, io.confined(outdir, cases[0]["name"], "overview.png"), title=cases[0]["name"])
    return failures
