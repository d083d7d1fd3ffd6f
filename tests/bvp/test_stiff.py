"""The generic collocation driver (kinetic_bvp.bvp.driver) on singularly perturbed problems of Cash's
BVP test set with exact solutions: the error against the exact solution is below the requested
tolerance, and the solver's own estimate brackets it.

Error measure (docstring of kinetic_bvp.bvp.driver): per mesh interval and state,
max |y_h - y| / (1 + max |y|), at 9 points of every interval, all states; the largest of these.
The bracket: the estimate is |y_h - y_h/2| * 16/15 (K = 3) for the returned coarse solution y_h;
if the halved-mesh solution's error is 1/16 of y_h's (the asymptotic rate 2^(K+1)), est/true lies
between 1 and 17/15 = 1.13.  Measured on the 15 cases at tol = 1e-6: 1.01-1.07.  Asserted, with
margin: 2/3 <= est/true <= 1.5, and true <= tol.
"""
import math

import numpy as np
import pytest

from kinetic_bvp.bvp.problem import BVP
from kinetic_bvp.bvp.driver import solve_generic
from kinetic_bvp.bvp.mesh import limit_ratio, monitor
from kinetic_bvp.bvp.problems import BURGERS_SHOCK, PROBLEMS
from kinetic_bvp.bvp.result import GenericResult

TOL = 1e-6
EPS = (1e-2, 1e-3, 1e-4)
BRACKET = (2.0 / 3.0, 1.5)

_cache: dict = {}


def solved(name, eps, tol=TOL, **kw) -> GenericResult:
    key = (name, eps, tol, tuple(sorted(kw.items())))
    if key not in _cache:
        pb = BURGERS_SHOCK if name == BURGERS_SHOCK.name else PROBLEMS[name]
        _cache[key] = pb.solve(eps, tol, **kw)
    return _cache[key]


@pytest.mark.parametrize("eps", EPS)
@pytest.mark.parametrize("name", list(PROBLEMS))
def test_error_below_tolerance_and_estimate_brackets_it(name, eps):
    pb = PROBLEMS[name]
    res = solved(name, eps)
    assert res.status == 0, res.message
    assert res.theta[0] == eps
    true = pb.true_error(res)
    assert true <= TOL, (true, res.error_estimate)
    ratio = res.error_estimate / true
    assert BRACKET[0] <= ratio <= BRACKET[1], (true, res.error_estimate)
    # the extrapolation's premise: the halved-mesh solution is much better (16x asymptotically)
    assert pb.true_error(res, fun=res.fine) <= true / 4
    # the algebraic part of the estimate is negligible on these well-conditioned problems
    assert res.algebraic_error < 1e-3 * TOL
    # and the layers are resolved with a few hundred intervals at most, nearly independent of eps
    assert res.n_intervals <= 400


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_loose_tolerance(name):
    pb = PROBLEMS[name]
    res = solved(name, 1e-4, tol=1e-4)
    assert res.status == 0, res.message
    true = pb.true_error(res)
    assert true <= 1e-4
    assert BRACKET[0] <= res.error_estimate / true <= BRACKET[1]


@pytest.mark.parametrize("degree", [2, 4])
@pytest.mark.parametrize("name", ["T6_turning_point", "T20_corner_layer"])
def test_other_degrees(name, degree):
    # the factor 1/(1 - 2^-(K+1)) follows K: 8/7 for K = 2, 32/31 for K = 4
    pb = PROBLEMS[name]
    res = solved(name, 1e-4, degree=degree)
    assert res.status == 0, res.message
    true = pb.true_error(res)
    assert true <= TOL
    assert BRACKET[0] <= res.error_estimate / true <= BRACKET[1]


def test_chained_continuation_reuses_the_previous_solution():
    # eps = 1e-2 -> 1e-3 -> 1e-4, each from the last result (its theta is the start)
    pb = PROBLEMS["T20_corner_layer"]
    res = None
    for eps in EPS:
        res = pb.solve(eps, TOL, guess=res)
        assert res.status == 0, res.message
        assert pb.true_error(res) <= TOL
        assert res.continuation_steps <= 3


LAYERS = {"T2_boundary_layer": (1.0, 1), "T6_turning_point": (0.0, 0.5), "T9_interior_peak": (0.0, 0.5),
          "T20_corner_layer": (0.745, 1), "T21_nonlinear_boundary_layer": (0.0, 0.5)}   # x, width eps^q


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_exact_solutions_solve_the_bvp(name):
    # the transcription check: the BVP's own f (CasADi, as the solver sees it) at the exact
    # states equals their t-derivative (6th-order central differences with steps of 1/1000 of
    # the layer width, at points across the domain and the layer), and the boundary conditions
    # hold at the exact end values
    pb = PROBLEMS[name]
    centre, q = LAYERS[name]
    for eps in (1e-2, 1e-4):
        width = eps ** q
        x = centre + width * np.linspace(-5, 5, 41)
        x = x[(x > pb.a + 0.01 * width) & (x < pb.b - 0.01 * width)]
        t = np.concatenate([np.linspace(0.01, 0.99, 41), (x - pb.a) / (pb.b - pb.a)])
        d = 1e-3 * width / (pb.b - pb.a)
        c = [(-3, -1 / 60), (-2, 3 / 20), (-1, -3 / 4), (1, 3 / 4), (2, -3 / 20), (3, 1 / 60)]
        deriv = sum(w * pb.exact(t + k * d, eps) for k, w in c) / d
        f = np.array(pb.bvp.rhs(pb.exact(t, eps), np.zeros(0), [eps]))
        rel = np.abs(deriv - f) / (1 + np.abs(f))
        assert rel.max() < 1e-6, (name, eps, rel.max())      # round-off of the differences: ~2e-7
        ga = np.array(pb.bvp.bca(pb.exact(np.array([0.0]), eps)[:, 0], np.zeros(0), [eps])).ravel()
        gb = np.array(pb.bvp.bcb(pb.exact(np.array([1.0]), eps)[:, 0], np.zeros(0), [eps])).ravel()
        assert np.max(np.abs(np.concatenate([ga, gb]))) < 1e-12


def test_unknown_parameter():
    # y'' + lam y = 0, y(0) = 0, y'(0) = 1, y(1) = 0: lam = pi^2, y = sin(pi t)/pi
    bvp = BVP(n_x=2, n_p=1, n_theta=1, f=lambda x, p, th: [x[1], -p[0] * x[0]],
              bc_a=lambda x, p, th: [x[0], x[1] - 1.0], bc_b=lambda x, p, th: [x[0]])
    res = solve_generic(bvp, lambda t: np.vstack([np.sin(3 * t) / 3, np.cos(3 * t)]), 1e-8, [0.0],
                        p_guess=[9.0], n_intervals=8)
    assert res.status == 0, res.message
    assert abs(res.p[0] - math.pi ** 2) < 1e-8
    t = np.linspace(0, 1, 201)
    exact = np.vstack([np.sin(math.pi * t) / math.pi, np.cos(math.pi * t)])
    assert np.max(np.abs(res.fun(t) - exact) / (1 + np.abs(exact))) <= 1e-8


# ---------------------------------------------------------------------------
# failures are reported, never presented as converged
# ---------------------------------------------------------------------------
def test_mesh_limit_is_status_1():
    res = PROBLEMS["T2_boundary_layer"].solve(1e-4, TOL, max_intervals=40)
    assert res.status == 1 and "max_intervals 40" in res.message
    assert res.fun is not None and res.error_estimate > TOL


def test_continuation_limit_is_status_3():
    res = PROBLEMS["T20_corner_layer"].solve(1e-4, TOL, max_steps=1)
    assert res.status == 3 and "1 steps used" in res.message
    assert res.theta[0] == pytest.approx(1e-2)       # one decade, the first step
    assert res.fun is not None


def test_unsolvable_start_is_status_2():
    pb = PROBLEMS["T21_nonlinear_boundary_layer"]
    res = solve_generic(pb.bvp, lambda t: np.full((3, len(t)), np.nan), TOL, [1e-2])
    assert res.status == 2 and res.fun is None
    assert "non-finite residual" in res.message


@pytest.mark.parametrize("eps", [0.05, 0.01])
def test_supersensitive_shock_is_flagged(eps):
    # eps y'' = y y' with antisymmetric data: the shock position is set by exp(-1/(2 eps)) terms,
    # the Jacobian is nearly singular and the halved mesh repeats the coarse mesh's shifted shock,
    # so the extrapolated estimate alone would report success (it did: estimate 8e-15, true
    # error 1e-4 at eps = 0.05).  The next Newton correction J^-1 g exposes it (status 5), or Newton
    # fails outright on the halved mesh (status 2; with the collocation rows scaled by 1/h, the
    # residual test sees the round-off floor of the ill-conditioned system); either way, not status 0.
    res = solved(BURGERS_SHOCK.name, eps)
    true = BURGERS_SHOCK.true_error(res) if res.fun is not None else math.inf
    assert res.status in (2, 5), (res.status, res.message, true)
    assert true > TOL
    if res.status == 5:
        # the flag's reason: the next Newton correction exceeds the tolerance (its size depends on
        # the linear solver's round-off in this nearly singular system: 1.2e-5 with LU, 1.4e-6
        # with QR, against a true error of 2.9e-5)
        assert TOL < res.algebraic_error <= 10 * true, (res.algebraic_error, true)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(PROBLEMS))
def test_radau_never_fails_silently(name):
    # Radau IIA loses growing modes on intervals with h lambda >> 1 (module docstring): on T2, T6
    # and T20 it fails at eps = 1e-4.  Whatever it does, a status-0 result must be accurate.
    pb = PROBLEMS[name]
    res = solved(name, 1e-4, scheme="radau")
    if res.status == 0:
        true = pb.true_error(res)
        assert true <= TOL and BRACKET[0] <= res.error_estimate / true <= BRACKET[1]
    else:
        assert res.message and "legendre" in res.message


def test_mesh_helpers():
    m = limit_ratio(np.array([0.0, 0.001, 1.0]), 2.0)
    h = np.diff(m)
    assert np.all(h[1:] <= 2 * h[:-1] + 1e-15) and np.all(h[:-1] <= 2 * h[1:] + 1e-15)
    assert m[0] == 0.0 and m[-1] == 1.0
    # de Boor's monitor is largest in the layer
    res = solved("T2_boundary_layer", 1e-3)
    rho = monitor(res.fun)
    assert res.fun.mesh[np.argmax(rho)] > 0.99
