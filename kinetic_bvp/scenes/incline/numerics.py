"""The numerical settings of an incline solve (the ``numerics`` block of a case file).

A plain dataclass without CasADi, so that reading and checking a case file loads no solver;
:class:`~kinetic_bvp.scenes.incline.solver.InclineSolver` turns it into the generic core's policy.
"""
from __future__ import annotations

from dataclasses import dataclass

from ...schema import key


@dataclass(frozen=True)
class Numerics:
    """Numerical settings of a solve (the ``numerics`` block of a case file)."""

    # defaults chosen by the work-precision study (docs/benchmarks.md): Gauss-Legendre of
    # degree 3 (order 6) from 50 intervals, refined until the defect is below 1e-3, gives H and U
    # within 2e-7 of the converged values on the Fig. 1 cases at a fraction of the former cost
    intervals: int = key(50, interval=(4, 20000, False, False), whole=True,
        why="the first mesh (docs/benchmarks.md)")
    degree: int = key(3, interval=(1, 7, False, False), whole=True,
        why="collocation points per interval (docs/benchmarks.md)")
    scheme: str = key('legendre', choices=('radau', 'legendre'),
        why="docs/benchmarks.md")
    grading: float = key(0.5, interval=(0.0, 1.0, False, False),
        why="the first mesh: 0 uniform, 1 cosine-clustered at both ends, in between a blend")
    transformed: bool = key(True, choices=(True, False),
        why="states chi and ln T (docs/numerics.md)")
    defect_tol: float = key(0.001, interval=(1e-12, 0.01, False, False),
        why="the mesh is refined until the scaled defect is below this")
    max_refinements: int = key(8, interval=(0, 20, False, False), whole=True,
        why="refinement passes")
    max_intervals: int = key(4000, interval=(4, 200000, False, False), whole=True,
        why="the cap of the refinement")
    ipopt_tol: float = key(1e-10, interval=(1e-14, 0.0001, False, False),
        why="the NLP tolerance")
    max_iter: int = key(200, interval=(1, 100000, False, False), whole=True,
        why="NLP iterations per solve")
    verify_tol: float = key(1e-06, interval=(1e-14, 0.01, False, False),
        why="the verification limits of docs/numerics.md")
    anchor_inclination_deg: float = key(22.0, unit="deg", interval=(1.0, 89.0, False, False),
        why="where continuation starts (docs/numerics.md)")
    anchor_holdup: float = key(3.0, unit="d", interval=(0.1, 100.0, False, False),
        why="where continuation starts")
    ipopt_max_intervals: int = key(200, interval=(0, 200000, False, False), whole=True,
        why="meshes up to this size may use IPOPT (method auto)")
    path_defect_factor: float = key(100.0, interval=(1.0, 100000000.0, False, False),
        why="a continuation step refits its mesh when the defect exceeds this times `defect_tol`")
    time_limit_s: float = key(120.0, unit="s", interval=(0.1, 86400.0, False, False),
        why="the wall-time budget of one case")
    homotopy_width: float = key(0.01, interval=(0.0001, 0.05, False, False),
        why="exact interfaces (model.branch_width 0) start from the model smoothed by this width (docs/numerics.md)")
    method: str = key('auto', choices=('auto', 'newton', 'ipopt'),
        why="docs/numerics.md")
    solutions: str = key('default', choices=('default', 'all'),
        why="'all': also look for the case's other steady solutions, round the ends of its branch within "
            "2 deg in the inclination (docs/envelope.md, multiplicity); summary.json lists every one found")
    select_by: str = key('default', choices=('default', 'U', 'H', 'nu_base'),
        why="which solution is returned when several are found: 'default' the one the default solve "
            "reaches (the branch followed from the anchor), else the one whose U, H or nu(0) is nearest "
            "numerics.select_value (implies solutions: all)")
    select_value: float = key(0.0, interval=(0.0, 1e9, False, False),
        why="the target of numerics.select_by (U/(gd)^1/2, H/d or the base volume fraction)")
