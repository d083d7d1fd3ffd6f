"""Diagnosis of an incline solution: what it is physically, and why a case failed.

:func:`expectation` says before any solve what the dense-core rheology allows (eq. 26 at
S/p = tan theta: is a dense core possible, how steep can it be); :func:`classify` turns a
:class:`~kinetic_bvp.scenes.incline.solution.Solution`, converged or not, into a
:class:`Diagnosis`: a label, the flags that apply, a one-sentence reason and the profile metrics
behind it.  Converged solutions are labelled (first that applies) ``chain_reaches_depth`` (L/d >=
H/d somewhere: force chains span the flow, outside the theory), ``near_jamming`` (max nu within
``near_jamming_tol`` of nu_singular), ``dilute`` (less than half of the depth above the switch),
``collisional_base`` (a dense core above a base layer below the switch) or ``dense``.  Failures
are labelled by outcome (``fold`` for a continuation that stopped because its step became too
small, ``no_start``, ``time_limit``, ``hard_timeout``, ``solver_failed``, ``not_verified``,
``solver_error``, ``continuation_failed``), and the reason uses the converged neighbour the case
was continued from, when given, to say which physical edge was being approached.  The scene's
own: the solver asks :func:`expectation` before a cold start, the runner writes both into
summary.json, the envelope's maps and stress runs label their points with them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ...physics import constitutive as ct
from ...physics import model as mdl
from ...physics import rheology as rh
from ...status import Status

#: Map labels of converged solutions, in the order of precedence used by :func:`classify`.
CONVERGED_LABELS = ("chain_reaches_depth", "near_jamming", "dilute", "collisional_base", "dense")
#: Map labels of failures.
FAILURE_LABELS = ("fold", "beyond_fold", "continuation_failed", "no_start", "time_limit", "hard_timeout", "solver_failed",
                  "not_verified", "solver_error", "invalid", "not_run")


# ---------------------------------------------------------------------------
# What the dense-core rheology expects, before any solve
# ---------------------------------------------------------------------------
def dense_core_max_inclination_deg(restitution, chain_constant, options: mdl.ModelOptions | None = None) -> float:
    """Steepest inclination (deg) whose slope a dense core can balance.

    In a dense core the energy balance is local and S/p = tan(theta) (eqs 21, 29, 31), so
    its volume fraction is fixed by the slope through the dense-core rheology: S/p falls
    with G (eq. 25), i.e. the denser the core, the smaller the stress ratio it carries.
    The core is dense (nu >= the switch, 0.49) only while tan(theta) <= S/p of eq. (25) at
    G(nu_switch) (eq. 26 then gives nu = nu_switch).  For the paper's material (e = 0.60,
    c = 0.50) this is 31.8 deg; for e = 0.95, c = 1 it is 14.9 deg.  A necessary condition
    only: the dense branch of the BVP ends earlier (at ~28.1 deg for the paper's material)
    because its base loosens (docs/envelope.md).
    """
    opts = options or mdl.ModelOptions()
    G = ct.radial_G_torquato(opts.nu_switch, opts.nu_singular, opts.torquato_coefficient)
    return math.degrees(math.atan(float(rh.stress_ratio_core(restitution, chain_constant, G))))


def homogeneous_max_inclination_deg(restitution, chain_constant, options: mdl.ModelOptions | None = None,
                                    n: int = 400) -> float:
    """Steepest inclination (deg) at which a homogeneous steady shear can balance its energy locally.

    For homogeneous shearing at volume fraction nu, production S u' equals dissipation Gamma
    (eq. 33 with Q' = 0) where S/p = (mu Gamma)^1/2 / p, with mu, Gamma, p of the model's
    blended constitutive relations (eqs 2-11, 15-17); T scales out.  The chain length of the
    dense branch depends on S/p itself (eq. 17), so the ratio is found by fixed-point
    iteration at each nu.  The maximum over nu in (0, nu_singular) bounds tan(theta): above
    it a steady flow would have to export fluctuation energy at every depth.  For the paper's
    material it is reached in the dilute limit, 34.8 deg, where the existence map sees the depth
    of the dilute flows diverge.  Not a proof of non-existence (the boundaries can take up
    energy), so it is reported as an expectation.
    """
    opts = options or mdl.ModelOptions()
    nu = np.linspace(1e-4, opts.nu_singular - 1e-3, n)
    one = np.ones_like(nu)
    ratio = 0.5 * one
    for _ in range(60):
        m = mdl.material_functions(nu, one, ratio * mdl.material_functions(nu, one, one, restitution,
                                                                          chain_constant, opts).p,
                                   restitution, chain_constant, opts)
        new = np.sqrt(m.mu * m.gamma) / m.p
        if np.max(np.abs(new - ratio)) < 1e-10:
            ratio = new
            break
        ratio = 0.5 * (ratio + new)
    r = ratio[np.isfinite(ratio)]
    return math.degrees(math.atan(float(r.max()))) if r.size else math.nan


def expectation(theta, options: mdl.ModelOptions | None = None) -> dict:
    """The a-priori physical expectation for a case (no solve): the dense-core volume fraction
    of eq. (26) at S/p = tan(theta), the steepest slope a dense core can balance
    (:func:`dense_core_max_inclination_deg`), whether a dense core is possible, and a sentence
    saying so (used in failure reasons, on the command line and in the stress run)."""
    opts = options or mdl.ModelOptions()
    P = mdl.unpack_parameters(theta)
    th, e, c = float(P["inclination_rad"]), float(P["restitution"]), float(P["chain_constant"])
    nu_c = float(rh.solid_fraction_core(e, c, math.tan(th), nu_singular=opts.nu_singular,
                                        coefficient=opts.torquato_coefficient))
    th_max = dense_core_max_inclination_deg(e, c, opts)
    deg = math.degrees(th)
    possible = deg <= th_max
    if not possible:
        text = (f"no dense steady flow is expected here: at {deg:.4g} deg the dense-core rheology (eq. 26, "
                f"S/p = tan theta) gives nu = {nu_c:.3f}, below the {opts.nu_switch:g} switch, so no dense core "
                f"can balance the slope (for e = {e:g}, c = {c:g} only below {th_max:.1f} deg); a steady flow "
                "could only be dilute, or the flow accelerates")
    elif opts.nu_singular - nu_c < 1e-3:
        text = (f"a dense core is possible (eq. 26 gives nu = {nu_c:.5f}, within "
                f"{opts.nu_singular - nu_c:.1e} of the {opts.nu_singular:g} singularity: close to arrest, where "
                "the problem is stiff)")
    else:
        text = (f"a dense core is possible here (eq. 26 gives nu = {nu_c:.3f} at {deg:.4g} deg; dense cores "
                f"balance slopes up to {th_max:.1f} deg for e = {e:g}, c = {c:g}), so what is missing is a solution "
                "that meets the base and top conditions: the dense branch may have ended at a fold (its base "
                "loosening), or the solver did not reach it")
    out = {"nu_core": nu_c, "dense_core_max_inclination_deg": th_max, "dense_core_possible": possible,
           "text": text}
    if not possible:
        out["homogeneous_max_inclination_deg"] = homogeneous_max_inclination_deg(e, c, opts)
    return out


# ---------------------------------------------------------------------------
# Diagnosis of one solution
# ---------------------------------------------------------------------------
@dataclass
class Diagnosis:
    """Physical diagnosis of a solve: ``label`` (one of :data:`CONVERGED_LABELS` or
    :data:`FAILURE_LABELS`), every ``flag`` that applies, a ``reason`` and the ``metrics``."""

    outcome: str
    label: str
    reason: str
    flags: tuple = ()
    metrics: dict = field(default_factory=dict)

    @property
    def converged(self) -> bool:
        return self.label in CONVERGED_LABELS


def profile_metrics(sol) -> dict:
    """Scalar features of a solution's profiles (NaN for a failure)."""
    keys = ("H", "U", "holdup", "nu_max", "nu_min", "nu_base", "nu_top", "T_base", "T_top", "T_max",
            "y_T_max", "L_max", "slip", "dense_fraction", "expansion")
    out = {k: math.nan for k in keys}
    try:
        out["holdup"] = float(sol.holdup)
    except Exception:  # noqa: BLE001 - a failure without theta
        pass
    pr = getattr(sol, "profiles", None) or {}
    if sol.fun is None or not pr:
        return out
    nu, T, y, L = (np.asarray(pr[k], float) for k in ("nu", "T", "y_over_d", "L_over_d"))
    sw = sol.solver.options.nu_switch
    dy = np.diff(y)
    dense = (nu[1:] >= sw) & (nu[:-1] >= sw)
    out.update(H=float(sol.H), U=float(sol.U), nu_max=float(nu.max()), nu_min=float(nu.min()),
               nu_base=float(nu[0]), nu_top=float(nu[-1]), T_base=float(T[0]), T_top=float(T[-1]),
               T_max=float(T.max()), y_T_max=float(y[int(np.argmax(T))] / sol.H), L_max=float(L.max()),
               slip=float(pr["u"][0]),
               dense_fraction=float(np.sum(dy * dense) / max(y[-1] - y[0], 1e-300)),
               expansion=float(sol.H / sol.holdup))
    return out


def _finite_solution(sol) -> bool:
    pr = getattr(sol, "profiles", None) or {}
    vals = [sol.H, sol.U] + [np.asarray(v, float) for v in pr.values()]
    return bool(pr) and all(np.all(np.isfinite(v)) for v in vals)


def classify(sol, neighbour=None, near_jamming_tol: float = 1e-3) -> Diagnosis:
    """Physical diagnosis of a converged solution or of a failure (see the module docstring).

    ``neighbour``: the converged solution the case was continued from, if any; a failure's
    reason then says which edge that neighbour was approaching.
    """
    m = profile_metrics(sol)
    outcome = getattr(sol, "outcome", "not_run")
    opts = sol.solver.options if getattr(sol, "solver", None) is not None else mdl.ModelOptions()
    if sol.converged:
        if not _finite_solution(sol):
            m = {k: (v if k == "holdup" else math.nan) for k, v in m.items()}
            return Diagnosis("invalid", "invalid", "reported converged but has non-finite values "
                             "(a solver bug: a converged solution must be finite)", ("invalid",), m)
        flags = []
        if m["L_max"] >= m["H"]:
            flags.append("chain_reaches_depth")
        if m["nu_max"] >= opts.nu_singular - near_jamming_tol:
            flags.append("near_jamming")
        if m["dense_fraction"] < 0.5:
            flags.append("dilute")
        elif m["nu_base"] < opts.nu_switch:
            flags.append("collisional_base")
        label = next((lab for lab in CONVERGED_LABELS if lab in flags), "dense")
        reasons = {
            "chain_reaches_depth": f"the chain length reaches the flow depth (max L/d = {m['L_max']:.3g} >= "
                                   f"H/d = {m['H']:.3g}): force chains would span the flow and carry a "
                                   "rate-independent stress the theory leaves out",
            "near_jamming": f"the volume fraction is within {opts.nu_singular - m['nu_max']:.1e} of the "
                            f"{opts.nu_singular:g} singularity of G (max nu = {m['nu_max']:.5f}): the flow is "
                            "close to arrest",
            "dilute": f"mostly collisional: nu is above the {opts.nu_switch:g} switch over "
                      f"{100 * m['dense_fraction']:.0f}% of the depth (max nu = {m['nu_max']:.3f}); the flow has "
                      f"expanded to H/d = {m['H']:.3g} for a hold-up of {m['holdup']:g}",
            "collisional_base": f"a dense core (max nu = {m['nu_max']:.3f}) above a collisional base layer "
                                f"(nu(0) = {m['nu_base']:.3f} < {opts.nu_switch:g}, T(0) = {m['T_base']:.3g})",
            "dense": f"dense core (max nu = {m['nu_max']:.4f}, nu(0) = {m['nu_base']:.3f})",
        }
        return Diagnosis(outcome, label, reasons[label], tuple(flags) or ("dense",), m)

    # a failure shows no numbers of its unconverged iterate (only the hold-up asked for)
    m = {k: (v if k == "holdup" else math.nan) for k, v in m.items()}
    msg = getattr(sol, "message", "") or ""
    low = msg.lower()
    if outcome == Status.CONTINUATION_FAILED:
        label = "fold" if ("step" in low and "small" in low) or "fold" in low else Status.CONTINUATION_FAILED
    elif outcome in FAILURE_LABELS:
        label = outcome
    else:
        label = outcome or "not_run"
    reason = _failure_reason(label, msg, sol, neighbour, opts, near_jamming_tol)
    try:
        ex = expectation(sol.theta, opts)
        reason = reason.rstrip(".") + ". Expected: " + ex["text"] + "."
        m["nu_core"], m["dense_core_possible"] = ex["nu_core"], ex["dense_core_possible"]
    except Exception:  # noqa: BLE001 - a failure without parameters
        pass
    f = fold_estimate(sol, neighbour) if label == "fold" else None
    m["fold_inclination_deg"], m["fold_holdup"] = (f[0], f[1]) if f else (math.nan, math.nan)
    return Diagnosis(outcome, label, reason, (label,), m)


def _direction(sol, neighbour):
    """(change of inclination in deg, change of ln hold-up) from the neighbour to the case."""
    try:
        a, b = mdl.unpack_parameters(neighbour.theta), mdl.unpack_parameters(sol.theta)
        return (math.degrees(float(b["inclination_rad"]) - float(a["inclination_rad"])),
                math.log(float(b["holdup"]) / float(a["holdup"])))
    except Exception:  # noqa: BLE001
        return 0.0, 0.0


def _edge_from(sol, neighbour, opts, tol) -> str:
    """Which edge the converged neighbour was approaching on the way to ``sol`` ('' if none stands out)."""
    nm = profile_metrics(neighbour)
    if not np.isfinite(nm["nu_max"]):
        return ""
    dth, dlh = _direction(sol, neighbour)
    looser = dth > 0 or (dth == 0 and dlh < 0)          # steeper or thinner: the flow loosens
    if nm["L_max"] >= 0.8 * nm["H"] and not looser:
        return (f"the neighbour's chain length is close to its depth (L/d = {nm['L_max']:.3g}, "
                f"H/d = {nm['H']:.3g}): force chains approach the flow depth")
    if nm["nu_max"] >= opts.nu_singular - 10 * tol and not looser:
        return (f"the neighbour's volume fraction is {opts.nu_singular - nm['nu_max']:.1e} below the "
                f"{opts.nu_singular:g} singularity: the flow approaches arrest")
    if nm["dense_fraction"] < 0.5:
        if looser and nm["expansion"] > 5:
            return (f"the neighbour is a dilute flow (max nu = {nm['nu_max']:.3f}, H/d = {nm['H']:.3g} for a "
                    f"hold-up of {nm['holdup']:g}, T(0) = {nm['T_base']:.3g}) that expands and speeds up with "
                    "the slope: the flow accelerates without a steady state, or this branch folds back")
        return (f"the neighbour is a dilute flow (max nu = {nm['nu_max']:.3f}, H/d = {nm['H']:.3g}): this "
                "dilute branch folds back here (it meets another branch)")
    if looser:
        chain = " and the chain-length enhancement of the dissipation is nearly lost (L -> d)" \
            if nm["L_max"] < 1.1 else ""
        base = f", its base at the {opts.nu_switch:g} switch" if nm["nu_base"] < opts.nu_switch + 0.02 else ""
        return (f"the dense flow loosens toward the fold (at the neighbour nu(0) = {nm['nu_base']:.3f}{base}, "
                f"max L/d = {nm['L_max']:.3g}, T(0) = {nm['T_base']:.3g}){chain}; the dense branch ends there "
                "by meeting a looser branch (saddle-node); past it only dilute, fast flows can be steady, "
                "if any")
    return ""


def _reached(msg: str):
    import re
    m = re.search(r"path parameter ([0-9.]+)", msg or "")
    return float(m.group(1)) if m else None


def fold_estimate(sol, neighbour):
    """Where a continuation from ``neighbour`` to ``sol`` stopped: (inclination deg, hold-up, path
    parameter, neighbour's inclination, neighbour's hold-up), from the path parameter reached that
    the solver's message reports (inclination linear, hold-up geometric along the path), or None."""
    s = _reached(getattr(sol, "message", ""))
    if s is None or neighbour is None or getattr(neighbour, "theta", None) is None:
        return None
    from .solver import path_point
    a = mdl.unpack_parameters(neighbour.theta)
    at = mdl.unpack_parameters(path_point(neighbour.theta, sol.theta, s))
    return (math.degrees(float(at["inclination_rad"])), float(at["holdup"]), s,
            math.degrees(float(a["inclination_rad"])), float(a["holdup"]))


def _failure_reason(label, msg, sol, neighbour, opts, tol) -> str:
    low = msg.lower()
    # the neighbour says which edge was approached only if the failure is on the path from it
    on_path = label == "fold" or (label == "time_limit" and "from the converged neighbour" in low)
    edge = _edge_from(sol, neighbour, opts, tol) if on_path and neighbour is not None and neighbour.converged \
        else ""
    if label == "fold":
        where = ""
        f = fold_estimate(sol, neighbour)
        if f is not None:
            where = (f" at about {f[0]:.4g} deg, hold-up {f[1]:.4g} (path parameter {f[2]:.3f} from the "
                     f"neighbour at {f[3]:g} deg, hold-up {f[4]:g})")
        base = "the branch of steady solutions followed from the converged neighbour ends (a fold)" + where
        return base + (f"; {edge}" if edge else "") + "."
    if label == "beyond_fold":             # the located end, without the path's legs
        return msg.split(" Path:")[0].rstrip(". ") + "."
    if label == "no_start":
        parts = []
        if "step too small" in low:
            parts.append("continuation from the dense 22-deg flow stopped at a fold")
        if "no shooting root" in low:
            parts.append("shooting from the free surface found no solution of a thin flow")
        if "newton did not converge" in low:
            parts.append("the dense-core guess did not converge")
        what = "; ".join(parts) or "no start could be built"
        return f"no steady solution connected to the dense flows was found ({what})."
    if label == "time_limit":
        return ("the per-case time limit was reached before a verified solution"
                + (f"; {edge}" if edge else ""))
    if label == "hard_timeout":
        return msg or "the worker exceeded the hard time limit and was killed"
    if label in ("solver_failed", "not_verified", "solver_error", "continuation_failed"):
        return f"numerical: {msg[:300]}" if msg else f"numerical: {label}"
    return msg or label


# ---------------------------------------------------------------------------
# Other branches by shooting from the free surface
