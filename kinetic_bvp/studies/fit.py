"""Fit material parameters to measured flows, with the boundary-value problems as constraints (issue 7).

``kinetic-bvp fit FIT.yaml -o OUTDIR`` (see ``docs/fit.md``).  Input: measured points
(inclination, flow depth H and/or hold-up, depth-averaged velocity U, uncertainties)
and free parameters with bounds (any of e, c, psi, the top pressure of (39) and the
coefficient of (41)).

Formulation of a point (the data decide):

* ``holdup`` given: the hold-up is a known parameter of the case; H is an output,
  and enters the objective only if the point also gives ``H_over_d`` with ``H_sigma``.
* ``H_over_d`` given, no ``H_sigma`` (or 0): the depth is imposed exactly,
  H(w) = H_measured is a constraint, and the hold-up is an unknown of the case.
  This is the reading of a flow rule U(H, theta) and of the shipped Pouliquen fit.
* ``H_over_d`` with ``H_sigma`` > 0: errors in both variables; the hold-up is an
  unknown (nuisance) of the case and (H - H_meas)/H_sigma enters the objective.

The NLP: one decision vector per case, w_i (the scaled collocation unknowns of
:class:`~kinetic_bvp.bvp.collocation.Collocation`, with H; with exact interfaces, the default, those
of the stacked problem of the case's segments, with the interface heights), the hold-up factor a_i if the
hold-up is unknown, and the running integrals c_i of u over the mesh intervals
(c_i,k - c_i,k-1 = int_interval u dt, summed over the segments: the depth average U_i = c_i,N is a lifted
variable, so no constraint row is dense in w_i and the objective's Hessian is
diagonal); the free parameters beta are shared.  Constraints: Collocation.g_fun(w_i, P_i)
with the free entries of theta_i replaced by beta (MX), the quadrature recursion
(the same Gauss-Legendre quadrature of the collocation polynomial as
:class:`~kinetic_bvp.scenes.incline.solution.Solution`), and H_i = H_meas where imposed.  Objective:
(1/2) sum r^2 / f_0 with r = (U_i - U_meas)/sigma_U (and the H residuals), f_0 its
value at the start.

Collocation rows are multiplied back by their interval length inside the NLP (the solver
divides them by it, which makes a tolerance mesh-independent): with the divided rows IPOPT
spent 498 s where the multiplied rows took 46 s on the same 9-case fit (this machine, loaded).
IPOPT uses the exact Hessian of the Lagrangian (``fit.hessian: exact``, built by CasADi on the
mapped one-interval graph); the generalized Gauss-Newton matrix (``gauss-newton``, the constraint
curvature left out) wandered without converging from the initial solutions of the Pouliquen fit
even for a 3 % move of the targets, and takes 14 iterations against 6 from the hand-over point.

Globalisation (``fit.approach``).  From the initial-parameter solutions IPOPT's first step on the
joint NLP jumps close to the optimum in the parameters but far from feasibility in the states
(constraint violation 2.2 after step 1 on a 9-case Pouliquen fit, then restoration phases and no
convergence in 40 iterations).  The default, ``levenberg-marquardt``, therefore first takes damped
Gauss-Newton steps in the reduced space: every trial solves every case on its fixed mesh (Newton
from CasADi's tangent predictor), the Jacobian comes from the IFT sensitivities, a step is
accepted only if chi^2 decreases, a step a case cannot follow is shortened along the same
direction, and the meshes are re-equidistributed as the solutions move.  Every iterate is a
feasible point of the joint NLP.  When the Gauss-Newton step is below ``fit.handover`` standard
deviations, IPOPT solves the joint NLP from there (6-8 iterations on the shipped and synthetic fits).
``homotopy`` starts IPOPT from the initial-parameter solutions and, if that fails, moves the
targets of the residuals (an NLP parameter) from the start's own values to the data in stages
(the shipped fit: 188 IPOPT iterations and 481 s, against 7 s; same result).

Start: every case solved at the initial parameters by :meth:`InclineSolver.solve`
(continuation from case to case; where H is measured, Newton on the hold-up with
dH/d(hold-up) from :mod:`kinetic_bvp.scenes.incline.sensitivity` until H matches).  After IPOPT,
every case is solved again at the fitted parameters by the normal solver path
(continuation from the NLP's solution, refinement, :meth:`Solution.finalize`); only
verified solutions are reported.  The Gauss-Newton step computed at those verified
solutions (on their refined meshes) tests the result: above ``fit.stationarity`` standard
deviations (the fit meshes did not resolve the flows at the new parameters), another pass
starts from the verified solutions.

Uncertainty: Gauss-Newton covariance (A^T A)^-1 of the weighted residuals' Jacobian
A = dr/d(beta, nuisance hold-ups), through the implicit collocation constraints
(:func:`kinetic_bvp.scenes.incline.sensitivity.theta_jacobian`: CasADi's implicit-function-theorem
sensitivities of every verified solution), with the stated sigmas; the same scaled
by the reduced chi^2 is reported beside it.  Parameters at a bound are held there.
"""
from __future__ import annotations

import contextlib
import copy
import io as _io
import math
import re
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import casadi as ca
import numpy as np

from . import planner
from ..io import config as cfg
from ..io import files as io
from ..physics import model as mdl
from ..physics import reference as ref
from ..scenes.incline import exact
from ..scenes.incline import sensitivity as sens
from ..scenes.incline.exact import Stacked
from ..bvp.continuation import tangent_predictor
from ..bvp.driver import refit
from ..bvp.error import relative_defect
from ..bvp.mesh import MeshFunction, equidistribute
from ..scenes.incline.solution import Solution, finite_or_none as _num
from ..status import Status

#: Parameters that may be fitted (case-file key names).
FREE_PARAMETERS = ("restitution", "chain_constant", "bumpiness", "top_pressure", "top_flux_coefficient")
#: The paper's own choice, drawn beside the fit.
PAPER_PARAMETERS = {"restitution": 0.60, "chain_constant": 0.50, "bumpiness": math.pi / 3}
TOP_KEYS = ("name", "description", "base", "free", "data", "compare", "fit")
POINT_KEYS = ("id", "inclination_deg", "holdup", "H_over_d", "H_sigma", "U", "U_sigma")
POULIQUEN_KEYS = ("inclination_deg", "H_over_d", "H_over_h_stop", "U_relative_sigma")
#: fit options: key -> (default, lower, upper) or (default, choices)
FIT_OPTIONS = {
    "approach": ("levenberg-marquardt", ("levenberg-marquardt", "homotopy")),
    "hessian": ("exact", ("exact", "gauss-newton")),
    "handover": (1.0, 0.0, 1e6),     # LM hands over to IPOPT below this Gauss-Newton step (in std)
    "lm_max_iter": (40, 0, 10000),
    "starts": (1, 1, 64),            # Levenberg-Marquardt runs: the initial values, then Halton points
    "stationarity": (0.1, 0.0, 1e6),  # accepted Gauss-Newton step at the verified solutions (in std)
    "max_passes": (3, 1, 20),
    "intervals": (0, 0, 20000),      # 0: every case keeps its own verified start mesh
    "max_iter": (300, 1, 100000),
    "stage_max_iter": (40, 1, 100000),
    "tol": (1e-8, 1e-14, 1e-2),
    "match_tol": (1e-7, 1e-12, 1e-2),
    "bound_tol": (1e-6, 0.0, 0.1),
    "print_level": (0, 0, 12),
    "ipopt": ({}, None),             # further IPOPT options, passed as they are
}
FIT_INTEGERS = ("intervals", "max_iter", "stage_max_iter", "print_level", "max_passes", "lm_max_iter", "starts")
HOLDUP_INDEX = mdl.P.holdup


# ---------------------------------------------------------------------------
# The fit specification
# ---------------------------------------------------------------------------
@dataclass
class FreeParameter:
    name: str
    initial: float
    lower: float
    upper: float

    @property
    def scale(self) -> float:
        return max(abs(self.initial), 0.1 * (self.upper - self.lower), 1e-6)


@dataclass
class Point:
    """One measured flow.  ``mode``: "holdup", "depth" (H imposed) or "depth_uncertain" (see module doc)."""

    id: str
    inclination_deg: float
    U: float
    U_sigma: float
    holdup: float | None = None
    H: float | None = None
    H_sigma: float | None = None

    @property
    def mode(self) -> str:
        if self.holdup is not None:
            return "holdup"
        return "depth_uncertain" if self.H_sigma else "depth"

    @property
    def holdup_free(self) -> bool:
        return self.holdup is None

    @property
    def H_residual(self) -> bool:
        return self.H is not None and bool(self.H_sigma)


@dataclass
class FitSpec:
    name: str
    base: dict
    free: list
    points: list
    compare: dict | None
    options: dict
    description: str = ""
    source: str = "points"
    raw: dict = field(default_factory=dict)

    def parameters(self, values: dict | None = None) -> dict:
        """All fittable parameters: the base case's values, the free ones' initial values, then ``values``."""
        out = {k: float(self.base[k]) for k in FREE_PARAMETERS}
        out.update({f.name: f.initial for f in self.free})
        out.update(values or {})
        return out

    def case(self, point: Point, params: dict, holdup: float) -> dict:
        c = copy.deepcopy(self.base)
        c.update(params)
        c.update({"inclination_deg": point.inclination_deg, "holdup": float(holdup), "id": point.id})
        return c

    def theta(self, point: Point, params: dict, holdup: float) -> np.ndarray:
        return cfg.theta_of(self.case(point, params, holdup))


def _number(key, v, lo=None, hi=None, positive=False, allow_zero=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise cfg.CaseError(f"{key} = {v!r} must be a finite number")
    v = float(v)
    if positive and not (v > 0 or (allow_zero and v == 0)):
        raise cfg.CaseError(f"{key} = {v!r} is out of range: allowed {'[0' if allow_zero else '(0'}, inf)")
    if lo is not None and not (lo <= v <= hi):
        raise cfg.CaseError(f"{key} = {v!r} is out of range: allowed [{lo:g}, {hi:g}]")
    return v


def _unknown(block, keys, valid):
    for k in keys:
        if k not in valid:
            raise cfg.CaseError(f"unknown key '{block}{k}'" + cfg._suggest(k, valid))


def _parameter_value(key, name, v):
    """A value of a fittable parameter, validated against the case file's range for it."""
    if name == "bumpiness":
        v = cfg.parse_angle(key, v)
    cfg._check_range(key, v, cfg.INCLINE_KEYS[name])
    return float(v)


def resolve_fit_spec(data: dict) -> FitSpec:
    """Validate a fit file (a dict) and fill in defaults; errors are :class:`config.CaseError`."""
    if not isinstance(data, dict):
        raise cfg.CaseError("a fit file is a mapping of keys to values")
    _unknown("", data, TOP_KEYS)
    base_in = data.get("base") or {}
    if not isinstance(base_in, dict):
        raise cfg.CaseError(f"base must be a mapping of case-file keys, not {base_in!r}")
    for k in ("inclination_deg", "holdup", "scene"):
        if k in base_in:
            raise cfg.CaseError(f"base.{k} is not allowed: the inclination and the depth or hold-up come "
                                "from the data points, and a fit is of the incline scene")
    if "description" in data:
        cfg.check_free_text("description", data["description"])
    base = cfg.resolve(dict(base_in, scene="incline", name=data.get("name", "fit"),
                            inclination_deg=25.0, holdup=1.0))[0]
    for k in ("inclination_deg", "holdup", "id"):
        base.pop(k, None)

    free_in = data.get("free")
    if not isinstance(free_in, dict) or not free_in:
        raise cfg.CaseError("free must name at least one parameter to fit, with its bounds, e.g. "
                            "free: {chain_constant: {bounds: [0.1, 2.0]}}; fittable: " + ", ".join(FREE_PARAMETERS))
    free = []
    for name, spec in free_in.items():
        if name not in FREE_PARAMETERS:
            raise cfg.CaseError(f"free.{name} cannot be fitted" + cfg._suggest(name, FREE_PARAMETERS)
                                .replace("valid keys", "fittable parameters"))
        if name == "restitution" and "normal_restitution" in base_in:
            raise cfg.CaseError("free.restitution fits the effective restitution of eq. (14): give "
                                "base.restitution, not base.normal_restitution / tangential_restitution")
        if isinstance(spec, list):
            spec = {"bounds": spec}
        if not isinstance(spec, dict):
            raise cfg.CaseError(f"free.{name} = {spec!r}: give {{bounds: [lower, upper], initial: value}}")
        _unknown(f"free.{name}.", spec, ("bounds", "initial"))
        b = spec.get("bounds")
        if not (isinstance(b, list) and len(b) == 2):
            raise cfg.CaseError(f"free.{name}.bounds = {b!r} must be a list [lower, upper]")
        lo = _parameter_value(f"free.{name}.bounds[0]", name, b[0])
        hi = _parameter_value(f"free.{name}.bounds[1]", name, b[1])
        if not lo < hi:
            raise cfg.CaseError(f"free.{name}.bounds = {b!r}: the lower bound must be below the upper bound")
        init = (_parameter_value(f"free.{name}.initial", name, spec["initial"]) if "initial" in spec
                else float(base[name]))
        if not lo <= init <= hi:
            where = f"free.{name}.initial" if "initial" in spec else f"the base value of {name}"
            raise cfg.CaseError(f"{where} = {init:g} is outside free.{name}.bounds [{lo:g}, {hi:g}]")
        free.append(FreeParameter(name, init, lo, hi))

    points, source = _points(data.get("data"))
    compare = data.get("compare", PAPER_PARAMETERS)
    if compare is not None and compare is not False:
        if not isinstance(compare, dict):
            raise cfg.CaseError(f"compare = {compare!r} must map parameter names to values (or be null)")
        _unknown("compare.", compare, FREE_PARAMETERS)
        compare = {k: _parameter_value(f"compare.{k}", k, v) for k, v in compare.items()}
    else:
        compare = None

    opts_in = data.get("fit") or {}
    if not isinstance(opts_in, dict):
        raise cfg.CaseError(f"fit must be a mapping of options, not {opts_in!r}")
    _unknown("fit.", opts_in, FIT_OPTIONS)
    options = {}
    for k, spec in FIT_OPTIONS.items():
        v = opts_in.get(k, spec[0])
        if k == "starts" and isinstance(v, list):
            options[k] = _start_list(v, free)
            continue
        if spec[1] is None:
            if not isinstance(v, dict):
                raise cfg.CaseError(f"fit.{k} = {v!r} must be a mapping of IPOPT option names to values")
            v = dict(v)
            _check_ipopt_options(f"fit.{k}", v)
        elif isinstance(spec[1], tuple):
            if v not in spec[1]:
                raise cfg.CaseError(f"fit.{k} = {v!r} is not allowed: choose one of {list(spec[1])}")
        else:
            v = _number(f"fit.{k}", v, spec[1], spec[2])
            if k in FIT_INTEGERS:
                if v != int(v) or isinstance(opts_in.get(k), float):
                    raise cfg.CaseError(f"fit.{k} = {opts_in.get(k)!r} must be a whole number")
                v = int(v)
                if k == "intervals" and 0 < v < 4:
                    raise cfg.CaseError(f"fit.intervals = {v} is out of range: 0 (keep each case's mesh) or 4 to 20000")
        options[k] = v
    if _n_starts(options["starts"]) > 1 and options["approach"] != "levenberg-marquardt":
        raise cfg.CaseError(f"fit.starts = {options['starts']} needs fit.approach: levenberg-marquardt (the "
                            "starts are Levenberg-Marquardt runs); use fit.starts: 1 with the homotopy")
    return FitSpec(name=str(data.get("name", "fit")), description=str(data.get("description", "")),
                   base=base, free=free, points=points, compare=compare, options=options, source=source,
                   raw=copy.deepcopy(data))


def _n_starts(starts) -> int:
    """The number of starts of ``fit.starts``: a count, or a list of further starts after the initial values."""
    return 1 + len(starts) if isinstance(starts, list) else int(starts)


def _start_list(items: list, free: list) -> list:
    """``fit.starts`` as a list: further initial values of free parameters (the others keep theirs),
    each inside its bounds."""
    bounds = {f.name: (f.lower, f.upper) for f in free}
    out = []
    for j, item in enumerate(items):
        key = f"fit.starts[{j}]"
        if not isinstance(item, dict) or not item:
            raise cfg.CaseError(f"{key} = {item!r} must map free parameters to initial values, "
                                f"e.g. {{{free[0].name}: {free[0].initial:g}}}")
        _unknown(f"{key}.", item, list(bounds))
        vals = {}
        for name, v in item.items():
            v = _parameter_value(f"{key}.{name}", name, v)
            lo, hi = bounds[name]
            if not lo <= v <= hi:
                raise cfg.CaseError(f"{key}.{name} = {v:g} is outside free.{name}.bounds [{lo:g}, {hi:g}]")
            vals[name] = v
        out.append(vals)
    return out


def _check_ipopt_options(key, options: dict):
    """IPOPT options are checked by building a one-variable NLP with them (milliseconds): an
    unknown name or a value of the wrong type is a CaseError naming the option, not a crash
    in the middle of the fit."""
    for name, value in options.items():
        if not isinstance(name, str) or not name:
            raise cfg.CaseError(f"{key}: option name {name!r} must be an IPOPT option name")
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise cfg.CaseError(f"{key}.{name} = {value!r} must be a number or a string")
        if isinstance(value, float) and not math.isfinite(value):
            raise cfg.CaseError(f"{key}.{name} = {value!r} must be finite")
        x = ca.SX.sym("x")
        try:
            with contextlib.redirect_stdout(_io.StringIO()):
                ca.nlpsol("check", "ipopt", {"x": x, "f": x * x},
                          {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", f"ipopt.{name}": value})
        except RuntimeError as err:
            last = [ln for ln in str(err).splitlines() if ln.strip()]
            why = re.sub(r"^.*?\.cpp:\d+:\s*", "", last[-1].strip()) if last else "refused by IPOPT"
            raise cfg.CaseError(f"{key}.{name} = {value!r} is not accepted by IPOPT ({why[:160]})") from None


def _points(block) -> tuple[list, str]:
    if not isinstance(block, dict) or not block:
        raise cfg.CaseError("data must give 'points' (a list of measured flows) and/or 'pouliquen' "
                            "(points sampled from Pouliquen's flow rule)")
    _unknown("data.", block, ("points", "pouliquen"))
    points, sources = [], []
    raw_points = block.get("points")
    if raw_points is not None and not isinstance(raw_points, list):
        raise cfg.CaseError(f"data.points = {raw_points!r} must be a list of measured points (mappings of "
                            "inclination_deg, H_over_d or holdup, U, U_sigma)")
    for j, p in enumerate(raw_points or []):
        points.append(_point(p, j))
    if block.get("points"):
        sources.append(f"{len(points)} measured point(s)")
    if "pouliquen" in block:
        pts = _pouliquen_points(block["pouliquen"])
        points += pts
        sources.append(f"{len(pts)} point(s) of Pouliquen's (1999) flow rule U/(gH)^1/2 = "
                       f"{ref.POULIQUEN_BETA} H/h_stop with Forterre & Pouliquen's (2003) h_stop "
                       "(kinetic_bvp.physics.reference), inside its range of validity H > h_stop")
    if not points:
        raise cfg.CaseError("data has no points")
    ids = [p.id for p in points]
    dup = {i for i in ids if ids.count(i) > 1}
    if dup:
        raise cfg.CaseError(f"data: point ids must be unique; repeated: {sorted(dup)}")
    return points, "; ".join(sources)


def _point(p, j) -> Point:
    key = f"data.points[{j}]"
    if not isinstance(p, dict):
        raise cfg.CaseError(f"{key} = {p!r} must be a mapping (inclination_deg, H_over_d or holdup, U, U_sigma)")
    _unknown(f"{key}.", p, POINT_KEYS)
    for k in ("inclination_deg", "U", "U_sigma"):
        if k not in p:
            raise cfg.CaseError(f"{key}: missing key '{k}'")
    incl = p["inclination_deg"]
    cfg._no_steady_solution("incline", "inclination_deg", incl)
    cfg._check_range(f"{key}.inclination_deg", incl, cfg.INCLINE_KEYS["inclination_deg"])
    U = _number(f"{key}.U", p["U"], positive=True)
    sU = _number(f"{key}.U_sigma", p["U_sigma"], positive=True)
    hold = H = sH = None
    if "holdup" in p:
        cfg._check_range(f"{key}.holdup", p["holdup"], cfg.INCLINE_KEYS["holdup"])
        hold = float(p["holdup"])
    if "H_over_d" in p:
        H = _number(f"{key}.H_over_d", p["H_over_d"], 1e-3, 1e4)
    if "H_sigma" in p:
        if H is None:
            raise cfg.CaseError(f"{key}.H_sigma is given without H_over_d")
        sH = _number(f"{key}.H_sigma", p["H_sigma"], positive=True, allow_zero=True)
    if hold is None and H is None:
        raise cfg.CaseError(f"{key}: give the flow depth H_over_d or the hold-up (holdup)")
    if hold is not None and H is not None and not sH:
        raise cfg.CaseError(f"{key}: with both holdup and H_over_d, give H_sigma > 0 (H is then an output "
                            "compared with the measurement)")
    pid = str(p.get("id", f"p{j}"))
    return Point(pid, float(incl), U, sU, hold, H, sH or None)


def _pouliquen_points(block) -> list:
    if not isinstance(block, dict):
        raise cfg.CaseError(f"data.pouliquen = {block!r} must be a mapping: inclination_deg: [...], "
                            "H_over_d: [...] or H_over_h_stop: [...], U_relative_sigma")
    _unknown("data.pouliquen.", block, POULIQUEN_KEYS)
    incls = block.get("inclination_deg")
    incls = incls if isinstance(incls, list) else [incls]
    if ("H_over_d" in block) == ("H_over_h_stop" in block):
        raise cfg.CaseError("data.pouliquen: give exactly one of H_over_d and H_over_h_stop (lists)")
    hkey = "H_over_d" if "H_over_d" in block else "H_over_h_stop"
    hs = block[hkey] if isinstance(block[hkey], list) else [block[hkey]]
    rel = _number("data.pouliquen.U_relative_sigma", block.get("U_relative_sigma", 0.05), 1e-6, 10.0)
    pts = []
    for a in incls:
        cfg._check_range("data.pouliquen.inclination_deg", a, cfg.INCLINE_KEYS["inclination_deg"])
        hstop = float(ref.h_stop_over_d(a))
        if not math.isfinite(hstop):
            raise cfg.CaseError(f"data.pouliquen.inclination_deg = {a!r} is outside the range of validity of "
                                f"the flow rule: h_stop is infinite at or below theta_1 = {ref.THETA1_DEG} deg")
        if a >= ref.THETA2_DEG:
            raise cfg.CaseError(f"data.pouliquen.inclination_deg = {a!r} is outside the range of validity of "
                                f"the flow rule: allowed ({ref.THETA1_DEG}, {ref.THETA2_DEG}) deg")
        for v in hs:
            v = _number(f"data.pouliquen.{hkey}", v, positive=True)
            H = v if hkey == "H_over_d" else v * hstop
            if not H > hstop:
                raise cfg.CaseError(f"data.pouliquen.{hkey} = {v:g} at {a:g} deg is outside the range of validity "
                                    f"of the flow rule: H/d = {H:.3g} is not above h_stop/d = {hstop:.3g}")
            U = float(ref.pouliquen_velocity(H, a))
            pts.append(Point(f"pouliquen_{a:g}deg_H{H:.4g}", float(a), U, rel * U, None, float(H), None))
    return pts


def load_fit_spec(path, overrides=()) -> FitSpec:
    """Read a fit file, apply ``key=value`` overrides (dotted keys reach into blocks), validate."""
    with cfg.in_file(path, "fit file"):
        return resolve_fit_spec(cfg.apply_overrides(cfg.load_yaml(path, "fit file"), overrides))


# ---------------------------------------------------------------------------
# Solving the cases at given parameters
# ---------------------------------------------------------------------------
def _chain_order(points: list) -> list:
    """(index, parent index or None): the points in the order of :func:`planner.nearest_tree`
    (distance: half the inclination difference in degrees plus |log| of the depth ratio), from
    the least inclined point of depth nearest 17 d, for warm starts."""
    def depth(p):
        return p.H if p.H is not None else p.holdup / 0.58

    def dist(a, b):
        return abs(a.inclination_deg - b.inclination_deg) / 2.0 + abs(math.log(depth(a) / depth(b)))

    n = len(points)
    first = min(range(n), key=lambda i: (points[i].inclination_deg, abs(math.log(depth(points[i]) / 17.0))))
    return planner.nearest_tree(n, lambda i, j: dist(points[i], points[j]), first)


def _solve_point(solver, spec: FitSpec, pt: Point, params: dict, warm, holdup=None, cold_fallback=True) -> Solution:
    """Solve one point at ``params``; where the depth is measured, Newton on the hold-up until H matches,
    from the hold-up ``H * (warm hold-up / warm H)`` (the warm case's mean volume fraction; 0.58 cold)."""
    t0 = time.perf_counter()
    if holdup is None:
        holdup = pt.holdup if pt.holdup is not None else pt.H * (warm.holdup / warm.H if warm is not None else 0.58)
    sol = None
    for _ in range(10):
        theta = spec.theta(pt, params, holdup)
        sol = solver.solve(theta, warm=warm, cold_fallback=cold_fallback or warm is None)
        if not sol.converged or not pt.holdup_free:
            break
        err = sol.H - pt.H
        if abs(err) <= spec.options["match_tol"] * pt.H:
            break
        _, J, _ = sens.theta_jacobian(sol)
        dH = J[0, HOLDUP_INDEX]
        step = -err / dH if dH > 0 else holdup * (pt.H / sol.H - 1.0)
        holdup = float(np.clip(holdup + step, 0.5 * holdup, 2.0 * holdup))
        warm = sol
    else:
        sol = Solution.failure(sol.theta, solver, Status.DEPTH_NOT_MATCHED,
                               f"the hold-up giving H/d = {pt.H:g} was not found in 10 Newton steps "
                               f"(last H/d = {sol.H:.6g})", time.perf_counter() - t0)
    sol.wall_time_s = time.perf_counter() - t0      # all the solves of this point
    return sol


def solve_points(solver, spec: FitSpec, params: dict, warm_from=None, holdups=None, echo=None,
                 label="", cold_fallback: bool = True, stop_at_failure: bool = False) -> list:
    """Verified solutions of every point at ``params`` (a Solution per point; failures included).

    Warm starts: ``warm_from[i]`` (the same point at other parameters) if given, else the
    nearest solved point (:func:`_chain_order`); a point whose continuation from its warm start
    fails is tried cold unless ``cold_fallback`` is False.  ``stop_at_failure``: after the first
    point without a verified solution the others are not tried (None in the list).
    """
    sols = [None] * len(spec.points)
    for i, parent in _chain_order(spec.points):
        pt = spec.points[i]
        warm = None
        if warm_from is not None and warm_from[i] is not None and warm_from[i].converged:
            warm = warm_from[i]
        elif parent is not None and sols[parent].converged:
            warm = sols[parent]
        try:
            sol = _solve_point(solver, spec, pt, params, warm, None if holdups is None else holdups[i],
                               cold_fallback)
        except Exception as err:  # one point's crash must not lose the others
            sol = Solution.failure(spec.theta(pt, params, pt.holdup or 1.0), solver, Status.SOLVER_ERROR,
                                   f"{type(err).__name__}: {err}", math.nan)
        sols[i] = sol
        if stop_at_failure and not sol.converged:
            break
        if echo:
            echo(f"  {label}{pt.id}: {sol.outcome}"
                 + (f" H/d = {sol.H:.5g} U = {sol.U:.5g} (hold-up {sol.holdup:.5g}, {sol.wall_time_s:.2f} s)"
                    if sol.converged else f": {sol.message}"))
    return sols


# ---------------------------------------------------------------------------
# Cases on fixed meshes: the reduced-space (Levenberg-Marquardt) steps
# ---------------------------------------------------------------------------
@dataclass
class CaseState:
    """A case solved on a fixed mesh (solver states): its solution, parameters, and IFT sensitivities.

    ``p`` holds the unknowns of the case's collocation system: [H] on one mesh (smoothed switches),
    or with exact interfaces (the default) the stacked problem's [H, interface heights, base
    unknowns] for the segments ``labels`` (:mod:`kinetic_bvp.scenes.incline.exact`), with the base
    pinned at the switch if ``pinned``.  The topology is fixed while the case is re-solved on its
    mesh; a solve that leaves it (:func:`same_topology`) is a failed solve."""

    fun: MeshFunction
    p: np.ndarray
    theta: np.ndarray
    holdup: float
    vals: np.ndarray = None
    J: np.ndarray = None
    labels: tuple = None
    pinned: bool = False

    @property
    def H(self) -> float:
        return float(self.p[0])

    @property
    def item(self):
        return self.vals, self.J

    @property
    def stacked(self):
        """The :class:`~kinetic_bvp.scenes.incline.exact.Stacked` of an exact-interface state (else None)."""
        return None if self.labels is None else Stacked(self.labels, self.fun, self.p, None, None, self.pinned)

    def moved(self, fun, p, theta, holdup, vals=None, J=None) -> "CaseState":
        """The same system (topology) at another solution."""
        return replace(self, fun=fun, p=np.asarray(p, float), theta=np.asarray(theta, float), holdup=holdup,
                       vals=vals, J=J)


def system(solver, state: CaseState):
    """The :class:`~kinetic_bvp.bvp.newton.Workspace` of a state: the solver's own (one mesh) or the
    stacked problem of its segments."""
    return solver.workspace if state.labels is None else solver.interfaces.workspace(state.labels, state.pinned)


def state_of(sol: Solution) -> CaseState:
    """The :class:`CaseState` of a verified solution (its stacked system with exact interfaces)."""
    sk = sol.stats.get("stacked") if sol.segments is not None else None
    if sol.segments is not None and sk is None:
        raise ValueError("an exact-interface solution loaded from disk has no stacked system; solve it again")
    if sk is None:
        return CaseState(sol.fun, np.array([sol.H]), np.asarray(sol.theta, float), sol.holdup)
    return CaseState(sk.fun, np.asarray(sk.p, float), np.asarray(sol.theta, float), sol.holdup,
                     labels=tuple(sk.labels), pinned=bool(sk.pinned))


def same_topology(solver, state: CaseState) -> bool:
    """A stacked solution still has the segments of its system: interfaces ordered inside (0, 1),
    base unknowns in [0, 1], and no switch crossing inside a segment."""
    if state.labels is None:
        return True
    m = len(state.labels)
    p = np.asarray(state.p, float)
    if not (np.all(np.isfinite(p)) and np.all((p[m:] >= 0) & (p[m:] <= 1))):
        return False
    labels, _, _, _ = exact.stacked_topology(solver, state.fun, p, state.theta, state.pinned)
    return labels == tuple(state.labels)


def case_states(solver, spec: FitSpec, sols: list) -> list:
    """:class:`CaseState` of verified solutions, on their own meshes or (``fit.intervals``) a mesh of N intervals."""
    N = spec.options["intervals"]
    out = []
    for sol in sols:
        st = state_of(sol)
        fun, p = st.fun, st.p
        if N and N != fun.N:
            ws = system(solver, st)
            mesh = equidistribute(fun.mesh, _defect(ws, fun, p, st.theta), solver.numerics.degree + 1, N)
            fun, p, info = ws.solve_on_mesh(st.theta, mesh, fun, p, method="newton")
            if not info["success"]:
                raise RuntimeError(f"a start solution could not be moved to a mesh of {N} intervals "
                                   f"({info['status']}); use fit.intervals: 0 or more intervals")
        st = st.moved(fun, p, st.theta, st.holdup)
        vals, J, _ = sens.mesh_jacobian(solver, fun, st.H, st.theta, st.stacked)
        out.append(st.moved(fun, p, st.theta, st.holdup, vals, J))
    return out


def _defect(ws, fun, p, theta):
    """Relative defect per interval of ``fun`` for the system ``ws`` (state scales from its nodes)."""
    xs = np.maximum(np.max(np.abs(fun.node_values()), axis=1), 1e-2)
    return relative_defect(fun, lambda X: ws.rhs(X, p, theta), xs)[0]


def _solve_on_state(solver, theta, state: CaseState, holdup: float):
    """The case at theta (its hold-up ``holdup``) from ``state``: Newton on its mesh and system from
    the tangent predictor, as a :class:`CaseState` without sensitivities (None on failure).  With exact interfaces, a
    solve that leaves the state's segments (a thin layer vanishing, a new crossing) is followed
    instead in the exact model from the state (:meth:`InclineSolver.continue_exact`, which
    changes the topology on the way); the returned state then has the new segments and mesh."""
    ws = system(solver, state)
    start, pg = tangent_predictor(ws, state.fun, state.p, state.theta, theta)
    fun, p, st = ws.solve_on_mesh(theta, state.fun.mesh, start, pg, method="newton")
    new = state.moved(fun, p, theta, holdup)
    if st["success"] and same_topology(solver, new):
        return new
    if state.labels is None:
        return None
    sol = exact.stacked_solution(solver, state.theta, state.labels, state.fun, state.p, state.pinned, {})
    out, _ = solver.continue_exact(sol, theta)
    return None if out is None else state_of(out)


def refresh_mesh(solver, state: CaseState, factor: float = 10.0, max_intervals: int | None = None):
    """Keep a state's mesh fitted to its solution as the parameters move: if the defect exceeds
    ``factor`` x ``numerics.defect_tol``, equidistribute it on the same N, then on 2N, re-solving by
    Newton at the same parameters.  Returns (fun, p) (unchanged if the mesh is still good)."""
    ws = system(solver, state)

    def newton(mesh, frm, pf):
        return ws.solve_on_mesh(state.theta, mesh, frm, pf, method="newton")
    fun, p, _ = refit((state.fun, np.asarray(state.p, float), None),
                      lambda f, pp, info: _defect(ws, f, pp, state.theta), newton,
                      factor * solver.numerics.defect_tol, solver.numerics.degree + 1, (1, 2, 4),
                      max_intervals or solver.numerics.max_intervals)
    return fun, np.asarray(p, float)


def solve_state(solver, spec: FitSpec, pt: Point, params: dict, state: CaseState, holdup: float):
    """The case at ``params`` from ``state``; a point with its depth imposed gets the hold-up
    that gives its H (Newton on the hold-up, dH/d(hold-up) from the IFT sensitivities).  None on failure."""
    theta = spec.theta(pt, params, holdup)
    new = _solve_on_state(solver, theta, state, holdup)
    for _ in range(8):
        if new is None:
            return None
        vals, J, _ = sens.mesh_jacobian(solver, new.fun, new.H, theta, new.stacked)
        if pt.mode != "depth" or abs(new.H - pt.H) <= 1e-11 * pt.H:
            return new.moved(new.fun, new.p, theta, holdup, vals, J)
        holdup = holdup - (new.H - pt.H) / J[0, HOLDUP_INDEX]
        theta = spec.theta(pt, params, holdup)
        new = _solve_on_state(solver, theta, new, holdup)
    return None


def _trial(solver, spec: FitSpec, states: list, params: dict, full, names, nuis):
    """Every case at params + step (clipped to the bounds); stops at the first case that fails."""
    trial = dict(params)
    for k, f in enumerate(spec.free):
        trial[f.name] = float(np.clip(params[f.name] + full[k], f.lower, f.upper))
    dbeta = np.array([trial[f.name] - params[f.name] for f in spec.free])
    idx = [mdl.PARAMETER_NAMES.index(n) for n in names]
    new = []
    for i, (pt, st) in enumerate(zip(spec.points, states)):
        hold = st.holdup
        if i in nuis:
            hold = max(0.1, hold + full[len(names) + nuis.index(i)])
        elif pt.mode == "depth":       # predicted hold-up at the same depth
            dH = st.J[0]
            hold = max(0.1, hold - float(dH[idx] @ dbeta) / dH[HOLDUP_INDEX])
        try:
            s2 = solve_state(solver, spec, pt, trial, st, hold)
        except (ValueError, RuntimeError):
            s2 = None
        if s2 is None:
            break
        new.append(s2)
    return trial, new


def reduced_gauss_newton(solver, spec: FitSpec, states: list, params: dict, echo=None, max_iter: int = 40,
                         handover: float = 1.0):
    """Levenberg-Marquardt steps on the free parameters, every case re-solved on its fixed mesh at each trial.

    The globalisation of the fit: every iterate is a set of solved collocation systems (a feasible
    point of the joint NLP), the step is the damped Gauss-Newton step of the reduced problem with the
    Jacobian from the IFT sensitivities, and a trial is accepted only if chi^2 decreases.  Stops when
    the undamped Gauss-Newton step is below ``handover`` standard deviations of every parameter
    (the joint NLP is then solved by IPOPT from a point inside its region of fast convergence), or
    when no step decreases chi^2.  Parameters on a bound with the gradient pointing out stay there.
    Returns (params, states, info).
    """
    names = [f.name for f in spec.free]
    nuis = [i for i, p in enumerate(spec.points) if p.mode == "depth_uncertain"]
    lam, history = 1e-2, []
    params = dict(params)
    r, A, _, _ = residual_system(spec, [s.item for s in states], names)
    chi2 = float(r @ r)
    status = "iteration limit"
    for it in range(max_iter):
        g = A.T @ r
        active = set()
        for k, f in enumerate(spec.free):
            v = params[f.name]
            if (v <= f.lower + 1e-12 * f.scale and g[k] > 0) or (v >= f.upper - 1e-12 * f.scale and g[k] < 0):
                active.add(k)
        cols = [k for k in range(A.shape[1]) if k not in active]
        if not cols:
            status = "every parameter on a bound"
            break
        Ac = A[:, cols]
        M = Ac.T @ Ac
        gc = Ac.T @ r
        try:
            C = np.linalg.inv(M)
            step = -C @ gc
            var = np.diag(C)
            if not (np.all(np.isfinite(var)) and np.all(var > 0)):
                # M singular to rounding (parameters not identifiable from these data): its computed
                # inverse has no meaning (a negative "variance" here); the damped step goes on
                raise np.linalg.LinAlgError("singular normal matrix")
            ratio = max((abs(step[j]) / math.sqrt(var[j]) for j, k in enumerate(cols) if k < len(names)),
                        default=0.0)
        except np.linalg.LinAlgError:
            ratio = math.inf
        if ratio <= handover:
            status = f"Gauss-Newton step below {handover:g} standard deviation(s)"
            break
        D = np.diag(np.maximum(np.diag(M), 1e-300))
        accepted = False
        while lam < 1e10:
            try:
                d = np.linalg.solve(M + lam * D, -gc)
            except np.linalg.LinAlgError:
                lam *= 4.0
                continue
            full = np.zeros(A.shape[1])
            full[cols] = d
            # a step some case cannot follow on its mesh is shortened along the same direction
            # (the inner solves' radius of convergence, not the model of chi^2, limits it)
            for frac in (1.0, 0.5, 0.25, 0.125):
                trial, new = _trial(solver, spec, states, params, frac * full, names, nuis)
                if len(new) == len(states):
                    break
            ok = len(new) == len(states)
            if ok:
                r2, A2, _, _ = residual_system(spec, [s.item for s in new], names)
                chi2_2 = float(r2 @ r2)
                ok = chi2_2 < chi2
            history.append({"lambda": lam, "accepted": bool(ok), "chi2": chi2_2 if ok else None,
                            "parameters": trial})
            if ok:
                # keep the meshes fitted to the moving solutions (the chi^2 of the next step is
                # measured on the refreshed meshes)
                for i, (pt, st) in enumerate(zip(spec.points, new)):
                    fun, p = refresh_mesh(solver, st)
                    if fun is not st.fun:
                        s3 = solve_state(solver, spec, pt, trial, st.moved(fun, p, st.theta, st.holdup),
                                         st.holdup)
                        if s3 is not None:
                            new[i] = s3
                r2, A2, _, _ = residual_system(spec, [s.item for s in new], names)
                params, states, r, A, chi2 = trial, new, r2, A2, float(r2 @ r2)
                lam = max(lam / 3.0, 1e-9)
                accepted = True
                if echo:
                    echo(f"  step {it + 1}: chi2 = {chi2:.6g}, " + _params_text({n: params[n] for n in names}))
                break
            lam *= 4.0
        if not accepted:
            status = "no step decreases chi2 (damping limit)"
            break
    return params, states, {"status": status, "chi2": chi2, "steps": len([h for h in history if h["accepted"]]),
                            "trials": len(history)}


# ---------------------------------------------------------------------------
# The simultaneous NLP
# ---------------------------------------------------------------------------
class FitNLP:
    """One NLP holding the collocation systems of all cases (see the module docstring)."""

    def __init__(self, solver, spec: FitSpec, states: list, params: dict):
        """``states``: a :class:`CaseState` per point (solutions on their fit meshes) at ``params``."""
        t0 = time.perf_counter()
        self.solver, self.spec = solver, spec
        nfree = len(spec.free)
        self.b = ca.MX.sym("beta_scaled", nfree)
        beta = {f.name: self.b[k] * f.scale for k, f in enumerate(spec.free)}
        x, x0, lbx, ubx, g, self.cases = [], [], [], [], [], []
        model, data, sigma, self.log_target = [], [], [], []
        transformed = solver.numerics.transformed
        for pt, sol in zip(spec.points, states):
            fun = sol.fun
            col = system(solver, sol).collocation(fun.N)
            nodes = fun.node_values()
            xs, ps = col.scales(nodes, sol.p, solver.workspace.policy.scale_floor)
            h = np.diff(fun.mesh)
            w = ca.MX.sym(f"w_{pt.id}", col.n_w)
            w0 = col.encode(nodes, sol.p, xs, ps)
            seg0 = np.array(ca.Function("s", [w], [sens.velocity_segments(col, w, h, xs, ps)])(w0)).ravel()
            Us = max(abs(float(seg0.sum())), 1e-6)
            c = ca.MX.sym(f"U_{pt.id}", col.N)           # running integral of u / Us over the intervals
            theta = [ca.MX(v) for v in sol.theta]
            for k, f in enumerate(spec.free):
                theta[mdl.PARAMETER_NAMES.index(f.name)] = beta[f.name]
            hold0 = sol.holdup
            a = None
            if pt.holdup_free:
                a = ca.MX.sym(f"a_{pt.id}")
                theta[HOLDUP_INDEX] = a * hold0
            P = ca.vertcat(ca.vertcat(*theta), ca.DM(h), ca.DM(xs), ca.DM(ps))
            g.append(col.g_fun(w, P) * ca.DM(self._row_scale(col, h)))
            seg = sens.velocity_segments(col, w, h, xs, ps).T / Us
            g.append(c - ca.vertcat(0, c[:-1]) - seg)
            iH = col.N * col.block + col.bvp.n_x
            Hsym = w[iH] * ps[0]
            if pt.holdup_free and not pt.H_residual:
                g.append(Hsym / pt.H - 1.0)
            U = Us * c[-1]
            model.append(U)
            data.append(pt.U)
            sigma.append(pt.U_sigma)
            self.log_target.append(True)
            if pt.H_residual:
                model.append(Hsym)
                data.append(pt.H)
                sigma.append(pt.H_sigma)
                self.log_target.append(False)
            lb, ub = col.bounds(xs, ps)
            if transformed:                     # the physical states need their bounds (G singular at 0.60)
                n_free = col.n_w - (col.bvp.n_p - 1)     # the interfaces and base unknowns keep theirs
                lb[:n_free], ub[:n_free] = -np.inf, np.inf
            x += [w, c]
            x0 += [w0, np.cumsum(seg0) / Us]
            lbx += [lb, np.full(col.N, -np.inf)]
            ubx += [ub, np.full(col.N, np.inf)]
            if a is not None:
                x.append(a)
                x0.append([1.0])
                lbx.append([0.1 / hold0])
                ubx.append([1000.0 / hold0])
            self.cases.append({"col": col, "mesh": fun.mesh, "xs": xs, "ps": ps, "w": w, "c": c, "a": a,
                               "hold0": hold0, "Us": Us, "U": U, "H": Hsym, "state": sol})
        x.append(self.b)
        x0.append([params[f.name] / f.scale for f in spec.free])
        lbx.append([f.lower / f.scale for f in spec.free])
        ubx.append([f.upper / f.scale for f in spec.free])
        self.x = ca.vertcat(*x)
        self.x0 = np.concatenate([np.ravel(v) for v in x0])
        self.lbx = np.concatenate([np.ravel(v) for v in lbx])
        self.ubx = np.concatenate([np.ravel(v) for v in ubx])
        self.g = ca.vertcat(*g)
        # the targets of the residuals are an NLP parameter: the data, or a point on the
        # homotopy from the start's own values to the data (see solve)
        self.target = ca.MX.sym("target", len(data))
        self.sigma = np.array(sigma)
        self.data = np.array(data)
        self.log_target = np.array(self.log_target)
        self.model = ca.vertcat(*model)
        self.r = (self.model - self.target) / ca.DM(self.sigma)
        self.model_fun = ca.Function("model", [self.x], [self.model])
        self.model0 = np.array(self.model_fun(self.x0)).ravel()
        r0 = (self.model0 - self.data) / self.sigma
        self.f0 = 0.5 * float(r0 @ r0)
        self.fscale = max(self.f0, 1.0)
        f = 0.5 * ca.sumsqr(self.r) / self.fscale
        opts = {"print_time": False, "ipopt.print_level": spec.options.get("print_level", 0), "ipopt.sb": "yes",
                "ipopt.tol": spec.options["tol"], "ipopt.constr_viol_tol": 1e-9,
                "ipopt.max_iter": (spec.options["stage_max_iter"] if spec.options["approach"] == "homotopy"
                                   else spec.options["max_iter"]), "ipopt.mumps_scaling": 0,
                "ipopt.max_wall_time": float(solver.numerics.time_limit_s)}
        opts.update({f"ipopt.{k}": v for k, v in spec.options["ipopt"].items()})
        if spec.options["hessian"] == "gauss-newton":
            lam_f = ca.MX.sym("lam_f")
            lam_g = ca.MX.sym("lam_g", self.g.numel())
            Jr = ca.jacobian(self.r, self.x)
            Hgn = ca.triu(ca.mtimes(Jr.T, Jr)) * (lam_f / self.fscale)
            opts["hess_lag"] = ca.Function("gauss_newton_hessian", [self.x, self.target, lam_f, lam_g], [Hgn],
                                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        self.nlpsol = ca.nlpsol("fit", "ipopt", {"x": self.x, "p": self.target, "f": f, "g": self.g}, opts)
        self.build_time = time.perf_counter() - t0

    @staticmethod
    def _row_scale(col, h):
        """Collocation rows times their interval length (the solver divides them by it)."""
        d = np.ones(col.n_g)
        for k, (kind, _, i, _) in enumerate(col.row_labels()):
            if kind == "collocation":
                d[k] = h[i]
        return d

    def targets(self, s: float) -> np.ndarray:
        """Homotopy of the residual targets: the start's own values (s = 0) to the data (s = 1);
        geometric for U (positive), linear for H."""
        geo = self.model0 ** (1.0 - s) * self.data ** s
        lin = self.model0 + s * (self.data - self.model0)
        out = np.where(self.log_target & (self.model0 > 0), geo, lin)
        return self.data.copy() if s >= 1.0 else out

    def solve(self, homotopy: bool = True) -> dict:
        """IPOPT on the NLP, by a homotopy in the data if a direct solve fails.

        The first attempt goes to the data at once.  An attempt that IPOPT does not finish in
        ``fit.stage_max_iter`` iterations is rejected and the step in the homotopy parameter s is
        halved (targets between the start's own values and the data); after a success the step
        grows again, each stage starting from the last solution.  The NLP is the same throughout;
        only its targets (an NLP parameter) move.  The last stage is the fit to the data.
        """
        t0 = time.perf_counter()
        captured = _io.StringIO()
        quiet = self.spec.options.get("print_level", 0) == 0
        max_total = self.spec.options["max_iter"]
        x, lam_g, lam_x, x_last = self.x0, None, None, self.x0
        s, ds, total, stages, status, ok = 0.0, 1.0, 0, [], "not run", False
        with (contextlib.redirect_stdout(captured) if quiet else contextlib.nullcontext()), \
                (contextlib.redirect_stderr(captured) if quiet else contextlib.nullcontext()):
            while s < 1.0 and total < max_total and ds >= 1.0 / 64 and (homotopy or not stages):
                s_try = min(1.0, s + ds)
                args = {"x0": x, "p": self.targets(s_try), "lbx": self.lbx, "ubx": self.ubx, "lbg": 0, "ubg": 0}
                if lam_g is not None:
                    args.update(lam_g0=lam_g, lam_x0=lam_x)
                try:
                    res = self.nlpsol(**args)
                    x_last = np.array(res["x"]).ravel()
                    st = self.nlpsol.stats()
                    ok = bool(st.get("success", False))
                    status = st.get("return_status", "?")
                    iters = int(st.get("iter_count", 0))
                except RuntimeError as err:
                    ok, status, iters = False, f"error: {str(err).strip().splitlines()[-1][:200]}", 0
                total += iters
                stages.append({"s": s_try, "status": status, "iterations": iters})
                if ok:
                    x = np.array(res["x"]).ravel()
                    lam_g, lam_x = np.array(res["lam_g"]).ravel(), np.array(res["lam_x"]).ravel()
                    s = s_try
                    ds = min(1.0, 2.0 * ds) if iters <= self.spec.options["stage_max_iter"] // 2 else ds
                else:
                    ds *= 0.5
        success = ok and s >= 1.0
        if not success and s < 1.0:
            status = (f"{status} (homotopy in the data reached s = {s:.3g} of 1"
                      + (f", iteration limit {max_total}" if total >= max_total else
                         ", step below 1/64" if homotopy else ", no homotopy") + ")")
        model = np.array(self.model_fun(x)).ravel()
        r = (model - self.data) / self.sigma
        # the parameters: the solution's, or IPOPT's last iterate if it failed
        b = np.array(ca.Function("b", [self.x], [self.b])(x if success else x_last)).ravel()
        beta = {f.name: float(b[k] * f.scale) for k, f in enumerate(self.spec.free)}
        cases = []
        for cs in self.cases:
            wfun = ca.Function("w", [self.x], [cs["w"], cs["a"] if cs["a"] is not None else ca.MX(1.0), cs["U"]])
            w, a, U = (np.array(v).ravel() for v in wfun(x))
            f, p = cs["col"].decode(w, cs["mesh"], cs["xs"], cs["ps"])
            cases.append({"fun": f, "p": np.asarray(p, float), "labels": cs["state"].labels,
                          "pinned": cs["state"].pinned,
                          "H": float(p[0]), "holdup": float(a[0] * cs["hold0"]), "U": float(U[0])})
        return {"success": success, "status": status, "iterations": total, "stages": stages,
                "wall_time_s": time.perf_counter() - t0, "params": beta, "cases": cases,
                "residuals": r, "objective": 0.5 * float(r @ r), "log": captured.getvalue()[-2000:]}


# ---------------------------------------------------------------------------
# Uncertainty
# ---------------------------------------------------------------------------
def residual_system(spec: FitSpec, items: list, names: list):
    """Weighted residuals r and their Jacobian A = dr/d(free parameters ``names``, nuisance hold-ups).

    ``items[i]`` = (values, J) of point i: values = (H, U, q) and J = d(values)/d(theta) from
    CasADi's implicit-function-theorem sensitivities (:func:`kinetic_bvp.scenes.incline.sensitivity.mesh_jacobian`).
    A point with its depth imposed has the hold-up eliminated (dU/dbeta at fixed H); a point with
    an uncertain depth carries its hold-up as a nuisance column.  Returns (r, A, row labels, column labels).
    """
    idx = [mdl.PARAMETER_NAMES.index(n) for n in names]
    nuis = [i for i, p in enumerate(spec.points) if p.mode == "depth_uncertain"]
    ncol = len(names) + len(nuis)
    rows, res, labels = [], [], []
    for i, (pt, (vals, J)) in enumerate(zip(spec.points, items)):
        H, U = vals[0], vals[1]
        dH, dU = J[0], J[1]
        if pt.mode == "depth":
            dU = dU - dU[HOLDUP_INDEX] * dH / dH[HOLDUP_INDEX]

        def add(dq, resid, sigma, what):
            row = np.zeros(ncol)
            row[:len(names)] = dq[idx]
            if i in nuis:
                row[len(names) + nuis.index(i)] = dq[HOLDUP_INDEX]
            rows.append(row / sigma)
            res.append(resid / sigma)
            labels.append(f"{pt.id}: {what}")
        add(dU, U - pt.U, pt.U_sigma, "U")
        if pt.H_residual:
            add(dH, H - pt.H, pt.H_sigma, "H")
    cols = list(names) + [f"holdup of {spec.points[i].id}" for i in nuis]
    return np.array(res), np.array(rows).reshape(len(rows), ncol), labels, cols


def residual_jacobian(spec: FitSpec, sols: list, names: list):
    """:func:`residual_system` at verified solutions (one :class:`Solution` per point)."""
    return residual_system(spec, [sens.theta_jacobian(s)[:2] for s in sols], names)


def covariance(r, A, n_params):
    """Gauss-Newton covariance of the first ``n_params`` columns; returns a dict (NaN if not identifiable)."""
    n_res, ncol = A.shape
    out = {"n_residuals": int(n_res), "n_unknowns": int(ncol), "dof": int(n_res - ncol),
           "chi2": float(r @ r)}
    M = A.T @ A
    s = np.linalg.svd(A, compute_uv=False) if A.size else np.array([])
    # fewer residuals than unknowns: A has ncol - n_res zero singular values that the thin SVD omits
    cond = float(s[0] / s[-1]) if s.size and s.size == ncol and s[-1] > 0 else math.inf
    out["condition_number"] = cond
    if ncol == 0:
        out.update({"covariance": np.zeros((0, 0)), "identifiable": True})
        return out
    if not math.isfinite(cond) or cond > 1e10 or n_res < ncol:
        out.update({"covariance": np.full((n_params, n_params), np.nan), "identifiable": False})
        return out
    C = np.linalg.inv(M)
    out["covariance"] = C[:n_params, :n_params]
    out["identifiable"] = True
    out["gauss_newton_step"] = (-C @ (A.T @ r))[:n_params]
    return out


# ---------------------------------------------------------------------------
# Figure
# ---------------------------------------------------------------------------
def fit_figure(result: dict, spec: FitSpec, path):
    """U against H for each inclination: data, the fitted model and the comparison parameters; and errors."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 5.2), gridspec_kw={"width_ratios": [1.5, 1]})
    rows = result["points"]
    incls = sorted({p["inclination_deg"] for p in rows})
    colors = plt.get_cmap("viridis")(np.linspace(0.0, 0.85, max(len(incls), 1)))
    pouliquen = "pouliquen" in (spec.raw.get("data") or {})
    for a, col in zip(incls, colors):
        pr = sorted([p for p in rows if p["inclination_deg"] == a], key=lambda p: p["H_data"] or p["H_fit"] or 0)
        Hd = [p["H_data"] if p["H_data"] is not None else p["H_fit"] for p in pr]
        ax.errorbar(Hd, [p["U_data"] for p in pr], yerr=[p["U_sigma"] for p in pr], fmt="o", color=col,
                    ms=6, capsize=2, label=f"{a:g} deg: data")
        if pouliquen:
            hs = float(ref.h_stop_over_d(a))
            Hg = np.linspace(max(hs * 1.02, 0.8 * min(Hd)), 1.1 * max(Hd), 100)
            ax.plot(Hg, ref.pouliquen_velocity(Hg, a), ":", color=col, lw=1)
        fitted = [(p["H_fit"], p["U_fit"]) for p in pr if p["U_fit"] is not None]
        if fitted:
            ax.plot(*zip(*fitted), "-", color=col, lw=2, marker="s", ms=4, mfc="white")
        cmp_ = [(p["H_compare"], p["U_compare"]) for p in pr if p.get("U_compare") is not None]
        if cmp_:
            ax.plot(*zip(*cmp_), "--", color=col, lw=1, marker="^", ms=4, mfc="white")
    ax.plot([], [], "k-", marker="s", mfc="white", label="model, fitted parameters")
    if result.get("compare"):
        ax.plot([], [], "k--", marker="^", mfc="white", label="model, " + _params_text(result["compare"]["parameters"]))
    if pouliquen:
        ax.plot([], [], "k:", label="Pouliquen's flow rule (H > h_stop)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    from matplotlib.ticker import ScalarFormatter
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(ScalarFormatter())
        axis.set_minor_formatter(ScalarFormatter())
        axis.get_minor_formatter().set_scientific(False)
    ax.tick_params(which="minor", labelsize=7)
    ax.set_xlabel("H / d")
    ax.set_ylabel("U / (g d)$^{1/2}$")
    ax.legend(fontsize=7, loc="upper left")
    fp = result.get("parameters") or {}
    ax.set_title("fit: " + ", ".join(f"{k} = {v['value']:.4g}" + (f" ± {v['std']:.2g}" if v.get("std") is not None
                                                                   else "") for k, v in fp.items()), fontsize=9)
    x = np.arange(len(rows))
    ef = [p["rel_error_U_fit"] if p["rel_error_U_fit"] is not None else np.nan for p in rows]
    ax2.bar(x - 0.2, ef, 0.4, label=f"fitted (RMS {_pct(result.get('rms_rel_error_U_fit'))})", color="C0")
    if result.get("compare"):
        ec = [p["rel_error_U_compare"] if p.get("rel_error_U_compare") is not None else np.nan for p in rows]
        ax2.bar(x + 0.2, ec, 0.4, label=f"comparison (RMS {_pct(result['compare'].get('rms_rel_error_U'))})",
                color="C1")
    ax2.axhline(0, color="k", lw=0.5)
    ax2.set_xticks(x)
    ax2.set_xticklabels([f"{p['inclination_deg']:g}°\n{(p['H_data'] or p['H_fit'] or 0):.3g}" for p in rows],
                        fontsize=7)
    ax2.set_xlabel("point (inclination, H/d)")
    ax2.set_ylabel("U_model / U_data - 1")
    ax2.legend(fontsize=8)
    ax2.set_title(f"outcome: {result['outcome']}", fontsize=9)
    fig.tight_layout()
    io.atomic_savefig(fig, path, dpi=120)
    plt.close(fig)
    return Path(path)


def _pct(v):
    return "n/a" if v is None else f"{100 * v:.1f}%"


def _params_text(p: dict) -> str:
    names = {"restitution": "e", "chain_constant": "c", "bumpiness": "psi", "top_pressure": "p_top",
             "top_flux_coefficient": "k41"}
    return ", ".join(f"{names.get(k, k)} = {v:.3g}" for k, v in p.items())


# ---------------------------------------------------------------------------
# The whole fit
# ---------------------------------------------------------------------------
def _rms_rel(sols, spec):
    e = [s.U / p.U - 1.0 for s, p in zip(sols, spec.points) if s is not None and s.converged]
    return float(np.sqrt(np.mean(np.square(e)))) if e and len(e) == len(spec.points) else None


def _case_record(sol):
    return {"outcome": sol.outcome, "converged": bool(sol.converged), "message": sol.message,
            "mesh_intervals": int(sol.fun.N) if sol.fun is not None else None,
            "wall_time_s": _num(sol.wall_time_s)}


def _at_bounds(spec: FitSpec, params: dict) -> dict:
    out = {}
    tol = spec.options["bound_tol"]
    for f in spec.free:
        v, span = params[f.name], f.upper - f.lower
        if v - f.lower <= tol * span:
            out[f.name] = "lower"
        elif f.upper - v <= tol * span:
            out[f.name] = "upper"
    return out


def _resolve_fitted(solver, spec, fitted, res, warm_sols, echo):
    """Every case at the fitted parameters by the normal solver path (continuation from the NLP's
    solution, refinement, verification); a case that fails is tried again from ``warm_sols``.
    With exact interfaces the NLP's stacked solution is refined in the exact model
    (:meth:`InclineSolver.continue_exact`, which also reads its segments again)."""
    final = []
    for i, (pt, cs) in enumerate(zip(spec.points, res["cases"])):
        theta = spec.theta(pt, fitted, cs["holdup"])
        try:
            if cs["labels"] is None:
                warm = Solution.from_mesh(theta, cs["fun"], cs["H"], solver, {"status": "fit NLP"})
                sol = solver.solve(theta, warm=warm, cold_fallback=False)
            else:
                warm = exact.stacked_solution(solver, theta, cs["labels"], cs["fun"], cs["p"], cs["pinned"],
                                              {"status": "fit NLP"})
                sol, _ = solver.continue_exact(warm, theta)
                sol = sol or Solution.failure(theta, solver, Status.CONTINUATION_FAILED,
                                              "the fit NLP's solution did not refine", 0.0)
            if not sol.converged:
                sol = solver.solve(theta, warm=warm_sols[i], cold_fallback=True)
        except Exception as err:  # one case's crash must not lose the others
            sol = Solution.failure(theta, solver, Status.SOLVER_ERROR, f"{type(err).__name__}: {err}", math.nan)
        final.append(sol)
        echo(f"  fitted {pt.id}: {sol.outcome}" + (f" H/d = {sol.H:.6g} U = {sol.U:.6g} (NLP: {cs['U']:.6g})"
                                                  if sol.converged else f": {sol.message}"))
    return final


def _radical_inverse(k: int, base: int) -> float:
    """The k-th point of van der Corput's sequence in ``base`` (k >= 1)."""
    out, f = 0.0, 1.0 / base
    while k:
        k, r = divmod(k, base)
        out += r * f
        f /= base
    return out


HALTON_BASES = (2, 3, 5, 7, 11)      # one per free parameter (at most five: FREE_PARAMETERS)


def start_values(spec: FitSpec) -> list:
    """The parameters of the starts of a fit (``fit.starts``): the initial values, then either the
    listed ones or, for a count n, the points 1 .. n - 1 of the Halton sequence (bases 2, 3, 5, 7,
    11, one per free parameter, in the order of ``free``) on the box of the bounds: deterministic,
    and spread over the whole box."""
    starts = spec.options["starts"]
    out = [spec.parameters()]
    if isinstance(starts, list):
        return out + [spec.parameters(v) for v in starts]
    for k in range(1, int(starts)):
        out.append(spec.parameters({f.name: f.lower + _radical_inverse(k, b) * (f.upper - f.lower)
                                    for f, b in zip(spec.free, HALTON_BASES)}))
    return out


def multistart(solver, spec: FitSpec, init_sols: list, echo) -> tuple:
    """Levenberg-Marquardt from each start of :func:`start_values` (``fit.starts`` of them).

    Every case is solved at a start's parameters by continuation from its solution at the initial
    values (``init_sols``; no cold start); a start where some case has no verified solution is
    recorded and skipped at that case (where no steady flow is reachable, a failed continuation
    costs 10-100 s).
    Returns (records, best) with best = (params, states, lm info) of the lowest chi^2 reached, the
    run the fit goes on from (IPOPT on the joint NLP, verification)."""
    opt = spec.options
    names = [f.name for f in spec.free]
    records, best = [], None
    for k, params0 in enumerate(start_values(spec)):
        ts = time.perf_counter()
        rec = {"start": k, "initial": {n: params0[n] for n in names}}
        echo(f"start {k}: " + _params_text(rec["initial"]))
        sols = init_sols if k == 0 else solve_points(solver, spec, params0, warm_from=init_sols,
                                                     cold_fallback=False, stop_at_failure=True)
        bad = [(p, s) for p, s in zip(spec.points, sols) if s is not None and not s.converged]
        if bad:
            p, s = bad[0]
            rec.update(reached=False, outcome=Status.NO_START, wall_time_s=time.perf_counter() - ts,
                       message=f"{p.id} has no verified solution here ({s.outcome}: {s.message})")
            echo(f"  skipped: {rec['message']}")
            records.append(rec)
            continue
        params, states, lm = reduced_gauss_newton(solver, spec, case_states(solver, spec, sols), params0,
                                                  max_iter=opt["lm_max_iter"], handover=opt["handover"])
        rec.update(reached=True, parameters={n: params[n] for n in names}, chi2=lm["chi2"],
                   status=lm["status"], steps=lm["steps"], at_bound=sorted(_at_bounds(spec, params)),
                   wall_time_s=time.perf_counter() - ts)
        echo(f"  chi2 = {lm['chi2']:.6g} at " + _params_text(rec["parameters"]) + f" ({lm['status']}, "
             f"{lm['steps']} step(s), {rec['wall_time_s']:.1f} s)")
        records.append(rec)
        if best is None or lm["chi2"] < best[2]["chi2"]:
            best = (params, states, dict(lm, start=k))
    if best is not None:
        for rec in records:
            rec["chosen"] = rec["start"] == best[2]["start"]
    return records, best


def run_fit(spec: FitSpec, outdir=None, echo=print) -> dict:
    """Run a fit; returns the dict written to ``fit.json`` (also writes points.csv and fit.png if ``outdir``).

    1. every case solved at the initial parameters (:func:`solve_points`);
    2. per pass: Levenberg-Marquardt steps in the reduced space (``fit.approach: levenberg-marquardt``,
       the globalisation; every iterate solves every case on its fixed mesh) until the Gauss-Newton
       step is below ``fit.handover`` standard deviations, then IPOPT on the joint NLP of all cases
       (:class:`FitNLP`) from there; with ``fit.approach: homotopy`` IPOPT starts from the initial
       solutions, by a homotopy in the data if needed;
    3. every case re-solved at IPOPT's parameters by the normal solver path and verified;
    4. the Gauss-Newton step at the verified solutions (on their refined meshes) is the test of the
       result: above ``fit.stationarity`` standard deviations, another pass starts from the verified
       solutions (meshes adapted to the new parameters), up to ``fit.max_passes``;
    5. uncertainty from the Jacobian of the weighted residuals at the verified solutions.
    """
    from .runner import solver_for
    t0 = time.perf_counter()
    echo = echo or (lambda *a, **k: None)
    solver = solver_for(dict(spec.base, inclination_deg=25.0, holdup=1.0))
    names = [f.name for f in spec.free]
    init = spec.parameters()
    opt = spec.options
    result = {"name": spec.name, "description": spec.description, "data_source": spec.source,
              "free": [{"name": f.name, "initial": f.initial, "bounds": [f.lower, f.upper]} for f in spec.free],
              "options": opt, "formulation": {p.id: p.mode for p in spec.points},
              "outcome": None, "message": ""}
    timings = {"start_solves_s": 0.0, "reduced_steps_s": 0.0, "nlp_build_s": 0.0, "nlp_solve_s": 0.0,
               "verify_solves_s": 0.0}

    # 1. every case at the initial parameters
    echo(f"fit {spec.name}: {len(spec.points)} point(s), free: {', '.join(names)}; solving every case at the "
         "initial parameters")
    ts = time.perf_counter()
    starts = solve_points(solver, spec, init, echo=echo, label="start ")
    timings["start_solves_s"] = time.perf_counter() - ts
    failed = [p.id for p, s in zip(spec.points, starts) if not s.converged]
    cmp_sols, cmp_params = None, None
    if spec.compare is not None:
        cmp_params = spec.parameters(spec.compare)
        if all(math.isclose(cmp_params[k], init[k], rel_tol=1e-12) for k in FREE_PARAMETERS):
            cmp_sols = starts
    if failed:
        result.update(outcome=Status.NO_START, message=(
            f"no verified steady solution was found at the initial parameters for {len(failed)} of "
            f"{len(spec.points)} point(s): "
            + "; ".join(f"{p.id}: {s.outcome}: {s.message.rstrip('.')}" for p, s in zip(spec.points, starts)
                        if not s.converged)
            + ". The fit needs every case solved at its start; change the initial values or drop these points."))
        return _finish(result, spec, starts, None, cmp_sols, cmp_params, outdir, echo, t0, timings)

    params = dict(init)
    warm_sols = starts
    passes = []
    final = None
    chosen = None
    if _n_starts(opt["starts"]) > 1:
        # 2a of pass 1 from several starts: the fit goes on from the lowest chi^2 reached
        ts = time.perf_counter()
        echo(f"Levenberg-Marquardt from {_n_starts(opt['starts'])} starts (fit.starts)")
        result["starts"], chosen = multistart(solver, spec, starts, echo)
        timings["reduced_steps_s"] += time.perf_counter() - ts
        params, states = dict(chosen[0]), chosen[1]
        echo(f"  the fit goes on from start {chosen[2]['start']} (lowest chi2, {chosen[2]['chi2']:.6g})")
    else:
        states = case_states(solver, spec, starts)
    for k_pass in range(1, opt["max_passes"] + 1):
        info = {"pass": k_pass, "mesh_intervals": [st.fun.N for st in states]}
        # 2a. globalisation in the reduced space
        if k_pass == 1 and chosen is not None:
            info["levenberg_marquardt"] = dict(chosen[2], parameters={n: params[n] for n in names})
        elif opt["approach"] == "levenberg-marquardt":
            ts = time.perf_counter()
            echo(f"pass {k_pass}: Levenberg-Marquardt steps (every case re-solved on its mesh)")
            params, states, lm = reduced_gauss_newton(solver, spec, states, params, echo=echo,
                                                      max_iter=opt["lm_max_iter"], handover=opt["handover"])
            dt = time.perf_counter() - ts
            timings["reduced_steps_s"] += dt
            info["levenberg_marquardt"] = dict(lm, wall_time_s=dt, parameters={n: params[n] for n in names})
            echo(f"  {lm['status']} after {lm['steps']} step(s) ({dt:.2f} s)")
        # 2b. the joint NLP
        nlp = FitNLP(solver, spec, states, params)
        timings["nlp_build_s"] += nlp.build_time
        echo(f"pass {k_pass}: NLP of {len(spec.points)} case(s): {nlp.x.numel()} variables, {nlp.g.numel()} "
             f"constraints, {nlp.sigma.size} residuals (built in {nlp.build_time:.2f} s); IPOPT, "
             f"{opt['hessian']} Hessian")
        res = nlp.solve(homotopy=opt["approach"] == "homotopy")
        timings["nlp_solve_s"] += res["wall_time_s"]
        info["nlp"] = {"status": res["status"], "success": res["success"], "iterations": res["iterations"],
                       "homotopy_stages": res["stages"], "wall_time_s": res["wall_time_s"],
                       "build_time_s": nlp.build_time, "variables": int(nlp.x.numel()),
                       "constraints": int(nlp.g.numel()), "objective_start": nlp.f0,
                       "objective": res["objective"], "parameters": res["params"]}
        passes.append(info)
        result["passes"] = passes
        echo(f"  IPOPT: {res['status']} in {res['iterations']} iterations, {len(res['stages'])} stage(s) "
             f"({res['wall_time_s']:.2f} s): " + _params_text(res["params"]))
        if not res["success"]:
            result.update(outcome=Status.FIT_FAILED, message=(
                f"IPOPT did not converge on the joint NLP ({res['status']}, {res['iterations']} iterations): "
                + ("it found no parameters inside the bounds at which every case has a steady solution; "
                   if "Infeasible" in res["status"] or "Restoration" in res["status"] else "")
                + "no fitted values are reported (passes[-1].nlp.parameters is the last iterate). Try narrower "
                "bounds, fewer free parameters, other initial values, or drop the points whose flows change most."))
            return _finish(result, spec, starts, None, cmp_sols, cmp_params, outdir, echo, t0, timings)
        params = spec.parameters(res["params"])
        # 3. every case at the fitted parameters, by the normal solver path
        echo(f"pass {k_pass}: re-solving every case at the fitted parameters")
        ts = time.perf_counter()
        final = _resolve_fitted(solver, spec, params, res, warm_sols, echo)
        timings["verify_solves_s"] += time.perf_counter() - ts
        gap = [abs(s.U - cs["U"]) / p.U_sigma for s, cs, p in zip(final, res["cases"], spec.points) if s.converged]
        info["max_U_gap_over_sigma"] = float(max(gap)) if gap else None
        bad = [p.id for p, s in zip(spec.points, final) if not s.converged]
        if bad:
            result.update(outcome=Status.NOT_VERIFIED, message=(
                f"at the parameters IPOPT found ({_params_text(res['params'])}), {len(bad)} case(s) have no "
                f"verified steady solution by the normal solver path: {', '.join(bad)}; no fitted values are "
                "reported."))
            return _finish(result, spec, starts, final, cmp_sols, cmp_params, outdir, echo, t0, timings,
                           fitted_ok=False)
        # 4. stationarity at the verified solutions
        at_bound = _at_bounds(spec, res["params"])
        free_names = [n for n in names if n not in at_bound]
        r, A, rlabels, clabels = residual_jacobian(spec, final, free_names)
        cv = covariance(r, A, len(free_names))
        ratio = (max(abs(cv["gauss_newton_step"][k]) / math.sqrt(cv["covariance"][k, k])
                     for k in range(len(free_names))) if cv["identifiable"] and free_names else 0.0)
        info["gauss_newton_step_over_std"] = float(ratio)
        echo(f"  verified; Gauss-Newton step at the verified solutions: {ratio:.3g} standard deviation(s)")
        if ratio <= opt["stationarity"] or k_pass == opt["max_passes"]:
            break
        warm_sols = final
        states = case_states(solver, spec, final)

    # 5. uncertainty at the verified solutions
    dof = cv["dof"]
    s2 = cv["chi2"] / dof if dof > 0 else math.nan
    C = cv["covariance"]
    params_out = {}
    for f in spec.free:
        v = res["params"][f.name]
        entry = {"value": v, "initial": f.initial, "bounds": [f.lower, f.upper], "at_bound": at_bound.get(f.name),
                 "std": None, "std_scaled": None}
        if f.name in free_names and cv["identifiable"]:
            k = free_names.index(f.name)
            sd = math.sqrt(C[k, k]) if C[k, k] >= 0 else math.nan
            entry["std"] = _num(sd)
            entry["std_scaled"] = _num(sd * math.sqrt(s2)) if math.isfinite(s2) else None
            entry["gauss_newton_step_over_std"] = _num(cv["gauss_newton_step"][k] / sd) if sd > 0 else None
        params_out[f.name] = entry
    result["parameters"] = params_out
    if cv["identifiable"] and len(free_names):
        d = np.sqrt(np.diag(C))
        result["correlation"] = {"names": free_names, "matrix": (C / np.outer(d, d)).tolist()}
        result["covariance"] = {"names": free_names, "matrix": C.tolist(),
                                "method": "Gauss-Newton (A^T A)^-1, A = Jacobian of the weighted residuals "
                                          "w.r.t. the free parameters (and nuisance hold-ups) through the "
                                          "implicit collocation constraints (CasADi IFT sensitivities at the "
                                          "verified solutions), with the stated sigmas; std_scaled multiplies "
                                          "by (chi2/dof)^1/2"}
    result["statistics"] = {"chi2": cv["chi2"], "dof": dof, "reduced_chi2": _num(s2),
                            "condition_number": _num(cv["condition_number"]),
                            "n_residuals": cv["n_residuals"], "residual_labels": rlabels, "unknowns": clabels}
    msgs = []
    if at_bound:
        msgs.append("the fit hit a bound: " + ", ".join(
            f"{k} = {res['params'][k]:.6g} at its {side} bound" for k, side in at_bound.items())
            + " (the data ask for a value outside the bounds, or the model cannot follow them); those "
              "parameters are held at the bound in the uncertainty, which is therefore conditional on them")
    if not cv["identifiable"]:
        msgs.append(f"the parameters are not identifiable from these data (condition number of the residual "
                    f"Jacobian {cv['condition_number']:.2g}); no uncertainties reported")
    if ratio > opt["stationarity"]:
        msgs.append(f"after {len(passes)} pass(es) the Gauss-Newton step at the verified solutions is still "
                    f"{ratio:.3g} standard deviations (fit.stationarity = {opt['stationarity']:g}): the fit meshes "
                    "do not resolve the cases well enough; raise fit.max_passes or tighten numerics.defect_tol")
    outcome = ("at_bound" if at_bound else "not_identifiable" if not cv["identifiable"]
               else Status.NOT_STATIONARY if ratio > opt["stationarity"] else Status.CONVERGED)
    result.update(outcome=outcome, message=("; ".join(msgs) + "." if msgs else
                                            f"converged: {_params_text(res['params'])}; every case re-solved and "
                                            f"verified at the fitted parameters ({len(passes)} pass(es))"))
    return _finish(result, spec, starts, final, cmp_sols, cmp_params, outdir, echo, t0, timings)


def _finish(result, spec, starts, final, cmp_sols, cmp_params, outdir, echo, t0, timings, fitted_ok=True):
    """Comparison solves, per-point table, RMS errors, files."""
    solver = starts[0].solver if starts and starts[0] is not None else None
    if spec.compare is not None and cmp_sols is None and solver is not None:
        echo("solving every case at the comparison parameters " + _params_text(spec.compare))
        ts = time.perf_counter()
        cmp_sols = solve_points(solver, spec, cmp_params, warm_from=starts, echo=echo, label="compare ")
        timings["compare_solves_s"] = time.perf_counter() - ts
    if final is not None and not fitted_ok:
        final_ok = [None] * len(final)
    else:
        final_ok = final
    rows = []
    for i, p in enumerate(spec.points):
        row = {"id": p.id, "inclination_deg": p.inclination_deg, "formulation": p.mode,
               "holdup_data": p.holdup, "H_data": p.H, "H_sigma": p.H_sigma, "U_data": p.U, "U_sigma": p.U_sigma}
        for tag, sols in (("fit", final_ok), ("compare", cmp_sols), ("start", starts)):
            s = sols[i] if sols is not None else None
            ok = s is not None and s.converged
            row[f"outcome_{tag}"] = s.outcome if s is not None else None
            row[f"holdup_{tag}"] = s.holdup if ok else None
            row[f"H_{tag}"] = s.H if ok else None
            row[f"U_{tag}"] = s.U if ok else None
            row[f"residual_U_{tag}"] = (s.U - p.U) / p.U_sigma if ok else None
            row[f"rel_error_U_{tag}"] = s.U / p.U - 1.0 if ok else None
            if p.H_residual:
                row[f"residual_H_{tag}"] = (s.H - p.H) / p.H_sigma if ok else None
        rows.append(row)
    result["points"] = rows
    result["rms_rel_error_U_fit"] = _rms_rel(final_ok, spec) if final_ok is not None else None
    result["rms_rel_error_U_start"] = _rms_rel(starts, spec)
    if spec.compare is not None:
        result["compare"] = {"parameters": spec.compare, "rms_rel_error_U": _rms_rel(cmp_sols, spec)
                             if cmp_sols is not None else None,
                             "chi2_U": float(sum(((s.U - p.U) / p.U_sigma) ** 2 for s, p in zip(cmp_sols, spec.points)))
                             if cmp_sols is not None and all(s.converged for s in cmp_sols) else None}
    result["cases"] = {p.id: {"start": _case_record(s0),
                              "fit": _case_record(final[i]) if final is not None else None,
                              "compare": _case_record(cmp_sols[i]) if cmp_sols is not None else None}
                       for i, (p, s0) in enumerate(zip(spec.points, starts))}
    timings["total_s"] = time.perf_counter() - t0
    result["timings"] = timings
    result["spec"] = spec.raw
    if outdir is not None:
        out = Path(outdir)
        out.mkdir(parents=True, exist_ok=True)
        allcols = []
        for r_ in rows:
            for k in r_:
                if k not in allcols:
                    allcols.append(k)
        io.write_csv(out / "points.csv", allcols, [["" if r_.get(k) is None else r_.get(k) for k in allcols]
                                                   for r_ in rows])
        try:
            fit_figure(result, spec, out / "fit.png")
        except Exception as err:  # a figure must not lose the numbers
            result["figure_error"] = f"{type(err).__name__}: {err}"
        result["timings"]["total_s"] = time.perf_counter() - t0
        io.atomic_write_json(out / "fit.json", result)
    return result


def report_text(result: dict) -> str:
    """A few lines for the terminal."""
    lines = [f"outcome: {result['outcome']}: {result['message']}"]
    for k, v in (result.get("parameters") or {}).items():
        s = f"  {k} = {v['value']:.6g}"
        if v.get("std") is not None:
            s += f" ± {v['std']:.3g} (stated sigmas)"
            if v.get("std_scaled") is not None:
                s += f", ± {v['std_scaled']:.3g} (scaled by (chi2/dof)^1/2)"
        if v.get("at_bound"):
            s += f"  [at its {v['at_bound']} bound]"
        lines.append(s)
    c = result.get("correlation")
    if c and len(c["names"]) > 1:
        lines.append("  correlation: " + "; ".join(
            f"{a}/{b} {c['matrix'][i][j]:+.3f}" for i, a in enumerate(c["names"])
            for j, b in enumerate(c["names"]) if j > i))
    st = result.get("statistics")
    if st:
        lines.append(f"  chi2 = {st['chi2']:.4g} for {st['dof']} degrees of freedom")
    for r in result.get("starts") or []:
        lines.append(f"  start {r['start']} ({_params_text(r['initial'])}): "
                     + (f"chi2 = {r['chi2']:.6g} at {_params_text(r['parameters'])}"
                        + (f" [{', '.join(r['at_bound'])} at a bound]" if r["at_bound"] else "")
                        + ("  <- the fit" if r.get("chosen") else "") if r["reached"]
                        else f"{r['outcome']}: {r['message']}"))
    lines.append(f"  RMS relative error in U: fitted {_pct(result.get('rms_rel_error_U_fit'))}"
                 + (f", comparison ({_params_text(result['compare']['parameters'])}) "
                    f"{_pct(result['compare'].get('rms_rel_error_U'))}" if result.get("compare") else ""))
    lines.append(f"  total {result['timings']['total_s']:.1f} s")
    return "\n".join(lines)


def run_fit_file(path, outdir, overrides=(), echo=print) -> int:
    """``kinetic-bvp fit``: exit status 0 (converged, or at a bound: said so), 1 (failed)."""
    spec = load_fit_spec(path, overrides)
    io.prepare_output_dir(outdir)
    res = run_fit(spec, outdir, echo=echo)
    echo(report_text(res))
    wrote = ["points.csv"] + (["fit.png"] if "figure_error" not in res else [])
    echo(f"wrote {Path(outdir) / 'fit.json'}, " + ", ".join(wrote)
         + (f" (no fit.png: {res['figure_error']})" if "figure_error" in res else ""))
    return 0 if res["outcome"] in (Status.CONVERGED, Status.AT_BOUND) else 1
