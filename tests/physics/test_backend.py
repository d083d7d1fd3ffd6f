"""The same package formulas give the same numbers on numpy arrays and on CasADi symbols.

Every formula is written once against :mod:`kinetic_bvp.physics.backend`; here we build
a ``casadi.Function`` from SX (and, for the model, MX) symbols, evaluate it at
random points and compare with the numpy evaluation of the same formula on
arrays of those points.

Tolerance: ``RTOL = 1e-11`` relative (entries near zero: see ``_compare``).
Both paths perform the same IEEE double operations; they differ only by libm
implementations (pow, tanh, log1p: <= 1 ulp each) and by CasADi's constant
folding / reordering of a few operations.  Most outputs agree to ~1e-15; the
largest differences (2.4e-13 over several seeds) come from the cancellation in
1 - tanh^2 and 1 +- tanh of the branch blend, whose condition number reaches
~1e3 at the edges of the sampled range.  1e-11 leaves a factor ~40 of headroom,
while a genuine backend mismatch (a numpy ufunc applied to a CasADi object, a
branch taken differently by ``where``, fmax/fmin swapped) gives differences of
order 1e-7 to 1 and fails.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from kinetic_bvp.physics import backend as bk
from kinetic_bvp.physics import boundary as bc
from kinetic_bvp.physics import constitutive as ct
from kinetic_bvp.physics import model as mdl
from kinetic_bvp.physics import rheology as rh

RTOL = 1e-11
N_POINTS = 40


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def _compare(np_vals, ca_vals, what):
    np_vals = np.broadcast_to(np.asarray(np_vals, dtype=float), ca_vals.shape)
    # entries below 1e-3 of the output's largest magnitude are compared in absolute terms
    # (relative to that 1e-3 floor): e.g. the blend weight 0.5 (1 + tanh x) approaches 0 by
    # cancellation, and a 1-ulp difference between numpy's and CasADi's tanh is then a large
    # *relative* difference of a number that only ever enters as an addend of size ~1.
    scale = np.maximum(np.abs(np_vals), np.max(np.abs(np_vals)) * 1e-3 + 1e-300)
    err = np.max(np.abs(ca_vals - np_vals) / scale)
    assert err < RTOL, f"{what}: numpy vs CasADi relative difference {err:.3e}"


def _check(fun, ranges, rng, what, sym=ca.SX):
    """Evaluate fun on numpy arrays and through a CasADi Function of scalar symbols."""
    args_np = [rng.uniform(lo, hi, N_POINTS) for lo, hi in ranges]
    syms = [sym.sym(f"a{i}") for i in range(len(ranges))]
    out_sym = fun(*syms)
    outs_sym = out_sym if isinstance(out_sym, (list, tuple)) else [out_sym]
    assert all(isinstance(o, (ca.SX, ca.MX)) for o in outs_sym), f"{what}: not symbolic"
    f = ca.Function("f", syms, [ca.vertcat(*outs_sym)]).map(N_POINTS)
    ca_vals = np.array(f(*[a.reshape(1, -1) for a in args_np]))
    out_np = fun(*args_np)
    outs_np = out_np if isinstance(out_np, (list, tuple)) else [out_np]
    assert all(not isinstance(o, (ca.SX, ca.MX, ca.DM)) for o in outs_np), f"{what}: numpy path gave CasADi"
    for k, o in enumerate(outs_np):
        _compare(o, ca_vals[k], f"{what}[{k}]")
    return args_np


NU_DIL = (0.02, 0.48)
NU_DEN = (0.49, 0.595)
E = (0.3, 0.98)
T = (0.01, 3.0)


def _N_full(nu, e):
    G = ct.radial_G_carnahan_starling(nu)
    return ct.N_density_flux(nu, G, nu * ct.radial_G_carnahan_starling_derivative(nu) / G, e)


def _N_lead(nu, e):
    G = ct.radial_G_torquato(nu)
    return ct.N_density_flux(nu, G, nu * ct.radial_G_torquato_derivative(nu) / G, e, leading_order=True)


def _eta(nu, e, T):
    G = ct.radial_G_carnahan_starling(nu)
    F = ct.F_factor(G, e)
    p = ct.pressure(nu, G, F, T)
    return [ct.viscosity(p, 1.0, F, T, ct.J_viscosity(G, e)),
            ct.conductivity(p, 1.0, F, T, ct.M_conductivity(G, e)),
            ct.density_flux_coefficient(p, T, F, G, 1.0, nu, _N_full(nu, e)),
            ct.collisional_dissipation(nu, G, 1.0, e, T)]


CASES = [
    ("G Carnahan-Starling and derivative",
     lambda nu: [ct.radial_G_carnahan_starling(nu), ct.radial_G_carnahan_starling_derivative(nu)], [NU_DIL]),
    ("G Torquato and derivative",
     lambda nu: [ct.radial_G_torquato(nu), ct.radial_G_torquato_derivative(nu)], [NU_DEN]),
    ("J, M, F", lambda G, e: [ct.J_viscosity(G, e), ct.M_conductivity(G, e), ct.F_factor(G, e),
                              ct.J_viscosity_dense(e), ct.M_conductivity_dense(e)], [(0.05, 50.0), E]),
    ("N (10) collisional", _N_full, [NU_DIL, E]),
    ("N (10) leading order, dense G", _N_lead, [NU_DEN, E]),
    ("mu, kappa, eta, Gamma (dilute)", _eta, [NU_DIL, E, T]),
    ("effective restitution and (13)",
     lambda e, b, G, T: [ct.effective_restitution(e, b), ct.frictional_dissipation(0.5, G, 1.0, e, b, T)],
     [(0.75, 1.0), (-0.5, 0.6), (0.1, 20.0), T]),
    ("chain lengths (18), (20), (33)",
     lambda c, G, e, r, T: [ct.chain_length_from_shear(1.0, c, G, r, T),
                            ct.chain_length_from_stress_ratio(1.0, c, G, e, ct.J_viscosity_dense(e), r),
                            ct.chain_length_criterion(c, G, e, ct.J_viscosity_dense(e))],
     [(0.2, 1.0), (1.0, 300.0), E, (0.1, 1.0), T]),
    ("dense-core rheology (23)-(28), (44)",
     lambda e, c, G, I: [rh.shear_rate_core(e, c, G), rh.chain_length_core(e, c, G), rh.stress_ratio_core(e, c, G),
                         rh.G_core_from_stress_ratio(e, c, rh.stress_ratio_core(e, c, G)),
                         rh.solid_fraction_core(e, c, rh.stress_ratio_core(e, c, G)),
                         rh.inertial_number_core(e, G, rh.stress_ratio_core(e, c, G)),
                         rh.stress_ratio_from_inertial_number(e, c, I)],
     [E, (0.2, 1.0), (1.0, 300.0), (1e-3, 1.0)]),
    ("base and top conditions (36)-(41)",
     lambda J, F, G, psi, u, T, S, p, Q, th: [
         bc.base_slip_coefficient(J, F, bc.base_B(G), psi), bc.base_h(psi),
         bc.base_dissipation(p, T, 0.6, psi),
         bc.base_slip_residual(u, T, S, p, bc.base_slip_coefficient(J, F, bc.base_B(G), psi)),
         bc.base_energy_residual(S, u, Q, bc.base_dissipation(p, T, 0.6, psi), p, T),
         bc.top_shear_residual(S, p, th), bc.top_energy_flux(p, T, th)],
     [(0.8, 1.0), (0.8, 1.2), (0.5, 20.0), (0.6, 1.4), (0.0, 5.0), T, (0.01, 2.0), (0.01, 2.0), (-1.0, 1.0),
      (0.3, 0.6)]),
    ("backend smooth functions",
     lambda x: [bk.smooth_step(x, 0.01), bk.smooth_step_derivative(x, 0.01), bk.softplus(x, 0.02),
                bk.smooth_step(x, 0.0), bk.softplus(x, 0.0), bk.where(x > 0, x, -2 * x), bk.fabs(x),
                bk.fmin(x, 0.01), bk.exp(x), bk.log1p(x + 1.0), bk.tan(x)],
     [(-0.1, 0.1)]),
]


@pytest.mark.parametrize("what,fun,ranges", CASES, ids=[c[0] for c in CASES])
def test_formulas_numpy_vs_casadi_sx(rng, what, fun, ranges):
    _check(fun, ranges, rng, what)


OPTIONS = [
    mdl.ModelOptions(),
    mdl.ModelOptions(branch_width=0.0, branch_blend="piecewise"),
    mdl.ModelOptions(chain_rule="printed", chain_width=0.0, eta_dense="gd99", base_dense="full"),
    mdl.ModelOptions(eta_dense="zero", branch_width=0.02, chain_width=0.05),
]


def _model_points(rng, n):
    x = np.array([rng.uniform(0.02, 2.0, n), rng.uniform(0.0, 10.0, n), rng.uniform(0.05, 0.595, n),
                  rng.uniform(-1.0, 1.0, n), rng.uniform(0.01, 2.0, n), rng.uniform(0.0, 10.0, n)])
    th = np.array([np.radians(rng.uniform(20, 30, n)), rng.uniform(2, 30, n), rng.uniform(0.4, 0.95, n),
                   rng.uniform(0.3, 0.7, n), rng.uniform(0.8, 1.3, n), 0.037 + 0 * x[0], 1.0 + 0 * x[0]])
    # make sure both sides of the switch and the blend are sampled
    x[2, :6] = [0.30, 0.4899, 0.49, 0.4901, 0.52, 0.59]
    return x, th


def _model_outputs(x, th, opts):
    dx, m = mdl.rhs_y(x, th, opts)
    fields = [m.p, m.phi, m.dphi_dnu, m.mu, m.kappa, m.eta, m.gamma, m.L, m.G, m.blend, m.J, m.F, m.B]
    return list(dx) + fields + list(mdl.base_residuals(x, th, opts)) + list(mdl.top_residuals(x, th, opts))


@pytest.mark.parametrize("sym", [ca.SX, ca.MX], ids=["SX", "MX"])
@pytest.mark.parametrize("opts", OPTIONS, ids=["default", "sharp-piecewise", "printed-gd99-full", "eta0"])
def test_model_numpy_vs_casadi(rng, opts, sym):
    x_np, th_np = _model_points(rng, N_POINTS)
    xs, ths = sym.sym("x", 6), sym.sym("th", 7)
    outs = [o if isinstance(o, (ca.SX, ca.MX)) else sym(o) for o in _model_outputs(xs, ths, opts)]
    f = ca.Function("model", [xs, ths], [ca.vertcat(*outs)]).map(N_POINTS)
    ca_vals = np.array(f(x_np, th_np))
    outs_np = _model_outputs(x_np, th_np, opts)
    assert len(outs_np) == ca_vals.shape[0]
    for k, o in enumerate(outs_np):
        assert not isinstance(o, (ca.SX, ca.MX, ca.DM))
        _compare(o, ca_vals[k], f"model output {k}")


def test_casadi_dm_inputs_give_numpy_numbers(rng):
    """DM inputs take the CasADi path and still give the numpy numbers."""
    x_all, th_all = _model_points(rng, 8)
    x_np, th_np = x_all[:, 7], th_all[:, 7]
    opts = mdl.ModelOptions()
    dx_dm, _ = mdl.rhs_y(ca.DM(x_np), ca.DM(th_np), opts)
    dx_np, _ = mdl.rhs_y(x_np, th_np, opts)
    for a, b in zip(dx_dm, dx_np):
        assert isinstance(a, ca.DM) or np.isscalar(a)
        _compare(np.atleast_1d(b), np.atleast_1d(np.array(a, dtype=float).ravel()), "rhs_y on DM")


def test_dispatch_types():
    s = ca.SX.sym("s")
    assert bk.is_symbolic(s) and bk.is_symbolic(1.0, ca.MX.sym("m")) and bk.is_symbolic(ca.DM(1.0))
    assert not bk.is_symbolic(1.0, np.ones(3))
    assert isinstance(bk.sqrt(s), ca.SX)
    assert isinstance(bk.sqrt(np.ones(2)), np.ndarray)
    assert isinstance(bk.where(s > 0, s, 0.0), ca.SX)
    # a numpy ufunc is never applied to a CasADi object (the point of the backend)
    assert isinstance(ct.effective_restitution(s, 0.25), ca.SX)
    assert isinstance(rh.stress_ratio_core(s, 0.5, 3.0), ca.SX)
    assert math.isclose(float(ca.Function("f", [s], [bk.softplus(s, 0.0)])(-1.0)), 0.0)


def test_sharp_step_is_one_from_zero_on_in_both_backends():
    """width = 0: the Heaviside step with H(0) = 1 (x >= 0), on numpy and on CasADi."""
    from kinetic_bvp.physics import backend as bk
    x = np.array([-1.0, -1e-300, 0.0, 1e-300, 2.0])
    want = np.array([0.0, 0.0, 1.0, 1.0, 1.0])
    with np.errstate(all="raise"):                    # no 0/0 on the way
        assert np.array_equal(bk.smooth_step(x, 0), want)
    xs = ca.SX.sym("x")
    f = ca.Function("f", [xs], [bk.smooth_step(xs, 0)])
    assert np.array_equal([float(f(v)) for v in x], want)
    assert np.array_equal(bk.smooth_step_derivative(x, 0), 0 * x)


def test_dual_functions_carry_the_numpy_name():
    from kinetic_bvp.physics import backend as bk
    for name in ("sqrt", "exp", "log", "log1p", "tanh", "cos", "sin", "tan"):
        f = getattr(bk, name)
        assert f.__name__ == name and name in f.__doc__ and "CasADi" in f.__doc__


def test_softplus_is_max_at_width_zero_and_the_log_form_otherwise():
    from kinetic_bvp.physics import backend as bk
    x = np.array([-30.0, -1.0, 0.0, 0.5, 30.0])
    with np.errstate(divide="raise", invalid="raise"):     # no 0/0 or -|0|/0 at width 0
        assert np.array_equal(bk.softplus(x, 0), np.maximum(x, 0))
        for w in (1.0, 0.02):
            assert np.allclose(bk.softplus(x, w), w * np.logaddexp(0, x / w), rtol=1e-14, atol=0)
