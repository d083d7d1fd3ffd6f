"""Solution of one incline case: profiles, integral quantities, verification, diagnostics."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import problem as inc
from ...physics import model as mdl
from ...bvp.mesh import MeshFunction, gauss_legendre
from ...bvp.verify import reintegration_mismatch
from ...status import Status

PROFILE_COLUMNS = ("y_over_d", "u", "nu", "T", "S", "p", "Q", "L_over_d", "V")


@dataclass
class Checks:
    """Verification of a solution (all relative, dimensionless)."""

    nlp_residual: float = math.nan        # max |g| of the scaled NLP constraints
    boundary_residual: float = math.nan   # max |bc| (base and top conditions)
    defect: float = math.nan              # max relative continuous residual between collocation points
    shear_balance: float = math.nan       # |S(0) - S(H) - holdup sin| / S(0)
    pressure_balance: float = math.nan    # |p(0) - p(H) - holdup cos| / p(0)
    holdup_balance: float = math.nan      # |int nu dy - holdup| / holdup
    reintegration: float = math.nan       # max relative mismatch of an RK4 re-integration between nodes
    worst: str = ""                       # where the largest NLP residual sits

    def as_dict(self):
        return dict(self.__dict__)


class Solution:
    """A solved (or failed) incline case.

    Attributes: ``H`` (flow depth / d), ``U`` (depth-averaged velocity / (g d)^1/2),
    ``profiles`` (dict of node arrays, see :data:`PROFILE_COLUMNS`), ``converged``,
    ``outcome``, ``message``, ``checks``, ``stats``.
    """

    def __init__(self):
        self.theta = None
        self.fun: MeshFunction | None = None
        self.H = math.nan
        self.U = math.nan
        self.profiles: dict = {}
        self.converged = False
        self.outcome = Status.NOT_RUN
        self.message = ""
        self.checks = Checks()
        self.failed_checks: tuple = ()      # names of the verification checks that failed (finalize)
        self.stats: dict = {}
        self.wall_time_s = math.nan
        self.solver = None
        self.options = None                 # model.ModelOptions and solver.Numerics of the solve: a
        self.numerics = None                # saved solution is read back without its solver
        self.segments = None                # exact interfaces: the branch of each segment, bottom to top
        self.ends = None                    # and their ends in y/H (0, interfaces, 1)
        self.companion = None               # and the smoothed solution they were solved from
        self._smoothed_start = None         # (its summary, for a solution read back by load())

    # ------------------------------------------------------------------
    @classmethod
    def failure(cls, theta, solver, outcome, message, wall):
        s = cls()
        s.theta, s.solver, s.outcome, s.message, s.wall_time_s = np.asarray(theta), solver, outcome, message, wall
        s.options, s.numerics = getattr(solver, "options", None), getattr(solver, "numerics", None)
        return s

    @classmethod
    def from_mesh(cls, theta, fun: MeshFunction, H: float, solver, stats: dict):
        s = cls()
        s.theta, s.fun, s.H, s.solver, s.stats = np.asarray(theta, float), fun, float(H), solver, stats
        s.options, s.numerics = solver.options, solver.numerics
        s._profiles()
        return s

    @classmethod
    def from_segments(cls, theta, whole: MeshFunction, ends, labels, H: float, solver, stats: dict):
        """An exact-interface solution: ``whole`` on [0, 1] with the interfaces ``ends[1:-1]`` as
        mesh nodes, segment j on branch ``labels[j]`` (:mod:`kinetic_bvp.scenes.incline.exact`)."""
        s = cls()
        s.theta, s.fun, s.H, s.solver, s.stats = np.asarray(theta, float), whole, float(H), solver, stats
        s.options, s.numerics = solver.options, solver.numerics
        s.segments, s.ends = [int(b) for b in labels], np.asarray(ends, float)
        s._profiles()
        return s

    def pieces(self) -> list:
        """(MeshFunction, branch) of every segment (one piece, branch None, without interfaces)."""
        if self.segments is None:
            return [(self.fun, None)]
        from ...bvp.stacked import split
        return list(zip(split(self.fun, self.ends), self.segments))

    def _whole_interval(self, name: str, i: int) -> int:
        """The interval of :attr:`fun` of interval i of a row or column named ``name`` of the solve
        (with exact interfaces, 'x-momentum (29)[j]' is segment j of the stacked problem, which runs
        backward in odd segments: :mod:`kinetic_bvp.bvp.stacked`)."""
        from ...bvp.stacked import segment_of
        j = None if self.segments is None else segment_of(name)
        if j is None:
            return i
        n = self.fun.N // len(self.segments)
        return j * n + (min(i, n) if j % 2 == 0 else max(n - 1 - i, 0))

    def _piece_options(self, b):
        if b is None:
            return self.options
        from .exact import branch_options
        return branch_options(self.options, b)

    def interfaces(self) -> list:
        """Per interface of an exact-interface solution: which switch, y/d, and nu, p = (p/T)(nu) T
        and the chain length L/d below and above (p jumps in the piecewise reading, by the jump of
        p/T times T; L is continuous at the chain switch of rule max, and jumps in rule printed)."""
        out = []
        pcs = self.pieces()
        for (lo, bl), (hi, bh) in zip(pcs[:-1], pcs[1:]):
            sides = []
            for x, b in ((lo.x_end, bl), (hi.Z[:, 0], bh)):
                X = inc.to_physical(x[:, None], self.options, self.numerics.transformed)
                P = self.parameters
                m = mdl.material_functions(X[2], X[4], X[0], P["restitution"], P["chain_constant"],
                                           self._piece_options(b))
                sides.append((float(X[2, 0]), float(np.asarray(m.p).ravel()[0]),
                              float(np.asarray(m.L + 0.0 * X[2]).ravel()[0])))
            (nl, pl, Ll), (nh, ph, Lh) = sides
            out.append({"switch": "chain length (33)" if bl and bh else f"branch at nu = {self.options.nu_switch:g}",
                        "y_over_d": float(hi.mesh[0] * self.H), "nu_below": nl, "nu_above": nh,
                        "p_below": pl, "p_above": ph, "p_jump": ph - pl, "L_below": Ll, "L_above": Lh})
        return out

    @property
    def parameters(self):
        return mdl.unpack_parameters(self.theta)

    @property
    def holdup(self):
        if self.theta is None:           # a Solution that was never solved
            return float("nan")
        return float(self.theta[mdl.P.holdup])

    @property
    def inclination_deg(self):
        if self.theta is None:
            return float("nan")
        return math.degrees(self.theta[mdl.P.inclination_rad])

    def _profiles(self):
        opts = self.options
        tr = self.numerics.transformed
        t = self.fun.nodes()
        X = inc.to_physical(self.fun.node_values(), opts, tr)
        S, u, nu, Q, T, V = X
        P = self.parameters
        p, L = np.empty_like(nu), np.empty_like(nu)
        if self.segments is None:
            which, branches = np.zeros(len(t), int), [None]
        else:
            from ...bvp.stacked import piece_index
            which, branches = piece_index(self.ends, t), self.segments
        for j, b in enumerate(branches):       # each node with its own segment's branch
            k = which == j
            m = mdl.material_functions(nu[k], T[k], S[k], P["restitution"], P["chain_constant"],
                                       self._piece_options(b))
            p[k], L[k] = np.asarray(m.p), np.asarray(m.L) + 0 * nu[k]
        self.profiles = {"y_over_d": t * self.H, "u": u, "nu": nu, "T": T, "S": S,
                         "p": p, "Q": Q, "L_over_d": L, "V": V}
        # depth average of the collocation polynomial of u, exact for the polynomial
        self.U = self.integrate_state(1) / self.H
        self.flow_rate = self.integrate_state(lambda X: X[1] * X[2])

    def integrate_state(self, k, physical: bool = True) -> float:
        """int_0^H x_k dy by Gauss quadrature of the collocation polynomial (exact if x_k is a state polynomial).

        ``k`` is a state index or a callable of the physical state array (nx x M).
        """
        opts = self.options
        tr = self.numerics.transformed
        xg, wg = gauss_legendre(self.fun.K + 3)
        s = 0.5 * (xg + 1.0)
        vals = self.fun.evaluate_local(s)                    # nx x N x ns
        nx, N, ns = vals.shape
        phys = inc.to_physical(vals.reshape(nx, -1), opts, tr).reshape(nx, N, ns) if physical else vals
        h = np.diff(self.fun.mesh)
        vals = k(phys.reshape(nx, -1)).reshape(N, ns) if callable(k) else phys[k]
        return float(self.H * np.sum(h[:, None] * 0.5 * wg[None, :] * vals))

    # ------------------------------------------------------------------
    def finalize(self):
        """Verify and set ``converged``, ``outcome`` and ``message``."""
        st = self.stats
        self.converged = False               # a re-finalized solution earns it again
        self.verify()
        tol = self.solver.numerics.verify_tol
        c = self.checks
        if not st.get("success", False):
            self.outcome = Status.SOLVER_FAILED
            tried = ", ".join(f"{a[0]}: {a[1]}" for a in st.get("attempts", [])) or st.get("status")
            self.message = (f"the solver did not converge ({tried}) after {st.get('iterations')} iterations; "
                            f"largest residual {c.nlp_residual:.2e} in {c.worst}. Try a warm start from a "
                            "neighbouring case, more mesh intervals, or a smaller continuation step.")
            return
        failed = []
        names = []                 # the names of the checks that failed (self.failed_checks)
        res_lim = max(1e-8, 10 * self.solver.numerics.ipopt_tol)
        limits = {"nlp_residual": res_lim, "boundary_residual": res_lim, "defect": 10 * self.solver.numerics.defect_tol,
                  "shear_balance": tol, "pressure_balance": max(tol, 1e-5), "holdup_balance": tol,
                  "reintegration": 1e-4}
        if self.solver.options.branch_blend == "piecewise":
            # the piecewise reading does not conserve p across the switch (p/T jumps): not a check
            limits.pop("pressure_balance")
        for k, lim in limits.items():
            v = getattr(c, k)
            if not (v <= lim):
                failed.append(f"{k} = {v:.2e} > {lim:.0e}")
                names.append(k)
        nu = self.profiles["nu"]
        if not (np.all(nu > 0) and np.all(nu < self.solver.options.nu_singular) and np.all(self.profiles["T"] > 0)):
            failed.append("nu or T outside the physical range")
            names.append("physical_range")
        self.failed_checks = tuple(names)
        if failed:
            self.outcome = Status.NOT_VERIFIED
            hint = ("a tighter numerics.ipopt_tol" if any(f.startswith(("nlp_", "boundary_")) for f in failed)
                    else "more mesh intervals (numerics.intervals) or a tighter numerics.defect_tol")
            self.message = (f"the solver ({st.get('method')}) converged but the solution failed verification: "
                            + "; ".join(failed) + f". Try {hint}.")
            return
        self.converged = True
        self.outcome = Status.CONVERGED
        where = (f"{self.fun.N} intervals" if self.segments is None else
                 f"{len(self.segments)} segments of {self.fun.N // len(self.segments)} intervals")
        self.message = (f"converged and verified in {st.get('iterations_total', st.get('iterations'))} "
                        f"iterations ({st.get('method')}) on {where} (defect {c.defect:.1e}, "
                        f"pressure balance {c.pressure_balance:.1e})")
        if self.segments is not None:
            self.message += (f"; exact interfaces ({self.options.branch_blend} reading), segments: "
                             f"{st.get('segments_text', '')}")

    def verify(self):
        """Fill :attr:`checks` (see :class:`Checks`)."""
        c = self.checks
        g = self.stats.get("g")
        col = self.stats.get("collocation")
        if g is not None and col is not None:
            a = np.abs(g)
            c.nlp_residual = float(np.max(a))
            nA = len(col.bvp.bc_a_names)
            nB = len(col.bvp.bc_b_names)
            c.boundary_residual = float(max(np.max(a[:nA]), np.max(a[-nB:])))
            kind, name, i, j = col.row_labels()[int(np.argmax(a))]
            y = self.fun.mesh[min(self._whole_interval(name, i), self.fun.N)] * self.H
            c.worst = f"{kind} row of '{name}' at y/d = {y:.3g} (interval {i})"
        if self.fun is None or not np.isfinite(self.H):
            return c
        xs = self.stats.get("x_scale", np.ones(6))
        c.defect = max(float(np.max(self._piece_solver(b).defect_per_interval(f, self.H, self.theta, xs)[0]))
                       for f, b in self.pieces())
        P = self.parameters
        pr = self.profiles
        th, V = P["inclination_rad"], P["holdup"]
        # against the quadrature of nu, not the state V (S + V sin is a linear invariant of the scheme)
        c.shear_balance = abs(pr["S"][0] - pr["S"][-1] - self.integrate_state(2) * math.sin(th)) / abs(pr["S"][0])
        c.pressure_balance = abs(pr["p"][0] - pr["p"][-1] - V * math.cos(th)) / abs(pr["p"][0])
        c.holdup_balance = abs(self.integrate_state(2) - V) / V
        c.reintegration = self.reintegration_mismatch()
        return c

    def reintegration_mismatch(self, substeps: int | None = None) -> float:
        """Independent check: RK4 from each mesh node to the next, compared with the next node value.

        Relative to the state scale; substeps per interval of classical Runge-Kutta
        (order 4, independent of the collocation scheme), by default enough for 1,000
        steps over the depth (at least 8 per interval), so that on a coarse high-degree
        mesh the check measures the collocation solution and not RK4's own error.  The
        steps run in one call of a compiled CasADi function (:meth:`InclineSolver.rk4_function`;
        the check itself is the generic core's, :func:`kinetic_bvp.bvp.verify.reintegration_mismatch`).
        """
        out = 0.0
        floor = self.solver.workspace.policy.scale_floor
        scale = np.maximum(np.max(np.abs(self.fun.node_values()), axis=1), floor)   # the whole depth's
        for f, b in self.pieces():                 # an interface is not integrated across
            n = substeps or max(8, int(math.ceil(1000 / f.N)))
            out = max(out, reintegration_mismatch(f, self._piece_solver(b).rk4_function(n), [self.H], self.theta,
                                                  floor, scale))
        return out

    def _piece_solver(self, b):
        """The solver whose right-hand side holds on a segment of branch b (the solve's own if None)."""
        return self.solver if b is None else self.solver.branch_solver(b)

    # ------------------------------------------------------------------
    def summary(self, case: dict | None = None) -> dict:
        """The dict written to ``summary.json``."""
        st = self.stats
        num = self.numerics
        out = {
            "H_over_d": finite_or_none(self.H), "U_over_sqrt_gd": finite_or_none(self.U),
            "flow_rate": finite_or_none(getattr(self, "flow_rate", math.nan)),
            "holdup": finite_or_none(self.holdup),
            "inclination_deg": finite_or_none(self.inclination_deg),
            "converged": bool(self.converged), "outcome": self.outcome, "message": self.message,
            "max_residual": finite_or_none(self.checks.nlp_residual),
            "iterations": int(st.get("iterations_total", st.get("iterations", 0)) or 0),
            "wall_time_s": finite_or_none(self.wall_time_s),
            "mesh_intervals": int(self.fun.N) if self.fun is not None else None,
            "degree": num.degree if num else None, "scheme": num.scheme if num else None,
            "checks": {k: (finite_or_none(v) if isinstance(v, float) else v) for k, v in self.checks.as_dict().items()},
            "continuation_steps": st.get("continuation_steps"),
            "refinement_history": [list(h) for h in st.get("history", [])],
            "switch": self._switch_summary(),
        }
        if st.get("solutions"):
            out["solutions"] = st["solutions"]
        if case is not None:
            out["case"] = case
        return out

    def _switch_summary(self) -> dict:
        """How the branch switch was solved: smoothed (its width) or as exact interfaces (the
        reading, the segments and every interface)."""
        o = self.options
        if o is None:
            return {}
        if self.segments is None:
            return {"form": "smoothed" if o.branch_width > 0 else "sharp", "width": o.branch_width,
                    "blend": o.branch_blend}
        from .exact import branch_name
        out = {"form": "exact interfaces", "reading": o.branch_blend,
               "segments": [{"branch": branch_name(b, o), "from_y_over_d": finite_or_none(self.ends[j] * self.H),
                             "to_y_over_d": finite_or_none(self.ends[j + 1] * self.H)} for j, b in enumerate(self.segments)]}
        if self.fun is not None and np.isfinite(self.H):
            out["interfaces"] = self.interfaces()
        if self.stats.get("pinned"):
            out["pinned"] = self.stats["pinned"]
        if self.stats.get("pinned_base_weight") is not None:
            out["pinned_base"] = {"nu": o.nu_switch, "dense_weight": self.stats["pinned_base_weight"],
                                  "meaning": "the base sits on the switch; its conditions use the material "
                                             "functions blended with this weight of the dense branch (the limit "
                                             "of the smoothed problems as the width goes to 0)"}
        if self.companion is not None:
            out["smoothed_start"] = {"width": self.companion.options.branch_width,
                                     "H_over_d": finite_or_none(self.companion.H),
                                     "U_over_sqrt_gd": finite_or_none(self.companion.U)}
        elif self._smoothed_start is not None:          # read back by load()
            out["smoothed_start"] = dict(self._smoothed_start)
        return out

    def profile_table(self) -> np.ndarray:
        return np.column_stack([self.profiles[k] for k in PROFILE_COLUMNS])

    # ------------------------------------------------------------------
    def save(self, path) -> str:
        """Write the solution to ``path`` (.npz, atomically): the collocation polynomial, the
        parameters, the model options and numerics, outcome, message and checks; enough for
        :meth:`load` to rebuild profiles, H, U and the summary without a solver."""
        import dataclasses
        import io as _io
        import json

        from ...io.files import atomic_write_bytes
        meta = {"format": SAVE_FORMAT, "H": finite_or_none(self.H), "converged": bool(self.converged),
                "outcome": self.outcome, "message": self.message, "checks": self.checks.as_dict(),
                "failed_checks": list(self.failed_checks), "wall_time_s": finite_or_none(self.wall_time_s),
                "options": dataclasses.asdict(self.options) if self.options is not None else None,
                "numerics": dataclasses.asdict(self.numerics) if self.numerics is not None else None,
                "stats": {k: self.stats[k] for k in SAVED_STATS if k in self.stats},
                "segments": self.segments, "ends": None if self.ends is None else [float(v) for v in self.ends],
                "smoothed_start": self._switch_summary().get("smoothed_start")}
        arrays = {"meta": np.array(json.dumps(meta, default=_json_safe))}
        if self.theta is not None:
            arrays["theta"] = np.asarray(self.theta, float)
        if self.fun is not None:
            arrays.update(mesh=self.fun.mesh, tau=self.fun.tau, Z=self.fun.Z, x_end=self.fun.x_end)
        buf = _io.BytesIO()
        np.savez(buf, **arrays)
        atomic_write_bytes(path, buf.getvalue())
        return str(path)

    @classmethod
    def load(cls, path) -> "Solution":
        """Read a solution written by :meth:`save`; it has no solver (``solver`` is None): its
        checks are those of the solve, and :func:`kinetic_bvp.solve_case` takes it as ``warm``."""
        import json
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("format") != SAVE_FORMAT:
                raise ValueError(f"{path}: not a kinetic_bvp solution file (format {meta.get('format')!r}, "
                                 f"expected {SAVE_FORMAT!r})")
            s = cls()
            s.theta = np.array(z["theta"]) if "theta" in z else None
            fun = (MeshFunction(np.array(z["mesh"]), np.array(z["tau"]), np.array(z["Z"]), np.array(z["x_end"]))
                   if "mesh" in z else None)
        if meta["options"] is not None:
            s.options = mdl.ModelOptions(**meta["options"])
        if meta["numerics"] is not None:
            from .solver import Numerics  # a dataclass; no solver is built
            s.numerics = Numerics(**meta["numerics"])
        s.stats = dict(meta["stats"])
        s.converged, s.outcome, s.message = meta["converged"], meta["outcome"], meta["message"]
        s.checks = Checks(**meta["checks"])          # NaN (not computed) is kept as NaN by json
        s.failed_checks = tuple(meta["failed_checks"])
        s.wall_time_s = math.nan if meta["wall_time_s"] is None else meta["wall_time_s"]
        if meta.get("segments") is not None:
            s.segments, s.ends = list(meta["segments"]), np.array(meta["ends"], float)
            s._smoothed_start = meta.get("smoothed_start")
        if fun is not None and meta["H"] is not None:
            s.fun, s.H = fun, float(meta["H"])
            s._profiles()
        return s


SAVE_FORMAT = "kinetic_bvp.Solution/1"
SAVED_STATS = ("iterations", "iterations_total", "continuation_steps", "history", "method", "status",
               "success", "x_scale", "continuation_path", "pinned", "segments_text", "topology_passes",
               "pinned_base_weight")


def _json_safe(v):
    """numpy scalars and arrays in the saved stats as JSON numbers and lists; NaN as None."""
    if isinstance(v, np.ndarray):
        return [_json_safe(x) for x in v.tolist()] if v.ndim else _json_safe(v.item())
    if isinstance(v, np.generic):
        return _json_safe(v.item())
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    return str(v)


def finite_or_none(v):
    """float(v) if it is a finite number, else None (for JSON)."""
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None
