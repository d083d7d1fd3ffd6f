"""Solve the incline BVP: collocation, Newton then IPOPT, warm starts, continuation, refinement, checks.

Algorithm (one case):

1. Start from a warm start (a neighbouring solution) or, cold, from the dense-core
   guess at the case or at the anchor (:meth:`InclineSolver.anchor_candidates`; shot
   profiles only as a last resort), followed by continuation to the case.
2. Solve the collocation system on the current mesh by CasADi's Newton, then by
   IPOPT if Newton fails (the system built once per (N, K, scheme) and reused).
3. Estimate the error by the continuous residual (defect) of the collocation
   polynomial between the collocation points, relative as in scipy's
   ``solve_bvp``: |x_h' - f(x_h)| / (1 + |f|) in scaled variables; if it is
   above ``defect_tol``, redistribute the mesh to equidistribute it (same N,
   the same NLP) or, if that is not enough, double N (sizes N0 * 2^k, shared
   between cases), and solve again from the interpolated solution.
4. Verify (:func:`verify`): NLP residuals, boundary residuals, global balances
   and an independent re-integration between mesh nodes.  Only a verified
   solution is reported as converged.

Statuses (``Solution.outcome``): ``converged``; ``solver_failed`` (IPOPT did not
converge: the message names the largest residual, its equation and depth);
``not_verified`` (IPOPT converged but a check failed); ``continuation_failed``;
``no_start`` (no starting solution could be built); ``time_limit``
(``numerics.time_limit_s`` reached: the message says where); ``solver_error`` (an exception
in one case, reported by :mod:`kinetic_bvp.studies.runner` without stopping the others).
"""
from __future__ import annotations

import math
import time

import numpy as np

from . import starts as gs
from . import problem as inc
from ...physics import model as mdl
from ...bvp.collocation import Collocation
from ...bvp.continuation import Path, StepControl, follow, tangent_predictor
from ...bvp.driver import refine, refit
from ...bvp.error import DefectControl, relative_defect
from ...bvp.mesh import MeshFunction, graded_mesh, halved, mesh_nodes
from ...bvp.newton import SolvePolicy, Workspace, wall_budget
from ...bvp.verify import rk4_step_function
from .numerics import Numerics  # noqa: F401  (re-exported: solver.Numerics)
from .solution import Solution
from ...status import Status


#: Budget (s) of a cold start where eq. (26) rules out a dense core: only shooting for a dilute
#: flow is tried, and a failure is reported in seconds rather than at numerics.time_limit_s.
HOPELESS_COLD_START_S = 10.0


#: Hold-up of one close-packed (hexagonal) monolayer of spheres, pi/(3 3^1/2) = 0.605 d.  Below it
#: a continuum flow is not even one particle deep; for the paper's material at 25 deg,
#: continuation from thicker flows stops (a fold in the hold-up) at about 0.58.  A cold start of a
#: thinner case gets the short budget :data:`HOPELESS_COLD_START_S`.
MONOLAYER_HOLDUP = math.pi / (3.0 * math.sqrt(3.0))


def thin_flow_text(holdup: float) -> str:
    """The expectation for a hold-up below :data:`MONOLAYER_HOLDUP`."""
    return (f"the hold-up {holdup:.3g} d is less than one close-packed monolayer of spheres "
            f"({MONOLAYER_HOLDUP:.3f} d), so the flow would not be one particle deep and the continuum model "
            "does not apply; for the paper's material the branch of steady flows followed from thicker flows "
            "ends near there (continuation stops at a hold-up of about 0.58 at 25 deg)")


def path_point(theta_from, theta_to, s: float) -> np.ndarray:
    """The parameters at s in [0, 1] on the incline's continuation path from theta_from to
    theta_to: linear in every parameter but the hold-up, which is interpolated geometrically
    (:class:`~kinetic_bvp.bvp.continuation.Path`)."""
    return incline_path(theta_from, theta_to)(s)


def incline_path(theta_from, theta_to) -> Path:
    """The continuation path of :func:`path_point`."""
    geometric = np.array([n == "holdup" for n in mdl.PARAMETER_NAMES])
    return Path(theta_from, theta_to, geometric=geometric)


class InclineSolver:
    """Collocation solver of the bumpy-base incline BVP for fixed model options and numerics.

    A client of the generic core: the collocation NLPs and the nonlinear solve are those of a
    :class:`~kinetic_bvp.bvp.newton.Workspace`, the refinement loop is
    :func:`~kinetic_bvp.bvp.driver.refine` with the defect controller, the continuation loop
    :func:`~kinetic_bvp.bvp.continuation.follow`.  What is the incline's own: the starts
    (anchors, guesses, shooting), the policy values (``numerics``), verification and diagnosis.
    """

    def __init__(self, options: mdl.ModelOptions | None = None, numerics: Numerics | None = None,
                 exact: bool | None = None):
        self.options = options or mdl.ModelOptions()
        self.numerics = numerics or Numerics()
        #: exact interfaces at the branch switch (model.branch_width = 0, the default): every case is
        #: solved first with the switch smoothed by numerics.homotopy_width (:attr:`companion`, which
        #: owns the starts, continuation and refinement), then with the switch as an exact interface
        #: (:meth:`sharpen`, the segments of :mod:`kinetic_bvp.scenes.incline.exact`)
        self.exact = self.options.branch_width == 0 if exact is None else bool(exact)
        self.bvp = inc.make_bvp(self.options, self.numerics.transformed)
        nm = self.numerics
        self.workspace = Workspace(self.bvp, nm.degree, nm.scheme, SolvePolicy(
            newton_tol=nm.ipopt_tol, newton_max_iter=20, ipopt_tol=nm.ipopt_tol, ipopt_max_iter=nm.max_iter,
            ipopt_max_intervals=nm.ipopt_max_intervals, scale_floor=1e-2, method=nm.method,
            time_limit_s=nm.time_limit_s))
        self._rk4: dict = {}
        if self.exact:
            from dataclasses import replace
            from .exact import InterfaceProblems
            smooth = replace(self.options, branch_width=nm.homotopy_width,
                             chain_width=self.options.chain_width or 2.0 * nm.homotopy_width)
            self.companion = InclineSolver(smooth, nm, exact=False)
            self.interfaces = InterfaceProblems(self.options, nm.transformed, nm.degree, nm.scheme,
                                                self.workspace.policy)
            self._branches: dict = {}

    @property
    def _deadline(self):
        """Wall-clock limit of the current solve (numerics.time_limit_s), or None."""
        return self.workspace.deadline

    @_deadline.setter
    def _deadline(self, value):
        self.workspace.deadline = value

    @property
    def build_time(self) -> float:
        """Time spent building collocation NLPs."""
        return self.workspace.build_time_s

    # ------------------------------------------------------------------
    def collocation(self, n_intervals: int) -> Collocation:
        """The (cached) collocation NLP on n_intervals."""
        return self.workspace.collocation(n_intervals)

    def _ipopt_wall_budget(self) -> float:
        """IPOPT's ``max_wall_time`` for the next call (:func:`~kinetic_bvp.bvp.newton.wall_budget`)."""
        return wall_budget(self._deadline, float(self.numerics.time_limit_s))

    def rhs_numpy(self, theta):
        """t-derivative of the solver states on numpy arrays nx x M (for defects and checks).

        Evaluated by the BVP's compiled right-hand side (one CasADi call for all M
        points: the same formulas as the numpy path of ``model.rhs_y``, which
        ``tests/physics/test_backend.py`` checks agree, at a fraction of numpy's per-call overhead).
        """
        theta = np.asarray(theta, float)
        return lambda X, H: self.workspace.rhs(X, [float(H)], theta)

    # ------------------------------------------------------------------
    def rk4_function(self, substeps: int):
        """CasADi function (x0: nx x N, h: 1 x N, H, theta) -> x after ``substeps`` classical RK4
        steps of length h/substeps on each interval (cached per number of substeps)."""
        if substeps not in self._rk4:
            self._rk4[substeps] = rk4_step_function(self.bvp, substeps)
        return self._rk4[substeps]

    def solve_on_mesh(self, theta, mesh, start: MeshFunction, H0: float, method: str = "auto"):
        """One solve of the collocation system on ``mesh`` from ``start`` (solver variables).

        ``method``: "ipopt" (the NLP with bounds), "newton" (Newton's method,
        :func:`~kinetic_bvp.bvp.newton.newton_iterations`, on the same square system: no bounds, fast
        from a good start) or "auto" (Newton first, IPOPT if Newton fails or
        leaves the physical range); the policy is :mod:`kinetic_bvp.bvp.newton`'s.
        Returns (fun, H, stats).
        """
        fun, p, info = self.workspace.solve_on_mesh(theta, mesh, start, [H0], method)
        return fun, float(p[0]), info

    def defect_per_interval(self, fun: MeshFunction, H: float, theta, xs):
        """Relative defect max_k |r_k| / (x_scale + |f_k|) (scaled variables) on each interval, and
        per state (:func:`~kinetic_bvp.bvp.error.relative_defect`)."""
        f = self.rhs_numpy(theta)
        return relative_defect(fun, lambda X: f(X, H), xs)

    # ------------------------------------------------------------------
    def _attempt(self, theta, start: MeshFunction, H0: float, mesh=None, solved: dict | None = None):
        """Solve on a mesh, then refine until the defect meets the tolerance.

        Refinement (:func:`~kinetic_bvp.bvp.driver.refine` with
        :class:`~kinetic_bvp.bvp.error.DefectControl`): first redistribute the nodes to
        equidistribute the defect (same N, so the NLP already built is reused); if the defect is
        still above tolerance, double N (sizes N0 * 2^k, so builds are shared between cases); a
        failed solve on the new mesh is retried with every interval of the old one halved.
        """
        nm = self.numerics
        mesh = graded_mesh(nm.intervals, nm.grading) if mesh is None else mesh
        if solved is not None and solved.get("success"):
            fun, H, st = start, H0, solved        # already solved on this mesh (continuation's last step)
        else:
            fun, H, st = self.solve_on_mesh(theta, mesh, start, H0)
        history = [(len(mesh) - 1, st["method"], st["status"], st["iterations"])]
        totals = {"iterations": st["iterations"], "wall": st["wall_time_s"]}
        if st["success"]:
            def solve(new_mesh, frm, p_from, what="refine"):
                f2, H2, st2 = self.solve_on_mesh(theta, new_mesh, frm, float(p_from[0]))
                history.append((len(new_mesh) - 1, st2["method"], st2["status"], st2["iterations"]))
                totals["iterations"] += st2["iterations"]
                totals["wall"] += st2["wall_time_s"]
                return f2, np.array([H2]), st2
            control = DefectControl(self._interval_defect(theta), nm.degree + 1, nm.max_intervals)
            out = refine((fun, np.array([H]), st), control, solve, nm.defect_tol, nm.max_refinements,
                         nm.max_intervals, self._deadline)
            fun, p, st = out.state
            H = float(p[0])
            if out.status == -1:
                st = dict(st, time_limit=True)
        st = dict(st)
        st["iterations_total"], st["solve_time_total"], st["history"] = totals["iterations"], totals["wall"], history
        return fun, H, st

    def predict(self, fun: MeshFunction, H: float, theta_from, theta_to):
        """Tangent predictor: the solution at theta_to to first order from the one at theta_from
        (:func:`~kinetic_bvp.bvp.continuation.tangent_predictor`).  Returns (MeshFunction, H)."""
        f, p = tangent_predictor(self.workspace, fun, [H], theta_from, theta_to)
        return f, float(p[0])

    def _adapt_on_path(self, theta, fun: MeshFunction, H: float, st: dict):
        """Keep the mesh fitted to the solution along a continuation path.

        If the defect exceeds ``path_defect_factor * defect_tol``, the nodes are
        redistributed to equidistribute it (same N, the NLP already built) or, if the
        redistributed solve fails or the defect stays above, N is doubled (up to
        ``max_intervals``); the solution is re-solved at the same parameters.  Layers that
        sharpen along the path (the dilute top layer at steep slopes) then stay resolved,
        and the corrector does not stall on an under-resolved discrete problem.
        """
        nm = self.numerics
        fun, p, st = refit((fun, np.array([H]), st), self._interval_defect(theta), self._newton_at(theta),
                           nm.path_defect_factor * nm.defect_tol, nm.degree + 1, (1, 2), nm.max_intervals)
        return fun, float(p[0]), st, fun.mesh

    def _interval_defect(self, theta):
        """(fun, p, info) -> defect per interval in the solve's own variable scales."""
        return lambda f, p, info: self.defect_per_interval(f, float(p[0]), theta, info["x_scale"])[0]

    def _newton_at(self, theta):
        """(mesh, fun, p) -> (fun, p, info): a Newton solve at theta on mesh from fun."""
        def solve(mesh, frm, p_from):
            f2, H2, st2 = self.solve_on_mesh(theta, mesh, frm, float(p_from[0]), method="newton")
            return f2, np.array([H2]), st2
        return solve

    def continuation(self, theta_from, sol_from: "Solution", theta_to, max_steps: int = 80,
                     progress=None):
        """Follow solutions from theta_from to theta_to (hold-up interpolated geometrically).

        Natural-parameter continuation (:func:`~kinetic_bvp.bvp.continuation.follow`) in s in
        [0, 1] with a tangent predictor (:meth:`predict`) and Newton (IPOPT on small steps) as
        corrector, on the starting solution's own mesh (already adapted to its layers:
        interpolating it onto a coarser mesh moves it away from that mesh's discrete
        solution), re-fitted after each step (:meth:`_adapt_on_path`).  Adaptive step: grow by
        1.6 after a success in at most 6 iterations, halve after a failure (the step is
        rejected), give up below 1/1024.  Returns (fun, H, stats, path).
        """
        path = incline_path(theta_from, theta_to)

        def step(state, s0, s1, ds):
            fun, p, _ = state
            start, Hg = self.predict(fun, float(p[0]), path(s0), path(s1))
            f2, H2, st = self.solve_on_mesh(path(s1), fun.mesh, start, Hg,
                                            method="newton" if ds > 0.02 else "auto")
            return f2, np.array([H2]), st

        def adapt(state, s):
            if s >= 1.0 - 1e-12:
                return state
            f, H, st, _ = self._adapt_on_path(path(s), state[0], float(state[1][0]), state[2])
            return f, np.array([H]), st

        walk = follow(path, (sol_from.fun, np.array([sol_from.H]), None), step,
                      StepControl(first=1.0, grow=1.6, easy_iterations=6, min_step=1.0 / 1024,
                                  max_steps=max_steps),
                      after_step=adapt, deadline=self._deadline)
        record = walk.record
        if walk.status == "time limit":
            return None, None, {"status": f"time limit ({self.numerics.time_limit_s:g} s) reached",
                                "path": record, "reached": walk.reached}, record
        if walk.status == "step too small":
            return None, None, {"status": "step too small", "path": record, "reached": walk.reached}, record
        if not walk.ok:
            return None, None, {"status": f"too many steps (max {max_steps})", "path": record,
                                "reached": walk.reached}, record
        fun, p, last = walk.state
        return fun, float(p[0]), {"status": "ok", "path": record, "last": last}, record

    # ------------------------------------------------------------------
    def anchor_candidates(self, theta):
        """Starting cases for a cold start, in the order tried: (how, inclination, hold-up).

        First the dense-core guess at the case itself, then the dense-core guess at the
        anchor inclination (22 deg by default, where the guess converges for hold-ups
        from 1 to 40) and hold-up 10, continued first in inclination, then in hold-up:
        the path runner.solve_incline_cases takes (chains start at hold-up 10), so that
        where the model has two solutions (28 deg) a single case and a sweep agree;
        then at the anchor hold-up;
        last, solutions shot from the free surface at thin flows (:mod:`kinetic_bvp.scenes.incline.starts`).
        Every start but the first is followed by continuation to the case.
        """
        nm = self.numerics
        P = mdl.unpack_parameters(theta)
        incl, hold = math.degrees(P["inclination_rad"]), P["holdup"]
        a_incl = min(incl, nm.anchor_inclination_deg)
        cands = [("guess", incl, hold), ("guess", a_incl, 10.0),
                 ("guess", a_incl, nm.anchor_holdup),
                 ("shoot", incl, nm.anchor_holdup), ("shoot", incl, 6.0)]
        if hold <= 12.0:
            cands.append(("shoot", incl, hold))
        seen = []
        for c in cands:
            if c not in seen:
                seen.append(c)
        return seen

    def anchor(self, theta, inclination_deg, holdup, how: str = "guess"):
        """A solution at (inclination, hold-up) with the case's material, from the dense-core
        guess (``how="guess"``) or by shooting (``"shoot"``), solved by collocation."""
        th = mdl.with_parameters(theta, inclination_rad=math.radians(inclination_deg), holdup=holdup)
        if how == "guess":
            build = lambda tn: gs.dense_core_guess(th, self.options, tn)        # noqa: E731
        else:
            build = lambda tn: gs.shooting_guess(th, self.options, tn, n_steps=int(200 * holdup) + 400,  # noqa: E731
                                                 deadline=self._deadline)
        fun, H, st = self.solve_from_profile(th, build, method="newton" if how == "guess" else "auto")
        if fun is None or not st["success"]:
            return None
        return th, fun, H, st

    def solve_from_profile(self, theta, build, method: str = "auto"):
        """Solve on the initial graded mesh from a physical profile: ``build(t_nodes)`` returns
        (node values nx x len(t_nodes), H) or None (e.g. :func:`guess.dense_core_guess`,
        :func:`guess.shot_profile`).  Returns (fun, H, stats), or (None, None, None) if the
        profile could not be built."""
        nm = self.numerics
        mesh = graded_mesh(nm.intervals, nm.grading)
        col = self.collocation(nm.intervals)
        g = build(mesh_nodes(mesh, col.tau))
        if g is None:
            return None, None, None
        X, H0 = g
        X = inc.to_solver(X, self.options, nm.transformed)
        start = MeshFunction(mesh, col.tau, X[:, :-1], X[:, -1])
        return self.solve_on_mesh(theta, mesh, start, H0, method=method)

    def solve(self, theta, warm: "Solution | None" = None, cold_fallback: bool = True) -> "Solution":
        """Solve one case; ``warm`` is a neighbouring solution to start from (continuation).

        If continuation from ``warm`` fails, a cold start is tried when ``cold_fallback``.
        The wall-clock limit ``numerics.time_limit_s`` holds for this call only.
        """
        if self.exact:
            return self._solve_exact(theta, warm, cold_fallback)
        try:
            return self._solve(theta, warm, cold_fallback)
        finally:
            self._deadline = None        # other entry points (solve_on_mesh, ...) have no limit

    def _solve(self, theta, warm, cold_fallback):
        t_start = time.perf_counter()
        self._deadline = t_start + self.numerics.time_limit_s
        theta = np.asarray(theta, float)
        cont_path = []
        if warm is not None:
            fun, H, cst, cont_path = self.continuation(warm.theta, warm, theta)
            if fun is None and cst["status"].startswith("time limit"):
                return Solution.failure(theta, self, Status.TIME_LIMIT, self._time_limit_message(
                    f"continuation from the converged neighbour reached path parameter "
                    f"{cst.get('reached', 0.0):.3f} of 1"), time.perf_counter() - t_start)
            if fun is None:
                if not cold_fallback:
                    P = mdl.unpack_parameters(warm.theta)
                    reached = cst.get("reached", 0.0)
                    why = ("the step became too small: the branch of solutions probably ends (a fold) "
                           "between the two cases, so no steady solution is connected to it here"
                           if cst["status"] == "step too small" else f"{cst['status']}")
                    return Solution.failure(
                        theta, self, Status.CONTINUATION_FAILED,
                        f"continuation from the converged neighbour ({math.degrees(P['inclination_rad']):g} deg, "
                        f"hold-up {P['holdup']:g}) reached path parameter {reached:.3f} of 1 in "
                        f"{len(cont_path)} steps and stopped: {why}. Try a cold start (run the case alone) "
                        "or cases nearer the neighbour.",
                        time.perf_counter() - t_start)
                warm = None       # fall back to a cold start
        if warm is None:
            tried = []
            fun = None
            candidates = self.anchor_candidates(theta)
            hopeless = self._beyond_dense_core(theta)
            if hopeless is not None:
                # eq. (26) rules out a dense core: the dense-flow starts (and their continuation
                # from the anchor) cannot reach the case, and only a dilute flow could exist; look
                # for one by shooting, within a short budget, and say what was expected
                candidates = [c for c in candidates if c[0] == "shoot"]
                self._deadline = min(self._deadline, t_start + HOPELESS_COLD_START_S)
            elif (holdup := float(theta[mdl.P.holdup])) < MONOLAYER_HOLDUP:
                hopeless = {"text": thin_flow_text(holdup), "thin": True}
                self._deadline = min(self._deadline, t_start + HOPELESS_COLD_START_S)
            for how, incl, hold in candidates:
                if time.perf_counter() > self._deadline:
                    if hopeless is not None:
                        return self._hopeless_failure(theta, tried, hopeless, t_start)
                    return Solution.failure(theta, self, Status.TIME_LIMIT, self._time_limit_message(
                        "cold start: " + "; ".join(tried)), time.perf_counter() - t_start)
                what = "dense-core guess" if how == "guess" else "shooting"
                try:
                    a = self.anchor(theta, incl, hold, how)
                except gs.ShootingTimeout:
                    tried.append(f"{what} at ({incl:g} deg, hold-up {hold:g}): stopped by the time limit")
                    if hopeless is not None:
                        return self._hopeless_failure(theta, tried, hopeless, t_start)
                    return Solution.failure(theta, self, Status.TIME_LIMIT, self._time_limit_message(
                        "cold start: " + "; ".join(tried)), time.perf_counter() - t_start)
                if a is None:
                    tried.append(f"{what} at ({incl:g} deg, hold-up {hold:g}): "
                                 + ("Newton did not converge" if how == "guess" else "no shooting root"))
                    continue
                th_a, fun_a, H_a, st_a = a
                if np.allclose(th_a, theta):
                    fun, H, cst, cont_path = fun_a, H_a, {"status": "ok", "last": st_a}, []
                    break
                anchor_sol = Solution.from_mesh(th_a, fun_a, H_a, self, {"status": "anchor"})
                legs = [theta]
                ih, ii = mdl.P.holdup, mdl.P.inclination_rad
                if how == "guess" and th_a[ih] != theta[ih] and th_a[ii] != theta[ii]:
                    mid = mdl.with_parameters(theta, holdup=th_a[ih])    # first in inclination, then in hold-up
                    legs = [mid, theta]
                cont_path = []
                th_from, sol_from = th_a, anchor_sol
                for leg in legs:
                    fun, H, cst, p = self.continuation(th_from, sol_from, leg)
                    cont_path += p
                    if fun is None:
                        break
                    th_from = leg
                    sol_from = Solution.from_mesh(leg, fun, H, self, {"status": "waypoint"})
                if fun is not None:
                    break
                tried.append(f"{what} at ({incl:g} deg, hold-up {hold:g}), then continuation: stopped at "
                             f"path parameter {cst.get('reached', 0.0):.3f} ({cst['status']})")
            if fun is None and hopeless is not None:
                return self._hopeless_failure(theta, tried, hopeless, t_start)
            if fun is None and time.perf_counter() > self._deadline:
                # the last start was cut short by the limit: not evidence that none exists
                return Solution.failure(theta, self, Status.TIME_LIMIT, self._time_limit_message(
                    "cold start: " + "; ".join(tried)), time.perf_counter() - t_start)
            if fun is None:
                return Solution.failure(theta, self, Status.NO_START,
                                        "no starting solution: " + "; ".join(tried) + ". The case may have "
                                        "no steady solution connected to these thin flows (the volume "
                                        "fraction reaching 0.60, or a fold in the hold-up); try a warm start "
                                        "from a converged neighbour.", time.perf_counter() - t_start)
        fun, H, st = self._attempt(theta, fun, H, mesh=fun.mesh, solved=cst.get("last"))
        st["continuation_steps"] = len(cont_path)
        st["continuation_path"] = cont_path
        sol = Solution.from_mesh(theta, fun, H, self, st)
        sol.finalize()
        sol = self._refine_unverified(theta, sol, st)
        if not sol.converged and (st.get("time_limit") or time.perf_counter() > self._deadline):
            sol.outcome = Status.TIME_LIMIT
            sol.message = self._time_limit_message(f"the solve stopped on {sol.fun.N} intervals; "
                                                   + sol.message)
        sol.wall_time_s = time.perf_counter() - t_start      # verification included
        return sol

    # -- exact interfaces ------------------------------------------------------------------
    def branch_solver(self, b: int) -> "InclineSolver":
        """The (cached) solver of branch ``b`` everywhere: the checks of a segment on that branch."""
        if b not in self._branches:
            from .exact import branch_options
            self._branches[b] = InclineSolver(branch_options(self.options, b), self.numerics, exact=False)
        return self._branches[b]

    def _solve_exact(self, theta, warm, cold_fallback) -> "Solution":
        t_start = time.perf_counter()
        theta = np.asarray(theta, float)
        comp = self.companion.solve(theta, getattr(warm, "companion", None) or warm, cold_fallback)
        if not comp.converged:
            comp.message = (f"no smoothed start (the switch blended over numerics.homotopy_width = "
                            f"{self.numerics.homotopy_width:g}, the start of the exact interfaces): {comp.message}")
            if warm is None and cold_fallback:
                via = self._by_path(theta, comp, t_start)
                if via is not None:
                    return via
            return comp
        self._deadline = time.perf_counter() + self.numerics.time_limit_s
        try:
            sol = self.sharpen(theta, comp)
        finally:
            self._deadline = None
        if sol.converged and (self.numerics.solutions == "all" or self.numerics.select_by != "default") \
                and not getattr(self, "_anchor_solve", False):
            sol = self._select(sol)
        sol.wall_time_s = time.perf_counter() - t_start
        return sol

    def _by_path(self, theta, failed: "Solution", t_start: float) -> "Solution | None":
        """After a failed cold start: the case reached from the anchor (the paper's material at
        22 deg, :mod:`kinetic_bvp.scenes.incline.paths`) by a path of one-parameter legs, or the
        statement that the branch followed ends at a located fold before it (outcome
        ``beyond_fold``), within what is left of numerics.time_limit_s; None if the anchor is the
        case itself, the hold-up is below one monolayer (no dense flow to follow there), no time is
        left, or the path fails without a located end (the cold start's own failure then stands,
        with the path's reason added)."""
        from . import paths
        a_theta = inc.theta_vector(**paths.ANCHOR)
        a_theta[mdl.P.top_pressure:] = theta[mdl.P.top_pressure:]
        deadline = t_start + self.numerics.time_limit_s      # the case's budget: what the cold start left
        if np.allclose(a_theta, theta) or float(theta[mdl.P.holdup]) < MONOLAYER_HOLDUP \
                or time.perf_counter() >= deadline:
            return None                         # the anchor itself, thinner than one monolayer, or no time left
        self._anchor_solve = True              # the anchor alone: no search for its other solutions
        try:
            anchor = self.solve(a_theta)
        finally:
            self._anchor_solve = False
        if not anchor.converged:
            return None
        if time.perf_counter() >= deadline:
            return None
        self._deadline = deadline              # kept inside the legs' walks too
        try:
            r = paths.reach(self, anchor, theta, deadline=deadline)
        finally:
            self._deadline = None
        legs = "; ".join(f"{mdl.PARAMETER_NAMES[q]} {a:.5g} -> {b:.5g} ({st})" for q, a, b, st, _, _ in r.legs)
        if r.solution is not None:
            r.solution.message = (f"{r.solution.message} Reached from the anchor ({paths.case_text(a_theta)}) by "
                                  f"continuation: {legs} (the cold start had failed: {failed.message})")
            r.solution.wall_time_s = time.perf_counter() - t_start
            return r.solution
        if r.beyond_fold:
            return Solution.failure(theta, self, Status.BEYOND_FOLD,
                                    f"no steady solution on the branch followed from the anchor "
                                    f"({paths.case_text(a_theta)}): {r.reason}; the case lies beyond it. "
                                    f"Path: {legs}. Other branches (dilute flows, found only by shooting) are "
                                    f"not connected to it; the cold start's own search: {failed.message}",
                                    time.perf_counter() - t_start)
        if r.timed_out:
            return Solution.failure(theta, self, Status.TIME_LIMIT, self._time_limit_message(
                f"the cold start failed ({failed.message}) and the path from the anchor "
                f"({paths.case_text(a_theta)}) was cut short: {r.reason}. Path: {legs}"),
                time.perf_counter() - t_start)
        failed.message += f" A path from the anchor failed too: {r.reason}."
        return None

    def _select(self, sol: "Solution") -> "Solution":
        """numerics.solutions 'all' / select_by: every solution found round the ends of the default
        solution's branch (:func:`kinetic_bvp.scenes.incline.paths.solutions_across_folds`), the one
        returned chosen by numerics.select_by; the list goes into stats['solutions']."""
        from . import paths
        found = paths.solutions_across_folds(self, sol)
        nm = self.numerics

        def metric(s):
            return {"U": s.U, "H": s.H, "nu_base": float(s.profiles["nu"][0])}.get(nm.select_by, math.nan)
        pick = 0
        if nm.select_by != "default":
            pick = int(np.argmin([abs(metric(s) - nm.select_value) for s, _ in found]))
        rows = [{"H_over_d": s.H, "U_over_sqrt_gd": s.U, "nu_base": float(s.profiles["nu"][0]),
                 "segments": s.stats.get("segments_text", ""), "found": how, "returned": i == pick}
                for i, (s, how) in enumerate(found)]
        rule = ("the default solve's (the branch followed from the anchor)" if nm.select_by == "default"
                else f"the one with {nm.select_by} nearest {nm.select_value:g}")
        out = found[pick][0]
        out.stats["solutions"] = {"found": len(found), "rule": rule, "list": rows,
                                  "searched": "round the ends of the branch within 2 deg in the inclination"}
        out.message = (f"{out.message} {len(found)} steady solution(s) found; returned: {rule}.").strip()
        return out

    def sharpen(self, theta, comp: "Solution", max_passes: int = 3) -> "Solution":
        """The exact-interface solution from the converged smoothed solution ``comp``
        (:func:`kinetic_bvp.scenes.incline.exact.sharpen`)."""
        from . import exact
        return exact.sharpen(self, theta, comp, max_passes)

    def continue_exact(self, sol: "Solution", theta_to, max_steps: int = 200, min_step: float = 1.0 / 4096,
                       verify: bool = True, retry_remedies: bool = False, path_factor: float | None = None):
        """Follow an exact-interface solution to theta_to in the exact model itself
        (:func:`kinetic_bvp.scenes.incline.exact.continue_exact`): (Solution or None, PathResult)."""
        from . import exact
        return exact.continue_exact(self, sol, theta_to, max_steps, min_step, verify, retry_remedies, path_factor)

    def _beyond_dense_core(self, theta) -> dict | None:
        """The a-priori expectation (:func:`kinetic_bvp.scenes.incline.diagnosis.expectation`) if it rules out a
        dense core at this case (eq. 26 with S/p = tan theta gives nu below the switch), else None."""
        from . import diagnosis
        try:
            ex = diagnosis.expectation(theta, self.options)
        except Exception:  # noqa: BLE001 - an expectation that cannot be formed rules nothing out
            return None
        return None if ex["dense_core_possible"] else ex

    def _hopeless_failure(self, theta, tried, ex, t_start) -> "Solution":
        """Failure of a cold start where eq. (26) rules out a dense core: a statement about the
        model (outcome ``no_start``), given within :data:`HOPELESS_COLD_START_S`."""
        shots = "; ".join(tried) or "no start was tried"
        if ex.get("thin"):
            return Solution.failure(
                theta, self, Status.NO_START,
                f"no steady solution found: {ex['text']}. Within the budget of {HOPELESS_COLD_START_S:g} s for such "
                f"cases no start converged: {shots}.", time.perf_counter() - t_start)
        homog = ex.get("homogeneous_max_inclination_deg")
        extra = ""
        if homog is not None and math.isfinite(homog):
            P = mdl.unpack_parameters(theta)
            if math.degrees(float(P["inclination_rad"])) > homog:
                extra = (f" Beyond {homog:.1f} deg not even a dilute flow can balance its energy locally: at every "
                         "volume fraction a homogeneous shear at S/p = tan(theta) produces more fluctuation energy "
                         "than collisions dissipate.")
        return Solution.failure(
            theta, self, Status.NO_START,
            f"no steady solution found: {ex['text']}.{extra} The dense-flow starts were therefore not tried, "
            f"and shooting for a dilute flow (budget {HOPELESS_COLD_START_S:g} s) found none: {shots}.",
            time.perf_counter() - t_start)

    #: checks that a finer mesh can fix (the others are the algebraic residuals of the solve)
    DISCRETISATION_CHECKS = ("defect", "reintegration", "pressure_balance", "shear_balance", "holdup_balance")

    def _refine_unverified(self, theta, sol: "Solution", st: dict, max_halvings: int = 2) -> "Solution":
        """A solution that solved but failed a discretisation check of :meth:`Solution.finalize`
        (the defect, the RK4 re-integration or a global balance: the mesh under-resolves a
        layer that the defect estimate missed) is re-solved on the mesh with every interval
        halved, up to ``max_halvings`` times while time and ``max_intervals`` allow.  The
        first verified solution is returned, else the last one, still ``not_verified``, with
        the halvings tried added to its message."""
        if sol.outcome != Status.NOT_VERIFIED or not st.get("success"):
            return sol
        failed = set(getattr(sol, "failed_checks", ()))
        if not failed or not failed <= set(self.DISCRETISATION_CHECKS):
            return sol
        tried = []
        for _ in range(max_halvings):
            # with exact interfaces the stacked problem's mesh is halved (every segment's)
            sk = sol.stats.get("stacked") if getattr(sol, "segments", None) is not None else None
            fun = sol.fun if sk is None else sk.fun
            if 2 * fun.N > self.numerics.max_intervals:
                tried.append(f"not past numerics.max_intervals = {self.numerics.max_intervals}")
                break
            if self._deadline is not None and time.perf_counter() > self._deadline:
                tried.append("skipped: time limit reached")
                break
            if sk is None:
                f2, H2, st2 = self.solve_on_mesh(theta, halved(fun.mesh), fun, sol.H, method="newton")
                p2 = [H2]
            else:
                f2, p2, st2 = self.interfaces.workspace(sk.labels, sk.pinned).solve_on_mesh(
                    theta, halved(fun.mesh), fun, sk.p, method="newton")
            tried.append(f"{2 * fun.N} intervals: {st2['status']}")
            if not st2["success"]:
                break
            keep = {k: st[k] for k in ("topology_passes", "pinned") if k in st}
            st2 = dict(st2, iterations_total=st.get("iterations_total", 0) + st2["iterations"],
                       history=list(st.get("history", [])) + [(2 * fun.N, st2["method"], st2["status"],
                                                                 st2["iterations"])],
                       continuation_steps=st.get("continuation_steps", 0),
                       continuation_path=st.get("continuation_path", []), **keep)
            if sk is None:
                new = Solution.from_mesh(theta, f2, float(p2[0]), self, st2)
            else:
                from .exact import stacked_solution
                new = stacked_solution(self, theta, sk.labels, f2, p2, sk.pinned, st2)
                new.companion = sol.companion
            new.finalize()
            sol, st = new, st2
            if new.converged:
                return new
        if tried and not sol.converged:
            sol.message += f" (re-solved with every interval halved: {'; '.join(tried)})"
        return sol

    def _time_limit_message(self, where: str) -> str:
        return (f"time limit of {self.numerics.time_limit_s:g} s (numerics.time_limit_s) reached: {where}. "
                "Try a warm start from a converged neighbour, or raise numerics.time_limit_s.")
