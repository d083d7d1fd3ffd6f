"""The incline's switches as exact interfaces (issue 14; the default, model.branch_width = 0 and
model.chain_width = 0).

The model is piecewise smooth: at nu = nu_switch the constitutive relations change branch, and
in the dense branch the chain-length rule of eq. (33) switches where its criterion crosses 1.
Instead of blending them, :class:`~kinetic_bvp.scenes.incline.solver.InclineSolver` splits the
depth into segments, each on one fixed side of every switch, and solves them together with the
interface positions as unknowns (:mod:`kinetic_bvp.bvp.stacked`).  A segment's label
(:data:`BRANCH_NAMES`): 0 collisional; 1 dense (with L = d when the chain rule is sharp); 2 dense
with L = L_20.

The interface conditions (:func:`interface_conditions`):

* the branch switch, in the reading ``model.branch_blend``: ``consistent`` (the default) keeps
  S, u, Q, T, V and p/T (hence p) continuous, with the dense side at nu_switch, so nu jumps:
  the y-momentum balance (31) holds across the interface; ``piecewise`` keeps the six states
  continuous (nu = nu_switch on both sides), so p jumps with p/T: the printed ODE (32)
  integrated through the switch;
* the chain switch: every state continuous and the switch zero (L_20 = d in rule max, where L
  is continuous; the printed criterion = 1 in rule printed, where L jumps).

The topology comes from the smoothed start (the model blended over numerics.homotopy_width,
solved by the usual starts and continuation): the sign changes of the switches along it
(:func:`node_topology`); after each solve a new crossing inside a segment, or a segment the solve
shrinks to nothing, changes it (:meth:`InclineSolver.sharpen`).  ``scripts/exact_limit.py``
compares the result with the smoothed models at decreasing widths (docs/model.md).
"""
from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache

import numpy as np

from ...bvp.continuation import StepControl, follow, tangent_predictor
from ...bvp.driver import refine, refit
from ...bvp.error import DefectControl, relative_defect
from ...bvp.mesh import graded_mesh
from ...status import Status

from ...physics import model as mdl
from ...physics.model import ModelOptions
from typing import NamedTuple

from ...bvp.mesh import MeshFunction
from .problem import make_bvp, physical_states


class Stacked(NamedTuple):
    """The stacked solution behind an exact-interface :class:`Solution` (``stats["stacked"]``, not
    saved): its segment labels, the stacked MeshFunction and unknowns p = [H, interfaces, base
    unknowns], the solve's variable scales, and whether the base is pinned."""

    labels: tuple
    fun: MeshFunction
    p: np.ndarray
    x_scale: np.ndarray
    p_scale: np.ndarray
    pinned: bool


# ----------------------------------------------------------------------------------------------
# Exact interfaces in the incline solver (the default: model.branch_width = 0)

#: A segment thinner than this fraction of the depth is a layer about to vanish: the first solve of
#: a topology with one is Newton's alone and, failing, drops it; such a layer that a solve asks for and
#: then loses is reported as a pinned switch (:func:`sharpen`, :func:`continue_exact`).
THIN_LAYER = 1e-3

#: The label of a segment: the branch of the constitutive relations and, with the chain-length rule
#: sharp (model.chain_width = 0), its side of that rule.  Label 1 is the dense branch with L = d
#: when the chain rule is sharp, and the dense branch with the rule as configured otherwise.
BRANCH_NAMES = {0: "collisional", 1: "dense", 2: "dense with chains"}


def branch_name(b: int, opts: ModelOptions) -> str:
    """The name of a segment label under these options ('dense, L = d' with a sharp chain rule)."""
    if b == 0:
        return "collisional"
    if not chain_is_sharp(opts):
        return "dense"
    return "dense, L = d" if b == 1 else "dense, L = L_20"


def chain_is_sharp(opts: ModelOptions) -> bool:
    """The chain-length switch of (33) is an exact interface too (model.chain_width = 0)."""
    return opts.chain_width == 0


@lru_cache(maxsize=32)
def branch_options(opts: ModelOptions, b: int) -> ModelOptions:
    """The options of a segment labelled ``b`` (:data:`BRANCH_NAMES`): the switch at nu_switch moved
    out of reach (sharp) and, with a sharp chain rule, L = d (1) or L = L_20 (2) everywhere."""
    o = replace(opts, branch_width=0.0, branch_blend="piecewise", nu_switch=2.0 if b == 0 else -1.0)
    if b and chain_is_sharp(opts):
        o = replace(o, chain_rule="diameter" if b == 1 else "formula")
    return o


def volume_fraction(y, opts: ModelOptions, transformed: bool):
    """nu from the solver states (CasADi or numpy)."""
    return physical_states(y, opts, transformed)[2]


def _dense(y, th, opts: ModelOptions, transformed: bool):
    """Material functions of the dense branch at solver states y (CasADi or numpy)."""
    x = physical_states(y, opts, transformed)
    return mdl.material_functions(x[2], x[4], x[0], th[mdl.P.restitution], th[mdl.P.chain_constant],
                                  replace(opts, branch_width=0.0, branch_blend="piecewise", nu_switch=-1.0))


def chain_switch(y, th, opts: ModelOptions, transformed: bool):
    """The chain-length switch of (33) at solver states y: L_20 - 1 (rule max) or the printed
    criterion - 1; L = L_20 where it is positive (:attr:`~kinetic_bvp.physics.model.MaterialState.chain`)."""
    return _dense(y, th, opts, transformed).chain


def interface_conditions(opts: ModelOptions, transformed: bool, labels):
    """``interface(j, yl, yr, p, theta)`` of :func:`kinetic_bvp.bvp.stacked.stacked_bvp` between the
    segments j and j + 1 of ``labels``.

    Between a collisional and a dense segment, the branch switch in the reading ``opts.branch_blend``:

    * ``piecewise``: the six solver states continuous, and nu = nu_switch there;
    * ``consistent``: S, u, Q, T and V continuous and p/T too (hence p), and the dense side at
      nu = nu_switch (so nu jumps to the collisional value with the same p/T).

    Between the two dense segments (a sharp chain rule), the chain switch: every state continuous
    (L enters only the dissipation, so Q' jumps with L in rule printed and is continuous in rule
    max) and the chain switch zero.
    """
    nsw = opts.nu_switch

    def phi(y, th, b):
        v = volume_fraction(y, opts, transformed)
        return mdl.material_functions(v, 1.0 + 0.0 * v, 0.0 * v, th[mdl.P.restitution], th[mdl.P.chain_constant],
                                      branch_options(opts, b)).phi

    def interface(j, yl, yr, p, th):
        bl, br = labels[j], labels[j + 1]
        if bl and br:
            return [yr[q] - yl[q] for q in range(6)] + [chain_switch(yl, th, opts, transformed)]
        if opts.branch_blend == "piecewise":
            return [yr[q] - yl[q] for q in range(6)] + [volume_fraction(yl, opts, transformed) - nsw]
        dense_side = yl if bl else yr
        return ([yr[q] - yl[q] for q in (0, 1, 3, 4, 5)]
                + [phi(yr, th, br) - phi(yl, th, bl), volume_fraction(dense_side, opts, transformed) - nsw])
    return interface


def pinned_base_conditions(opts: ModelOptions, transformed: bool):
    """(k, ``bc(y0, p, q, theta)``) of a base pinned at the branch switch: nu(0) = nu_switch, and the
    base conditions (36)-(38) on the material functions blended by an unknown weight q[0] in [0, 1]
    of the dense branch.  This is the limit of the smoothed problems whose base stays inside the
    blend as its width goes to 0 (the classical problem has no solution there: a dense base would
    need nu(0) < nu_switch, a collisional base layer a negative thickness).

    In the piecewise reading the blend is the one at nu_switch (nu continuous, p jumping with
    the weight).  In the consistent reading p is continuous: the collisional side is taken at its
    consistent partner nu_c (an unknown q[1], with (p/T)_collisional(nu_c) = (p/T)_dense(nu_switch)),
    so the weight 1 is a dense base at nu_switch and the weight 0 the limit of a vanishing
    collisional base layer, and p(0) is the dense side's for every weight.  k: the number of
    unknowns q (1 or 2)."""
    sharp = replace(opts, branch_width=0.0, branch_blend="piecewise")
    nsw = opts.nu_switch
    consistent = opts.branch_blend == "consistent"

    def bc(y, p, q, th):
        x = physical_states(y, opts, transformed)
        if not consistent:
            return list(mdl.base_residuals(x, th, sharp, weight=q[0])) + [x[2] - nsw]
        S, T, w, nu_c = x[0], x[4], q[0], q[1]
        e, c = th[mdl.P.restitution], th[mdl.P.chain_constant]
        md = mdl.material_functions(x[2], T, S, e, c, branch_options(opts, 1))
        mc = mdl.material_functions(nu_c, T, S, e, c, branch_options(opts, 0))
        mix = mdl.MaterialState(**{k: getattr(mc, k) + w * (getattr(md, k) - getattr(mc, k))
                                   for k in mdl.MaterialState.__dataclass_fields__})
        mix.p = md.p
        return (list(mdl.base_residuals(x, th, sharp, material=mix)) + [x[2] - nsw, mc.phi - md.phi])
    return (2 if consistent else 1), bc


def consistent_partner(theta, opts: ModelOptions) -> float:
    """nu_c < nu_switch with (p/T)_collisional(nu_c) = (p/T)_dense(nu_switch): where the consistent
    reading's nu jumps to (0.4783 at e = 0.6).  Bisection on [0.3, nu_switch] (the collisional p/T
    increases with nu there)."""
    e, c = float(theta[mdl.P.restitution]), float(theta[mdl.P.chain_constant])

    def phi(nu, b):
        return float(mdl.material_functions(nu, 1.0, 0.0, e, c, branch_options(opts, b)).phi)
    target, lo, hi = phi(opts.nu_switch, 1), 0.3 * opts.nu_switch, opts.nu_switch
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if phi(mid, 0) < target else (lo, mid)
    return 0.5 * (lo + hi)


def node_labels(y, theta, opts: ModelOptions, transformed: bool):
    """(label per column of the solver states y, nu - nu_switch, the chain switch)."""
    s_nu = volume_fraction(y, opts, transformed) - opts.nu_switch
    lab = (s_nu >= 0).astype(int)
    s_ch = np.zeros_like(s_nu)
    if chain_is_sharp(opts):
        s_ch = np.asarray(chain_switch(y, theta, opts, transformed), float) + 0.0 * s_nu
        lab = np.where(lab == 1, np.where(s_ch > 0, 2, 1), 0)
    return lab, s_nu, s_ch


def crossings(t, lab, s_nu, s_ch, min_gap: float = 1e-9):
    """(labels, interfaces) from labels sampled at increasing t: the label of each segment and
    where it changes, placed by linear interpolation of the switch that changes there; a change
    and its return closer than ``min_gap`` make no segment."""
    labels, ifaces = [int(lab[0])], []
    for i in range(len(lab) - 1):
        b = int(lab[i + 1])
        if b != labels[-1]:
            s = s_ch if (b and labels[-1]) else s_nu
            a = s[i] / (s[i] - s[i + 1]) if s[i] != s[i + 1] else 0.5
            x = float(t[i] + min(max(a, 0.0), 1.0) * (t[i + 1] - t[i]))
            if ifaces and x - ifaces[-1] < min_gap:
                ifaces.pop()
                labels.pop()
                if labels[-1] == b:
                    continue
            ifaces.append(x)
            labels.append(b)
    return tuple(labels), ifaces


def node_topology(fun, theta, opts: ModelOptions, transformed: bool):
    """(labels, interfaces) of a profile (a MeshFunction of solver states): :func:`crossings` of
    the switches at its nodes."""
    return crossings(fun.nodes(), *node_labels(fun.node_values(), theta, opts, transformed))


def segments_topology(pieces, theta, opts: ModelOptions, transformed: bool, skip_base: bool = False):
    """(labels, interfaces) read from the interior nodes of the segments of an exact-interface
    solution (the interface nodes themselves sit on a switch): the solved topology unless a
    segment has a new crossing inside."""
    k = 0 if skip_base else 1                 # a base pinned at the switch sits on it: not read
    t = [pieces[0].mesh[:k]] + [q.nodes()[1:-1] for q in pieces] + [pieces[-1].mesh[-1:]]
    y = [pieces[0].Z[:, :k]] + [q.node_values()[:, 1:-1] for q in pieces] + [pieces[-1].x_end[:, None]]
    return crossings(np.concatenate(t), *node_labels(np.hstack(y), theta, opts, transformed))


def drop_segment(labels, ifaces, j: int):
    """(labels, interfaces) with segment j removed: its neighbours meet at its midpoint, or merge
    if they are on the same branch."""
    labels, ifaces = list(labels), list(ifaces)
    m = len(labels)
    if j == 0:
        return tuple(labels[1:]), ifaces[1:]
    if j == m - 1:
        return tuple(labels[:-1]), ifaces[:-1]
    if labels[j - 1] == labels[j + 1]:
        return tuple(labels[:j] + labels[j + 2:]), ifaces[:j - 1] + ifaces[j + 1:]
    mid = 0.5 * (ifaces[j - 1] + ifaces[j])
    return tuple(labels[:j] + labels[j + 1:]), ifaces[:j - 1] + [mid] + ifaces[j + 1:]


def stacked_topology(solver, fun, p, theta, pinned: bool = False):
    """(labels, interfaces, whole, ends) read from a stacked solution
    (:func:`segments_topology` of its pieces); labels is None where its interfaces are not ordered
    inside (0, 1) (a segment solved to nothing or less)."""
    from ...bvp.stacked import unstack
    pieces, whole, ends = unstack(fun, p, 6, 1)
    if not np.all(np.diff(ends) > 0):
        return None, None, whole, ends
    labels, ifaces = segments_topology(pieces, theta, solver.options, solver.numerics.transformed,
                                       skip_base=pinned)
    return tuple(labels), ifaces, whole, ends


def restack(solver, whole, mesh, labels, ifaces, pinned: bool):
    """The start of the stacked problem of ``labels`` (interfaces ``ifaces``) from a physical profile
    ``whole`` on [0, 1], on ``mesh``."""
    from ...bvp.stacked import stack
    ws = solver.interfaces.workspace(tuple(labels), pinned)
    return stack(lambda t, j: whole(t), mesh, ws.collocation(len(mesh) - 1).tau,
                 [0.0] + list(ifaces) + [1.0], 6)


def topology_text(labels, ends, H, opts: ModelOptions) -> str:
    """'dense 0-15.2 d, collisional 15.2-17.1 d'."""
    return "; ".join(f"{branch_name(b, opts)} {ends[j] * H:.4g}-{ends[j + 1] * H:.4g} d" for j, b in enumerate(labels))


class InterfaceProblems:
    """The incline's stacked problems with exact interfaces: per segment topology (the branch of
    each segment, bottom to top) a :func:`~kinetic_bvp.bvp.stacked.stacked_bvp` and its
    :class:`~kinetic_bvp.bvp.newton.Workspace` (builds shared by every case of one solver)."""

    def __init__(self, options: ModelOptions, transformed: bool, degree: int, scheme: str, policy):
        self.options, self.transformed = options, transformed
        self.degree, self.scheme, self.policy = degree, scheme, policy
        self._ws: dict = {}

    def branch_bvp(self, b: int):
        return make_bvp(branch_options(self.options, b), self.transformed)

    def workspace(self, labels, pinned: bool = False):
        """The stacked problem of ``labels``; ``pinned``: its base pinned at the branch switch
        (:func:`pinned_base_conditions`; the weight is the last unknown parameter)."""
        from ...bvp.newton import Workspace
        from ...bvp.stacked import stacked_bvp
        key = (tuple(labels), bool(pinned))
        if key not in self._ws:
            base = None
            if pinned:
                k, bc = pinned_base_conditions(self.options, self.transformed)
                base = (k, bc, tuple(mdl.BASE_CONDITIONS) + ("base pinned at the switch",
                                                             "consistent partner of the switch")[:k])
            bvp = stacked_bvp([self.branch_bvp(b) for b in labels],
                              interface_conditions(self.options, self.transformed, labels),
                              name="incline, " + " | ".join(branch_name(b, self.options) for b in labels)
                              + (" (base pinned)" if pinned else ""), base=base)
            self._ws[key] = Workspace(bvp, self.degree, self.scheme, self.policy)
        return self._ws[key]

    def pinned_unknowns(self, weight: float, theta) -> list:
        """Start values of the unknowns of a pinned base (:func:`pinned_base_conditions`)."""
        if self.options.branch_blend != "consistent":
            return [weight]
        return [weight, consistent_partner(theta, self.options)]

    @property
    def build_time_s(self) -> float:
        return sum(w.build_time_s for w in self._ws.values())


def halving_change(sol) -> tuple:
    """(relative change of H, of U) when an exact-interface :class:`Solution` of the solver is solved
    again with every interval of its stacked mesh halved (Newton from it): its discretisation error
    in H and U, to first order."""
    from ...bvp.mesh import halved
    from ...bvp.stacked import unstack
    sk = sol.stats["stacked"]
    fun, p = sk.fun, sk.p
    ws = sol.solver.interfaces.workspace(sk.labels, sk.pinned)
    f2, p2, info = ws.solve_on_mesh(sol.theta, halved(fun.mesh), fun, p, method="newton")
    if not info["success"]:
        return float("inf"), float("inf")
    t = np.linspace(0.0, 1.0, 40001)
    U0, U2 = (float(np.trapezoid(unstack(f, q, 6, 1)[1](t)[1], t)) for f, q in ((fun, p), (f2, p2)))
    return abs(float(p2[0]) - sol.H) / sol.H, abs(U2 - U0) / abs(U0)


# ----------------------------------------------------------------------------------------------
# The solve: from the smoothed start to the exact interfaces, and continuation in the exact model
# (InclineSolver.sharpen and InclineSolver.continue_exact are these)

def sharpen(solver, theta, comp, max_passes: int = 3):
    """The exact-interface solution from the converged smoothed solution ``comp``.

    The segments are read from the sign changes of nu - nu_switch along ``comp``; the stacked
    problem of that topology (:class:`~kinetic_bvp.scenes.incline.exact.InterfaceProblems`) is
    solved from it on the first graded mesh and refined on its defect like every solve; if a
    segment then has a crossing inside, or one vanishes, the new topology is solved from the
    last solution (up to ``max_passes`` solves).  Where the smoothed base lies within two widths
    of the switch, the base pinned at it (:func:`~kinetic_bvp.scenes.incline.exact.pinned_base_conditions`)
    is tried first; a collisional base layer that vanishes leaves it pinned too.  The result is
    verified segment by segment.
    """
    from ...bvp.stacked import stack, unstack
    from .solution import Solution
    nm = solver.numerics
    labels, ifaces = node_topology(comp.fun, theta, solver.options, nm.transformed)
    profile, H0, passes, vanished, best, pinned, settled = (lambda t, j: comp.fun(t)), comp.H, [], set(), None, None, False
    pin = False                # the base pinned at the branch switch (its weight the last unknown)
    classic = (labels, ifaces)
    hw = solver.companion.options.branch_width
    if abs(float(comp.profiles["nu"][0]) - solver.options.nu_switch) < 2.0 * hw and any(labels):
        # the smoothed base sits inside the blend: as the width goes to 0 it tends to a base pinned
        # at the switch; that is tried first, the classical topology if it fails
        pin = True
        if labels[0] == 0:
            labels, ifaces = drop_segment(labels, ifaces, 0)
    tried_pin_first = pin
    for _ in range(max_passes + 2):
        ws = solver.interfaces.workspace(labels, pin)
        ws.deadline = solver._deadline
        ends = [0.0] + list(ifaces) + [1.0]
        mesh = graded_mesh(nm.intervals, nm.grading)
        start = stack(profile, mesh, ws.collocation(nm.intervals).tau, ends, 6)
        p0 = np.array([H0] + list(ifaces) + (solver.interfaces.pinned_unknowns(0.5, theta) if pin else []))
        thinnest = int(np.argmin(np.diff(ends)))
        thin = len(labels) > 1 and np.diff(ends)[thinnest] < THIN_LAYER
        # the pinned try that comes first is Newton's alone (where it fails the classical reading
        # follows), and so is a topology with a layer thinner than THIN_LAYER (where it fails the
        # layer is dropped: IPOPT spent 24 s to find such a problem infeasible at 25 deg, hold-up 11)
        fun, p, st = _refined(solver, ws, theta, mesh, start, p0,
                              "newton" if (tried_pin_first and best is None) or thin else "auto")
        passes.append({"segments": [int(b) for b in labels], "interfaces": [float(v) for v in ifaces],
                       "pinned_base": pin, "status": st["status"], "method": st.get("method")})
        last = st
        m = len(labels)
        if not st["success"]:
            # a segment the solve shrank to nothing (its interfaces left [0, 1] or crossed): the
            # switch has left the flow there; solve again without it.  A collisional base layer
            # that vanishes leaves the base pinned at the switch (exact.pinned_base_conditions)
            gone = np.where(np.diff(np.concatenate([[0.0], np.asarray(p[1:m], float), [1.0]])) <= 0)[0]
            if thin and len(gone) == 0:
                gone = np.array([thinnest])
            if pin and tried_pin_first and best is None:
                pin, tried_pin_first = False, False          # no pinned solution: the classical reading
                labels, ifaces = classic
                continue
            if pin or m == 1 or len(gone) == 0 or not np.all(np.isfinite(p)) or best is not None:
                break
            vanished.add(tuple(labels))
            pin = int(gone[0]) == 0 and labels[0] == 0
            labels, ifaces = drop_segment(labels, ifaces, int(gone[0]))
            continue
        pieces, whole, ends = unstack(fun, p, 6, 1)
        best = (tuple(labels), fun, p, st, whole, ends, pin)
        new_labels, new_ifaces = segments_topology(pieces, theta, solver.options, nm.transformed, skip_base=pin)
        if new_labels == tuple(labels) and np.all(np.diff(ends) > 1e-9):
            settled = True
            break
        if pin and new_labels[0] == 0:
            pin = False                  # a collisional base layer after all: the classical reading
        if new_labels in vanished:
            # the layer this solution's switch asks for vanishes when it is solved for: the switch
            # is pinned at the end of the flow; a layer thinner than THIN_LAYER of the depth is reported,
            # not resolved
            edge = min([v for v in new_ifaces] + [1.0], key=lambda v: min(v, 1.0 - v))
            thick = min(edge, 1.0 - edge)
            if thick < THIN_LAYER:
                pinned = (f"the switch sits at the {'free surface' if edge > 0.5 else 'base'}: a layer of "
                          f"{thick * float(p[0]):.2g} d there asks for the other side of it and vanishes when "
                          "solved for; it is not resolved (a pinned switch)")
                settled = True
            break
        labels, ifaces, H0 = new_labels, new_ifaces, float(p[0])
        profile = (lambda w: (lambda t, j: w(t)))(whole)
    if best is None or not settled:
        st = dict(last, topology_passes=passes)
        why = (f"{last['status']}; largest residual {last.get('residual', math.nan):.2e}: {last.get('worst', '')}"
               if best is None else f"the segment topology still changed after {len(passes)} solves")
        sol = Solution.failure(theta, solver, Status.SOLVER_FAILED, (
            f"the smoothed solution (width {nm.homotopy_width:g}) converged, but the exact-interface "
            f"problem from it did not ({why}); segments tried: {[q['segments'] for q in passes]}. Set "
            "model.branch_width to a small width (0.001) to get the smoothed model, or try a warm start "
            "from a converged neighbour."), 0.0)
        sol.companion, sol.stats = comp, {k: v for k, v in st.items() if k != "collocation"}
        return sol
    labels, fun, p, st, whole, ends, pin = best
    st = dict(st, topology_passes=passes, continuation_steps=comp.stats.get("continuation_steps"),
              continuation_path=comp.stats.get("continuation_path", []), pinned=pinned,
              pinned_base_weight=float(p[len(labels)]) if pin else None)
    sol = stacked_solution(solver, theta, labels, fun, p, pin, st)
    sol.companion = comp
    sol.finalize()
    return solver._refine_unverified(theta, sol, sol.stats)


def stacked_solution(solver, theta, labels, fun, p, pin: bool, st: dict):
    """The (not yet verified) :class:`Solution` of a solved stacked problem: segments ``labels``,
    stacked MeshFunction ``fun`` and unknowns ``p`` (pinned base if ``pin``), with its
    :class:`Stacked` and topology in the stats ``st`` of the solve."""
    from ...bvp.stacked import unstack
    from .solution import Solution
    _, whole, ends = unstack(fun, p, 6, 1)
    labels, p = tuple(int(b) for b in labels), np.asarray(p, float)
    st = dict(st, stacked=Stacked(labels, fun, p, st.get("x_scale"), st.get("p_scale"), pin),
              segments_text=topology_text(labels, ends, float(p[0]), solver.options))
    st["pinned_base_weight"] = float(p[len(labels)]) if pin else None
    if st.get("x_scale") is not None:
        st["x_scale"] = np.asarray(st["x_scale"], float).reshape(-1, 6).max(axis=0)
    return Solution.from_segments(theta, whole, ends, labels, float(p[0]), solver, st)

#: Newton's iteration cap in a continuation step of :func:`continue_exact`: the converging steps
#: take 3-8 (a tangent predictor); one that needs more is halved instead of pushed on (a
#: corrector that wanders for 20 iterations near a fold may also land on another branch); full
#: Newton steps (no line search: see :meth:`~kinetic_bvp.bvp.newton.Workspace.solve_on_mesh`)
STEP_ITERATIONS = 10


def continue_exact(solver, sol, theta_to, max_steps: int = 200, min_step: float = 1.0 / 4096, verify: bool = True,
                   retry_remedies: bool = False, path_factor: float | None = None):
    """Follow an exact-interface solution from sol.theta to theta_to in the exact model itself
    (the stacked problem of its segments; natural-parameter continuation with the tangent
    predictor, Newton corrector and mesh refit of :meth:`continuation`).  After each step the
    segments are read again (:func:`~kinetic_bvp.scenes.incline.exact.segments_topology`); a
    changed topology is solved at that point from the current solution (a layer appearing or
    vanishing on the way).  Returns (Solution or None, PathResult): None where the path
    stopped, e.g. at a fold of the family (the step fell below ``min_step``).  ``verify``: False
    returns the solution at theta_to unverified (not finalized: a waypoint of a longer path).
    ``retry_remedies``: a failed remedy of a step (a segment dropped, a pinned weight leaving
    [0, 1]) is tried again at the shorter steps from the same point (off: not, which saves the
    retries that fail; the finest walk of a leg turns it on, paths.walk_leg: stress-run case c0483
    reaches its vanishing fold only with the retries).  ``path_factor``: the meshes of the steps
    are refitted where their defect exceeds path_factor * numerics.defect_tol (default
    numerics.path_defect_factor; the start's mesh too when given: a walk where the coarse path
    meshes fold where the resolved branch does not, :func:`~kinetic_bvp.scenes.incline.paths.depth_divergence`)."""
    from .solver import incline_path
    nm = solver.numerics
    path = incline_path(sol.theta, theta_to)
    sk = sol.stats["stacked"]
    labels, fun0, p0, pin0 = sk.labels, sk.fun, sk.p, sk.pinned

    def topo(fun, p, theta, pin=False):
        labels, ifaces, whole, ends = stacked_topology(solver, fun, p, theta, pin)
        return (labels, ifaces), whole, ends

    tried = {"state": None, "skipped": 0}  # the remedies of failed steps tried from the current point (step)

    def step(state, s0, s1, ds):
        fun, p, info = state
        lab, pin = info["labels"], info["pin"]
        ws = solver.interfaces.workspace(lab, pin)
        start, pg = tangent_predictor(ws, fun, p, path(s0), path(s1))
        f2, p2, st = ws.solve_on_mesh(path(s1), fun.mesh, start, pg, method="newton", max_iter=STEP_ITERATIONS,
                                      line_search=False)
        st = dict(st, labels=lab, pin=pin)
        if tried["state"] is not state:        # a new point of the path: nothing tried from it yet
            tried.update(state=state, whole=None, failed=set())

        def resolve(new, ifaces, new_pin, weight=0.5, why=None):
            """Solve the topology ``new`` at s1 from the current solution (a layer or a pinned
            base appearing or vanishing on the way).  ``why``: the remedy for a failed step this is
            (a segment dropped, a pinned base's weight leaving [0, 1]); one that failed from this
            point is not tried again at a shorter step (the stress run: 303 of 322 such retries
            failed), the step is halved instead."""
            if why is not None and why in tried["failed"] and not retry_remedies:
                tried["skipped"] += 1
                return f2, p2, dict(st, success=False, status=st["status"] + f" (not retried: {why[0]})")
            if tried["whole"] is None:
                tried["whole"] = topo(fun, p, path(s0), pin)[1]
            ws2 = solver.interfaces.workspace(new, new_pin)
            start2 = restack(solver, tried["whole"], fun.mesh, new, ifaces, new_pin)
            q0 = np.array([pg[0]] + list(ifaces)
                          + (solver.interfaces.pinned_unknowns(weight, path(s1)) if new_pin else []))
            f3, p3, st3 = ws2.solve_on_mesh(path(s1), fun.mesh, start2, q0, "newton", max_iter=STEP_ITERATIONS,
                                          line_search=False)
            if why is not None and not st3["success"]:
                tried["failed"].add(why)
            return f3, p3, dict(st3, labels=tuple(new), pin=new_pin)

        m = len(lab)
        pa = np.asarray(p, float)

        def ordered(q):
            return bool(np.all(np.diff(np.concatenate([[0.0], np.asarray(q, float)[1:m], [1.0]])) > 0))
        if not st["success"] or not ordered(p2):
            lengths = np.diff(np.concatenate([[0.0], np.asarray(pg, float)[1:m], [1.0]]))
            gone = int(np.argmin(lengths))
            if m > 1 and lengths[gone] < THIN_LAYER:
                # the predictor shrinks a thin segment to (nearly) nothing: drop it; a collisional
                # base layer that vanishes leaves the base pinned at the switch (weight 0 there)
                new, ifaces = drop_segment(lab, list(pa[1:m]), gone)
                new_pin = pin or (gone == 0 and lab[0] == 0)
                return resolve(new, ifaces, new_pin, float(pa[m]) if pin else 0.0, why=("drop", gone))
            if pin:              # the weight leaves [0, 1]
                if pg[m] < 0.5:      # at the collisional end: a collisional base layer appears
                    return resolve((0,) + tuple(lab), [1e-4] + list(pa[1:m]), False, why=("layer appears",))
                return resolve(lab, list(pa[1:m]), False, why=("base unpins",))  # at the dense end
            return f2, p2, dict(st, success=False)
        (new, ifaces), whole, ends = topo(f2, p2, path(s1), pin)
        if new != tuple(lab):            # a layer appeared or vanished: solve the new topology here
            if not pin and new == (0,) + tuple(lab) and lab[0] != 0:
                # the dense base reaches the switch: first the base pinned at it (weight 1 there)
                out = resolve(lab, list(pa[1:m]), True, 1.0)
                if out[2]["success"]:
                    return out
            return resolve(new, ifaces, pin, float(np.asarray(p2)[m]) if pin else 0.5)
        return f2, p2, st

    def adapt(state, s):
        fun, p, info = state
        ws = solver.interfaces.workspace(info["labels"], info["pin"])
        th = path(s)

        def newton(mesh, frm, pf):
            f2, p2, st = ws.solve_on_mesh(th, mesh, frm, pf, method="newton", max_iter=STEP_ITERATIONS,
                                          line_search=False)
            return f2, p2, dict(st, labels=info["labels"], pin=info["pin"])
        factor = nm.path_defect_factor if path_factor is None else path_factor
        return refit(state, lambda f, pp, inf: relative_defect(f, lambda X: ws.rhs(X, pp, th), inf["x_scale"])[0],
                     newton, factor * nm.defect_tol if s < 1.0 - 1e-12 else nm.defect_tol,
                     nm.degree + 1, (1, 2), nm.max_intervals)

    first = (fun0, np.asarray(p0, float), {"labels": tuple(labels), "pin": pin0})
    if path_factor is not None:              # the start's mesh fitted first (its NLP's variable scales)
        ws0 = solver.interfaces.workspace(tuple(labels), pin0)
        col0 = ws0.collocation(fun0.N)
        xs0 = col0.scales(col0.start_values(fun0, fun0.mesh), first[1], ws0.policy.scale_floor)[0]
        first = adapt((fun0, first[1], dict(first[2], x_scale=xs0)), 0.0)
    walk = follow(path, first, step,
                  StepControl(first=1.0, grow=1.6, easy_iterations=6, min_step=min_step, max_steps=max_steps,
                              hold_after_rejection=True),
                  after_step=adapt, deadline=solver._deadline)
    walk.remedies_skipped = tried["skipped"]     # retries the memo saved (walk_leg's second pass needs them)
    if not walk.ok:
        return None, walk
    fun, p, st = walk.state
    out = stacked_solution(solver, path(1.0), st["labels"], fun, p, st["pin"],
                           dict(st, continuation_steps=walk.steps))
    if not verify:
        return out, walk
    out.finalize()
    return solver._refine_unverified(path(1.0), out, out.stats), walk

def _refined(solver, ws, theta, mesh, start, p0, method: str = "auto"):
    """Solve a stacked problem on ``mesh`` from ``start`` and refine it on its defect (as
    :meth:`_attempt`).  Returns (fun, p, info)."""
    nm = solver.numerics
    fun, p, st = ws.solve_on_mesh(theta, mesh, start, p0, method)
    history = [(len(mesh) - 1, st["method"], st["status"], st["iterations"])]
    iters = st["iterations"]
    if st["success"]:
        def solve(new_mesh, frm, p_from, what="refine"):
            out = ws.solve_on_mesh(theta, new_mesh, frm, p_from, method="auto")
            history.append((len(new_mesh) - 1, out[2]["method"], out[2]["status"], out[2]["iterations"]))
            return out
        control = DefectControl(lambda f, pp, info: relative_defect(
            f, lambda X: ws.rhs(X, pp, theta), info["x_scale"])[0], nm.degree + 1, nm.max_intervals)
        out = refine((fun, p, st), control, solve, nm.defect_tol, nm.max_refinements, nm.max_intervals,
                     solver._deadline)
        fun, p, st = out.state
        iters = sum(h[3] for h in history)
    return fun, p, dict(st, history=history, iterations_total=iters)
