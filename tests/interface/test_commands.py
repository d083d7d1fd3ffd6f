"""The README's main jobs through the command line (issue 17, item 5): ``figures`` on a reduced
configs folder, ``jacobian`` and ``sweep``, their tables checked against independent solves and
closed forms.

Tolerance of H and U against an independent solve (``solve_case``: a cold start, where the
commands warm-start along hold-up): both are verified solutions of the same discrete problem
family, refined until the defect is below ``numerics.defect_tol`` = 1e-3, which docs/benchmarks.md
(section 4) measures to give H and U within 1e-6 of the mesh-converged values; two such solutions
differ by at most 2e-6 (relative).  They usually agree to 1e-11 (the meshes end up the same).
"""
import csv
import json
import math
from pathlib import Path

import pytest
import yaml

from kinetic_bvp import solve_case
from kinetic_bvp.scenes.incline.solution import Solution
from kinetic_bvp.scenes.incline.solver import InclineSolver

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"
REL = 2e-6                                    # see the module docstring
PNG = b"\x89PNG\r\n\x1a\n"


def strict_json(path):
    def refuse(const):
        raise ValueError(f"{path}: non-standard JSON constant {const}")
    return json.loads(Path(path).read_text(), parse_constant=refuse)


def table(path):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return rows


def num(text):
    return float(text) if text not in ("", "nan", "None") else math.nan


def png(path, min_bytes=10000):
    p = Path(path)
    assert p.read_bytes()[:8] == PNG and p.stat().st_size > min_bytes, p


# ---------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------
HOLDUPS = {"fig1_22deg": [3, 10], "fig1_25deg": [4, 10, 16]}
# Fig. 3 material of the reduced folder: not the paper's (0.25, 0.40), so that a figures command
# that ignored heap_fig3.yaml would draw other depths
MU_W, ALPHA = 0.30, 0.38


def _reduced_configs(folder: Path):
    folder.mkdir()
    for name, h in HOLDUPS.items():
        d = yaml.safe_load((CONFIGS / f"{name}.yaml").read_text())
        d["holdup"] = h
        (folder / f"{name}.yaml").write_text(yaml.safe_dump(d))
    hp = yaml.safe_load((CONFIGS / "heap_fig3.yaml").read_text())
    hp.update(sidewall_friction=MU_W, yield_ratio=ALPHA)
    (folder / "heap_fig3.yaml").write_text(yaml.safe_dump(hp))
    return folder


@pytest.mark.slow
def test_figures_on_a_reduced_configs_folder(cli, tmp_path):
    cfgdir = _reduced_configs(tmp_path / "configs")
    out = tmp_path / "out"
    rc, o, err = cli("figures", "-o", out, "--configs", cfgdir)
    assert rc == 0, o + err
    assert "0 incline case(s) not converged" in o

    # Fig. 1 table: every case, in order, converged, H and U as independently solved
    rows = table(out / "fig1_table.csv")
    assert list(rows[0]) == ["inclination_deg", "holdup", "H_over_d", "U_over_sqrt_gd", "outcome", "wall_time_s"]
    expect = [(22.0, float(h)) for h in HOLDUPS["fig1_22deg"]] + [(25.0, float(h)) for h in HOLDUPS["fig1_25deg"]]
    assert [(float(r["inclination_deg"]), float(r["holdup"])) for r in rows] == expect
    for r in rows:
        angle, h = float(r["inclination_deg"]), float(r["holdup"])
        H, U = float(r["H_over_d"]), float(r["U_over_sqrt_gd"])
        assert r["outcome"] == "converged" and float(r["wall_time_s"]) > 0
        ref = solve_case(CONFIGS / f"fig1_{angle:g}deg.yaml", holdup=h)
        assert ref.converged
        assert H == pytest.approx(ref.H, rel=REL) and U == pytest.approx(ref.U, rel=REL), (angle, h)
        # hold-up = int nu dy with nu < 0.60 everywhere: H > hold-up / 0.60 (and the flows are dense)
        assert h / 0.60 < H < h / 0.45
        summ = strict_json(out / "cases" / f"fig1_{angle:g}deg" / f"holdup_{h:g}" / "summary.json")
        assert summ["outcome"] == "converged" and summ["H_over_d"] == pytest.approx(H, rel=1e-12)
        assert (out / "cases" / f"fig1_{angle:g}deg" / f"holdup_{h:g}" / "profile.csv").exists()
    # faster on the steeper slope at the same hold-up, and faster with depth on each slope
    by = {(float(r["inclination_deg"]), float(r["holdup"])): float(r["U_over_sqrt_gd"]) for r in rows}
    assert by[(25.0, 10.0)] > by[(22.0, 10.0)]
    for angle in (22.0, 25.0):
        us = [u for (a, _), u in sorted(by.items()) if a == angle]
        assert us == sorted(us)

    # Fig. 3 table: eq. (50) with the folder's mu_w and alpha, eq. (56) q = 0.60 H U, NaN outside
    # alpha < tan(theta) <= tan(theta_max); tan(theta_max) = 0.580 at e = 0.6 (the paper's text)
    f3 = table(out / "fig3_table.csv")
    assert list(f3[0]) == ["width_over_d", "tan_theta", "inclination_deg", "H_over_d", "U_closed_form",
                           "flow_rate_closed_form", "U_exact_G", "flow_rate_exact_G", "h_over_d_jop2005",
                           "tan_theta_max"]
    assert {float(r["width_over_d"]) for r in f3} == {20.0, 100.0, 600.0}
    tmax = float(f3[0]["tan_theta_max"])
    assert round(tmax, 3) == 0.580
    inside, ratio = 0, {}
    for r in f3:
        t, W, H = float(r["tan_theta"]), float(r["width_over_d"]), num(r["H_over_d"])
        assert float(r["inclination_deg"]) == pytest.approx(math.degrees(math.atan(t)), rel=1e-12)
        if ALPHA < t <= tmax * (1 + 1e-12):
            inside += 1
            assert H == pytest.approx(W * (t - ALPHA) / MU_W, rel=1e-12)
            for kind in ("closed_form", "exact_G"):
                Uk = float(r[f"U_{kind}"])
                assert Uk > 0 and float(r[f"flow_rate_{kind}"]) == pytest.approx(0.60 * H * Uk, rel=1e-12)
            # with H from (50), S/p is linear in p/p0 from tan(theta) to alpha whatever the width, so
            # the ratio of the exact-G to the closed-form velocity depends on tan(theta) only
            ratio.setdefault(round(t, 12), []).append(float(r["U_exact_G"]) / float(r["U_closed_form"]))
        elif t <= ALPHA:
            assert math.isnan(H) and math.isnan(num(r["U_closed_form"]))
    assert inside >= 3 * 100
    for t, rs in ratio.items():
        assert len(rs) == 3 and max(rs) == pytest.approx(min(rs), rel=1e-9), (t, rs)
    # Rheology table: the chain length marks, and eq. (28) reproducing the stress ratio of eq. (25)
    rh = table(out / "rheology_table.csv")
    assert list(rh[0]) == ["G", "inertial_number", "stress_ratio", "stress_ratio_eq28", "solid_fraction",
                           "chain_length_over_d", "mu_jop2006", "marker"]
    marks = {r["marker"]: r for r in rh if r["marker"]}
    assert set(marks) == {"L = 1 d", "L = 20 d", "L = 40 d"}
    for lab, r in marks.items():
        assert float(r["chain_length_over_d"]) == pytest.approx(float(lab.split()[2]), rel=1e-9)
    # eq. (57): L = d where the stress ratio reaches tan(theta_max)
    assert float(marks["L = 1 d"]["stress_ratio"]) == pytest.approx(tmax, rel=1e-6)
    for r in rh:
        assert float(r["stress_ratio_eq28"]) == pytest.approx(float(r["stress_ratio"]), rel=1e-9)
        assert 0.49 - 1e-9 <= float(r["solid_fraction"]) < 0.60 and float(r["inertial_number"]) > 0
    for name in ("fig1_U_vs_H.png", "fig2_nu_profiles.png", "fig3_heap_flow_rate.png", "rheology_mu_I.png"):
        png(out / name)
        assert f"wrote {out / name}" in o


@pytest.mark.filterwarnings("ignore:No artists with labels")
def test_figures_exit_1_when_a_case_fails(cli, tmp_path, monkeypatch):
    # a Fig. 1 case that cannot finish in 0.1 s (28 deg is reached by continuation from 22 deg);
    # the heap figures are stubbed (they are tested above), no heap_fig3.yaml in the folder
    from kinetic_bvp.scenes.heap import figures as heap_figures
    stub = type("R", (), {"path": tmp_path / "x.png", "rows": [{"a": 1.0}]})()
    monkeypatch.setattr(heap_figures, "figure3", lambda out, **kw: stub)
    monkeypatch.setattr(heap_figures, "rheology_figure", lambda out, **kw: stub)
    cfgdir = tmp_path / "configs"
    cfgdir.mkdir()
    d = yaml.safe_load((CONFIGS / "fig1_28deg.yaml").read_text())
    d.update(holdup=[10])
    d["numerics"]["time_limit_s"] = 0.1
    (cfgdir / "fig1_28deg.yaml").write_text(yaml.safe_dump(d))
    out = tmp_path / "out"
    rc, o, err = cli("figures", "-o", out, "--configs", cfgdir)
    assert rc == 1 and "1 incline case(s) not converged (not plotted)" in o
    (row,) = table(out / "fig1_table.csv")
    assert row["outcome"] == "time_limit" and math.isnan(num(row["H_over_d"]))
    s = strict_json(out / "cases" / "fig1_28deg" / "holdup_10" / "summary.json")
    assert s["outcome"] == "time_limit" and not (out / "cases" / "fig1_28deg" / "holdup_10" / "profile.csv").exists()
    png(out / "fig1_U_vs_H.png", 1000)                   # drawn, without the failed case


def test_figures_bad_configs_folder_exit_2(cli, tmp_path):
    rc, o, err = cli("figures", "-o", tmp_path / "out", "--configs", tmp_path / "nowhere")
    assert rc == 2 and "not a folder" in err
    (tmp_path / "empty").mkdir()
    rc, o, err = cli("figures", "-o", tmp_path / "out", "--configs", tmp_path / "empty")
    assert rc == 2 and "no fig1_*.yaml case files" in err
    assert not (tmp_path / "out" / "fig1_table.csv").exists()


# ---------------------------------------------------------------------------
# jacobian
# ---------------------------------------------------------------------------
def test_jacobian_command(cli, tmp_path):
    out = tmp_path / "jac"
    rc, o, err = cli("jacobian", CONFIGS / "fig1_22deg.yaml", "--set", "holdup=3", "-o", out)
    assert rc == 0, err
    js = strict_json(out / "jacobian.json")
    assert js["ok"] is True and js["case"]["holdup"] == 3 and set(js["reports"]) == {"guess", "solution"}
    ref = solve_case(CONFIGS / "fig1_22deg.yaml", holdup=3)
    m = len(ref.segments)                  # exact interfaces: m segments stacked at the solution
    assert m >= 2                          # 22 deg: the chain-length switch inside the dense flow
    for at, rep in js["reports"].items():
        seg = m if at == "solution" else 1  # the guess is the smoothed start's, one segment
        N, K, nx, npar = rep["intervals"], rep["degree"], 6 * seg, seg
        assert K == 3 and rep["scheme"] == "legendre"
        # unknowns: N (K+1) states per interval, the end value, H and the interfaces; a square system
        assert rep["unknowns"] == N * (K + 1) * nx + nx + npar == rep["rows"] == rep["columns"]
        assert rep["structural_rank"] == rep["structural_rank_scipy"] == rep["unknowns"]
        assert rep["full_structural_rank"] is True
        assert rep["border_columns"] == ["H"] + [f"xi_{k}" for k in range(1, seg)]
        fd = rep["ad_vs_fd"]
        # central differences with step eps^(1/3): truncation and rounding errors ~ eps^(2/3) = 4e-11
        # relative to the entries' scale, times the derivatives' size; 1e-6 is far above that and far
        # below any wrong derivative
        assert 0 <= fd["max_rel_normwise"] < 1e-6 and fd["colours"] >= 2
        assert 1 < rep["condition_number"] < 1e12 and rep["sigma_min"] > 0
        n = rep["unknowns"]
        # the 1-norm and 2-norm condition numbers agree within a factor n
        if rep.get("condition_1norm_estimate") is not None:
            c1 = rep["condition_1norm_estimate"]
            assert c1 / n <= rep["condition_number"] <= n * c1
        assert sum(rep["ill_conditioning_by_equation"].values()) == pytest.approx(1.0, rel=1e-9)
        png(out / rep["sparsity_png"])
        assert rep["sparsity_png"] == f"jacobian_{at}_sparsity.png"
    sol = js["reports"]["solution"]
    assert sol["outcome"] == "converged" and sol["intervals"] * m == ref.fun.N
    assert sol["residual_max"] <= 1e-8                     # the solver's verification limit
    assert sol["residual_max"] == pytest.approx(ref.checks.nlp_residual, abs=1e-12)
    assert sol["holdup"] == 3 and sol["inclination_deg"] == pytest.approx(22.0, rel=1e-12)
    assert js["reports"]["guess"]["residual_max"] > 1e-3    # the guess is not a solution
    png(out / sol["residual_png"])
    n = js["reports"]["solution"]["unknowns"]
    assert f"structural rank {n} of {n} unknowns (full)" in o


def test_jacobian_of_a_case_that_does_not_solve_exits_1(cli, tmp_path, monkeypatch):
    monkeypatch.setattr(InclineSolver, "solve", lambda self, theta, warm=None, cold_fallback=True:
                        Solution.failure(theta, self, "no_start", "planted", 0.0))
    rc, o, err = cli("jacobian", CONFIGS / "fig1_22deg.yaml", "--set", "holdup=3", "--at", "solution",
                     "-o", tmp_path)
    assert rc == 1
    js = strict_json(tmp_path / "jacobian.json")
    assert js["ok"] is False and js["reports"]["solution"]["error"] == "the case did not solve (no_start): planted"


# ---------------------------------------------------------------------------
# sweep (spawned worker processes, as shipped)
# ---------------------------------------------------------------------------
def test_sweep_command_on_a_reduced_example(cli, tmp_path):
    ex = yaml.safe_load((CONFIGS / "sweep_example.yaml").read_text())
    assert ex["vary"]["inclination_deg"] == [24, 25]
    ex["base"] = str(CONFIGS / ex["base"])              # relative to the shipped spec
    ex["vary"]["holdup"] = {"start": 8, "stop": 9, "step": 1}   # 2 chains of 2 instead of 2 of 5
    spec = tmp_path / "sweep.yaml"
    spec.write_text(yaml.safe_dump(ex))
    out = tmp_path / "out"
    rc, o, err = cli("sweep", spec, "-o", out, "--workers", "2")
    assert rc == 0, err
    assert "4 case(s): 4 computed, 0 skipped (earlier run), 0 not converged" in o
    rows = table(out / "results.csv")
    assert list(rows[0]) == ["holdup", "inclination_deg", "H_over_d", "U_over_sqrt_gd", "flow_rate", "iterations",
                             "wall_time_s", "outcome", "hash"]
    got = {(round(float(r["inclination_deg"]), 9), float(r["holdup"])): r for r in rows}
    assert set(got) == {(24.0, 8.0), (24.0, 9.0), (25.0, 8.0), (25.0, 9.0)}
    listed = strict_json(out / "sweep.json")["cases"]
    assert len(listed) == 4 and len({c["chain"] for c in listed}) == 2
    for (angle, h), r in got.items():
        assert r["outcome"] == "converged"
        s = strict_json(out / "cases" / r["hash"][:16] / "summary.json")
        assert s["sweep"]["hash"] == r["hash"] and s["outcome"] == "converged"
        assert (out / "cases" / r["hash"][:16] / "profile.csv").exists()
        H, U, q = float(r["H_over_d"]), float(r["U_over_sqrt_gd"]), float(r["flow_rate"])
        # q = int nu u dy with nu < 0.60 everywhere: q < 0.60 U H (dense flows: not far below)
        assert q == pytest.approx(s["flow_rate"], rel=1e-12) and 0.5 * U * H < q < 0.60 * U * H
        ref = solve_case(CONFIGS / "fig1_25deg.yaml", inclination_deg=angle, holdup=h)
        assert H == pytest.approx(ref.H, rel=REL) and U == pytest.approx(ref.U, rel=REL)
    # a second run skips every case
    rc, o, err = cli("sweep", spec, "-o", out)
    assert rc == 0 and "0 computed, 4 skipped (earlier run)" in o
