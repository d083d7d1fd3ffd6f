"""kinetic_bvp: steady dense inclined granular flows from extended kinetic theory.

Layout (one home per idea; data flows one way, docs/architecture.md):

* :mod:`kinetic_bvp.physics` -- the paper's formulas, on numpy arrays and CasADi symbols;
* :mod:`kinetic_bvp.bvp` -- the generic collocation BVP solver (knows no granular flow), with the
  scipy-compatible :func:`kinetic_bvp.bvp.solve_bvp`;
* :mod:`kinetic_bvp.scenes` -- the incline (a client of :mod:`kinetic_bvp.bvp`) and the heap;
* :mod:`kinetic_bvp.studies` -- case files, sweeps, the existence envelope, fits, baselines;
* :mod:`kinetic_bvp.io` -- case files in, atomic files out; :mod:`kinetic_bvp.cli` the command line;
* :class:`Status` -- the one vocabulary of outcomes.

Case file -> typed case (:mod:`kinetic_bvp.io.config`) -> scene -> BVP -> solver -> result ->
solution -> report.

Python API::

    from kinetic_bvp import solve_case
    sol = solve_case("configs/fig1_25deg.yaml", holdup=10)
    sol.H, sol.U, sol.profiles["nu"], sol.stats
"""
from __future__ import annotations

__version__ = "0.1.0"

#: Public names imported on first use (so that ``import kinetic_bvp`` loads neither CasADi nor matplotlib).
_LAZY = {"Solution": "kinetic_bvp.scenes.incline.solution", "InclineSolver": "kinetic_bvp.scenes.incline.solver",
         "Numerics": "kinetic_bvp.scenes.incline.solver", "Status": "kinetic_bvp.status",
         "solve_bvp": "kinetic_bvp.bvp.solve"}
__all__ = ["solve_case", "__version__", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def solve_case(path_or_case, warm=None, **overrides):
    """Solve the first (or only) case of a case file or case dict; keyword overrides as ``--set``.

    ``warm``: a converged Solution of a neighbouring case (from an earlier call, or read with
    ``Solution.load``) to continue from, instead of a cold start; it must come from the same
    model options and numerics (the solver's variables depend on them).
    """
    from .io import config as cfg
    from .studies.runner import solver_for
    if isinstance(path_or_case, dict):
        case = path_or_case
    else:
        case = cfg.load_yaml(path_or_case)
    case = cfg.apply_overrides(case, [f"{k}={v}" for k, v in overrides.items()])
    resolved = cfg.resolve(case)[0]
    solver = solver_for(resolved)
    if warm is not None:
        if getattr(warm, "fun", None) is None or not getattr(warm, "converged", False):
            raise ValueError("warm must be a converged Solution (it has no solution to start from)")
        if warm.options != solver.options or warm.numerics != solver.numerics:
            raise ValueError("warm was solved with other model options or numerics than this case; "
                             "solve the case cold or warm-start it from a solution of the same file")
    return solver.solve(cfg.theta_of(resolved), warm=warm)
