"""The mesh and the piecewise polynomial on it: grading, halving, equidistribution, de Boor selection.

A mesh is an increasing array of N + 1 nodes on [0, 1].  :class:`MeshFunction` is the
collocation polynomial of degree K on each interval (node values at the interval start and the
K collocation points).  Mesh selection (de Boor's method as in COLSYS; Ascher, Mattheij &
Russell, SIAM 1995, Ch. 9): :func:`monitor` estimates x^(K+1) from the jumps of the constant
K-th derivative, :func:`equidistribute` places nodes so that every interval carries an equal share
of an error density, :func:`limit_ratio` grades neighbours within a factor 2.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np


def graded_mesh(n: int, grading: float) -> np.ndarray:
    """Mesh of n intervals on [0, 1] clustered toward both ends: (1-a) s + a (1 - cos(pi s))/2."""
    s = np.linspace(0.0, 1.0, n + 1)
    return (1.0 - grading) * s + grading * 0.5 * (1.0 - np.cos(np.pi * s))


def halved(mesh: np.ndarray) -> np.ndarray:
    """The mesh with every interval halved."""
    mesh = np.asarray(mesh, float)
    out = np.empty(2 * len(mesh) - 1)
    out[0::2] = mesh
    out[1::2] = 0.5 * (mesh[:-1] + mesh[1:])
    return out


def lagrange_basis(tau: np.ndarray, s: np.ndarray, derivative: bool = False) -> np.ndarray:
    """Values (or derivatives) of the Lagrange basis on nodes tau at local points s: shape (len(s), len(tau))."""
    s = np.atleast_1d(np.asarray(s, dtype=float))
    if s.size <= 64:          # the same few local points are asked for again and again
        key = (tuple(np.asarray(tau, float)), tuple(s), derivative)
        hit = _BASIS_CACHE.get(key)
        if hit is None:
            hit = _BASIS_CACHE[key] = _lagrange_basis(np.asarray(tau, float), s, derivative)
            if len(_BASIS_CACHE) > 256:
                _BASIS_CACHE.pop(next(iter(_BASIS_CACHE)))
        return hit.copy()
    return _lagrange_basis(np.asarray(tau, float), s, derivative)


_BASIS_CACHE: dict = {}


def _lagrange_basis(tau: np.ndarray, s: np.ndarray, derivative: bool) -> np.ndarray:
    coeffs = _lagrange_coefficients(tuple(float(t) for t in tau), derivative)
    out = np.zeros((len(s), len(coeffs)))
    for r, c in enumerate(coeffs):
        out[:, r] = np.polyval(c, s)        # what np.poly1d(c)(s) computes, without building it
    return out


@functools.lru_cache(maxsize=64)
def _lagrange_coefficients(tau: tuple, derivative: bool) -> tuple:
    """The polynomial coefficients (highest power first, as np.poly1d keeps them) of the Lagrange
    basis on the nodes ``tau``, or of its derivatives: computed once per node set (a warm generic
    solve evaluated them some 10 times, 2 ms)."""
    n = len(tau)
    out = []
    for r in range(n):
        coeff = np.array([1.0])
        for q in range(n):
            if q != r:
                coeff = np.convolve(coeff, [1.0, -tau[q]]) / (tau[r] - tau[q])
        poly = np.poly1d(coeff)
        c = (np.polyder(poly) if derivative else poly).coeffs.copy()
        c.flags.writeable = False
        out.append(c)
    return tuple(out)


def gauss_legendre(n: int):
    """Gauss-Legendre points and weights on [-1, 1] (numpy's ``leggauss``, computed once per n:
    it was 0.3 ms a call, four calls in every incline solution's profiles).  Fresh copies."""
    x, w = _gauss_legendre(int(n))
    return x.copy(), w.copy()


@functools.lru_cache(maxsize=32)
def _gauss_legendre(n: int):
    return np.polynomial.legendre.leggauss(n)


def mesh_nodes(mesh: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Node abscissae of a mesh, interval by interval (start and collocation points), then t = 1."""
    mesh = np.asarray(mesh, float)
    h = np.diff(mesh)
    return np.append((mesh[:-1, None] + h[:, None] * np.asarray(tau)[None, :]).ravel(), mesh[-1])


@dataclass
class MeshFunction:
    """The collocation polynomial: node values on a mesh, evaluable anywhere on [0, 1]."""

    mesh: np.ndarray          # N + 1 nodes
    tau: np.ndarray           # K + 1 local nodes (tau_0 = 0)
    Z: np.ndarray             # nx x N(K+1) node values, interval by interval
    x_end: np.ndarray         # value at t = 1

    @property
    def N(self):
        return len(self.mesh) - 1

    @property
    def K(self):
        return len(self.tau) - 1

    def nodes(self):
        """All node abscissae (interval starts and collocation points) and t = 1."""
        return mesh_nodes(self.mesh, self.tau)

    def node_values(self):
        return np.hstack([self.Z, self.x_end[:, None]])

    def __call__(self, t, derivative: bool = False):
        """Values (nx x len(t)) of the polynomial, or of its t-derivative, at t."""
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), self.mesh[0], self.mesh[-1])
        idx = np.clip(np.searchsorted(self.mesh, t, side="right") - 1, 0, self.N - 1)
        h = np.diff(self.mesh)
        s = (t - self.mesh[idx]) / h[idx]
        basis = lagrange_basis(self.tau, s, derivative)                  # M x K1
        Zb = self.Z.reshape(self.Z.shape[0], self.N, self.K + 1)[:, idx, :]  # nx x M x K1
        out = np.einsum("imr,mr->im", Zb, basis)
        return out / h[idx][None, :] if derivative else out

    def evaluate_local(self, s_local: np.ndarray, derivative: bool = False):
        """Values at the same local points s in every interval: nx x N x len(s) (vectorised)."""
        basis = lagrange_basis(self.tau, s_local, derivative)            # ns x K1
        nx, K1 = self.Z.shape[0], self.K + 1
        Zb = self.Z.reshape(nx, self.N, K1)
        vals = np.einsum("inr,sr->ins", Zb, basis)
        if derivative:
            vals = vals / np.diff(self.mesh)[None, :, None]
        return vals


def equidistribute(mesh: np.ndarray, interval_error: np.ndarray, order: int, n_intervals: int,
                   floor: float = 0.05):
    """A mesh of n_intervals whose intervals carry equal shares of the error density.

    The density on interval i is (err_i)^(1/order) / h_i (err_i ~ h_i^order), with a
    floor of ``floor`` times its mean so that no part of the domain is starved.
    """
    h = np.diff(mesh)
    dens = np.maximum(interval_error, 1e-300) ** (1.0 / order) / h
    dens = np.maximum(dens, floor * np.average(dens, weights=h))
    cum = np.concatenate([[0.0], np.cumsum(dens * h)])
    targets = np.linspace(0.0, cum[-1], n_intervals + 1)
    new = np.interp(targets, cum, mesh)
    new[0], new[-1] = mesh[0], mesh[-1]
    return new


def sample_points(mesh: np.ndarray, n_sample: int) -> np.ndarray:
    """n_sample evenly spaced points in every interval (both ends included): N x n_sample."""
    mesh = np.asarray(mesh, float)
    s = np.linspace(0.0, 1.0, n_sample)
    return mesh[:-1, None] + np.diff(mesh)[:, None] * s[None, :]


def monitor(fun: MeshFunction) -> np.ndarray:
    """De Boor's monitor per interval: max_j (|x_j^(K+1)| / (1 + |x_j|))^(1/(K+1)).

    x^(K) is the constant K-th derivative of the polynomial on each interval
    (K! times its leading coefficient, a divided difference of the node values);
    x^(K+1) is estimated by the jumps of x^(K) over the distance of the interval
    midpoints, the larger of the two neighbours of an interval.
    """
    K, N, nx = fun.K, fun.N, fun.Z.shape[0]
    tau = fun.tau
    h = np.diff(fun.mesh)
    wts = np.array([1.0 / np.prod([tau[r] - tau[q] for q in range(K + 1) if q != r]) for r in range(K + 1)])
    Zb = fun.Z.reshape(nx, N, K + 1)
    DK = math.factorial(K) * (Zb @ wts) / h[None, :] ** K            # nx x N
    if N == 1:
        slope = np.zeros((nx, 1))
    else:
        jumps = np.abs(np.diff(DK, axis=1)) / (0.5 * (h[:-1] + h[1:]))[None, :]   # nx x N-1
        slope = np.zeros((nx, N))
        slope[:, :-1] = jumps
        slope[:, 1:] = np.maximum(slope[:, 1:], jumps)
    size = 1.0 + np.max(np.abs(Zb), axis=2)                           # nx x N
    return np.max((slope / size) ** (1.0 / (K + 1)), axis=0)


def limit_ratio(mesh: np.ndarray, ratio: float = 2.0) -> np.ndarray:
    """Split intervals (in halves) until no interval is more than ``ratio`` times a neighbour."""
    mesh = np.asarray(mesh, float)
    while True:
        h = np.diff(mesh)
        big = np.zeros(len(h), bool)
        big[1:] |= h[1:] > ratio * h[:-1]
        big[:-1] |= h[:-1] > ratio * h[1:]
        if not big.any():
            return mesh
        mesh = np.sort(np.concatenate([mesh, 0.5 * (mesh[:-1] + mesh[1:])[big]]))


def select_mesh(fun: MeshFunction, n_new: int, ratio: float = 2.0) -> np.ndarray:
    """A mesh of about n_new intervals equidistributing :func:`monitor` of fun, neighbours within ``ratio``."""
    rho = np.maximum(monitor(fun), 1e-300)
    q = fun.K + 1
    return limit_ratio(equidistribute(fun.mesh, (np.diff(fun.mesh) * rho) ** q, q, n_new), ratio)


def predicted_intervals(fun: MeshFunction, interval_error: np.ndarray, tol: float, safety: float = 4.0) -> int:
    """N' such that an equidistributed mesh is predicted to give max error tol/safety."""
    q = fun.K + 1
    rho = monitor(fun)
    h = np.diff(fun.mesh)
    local = (h * rho) ** q
    if not np.any(local > 0):
        return fun.N
    C = float(np.max(interval_error)) / float(np.max(local))
    return int(math.ceil(float(np.sum(h * rho)) * (C * safety / tol) ** (1.0 / q)))
