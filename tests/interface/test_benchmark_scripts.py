"""The benchmark scripts' child processes run against the package as it is: the scaling section of
scripts/work_precision.py had called a solver method that no longer existed, and every size
came back "child failed" without a test noticing."""
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_the_scaling_child_solves_by_newton_and_ipopt():
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import work_precision as wp
    finally:
        sys.path.pop(0)
    rows = []
    wp.run_scaling(rows, [100], "legendre", 3, ipopt_max=100)
    (r,) = rows
    assert r.get("status") != "child failed", r
    assert r["newton_status"] == "success" and r["ipopt_status"] == "Solve_Succeeded", r
    assert r["n_unknowns"] > 0 and r["peak_rss_mb"] >= r["peak_rss_newton_mb"] > 0
