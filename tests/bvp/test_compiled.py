"""Compiled evaluation (issue 16): the generated-C kernels agree with CasADi's virtual machine,
the cache is keyed, checked and rebuilt, and without a compiler the VM answers (one line says so).

Each test has its own cache folder (KINETIC_BVP_CACHE_DIR) and its own problem object, so kernels
are built fresh; the problem is Bratu's (2 states), whose kernels compile in a fraction of a second.
"""
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from kinetic_bvp.bvp import compiled as cp
from kinetic_bvp.bvp.collocation import Collocation
from kinetic_bvp.bvp.mesh import MeshFunction, mesh_nodes
from kinetic_bvp.bvp.newton import Workspace
from kinetic_bvp.bvp.problem import BVP
from kinetic_bvp.bvp.verify import reintegration_mismatch, rk4_step_function

needs_cc = pytest.mark.skipif(cp.compiler() is None, reason="no C compiler on this machine")


def _bratu(name="bratu"):
    return BVP(n_x=2, n_p=0, n_theta=1, f=lambda x, p, th: ca.vertcat(x[1], -th[0] * ca.exp(x[0])),
               bc_a=lambda x, p, th: [x[0]], bc_b=lambda x, p, th: [x[0]], name=name)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(cp.ENV_DIR, str(tmp_path / "cache"))
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(cp, "_notices", set())
    return tmp_path / "cache"


def _solve(ws, lam=1.0, n=20):
    mesh = np.linspace(0.0, 1.0, n + 1)
    start = MeshFunction(mesh, ws.collocation(n).tau, np.zeros((2, n * (ws.degree + 1))), np.zeros(2))
    return ws.solve_on_mesh([lam], mesh, start, [])


@needs_cc
def test_sync_mode_compiles_and_gives_the_vm_numbers(cache, monkeypatch):
    """The compiled g, Jacobian and dg/dtheta equal the VM's at a point (to rounding), the kernels
    land in the cache folder, and a Newton solve on them converges to the VM solve's answer.
    Catches a wrong argument order or sparsity in the compiled graphs."""
    monkeypatch.setenv(cp.ENV_MODE, "sync")
    col = Collocation(_bratu(), 12, 3, "legendre")
    assert col.compiled
    g, jac, dth = col.numeric()
    assert g is not col.g_fun
    rng = np.random.default_rng(1)
    w = rng.uniform(-1, 1, col.n_w)
    P = col.parameters([2.0], np.full(12, 1 / 12), [1.0, 1.0], [])
    np.testing.assert_allclose(np.array(g(w, P)), np.array(col.g_fun(w, P)), rtol=1e-13, atol=1e-13)
    Jc, gc = jac(w, P)
    Jv, gv = col.jac_g_fun()(w, P)
    assert Jc.sparsity() == Jv.sparsity()
    np.testing.assert_allclose(np.array(Jc.nonzeros()), np.array(Jv.nonzeros()), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(np.array(dth(w, P)), np.array(col.theta_jacobian()(w, P)), rtol=1e-13, atol=1e-13)
    names = sorted(p.name.split("-")[0] for p in cache.iterdir())
    assert {"interval", "interval_jac", "interval_dtheta"} <= set(names), names
    # the solve on compiled kernels and on the VM
    ws_c = Workspace(_bratu("c"), 3)
    fun_c, _, info_c = _solve(ws_c)
    monkeypatch.setenv(cp.ENV_MODE, "off")
    ws_v = Workspace(_bratu("v"), 3)
    fun_v, _, info_v = _solve(ws_v)
    assert info_c["success"] and info_v["success"]
    assert ws_c.collocation(20).compiled and not ws_v.collocation(20).compiled
    np.testing.assert_allclose(fun_c.node_values(), fun_v.node_values(), rtol=0, atol=1e-12)


@needs_cc
@pytest.mark.parametrize("damage", ["corrupt", "stale"])
def test_a_corrupt_or_stale_cache_entry_is_rebuilt(cache, monkeypatch, damage):
    """A truncated library (dlopen fails), or a library of another formula exporting this kernel's
    name (the check against the VM at load fails), is deleted, rebuilt and then used; one line says so."""
    monkeypatch.setenv(cp.ENV_MODE, "sync")
    k = cp.Kernel(_bratu().rhs)
    assert k.compiled and k.path.exists()
    path = k.path
    # the damaged file replaces the entry (a new file, as another process would leave it: writing
    # into the library this process has loaded would corrupt its mapped code)
    tmp = path.with_suffix(".damaged")
    if damage == "corrupt":
        tmp.write_bytes(path.read_bytes()[:100])
    else:
        # a valid library exporting the same name, of another formula (the factor 2)
        other = BVP(n_x=2, n_p=0, n_theta=1, f=lambda x, p, th: ca.vertcat(x[1], -2 * th[0] * ca.exp(x[0])),
                    bc_a=lambda x, p, th: [x[0]], bc_b=lambda x, p, th: [x[0]], name="other")
        shutil.copyfile(cp.Kernel(other.rhs).path, tmp)
    os.replace(tmp, path)
    # a new process (this one has the library loaded: dlopen would hand back the loaded copy)
    code = ("import numpy as np, sys; sys.path.insert(0, %r); from test_compiled import _bratu, cp; "
            "k = cp.Kernel(_bratu().rhs); x = np.array([[0.3, -0.2], [0.1, 0.5]]); "
            "print(k.compiled, float(np.abs(np.array(k(x, np.zeros(0), [1.5])) - np.array(k.vm(x, np.zeros(0), [1.5]))).max()))"
            % str(Path(__file__).parent))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=os.environ.copy())
    assert r.returncode == 0, r.stderr
    assert "stale or corrupt" in r.stderr and path.name in r.stderr, r.stderr
    compiled, diff = r.stdout.split()
    assert compiled == "True" and float(diff) == 0.0
    assert path.exists() and path.stat().st_size > 1000       # rebuilt


def test_without_a_compiler_the_vm_answers_and_says_so_once(cache, monkeypatch, capsys):
    """CC pointing nowhere: the kernels stay on the VM, a solve still converges, one line on stderr,
    and nothing is written to the cache."""
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.setenv(cp.ENV_MODE, "sync")
    ws = Workspace(_bratu(), 3)
    _, _, info = _solve(ws)
    _, _, info2 = _solve(Workspace(_bratu("again"), 3))
    err = capsys.readouterr().err
    assert info["success"] and info2["success"]
    assert not ws.collocation(20).compiled
    assert err.count("no C compiler found") == 1, err
    assert not cache.exists() or not any(cache.iterdir())


@needs_cc
def test_auto_mode_compiles_in_the_background_after_the_vm_time_budget(cache, monkeypatch):
    """Mode auto: nothing is compiled before the group has spent KINETIC_BVP_COMPILE_AFTER seconds on
    the VM; then a detached job compiles, and the next evaluations switch to it (same answer)."""
    monkeypatch.setenv(cp.ENV_MODE, "auto")
    monkeypatch.setenv(cp.ENV_AFTER, "1e9")
    ws = Workspace(_bratu(), 3)
    fun0, _, info = _solve(ws)
    assert info["success"] and not ws.collocation(20).compiled
    assert not cache.exists() or not any(cache.glob("*.so"))
    group = ws.bvp.kernels
    monkeypatch.setenv(cp.ENV_AFTER, "0")
    group.spent(0.0)                       # the budget is passed: the job starts
    assert group.wait(120.0), [(k.name, k.compiled) for k in group.kernels.values()]
    fun1, _, info1 = _solve(ws)
    assert info1["success"] and ws.collocation(20).compiled
    np.testing.assert_allclose(fun1.node_values(), fun0.node_values(), rtol=0, atol=1e-12)
    assert not list(cache.glob("*.c")) and not list(cache.glob("job.*"))      # the job cleaned up


def test_off_mode_writes_nothing_and_bad_settings_are_named(cache, monkeypatch):
    monkeypatch.setenv(cp.ENV_MODE, "off")
    ws = Workspace(_bratu(), 3)
    assert _solve(ws)[2]["success"] and not ws.collocation(20).compiled
    assert not cache.exists()
    monkeypatch.setenv(cp.ENV_MODE, "fast")
    with pytest.raises(ValueError, match="KINETIC_BVP_COMPILE='fast'.*auto, sync, off"):
        cp.Kernel(_bratu("x").rhs)
    monkeypatch.setenv(cp.ENV_MODE, "auto")
    monkeypatch.setenv(cp.ENV_AFTER, "-1")
    with pytest.raises(ValueError, match="KINETIC_BVP_COMPILE_AFTER='-1'"):
        ws.bvp.kernels.spent(1.0)


@pytest.mark.parametrize("mode", ["off", pytest.param("sync", marks=needs_cc)])
def test_rk4_steps_are_classical_rk4(cache, monkeypatch, mode):
    """The repeated one-step kernel against RK4 written out in numpy on y' = -y, y'' = ... (a linear
    system): the same numbers, and RK4's fourth order (error ratio 16 when the substeps double).
    Catches a wrong step length (h instead of h / substeps) or a missing stage."""
    monkeypatch.setenv(cp.ENV_MODE, mode)
    bvp = BVP(n_x=2, n_p=0, n_theta=1, f=lambda x, p, th: ca.vertcat(x[1], -th[0] * x[0]),
              bc_a=lambda x, p, th: [x[0]], bc_b=lambda x, p, th: [x[1]], name=f"osc_{mode}")
    x0 = np.array([[1.0, 0.5], [0.0, 1.0]])
    h = np.array([[0.7, 0.3]])
    errs = []
    for n in (4, 8):
        out = np.array(rk4_step_function(bvp, n)(x0, h, np.zeros(0), [4.0]))
        exact = np.empty_like(x0)
        for i in range(2):
            c, s = math.cos(2 * h[0, i]), math.sin(2 * h[0, i])
            exact[:, i] = [c * x0[0, i] + s / 2 * x0[1, i], -2 * s * x0[0, i] + c * x0[1, i]]
        errs.append(np.abs(out - exact).max())
    assert 13 < errs[0] / errs[1] < 19, errs


@needs_cc
def test_the_incline_kernels_compile_to_the_vm_bits(cache, monkeypatch):
    """The incline's own one-interval Jacobian (smoothed model, 6 states, degree 3) and right-hand
    side, compiled, against the VM at random inputs: equal to the last bit (gcc -O1 without
    -ffast-math evaluates the same operations in the same order)."""
    from kinetic_bvp.physics.model import ModelOptions
    from kinetic_bvp.scenes.incline import problem as inc
    from kinetic_bvp.bvp.collocation import interval_kernels
    monkeypatch.setenv(cp.ENV_MODE, "sync")
    bvp = inc.make_bvp(ModelOptions(branch_width=0.01, chain_width=0.02), True)
    kern = interval_kernels(bvp, 3, "legendre")
    rhs = bvp.rhs_kernel()
    rng = np.random.default_rng(7)
    for k in (kern.jac, kern.interval, rhs):
        assert k.compiled, k.name
        for _ in range(3):
            args = [rng.uniform(0.2, 2.0, k.vm.size_in(i)) for i in range(k.vm.n_in())]
            for a, b in zip(k.function().call(args), k.vm.call(args)):
                assert np.array_equal(np.array(a.nonzeros()), np.array(b.nonzeros()), equal_nan=True), k.name
