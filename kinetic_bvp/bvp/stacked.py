"""Multipoint problems as one two-point BVP with separated conditions: segments stacked with
alternating direction.

A piecewise-smooth problem with its switches as unknown interfaces 0 < xi_1 < ... < xi_{m-1} < 1
(:mod:`kinetic_bvp.bvp.piecewise`) couples the end of segment j to the start of segment j + 1.
:class:`~kinetic_bvp.bvp.collocation.Collocation` needs separated conditions (its Jacobian is
block-banded only then), so the segments are stacked on one variable s in [0, 1] with
alternating direction (Ascher & Russell, "Reformulation of boundary value problems into
'standard' form", SIAM Review 23, 1981, Sec. 3): segment j runs forward, t = e_j + L_j s, if j is
even and backward, t = e_{j+1} - L_j s, if j is odd (e_0 = 0, e_j = xi_j, e_m = 1, L_j = e_{j+1} - e_j).
Every interface then sits at one end of s: the interface between j and j + 1 is at s = 1 for j
even and at s = 0 for j odd, and all conditions are separated:

* at s = 0: the base conditions of segment 0, the interfaces after odd segments, and the top
  conditions if the last segment is odd;
* at s = 1: the interfaces after even segments, and the top conditions if the last segment is even.

Each segment has its own fixed branch (a :class:`~kinetic_bvp.bvp.problem.BVP` whose f holds
there); its states obey dy_j/ds = +-L_j f_{b_j}(y_j, p, theta).  The unknown parameters are
[p, xi_1..xi_{m-1}].  An interface supplies n + 1 conditions (its matching conditions and the
switch condition, :func:`stacked_bvp`).

:func:`stack` and :func:`unstack` convert between a physical profile on [0, 1] and the stacked
:class:`~kinetic_bvp.bvp.mesh.MeshFunction`; :func:`unstack` returns each segment as its own
MeshFunction in physical t (its own end value, so a state that jumps at an interface keeps both
sides) and their concatenation, on which a jump is represented exactly: the collocation
polynomial of an interval is fixed by its own nodes.
"""
from __future__ import annotations

from typing import Callable, Sequence

import casadi as ca
import numpy as np

from .mesh import MeshFunction, mesh_nodes
from .problem import BVP


def forward(j: int) -> bool:
    """Segment j runs forward in s (t increases with s)."""
    return j % 2 == 0


def segment_ends(p, n_p: int, m: int) -> list:
    """[0, xi_1, .., xi_{m-1}, 1] from the stacked unknown parameters (numbers or symbols)."""
    return [0.0] + [p[n_p + k] for k in range(m - 1)] + [1.0]


def stacked_bvp(branches: Sequence[BVP], interface: Callable, name: str = "stacked", base: tuple | None = None) -> BVP:
    """The stacked BVP of segments with the fixed branches ``branches`` (bottom to top; all with
    the same n_x, n_p, n_theta).

    ``interface(j, yl, yr, p, theta)`` -> n + 1 conditions at the interface between segments j and
    j + 1 (yl the end of j, yr the start of j + 1, p the problem's own unknowns): its matching
    conditions (continuity yr - yl by default, or jump conditions) and the switch condition.
    The base conditions are segment 0's ``bc_a``, the top conditions the last segment's ``bc_b``;
    ``base = (k, bc, names)`` replaces the base conditions by ``bc(y0, p, q, theta)``, with k more
    unknown parameters q in [0, 1] (after the interfaces) and k more conditions (a generalised
    base condition, for example a base pinned at a switch with its branch weight unknown).
    """
    m = len(branches)
    b0 = branches[0]
    n, n_p, n_th = b0.n_x, b0.n_p, b0.n_theta
    if any((b.n_x, b.n_p, b.n_theta) != (n, n_p, n_th) for b in branches):
        raise ValueError("the branches of a stacked problem must have the same states and parameters")

    def seg(x, j):
        return x[j * n:(j + 1) * n]

    def f(x, P, th):
        p = P[:n_p]
        e = segment_ends(P, n_p, m)
        rows = []
        for j, b in enumerate(branches):
            L = e[j + 1] - e[j]
            rows.append((L if forward(j) else -L) * b.rhs(seg(x, j), p, th))
        return ca.vertcat(*rows)

    k_extra = base[0] if base else 0

    def conds(x, P, th, at_start: bool):
        p = P[:n_p]
        out = []
        if at_start and base:
            out.append(ca.vertcat(*base[1](seg(x, 0), p, P[n_p + m - 1:n_p + m - 1 + k_extra], th)))
        elif at_start:
            out.append(branches[0].bca(seg(x, 0), p, th))
        for j in range(m - 1):
            if forward(j) != at_start:           # the interface after j sits at this end
                out.append(ca.vertcat(*interface(j, seg(x, j), seg(x, j + 1), p, th)))
        if forward(m - 1) != at_start:
            out.append(branches[-1].bcb(seg(x, m - 1), p, th))
        out = ca.vertcat(*out)
        return [out[i] for i in range(out.numel())]

    def names(kind_a: bool):
        out = (list(base[2]) if base else list(b0.bc_a_names)) if kind_a else []
        for j in range(m - 1):
            if forward(j) != kind_a:
                out += [f"interface {j + 1}: {c}" for c in _interface_names(n, b0.x_names)]
        if forward(m - 1) != kind_a:
            out += list(b0.bc_b_names)
        return out

    lbx = list(b0.lbx) if b0.lbx is not None else [-np.inf] * n
    ubx = list(b0.ubx) if b0.ubx is not None else [np.inf] * n
    lbp = list(b0.lbp) if b0.lbp is not None else [-np.inf] * n_p
    ubp = list(b0.ubp) if b0.ubp is not None else [np.inf] * n_p
    return BVP(n_x=n * m, n_p=n_p + m - 1 + k_extra, n_theta=n_th, f=f,
               bc_a=lambda x, P, th: conds(x, P, th, True), bc_b=lambda x, P, th: conds(x, P, th, False),
               x_names=[f"{q}[{j + 1}]" for j in range(m) for q in b0.x_names],
               p_names=list(b0.p_names) + [f"xi_{k + 1}" for k in range(m - 1)] + [f"q_{k + 1}" for k in range(k_extra)],
               eq_names=[f"{q}[{j + 1}]" for j in range(m) for q in b0.eq_names],
               bc_a_names=names(True), bc_b_names=names(False),
               lbx=lbx * m, ubx=ubx * m, lbp=lbp + [0.0] * (m - 1 + k_extra), ubp=ubp + [1.0] * (m - 1 + k_extra), name=name)


def segment_of(name: str):
    """The segment (0-based) of a state, equation or column name of a stacked problem
    ('x-momentum (29)[2]' -> 1), or None for a name without one (a boundary condition, H)."""
    if not name.endswith("]") or "[" not in name:
        return None
    return int(name.rsplit("[", 1)[1][:-1]) - 1


def _interface_names(n, x_names):
    return [f"matching {k + 1}" for k in range(n)] + ["switch"]


def stack(profile: Callable, mesh, tau, ends, n: int) -> MeshFunction:
    """The stacked MeshFunction on ``mesh`` (in s) of a physical profile: ``profile(t, j)`` gives
    the states (n x len(t)) of segment j at physical t in [ends[j], ends[j+1]] (its own side of
    a jump)."""
    mesh = np.asarray(mesh, float)
    s = mesh_nodes(mesh, tau)
    m = len(ends) - 1
    rows = []
    for j in range(m):
        L = ends[j + 1] - ends[j]
        t = ends[j] + L * s if forward(j) else ends[j + 1] - L * s
        rows.append(np.asarray(profile(np.clip(t, ends[j], ends[j + 1]), j), float))
    vals = np.vstack(rows)
    return MeshFunction(mesh, np.asarray(tau, float), vals[:, :-1], vals[:, -1])


def unstack(fun: MeshFunction, p, n: int, n_p: int):
    """(pieces, whole, ends) of a stacked solution: ``pieces[j]`` is segment j as a MeshFunction
    on its physical interval [ends[j], ends[j+1]]; ``whole`` their concatenation on [0, 1] (an
    interface is a mesh node; its node value is the upper segment's)."""
    m = fun.Z.shape[0] // n
    ends = np.array([float(v) for v in segment_ends(np.asarray(p, float), n_p, m)])
    tau = fun.tau
    K1, N = len(tau), fun.N
    pieces = []
    for j in range(m):
        L = ends[j + 1] - ends[j]
        rows = slice(j * n, (j + 1) * n)
        if forward(j):
            Z, x_end = fun.Z[rows], fun.x_end[rows]
            mesh = ends[j] + L * fun.mesh
        else:                  # physical interval i is computational interval N-1-i, read from its end
            vals = fun.evaluate_local(1.0 - tau)[rows]                 # n x N x K1
            Z = vals[:, ::-1, :].reshape(n, N * K1)
            x_end = fun.Z[rows, 0]
            mesh = ends[j + 1] - L * fun.mesh[::-1]
        mesh = mesh.copy()
        mesh[0], mesh[-1] = ends[j], ends[j + 1]
        pieces.append(MeshFunction(mesh, tau, np.array(Z), np.array(x_end)))
    whole = MeshFunction(np.concatenate([pieces[0].mesh] + [q.mesh[1:] for q in pieces[1:]]), tau,
                         np.hstack([q.Z for q in pieces]), pieces[-1].x_end.copy())
    return pieces, whole, ends


def split(whole: MeshFunction, ends) -> list:
    """The segments of a concatenated MeshFunction (:func:`unstack`'s ``whole``) at the interior
    ``ends`` (which are mesh nodes of it), each with its own end value: the polynomial of its last
    interval at that interval's end (the lower side of a jump)."""
    from .mesh import lagrange_basis
    mesh, K1 = whole.mesh, whole.K + 1
    idx = [0] + [int(np.argmin(np.abs(mesh - e))) for e in list(ends)[1:-1]] + [whole.N]
    at_end = lagrange_basis(whole.tau, np.array([1.0]))[0]                 # K1 weights
    out = []
    for a, b in zip(idx[:-1], idx[1:]):
        Z = whole.Z[:, a * K1:b * K1]
        x_end = whole.x_end if b == whole.N else Z[:, -K1:] @ at_end
        out.append(MeshFunction(mesh[a:b + 1].copy(), whole.tau, Z.copy(), np.array(x_end, float)))
    return out


def piece_index(ends, t) -> np.ndarray:
    """The segment of each t (an interface belongs to the upper segment)."""
    return np.clip(np.searchsorted(np.asarray(ends, float), np.atleast_1d(t), side="right") - 1, 0, len(ends) - 2)
