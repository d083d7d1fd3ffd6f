"""Warm-start planning: in which order to solve cases, and from which solved case to start each.

Every study that solves many cases plans its warm starts here; the studies keep only the loop
that solves and records.  Three strategies:

* **chain** (:func:`holdup_chains`; ``kinetic-bvp run`` and sweeps): cases that differ only in the
  hold-up form a chain, solved from the case nearest a start hold-up upward, then downward, each
  from the last converged case before it; chains of one material, model and numerics are taken in
  order of inclination, and a chain's first case starts from the first converged case of the
  chain at the next lower inclination (the path of a cold start, shorter).
* **nearest** (:func:`nearest_tree`, the fit's points; :func:`nearest_tour` and
  :func:`nearest_within`, the envelope's stress run): cases ordered so that each is near one
  already solved, and started from the nearest converged one (within a radius).
* **flood** (:func:`flood_order`, :func:`grid_neighbours`; the existence map): on a grid, passes
  outward from a seed cell, each cell started from a converged grid neighbour.
"""
from __future__ import annotations

import json
import math
from typing import Callable, Sequence

import numpy as np


# ---------------------------------------------------------------------------
# chain
# ---------------------------------------------------------------------------
def holdup_chains(cases: Sequence[dict], theta_of: Callable, start_holdup: float = 10.0) -> list:
    """The chains of :func:`kinetic_bvp.studies.runner.solve_incline_cases`, in solving order.

    Returns one (family, upward, downward) per chain: ``family`` a key shared by the chains of one
    material, model and numerics (at different inclinations), ``upward`` the indices of the chain
    from the case nearest ``start_holdup`` (in log hold-up) upward, ``downward`` the rest downward.
    Chains are sorted by family, then inclination.
    """
    groups: dict[str, list[int]] = {}
    for i, c in enumerate(cases):
        key = json.dumps([{k: v for k, v in c.items() if k not in ("holdup", "id")}], sort_keys=True)
        groups.setdefault(key, []).append(i)

    def family(i):
        th = list(theta_of(cases[i]))
        return json.dumps([th[2:], cases[i]["model"], cases[i]["numerics"]], sort_keys=True)

    out = []
    for idx in sorted(groups.values(), key=lambda idx: (family(idx[0]), theta_of(cases[idx[0]])[0])):
        idx = sorted(idx, key=lambda i: cases[i]["holdup"])
        k0 = min(range(len(idx)), key=lambda k: abs(math.log(cases[idx[k]]["holdup"] / start_holdup)))
        out.append((family(idx[0]), idx[k0:], idx[:k0][::-1]))
    return out


# ---------------------------------------------------------------------------
# nearest
# ---------------------------------------------------------------------------
def nearest_tree(n: int, dist: Callable, first: int) -> list:
    """(index, parent index or None) for n points: from ``first``, repeatedly the point nearest
    (``dist(i, j)``) to any point already taken, with that point as its parent (Prim's order)."""
    order, done = [(first, None)], {first}
    while len(done) < n:
        i, j = min(((i, j) for i in range(n) if i not in done for j in done), key=lambda ij: dist(*ij))
        order.append((i, j))
        done.add(i)
    return order


def nearest_tour(X: np.ndarray, start: np.ndarray) -> list:
    """A greedy nearest-neighbour tour of the rows of X from the point ``start``: row indices."""
    X = np.asarray(X, float)
    left = list(range(len(X)))
    cur = np.asarray(start, float)
    out = []
    while left:
        d = np.linalg.norm(X[left] - cur, axis=1)
        k = left.pop(int(np.argmin(d)))
        out.append(k)
        cur = X[k]
    return out


def nearest_within(x: np.ndarray, done: Sequence[np.ndarray], radius: float):
    """(index, distance) of the point of ``done`` nearest x if within ``radius``, else (None, distance)."""
    if not len(done) or radius <= 0:
        return None, math.inf
    d = [float(np.linalg.norm(np.asarray(x) - np.asarray(v))) for v in done]
    k = int(np.argmin(d))
    return (k, d[k]) if d[k] <= radius else (None, d[k])


# ---------------------------------------------------------------------------
# flood
# ---------------------------------------------------------------------------
def grid_neighbours(i: int, j: int, shape) -> list:
    """The 4-neighbours of cell (i, j) of a grid of ``shape``: along the first axis, then the second."""
    ni, nj = shape
    return [(a, b) for a, b in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)) if 0 <= a < ni and 0 <= b < nj]


def flood_order(shape, seed) -> list:
    """Every cell of the grid, nearest the seed cell first (Manhattan distance, then index)."""
    ni, nj = shape
    si, sj = seed
    return sorted(((i, j) for i in range(ni) for j in range(nj)), key=lambda p: (abs(p[0] - si) + abs(p[1] - sj), p))
