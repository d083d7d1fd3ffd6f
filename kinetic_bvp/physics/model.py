"""Symbolic model of steady, fully developed flow over a rigid bumpy base (eqs 29-41).

Units: particle diameter d, gravity g and material density rho_s are 1, so
y, H and the hold-up are in diameters, u in (g d)^1/2, T in g d, S, p in
rho_s g d, Q in rho_s g d (g d)^1/2, and rho = nu.

The depth is mapped to xi = y / H in [0, 1]; H is an unknown parameter of the
boundary-value problem, fixed by the prescribed hold-up.

States (in this order): S, u, nu, Q, T, V (V the partial hold-up, eq. 35).

Non-smooth points of the paper's model, and how they are handled here
(``ModelOptions``):

* the branch switch at nu = 0.49 (dilute Garzo-Dufty / dense extension) is a
  smooth blend X = (1 - s) X_dilute + s X_dense with
  s = (1 + tanh((nu - 0.49)/branch_width))/2 applied to each material function
  (p/T, mu, kappa, eta, Gamma and the base coefficients J, F, B);
  ``branch_width = 0`` gives the sharp switch;
* the chain-length rule of eq. (33): ``chain_rule = "max"`` (default) uses
  L = max(d, L_20) with L_20 from eq. (20), smoothed by a softplus of width
  ``chain_width``; ``chain_rule = "printed"`` switches on the printed criterion
  15 (1-e^2) c^2 G^2/3 / (8J) > 1, smoothed by a tanh step of the same width;
  ``chain_width = 0`` is sharp.  Two internal values fix one side of either rule everywhere,
  ``"formula"`` (L = L_20) and ``"diameter"`` (L = d): the segments of the exact interfaces
  (:mod:`kinetic_bvp.scenes.incline.exact`), not case-file choices.
"""
from __future__ import annotations

from dataclasses import dataclass, asdict

from . import backend as bk
from . import boundary as bc
from . import constitutive as ct
from ..schema import key

STATE_NAMES = ("S", "u", "nu", "Q", "T", "V")
STATE_DESCRIPTIONS = {
    "S": "shear stress S/(rho_s g d)",
    "u": "mean velocity u/(g d)^1/2",
    "nu": "solid volume fraction",
    "Q": "energy flux Q/(rho_s g d (g d)^1/2)",
    "T": "granular temperature T/(g d)",
    "V": "partial hold-up V/d (eq. 35)",
}
#: Names of the model parameters, in the order of the parameter vector.
PARAMETER_NAMES = ("inclination_rad", "holdup", "restitution", "chain_constant",
                   "bumpiness", "top_pressure", "top_flux_coefficient")
BASE_CONDITIONS = ("slip velocity (36)", "base energy balance (38)", "V(0) = 0 (35)")
TOP_CONDITIONS = ("top pressure (39)", "top shear stress (40)", "top energy flux (41)",
                  "V(H) = hold-up (35)")
EQUATION_NAMES = ("x-momentum (29)", "viscous law (30)", "y-momentum (31)/(32)",
                  "energy balance (33)", "energy flux (34)", "hold-up (35)")


@dataclass(frozen=True)
class ModelOptions:
    """Structural choices of the model (fixed when a model is built).

    Attributes
    ----------
    branch_width : width in nu of the tanh blend between the branches; 0 (default) is a sharp
        switch in these material functions, and the incline solver then solves the switch as
        exact interfaces between segments (:mod:`kinetic_bvp.scenes.incline.exact`).
    branch_blend : the reading of the switch.  With exact interfaces: "consistent" (default; p
        continuous and nu jumping, as the y-momentum balance (31) asks) or "piecewise" (nu
        continuous and p jumping, the printed ODE (32) integrated through the switch).  With a
        blend: "consistent": p/T is the blend and its derivative
        in (32) is the exact derivative of the blend, so that p' = -rho g cos(theta)
        holds exactly; needs branch_width above the value where the blended p/T
        stops increasing with nu (about 0.0045 at e = 0.6).  "piecewise": each
        branch's own d(p/T)/dnu is blended, the sharp limit being the paper's
        piecewise ODE with nu continuous and a jump of p/T at nu = 0.49.
    chain_rule : "max" or "printed" (see module docstring).
    chain_width : smoothing width of the chain-length rule; 0 (default) is sharp, and an exact
        interface in the incline solver.
    eta_dense : "leading" (default: eq. 10 to leading order in G, the paper's
        dense-branch rule read as applying to every coefficient), "gd99"
        (eq. 10 as it stands, with the dense G) or "zero".
    base_dense : "leading" (default: F = (1+e)/2 and B without 5/(8G) in the
        dense branch) or "full" (the 1/G terms kept, with the dense G).
    nu_switch, nu_singular, torquato_coefficient: 0.49, 0.60, 0.63 in the paper.
    """

    branch_width: float = key(0.0, interval=(0.0, 0.1, False, False),
        why="0 (default): the switch at nu_switch as exact interfaces (docs/model.md); > 0: a tanh blend of this width")
    branch_blend: str = key('consistent', choices=('consistent', 'piecewise'),
        why="the reading of the switch: consistent (p continuous, nu jumps) or piecewise (nu continuous, p jumps); docs/model.md")
    chain_rule: str = key('max', choices=('max', 'printed'),
        why="NOTES.md: (33) read as max(d, formula)")
    chain_width: float = key(0.0, interval=(0.0, 1.0, False, False),
        why="0 (default): the chain-length switch as exact interfaces; > 0: smoothed over this width in L/d")
    eta_dense: str = key('leading', choices=('leading', 'gd99', 'zero'),
        why="NOTES.md: eta to leading order in G in the dense branch")
    base_dense: str = key('leading', choices=('leading', 'full'),
        why="NOTES.md: F and B without their 1/G terms in the dense branch")
    nu_switch: float = key(ct.NU_SWITCH, interval=(0.3, 0.59, False, False),
        why="JB: the dense branch starts at nu = 0.49")
    nu_singular: float = key(ct.NU_SINGULAR, interval=(0.5, 0.74, False, False),
        why="JB: G = 0.63 nu/(0.60 - nu); 0.74 is the densest packing of spheres")
    torquato_coefficient: float = key(ct.TORQUATO_COEFFICIENT, interval=(0.1, 5.0, False, False),
        why="JB: the 0.63 of that G")

    def as_dict(self):
        return asdict(self)


@dataclass
class MaterialState:
    """Material functions at one state (numpy arrays or CasADi expressions)."""

    p: object
    phi: object        # p / T
    dphi_dnu: object   # d(p/T)/dnu
    mu: object
    kappa: object
    eta: object
    gamma: object
    L: object
    G: object
    blend: object      # weight of the dense branch
    chain: object      # switch of the chain-length rule (33) in the dense branch: L = L_20 where > 0
    J: object
    F: object
    B: object


def material_functions(nu, T, S, e, c, opts: ModelOptions, weight=None) -> MaterialState:
    """Blend of the two branches' constitutive relations at (nu, T, S); d = g = rho_s = 1."""
    rho = nu
    if weight is None:
        s = bk.smooth_step(nu - opts.nu_switch, opts.branch_width)
        ds = bk.smooth_step_derivative(nu - opts.nu_switch, opts.branch_width)
    else:            # a given weight of the dense branch (a base pinned at the switch, issue 14)
        s, ds = weight + 0.0 * nu, 0.0 * nu

    # collisional branch, eqs (2)-(11)
    Gd = ct.radial_G_carnahan_starling(nu)
    dGd = ct.radial_G_carnahan_starling_derivative(nu)
    Fd = ct.F_factor(Gd, e)
    Jd = ct.J_viscosity(Gd, e)
    Md = ct.M_conductivity(Gd, e)
    phid = 4.0 * rho * Gd * Fd
    dphid = 1.0 + 2.0 * (1.0 + e) * (Gd + nu * dGd)
    pd = ct.pressure(rho, Gd, Fd, T)
    mud = ct.viscosity(pd, 1.0, Fd, T, Jd)
    kad = ct.conductivity(pd, 1.0, Fd, T, Md)
    Nd = ct.N_density_flux(nu, Gd, nu * dGd / Gd, e)
    etad = ct.density_flux_coefficient(pd, T, Fd, Gd, 1.0, nu, Nd)
    gamd = ct.collisional_dissipation(rho, Gd, 1.0, e, T)

    # dense branch, eqs (15)-(16), (33)
    Gt = ct.radial_G_torquato(nu, opts.nu_singular, opts.torquato_coefficient)
    dGt = ct.radial_G_torquato_derivative(nu, opts.nu_singular, opts.torquato_coefficient)
    Ft = ct.F_factor_dense(e)
    Jt = ct.J_viscosity_dense(e)
    Mt = ct.M_conductivity_dense(e)
    phit = 4.0 * rho * Gt * Ft
    dphit = 2.0 * (1.0 + e) * (Gt + nu * dGt)
    pt = ct.pressure(rho, Gt, Ft, T)
    mut = ct.viscosity(pt, 1.0, Ft, T, Jt)
    kat = ct.conductivity(pt, 1.0, Ft, T, Mt)
    if opts.eta_dense == "zero":
        etat = 0.0 * nu
    else:
        Nt = ct.N_density_flux(nu, Gt, nu * dGt / Gt, e, leading_order=(opts.eta_dense == "leading"))
        etat = ct.density_flux_coefficient(pt, T, Ft, Gt, 1.0, nu, Nt)

    phi = phid + s * (phit - phid)
    dphi = dphid + s * (dphit - dphid)
    if opts.branch_blend == "consistent":
        dphi = dphi + ds * (phit - phid)
    elif opts.branch_blend != "piecewise":
        raise ValueError(f"branch_blend must be 'consistent' or 'piecewise', not {opts.branch_blend!r}")
    p = phi * T
    ratio = S / p
    if opts.chain_rule == "printed":
        chain = ct.chain_length_criterion(c, Gt, e, Jt) - 1.0
    else:
        chain = ct.chain_length_from_stress_ratio(1.0, c, Gt, e, Jt, ratio) - 1.0
    if opts.chain_rule == "max":
        L20 = ct.chain_length_from_stress_ratio(1.0, c, Gt, e, Jt, ratio)
        L = 1.0 + bk.softplus(L20 - 1.0, opts.chain_width)
    elif opts.chain_rule == "printed":
        L20 = ct.chain_length_from_stress_ratio(1.0, c, Gt, e, Jt, ratio)
        crit = ct.chain_length_criterion(c, Gt, e, Jt)
        L = 1.0 + bk.smooth_step(crit - 1.0, opts.chain_width) * (L20 - 1.0)
    elif opts.chain_rule == "formula":      # one side of either rule everywhere: L = L_20 (eq. 20)
        L = ct.chain_length_from_stress_ratio(1.0, c, Gt, e, Jt, ratio)
    elif opts.chain_rule == "diameter":     # the other side: L = d
        L = 1.0 + 0.0 * nu
    else:
        raise ValueError(f"chain_rule must be 'max' or 'printed', not {opts.chain_rule!r}")
    gamt = ct.collisional_dissipation(rho, Gt, L, e, T)

    leading = opts.base_dense == "leading"
    Fb = Ft if leading else ct.F_factor(Gt, e)
    Bd = bc.base_B(Gd)
    Bt = bc.base_B(Gt, leading_order=leading)

    def blend(a, b):
        return a + s * (b - a)

    return MaterialState(
        p=p, phi=phi, dphi_dnu=dphi,
        mu=blend(mud, mut), kappa=blend(kad, kat), eta=blend(etad, etat),
        gamma=blend(gamd, gamt), L=blend(1.0 + 0.0 * nu, L), G=blend(Gd, Gt),
        blend=s, chain=chain, J=blend(Jd, Jt), F=blend(Fd, Fb), B=blend(Bd, Bt))


#: Position of each named parameter in a parameter vector (``theta[P.holdup]``).
P = type("ParameterIndex", (), {name: i for i, name in enumerate(PARAMETER_NAMES)})()


def unpack_parameters(theta):
    """Split a parameter vector (list, numpy array or CasADi column) into named entries."""
    return {name: theta[i] for i, name in enumerate(PARAMETER_NAMES)}


def with_parameters(theta, **named):
    """A copy of the numeric parameter vector theta with the named entries replaced
    (``with_parameters(theta, holdup=10.0)``); an unknown name is a ``KeyError`` naming the valid ones."""
    import numpy as np
    out = np.array(theta, float)
    for name, value in named.items():
        if name not in PARAMETER_NAMES:
            raise KeyError(f"{name!r} is not a parameter; the parameters are {', '.join(PARAMETER_NAMES)}")
        out[PARAMETER_NAMES.index(name)] = value
    return out


def rhs_y(x, theta, opts: ModelOptions):
    """dx/dy for x = (S, u, nu, Q, T, V): eqs (29), (30), (32), (33), (34), (35)."""
    S, u, nu, Q, T, V = (x[i] for i in range(6))
    P = unpack_parameters(theta)
    th, e, c = P["inclination_rad"], P["restitution"], P["chain_constant"]
    m = material_functions(nu, T, S, e, c, opts)
    dS = -nu * bk.sin(th)                                   # (29)
    du = S / m.mu                                           # (30)
    dnu = ((m.phi * Q / m.kappa - nu * bk.cos(th))          # (32), corrected per NOTES.md
           / (T * m.dphi_dnu - m.phi * m.eta / m.kappa))
    dQ = S * du - m.gamma                                   # (33)
    dT = -(Q + m.eta * dnu) / m.kappa                       # (34)
    dV = nu                                                 # (35), corrected per NOTES.md
    return [dS, du, dnu, dQ, dT, dV], m


def base_residuals(x, theta, opts: ModelOptions, weight=None, material=None):
    """Residuals of the base conditions: slip (36)-(37), energy (38), V(0) = 0.  ``weight``: the
    material functions blended with this weight of the dense branch (a base pinned at the switch);
    ``material``: the material functions to use (their p, J, F, B), for example such a blend."""
    S, u, nu, Q, T, V = (x[i] for i in range(6))
    P = unpack_parameters(theta)
    e, c, psi = P["restitution"], P["chain_constant"], P["bumpiness"]
    m = material if material is not None else material_functions(nu, T, S, e, c, opts, weight)
    f = bc.base_slip_coefficient(m.J, m.F, m.B, psi)
    D = bc.base_dissipation(m.p, T, e, psi)
    return [bc.base_slip_residual(u, T, S, m.p, f),
            bc.base_energy_residual(S, u, Q, D, m.p, T),
            V / P["holdup"]]


def top_residuals(x, theta, opts: ModelOptions):
    """Residuals of the top conditions: pressure (39), shear (40), energy flux (41), V(H) = hold-up."""
    S, u, nu, Q, T, V = (x[i] for i in range(6))
    P = unpack_parameters(theta)
    e, c, th = P["restitution"], P["chain_constant"], P["inclination_rad"]
    m = material_functions(nu, T, S, e, c, opts)
    p_top = bc.top_pressure(1.0, 1.0, 1.0, P["top_pressure"])
    return [m.p / p_top - 1.0,
            bc.top_shear_residual(S, m.p, th),
            Q / (m.p * bk.sqrt(T)) - bc.top_energy_flux(1.0, 1.0, th, P["top_flux_coefficient"]),
            V / P["holdup"] - 1.0]
