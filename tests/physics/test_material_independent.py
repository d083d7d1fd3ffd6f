"""The blended material functions of ``model.material_functions`` against an independent
transcription (issue 17: mutation survivors in model.py).

Source of every expected value: the printed relations (2)-(11), (15)-(16), (20), (33) and the
branch rule at nu = 0.49, typed again as sympy expressions in ``tests/_independent.py`` (which
does not import the package), with NOTES.md's readings (eta in the dense branch to leading order
in G; F and B without their 1/G terms in the dense branch unless ``base_dense = "full"``).
``test_derivations`` checks the constitutive relations one by one and ``test_backend`` checks that
numpy and CasADi agree; neither checks how ``material_functions`` wires them together, for
example which G, which diameter or which N each branch gets.

States are drawn on both branches and across the blend (0.47 < nu < 0.51, where both weigh),
with temperatures and stresses that put the chain-length rule on both sides of its switch.

Tolerance ``RTOL = 1e-10``: the same closed forms evaluated in double precision two ways (sympy's
lambdify with cse against the package's own arithmetic), ~1e2 operations on numbers whose
magnitudes span G up to ~1e2 near nu = 0.6 (relative rounding ~1e-14); a wrong coefficient, a
wrong G or a dropped term moves a value by > 1e-3.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import sympy as sp

import _independent as ind
from kinetic_bvp.physics import model as mdl

RTOL = 1e-10
KEYS = ("p", "phi", "dphi", "mu", "kappa", "eta", "gamma", "L", "J", "F", "B", "s")
FIELD = {"dphi": "dphi_dnu", "s": "blend"}          # MaterialState's names for two keys


def _states(rng, e, c, n=400):
    """nu on both branches and across the blend, T over 4.5 decades, S/p from 0.05 to 1."""
    nu = np.concatenate([rng.uniform(0.05, 0.47, n // 4), rng.uniform(0.47, 0.51, n // 4),
                         rng.uniform(0.51, 0.595, n // 2)])
    T = 10.0 ** rng.uniform(-4, 0.5, nu.size)
    p = ind.numeric_model()["mat_np"](nu, T, 0 * nu, e, c)["p"]
    return nu, T, rng.uniform(0.05, 1.0, nu.size) * p


def _compare(got, want, nu, key, scale=None):
    """max |got - want| / scale < RTOL, scale = |want| unless given."""
    got = np.broadcast_to(np.asarray(got, float), nu.shape)
    want = np.asarray(want, float)
    scale = np.maximum(np.abs(want) if scale is None else np.abs(scale), 1e-300)
    err = np.abs(got - want) / scale
    worst = int(np.argmax(err))
    assert err[worst] < RTOL, (f"{key}: relative error {err[worst]:.2e} at nu = {nu[worst]:.4f} "
                               f"(package {got[worst]:.12g}, independent {want[worst]:.12g})")


@pytest.mark.parametrize("base_dense", ["leading", "full"])
@pytest.mark.parametrize("e,c", [(0.3, 0.5), (0.6, 0.5), (0.9, 0.2)])
def test_material_functions_match_the_independent_transcription(base_dense, e, c):
    rng = np.random.default_rng(int(100 * e + 10 * c))
    nu, T, S = _states(rng, e, c)
    want = ind.numeric_model(base_dense)["mat_np"](nu, T, S, e, c)
    got = mdl.material_functions(nu, T, S, e, c, ind.smoothed_options(base_dense=base_dense))
    for k in KEYS:
        _compare(getattr(got, FIELD.get(k, k)), want[k], nu, k)
    # the blended G: Carnahan-Starling below the switch, Torquato above
    _compare(got.G, want["Gd"] + want["s"] * (want["Gt"] - want["Gd"]), nu, "G")


def test_both_sides_of_the_chain_length_switch_are_sampled():
    """The comparison above means something for L only if L = d and L > d both occur."""
    nu, T, S = _states(np.random.default_rng(3), 0.6, 0.5)
    L = ind.numeric_model()["mat_np"](nu, T, S, 0.6, 0.5)["L"]
    dense = nu > 0.52
    assert np.any(L[dense] < 1.02) and np.any(L[dense] > 2.0)


def _eta_dense_branch(variant, nu, T, e):
    """eta of the dense branch, eq. (9) with N of eq. (10) (as corrected in NOTES.md) and the
    Torquato G: to leading order in G (the default), as it stands (GD99), or zero."""
    n, TT = sp.symbols("n T", positive=True)
    if variant == "zero":
        return np.zeros_like(nu)
    Gt = ind.G_dense(n)
    pt = 4 * n * Gt * ind.F_DENSE * TT
    expr = ind.eta_eq9(pt, ind.F_DENSE, Gt, n, ind.N_eq10(n, Gt, leading=(variant == "leading")), TT)
    expr = expr.subs(ind.nu, n).subs(ind.T, TT).subs(ind.e, e)
    return sp.lambdify((n, TT), expr, "numpy")(nu, T)


@pytest.mark.parametrize("variant", ["leading", "gd99", "zero"])
def test_eta_dense_options(variant):
    """In the dense branch eta is the dense branch's own, blended with the collisional one by the
    same s (NOTES.md offers three readings of the dense eta; each differs from the default there
    by more than 0.1 %, so each is seen)."""
    nu = np.linspace(0.56, 0.595, 15)
    T = np.full_like(nu, 0.02)
    e = 0.6
    S = 0.3 * 4 * nu * T
    got = mdl.material_functions(nu, T, S, e, 0.5, ind.smoothed_options(eta_dense=variant))
    m = ind.numeric_model()["mat_np"](nu, T, S, e, 0.5)      # eta blended with the leading form
    dense, lead = _eta_dense_branch(variant, nu, T, e), _eta_dense_branch("leading", nu, T, e)
    want = m["eta"] + m["s"] * (dense - lead)                 # the same blend with this variant
    # relative to the default eta: for "zero" only (1 - s) eta_collisional ~ 1e-6 eta is left,
    # computed here as a difference of O(eta) terms
    _compare(got.eta, want, nu, f"eta ({variant})", scale=m["eta"])
    if variant != "leading":   # each reading differs from the default here (else this is vacuous)
        assert np.min(np.abs(want / m["eta"] - 1)) > 1e-3


@pytest.mark.parametrize("key,value", [("branch_blend", "smooth"), ("chain_rule", "min")])
def test_unknown_structural_option_is_refused_by_name(key, value):
    opts = ind.smoothed_options(**{key: value})
    nu = np.array([0.55])
    with pytest.raises(ValueError, match=f"{key} must be .* not '{value}'"):
        mdl.material_functions(nu, nu * 0 + 0.1, nu * 0 + 0.1, 0.6, 0.5, opts)


def test_model_options_are_immutable_and_hashable():
    """Options identify a built model (one NLP per structural choice): they must not change
    after the model is built, and equal options must hash equal."""
    a, b = ind.smoothed_options(), ind.smoothed_options()
    assert a == b and hash(a) == hash(b)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.branch_width = 0.0


def test_printed_chain_length_rule_of_eq33():
    """chain_rule = "printed": L = d if 15 (1 - e^2) c^2 G^2/3/(8J) <= 1, else
    L = d (5 pi^1/2/(8J)) (1 + e) c G^1/3 S/p (the text after (33)), the switch smoothed over
    the package's chain_width (ind.CHAIN_WIDTH, 0.02) and L blended with d below the branch switch.
    Small c and strongly inelastic grains put the criterion on both sides of 1."""
    nu_, T_, S_, e_, c_ = ind.nu, ind.T, ind.S, ind.e, ind.c
    m = ind.material()
    Gt = ind.G_dense(nu_)
    crit = 15 * (1 - e_ ** 2) * c_ ** 2 * Gt ** sp.Rational(2, 3) / (8 * ind.J_DENSE)
    L20 = 5 * ind.SQPI / (8 * ind.J_DENSE) * (1 + e_) * c_ * Gt ** sp.Rational(1, 3) * S_ / m["p"]
    L = 1 + ind.smooth_step(crit - 1, ind.CHAIN_WIDTH) * (L20 - 1)
    expr = 1 + m["s"] * (L - 1)
    f = sp.lambdify((nu_, T_, S_, e_, c_), expr, "numpy")
    rng = np.random.default_rng(33)
    crits = []
    for e, c in [(0.2, 0.6), (0.6, 0.3), (0.9, 0.1)]:
        nu, T, S = _states(rng, e, c)
        got = mdl.material_functions(nu, T, S, e, c, ind.smoothed_options(chain_rule="printed")).L
        _compare(got, f(nu, T, S, e, c), nu, f"L printed (e = {e}, c = {c})")
        crits.append(sp.lambdify((nu_, e_, c_), crit, "numpy")(nu[nu > 0.52], e, c))
    crits = np.concatenate(crits)                 # both sides of the switch occur
    assert np.any(crits < 0.9) and np.any(crits > 1.1)
