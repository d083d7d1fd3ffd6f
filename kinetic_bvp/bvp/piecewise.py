"""Piecewise-smooth BVPs solved exactly: the switch positions are unknowns, each segment on its branch.

A right-hand side that changes branch where a switching function changes sign,

    y' = f_b(x, y, p),   b = 1 where switch(y, p) > 0, else 0,

is smooth on each segment between the zeros of the switch.  Collocation converges at its full
order on a smooth piece, and only there: smoothing the switch (a tanh blend of width w) puts an
O(w) error into the model and a layer of width w into the mesh.  :func:`solve_piecewise_bvp`
instead splits [a, b] at the interfaces xi_1 < ... < xi_{m-1} and solves every segment with its
branch fixed, the interfaces being unknowns of the same NLP:

* segment j is mapped to s in [0, 1], x = xi_{j-1} + (xi_j - xi_{j-1}) s (xi_0 = a, xi_m = b),
  and its states y_j(s) obey dy_j/ds = (xi_j - xi_{j-1}) f_{b_j}(x, y_j, p);
* the m segments are stacked into one system on s in [0, 1] (the multipoint-to-two-point device
  of Ascher, Mattheij & Russell 1995, Sec. 1.1), with the unknown parameters [p, xi_1..xi_{m-1}];
* the conditions are the problem's own, bc(y_1(0), y_m(1), p) = 0, and at each interface
  switch(y_j(1), p) = 0 and the matching conditions jump(y_j(1), y_{j+1}(0), p) = 0 (continuity
  of every state by default; the problem may give jump conditions instead).

The stacked problem is solved by :func:`kinetic_bvp.bvp.solve_bvp` (so the error estimate, the
statuses and the continuation are the core's; the interface conditions couple s = 0 and s = 1,
which ``solve_bvp`` handles).  The segment topology is found from the starting profile (the sign
changes of the switch along it) and updated after every solve: a new crossing inside a segment
splits it, a segment whose length collapses is removed, and the problem is solved again, up to
``max_passes`` times.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .solve import solve_bvp


@dataclass
class PiecewiseResult:
    """Outcome of :func:`solve_piecewise_bvp`.

    ``interfaces``: the switch positions xi_1..xi_{m-1}; ``branches``: the branch of each segment;
    ``sol(x)``: the solution on [a, b] (n x len(x)); ``x``, ``y``: the mesh nodes of every
    segment in physical x and the solution there; ``p``: the problem's unknown parameters;
    ``status``, ``message``, ``success``, ``error_estimate``: those of the last stacked solve;
    ``passes``: the topologies tried, as (branches, interfaces) per solve; ``stacked``: the last
    :class:`~kinetic_bvp.bvp.result.BVPResult`.
    """

    status: int
    message: str
    success: bool
    interfaces: np.ndarray
    branches: list
    p: np.ndarray | None
    x: np.ndarray
    y: np.ndarray
    error_estimate: float
    sol: object = None
    passes: list = field(default_factory=list)
    stacked: object = None


def _switch_values(switch, y, p, n_p):
    """switch(y[:, i], p) for every column of y, on numpy floats."""
    return np.array([float(switch(y[:, i], p) if n_p else switch(y[:, i], None)) for i in range(y.shape[1])])


def topology(switch, x, y, p=None, n_p=0):
    """(branches, interfaces) of a profile: the sign changes of the switch along (x, y), placed by
    linear interpolation, and the branch (1 where the switch is positive) of each segment."""
    s = _switch_values(switch, np.atleast_2d(y), p, n_p)
    interfaces, branches = [], [int(s[0] > 0) if s[0] != 0 else int(s[1] > 0)]
    for i in range(len(s) - 1):
        b = int(s[i + 1] > 0) if s[i + 1] != 0 else branches[-1]
        if b != branches[-1]:
            t = s[i] / (s[i] - s[i + 1]) if s[i] != s[i + 1] else 0.5
            interfaces.append(float(x[i] + t * (x[i + 1] - x[i])))
            branches.append(b)
    return branches, np.array(interfaces)


def _stacked(funs, switch, bc, jump, branches, a, b, n, n_p):
    m = len(branches)

    def ends(P):
        xi = [P[n_p + k] for k in range(m - 1)]
        return [a] + xi + [b]

    def fun(s, Y, P, *TH):
        p = P[:n_p] if n_p else None
        args = ([p] if n_p else []) + list(TH)
        e = ends(P)
        rows = []
        for j, bj in enumerate(branches):
            L = e[j + 1] - e[j]
            xj = e[j] + L * s
            f = funs[bj](xj, Y[j * n:(j + 1) * n], *args)
            rows.extend(L * f[q] for q in range(n))
        return np.array(rows, dtype=object)

    def bcs(Ya, Yb, P, *TH):
        p = P[:n_p] if n_p else None
        args = ([p] if n_p else []) + list(TH)
        out = list(bc(Ya[:n], Yb[(m - 1) * n:], *args))
        for j in range(m - 1):
            yl, yr = Yb[j * n:(j + 1) * n], Ya[(j + 1) * n:(j + 2) * n]
            jf = jump[(branches[j], branches[j + 1])] if isinstance(jump, dict) else jump
            conds = list(jf(yl, yr, p, *TH))
            out.extend(conds)
            if len(conds) == n:                # else the problem gave the switch condition itself
                out.append(switch(yl, p))
        return np.array(out, dtype=object)
    return fun, bcs


def _as_called(g, with_p: bool, with_theta: bool):
    """``g(u, v, P, *theta)`` with the fixed arity solve_bvp calls it with (it checks the count):
    (u, v), (u, v, p), (u, v, theta) or (u, v, p, theta); an absent P is an empty array."""
    none = np.zeros(0, dtype=object)
    if with_p and with_theta:
        return lambda u, v, P, T: g(u, v, P, T)
    if with_p:
        return lambda u, v, P: g(u, v, P)
    if with_theta:
        return lambda u, v, T: g(u, v, none, T)
    return lambda u, v: g(u, v, none)


def piecewise_callable(seg_sol, ends, n: int):
    """x -> the solution (n x len(x)) on [ends[0], ends[-1]] from the stacked one, ``seg_sol(s)``
    ((n m) x len(s) on s in [0, 1]): each x is mapped into its segment."""
    ends = np.asarray(ends, float)
    m = len(ends) - 1

    def sol(xq):
        xq = np.atleast_1d(np.asarray(xq, float))
        j = np.clip(np.searchsorted(ends, xq, side="right") - 1, 0, m - 1)
        out = np.empty((n, xq.size))
        for k in range(m):
            sel = j == k
            if np.any(sel):
                out[:, sel] = seg_sol((xq[sel] - ends[k]) / (ends[k + 1] - ends[k]))[k * n:(k + 1) * n]
        return out
    return sol


def _stack_guess(x, y, interfaces, a, b, n_s):
    """The starting profile of every segment on the shared s grid."""
    e = np.concatenate([[a], interfaces, [b]])
    s = np.linspace(0.0, 1.0, n_s)
    parts = [np.vstack([np.interp(e[j] + (e[j + 1] - e[j]) * s, x, y[q]) for q in range(y.shape[0])])
             for j in range(len(e) - 1)]
    return s, np.vstack(parts)


def companion_start(funs, switch, bc, x, y, p=None, width: float = 1e-2, tol: float = 1e-4, **kw):
    """(x, y, p) of the smoothed companion problem, f = f_0 + sigma(switch / width) (f_1 - f_0) with
    sigma = (1 + tanh)/2, solved by :func:`~kinetic_bvp.bvp.solve_bvp` from (x, y, p): a start whose
    switch crosses zero where the exact problem's does, to within about the width."""
    n_p = 0 if p is None else np.atleast_1d(p).size

    def fun(x_, y_, *rest):
        sig = 0.5 * (1.0 + np.tanh(switch(y_[:, 0] if y_.ndim == 2 else y_, rest[0] if rest else None) / width))
        f0, f1 = (f(x_, y_, *rest) for f in funs)
        return np.array([f0[q] + sig * (f1[q] - f0[q]) for q in range(len(f0))], dtype=object)
    res = solve_bvp(fun, bc, x, y, p=p, tol=tol, **kw)
    if not res.success:
        raise ValueError(f"the smoothed companion (width {width:g}) was not solved: {res.message}")
    return res.x, res.y, (res.p if n_p else None)


def solve_piecewise_bvp(funs, switch, bc, x, y, p=None, *, jump=None, tol=1e-6, max_nodes=5000,
                        max_passes=4, min_segment=1e-9, n_guess=None, companion_width=None,
                        **kw) -> PiecewiseResult:
    """Solve a piecewise-smooth BVP with exact interfaces (module docstring).

    Parameters
    ----------
    funs : (f_0, f_1)
        The branches, each ``f(x, y, p)`` (or ``f(x, y)`` without p) in the numpy-ufunc style of
        :func:`~kinetic_bvp.bvp.solve_bvp`, evaluated on CasADi symbols.
    switch : callable
        ``switch(y, p)`` -> scalar: branch 1 where it is positive.  It must also work on floats
        (the topology is read from sampled profiles).
    bc : callable
        ``bc(ya, yb, p)`` (or ``bc(ya, yb)``): the n + n_p conditions of the problem.
    x, y, p : the starting mesh on [a, b], the profile there (n x len(x)) and the unknown parameters.
    jump : callable or dict, optional
        ``jump(y_left, y_right, p[, theta])`` -> n matching conditions at an interface (default
        continuity, y_right - y_left), to which switch(y_left) = 0 is added; or n + 1 conditions
        that include the problem's own switch condition (for a switched variable that jumps, the
        side that sits on the switch is the problem's choice).  A dict maps (left branch, right
        branch) to such a callable.
    tol, max_nodes, kw : passed to :func:`~kinetic_bvp.bvp.solve_bvp` for every stacked solve; with
        ``theta`` in kw the branches and bc take it as their last argument (``f(x, y, p, theta)``).
    max_passes : solves with an updated topology before giving up (status of the last solve, and
        a message naming the change still asked for).
    min_segment : a segment shorter than this fraction of [a, b] is removed.
    companion_width : if given, the topology is read from the solution of the smoothed companion
        problem of this width (:func:`companion_start`) instead of from (x, y) itself.
    """
    if companion_width is not None:
        x, y, p = companion_start(funs, switch, bc, x, y, p, companion_width)
    x = np.asarray(x, float)
    y = np.atleast_2d(np.asarray(y, float))
    a, b = float(x[0]), float(x[-1])
    n = y.shape[0]
    p0 = None if p is None else np.atleast_1d(np.asarray(p, float))
    n_p = 0 if p0 is None else p0.size
    jump = jump or (lambda yl, yr, *rest: [yr[q] - yl[q] for q in range(n)])
    branches, interfaces = topology(switch, x, y, p0, n_p)
    passes, res = [], None
    xg, yg = x, y
    for _ in range(max_passes):
        passes.append((list(branches), interfaces.copy()))
        s, Y = _stack_guess(xg, yg, interfaces, a, b, n_guess or max(len(x), 11))
        P0 = np.concatenate([p0 if p0 is not None else np.zeros(0), interfaces])
        fun, bcs = (_as_called(g, bool(P0.size), "theta" in kw)
                    for g in _stacked(funs, switch, bc, jump, branches, a, b, n, n_p))
        res = solve_bvp(fun, bcs, s, Y, p=P0 if P0.size else None, tol=tol, max_nodes=max_nodes, **kw)
        solved = list(branches)                    # the topology res belongs to
        e = np.concatenate([[a], res.p[n_p:] if res.p is not None else np.zeros(0), [b]])
        # the solution on a fine sample of every segment, in physical x: is the topology right?
        ss = np.linspace(0.0, 1.0, 201)
        Ys = res.sol(ss)
        xs = np.concatenate([e[j] + (e[j + 1] - e[j]) * ss for j in range(len(branches))])
        ys = np.hstack([Ys[j * n:(j + 1) * n] for j in range(len(branches))])
        pp = res.p[:n_p] if n_p else None
        new_b, new_i = topology(switch, xs, ys, pp, n_p)
        lengths = np.diff(e)
        same = (new_b == branches and len(new_i) == len(interfaces)
                and np.all(lengths > min_segment * (b - a)) and np.all(np.isfinite(e)))
        if same or not res.success:
            break
        keep = np.concatenate([[True], np.diff(xs) > 0])        # segment ends repeat: drop them
        branches, interfaces, xg, yg = new_b, new_i, xs[keep], ys[:, keep]
    changing = not same and res.success           # max_passes spent with the topology still moving
    branches = solved
    e = np.concatenate([[a], res.p[n_p:] if res.p is not None else np.zeros(0), [b]])
    m = len(branches)
    nodes = res.x
    X = np.concatenate([e[j] + (e[j + 1] - e[j]) * nodes for j in range(m)])
    Yn = np.hstack([res.y[j * n:(j + 1) * n] for j in range(m)])
    sol = piecewise_callable(res.sol, e, n)
    message = res.message
    status = res.status
    if changing:
        status, message = 2, (f"the segment topology still changed after {max_passes} solves (the last asked "
                              f"for branches {new_b}): " + message)
    return PiecewiseResult(status=status, message=message, success=status == 0, interfaces=e[1:-1],
                           branches=list(branches), p=None if not n_p else np.asarray(res.p[:n_p]),
                           x=X, y=Yn, error_estimate=res.error_estimate, sol=sol, passes=passes, stacked=res)
