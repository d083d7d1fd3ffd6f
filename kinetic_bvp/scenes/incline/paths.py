"""A path to any case from a solution on the branch of the anchor, and what ends it (issue 15).

The paper's material at a moderate slope (:data:`ANCHOR`) converges from the usual cold start.
Any other case is reached from it, or from a solution already reached from it, by continuation
in the exact model (:meth:`InclineSolver.continue_exact`, topology changes included) along a path
of **legs that change one parameter each** (:func:`plan`):

* first the legs that move *away* from the dense branch's upper fold (:data:`AWAY`: a lower
  inclination, a larger hold-up, a smaller restitution or chain constant, a bumpier base; the
  fold curves of docs/envelope.md: the fold inclination falls with e and c and rises with the
  hold-up), then the others, the inclination last;
* so a path that ends at a fold ends, where it can, in the inclination at the case's own
  material and hold-up ("beyond the fold at 28.214 deg for hold-up 10").

Where a leg cannot go on, the end of the branch is **located** in that leg's parameter
(:func:`locate_end`): the junction where a pinned base's dense weight reaches 0 (the corner
fold of the exact model, :func:`kinetic_bvp.bvp.arclength.locate_where`), else a smooth fold
(:func:`kinetic_bvp.bvp.arclength.locate_fold`).  A located end on the way to the case is a
statement about the model: no steady solution on this branch at the case (:class:`Reached`,
``beyond_fold``).  A leg that stops without a located end is a named numerical failure.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ...bvp import arclength as al
from ...bvp.error import relative_defect
from ...bvp.mesh import MeshFunction, equidistribute, halved
from ...physics import model as mdl

P = mdl.P
#: per parameter index: the sign of the step that moves the dense branch away from its upper fold
#: (0: unknown, moved with the safe legs)
AWAY = {P.inclination_rad: -1, P.holdup: +1, P.restitution: -1, P.chain_constant: -1, P.bumpiness: +1,
        P.top_pressure: 0, P.top_flux_coefficient: 0}
#: the order of the safe legs; the other legs follow in reverse order (the inclination last)
ORDER = (P.top_pressure, P.top_flux_coefficient, P.inclination_rad, P.holdup, P.restitution,
         P.chain_constant, P.bumpiness)
#: the anchor: the paper's material at 22 deg and hold-up 5 (converges from the dense-core guess)
ANCHOR = dict(inclination_deg=22.0, holdup=5.0, restitution=0.60, chain_constant=0.50, bumpiness=math.pi / 3)


def parameter_text(k: int, value: float) -> str:
    name = mdl.PARAMETER_NAMES[k]
    if k == P.inclination_rad:
        return f"{math.degrees(value):.6f} deg"
    return f"{name} {value:.6g}"


def case_text(theta) -> str:
    th = np.asarray(theta, float)
    return (f"{math.degrees(th[P.inclination_rad]):.4g} deg, hold-up {th[P.holdup]:.4g}, e {th[P.restitution]:.4g}, "
            f"c {th[P.chain_constant]:.4g}, psi {th[P.bumpiness]:.4g}")


#: a path whose material legs step towards the fold first lowers the inclination to this far below
#: the dense-core bound of eq. (26) for the case's material (and not below :data:`LOWEST_DEG`), so that
#: the branch ends, if it does, in the last leg, in the inclination, at the case's own material
BELOW_DENSE_CORE_BOUND_DEG = 6.0
LOWEST_DEG = 15.0


def safe_inclination(theta_from, theta_to, options=None) -> float | None:
    """The inclination (rad) the material legs of a path are walked at, if lower than both ends:
    :data:`BELOW_DENSE_CORE_BOUND_DEG` below eq. (26)'s bound for theta_to's material, where a
    material leg steps towards the fold (:data:`AWAY`); None otherwise."""
    from .diagnosis import dense_core_max_inclination_deg
    a, b = np.asarray(theta_from, float), np.asarray(theta_to, float)
    risky = any(not math.isclose(a[k], b[k], rel_tol=1e-12) and AWAY[k] and np.sign(b[k] - a[k]) != AWAY[k]
                for k in (P.restitution, P.chain_constant, P.bumpiness))
    if not risky:
        return None
    try:
        bound = dense_core_max_inclination_deg(float(b[P.restitution]), float(b[P.chain_constant]), options)
    except (ArithmeticError, ValueError):
        return None
    low = math.radians(max(LOWEST_DEG, bound - BELOW_DENSE_CORE_BOUND_DEG)) if math.isfinite(bound) else None
    if low is None or low >= min(a[P.inclination_rad], b[P.inclination_rad]):
        return None
    return low


def plan(theta_from, theta_to, low: float | None = None) -> list:
    """The legs [(k, value), ...] from theta_from to theta_to, one parameter each: first those
    that step away from the upper fold (:data:`AWAY`), in :data:`ORDER`, then the rest in reverse
    (the inclination last).  ``low``: an inclination (rad) below both ends to walk the other legs
    at (:func:`safe_inclination`): the first leg goes down to it, the last back up."""
    a, b = np.asarray(theta_from, float), np.asarray(theta_to, float)
    if low is not None:
        mid = a.copy()
        mid[P.inclination_rad] = low
        rest = plan(mid, b)
        return [(P.inclination_rad, float(low))] + rest
    moved = [k for k in ORDER if not math.isclose(a[k], b[k], rel_tol=1e-12, abs_tol=1e-14)]
    safe = [k for k in moved if AWAY[k] == 0 or np.sign(b[k] - a[k]) == AWAY[k]]
    risky = [k for k in reversed(ORDER) if k in moved and k not in safe]
    return [(k, float(b[k])) for k in safe + risky]


@dataclass
class End:
    """A located end of a branch on a leg: the parameter k's value there, and how it was found."""

    k: int
    value: float
    kind: str                  # "junction" (a pinned base's weight at 0), "fold" (smooth), "edge" or "divergence"
    theta: np.ndarray
    H: float
    residual: float
    iterations: int
    segments: tuple
    intervals: int = 0          # of the stacked mesh it was located on
    change_on_halving: float = math.nan    # |value on the mesh halved - value| (an edge: its bracket)
    fun: object = None          # the solution there (the stacked problem of ``segments``)
    p: object = None
    pinned: bool = False
    vanishing: int | None = None   # a fold: the segment whose width reaches 0 there, if one does
    exponent: float = math.nan     # a divergence: H ~ |lambda* - lambda|^-exponent
    layer: tuple | None = None     # a junction the branch passes: (the layer family's (fun, p), its slope)
    without: str = ""              # a vanishing fold not passed: why (default: the family without it fails)

    def __post_init__(self):
        if self.kind == "fold" and self.p is not None and len(self.segments) > 1:
            from .exact import THIN_LAYER
            m = len(self.segments)
            widths = np.diff(np.concatenate([[0.0], np.asarray(self.p, float)[1:m], [1.0]]))
            j = int(np.argmin(widths))
            self.vanishing = j if widths[j] < THIN_LAYER else None

    def text(self) -> str:
        if self.kind == "divergence":
            return (f"{parameter_text(self.k, self.value)} ({case_text(self.theta)}), where the depth diverges: H/d "
                    f"reaches {self.H:.4g} on the way, growing as |lambda* - lambda|^-{self.exponent:.3g} (lambda* "
                    f"extrapolated from the depth and its tangent, approached until it changed by "
                    f"{self.change_on_halving:.1e}); the flow dilates without bound and no steady flow is left")
        kind = {"junction": "where the base's dense weight reaches 0 and no collisional base layer continues "
                            "it (a corner fold)",
                "fold": "at a smooth fold" if self.vanishing is None else
                        f"at a fold where segment {self.vanishing + 1} of {len(self.segments)} vanishes and "
                        + (self.without or "the family without it does not go on"),
                "edge": "where a segment's interior reaches a switch (the segments read from the solution "
                        "change) and no neighbouring topology continues it"}[self.kind]
        if self.kind == "edge":
            how = (f"bracketed to {self.change_on_halving:.1e} on {self.intervals} intervals (the reading of "
                   "the segments at the mesh nodes; not repeated on a halved mesh)")
        else:
            how = f"located on {self.intervals} intervals, moving {self.change_on_halving:.1e} when they are halved"
            if self.change_on_halving > END_CHANGE_RTOL * max(abs(self.value), END_VALUE_FLOOR):
                how += f" (more than {END_CHANGE_RTOL:.0e} relative: numerics.max_intervals was reached)"
        return f"{parameter_text(self.k, self.value)} ({case_text(self.theta)}, H/d {self.H:.4g}), {kind}; {how}"


@dataclass
class Reached:
    """The outcome of :func:`reach`: the solution at the case (or None), the legs walked, and
    where the branch ended (``end``) when it ended before the case."""

    solution: object
    legs: list = field(default_factory=list)        # (k, from, to, status, steps, seconds)
    end: End | None = None
    reason: str = ""
    last: object = None                             # the last verified solution reached (the start, or the case)
    near_end: object = None                         # the last point of the walk before the end (unverified)
    timed_out: bool = False                         # stopped by the deadline, not by the branch

    @property
    def beyond_fold(self) -> bool:
        return self.solution is None and self.end is not None


def _leg_theta(theta, k, value):
    th = np.asarray(theta, float).copy()
    th[k] = value
    return th


def layer_family(solver, labels, fun, p, theta, k: int):
    """At a junction (a pinned base's weight 0: the solution (fun, p) of the pinned problem of
    ``labels`` at ``theta``), the family with a collisional base layer of thickness 0 there (the
    problem of (0,) + labels; the same solution): (its solution (fun, p), d(layer)/d(theta[k]) from
    its tangent), or (None, NaN) if that problem does not solve at the junction."""
    from ...bvp.continuation import tangent_predictor
    from ...bvp.stacked import unstack
    from .exact import restack
    _, whole, ends = unstack(fun, p, 6, 1)
    new = (0,) + tuple(labels)
    ifaces = [0.0] + list(ends[1:-1])
    ws = solver.interfaces.workspace(new, False)
    start = restack(solver, whole, fun.mesh, new, ifaces, False)
    # full Newton steps first (the layer of 0 sits on its bound, and damped steps creep there: stress-run
    # case c0298 took 25 damped iterations against the default 20, and 8 full ones), then damped
    for line_search, iters in ((False, 20), (True, 50)):
        f2, p2, st = ws.solve_on_mesh(theta, fun.mesh, start, np.array([p[0]] + ifaces), "newton", max_iter=iters,
                                      line_search=line_search)
        if st["success"] or st["status"] == "left physical range":
            break
    if not (st["success"] or st["status"] == "left physical range"):     # a layer of 0: on its bound
        return None, math.nan
    dlam = 1e-6 * max(1.0, abs(float(theta[k])))
    _, p3 = tangent_predictor(ws, f2, p2, theta, _leg_theta(theta, k, float(theta[k]) + dlam))
    return (f2, p2), (float(p3[1]) - float(p2[1])) / dlam


def _layer_tangent(solver, labels, fun, p, theta, k: int) -> tuple:
    """(d(layer)/d(theta[k]), 0) of :func:`layer_family` (NaN if it does not solve)."""
    return layer_family(solver, labels, fun, p, theta, k)[1], 0.0


#: Newton iterations of a fold's location (the minimally augmented system): a fold where a segment
#: vanishes (End.vanishing) took 18 in the stress run (case c0301), 12 stopped it at 3e-7
FOLD_ITERATIONS = 25


def _fold_at(ws, fun, p, th, k: int):
    """The smooth fold in theta[k] near (fun, p) (:func:`~kinetic_bvp.bvp.arclength.locate_fold` with
    :data:`FOLD_ITERATIONS`), or None where its linear algebra fails."""
    try:
        return al.locate_fold(ws, fun, p, th, k, max_iter=FOLD_ITERATIONS)
    except (RuntimeError, ValueError, np.linalg.LinAlgError):
        return None


def locate_end(solver, state, th, k: int, value: float, allow_edge: bool = True, junction: bool = True) -> End | None:
    """The end of the branch through ``state`` = (fun, p, info) at ``th`` in the direction of
    theta[k] = ``value``, if one lies ahead, before ``value``: the junction where a pinned base's
    dense weight reaches 0 and the family with a collisional base layer starting there runs back
    (its layer grows backwards: a corner fold of the exact model), else a smooth fold
    (:func:`~kinetic_bvp.bvp.arclength.locate_fold`).  None if neither is located ahead (a
    junction through which the branch goes on in the other topology is not an end).  ``allow_edge``:
    look for an edge (:func:`topology_edge`) too, only where the walk stopped with its finest step
    (a coarse walk also stops at changes of segments it would pass with shorter steps).  ``junction``
    False: the fold (and edge) only, for a junction already located whose topology did not go on."""
    fun, p, info = state
    labels, pin = tuple(info["labels"]), bool(info["pin"])
    lam0, direction = float(th[k]), np.sign(value - float(th[k]))
    ws = solver.interfaces.workspace(labels, pin)
    m = len(labels)

    def ahead(lam):
        return (lam - lam0) * direction >= -1e-9 * max(1.0, abs(lam0)) and (value - lam) * direction >= 0

    def locate(kind, fun, p, th):
        if kind == "junction":
            return al.locate_where(ws, fun, p, th, k, m, 0.0)
        return _fold_at(ws, fun, p, th, k)

    kind = None
    if pin and junction:
        j = locate("junction", fun, p, th)
        if j.converged and ahead(float(j.lam)):
            thj = _leg_theta(th, k, float(j.lam))
            fam, slope = layer_family(solver, labels, j.fun, j.p, thj, k)
            if not np.isfinite(slope):
                return None
            if slope * direction >= 0:   # the layer grows ahead: a change of topology, not an end
                return End(k, float(j.lam), "junction", thj, float(j.p[0]), float(j.residual), int(j.iterations),
                           labels, j.fun.N, math.nan, j.fun, np.asarray(j.p, float), pin, layer=(fam, slope))
            kind = "junction"
    if kind is None:
        j = locate("fold", fun, p, th)
        if j is None or not (j.converged and np.isfinite(j.lam) and ahead(float(j.lam))):
            return topology_edge(solver, state, th, k, value) if allow_edge else None
        kind = "fold"
    j, n_int, change = _accurate(solver, ws, lambda f, q, t: locate(kind, f, q, t), j, th, k, info.get("x_scale"))
    if j is None:
        return None
    return End(k, float(j.lam), kind, _leg_theta(th, k, float(j.lam)), float(j.p[0]), float(j.residual),
               int(j.iterations), labels, n_int, change, j.fun, np.asarray(j.p, float), pin)


def topology_edge(solver, state, th, k: int, value: float, bisections: int = 22) -> End | None:
    """Where the family of ``state``'s segments stops being the solution ahead of ``th`` in
    theta[k] (towards ``value``) without a fold: its own problem still solves, but the segments
    read from the solution differ (a segment's interior reaches a switch: a dense core loosening
    to nu_switch throughout, as a thick core does at the bound of eq. (26)), and
    :meth:`continue_exact` found no neighbouring topology to go on in.  Bracketed by steps of
    2^-12 .. 1 of the rest of the leg and bisected on the family's own problem (Newton from the
    nearest valid solution with the tangent predictor) to 2^-22 of the bracket (at most 2^-34 of the leg); None if the
    family stays valid up to ``value`` or fails to solve before its segments change."""
    from ...bvp.continuation import tangent_predictor
    from .exact import stacked_topology
    fun, p, info = state
    labels, pin = tuple(info["labels"]), bool(info["pin"])
    ws = solver.interfaces.workspace(labels, pin)
    lam0 = float(th[k])

    def at(frm, lam):
        f0, p0, l0 = frm
        t = _leg_theta(th, k, lam)
        start, pg = tangent_predictor(ws, f0, p0, _leg_theta(th, k, l0), t)
        f2, p2, st = ws.solve_on_mesh(t, f0.mesh, start, pg, "newton", max_iter=12, line_search=False)
        if not st["success"]:
            return None, st
        same = stacked_topology(solver, f2, p2, t, pin)[0] == labels
        return ((f2, p2, lam) if same else False), st

    good, bad, its = (fun, np.asarray(p, float), lam0), None, 0
    for i in range(12, 7, -1):               # within 2^-8 of the rest of the leg: where the walk stopped
        lam = lam0 + (value - lam0) * 2.0 ** -i
        r, st = at(good, lam)
        its += st["iterations"]
        if r is None:
            return None
        if r is False:
            bad = lam
            break
        good = r
    if bad is None:
        return None
    for _ in range(bisections):
        mid = 0.5 * (good[2] + bad)
        r, st = at(good, mid)
        its += st["iterations"]
        if r is None:
            return None
        if r is False:
            bad = mid
        else:
            good = r
    f, q, lam = good
    t = _leg_theta(th, k, lam)
    g = np.max(np.abs(np.asarray(ws.solve_on_mesh(t, f.mesh, f, q, "newton", max_iter=3,
                                                  line_search=False)[2].get("g", [np.inf]))))
    return End(k, float(lam), "edge", t, float(q[0]), float(g), its, labels, f.N, abs(bad - lam), f, q, pin)


#: :func:`arclength_end`: the most pseudo-arclength steps, the first step (scaled arclength) and the
#: most seconds it spends
ARCLENGTH_STEPS = 150
ARCLENGTH_FIRST_STEP = 0.01
ARCLENGTH_SECONDS = 5.0


def arclength_end(solver, state, th, k: int, value: float) -> End | None:
    """Where a walk in theta[k] stopped at its finest step and :func:`locate_end` found nothing
    near: the branch of ``state``'s family followed from there by pseudo-arclength
    (:func:`~kinetic_bvp.bvp.arclength.follow_branch`) towards ``value``, for at most
    :data:`ARCLENGTH_STEPS` steps, to the first fold it meets, located (minimally augmented Newton)
    and checked on a fitted and a halved mesh (as :func:`locate_end`): that fold is the end of the
    branch if it lies ahead and the family's segments still hold there.  None otherwise (the branch
    leaves the leg, stops, or its segments change first).

    Where it matters (stress-run case c0301): past the point where its chain core vanished, the
    family dense | collisional rises almost vertically in the inclination (H/d from 41.3 to 43.0
    within 0.0016 deg), so natural-parameter steps of 2^-12 of the leg fail, and its fold, 0.0016
    deg ahead, is too far in the depth for the fold's Newton from the last point; arclength steps
    reach it in 69 steps.  Not for a pinned base (its family ends where its weight leaves [0, 1], a
    junction of :func:`locate_end`, which the arclength would walk past)."""
    from .exact import stacked_topology
    fun, p, info = state
    labels, pin = tuple(info["labels"]), bool(info["pin"])
    if pin:
        return None
    budget = time.perf_counter() + ARCLENGTH_SECONDS
    deadline = budget if solver._deadline is None else min(budget, solver._deadline)
    ws = solver.interfaces.workspace(labels, pin)
    lam0 = float(th[k])
    direction = 1 if value > lam0 else -1
    try:
        b = al.follow_branch(ws, fun, p, th, k, direction=direction, ds=ARCLENGTH_FIRST_STEP,
                             max_steps=ARCLENGTH_STEPS, lam_stop=(lam0, value), stop_at_fold=1,
                             max_iter=8, deadline=deadline)
    except (RuntimeError, ValueError, np.linalg.LinAlgError):
        return None
    if b.status != "fold" or not b.folds:
        return None
    j = b.folds[0]

    def locate(f, q, t):
        return _fold_at(ws, f, q, t, k)
    if not j.converged and len(b.points) >= 2:      # follow_branch's own location has 20 iterations
        q = min(b.points[-2:], key=lambda pt: abs(pt.t_lam))
        j = locate(q.fun, q.p, _leg_theta(th, k, float(q.lam))) or j
    if not (j.converged and np.isfinite(j.lam) and (j.lam - lam0) * direction > 0 and (value - j.lam) * direction >= 0):
        return None
    if stacked_topology(solver, j.fun, j.p, _leg_theta(th, k, float(j.lam)), pin)[0] != labels:
        return None
    j, n_int, change = _accurate(solver, ws, locate, j, th, k, info.get("x_scale"))
    if j is None:
        return None
    return End(k, float(j.lam), "fold", _leg_theta(th, k, float(j.lam)), float(j.p[0]), float(j.residual),
               int(j.iterations), labels, n_int, change, j.fun, np.asarray(j.p, float), pin)


def _where_stopped(solver, sol, target, walk):
    """The (unverified) stacked solution where ``walk``, :meth:`continue_exact` from ``sol`` towards
    ``target``, stopped."""
    from .exact import stacked_solution
    from .solver import incline_path
    fun, p, info = walk.state
    return stacked_solution(solver, incline_path(sol.theta, target)(walk.reached), info["labels"], fun, p,
                            info["pin"], dict(info))


#: a walk that stops with the depth grown this many times over its leg's start is checked for a
#: divergence of the depth (:func:`depth_divergence`)
DIVERGENCE_GROWTH = 10.0

#: the smallest exponent a of a divergence H ~ |lambda* - lambda|^-a (:func:`depth_divergence`): near a
#: fold D = H / (dH/dlambda) vanishes like (lambda_f - lambda)^1/2 and the linear fit of D gives a -> 0
#: (left to :func:`arclength_end`); the stress run's divergences have a = 0.89-1.12
DIVERGENCE_MIN_EXPONENT = 0.25


def depth_divergence(solver, state, th, k: int, value: float, H_start: float, max_approaches: int = 12,
                     rtol: float = 1e-6) -> End | None:
    """Where a walk stopped because the depth H runs away (the stress run: H/d from 30 to 5900
    within 1.1 deg of inclination, a collisional layer dilating without bound), the parameter
    lambda* = theta[k] at which H diverges, if it lies ahead before ``value``.

    H ~ C |lambda* - lambda|^-a near lambda*, so D = H / (dH/dlambda) = (lambda* - lambda)/a is
    linear in lambda; D at two points (dH/dlambda from the tangent predictor,
    :func:`~kinetic_bvp.bvp.continuation.tangent_predictor`) gives a and lambda*.  The first pair is
    the point reached and a point walked back to (2 D behind); then the walk approaches lambda*,
    each time to half way from where it is, and refits on its last two points, until lambda*
    changes by less than ``rtol`` max(1, |lambda*|) (a fit made before H is in its power law is
    corrected on the way: case c0193's first estimate was 0.03 deg short).  Returns an
    :class:`End` of kind "divergence" (``change_on_halving``: lambda*'s last change; ``H``: the
    largest depth reached), or None: H grew less than DIVERGENCE_GROWTH times over the leg, does not
    grow ahead, a walk failed before the estimates converged, or lambda* lies behind, past
    ``value``, or with a below DIVERGENCE_MIN_EXPONENT (a fold's signature).  The approach walks fit
    their meshes to numerics.defect_tol (a path's coarser meshes can fold where the resolved branch
    runs on: case c0046); one that stops short of its target (an estimate past lambda*) gives the
    point it reached as the next one."""
    from ...bvp.continuation import tangent_predictor
    from .exact import stacked_solution
    fun, p, info = state
    labels, pin = tuple(info["labels"]), bool(info["pin"])
    H1, lam1 = float(p[0]), float(th[k])
    if not (np.isfinite(H1) and H1 >= DIVERGENCE_GROWTH * H_start):
        return None
    direction = float(np.sign(value - lam1))

    def d_of(sol):
        sk = sol.stats["stacked"]
        lam = float(sol.theta[k])
        dl = 1e-7 * max(1.0, abs(lam)) * direction
        _, q2 = tangent_predictor(solver.interfaces.workspace(tuple(sk.labels), bool(sk.pinned)), sk.fun, sk.p,
                                  sol.theta, _leg_theta(sol.theta, k, lam + dl))
        dH = (float(q2[0]) - float(sk.p[0])) / dl
        return float(sk.p[0]) / dH if np.isfinite(dH) and dH * direction > 0 else math.nan

    def fit(pa, pb):
        (la, Da), (lb, Db) = pa, pb
        if not (np.isfinite(Da) and np.isfinite(Db)) or Da == Db:
            return math.nan, math.nan
        a = (lb - la) / (Da - Db)
        return a, lb + a * Db

    cur = stacked_solution(solver, th, labels, fun, p, pin, dict(info))
    D1 = d_of(cur)
    if not np.isfinite(D1):
        return None
    back, walk = solver.continue_exact(cur, _leg_theta(th, k, lam1 - 2.0 * D1), verify=False)
    steps = walk.steps
    if back is None:
        return None
    pts = [(float(back.theta[k]), d_of(back)), (lam1, D1)]
    a, lam_star = fit(*pts)
    change, H_max = math.inf, H1
    for _ in range(max_approaches):
        if not (np.isfinite(a) and a > 0 and (lam_star - pts[-1][0]) * direction > 0):
            return None
        lam = pts[-1][0] + 0.5 * (lam_star - pts[-1][0])
        # meshes fitted to defect_tol on the way (not the paths' coarser tolerance): a coarse mesh
        # folds where the resolved branch runs on (stress-run case c0046: a fold at H/d 794 on 50
        # intervals, none on 200 up to H/d 10,000)
        target = _leg_theta(th, k, lam)
        new, walk = solver.continue_exact(cur, target, verify=False, path_factor=1.0)
        steps += walk.steps
        if new is None:
            # stopped short (an estimate past lambda*, from a first point on a coarse mesh: c0046):
            # the point it reached, if it got on, is the next one
            if not walk.reached > 0.0:
                return None
            new = _where_stopped(solver, cur, target, walk)
            lam = float(new.theta[k])
        cur, H_max = new, max(H_max, float(new.H))
        pts.append((lam, d_of(new)))
        a, new_star = fit(pts[-2], pts[-1])
        change, lam_star = abs(new_star - lam_star), new_star
        if change <= rtol * max(1.0, abs(lam_star)):
            break
    else:
        return None
    if not (np.isfinite(a) and a >= DIVERGENCE_MIN_EXPONENT and (value - lam_star) * direction >= 0):
        return None          # behind, past the leg, or a fold's (D ~ (lambda_f - lambda)^1/2 fits a -> 0)
    sk = cur.stats["stacked"]
    return End(k, float(lam_star), "divergence", _leg_theta(th, k, lam_star), H_max, math.nan, steps,
               tuple(sk.labels), sk.fun.N, change, sk.fun, np.asarray(sk.p, float), bool(sk.pinned), exponent=float(a))


def _resampled(ws, fun, mesh):
    col = ws.collocation(len(mesh) - 1)
    vals = col.start_values(fun, mesh)
    return MeshFunction(np.asarray(mesh, float), col.tau, vals[:, :-1], vals[:, -1])


def past_junction(solver, end: End, value: float, fraction: float = 1e-3):
    """At a junction where the pinned base's weight reaches 0 and the family with a collisional
    base layer grows ahead (``end.layer``: that family's solution there and d(layer)/dlambda), that
    family solved a ``fraction`` of the rest of the leg beyond the junction, with the layer its
    tangent gives: an unverified stacked solution to walk on from towards theta[k] = ``value``, or
    None if it does not solve there.  (continue_exact's own switch, a layer of 1e-4 from the pinned
    solution, fails where the layer grows slowly: stress-run case c0298.)"""
    for f in (fraction, 0.1 * fraction, 0.01 * fraction):
        # closer where the first fails: a thin segment just above the layer (stress-run case c0285,
        # a dense base segment of 0.0013 of the depth) leaves the layer little room
        out = layer_start(solver, end, end.layer, end.value + f * (value - end.value))
        if out is not None:
            return out
    return None


def layer_start(solver, end: End, family, lam: float):
    """At the junction ``end``, the family with a collisional base layer solved at theta[k] = ``lam``
    (Newton from ``family`` = (its solution (fun, p) at the junction, d(layer)/dlambda) with the
    layer its tangent gives there): an unverified stacked solution, or None if that layer is not
    positive or Newton fails (:func:`past_junction` ahead, :func:`other_side` behind)."""
    from ...bvp.continuation import tangent_predictor
    from .exact import stacked_solution
    (f2, p2), slope = family
    labels = (0,) + tuple(end.segments)
    ws = solver.interfaces.workspace(labels, False)
    th = _leg_theta(end.theta, end.k, lam)
    # the family's tangent for the profile and every interface (the layer's is ``slope``)
    start, p3 = tangent_predictor(ws, f2, p2, end.theta, th)
    p3 = np.asarray(p3, float).copy()
    p3[1] = slope * (lam - end.value)
    m = len(labels)
    if not p3[1] > 0 or not np.all(np.diff(np.concatenate([[0.0], p3[1:m], [1.0]])) > 0):
        return None
    f3, p3, st = ws.solve_on_mesh(th, f2.mesh, start, p3, "newton", max_iter=20, line_search=False)
    if not st["success"]:
        return None
    return stacked_solution(solver, th, labels, f3, p3, False, dict(st))


#: IPOPT's wall-time bound in :func:`past_vanishing` (or the solve's own deadline, if sooner): it
#: succeeded in 0.7 s (c0325) and 1.8 s (c0135); the 9 cases of the 575-s stress run whose vanishing
#: fold did not go on (then bounded by the case's deadline only) took a median 15.8 s each, against
#: 1.9 s for the other beyond_fold cases
PAST_IPOPT_S = 5.0


def past_vanishing(solver, end: End, value: float):
    """At a fold of a family where one of its segments shrinks to nothing (``end.vanishing``; the
    family's other half would have a negative width), the family without that segment
    (:func:`~kinetic_bvp.scenes.incline.exact.drop_segment`) solved at the fold from its profile:
    an unverified stacked solution to walk on from towards theta[k] = ``value``, or None if that
    family does not solve there (then the fold ends the branch).  The two families meet there with
    a vertical tangent (stress-run case c0301: H/d 39.78 on the family with the segment 1e-4 of the
    leg before the point, 40.19 at it, 40.62 on the family without it 1e-4 after), so the family
    without the segment usually goes on where the one with it turns back."""
    from ...bvp.stacked import unstack
    from .exact import drop_segment, restack, stacked_solution, stacked_topology
    if end.pinned:
        return None                 # a pinned base's own ends are junctions (locate_end)
    m = len(end.segments)
    _, whole, ends = unstack(end.fun, end.p, 6, 1)
    labels, ifaces = drop_segment(end.segments, list(np.asarray(end.p, float)[1:m]), end.vanishing)
    ws = solver.interfaces.workspace(labels, False)
    start = restack(solver, whole, end.fun.mesh, labels, ifaces, False)
    # Newton, then IPOPT (case c0325 needs it), for at most PAST_IPOPT_S and under the case's deadline
    # (the workspace's own deadline is whatever its last user left there)
    keep = ws.deadline
    budget = time.perf_counter() + PAST_IPOPT_S
    ws.deadline = budget if solver._deadline is None else min(budget, solver._deadline)
    try:
        f2, p2, st = ws.solve_on_mesh(end.theta, end.fun.mesh, start, np.array([end.p[0]] + list(ifaces)), "auto")
    finally:
        ws.deadline = keep
    if not st["success"]:
        if any("WallTime" in a[1] or "time limit" in a[1] for a in st.get("attempts", [])):
            end.without = (f"the family without it did not solve within {PAST_IPOPT_S:g} s "
                           f"(attempts: {'; '.join(f'{a[0]} {a[1]}' for a in st['attempts'])})")
        return None
    if stacked_topology(solver, f2, p2, end.theta, False)[0] != tuple(labels):
        return None
    return stacked_solution(solver, end.theta, labels, f2, p2, False, dict(st))


#: a located end (fold, junction) moves by at most this, relative, when its mesh is halved
#: (:func:`_accurate`; issue 15: folds to 1e-6 relative)
END_CHANGE_RTOL = 1e-6
#: the value below which END_CHANGE_RTOL applies to this absolute size instead (an end near 0 would
#: otherwise be halved to numerics.max_intervals)
END_VALUE_FLOOR = 1e-2


def _accurate(solver, ws, locate, j, th, k: int, x_scale, max_passes: int = 4):
    """The located end ``j`` again on a mesh fitted to it (its defect equidistributed until below
    numerics.defect_tol; the walk's meshes are only refitted at path_defect_factor times that),
    then on that mesh halved, and halved again while the end moves by more than
    :data:`END_CHANGE_RTOL` (up to numerics.max_intervals): (the end on the last mesh whose halving
    moved it by at most that, its intervals, |change on halving|); (None, ...) if it is lost on the way."""
    nm = solver.numerics
    scale = np.ones(1) if x_scale is None else np.asarray(x_scale, float).reshape(-1)
    if scale.size not in (1, ws.bvp.n_x):
        scale = np.ones(1)

    def defect(jj):
        t = _leg_theta(th, k, float(jj.lam))
        return relative_defect(jj.fun, lambda X: ws.rhs(X, jj.p, t), scale)[0]

    for _ in range(max_passes):
        err = defect(j)
        if np.all(np.isfinite(err)) and err.max() <= nm.defect_tol:
            break
        n = min(2 * j.fun.N, nm.max_intervals) if err.max() > 10 * nm.defect_tol else j.fun.N
        mesh = equidistribute(j.fun.mesh, err, nm.degree + 1, n)
        j2 = locate(_resampled(ws, j.fun, mesh), j.p, _leg_theta(th, k, float(j.lam)))
        if j2 is None or not j2.converged:
            return None, 0, math.nan
        j = j2
    change = math.nan
    while True:
        if 2 * j.fun.N > nm.max_intervals:       # the change on the last halving, if any, as it was
            return j, j.fun.N, change
        j2 = locate(_resampled(ws, j.fun, halved(j.fun.mesh)), j.p, _leg_theta(th, k, float(j.lam)))
        change = abs(float(j2.lam) - float(j.lam)) if j2 is not None and j2.converged else math.nan
        if not (change > END_CHANGE_RTOL * max(abs(float(j.lam)), END_VALUE_FLOOR)):   # met, or lost (NaN)
            return j, j.fun.N, change
        # the defect is met but the end still moves by more than END_CHANGE_RTOL when the mesh is
        # halved (stress-run case c0092, a fold in hold-up at 23.748 moving 3.0e-5 on 50 intervals):
        # go on from the halved mesh (what was measured there is its change against the coarser)
        j = j2


#: the smallest steps (fractions of a leg) of the successive attempts of a leg: a short walk
#: first, then the end is located from where it stopped; closer only if it was not located
MIN_STEPS = (1.0 / 64, 1.0 / 4096)


@dataclass
class Leg:
    """One leg of a path (:func:`walk_leg`): the solution at its end, or where the branch ended."""

    k: int
    start: float
    value: float
    solution: object = None         # at the leg's end (verified by continue_exact), or None
    end: End | None = None          # the located end of the branch on the leg
    near_end: object = None         # the walk's last point before the end (unverified)
    reached: object = None          # the last point reached (unverified), when it stopped unlocated
    through: list = field(default_factory=list)   # folds passed where a segment vanished (past_vanishing)
    status: str = ""
    steps: int = 0
    seconds: float = 0.0
    skipped: int = 0                # failed remedies its walks did not retry (continue_exact's memo)

    def row(self) -> tuple:
        return (self.k, self.start, self.value, self.status, self.steps, self.seconds)


def walk_leg(solver, sol, k: int, value: float, verify: bool = True, _depth: int = 0, _retry: bool = False,
             second_pass: bool = True) -> Leg:
    """Continue ``sol`` to theta[k] = value (:meth:`continue_exact`, a short walk first, see
    :data:`MIN_STEPS`); where it stops, locate the end ahead (:func:`locate_end`).  ``verify``:
    False leaves the leg's end unverified (a waypoint).  ``second_pass``: a leg that stops with
    nothing located is walked once more with every failed remedy retried (the stress runner keeps
    that for its last start, the anchor)."""
    t0 = time.perf_counter()
    leg = Leg(k, float(sol.theta[k]), float(value))
    target = _leg_theta(sol.theta, k, value)
    here = sol
    for ms in MIN_STEPS:
        new, walk = solver.continue_exact(here, target, min_step=ms, verify=verify,
                                          retry_remedies=_retry or ms == MIN_STEPS[-1])
        leg.steps += walk.steps
        leg.skipped += getattr(walk, "remedies_skipped", 0)
        if new is not None:
            leg.solution, leg.status = new, walk.status
            break
        here = _where_stopped(solver, here, target, walk)
        th = here.theta
        if walk.status == "time limit":          # the solver's deadline (numerics.time_limit_s)
            leg.reached, leg.status = here, walk.status
            break
        end = locate_end(solver, walk.state, th, k, value, allow_edge=ms == MIN_STEPS[-1])
        if end is not None and end.layer is not None:       # not an end: the layer family goes on
            past = past_junction(solver, end, value) if _depth < 4 else None
            if past is None:
                # the junction's topology does not go on: a fold of this family may end the branch
                # before it (stress-run case c0483: a junction 2.8e-3 rad ahead, past the vanishing
                # fold 1e-5 rad ahead); looked for up to the junction only (beyond it the pinned
                # base's weight is negative)
                end = locate_end(solver, walk.state, th, k, end.value, allow_edge=ms == MIN_STEPS[-1], junction=False)
            else:
                _walk_on(solver, leg, end, past, value, verify, _depth, "a segment appears or vanishes", second_pass)
                break
        if end is None and ms == MIN_STEPS[-1]:
            # nothing located near where the finest walk stopped: a depth that runs away, else the
            # family followed by arclength to a fold further on (a vanishing fold is passed below)
            end = (depth_divergence(solver, walk.state, th, k, value, float(sol.H))
                   or arclength_end(solver, walk.state, th, k, value))
        if end is not None and end.kind == "fold" and end.vanishing is not None and (end.pinned or _depth >= 4):
            end.without = ("the family without it was not tried (a pinned base)" if end.pinned else
                           "the family without it was not tried (four such points passed on this leg already)")
        elif end is not None and end.kind == "fold" and end.vanishing is not None:
            past = past_vanishing(solver, end, value)
            if past is not None:       # the segment vanishes at the fold and the family without it goes on
                _walk_on(solver, leg, end, past, value, verify, _depth, "a segment vanishes at a fold of its family",
                         second_pass)
                break
            if solver._deadline is not None and time.perf_counter() > solver._deadline:
                # the case's time limit, not the family, stopped it: not an end
                leg.reached, leg.status = here, "time limit (solving the family without a vanishing segment)"
                break
        if end is not None:
            leg.end, leg.near_end, leg.status = end, here, f"ends at {end.value:.10g}"
            break
        leg.reached, leg.status = here, walk.status
    if (second_pass and leg.solution is None and leg.end is None and not _retry and leg.skipped
            and not leg.status.startswith("time limit")
            and not (solver._deadline is not None and time.perf_counter() > solver._deadline)):
        # stopped with nothing located: the leg once more with every failed remedy retried at the
        # shorter steps (its walks skip those retries to save time; stress-run case c0483 reaches
        # its vanishing fold only with them).  Not when no retry was skipped: the same walks again.
        again = walk_leg(solver, sol, k, value, verify, _depth, _retry=True)
        again.steps += leg.steps
        if again.solution is not None or again.end is not None:
            leg = again
    leg.seconds = time.perf_counter() - t0
    return leg


def _walk_on(solver, leg: Leg, end: End, past, value: float, verify: bool, depth: int, what: str,
             second_pass: bool = True) -> None:
    """The rest of ``leg`` from ``past``, the solution just beyond the point ``end`` that is not an
    end of the branch (:func:`past_junction`, :func:`past_vanishing`): walked as a leg of its own
    (:func:`walk_leg`, one level deeper) and merged into ``leg``, whose status lists the points
    passed (``what`` happens at them)."""
    leg.through.append(end)
    sub = walk_leg(solver, past, leg.k, value, verify, depth + 1, second_pass=second_pass)
    leg.steps += sub.steps
    leg.solution, leg.end, leg.near_end, leg.reached = sub.solution, sub.end, sub.near_end, sub.reached
    leg.through += sub.through
    leg.status = (f"{sub.status} (through {len(leg.through)} point(s) where {what}: "
                  f"{', '.join(f'{e.value:.8g}' for e in leg.through)})")


def reach(solver, sol, theta_to, deadline: float | None = None, second_pass: bool = True) -> Reached:
    """Continue the exact-interface solution ``sol`` to ``theta_to`` along :func:`plan`'s legs.
    Returns :class:`Reached`: the verified solution at theta_to, or the located end of the
    branch on the leg where it stopped, or (neither) the reason the path failed."""
    if not getattr(solver, "exact", False) or "stacked" not in getattr(sol, "stats", {}):
        raise ValueError("paths follow exact-interface solutions (model.branch_width = 0 and model.chain_width = 0, "
                         "the defaults); this solver or solution is smoothed")
    out = Reached(None, last=sol)
    theta_to = np.asarray(theta_to, float)
    legs = plan(sol.theta, theta_to, safe_inclination(sol.theta, theta_to, solver.options))
    for i, (k, value) in enumerate(legs):
        if deadline is not None and time.perf_counter() > deadline:
            out.timed_out = True
            out.reason = f"the time limit stopped the path before its leg in {mdl.PARAMETER_NAMES[k]}"
            return out
        final = i == len(legs) - 1
        leg = walk_leg(solver, sol, k, value, verify=final, second_pass=second_pass)   # waypoints: not verified
        out.legs.append(leg.row())
        if leg.end is not None:
            out.end, out.near_end = leg.end, leg.near_end
            out.reason = f"the branch ends at {leg.end.text()}"
            return out
        new = leg.solution
        # stopped by the deadline: in a walk (also one inside a passed point, whose status says so
        # after "time limit"), or anywhere else once it has passed (an end's location, a walk of
        # depth_divergence, the final leg's halvings skipped)
        late = deadline is not None and time.perf_counter() > deadline
        if new is None and (leg.status.startswith("time limit") or late):
            out.timed_out = True
            out.reason = (f"the time limit stopped the leg in {mdl.PARAMETER_NAMES[k]} from {leg.start:.6g} "
                          f"towards {value:.6g} at {leg.reached.theta[k]:.6g}")
            return out
        if new is None:
            out.reason = (f"continuation in {mdl.PARAMETER_NAMES[k]} from {leg.start:.6g} towards {value:.6g} "
                          f"stopped at {leg.reached.theta[k]:.6g} ({leg.status}) and no fold or junction was "
                          "located ahead of it")
            return out
        if final and not new.converged:
            out.timed_out = late
            out.reason = (f"the leg in {mdl.PARAMETER_NAMES[k]} ended unverified"
                          + (" (the time limit had passed)" if late else "") + f": {new.message}")
            return out
        sol = new
        if final:
            out.last = new
    out.solution = sol
    return out


def distinct(a, b, rtol: float = 1e-6) -> bool:
    """Two solutions of one case differ (depth or mean velocity by more than ``rtol``)."""
    return not (math.isclose(a.H, b.H, rel_tol=rtol) and math.isclose(a.U, b.U, rel_tol=rtol))


def solutions_across_folds(solver, sol, k: int = P.inclination_rad, span: float = math.radians(2.0),
                           max_solutions: int = 6) -> list:
    """The steady solutions at ``sol``'s case found by going round the ends of its branch in
    theta[k] within ``span`` on either side (:func:`walk_leg` to theta[k] +- span, and at a located
    junction or smooth fold :func:`other_side` back to the case), and likewise from each solution
    found: [(Solution, how it was found)], ``sol`` first."""
    found = [(sol, "the default solve")]
    queue = [(sol, "the default solve")]
    lam0 = float(sol.theta[k])
    while queue and len(found) < max_solutions:
        cur, how = queue.pop(0)
        for d in (+1, -1):
            leg = walk_leg(solver, cur, k, lam0 + d * span)
            if leg.end is None or leg.end.kind not in ("junction", "fold"):
                continue
            other = other_side(solver, leg.end, sol.theta)
            if other is None or not all(distinct(other, s) for s, _ in found):
                continue
            what = f"round the {leg.end.kind} at {parameter_text(k, leg.end.value)} from {how}"
            found.append((other, what))
            queue.append((other, what))
    return found


def other_side(solver, end: End, theta_back, fraction: float = 1e-3):
    """The solution on the far side of the located ``end`` (a junction or a smooth fold of the
    branch a path followed), continued back to ``theta_back`` (the case): another steady solution
    there, or None.  At a junction the far side is the family with a collisional base layer
    (:func:`layer_family`), started a ``fraction`` of the way back with the layer its tangent gives;
    at a smooth fold the branch is followed round it by pseudo-arclength
    (:func:`~kinetic_bvp.bvp.arclength.follow_branch`, two steps past the fold)."""
    from .exact import stacked_solution
    k = end.k
    back = float(np.asarray(theta_back, float)[k])
    lam_j = end.value
    if end.kind == "junction":
        fam, slope = layer_family(solver, end.segments, end.fun, end.p, end.theta, k)
        if fam is None or not np.isfinite(slope):
            return None
        start = layer_start(solver, end, (fam, slope), lam_j + fraction * (back - lam_j))
        if start is None:
            return None
    elif end.kind == "fold":
        ws = solver.interfaces.workspace(end.segments, end.pinned)
        b = al.follow_branch(ws, end.fun, end.p, end.theta, k, direction=int(np.sign(back - lam_j)), ds=0.02,
                             max_steps=4, locate=False)
        if len(b.points) < 2:
            return None
        q = b.points[-1]
        start = stacked_solution(solver, _leg_theta(end.theta, k, q.lam), end.segments, q.fun, q.p, end.pinned, {})
    else:
        return None
    new, _ = solver.continue_exact(start, np.asarray(theta_back, float))
    return new if new is not None and new.converged else None
