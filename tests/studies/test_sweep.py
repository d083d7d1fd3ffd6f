"""Sweeps: expansion of the spec (grid, zip, ranges), resume after a hard kill, failing cases, executors."""
import concurrent.futures as cf
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from kinetic_bvp.io import config as cfg
from kinetic_bvp.studies import sweep

ROOT = Path(__file__).resolve().parents[2]
BASE = {"scene": "incline", "name": "s", "inclination_deg": 22, "holdup": 3}


def test_grid_is_cartesian_last_key_fastest():
    cases = sweep.expand({"base": BASE, "vary": {"inclination_deg": [22, 25],
                                                   "holdup": {"start": 2, "stop": 3, "num": 3}}})
    assert [(c.inputs["inclination_deg"], c.inputs["holdup"]) for c in cases] == \
        [(22, 2.0), (22, 2.5), (22, 3.0), (25, 2.0), (25, 2.5), (25, 3.0)]
    assert [c.case["holdup"] for c in cases] == [2.0, 2.5, 3.0] * 2
    assert len({c.hash for c in cases}) == 6
    assert len({c.chain for c in cases}) == 2            # one continuation chain per inclination


def test_zip_step_range_and_dotted_keys():
    cases = sweep.expand({"base": BASE, "mode": "zip",
                          "vary": {"holdup": {"start": 2, "stop": 3, "step": 0.5},
                                   "numerics.intervals": [80, 100, 120],
                                   "model.chain_width": [0.01, 0.02, 0.03]}})
    assert [c.case["holdup"] for c in cases] == [2.0, 2.5, 3.0]           # stop included
    assert [c.case["numerics"]["intervals"] for c in cases] == [80, 100, 120]
    assert [c.case["model"]["chain_width"] for c in cases] == [0.01, 0.02, 0.03]
    assert len({c.chain for c in cases}) == 3            # numerics differ: separate chains
    # float noise of the ranges is removed; tiny values survive the YAML round trip of --set
    c = sweep.expand({"base": BASE, "vary": {"holdup": {"start": 0.1, "stop": 0.3, "step": 0.1},
                                             "numerics.defect_tol": [1e-7]}})
    assert [x.case["holdup"] for x in c] == [0.1, 0.2, 0.3]
    assert c[0].case["numerics"]["defect_tol"] == 1e-7


def test_base_list_file_and_errors(tmp_path):
    spec = tmp_path / "s.yaml"
    spec.write_text(f"base: {ROOT / 'configs' / 'fig1_22deg.yaml'}\nvary:\n  restitution: [0.6]\n")
    cases = sweep.expand(spec)
    n_holdups = len(cfg.load_yaml(ROOT / "configs" / "fig1_22deg.yaml")["holdup"])
    assert len(cases) == n_holdups and cases[0].inputs == {"restitution": 0.6, "holdup": 2.0}
    assert cases[0].hash == sweep.case_hash(cfg.load_cases(ROOT / "configs" / "fig1_22deg.yaml")[0])
    with pytest.raises(cfg.CaseError, match="equal length"):
        sweep.expand({"base": BASE, "mode": "zip", "vary": {"holdup": [2, 3], "inclination_deg": [22]}})
    with pytest.raises(cfg.CaseError, match="did you mean 'vary'"):
        sweep.expand({"base": BASE, "vari": {}})
    with pytest.raises(cfg.CaseError, match="out of range"):
        sweep.expand({"base": BASE, "vary": {"holdup": [-1]}})


def test_failing_case_does_not_stop_the_sweep_and_executor_is_pluggable(tmp_path):
    # heap cases (algebraic, fast); 40 deg is beyond the heap's maximum inclination -> not converged
    spec = {"base": {"scene": "heap", "name": "h", "inclination_deg": 25, "width_over_d": 100},
            "vary": {"inclination_deg": [40, 25, 26]}}
    with cf.ThreadPoolExecutor(2) as ex:
        res = sweep.run_sweep(spec, tmp_path, executor=ex, echo=lambda s: None, use_tqdm=False)
    assert res.computed == 3 and res.failed == 1
    rows = list(csv.DictReader(open(tmp_path / "results.csv")))
    assert [float(r["inclination_deg"]) for r in rows] == [40, 25, 26]
    assert rows[0]["outcome"] != "converged" and rows[1]["outcome"] == "converged"
    assert float(rows[1]["H_over_d"]) > 0 and float(rows[1]["flow_rate"]) > 0


def _summaries(out):
    return {p.parent.name: p for p in (out / "cases").glob("*/summary.json")}


def test_killed_sweep_resumes_without_recomputing(tmp_path):
    spec = tmp_path / "sweep.yaml"
    spec.write_text(f"base: {ROOT / 'configs' / 'fig1_22deg.yaml'}\n"
                    "vary:\n  inclination_deg: [22, 25]\n  holdup: [5, 5.5, 6]\n")   # two chains, ~5 s cold start each
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "kinetic_bvp.cli", "sweep", str(spec), "-o", str(out), "--workers", "1"]
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    t0 = time.time()
    try:
        while not _summaries(out) and time.time() - t0 < 120 and p.poll() is None:
            time.sleep(0.05)
        assert _summaries(out), "no case finished in time"
        time.sleep(0.3)
    finally:
        os.killpg(p.pid, signal.SIGKILL)               # hard kill of the CLI and its worker
        p.communicate()
    first = _summaries(out)
    assert 1 <= len(first) < 6, f"{len(first)} cases finished before the kill"
    mtimes = {k: v.stat().st_mtime_ns for k, v in first.items()}
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    skipped = [ln for ln in r.stderr.splitlines() if ln.startswith("skipped")]
    assert len(skipped) == len(first)
    assert f"{6 - len(first)} computed, {len(first)} skipped" in r.stdout
    after = _summaries(out)
    assert len(after) == 6
    for k, t in mtimes.items():                          # finished cases were not recomputed
        assert after[k].stat().st_mtime_ns == t
    hashes = set()
    for k, pth in after.items():                         # every summary parses and carries its hash
        s = json.loads(pth.read_text())
        assert s["outcome"] == "converged" and s["sweep"]["hash"].startswith(k)
        assert sweep.case_hash(s["case"]) == s["sweep"]["hash"]
        hashes.add(s["sweep"]["hash"])
    assert not list(out.rglob("*.tmp"))                  # no half-written files left
    rows = list(csv.DictReader(open(out / "results.csv")))
    assert len(rows) == 6 and {r["hash"] for r in rows} == hashes
    assert all(r["outcome"] == "converged" for r in rows)
