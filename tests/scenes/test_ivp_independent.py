"""Independent numbers for the whole BVP (issue 17, items 2 and 7).

The collocation solution is checked against solutions of the same equations obtained
without the collocation code and without the package's formulas:

* the right-hand side is ``tests/_independent.py``: the paper's relations (2)-(16), (20),
  (29)-(35) typed again in sympy, eq. (32) derived there from (31) with p = Phi(nu) T,
  lambdified; the package's documented default choices (tanh blend of the branches,
  softplus chain length, "leading" dense eta and base coefficients) re-implemented from
  their description.  It does not import :mod:`kinetic_bvp`.
* the integrator is scipy's ``solve_ivp`` (DOP853, rtol 1e-12, atol 1e-14; the system is
  not stiff at these depths: Radau at rtol 1e-10 gives the same H and U to 1.3e-11, at
  5-8x the cost).  The independent variable is the partial
  hold-up V (eq. 35: dV/dy = nu), so that the top is at the fixed V = hold-up and H = y(V)
  is a state, as is int u dy (for U = (1/H) int u dy).
* the boundary conditions: (36)-(38) at the base from ``_independent``, (39)-(41) at the top.
  S is fixed exactly by (29), (35), (39), (40): S(V) = 0.037 tan(theta) + (hold-up - V) sin(theta).

The dense core is a saddle of the ODE: errors in the base state grow like exp(lambda y)
upward (the existing ``test_incline`` says the same).  Measured here: integrating from the
solved base state as it stands reproduces H to 1e-10, 3e-8, 5e-8 at (22 deg, 4), (22, 10),
(25, 4), but 9e-7 at (25, 10), 3e-5 at (28, 6) and 6e-3 at (28, 10).  So the plain IVP is
checked on the first three cases, and all six are solved by multiple shooting with
solve_ivp on 8 segments of V, Newton on the segment start values (forward-difference
Jacobian), started from the collocation values.  The start only selects the branch (at
28 deg there are two solutions); the converged numbers are those of the independent
equations.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import _independent as ind
from kinetic_bvp.scenes.incline import problem as inc
from kinetic_bvp import solve_case
from kinetic_bvp.scenes.incline.solver import InclineSolver

E, C, PSI = 0.6, 0.5, math.pi / 3          # configs/fig1_*.yaml
P_TOP = 0.037                              # eq. (39)
NU_SING = 0.6
RTOL_IVP, ATOL_IVP = 1e-12, 1e-14
CONFIGS = Path(__file__).resolve().parents[2] / "configs"

CASES = [(22, 4), (22, 10), (25, 4), (25, 10), (28, 6), (28, 10)]
PLAIN_IVP_CASES = [(22, 4), (22, 10), (25, 4)]

# Tolerance of H and U: 1e-6 relative (the requirement), chosen from a measured
# study (this machine, the six CASES):
# * the shooting's own error: H and U change by at most 1.4e-10 between rtol 1e-10 and
#   1e-12 (DOP853), by 1.3e-11 between DOP853 (1e-12) and Radau (1e-10), and by < 2e-13
#   between 4 and 8 segments at rtol 1e-12;
# * shooting vs collocation: at most 1.9e-9 in H and 1.9e-8 in U (28 deg, hold-up 10).
#   That difference *is* the collocation's discretisation error: re-solving the collocation
#   on the mesh halved moves H and U by 1.37e-9 and 1.85e-8 there (by 1.44e-10, 3.43e-9 at
#   22 deg, 10, where shooting differs by 1.47e-10, 3.49e-9): shooting agrees with the
#   refined collocation to ~1e-10.
# 1e-6 is 50x the largest difference and above the collocation error the package accepts
# (numerics.defect_tol = 1e-3: within 2e-7 of converged, docs/benchmarks.md), while planted
# errors in the model move H or U by 1e-5 to 2e-1 (see the report of issue 17).
RTOL_HU = 1e-6


def nu_of(chi):
    return NU_SING * -math.expm1(-chi)


def chi_of(nu):
    return -math.log1p(-nu / NU_SING)


class Diverged(RuntimeError):
    pass


def _leave_range(V, x, *args):
    return min(NU_SING * (1 - 1e-9) - x[2], x[2], x[4])


_leave_range.terminal = True


def integrate(model, x0, Va, Vb, th):
    """solve_ivp of d/dV (S, u, nu, Q, T, y, Iu) from Va to Vb; stops if nu or T leave their range."""
    r = solve_ivp(model["rhs_V"], (Va, Vb), x0, method="DOP853", rtol=RTOL_IVP, atol=ATOL_IVP,
                  args=(th, E, C), events=_leave_range)
    if r.status != 0 or not np.all(np.isfinite(r.y[:, -1])):
        raise Diverged(r.message)
    return r.y[:, -1]


def top_residuals(model, x, th):
    """(39) and (41) at the end state x (S = p tan(theta), (40), holds by the choice of S0)."""
    m = model["mat"](x[2], x[4], x[0], E, C)
    return np.array([m["p"] / P_TOP - 1.0, x[3] / (m["p"] * math.sqrt(x[4])) + math.tan(th) ** 2])


def base_S(th, holdup):
    """S(0) = S(H) + hold-up sin(theta) (29 with 35) and S(H) = 0.037 tan(theta) (39, 40)."""
    return P_TOP * math.tan(th) + holdup * math.sin(th)


def multiple_shooting(model, th, holdup, profiles, segments=8, tol=1e-11, max_iter=12, step=1e-7):
    """Solve the BVP by multiple shooting in V; returns dict(H, U, base, history, converged).

    Unknowns: (chi, ln T) at the base (u, Q from 36-38), and (chi, Q/Q_scale, ln T) at the
    start of each further segment (S known exactly, u, y, Iu restarted at 0 and chained
    afterwards: they do not feed back).  Conditions: continuity of chi, Q, ln T at the
    segment joints and (39), (41) at V = hold-up.
    """
    V = profiles["V"]
    idx = np.searchsorted(V, np.linspace(0.0, holdup, segments + 1)[1:-1])
    Vn = np.concatenate([[0.0], V[idx], [holdup]])
    Qs = float(np.max(np.abs(profiles["Q"])))
    S0 = base_S(th, holdup)
    z = [chi_of(profiles["nu"][0]), math.log(profiles["T"][0])]
    for i in idx:
        z += [chi_of(profiles["nu"][i]), profiles["Q"][i] / Qs, math.log(profiles["T"][i])]
    z = np.array(z)

    def starts(z):
        nu0, T0 = nu_of(z[0]), math.exp(z[1])
        u0, Q0 = model["base"](nu0, T0, S0, th, E, C, PSI)
        xs = [[S0, u0, nu0, Q0, T0, 0.0, 0.0]]
        for k in range(1, segments):
            c, q, lt = z[2 + 3 * (k - 1): 5 + 3 * (k - 1)]
            xs.append([S0 - Vn[k] * math.sin(th), 0.0, nu_of(c), q * Qs, math.exp(lt), 0.0, 0.0])
        return xs

    def residual(xs, xe):
        r = []
        for k in range(1, segments):
            a, b = xe[k - 1], xs[k]
            r += [chi_of(a[2]) - chi_of(b[2]), (a[3] - b[3]) / Qs, math.log(a[4] / b[4])]
        return np.concatenate([r, top_residuals(model, xe[-1], th)])

    def evaluate(z):
        xs = starts(z)
        xe = [integrate(model, xs[k], Vn[k], Vn[k + 1], th) for k in range(segments)]
        return xs, xe, residual(xs, xe)

    xs, xe, r = evaluate(z)
    history = [float(np.max(np.abs(r)))]
    for _ in range(max_iter):
        if history[-1] < tol:
            break
        n = len(z)
        Jm = np.empty((n, n))
        for j in range(n):
            zp = z.copy()
            zp[j] += step
            k = 0 if j < 2 else 1 + (j - 2) // 3          # the one segment this unknown starts
            xsp = starts(zp)
            xep = list(xe)
            xep[k] = integrate(model, xsp[k], Vn[k], Vn[k + 1], th)
            Jm[:, j] = (residual(xsp, xep) - r) / step
        dz = np.linalg.solve(Jm, r)
        lam = 1.0
        while True:                                        # damped Newton
            try:
                xs2, xe2, r2 = evaluate(z - lam * dz)
                if np.max(np.abs(r2)) < history[-1] or lam < 1e-3:
                    break
            except Diverged:
                pass
            lam /= 2
        z = z - lam * dz
        xs, xe, r = xs2, xe2, r2
        history.append(float(np.max(np.abs(r))))
    # chain the quadratures u, y, int u dy over the segments
    u, y, Iu = xs[0][1], 0.0, 0.0
    for a, b in zip(xs, xe):
        Iu += (u - a[1]) * b[5] + b[6]
        u += b[1] - a[1]
        y += b[5]
    return dict(H=y, U=Iu / y, base=(nu_of(z[0]), math.exp(z[1])), history=history,
                converged=history[-1] < tol)


@pytest.fixture(scope="module")
def model():
    return ind.numeric_model()


@pytest.fixture(scope="module")
def solved():
    """The six cases, solved (each test asserts its case converged, so that a case the
    package cannot solve fails that test rather than erroring the fixture)."""
    # the smoothed model: the independent transcription blends the switches as it does (its
    # initial-value problems have no interfaces); the exact default is checked against it in the
    # width -> 0 limit (tests/scenes/test_exact_switch.py)
    return {(deg, h): solve_case(str(CONFIGS / f"fig1_{deg}deg.yaml"), holdup=h, **ind.SMOOTHED_OVERRIDES)
            for deg, h in CASES}


def _converged(sol, what):
    assert sol.converged, (what, sol.outcome, sol.message)
    return sol


def _ids(cases):
    return [f"{d}deg-holdup{h}" for d, h in cases]


# ===========================================================================
# The solved base state
# ===========================================================================
@pytest.mark.parametrize("case", CASES, ids=_ids(CASES))
def test_solved_base_state_meets_the_independent_base_conditions(model, solved, case):
    """S(0) from (29, 35, 39, 40), u(0) from (36)-(37), Q(0) from (38), all independent.

    Tolerance 1e-8 in the residuals' own scaling (u/T^1/2, Q/(p T^1/2), S relative): the
    solver's verification accepts boundary residuals up to 1e-8 (max(1e-8, 10 ipopt_tol));
    measured: 1e-15 (u, Q) and 5e-13 (S).
    """
    sol = _converged(solved[case], case)
    th = math.radians(case[0])
    pr = sol.profiles
    S0, u0, nu0, Q0, T0 = (pr[k][0] for k in ("S", "u", "nu", "Q", "T"))
    assert abs(S0 / base_S(th, case[1]) - 1) < 1e-8
    u_ind, Q_ind = model["base"](nu0, T0, S0, th, E, C, PSI)
    p0 = model["mat"](nu0, T0, S0, E, C)["p"]
    assert abs(u0 - u_ind) / math.sqrt(T0) < 1e-8, (u0, u_ind)
    assert abs(Q0 - Q_ind) / (p0 * math.sqrt(T0)) < 1e-8, (Q0, Q_ind)


@pytest.mark.parametrize("case", PLAIN_IVP_CASES, ids=_ids(PLAIN_IVP_CASES))
def test_ivp_from_the_solved_base_state_reproduces_H_and_U(model, solved, case):
    """solve_ivp from (S, u, nu, Q, T)(0) of the solution, up to V = hold-up: H and U to 1e-6.

    Independent source: the independent right-hand side and scipy's DOP853 (rtol 1e-12).
    Measured: H within 1.3e-10, 3.2e-8, 5.3e-8, U within 5.4e-10, 5.1e-8, 6.4e-8 (these are
    the base-state errors of the collocation grown through the saddle, see the module
    docstring); the top pressure (39) is met to 1.2e-7, checked to 1e-5.
    """
    sol = _converged(solved[case], case)
    th = math.radians(case[0])
    pr = sol.profiles
    x0 = [pr[k][0] for k in ("S", "u", "nu", "Q", "T")] + [0.0, 0.0]
    x = integrate(model, x0, 0.0, float(case[1]), th)
    H, U = x[5], x[6] / x[5]
    assert abs(H / sol.H - 1) < RTOL_HU, (H, sol.H)
    assert abs(U / sol.U - 1) < RTOL_HU, (U, sol.U)
    assert abs(top_residuals(model, x, th)[0]) < 1e-5


@pytest.mark.parametrize("case", PLAIN_IVP_CASES, ids=_ids(PLAIN_IVP_CASES))
def test_flow_rate_is_the_integral_of_u_over_the_holdup(model, solved, case):
    """The flow rate (volume flux per unit width, d (g d)^1/2) q = int_0^H u nu dy = int_0^hold-up u dV
    (eq. 35: dV/dy = nu), integrated as an extra state dq/dV = u of the IVP of the test above.

    Independent source: the independent right-hand side and DOP853 (rtol 1e-12), from the solved
    base state.  Tolerance RTOL_HU (1e-6), for the same reason as H and U: q is the integral of
    u like U, and differs by the same base-state errors grown through the saddle (measured
    4.7e-10, 3.1e-8, 3.5e-8), while int nu^2 dy, int u Q dy or int u/nu dy in its place differ
    by 17 % to 200 %.
    """
    sol = _converged(solved[case], case)
    th = math.radians(case[0])
    pr = sol.profiles
    x0 = [pr[k][0] for k in ("S", "u", "nu", "Q", "T")] + [0.0, 0.0, 0.0]

    def rhs(V, x, th, e, c):                # (S, u, nu, Q, T, y, Iu) and q = int u dV
        return list(model["rhs_V"](V, x[:7], th, e, c)) + [x[1]]

    r = solve_ivp(rhs, (0.0, float(case[1])), x0, method="DOP853", rtol=RTOL_IVP, atol=ATOL_IVP,
                  args=(th, E, C), events=_leave_range)
    assert r.status == 0 and np.all(np.isfinite(r.y[:, -1])), r.message
    q = r.y[7, -1]
    assert abs(sol.flow_rate / q - 1) < RTOL_HU, (sol.flow_rate, q)
    assert sol.summary()["flow_rate"] == sol.flow_rate


@pytest.mark.parametrize("case", CASES, ids=_ids(CASES))
def test_multiple_shooting_reproduces_H_and_U(model, solved, case):
    """Multiple shooting with solve_ivp (independent RHS and conditions): H and U to 1e-6.

    See RTOL_HU for the measured study behind the tolerance.  Also: Newton converges (top
    and joint residuals below 1e-11, in 2-3 iterations), and the base state it finds equals
    the collocation's to 1e-6 relative (measured: at most 7.4e-8 in T(0), 1.6e-8 in nu(0)).
    """
    sol = _converged(solved[case], case)
    th = math.radians(case[0])
    res = multiple_shooting(model, th, float(case[1]), sol.profiles)
    assert res["converged"], res["history"]
    assert abs(res["H"] / sol.H - 1) < RTOL_HU, (res["H"], sol.H)
    assert abs(res["U"] / sol.U - 1) < RTOL_HU, (res["U"], sol.U)
    nu0, T0 = res["base"]
    assert abs(nu0 / sol.profiles["nu"][0] - 1) < 1e-6
    assert abs(T0 / sol.profiles["T"][0] - 1) < 1e-6


# ===========================================================================
# Thick flows: the dense core (24)-(28) and the Bagnold limit
# ===========================================================================
THICK = (20, 40, 80)


@pytest.fixture(scope="module")
def thick():
    out = {}
    for deg in (22, 25):
        solver = InclineSolver(ind.smoothed_options())
        prev = None
        for h in THICK:
            sol = solver.solve(inc.theta_vector(deg, h, E, C, PSI), warm=prev)
            out[(deg, h)] = sol
            prev = sol if sol.converged else prev
    return out


def _dense_constants():
    e, c = E, C
    J = (1 + e) / 2 + math.pi / 4 * (3 * e - 1) * (1 + e) ** 2 / (24 - (1 - e) * (11 - e))  # after (15)
    M = (1 + e) / 2 + 9 * math.pi / 8 * (2 * e - 1) * (1 + e) ** 2 / (16 - 7 * (1 - e))     # after (15)
    return J, M


def core_prediction(deg, mu=None):
    """The local (algebraic) rheology of the dense core at S/p = mu (default tan(theta)).

    nu from (26), G = 0.63 nu/(0.60 - nu), L/d from (24), I from (28) inverted,
    d u'/T^1/2 from (23), and A of u' = A (H - y)^1/2 (see the Bagnold test); printed forms.
    """
    J, _ = _dense_constants()
    e, c, th = E, C, math.radians(deg)
    mu = math.tan(th) if mu is None else mu
    nu = 0.60 / (1 + 0.63 * (15 / math.pi ** 1.5 * (4 / 5) ** 3 * J ** 2 / c * (1 - e)
                             / ((1 + e) ** 2 * mu ** 3)) ** -3)                            # (26)
    G = 0.63 * nu / (0.60 - nu)
    L = 0.5 * (15 / J * (1 - e ** 2) * c ** 2) ** (1 / 3) * G ** (2 / 9)                    # (24)
    k28 = (1.25 * math.sqrt(math.pi / 2) * (25 * math.pi ** 1.5 / 192 * c / J ** (8 / 3)
                                             * (1 + e) ** (7 / 3) / (1 - e)) ** 1.5) ** (-2 / 11)
    I = (mu / k28) ** (11 / 2)                                                              # (28)
    shear = (15 / J * (1 - e ** 2) / (c * G ** (1 / 3))) ** (1 / 3)                         # (23)
    A = shear * math.sqrt(math.cos(th) / (2 * (1 + e) * G))
    return dict(nu=nu, G=G, L=L, I=I, A=A)


@pytest.mark.parametrize("deg", [22, 25])
def test_dense_core_of_a_thick_flow_follows_eqs_24_to_28(model, thick, deg):
    """In the core of a thick flow nu, L and I follow (26), (24), (28) at S/p = tan(theta),
    once the leading conduction correction is applied.

    Derivation.  S/p = tan(theta) holds exactly at every depth ((29), (31), (39), (40)).
    Local balance S u' = Gamma (21) gives (22)-(28).  The neglected term is conduction:
    with nu uniform, p = rho g cos(theta) z (z the depth below the surface), T = p/Phi
    is linear in z, Q = -kappa T' and, with Phi = 2(1+e) rho G, F = (1+e)/2,
        eps = Q'/Gamma = -M L (rho g cos(theta))^2 / (6 (1 - e^2) p^2)
    (z written as p/(rho g cos theta), which takes care of the dilute top layer).  Then
    S u' = (1 + eps) Gamma: (22) and (23) are multiplied by (1 + eps), (1 + eps)^1/3, so
    at fixed S/p (25) gives G = G_26 (1 + eps)^3, and L = L_24(G_26)(1 + eps),
    I = I_28 (1 + eps)^(-3/2).  The next order of this outer expansion is O(eps^2): the
    residuals, divided by the size of the correction (3|eps|, |eps|, 1.5|eps|), are O(eps).
    Measured: 4-21 |eps| at these points (eps = -8e-5 to -1.3e-3); the bound is 50 |eps|.
    The base layer decays exponentially upward (at y > 30 d it is below these levels), and
    the numerical error is far below them: halving the mesh moves G by <= 3.3e-7, against
    an allowed 150 eps^2 >= 1e-6 in G.
    Independent source: the printed (24), (26), (28) and the dense J, M, evaluated at the
    solution's local S/p (= tan(theta) up to p's discretisation, checked); the solution's
    nu, p, S, T, L; u' = S/mu (30) with the independent mu.
    """
    th = math.radians(deg)
    _, M = _dense_constants()
    for h in (40, 80):
        sol = _converged(thick[(deg, h)], (deg, h))
        pr = sol.profiles
        for frac in (0.5, 0.7):
            i = int(np.argmin(np.abs(pr["y_over_d"] - frac * sol.H)))
            nu, p, S, T, L = (pr[k][i] for k in ("nu", "p", "S", "T", "L_over_d"))
            # S/p = tan(theta) up to the discretisation of p (not a state): the package
            # verifies p(0) - p(H) - hold-up cos(theta) to 1e-5 of p(0)
            assert abs(S / p / math.tan(th) - 1) < 1e-5 * pr["p"][0] / p
            # predictions at the local S/p (G ~ (S/p)^-9 would amplify p's discretisation)
            pred = core_prediction(deg, mu=S / p)
            m = model["mat"](nu, T, S, E, C)
            eps = -M * m["L"] * (nu * math.cos(th)) ** 2 / (6 * (1 - E ** 2) * p ** 2)
            assert -2e-3 < eps < 0
            G = 0.63 * nu / (0.60 - nu)
            I = (S / m["mu"]) / math.sqrt(p / nu)
            bound = 50 * abs(eps)
            assert abs((G / (pred["G"] * (1 + eps) ** 3) - 1) / (3 * eps)) < bound, (h, frac, G, pred["G"])
            assert abs((L / (pred["L"] * (1 + eps)) - 1) / eps) < bound, (h, frac, L, pred["L"])
            assert abs((I / (pred["I"] * (1 + eps) ** -1.5) - 1) / (1.5 * eps)) < bound, (h, frac, I)
            # the correction is what is being tested: without it the deviation is 3|eps| in G
            assert abs(G / pred["G"] - 1) > 2 * abs(eps)


@pytest.mark.parametrize("deg", [22, 25])
def test_thick_flows_reach_the_bagnold_limit(thick, deg):
    """U / H^3/2 -> (2/5) A for thick flows (Bagnold scaling), A from (23) and (26).

    Derivation.  In the core nu is the constant of (26), S/p = tan(theta), and (23) fixes
    d u'/T^1/2; with T = p/(2(1+e) rho G) and p = rho g cos(theta) z, u' = A z^1/2,
        A = (d u'/T^1/2) (g cos(theta) / (2 (1+e) G))^1/2  (d = g = 1),
    so u = u_b + (2/3) A (H^3/2 - z^3/2) and U = u_b + (2/5) A H^3/2.  The slip
    u_b ~ T(0)^1/2 ~ H^1/2 and the top layer (an O(1) shift of the origin of z) add b/H to
    U/H^3/2; the conduction correction (eps ~ z^-2, see the core test) adds c/H^3/2.  So
        U/H^3/2 = (2/5) A + b/H + c/H^3/2 + O(H^-2).
    The fit of the three terms through hold-ups 20, 40, 80 (H = 34 to 136) leaves the
    O(H^-2) remainder: measured, fits through hold-ups (10, 20, 40) miss (2/5) A by 7.1e-4
    (22 deg) and 4.9e-4 (25 deg), through (20, 40, 80) by 1.6e-4 and 1.1e-4, a factor 4.5 per
    doubling of H as O(H^-2) says.  Bound: 1e-3 relative.  Without the fit the raw U/H^3/2
    at H = 136 is still 2 % (22 deg) and 3 % (25 deg) above the limit.
    Independent source: the printed (23), (26), dense J; the solution's H and U only.
    """
    pred = core_prediction(deg)
    sols = [_converged(thick[(deg, h)], (deg, h)) for h in THICK]
    H = np.array([s.H for s in sols])
    U = np.array([s.U for s in sols])
    a0, b, c = np.linalg.solve(np.vstack([np.ones(3), 1 / H, H ** -1.5]).T, U / H ** 1.5)
    assert abs(a0 / (0.4 * pred["A"]) - 1) < 1e-3, (a0, 0.4 * pred["A"])
    assert b > 0                                    # the slip adds to U: approach from above
    assert np.all(np.diff(U / H ** 1.5) < 0)
