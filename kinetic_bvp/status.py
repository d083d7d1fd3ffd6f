"""The one vocabulary of outcomes: every scene and study reports one of these (``summary.json``'s
``outcome``, the tables' ``outcome`` column).

:class:`Status` is a ``str`` enum, so a member compares equal to its value (``Status.CONVERGED ==
"converged"``), is written to JSON as that value, and reads back from it (``Status("no_start")``).
"""
from __future__ import annotations

from enum import Enum


class Status(str, Enum):
    """Outcome of a case; :attr:`meaning` says what it states, :attr:`ok` whether it is a result."""

    # incline (kinetic_bvp.scenes.incline.solver, kinetic_bvp.scenes.incline.solution)
    NOT_RUN = "not_run"
    CONVERGED = "converged"
    SOLVER_FAILED = "solver_failed"
    NOT_VERIFIED = "not_verified"
    CONTINUATION_FAILED = "continuation_failed"
    BEYOND_FOLD = "beyond_fold"
    NO_START = "no_start"
    TIME_LIMIT = "time_limit"
    SOLVER_ERROR = "solver_error"
    # heap (kinetic_bvp.scenes.heap.theory)
    NO_FLOW = "no_flow"
    BEYOND_DENSE_LIMIT = "beyond_dense_limit"
    QUADRATURE_UNCONVERGED = "quadrature_unconverged"
    INVALID_INPUT = "invalid_input"
    # studies: a fit's optimum (kinetic_bvp.studies.fit), a sweep's or envelope's worker (sweep, envelope)
    AT_BOUND = "at_bound"
    NOT_STATIONARY = "not_stationary"
    FIT_FAILED = "fit_failed"
    DEPTH_NOT_MATCHED = "depth_not_matched"
    ERROR = "error"
    HARD_TIMEOUT = "hard_timeout"

    def __str__(self) -> str:
        return self.value

    def __format__(self, spec) -> str:
        return format(self.value, spec)

    @property
    def ok(self) -> bool:
        """A result the user can use: converged (a fit's optimum on a bound too)."""
        return self in (Status.CONVERGED, Status.AT_BOUND)

    @property
    def meaning(self) -> str:
        return MEANINGS[self]


MEANINGS = {
    Status.NOT_RUN: "not solved yet",
    Status.CONVERGED: "solved and verified (residuals, balances, re-integration)",
    Status.SOLVER_FAILED: "the collocation system was not solved (Newton, then IPOPT); the message names the largest residual",
    Status.NOT_VERIFIED: "solved, but a verification check failed; the message names it",
    Status.CONTINUATION_FAILED: "continuation from the neighbour stopped (often a fold between the two cases)",
    Status.BEYOND_FOLD: "no steady solution on the branch followed from the anchor: it ends at a located fold "
                        "before the case (the message gives the fold's coordinates)",
    Status.NO_START: "no starting solution could be built or continued to the case",
    Status.TIME_LIMIT: "numerics.time_limit_s was reached; the message says where",
    Status.SOLVER_ERROR: "an exception inside one case, reported without stopping the others",
    Status.NO_FLOW: "heap: the inclination is below the one at which the flow starts",
    Status.BEYOND_DENSE_LIMIT: "heap: the dense theory does not hold (a dilute layer would sit on top)",
    Status.QUADRATURE_UNCONVERGED: "heap: the depth integral did not converge",
    Status.INVALID_INPUT: "an input outside its allowed range",
    Status.AT_BOUND: "fit: the optimum lies on a parameter bound",
    Status.NOT_STATIONARY: "fit: the last step was not small against the parameter uncertainty",
    Status.FIT_FAILED: "fit: IPOPT did not solve the fit's NLP",
    Status.DEPTH_NOT_MATCHED: "fit: no hold-up gives a point's measured depth",
    Status.ERROR: "sweep: the worker raised",
    Status.HARD_TIMEOUT: "envelope: the worker process was stopped at the hard limit",
}
