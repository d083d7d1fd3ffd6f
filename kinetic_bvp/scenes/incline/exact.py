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

from dataclasses import replace
from functools import lru_cache

import casadi as ca
import numpy as np

from ...physics import model as mdl
from ...physics.model import ModelOptions
from .problem import make_bvp


# ----------------------------------------------------------------------------------------------
# Exact interfaces in the incline solver (the default: model.branch_width = 0)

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
    return opts.nu_singular * (1.0 - _exp(-y[2])) if transformed else y[2]


def _exp(v):
    return ca.exp(v) if isinstance(v, (ca.SX, ca.MX)) else np.exp(v)


def _dense(y, th, opts: ModelOptions, transformed: bool):
    """Material functions of the dense branch at solver states y (CasADi or numpy)."""
    nu = volume_fraction(y, opts, transformed)
    T = _exp(y[4]) if transformed else y[4]
    return mdl.material_functions(nu, T, y[0], th[mdl.P.restitution], th[mdl.P.chain_constant],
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
    nus, nsw = opts.nu_singular, opts.nu_switch
    consistent = opts.branch_blend == "consistent"

    def bc(y, p, q, th):
        x = [y[0], y[1], nus * (1.0 - _exp(-y[2])) if transformed else y[2], y[3],
             _exp(y[4]) if transformed else y[4], y[5]]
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
    labels, fun, p = sol.stats["stacked"][:3]
    ws = sol.solver.interfaces.workspace(labels, sol.stats["stacked"][5])
    f2, p2, info = ws.solve_on_mesh(sol.theta, halved(fun.mesh), fun, p, method="newton")
    if not info["success"]:
        return float("inf"), float("inf")
    t = np.linspace(0.0, 1.0, 40001)
    U0, U2 = (float(np.trapezoid(unstack(f, q, 6, 1)[1](t)[1], t)) for f, q in ((fun, p), (f2, p2)))
    return abs(float(p2[0]) - sol.H) / sol.H, abs(U2 - U0) / abs(U0)
