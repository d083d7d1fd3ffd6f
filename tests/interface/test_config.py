"""Case files: validation errors name the key, the value and the allowed range."""
import math
from pathlib import Path

import pytest

from kinetic_bvp.io import config as cfg

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def base_case(**kw):
    c = {"scene": "incline", "name": "t", "inclination_deg": 25, "holdup": 5}
    c.update(kw)
    return c


def test_shipped_cases_resolve_and_accept_the_documented_overrides():
    for f in sorted(CONFIGS.glob("fig1_*.yaml")):
        cases = cfg.load_cases(f, ["holdup=12.5", "inclination_deg=24"])
        assert len(cases) == 1
        c = cases[0]
        assert c["holdup"] == 12.5 and c["inclination_deg"] == 24
        assert math.isclose(c["bumpiness"], math.pi / 3) and c["restitution"] == 0.6
        assert c["chain_constant"] == 0.5
    heap = cfg.load_cases(CONFIGS / "heap_fig3.yaml", ["width_over_d=50"])
    assert all(c["width_over_d"] == 50 for c in heap)


def test_hold_up_list_expands_into_cases():
    cases = cfg.resolve(base_case(holdup=[2, 4, 8]))
    assert [c["holdup"] for c in cases] == [2.0, 4.0, 8.0]
    assert len({c["id"] for c in cases}) == 3


def test_unknown_key_names_the_nearest_valid_key():
    with pytest.raises(cfg.CaseError, match="did you mean 'holdup'"):
        cfg.resolve(base_case(hold_up=3))
    with pytest.raises(cfg.CaseError, match="did you mean 'numerics.intervals'|did you mean 'intervals'"):
        cfg.resolve(base_case(numerics={"interval": 10}))


def test_out_of_range_names_key_value_and_range():
    with pytest.raises(cfg.CaseError) as err:
        cfg.resolve(base_case(inclination_deg=95))
    msg = str(err.value)
    assert "inclination_deg" in msg and "95" in msg and "(0, 90)" in msg
    with pytest.raises(cfg.CaseError, match=r"numerics.degree = 12 .*\[1, 7\]"):
        cfg.resolve(base_case(numerics={"degree": 12}))
    with pytest.raises(cfg.CaseError, match="numerics.intervals = 100.5 must be a whole number"):
        cfg.resolve(base_case(numerics={"intervals": 100.5}))
    with pytest.raises(cfg.CaseError, match="choose one of"):
        cfg.resolve(base_case(model={"eta_dense": "maybe"}))


def test_elastic_grains_have_no_steady_solution():
    with pytest.raises(cfg.CaseError, match="restitution = 1.0: no steady solution.*allowed"):
        cfg.resolve(base_case(restitution=1.0))
    with pytest.raises(cfg.CaseError, match="inclination_deg = 0: no steady flow"):
        cfg.resolve(base_case(inclination_deg=0))


def test_too_narrow_consistent_blend_is_refused_with_the_reason():
    with pytest.raises(cfg.CaseError, match="p/T then decreases"):
        cfg.resolve(base_case(model={"branch_width": 0.002}))
    cfg.resolve(base_case(model={"branch_width": 0.002, "branch_blend": "piecewise"}))


def test_true_restitution_gives_effective_restitution():
    c = cfg.resolve({"inclination_deg": 25, "holdup": 5, "normal_restitution": 0.92,
                     "tangential_restitution": 0.25})[0]
    assert abs(c["restitution"] - 0.60) < 0.005          # paper: e = 0.92, beta0 = 0.25 -> 0.60
    with pytest.raises(cfg.CaseError, match="not both"):
        cfg.resolve(base_case(restitution=0.6, normal_restitution=0.9, tangential_restitution=0.2))


def test_bumpiness_from_the_spacing_of_the_base_spheres():
    from kinetic_bvp.physics.boundary import bumpiness_from_spacing
    # sin(psi) = (d + s)/(2d): touching spheres (s = 0) give pi/6, s = d gives pi/2
    assert math.isclose(bumpiness_from_spacing(0.0), math.pi / 6)
    assert math.isclose(bumpiness_from_spacing(1.0), math.pi / 2)
    assert math.isclose(bumpiness_from_spacing(math.sqrt(3) - 1), math.pi / 3)


def test_bumpiness_accepts_pi_expressions():
    assert math.isclose(cfg.resolve(base_case(bumpiness="pi/12"))[0]["bumpiness"], math.pi / 12)
    with pytest.raises(cfg.CaseError, match="bumpiness"):
        cfg.resolve(base_case(bumpiness="pie/3"))


def test_heap_case_refuses_bvp_blocks():
    with pytest.raises(cfg.CaseError, match="not used by a heap case"):
        cfg.resolve({"scene": "heap", "inclination_deg": 25, "width_over_d": 50, "numerics": {}})


def test_exponent_without_dot_is_a_number():
    # PyYAML's YAML 1.1 resolver reads 1e-3 as a string; --set numerics.defect_tol=1e-3 must work
    case = cfg.load_cases(CONFIGS / "fig1_25deg.yaml", ["numerics.defect_tol=1e-3", "holdup=4"])[0]
    assert case["numerics"]["defect_tol"] == 1e-3
    with pytest.raises(cfg.CaseError, match="is not a number"):
        cfg.load_cases(CONFIGS / "fig1_25deg.yaml", ["numerics.defect_tol=abc"])
