"""The folds of the incline's dense branch on exact interfaces, and their curves in two parameters
(issue 15; ``scripts/folds.py``, docs/envelope.md).

The dense flow loosens its base to the branch switch and pins there (its dense weight w, the
last unknown of the pinned stacked problem, falls from 1 to 0); the flow with a collisional base
layer thins that layer to nothing; the two families meet where w = 0 with the layer empty, both on
the same side in the continued parameter: the fold is that junction, a corner of the solution
curve rather than a smooth turning point (dg/dw is regular there).  :func:`junction` locates it by
:func:`kinetic_bvp.bvp.arclength.locate_where` (w = 0 imposed, the parameter free);
:func:`junction_curve` follows it in a second parameter (a fold curve, the boundary of existence
of the branch), reading the segments again after every point: a segment that vanishes or a new
crossing along the curve is re-stacked and located again.
"""
from __future__ import annotations

import numpy as np

from ...bvp import arclength as al
from ...bvp.stacked import unstack
from .exact import drop_segment, restack, stacked_topology


def junction(solver, labels, fun, p, theta, k: int) -> al.Junction:
    """The junction (fold) of the pinned family with segments ``labels`` through the stacked
    solution (fun, p) at theta, with theta[k] free."""
    ws = solver.interfaces.workspace(tuple(labels), True)
    return al.locate_where(ws, fun, p, theta, k, len(labels), 0.0)


def _retopologise(solver, labels, j: al.Junction, theta):
    """(labels, fun, p) of the junction's own topology, or None if it is the one solved."""
    new, ifaces, whole, ends = stacked_topology(solver, j.fun, j.p, theta, True)
    if new == tuple(labels):
        return None
    if new is None:                       # a segment solved to nothing: without it
        new, ifaces = drop_segment(labels, list(ends[1:-1]), int(np.argmin(np.diff(ends))))
    return _restacked(solver, labels, j.p, whole, j.fun.mesh, new, ifaces)


def _restacked(solver, labels, p, whole, mesh, new, ifaces):
    """(new labels, start, unknowns) of the pinned problem of ``new`` from the profile ``whole``,
    keeping H and the base unknowns of ``p`` (a problem of segments ``labels``)."""
    start = restack(solver, whole, mesh, new, ifaces, True)
    return tuple(new), start, np.array([p[0]] + list(ifaces) + list(np.asarray(p, float)[len(labels):]))


def _without_thinnest(solver, labels, fun, p, thin: float = 0.25):
    """(labels, fun, p) restacked without the thinnest segment, if thinner than ``thin`` of the depth."""
    m = len(labels)
    if m < 2:
        return None
    ends = np.concatenate([[0.0], np.asarray(p, float)[1:m], [1.0]])
    gone = int(np.argmin(np.diff(ends)))
    if np.diff(ends)[gone] >= thin:
        return None
    _, whole, _ = unstack(fun, p, 6, 1)
    new, ifaces = drop_segment(labels, list(ends[1:-1]), gone)
    return _restacked(solver, labels, p, whole, fun.mesh, new, ifaces)


def junction_curve(solver, labels, fun, p, theta, k_free: int, k_step: int, values, max_halvings: int = 8):
    """The fold curve: for each value of theta[k_step] (in order, from the junction of (fun, p) at
    ``theta``), the junction with theta[k_free] free.  Returns a list of dicts (the stepped value,
    the located one, H, the segments, Newton steps); the curve stops where a point cannot be
    located after ``max_halvings`` halvings of the step towards it (the record's last entry says so).
    A step whose Newton fails is tried again without its thinnest segment if thinner than 0.25 of
    the depth (a pair of crossings of the chain switch merges with a finite slope: the chain segment
    is 0.15 of the depth at hold-up 3.3 and gone at 3.25 along the 28-deg family); the topology
    of every located point is checked."""
    labels = tuple(labels)
    theta = np.asarray(theta, float).copy()
    j = junction(solver, labels, fun, p, theta, k_free)
    if not j.converged:
        return [{"value": float(theta[k_step]), "located": None, "message": j.message}]
    theta[k_free] = j.lam
    out = [{"value": float(theta[k_step]), "located": float(j.lam), "H": float(j.p[0]),
            "segments": list(labels), "iterations": j.iterations}]
    cur = (labels, j.fun, j.p, theta.copy())
    for v in values:
        target, done, halvings = float(v), False, 0
        frm = float(cur[3][k_step])
        while halvings <= max_halvings:
            labels, fun, p, th = cur
            th = th.copy()
            th[k_step] = target
            j = junction(solver, labels, fun, p, th, k_free)
            for _ in range(3):                  # a segment vanished or appeared on the way
                if not j.converged:
                    break
                th[k_free] = j.lam
                new = _retopologise(solver, labels, j, th)
                if new is None:
                    break
                labels, fun, p = new
                j = junction(solver, labels, fun, p, th, k_free)
            if not j.converged and (thin := _without_thinnest(solver, labels, fun, p)) is not None:
                j2 = junction(solver, thin[0], thin[1], thin[2], th, k_free)
                if j2.converged:                # a thin segment vanished on the step
                    labels, j = thin[0], j2
            if j.converged and _retopologise(solver, labels, j, th) is None:
                th[k_free] = j.lam
                cur = (labels, j.fun, j.p, th)
                if target == float(v):
                    done = True
                    break
                frm, target = target, float(v)        # the rest of the way in one step again
                continue
            halvings += 1
            target = 0.5 * (frm + target)
        if not done:
            out.append({"value": float(v), "located": None,
                        "message": f"not located (the step from {frm:g} halved {max_halvings} times)"})
            return out
        out.append({"value": float(v), "located": float(j.lam), "H": float(j.p[0]), "segments": list(labels),
                    "iterations": j.iterations})
    return out
