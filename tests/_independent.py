"""An independent transcription of Jenkins & Berzi's incline model, for tests only.

Nothing here imports :mod:`kinetic_bvp`.  Every relation is typed again from the
paper (``shared/paper/jenkins-berzi-dense-inclined-flows.txt``) with the corrections
of ``shared/paper/NOTES.md`` (the bracket of N in eq. 10, eq. 32 with p = Phi(nu) T,
V' = nu in eq. 35, rho = rho_s nu), as sympy expressions; the first-order equation
for nu (eq. 32) is *derived* here by sympy from p' = -rho g cos(theta) (eq. 31) with
p = Phi(nu) T and T' from eq. 34, not copied from the package.  The expressions are
lambdified (math module, common subexpressions) for scipy's ``solve_ivp``.

Units: d = g = rho_s = 1, so rho = nu, y and the hold-up are in diameters.

Choices the paper leaves open (NOTES.md, "Choices") are implemented as the package
*documents* them for its defaults (``ModelOptions`` docstring in kinetic_bvp/physics/model.py;
the same defaults as configs/fig1_*.yaml), re-implemented from that description:

* branch blend: X = (1 - s) X_dilute + s X_dense with s = (1 + tanh((nu - 0.49)/0.01))/2,
  applied to p/T, mu, kappa, eta, Gamma and the base coefficients J, F, B, each branch's
  mu, kappa, eta built with that branch's own pressure; the "consistent" reading:
  d(p/T)/dnu in (32) is the derivative of the blended p/T (here: sympy's derivative);
* chain length: L = 1 + softplus_w(L_20 - 1), w = 0.02, softplus_w(x) = w ln(1 + e^(x/w)),
  L_20 = (5 pi^1/2 / (8 J)) (1 + e) c G^1/3 S/p of eq. (20) with the dense G and J
  (the "max(d, formula)" reading of eq. 33);
* eta in the dense branch "leading": the brackets 5 + ... of eq. (10) keep their terms
  proportional to G;
* the base coefficients in the dense branch "leading": F = (1 + e)/2 and B without
  its 5/(8G) (or "full": both 1/G terms kept with the dense G).
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import sympy as sp

# ---------------------------------------------------------------------------
# Symbols and the paper's numbers
# ---------------------------------------------------------------------------
nu, T, S, Q, u = sp.symbols("nu T S Q u", real=True)
e, c, theta, psi = sp.symbols("e c theta psi", positive=True)
PI = sp.pi
SQPI = sp.sqrt(sp.pi)

NU_SWITCH = sp.Rational(49, 100)      # text around eqs (2) and (15)
NU_SINGULAR = sp.Rational(3, 5)       # G = 0.63 nu / (0.60 - nu), text after (15)
TORQUATO = sp.Rational(63, 100)
P_TOP = sp.Rational(37, 1000)         # eq. (39): p = 0.037 rho_s g d
BRANCH_WIDTH = sp.Rational(1, 100)    # the smoothed option compared at (the default is sharp: 0)
CHAIN_WIDTH = sp.Rational(2, 100)     # the same for the chain-length rule


#: the same as case-file overrides (``solve_case(..., **SMOOTHED_OVERRIDES)``)
SMOOTHED_OVERRIDES = {"model.branch_width": float(BRANCH_WIDTH), "model.chain_width": float(CHAIN_WIDTH)}


def smoothed_options(**kw):
    """The package's ModelOptions with the switches smoothed by the widths above (the default
    before exact interfaces became it, issue 14), other keys as given."""
    from kinetic_bvp.physics.model import ModelOptions
    return ModelOptions(**{"branch_width": float(BRANCH_WIDTH), "chain_width": float(CHAIN_WIDTH), **kw})


# ---------------------------------------------------------------------------
# Printed relations, one function each
# ---------------------------------------------------------------------------
def G_dilute(n):
    """Carnahan & Starling: G = nu (1 - nu/2)/(1 - nu)^3 (after eq. 2)."""
    return n * (1 - n / 2) / (1 - n) ** 3


def G_dense(n):
    """Modified Torquato: G = 0.63 nu/(0.60 - nu) (after eq. 15)."""
    return TORQUATO * n / (NU_SINGULAR - n)


def F_full(G):
    """F = (1 + e)/2 + 1/(4G) (after eq. 2)."""
    return (1 + e) / 2 + 1 / (4 * G)


F_DENSE = (1 + e) / 2   # dense limit (text before eq. 19)


def J_eq5(G):
    return (1 + e) / 2 + PI / 32 * (5 + 2 * (1 + e) * (3 * e - 1) * G) * (5 + 4 * (1 + e) * G) / (
        (24 - 6 * (1 - e) ** 2 - 5 * (1 - e ** 2)) * G ** 2)


def M_eq8(G):
    return (1 + e) / 2 + 9 * PI / 144 * (5 + 3 * G * (1 + e) ** 2 * (2 * e - 1)) * (5 + 6 * G * (1 + e)) / (
        (1 + e) * (16 - 7 * (1 - e)) * G ** 2)


J_DENSE = (1 + e) / 2 + PI / 4 * (3 * e - 1) * (1 + e) ** 2 / (24 - (1 - e) * (11 - e))
M_DENSE = (1 + e) / 2 + 9 * PI / 8 * (2 * e - 1) * (1 + e) ** 2 / (16 - 7 * (1 - e))


def N_eq10(n, G, leading=False):
    """N of eq. (10) as corrected in NOTES.md; nu (ln G)_nu by sympy differentiation."""
    nlg = n * sp.diff(sp.log(G), n)
    five = 0 if leading else 5
    brace = (20 * nlg * (five + 3 * G * (1 + e) ** 2 * (2 * e - 1)) / (48 - 21 * (1 - e))
             - G * (1 + nlg) * (1 + e) * e)
    return (sp.Rational(96, 25) * (1 - e) / (1 + e) * n / G * (five + 6 * G * (1 + e)) * brace
            / (16 + 3 * (1 - e)))


def B_base(G, leading=False):
    """B = [1 + 5/(8G)] pi/(2^1/2 12) (after eq. 37); the 1/G term dropped if leading."""
    return (1 + (0 if leading else sp.Rational(5, 8) / G)) * PI / (sp.sqrt(2) * 12)


def f_eq37(J, F, B, ps=psi):
    """The slip coefficient f of eq. (37), as printed."""
    s2 = sp.sin(ps) ** 2
    return (3 / (2 ** sp.Rational(5, 2) * J) * (2 ** sp.Rational(3, 2) * J - 5 * F * (1 + B) * s2)
            / (2 * (1 - sp.cos(ps)) / s2 - sp.cos(ps)) + 5 * F / (sp.sqrt(2) * J))


def h_eq38(ps=psi):
    """h = 2 (1 - cos psi)/sin^2 psi (after eq. 38)."""
    return 2 * (1 - sp.cos(ps)) / sp.sin(ps) ** 2


def D_eq38(p, TT, ps=psi, ee=e):
    """D = (2/pi)^1/2 p T^1/2 h (1 - e) (after eq. 38)."""
    return sp.sqrt(2 / PI) * p * sp.sqrt(TT) * h_eq38(ps) * (1 - ee)


def gamma_eq16(n, G, L, TT):
    """Gamma = (12/pi^1/2) (rho G / L)(1 - e^2) T^3/2, eq. (11) with L = d, eq. (16)."""
    return 12 / SQPI * n * G / L * (1 - e ** 2) * TT ** sp.Rational(3, 2)


def mu_eq4(p, F, J, TT):
    return 2 * J / (5 * SQPI) * p / (F * sp.sqrt(TT))


def kappa_eq7(p, F, M, TT):
    return M / SQPI * p / (F * sp.sqrt(TT))


def eta_eq9(p, F, G, n, N, TT):
    return 25 * SQPI / 128 * p * sp.sqrt(TT) / (4 * F * G) / n ** 2 * N


def smooth_step(x, w):
    """(1 + tanh(x/w))/2; the Heaviside step (1 at x >= 0) for w = 0."""
    if w == 0:
        return sp.Piecewise((1, x >= 0), (0, True))
    return (1 + sp.tanh(x / w)) / 2


def softplus(x, w):
    """w ln(1 + e^(x/w)), written as max(x, 0) + w ln(1 + e^(-|x|/w)) (no overflow); max(x, 0) for w = 0."""
    if w == 0:
        return sp.Max(x, 0)
    return sp.Max(x, 0) + w * sp.log(1 + sp.exp(-sp.Abs(x) / w))


# ---------------------------------------------------------------------------
# The blended model (package defaults, see module docstring)
# ---------------------------------------------------------------------------
def material(base_dense="leading", branch_width=BRANCH_WIDTH, chain_width=CHAIN_WIDTH):
    """Dict of sympy expressions in (nu, T, S; e, c) for the material functions."""
    Gd, Gt = G_dilute(nu), G_dense(nu)
    Fd = F_full(Gd)
    s = smooth_step(nu - NU_SWITCH, branch_width)

    def blend(a, b):
        return a + s * (b - a)

    phid = 4 * nu * Gd * Fd                       # p/T, eq. (2)
    phit = 4 * nu * Gt * F_DENSE                  # eq. (15)
    pd, pt = phid * T, phit * T
    phi = blend(phid, phit)
    p = phi * T
    L20 = 5 * SQPI / (8 * J_DENSE) * (1 + e) * c * Gt ** sp.Rational(1, 3) * S / p
    L = 1 + softplus(L20 - 1, chain_width)
    leading = base_dense == "leading"
    out = dict(
        s=s, Gd=Gd, Gt=Gt, phi=phi, dphi=sp.diff(phi, nu), p=p, L=blend(1, L),
        mu=blend(mu_eq4(pd, Fd, J_eq5(Gd), T), mu_eq4(pt, F_DENSE, J_DENSE, T)),
        kappa=blend(kappa_eq7(pd, Fd, M_eq8(Gd), T), kappa_eq7(pt, F_DENSE, M_DENSE, T)),
        eta=blend(eta_eq9(pd, Fd, Gd, nu, N_eq10(nu, Gd), T),
                  eta_eq9(pt, F_DENSE, Gt, nu, N_eq10(nu, Gt, leading=True), T)),
        gamma=blend(gamma_eq16(nu, Gd, 1, T), gamma_eq16(nu, Gt, L, T)),
        J=blend(J_eq5(Gd), J_DENSE),
        F=blend(Fd, F_DENSE if leading else F_full(Gt)),
        B=blend(B_base(Gd), B_base(Gt, leading=leading)),
    )
    return out


def derived_eq32():
    """(nu', T') from p' = -rho g cos(theta) (31) with p = Phi(nu) T and T' of eq. (34).

    Derived by sympy with abstract symbols Phi, Phi_nu, eta, kappa (so the result is
    the general form, evaluated with the blended material functions at run time).
    """
    Phi, Phi_nu, eta_, kappa_, dnu, dT = sp.symbols("Phi Phi_nu eta kappa dnu dT")
    eqs = [sp.Eq(Phi_nu * dnu * T + Phi * dT, -nu * sp.cos(theta)),
           sp.Eq(dT, -(Q + eta_ * dnu) / kappa_)]
    sol = sp.solve(eqs, [dnu, dT], dict=True)[0]
    args = (Phi, Phi_nu, eta_, kappa_, nu, T, Q, theta)
    return args, sol[dnu], sol[dT]


MAT_KEYS = ("p", "phi", "dphi", "mu", "kappa", "eta", "gamma", "L", "J", "F", "B", "s", "Gd", "Gt")


@lru_cache(maxsize=None)
def numeric_model(base_dense="leading", sharp=False):
    """Lambdified functions of the model (math module for scalars, numpy for arrays).

    ``mat(nu, T, S, e, c)`` -> dict of the material functions of :data:`MAT_KEYS`
    (scalars); ``mat_np`` the same on numpy arrays;
    ``rhs_y(x, th, e, c)``: dx/dy of x = (S, u, nu, Q, T) from (29), (30), (32) derived, (33), (34);
    ``rhs_V(V, x, th, e, c)``: d/dV of x = (S, u, nu, Q, T, y, Iu), V the partial hold-up
    (eq. 35: dV/dy = nu), y the height and Iu = int_0^y u dy;
    ``base(nu, T, S, th, e, c, psi)`` -> (u, Q) from the slip (36)-(37) and the base
    energy balance (38), S u = Q + D.  ``sharp``: both switches sharp (widths 0, the default
    model; away from the switches it is what every segment of the exact interfaces solves).
    """
    m = material(base_dense, 0, 0) if sharp else material(base_dense)
    a = (nu, T, S, e, c)
    lam = {k: sp.lambdify(a, m[k], modules="math", cse=True) for k in MAT_KEYS}
    lam_np = {k: sp.lambdify(a, m[k], modules="numpy", cse=True) for k in MAT_KEYS}
    args32, dnu_expr, dT_expr = derived_eq32()
    f32 = sp.lambdify(args32, [dnu_expr, dT_expr], modules="math")
    f = f_eq37(m["J"], m["F"], m["B"])
    ub = sp.sqrt(T) * sp.sqrt(PI / 2) * f * S / m["p"]
    Qb = S * ub - D_eq38(m["p"], T)
    base = sp.lambdify((nu, T, S, theta, e, c, psi), [ub, Qb], modules="math", cse=True)
    k_rhs = ("phi", "dphi", "mu", "kappa", "eta", "gamma")

    def mat(n, TT, SS, ee, cc):
        return {k: lam[k](n, TT, SS, ee, cc) for k in MAT_KEYS}

    def mat_np(n, TT, SS, ee, cc):
        n = np.asarray(n, float)
        return {k: np.broadcast_to(lam_np[k](n, TT, SS, ee, cc), n.shape) for k in MAT_KEYS}

    def rhs_y(x, th, ee, cc):
        SS, uu, n, QQ, TT = x[0], x[1], x[2], x[3], x[4]
        phi, dphi, mu, kappa, eta, gamma = (lam[k](n, TT, SS, ee, cc) for k in k_rhs)
        dnu, dT = f32(phi, dphi, eta, kappa, n, TT, QQ, th)
        du = SS / mu                                    # (30)
        return [-n * math.sin(th), du, dnu, SS * du - gamma, dT]   # (29), (30), (32), (33), (34)

    def rhs_V(V, x, th, ee, cc):
        d = rhs_y(x, th, ee, cc)
        n = x[2]
        return [v / n for v in d] + [1.0 / n, x[1] / n]

    return {"mat": mat, "mat_np": mat_np, "rhs_y": rhs_y, "rhs_V": rhs_V, "base": base}


def physical_from_solver(chi, lnT, nu_singular=0.6):
    """The solver's transformed states back to (nu, T): nu = 0.60 (1 - e^-chi), T = e^lnT
    (as documented in kinetic_bvp/scenes/incline/problem.py, re-implemented)."""
    return nu_singular * (1.0 - np.exp(-np.asarray(chi))), np.exp(np.asarray(lnT))
