"""kinetic_bvp: steady dense inclined granular flows from extended kinetic theory.

Data flow: case file (:mod:`config`) -> scene -> symbolic model (:mod:`model`,
:mod:`constitutive`, :mod:`boundary`) -> collocation NLP (:mod:`collocation`)
-> solver (:mod:`solver`) -> solution (:mod:`solution`) -> report
(:mod:`runner`, :mod:`figures`).

Python API::

    from kinetic_bvp import solve_case
    sol = solve_case("configs/fig1_25deg.yaml", holdup=10)
    sol.H, sol.U, sol.profiles["nu"], sol.stats
"""
from __future__ import annotations

__version__ = "0.1.0"


def solve_case(path_or_case, warm=None, **overrides):
    """Solve the first (or only) case of a case file or case dict; keyword overrides as ``--set``.

    ``warm``: a converged Solution of a neighbouring case (from an earlier call, or read with
    ``Solution.load``) to continue from, instead of a cold start; it must come from the same
    model options and numerics (the solver's variables depend on them).
    """
    from . import config as cfg
    from .runner import solver_for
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
