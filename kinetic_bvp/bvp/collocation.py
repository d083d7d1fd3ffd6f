"""Generic collocation transcription of a two-point boundary-value problem.

Problem: :class:`~kinetic_bvp.bvp.problem.BVP`, x'(t) = f(x, p, theta) on t in [0, 1] with
separated boundary conditions.

Method: piecewise-polynomial collocation (Ascher, Mattheij & Russell,
*Numerical Solution of BVPs for ODEs*, SIAM 1995, ch. 5).  On each mesh
interval [t_i, t_i + h_i] the state is the degree-K Lagrange polynomial
through the interval start x_i and K collocation points tau_1..tau_K
(Gauss-Legendre: superconvergent order 2K at the mesh points; Radau IIA:
order 2K-1).  The ODE holds at the collocation points, the polynomial's end
value equals the next interval's start (continuity).

Layout (as in CasADi's direct-collocation examples and rockit): the decision
vector is ordered interval by interval, ``[x_0, X_{0,1..K}, x_1, ..., x_N, p]``,
and so are the constraints ``[bc_a, (collocation, continuity)_0, ..., bc_b]``;
the constraint Jacobian is then block-banded with a dense border of p columns.

The NLP is built once per (problem, N, K, scheme) as a parametric function:
the mesh (interval lengths) and the variable scales are NLP parameters, so one
build serves every mesh with N intervals and every case of the same problem.
Variables are scaled, x = x_scale * w, and each equation is divided by its
state's scale.
"""
from __future__ import annotations

import functools
import time

import casadi as ca
import numpy as np

from . import sparse_lu
from .fastcall import as_csc, buffered
from .mesh import MeshFunction, mesh_nodes
from .problem import BVP


def collocation_matrices(degree: int, scheme: str):
    """Points tau_0 = 0, tau_1..tau_K, derivative matrix C, continuity vector D, quadrature B.

    C[r, j] = l_r'(tau_j), D[r] = l_r(1), B[r] = int_0^1 l_r with l_r the Lagrange basis.
    (Fresh copies of arrays computed once per degree and scheme: a warm generic solve asked for
    them twice, 1.3 ms each.)
    """
    return tuple(a.copy() for a in _collocation_matrices(int(degree), scheme))


@functools.lru_cache(maxsize=32)
def _collocation_matrices(degree: int, scheme: str):
    if scheme not in ("legendre", "radau"):
        raise ValueError(f"scheme must be 'legendre' or 'radau', not {scheme!r}")
    tau = np.array([0.0] + list(ca.collocation_points(degree, scheme)))
    K = degree
    C = np.zeros((K + 1, K + 1))
    D = np.zeros(K + 1)
    B = np.zeros(K + 1)
    for r in range(K + 1):
        coeff = np.array([1.0])
        for s in range(K + 1):
            if s != r:
                coeff = np.convolve(coeff, [1.0, -tau[s]]) / (tau[r] - tau[s])
        poly = np.poly1d(coeff)
        D[r] = poly(1.0)
        dpoly = np.polyder(poly)
        for j in range(K + 1):
            C[r, j] = dpoly(tau[j])
        B[r] = np.polyint(poly)(1.0)
    return tau, C, D, B


def interval_function(bvp: BVP, degree: int, scheme: str) -> ca.Function:
    """The K collocation equations and the continuity condition of one interval (SX).

    Inputs: the scaled node values [x_i, X_i1..X_iK] (stacked), the scaled start of
    the next interval, h_i, x_scale, p (physical), theta.  Output, stacked: for
    j = 1..K, (sum_r C_rj z_r) / h - f(x_scale z_j) / x_scale, then sum_r D_r z_r - z_next.
    The collocation rows are divided by h so that they measure the ODE residual itself:
    a tolerance on them means the same on a mesh of 10 or of 10,000 intervals.
    """
    _, C, D, _ = collocation_matrices(degree, scheme)
    K, nx = degree, bvp.n_x
    z = ca.SX.sym("z", nx * (K + 1))
    zn = ca.SX.sym("z_next", nx)
    h = ca.SX.sym("h")
    xs = ca.SX.sym("x_scale", nx)
    p = ca.SX.sym("p", bvp.n_p)
    th = ca.SX.sym("theta", bvp.n_theta)
    zr = [z[r * nx:(r + 1) * nx] for r in range(K + 1)]
    rows = []
    for j in range(1, K + 1):
        deriv = sum(C[r, j] * zr[r] for r in range(K + 1))
        rows.append(deriv / h - bvp.rhs(zr[j] * xs, p, th) / xs)
    rows.append(sum(D[r] * zr[r] for r in range(K + 1)) - zn)
    return ca.Function("interval", [z, zn, h, xs, p, th], [ca.vertcat(*rows)])


def interval_jacobian_function(interval: ca.Function, n_p: int) -> ca.Function:
    """(z, z_next, p_scaled, h, x_scale, p_scale, theta) -> (d r / d(z, z_next, p_scaled), r) of the
    one-interval function r (a sparse block of the constraint Jacobian, by SX AD)."""
    z, zn, hh, xss, th = (interval.sx_in(i) for i in (0, 1, 2, 3, 5))
    pw = ca.SX.sym("p_scaled", n_p)
    pss = ca.SX.sym("p_scale", n_p)
    r = interval(z, zn, hh, xss, pw * pss, th)
    jz = ca.jacobian(r, ca.vertcat(z, zn, pw))
    return ca.Function("interval_jac", [z, zn, pw, hh, xss, pss, th], [jz, r])


def interval_theta_function(interval: ca.Function) -> ca.Function:
    """(z, z_next, h, x_scale, p, theta) -> (d r / d theta)^T of the one-interval function r."""
    z, zn, hh, xss, pp, th = (interval.sx_in(i) for i in range(6))
    r = interval(z, zn, hh, xss, pp, th)
    return ca.Function("interval_dtheta", [z, zn, hh, xss, pp, th], [ca.jacobian(r, th).T])


class IntervalKernels:
    """The one-interval functions of a problem, degree and scheme as :class:`~kinetic_bvp.bvp.compiled.Kernel`
    objects of the problem's kernel group (compiled when they can be): ``interval``, ``jac``,
    ``dtheta``.  Built once and shared by the collocations of every N."""

    def __init__(self, bvp: BVP, degree: int, scheme: str):
        group = bvp.kernels
        self.interval = group.kernel(("interval", degree, scheme), lambda: interval_function(bvp, degree, scheme))
        vm = self.interval.vm
        self.jac = group.kernel(("interval_jac", degree, scheme), lambda: interval_jacobian_function(vm, bvp.n_p))
        self.dtheta = group.kernel(("interval_dtheta", degree, scheme), lambda: interval_theta_function(vm))
        self.group = group


def interval_kernels(bvp: BVP, degree: int, scheme: str) -> IntervalKernels:
    """The (cached) :class:`IntervalKernels` of ``bvp`` at this degree and scheme."""
    key = ("interval_kernels", degree, scheme)
    if key not in bvp._functions:
        bvp._functions[key] = IntervalKernels(bvp, degree, scheme)
    return bvp._functions[key]


#: :meth:`Collocation.tangent` where only theta moves: dg/dtheta from the numeric (compiled) theta
#: kernel times the step (True), or the forward derivative of the symbolic g on the VM (False; the
#: same first-order change, differing at 1e-11)
TANGENT_NUMERIC = True


class Collocation:
    """Collocation NLP of a :class:`BVP` on N intervals, degree K (see module docstring).

    Parameters of the NLP: ``[theta, h_1..h_N, x_scale, p_scale]``.
    """

    def __init__(self, bvp: BVP, n_intervals: int, degree: int = 3, scheme: str = "legendre",
                 formulation: str = "map"):
        if n_intervals < 1:
            raise ValueError(f"n_intervals must be >= 1, got {n_intervals}")
        if not 1 <= degree <= 9:
            raise ValueError(f"degree must be between 1 and 9, got {degree}")
        if formulation not in ("map", "sx"):
            raise ValueError(f"formulation must be 'map' or 'sx', not {formulation!r}")
        t0 = time.perf_counter()
        self.bvp, self.N, self.K, self.scheme = bvp, n_intervals, degree, scheme
        self.formulation = formulation
        self.tau, self.C, self.D, self.B = collocation_matrices(degree, scheme)
        nx, npar, K, N = bvp.n_x, bvp.n_p, degree, n_intervals
        self.block = nx * (K + 1)
        self.n_w = N * self.block + nx + npar
        self.n_par = bvp.n_theta + N + nx + npar
        self.kernels = interval_kernels(bvp, degree, scheme)
        interval = self.interval_function()
        # "map": MX graph calling the one-interval SX function mapped over the N intervals, so
        # the symbolic build (and the derivatives CasADi builds for Newton and IPOPT) costs the
        # same for 10 or 10,000 intervals; "sx": the same graph expanded to one SX expression
        # (build time linear in N, slightly cheaper evaluations on small meshes).
        Sym = ca.MX if formulation == "map" else ca.SX
        w = Sym.sym("w", self.n_w)
        theta = Sym.sym("theta", bvp.n_theta)
        h = Sym.sym("h", N)
        xs = Sym.sym("x_scale", nx)
        ps = Sym.sym("p_scale", npar)
        Zcols = ca.reshape(w[:N * self.block], self.block, N)     # one column per interval
        x_end = w[N * self.block:N * self.block + nx]
        p_phys = w[N * self.block + nx:] * ps
        nxt = ca.horzcat(Zcols[:nx, 1:], x_end) if N > 1 else x_end
        imap = interval.map(N)
        Gmat = imap(Zcols, nxt, h.T, xs, p_phys, theta)             # (nx*(K+1)) x N
        xa = Zcols[:nx, 0] * xs
        xb = x_end * xs
        ga, gb = bvp.bca(xa, p_phys, theta), bvp.bcb(xb, p_phys, theta)
        g = ca.vertcat(ga, ca.vec(Gmat), gb)
        self.n_g = g.numel()
        assert self.n_g == self.n_w, (self.n_g, self.n_w)
        P = ca.vertcat(theta, h, xs, ps)
        self.w_sym, self.P_sym, self.g_sym = w, P, g
        self.g_fun = ca.Function("g", [w, P], [g])
        self._args = (Zcols, nxt, h, xs, ps, p_phys, theta, g, ga, gb)
        self._jac = None
        self.build_time = time.perf_counter() - t0
        self._solvers = {}
        self._point = None        # [w, P, J or None, g, (LU,) or None]: the last point evaluated

    def interval_function(self):
        """The one-interval SX function (:func:`interval_function`) of this problem, degree and scheme."""
        return self.kernels.interval.vm

    # -- layout: MeshFunction <-> NLP vectors (the one home of this packing) -----------
    def start_values(self, fun: MeshFunction, mesh) -> np.ndarray:
        """Node values (nx x N(K+1)+1) on ``mesh`` with this collocation's points: fun's own
        node values when it lives on that mesh with these points, else fun evaluated there."""
        mesh = np.asarray(mesh, float)
        if fun.N == self.N and np.array_equal(fun.mesh, mesh) and np.array_equal(fun.tau, self.tau):
            return fun.node_values()
        return fun(mesh_nodes(mesh, self.tau))

    @staticmethod
    def scales(values: np.ndarray, p, floor: float):
        """Variable scales: max(max |x_j| over the nodes, floor) per state, max(|p_k|, floor) per
        unknown parameter."""
        xs = np.maximum(np.max(np.abs(values), axis=1), floor)
        return xs, np.maximum(np.abs(np.asarray(p, float).ravel()), floor)

    def encode(self, values: np.ndarray, p, xs, ps) -> np.ndarray:
        """Scaled decision vector from physical node values (nx x N(K+1)+1, interval by
        interval, then x(1)) and unknown parameters p."""
        Zs = np.asarray(values, float) / np.asarray(xs)[:, None]
        return np.concatenate([Zs[:, :-1].reshape(-1, order="F"), Zs[:, -1],
                               np.asarray(p, float).ravel() / ps])

    def decode(self, w: np.ndarray, mesh, xs, ps):
        """(MeshFunction on ``mesh``, p) in physical variables from a scaled decision vector."""
        nx, N, K = self.bvp.n_x, self.N, self.K
        w = np.asarray(w).ravel()
        Z = w[:N * self.block].reshape(nx, N * (K + 1), order="F") * np.asarray(xs)[:, None]
        x_end = w[N * self.block:N * self.block + nx] * xs
        p = w[N * self.block + nx:] * ps
        return MeshFunction(np.asarray(mesh, float), self.tau, Z, x_end), p

    def parameters(self, theta, h, xs, ps) -> np.ndarray:
        return np.concatenate([np.ravel(theta), np.ravel(h), np.ravel(xs), np.ravel(ps)])

    def bounds(self, xs, ps):
        """Lower and upper bounds of the scaled decision vector."""
        nx, N, K = self.bvp.n_x, self.N, self.K
        lbx = np.full(nx, -np.inf) if self.bvp.lbx is None else np.asarray(self.bvp.lbx, float)
        ubx = np.full(nx, np.inf) if self.bvp.ubx is None else np.asarray(self.bvp.ubx, float)
        lbp = np.full(self.bvp.n_p, -np.inf) if self.bvp.lbp is None else np.asarray(self.bvp.lbp, float)
        ubp = np.full(self.bvp.n_p, np.inf) if self.bvp.ubp is None else np.asarray(self.bvp.ubp, float)
        n_nodes = N * (K + 1) + 1
        lb = np.concatenate([np.tile(lbx / xs, n_nodes), lbp / ps])
        ub = np.concatenate([np.tile(ubx / xs, n_nodes), ubp / ps])
        return lb, ub

    def row_labels(self):
        """(kind, name, interval, node) for every constraint row, in order (built once)."""
        if getattr(self, "_row_labels", None) is not None:
            return self._row_labels
        labels = [("bc_a", n, 0, 0) for n in self.bvp.bc_a_names]
        for i in range(self.N):
            for j in range(1, self.K + 2):
                kind = "collocation" if j <= self.K else "continuity"
                for q in range(self.bvp.n_x):
                    labels.append((kind, self.bvp.eq_names[q], i, j))
        labels += [("bc_b", n, self.N, 0) for n in self.bvp.bc_b_names]
        self._row_labels = labels
        return labels

    def column_labels(self):
        """(state or parameter name, interval, node) for every decision variable."""
        labels = []
        for i in range(self.N):
            for r in range(self.K + 1):
                for q in range(self.bvp.n_x):
                    labels.append((self.bvp.x_names[q], i, r))
        labels += [(n, self.N, 0) for n in self.bvp.x_names]
        labels += [(n, -1, -1) for n in self.bvp.p_names]
        return labels

    def solver(self, kind: str = "ipopt", options: dict | None = None):
        """The (cached) IPOPT NLP solver, or a Newton rootfinder on the same square system (on the
        compiled kernels once they are there, :meth:`numeric`)."""
        g_num, jac_num, _ = self.numeric() if kind == "newton" else (None, None, None)
        key = (kind, repr(sorted((options or {}).items())), id(g_num))
        if key in self._solvers:
            return self._solvers[key]
        if kind == "ipopt":
            opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                    "ipopt.tol": 1e-10, "ipopt.constr_viol_tol": 1e-10,
                    "ipopt.max_iter": 200, "ipopt.mu_strategy": "adaptive",
                    "ipopt.mumps_scaling": 0}   # see bvp/newton.py (Workspace._run)
            opts.update(options or {})
            nlp = {"x": self.w_sym, "p": self.P_sym, "f": 0, "g": self.g_sym}
            s = ca.nlpsol("colloc", "ipopt", nlp, opts)
        elif kind == "newton":
            # the assembled block-banded Jacobian and sparse LU: csparse, not the default qr, whose
            # symbolic analysis alone took 520 MB at 10,000 intervals (csparse: 360 MB in all)
            opts = {"abstol": 1e-10, "max_iter": 50, "error_on_fail": False,
                    "jacobian_function": jac_num, "linear_solver": "csparse"}
            opts.update(options or {})
            s = ca.rootfinder("colloc_newton", "newton", g_num, opts)
            self._solvers = {k: v for k, v in self._solvers.items() if k[0] != "newton" or k[2] == id(g_num)}
        else:
            raise ValueError(f"solver kind must be 'ipopt' or 'newton', not {kind!r}")
        self._solvers[key] = s
        return s

    def jacobian_function(self):
        """CasADi function (w, P) -> sparse constraint Jacobian dg/dw."""
        f = self.jac_g_fun()
        return ca.Function("jac_g", [self.w_sym, self.P_sym], [f(self.w_sym, self.P_sym)[0]])

    # -- the implicit-function theorem: the one home of dw/dP (predictor, sensitivities) ----
    def implicit_solve_expr(self, w, P, B):
        """Symbolic (dg/dw)^-1 B at (w, P) (MX): one sparse LU (csparse) of the assembled
        block-banded Jacobian for all the columns of B.  The continuation predictor
        (:meth:`tangent`) and the parametric sensitivities of a solution
        (:func:`kinetic_bvp.scenes.incline.sensitivity.mesh_jacobian`) are both built on it, so each is one
        call of one CasADi function with one factorisation."""
        J, _ = self.jac_g_fun()(w, P)
        return ca.solve(J, B, "csparse")

    def theta_jacobian(self):
        """CasADi function (w, P) -> dg/dtheta (n_g x n_theta), assembled like :meth:`jac_g_fun`:
        the one-interval function's derivative in theta mapped over the intervals, the boundary
        rows by AD of their own expressions."""
        if getattr(self, "_dg_dtheta", None) is None:
            self._dg_dtheta = self._dtheta_with(self.kernels.dtheta.vm)
        return self._dg_dtheta

    def _dtheta_with(self, jt: ca.Function) -> ca.Function:
        Zcols, nxt, h, xs, ps, p_phys, theta, g, ga, gb = self._args
        mid = jt.map(self.N)(Zcols, nxt, h.T, xs, p_phys, theta)           # n_theta x N * block
        D = ca.vertcat(ca.jacobian(ga, theta), mid.T, ca.jacobian(gb, theta))
        return ca.Function("dg_dtheta", [self.w_sym, self.P_sym], [D])

    def _g_with(self, interval: ca.Function) -> ca.Function:
        Zcols, nxt, h, xs, ps, p_phys, theta, g, ga, gb = self._args
        G = interval.map(self.N)(Zcols, nxt, h.T, xs, p_phys, theta)
        return ca.Function("g", [self.w_sym, self.P_sym], [ca.vertcat(ga, ca.vec(G), gb)])

    # -- numeric evaluation: the same functions on the compiled kernels when they are there ----
    def numeric(self):
        """(g, jac_g, dg_dtheta) for numeric evaluation: the same functions as :attr:`g_fun`,
        :meth:`jac_g_fun` and :meth:`theta_jacobian`, built on the compiled one-interval kernels
        once they are loaded (:mod:`kinetic_bvp.bvp.compiled`), else those functions themselves.
        No derivatives of these are taken: AD goes through the symbolic ones.  Each is built on
        first access (:class:`NumericFunctions`): Newton's path needs the assembled Jacobian
        (:meth:`jacobian_assembly`) and not the CasADi one, whose gather of 1.56 million nonzeros
        costs 120 MB at 10,000 intervals."""
        kern = self.kernels
        gen = kern.group.generation if self.formulation == "map" else 0
        cached = getattr(self, "_numeric", None)
        if cached is not None and cached[0] == gen:
            return cached[1]
        if self.formulation == "map" and kern.interval.function() is not kern.interval.vm:
            fun = NumericFunctions(lambda: self._g_with(kern.interval.function()),
                                   lambda: self._jac_with(kern.jac.function()),
                                   lambda: self._dtheta_with(kern.dtheta.function()))
        else:
            fun = NumericFunctions(lambda: self.g_fun, self.jac_g_fun, self.theta_jacobian)
        self._numeric = (gen, fun)
        return fun

    def jacobian_assembly(self) -> "JacobianAssembly":
        """The (cached) :class:`JacobianAssembly` on the numeric (compiled, once loaded) kernels."""
        kern = self.kernels
        gen = kern.group.generation if self.formulation == "map" else 0
        cached = getattr(self, "_assembly", None)
        if cached is None or cached[0] != gen:
            jint = kern.jac.function() if self.formulation == "map" else kern.jac.vm
            cached = self._assembly = (gen, JacobianAssembly(self, jint))
        return cached[1]

    @property
    def compiled(self) -> bool:
        """Whether the numeric functions run compiled code (:meth:`numeric`)."""
        return self.formulation == "map" and self.kernels.interval.compiled and self.kernels.jac.compiled

    def account(self, seconds: float) -> None:
        """Count time spent evaluating on CasADi's virtual machine (it decides when to compile)."""
        if not self.compiled:
            self.kernels.group.spent(seconds)

    def tangent(self, w, P, dP):
        """First-order change of the solution for a change dP of the NLP parameters.

        dw = -(dg/dw)^-1 (dg/dP dP) at (w, P): the implicit-function-theorem predictor of
        continuation (dg/dP dP by one forward-mode directional derivative, the solve by
        :meth:`implicit_solve_expr`; where dP moves theta alone, as in every continuation step,
        dg/dtheta dtheta from the numeric theta-derivative, :data:`TANGENT_NUMERIC`).  NaN where the
        Jacobian cannot be factorised.
        """
        num = self.numeric()
        dth = num[2]
        dP = np.asarray(dP, float).ravel()
        nt = self.bvp.n_theta
        if TANGENT_NUMERIC and not np.any(dP[nt:]):
            if sparse_lu.available():
                # only theta moves: dg/dtheta (the mapped theta-derivative kernel, compiled once
                # loaded) times the step, then the solve on the LU of J at this point, which Newton's
                # last iterate left when (w, P) is that solution in other scales (same_point)
                same = self.same_point(w, P)
                wj, Pj = same if same is not None else (np.asarray(w, float), np.asarray(P, float))
                try:
                    lu = self.factor_at(wj, Pj)
                    if lu is None:
                        return np.full(self.n_w, np.nan)
                    rhs = as_csc(buffered(dth)(wj, Pj)[0], dth.size_out(0)) @ dP[:nt]
                except RuntimeError:
                    return np.full(self.n_w, np.nan)
                dw = -lu.solve(rhs)
                return dw if same is None else self._physical(dw, Pj) / self._scale_vector(P)
            jac = num[1]
            if getattr(self, "_implicit", (None,))[0] is not jac:
                wm, Pm, rm = ca.MX.sym("w", self.n_w), ca.MX.sym("P", self.n_par), ca.MX.sym("r", self.n_g)
                self._implicit = (jac, ca.Function("implicit", [wm, Pm, rm], [-ca.solve(jac(wm, Pm)[0], rm, "csparse")]))
            try:         # through the functions' buffers (fastcall: no DM conversions)
                rhs = as_csc(buffered(dth)(w, P)[0], dth.size_out(0)) @ dP[:nt]
                # the solve by a plain call: a function buffer keeps a memory of its own, and with
                # it csparse's factors (90 MB more at 10,000 intervals, docs/benchmarks.md section 6)
                return np.array(self._implicit[1](w, P, rhs)).ravel()
            except RuntimeError:
                return np.full(self.n_w, np.nan)
        jac = num[1]
        if getattr(self, "_tangent", (None,))[0] is not jac:
            # dg/dP dP by forward AD of the symbolic g (the kernels carry no derivatives), the
            # Jacobian from the numeric (compiled) one: the same operations as on the VM alone, so
            # the same bits (a predictor that differed at 1e-11 changed a pinned-base path)
            wm, Pm, dPm = ca.MX.sym("w", self.n_w), ca.MX.sym("P", self.n_par), ca.MX.sym("dP", self.n_par)
            rhs = ca.jtimes(self.g_fun(wm, Pm), Pm, dPm)
            step = -ca.solve(jac(wm, Pm)[0], rhs, "csparse")
            self._tangent = (jac, ca.Function("tangent", [wm, Pm, dPm], [step]))
        try:
            return np.array(self._tangent[1](w, P, dP)).ravel()
        except RuntimeError:       # NaN in the Jacobian (csparse asserts on it)
            return np.full(self.n_w, np.nan)

    def newton_correction(self, w, P):
        """The Newton correction dw = -(dg/dw)^-1 g at (w, P) (on the numeric functions and the LU of
        :meth:`factor_at`; csparse without scipy): the error estimate of an iterate (Deuflhard's
        error-oriented test, :meth:`~kinetic_bvp.bvp.newton.Workspace._small`).  NaN where the
        Jacobian cannot be factorised."""
        if sparse_lu.available():
            try:
                _, g = self.jacobian_at(w, P)
                lu = self.factor_at(w, P)
            except RuntimeError:
                return np.full(self.n_w, np.nan)
            return np.full(self.n_w, np.nan) if lu is None else -lu.solve(g)
        g, jac, _ = self.numeric()
        if getattr(self, "_correction", (None,))[0] is not jac:
            wm, Pm = ca.MX.sym("w", self.n_w), ca.MX.sym("P", self.n_par)
            step = -ca.solve(jac(wm, Pm)[0], g(wm, Pm), "csparse")
            self._correction = (jac, ca.Function("correction", [wm, Pm], [step]))
        try:
            return np.array(self._correction[1](w, P)).ravel()
        except RuntimeError:       # NaN in the Jacobian (csparse asserts on it)
            return np.full(self.n_w, np.nan)

    # -- the Jacobian at a point and its LU: computed once per point, shared by every client ----
    def jacobian_at(self, w, P):
        """(dg/dw as a scipy CSC matrix, g) at (w, P) from the numeric functions (:meth:`numeric`).
        The last point evaluated is remembered with its LU (:meth:`factor_at`): Newton's iterations,
        the predictor at the solution they reach, the acceptance tests and the algebraic error check
        then evaluate and factorise J once per point.  Raises ``RuntimeError`` where the evaluation
        fails."""
        pt = self._remembered(w, P)
        if pt is not None and pt[2] is not None:
            return pt[2], pt[3]
        self._point = None          # the old J and LU go first (70 MB at 10,000 intervals)
        J, g = self.jacobian_assembly()(w, P)
        g.flags.writeable = False   # remembered: a caller that wrote into it would change the next one's
        self._point = [np.array(w, float), np.array(P, float), J, g, None]
        return J, g

    def residual_at(self, w, P) -> np.ndarray:
        """g at (w, P): the remembered one at the last point evaluated, else one evaluation (which is
        remembered without its Jacobian)."""
        pt = self._remembered(w, P)
        if pt is not None:
            return pt[3]
        g = np.asarray(buffered(self.numeric()[0])(w, P)[0], float).ravel()
        g.flags.writeable = False
        self._point = [np.array(w, float), np.array(P, float), None, g, None]
        return g

    def factor_at(self, w, P):
        """The sparse LU of dg/dw at (w, P) (:func:`~kinetic_bvp.bvp.sparse_lu.factorise`: None where
        J is singular or not finite), computed once per point (:meth:`jacobian_at`)."""
        self.jacobian_at(w, P)
        pt = self._point
        if pt[4] is None:
            pt[4] = (sparse_lu.factorise(pt[2]),)
        return pt[4][0]

    def _remembered(self, w, P):
        """The remembered point's record if it is (w, P) exactly, else None."""
        pt = self._point
        return pt if pt is not None and np.array_equal(pt[0], w) and np.array_equal(pt[1], P) else None

    def forget_point(self) -> None:
        """Drop the remembered point, its Jacobian and LU (:meth:`jacobian_at`)."""
        self._point = None

    def _scale_vector(self, P) -> np.ndarray:
        """The scale of every decision variable (x_scale per state at each node, p_scale) in P."""
        nt, N, nx = self.bvp.n_theta, self.N, self.bvp.n_x
        P = np.asarray(P, float)
        return np.concatenate([np.tile(P[nt + N:nt + N + nx], N * (self.K + 1) + 1), P[nt + N + nx:]])

    def _physical(self, w, P) -> np.ndarray:
        return np.asarray(w, float) * self._scale_vector(P)

    def same_point(self, w, P):
        """The remembered (w*, P*) (:meth:`jacobian_at`) when (w, P) is the same physical point in
        other variable scales: the same theta and mesh, the physical unknowns equal to within 8
        rounding units.  Else None.  (The predictor re-encodes a solution in scales of its own values;
        its Jacobian is then the one Newton's last iterate left, up to the diagonal scalings.)"""
        pt = self._point
        if pt is None:
            return None
        nt, N = self.bvp.n_theta, self.N
        P = np.asarray(P, float)
        if not np.array_equal(pt[1][:nt + N], P[:nt + N]):
            return None
        a, b = self._physical(pt[0], pt[1]), self._physical(w, P)
        if np.all(np.abs(a - b) <= 8.0 * np.finfo(float).eps * np.maximum(np.abs(a), np.abs(b))):
            return pt[0], pt[1]
        return None

    def jac_g_fun(self):
        """CasADi function (w, P) -> (dg/dw, g), assembled from per-interval Jacobians.

        The Jacobian of the one-interval function (a dense block: its K+1 node values,
        the next interval's start and p) is derived once (SX) and mapped over the
        intervals; its entries are scattered into the block-banded pattern of dg/dw
        by one gather and a sparsity cast.  Evaluating it costs one pass over the
        intervals, and building it costs the same for any N (AD of the whole MX graph
        would sweep it once per colour of the pattern).
        """
        if self._jac is None:
            self._jac = self._jac_with(self.kernels.jac.vm)
        return self._jac

    def _interval_entries(self, jint: ca.Function):
        """Global (row, column) of every nonzero of the one-interval Jacobian ``jint`` mapped over the
        intervals, in the mapped output's order: interval by interval, column-major inside each."""
        nx, N, blk = self.bvp.n_x, self.N, self.block
        rk, ck = (np.asarray(v, np.int64) for v in jint.sparsity_out(0).get_triplet())
        i = np.arange(N, dtype=np.int64)[:, None]
        rows = (self.bvp.n_a + i * blk + rk[None, :]).ravel()
        cols = np.where(ck[None, :] < blk + nx, i * blk + ck[None, :],
                        N * blk + nx + (ck[None, :] - blk - nx)).ravel()
        return rows, cols

    def _mapped_jacobian(self, jint: ca.Function):
        """(the interval Jacobians' nonzeros, nnz x N; the interval residuals) mapped over the mesh,
        and the boundary rows' Jacobians (by AD of their own, small expressions)."""
        Zcols, nxt, h, xs, ps, p_phys, theta, g, ga, gb = self._args
        nx, N, blk = self.bvp.n_x, self.N, self.block
        vals, rmid = jint.map(N)(Zcols, nxt, self.w_sym[N * blk + nx:], h.T, xs, ps, theta)
        return vals, rmid, ca.jacobian(ga, self.w_sym), ca.jacobian(gb, self.w_sym)

    def _jac_with(self, jint: ca.Function) -> ca.Function:
        ga, gb = self._args[8], self._args[9]
        N, blk = self.N, self.block
        vals, rmid, Ja, Jb = self._mapped_jacobian(jint)
        rows_i, cols_i = self._interval_entries(jint)
        order = np.lexsort((rows_i, cols_i))                         # column-major
        # the pattern from its compressed columns, one Python list at a time (CasADi takes lists;
        # three lists of 1.56 million ints at once were a 170-MB peak at 10,000 intervals)
        colind = np.searchsorted(cols_i[order], np.arange(self.n_w + 1)).tolist()
        sp_mid = ca.Sparsity(self.n_g, self.n_w, colind, rows_i[order].tolist())
        del colind
        assert sp_mid.nnz() == len(order)
        J_mid = ca.sparsity_cast(vals.nz[order.tolist()], sp_mid)
        J = J_mid + ca.vertcat(Ja, type(Ja)(N * blk, self.n_w), Jb)
        return ca.Function("jac_g", [self.w_sym, self.P_sym], [J, ca.vertcat(ga, ca.vec(rmid), gb)])


class NumericFunctions:
    """The three numeric functions of :meth:`Collocation.numeric`, (g, jac_g, dg_dtheta), each built on
    first access: indexing or unpacking like a tuple."""

    def __init__(self, *makers):
        self._makers = makers
        self._built = [None] * len(makers)

    def __getitem__(self, i):
        if self._built[i] is None:
            self._built[i] = self._makers[i]()
        return self._built[i]

    def __len__(self):
        return len(self._makers)

    def __iter__(self):
        return (self[i] for i in range(len(self)))


class JacobianAssembly:
    """(w, P) -> (dg/dw as a scipy CSC matrix, g): the same matrix as :meth:`Collocation.jac_g_fun`,
    bit for bit, assembled in numpy.

    One CasADi function evaluates the one-interval Jacobian blocks mapped over the intervals, the
    residual and the boundary rows' Jacobians (through its buffers, :mod:`~kinetic_bvp.bvp.fastcall`);
    one numpy gather with a permutation computed once per N puts their entries in the CSC order of
    the block-banded pattern.  The CasADi gather does the same inside the graph, with a Sparsity and
    an index vector of every nonzero built from Python lists and a work vector per step: 120 MB for
    the function and 64 MB for its buffer at 10,000 intervals (1.56 million nonzeros), against
    about 40 MB here.
    """

    def __init__(self, col: Collocation, jint: ca.Function):
        ga, gb = col._args[8], col._args[9]
        N, blk, n_a = col.N, col.block, col.bvp.n_a
        vals, rmid, Ja, Jb = col._mapped_jacobian(jint)
        self._f = ca.Function("jac_blocks", [col.w_sym, col.P_sym], [vals, ca.vertcat(ga, ca.vec(rmid), gb), Ja, Jb])
        self._call = buffered(self._f)       # kept alive with the function it is cached on
        # global (row, column) of every entry, in the order of [Ja nonzeros, vals, Jb nonzeros]; then
        # the CSC order of the whole
        rows_mid, cols_mid = col._interval_entries(jint)
        ra, ca_ = (np.asarray(v, np.int64) for v in self._f.sparsity_out(2).get_triplet())
        rb, cb = (np.asarray(v, np.int64) for v in self._f.sparsity_out(3).get_triplet())
        rows = np.concatenate([ra, rows_mid, n_a + N * blk + rb])
        cols = np.concatenate([ca_, cols_mid, cb])
        del rows_mid, cols_mid
        self.order = np.lexsort((rows, cols))
        self.indices = rows[self.order].astype(np.int32)
        self.indptr = np.searchsorted(cols[self.order], np.arange(col.n_w + 1)).astype(np.int32)
        self.shape = (col.n_g, col.n_w)

    def __call__(self, w, P):
        import scipy.sparse as sps
        vals, g, ja, jb = self._call.raw(w, P)
        data = np.concatenate([ja, vals, jb])[self.order]
        J = sps.csc_matrix((data, self.indices.copy(), self.indptr.copy()), shape=self.shape)
        return J, g.copy()
