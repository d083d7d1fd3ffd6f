"""Every key of a case file against the table in docs/inputs.md (issue 17: config survivors).

The table between ``<!-- ranges:begin -->`` and ``<!-- ranges:end -->`` is the user-facing
specification, with the reason for each bound and the source of each default (the paper's text,
NOTES.md, docs/benchmarks.md). It is written by hand, not generated from the code. This test
checks the code against it, through ``config.resolve`` as a user's file would reach it:

* at each end: the end itself is accepted if closed and refused if open. Just outside the end is
  refused, and the message names the key and the value. Just inside the end is accepted. "Just"
  is a relative 1e-9 for reals (1e-6 absolute at a zero end), 1 for whole numbers;
* a choice key accepts each listed choice and refuses another;
* a key left out gets the documented default (relative 1e-12; pi/3 is evaluated here);
* the set of keys in the table equals the set the code checks.

A probe that a cross-key constraint would refuse gets companion keys that move that constraint
out of the way, for example a wide `model.branch_width` with `nu_switch` 0.3 and `nu_singular`
0.74. The probe then tests only the range. Each companion is listed with its reason.
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from kinetic_bvp.io import config

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "inputs.md"

BASE = {"incline": {"scene": "incline", "inclination_deg": 25.0, "holdup": 5.0},
        "heap": {"scene": "heap", "inclination_deg": 25.0, "width_over_d": 100.0}}
# companions: (block, key) -> keys added to every probe of that key, with the reason
COMPANIONS = {
    # eq. (14): beta0 = 1 gives e_eff = e (valid for small e), beta0 = 0 gives e_eff(1) = 0.745
    ("incline", "normal_restitution"): lambda v: {"tangential_restitution": 1.0 if v < 0.5 else 0.0},
    ("incline", "tangential_restitution"): {"normal_restitution": 0.9},   # e_eff in (0, 1) for all beta0
    ("incline", "restitution"): {"model": {"branch_blend": "piecewise"}},  # no monotonicity check at e -> 0, 1
    ("model", "branch_width"): {"model": {"branch_blend": "piecewise", "nu_switch": 0.3, "nu_singular": 0.74}},
    ("model", "nu_switch"): {"model": {"branch_blend": "piecewise", "nu_singular": 0.74}},
    ("model", "nu_singular"): {"model": {"branch_blend": "piecewise", "nu_switch": 0.3}},
    ("model", "torquato_coefficient"): {"model": {"branch_blend": "piecewise"}},
    ("model", "chain_width"): {"model": {"branch_blend": "piecewise"}},
    ("numerics", "homotopy_width"): {"model": {"branch_blend": "piecewise"}},   # the consistent blend's monotonicity
    ("numerics", "intervals"): {"numerics": {"max_intervals": 200000}},  # intervals <= max_intervals
    ("numerics", "max_intervals"): {"numerics": {"intervals": 4}},
}


def _number(text):
    text = text.strip()
    m = re.fullmatch(r"pi(?:/(\d+))?", text)
    if m:
        return math.pi / (int(m.group(1)) if m.group(1) else 1)
    return float(text)


def _rows():
    text = DOC.read_text(encoding="utf-8")
    body = text.split("<!-- ranges:begin -->", 1)[1].split("<!-- ranges:end -->", 1)[0]
    rows = []
    for line in body.strip().splitlines()[2:]:             # skip the header and the rule
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        block, key, allowed, default = cells[0], cells[1].strip("`"), cells[2], cells[3]
        rows.append((block, key, allowed, default))
    return rows


ROWS = _rows()


def _parse_allowed(allowed):
    """('interval', lo, hi, lo_open, hi_open, whole) or ('choice', [values])."""
    m = re.fullmatch(r"([(\[])\s*([^,]+),\s*([^)\]]+)([)\]])(,\s*whole)?", allowed)
    if m:
        return ("interval", _number(m.group(2)), _number(m.group(3)), m.group(1) == "(",
                m.group(4) == ")", bool(m.group(5)))
    values = [v.strip() for v in allowed.split(",")]
    return ("choice", [{"true": True, "false": False}.get(v, v) for v in values])


def _case(block, key, value):
    scene = "heap" if block == "heap" else "incline"
    case = {k: (dict(v) if isinstance(v, dict) else v) for k, v in BASE[scene].items()}
    extra = COMPANIONS.get((block, key), {})
    for k, v in (extra(value) if callable(extra) else extra).items():
        if isinstance(v, dict):
            case.setdefault(k, {}).update(v)
        else:
            case[k] = v
    if block in ("model", "numerics"):
        case.setdefault(block, {})[key] = value
    else:
        case[key] = value
    return case


def _accepted(block, key, value):
    try:
        config.resolve(_case(block, key, value))
    except config.CaseError as err:
        return False, str(err)
    return True, ""


def _ids(rows):
    return [f"{b}.{k}" for b, k, *_ in rows]


INTERVALS = [r for r in ROWS if _parse_allowed(r[2])[0] == "interval"]
CHOICES = [r for r in ROWS if _parse_allowed(r[2])[0] == "choice"]


def test_the_table_lists_exactly_the_keys_the_code_checks():
    from dataclasses import fields

    from kinetic_bvp.physics import model as mdl
    from kinetic_bvp.scenes.incline.solver import Numerics
    doc = {(b, k) for b, k, *_ in ROWS}
    code = ({("incline", k) for k in config.INCLINE_KEYS} | {("heap", k) for k in config.HEAP_KEYS}
            | {("model", f.name) for f in fields(mdl.ModelOptions)}
            | {("numerics", f.name) for f in fields(Numerics)})
    assert doc == code, f"in the table only: {sorted(doc - code)}; in the code only: {sorted(code - doc)}"
    assert len(ROWS) == len(doc)                            # no key twice


@pytest.mark.parametrize("block,key,allowed,default", INTERVALS, ids=_ids(INTERVALS))
def test_each_end_of_each_range(block, key, allowed, default):
    _, lo, hi, lo_open, hi_open, whole = _parse_allowed(allowed)
    name = f"{block}.{key}" if block in ("model", "numerics") else key
    step = (lambda x: 1) if whole else (lambda x: max(abs(x), 1e-300) * 1e-9)
    cast = int if whole else float
    for end, is_open, outward in ((lo, lo_open, -1), (hi, hi_open, +1)):
        ok, msg = _accepted(block, key, cast(end))
        assert ok is not is_open, (f"{name} = {end!r}: {'accepted' if ok else 'refused'}, but the "
                                   f"end is {'open' if is_open else 'closed'} ({msg})")
        if is_open:
            assert f"{name} = " in msg, msg
        outside = cast(end + outward * step(end)) if end != 0 or not whole else cast(outward)
        ok, msg = _accepted(block, key, outside)
        assert not ok and f"{name} = {outside!r}" in msg, (name, outside, msg)
        # at a zero end "just inside" is 1e-6 (not 1e-9): eq. (14) evaluated in double precision
        # loses e_n^2 below ~1e-8 against terms of order 1
        inside = cast(end - outward * step(end)) if end != 0 or whole else -outward * 1e-6
        if whole:
            inside = cast(end - outward)
        ok, msg = _accepted(block, key, inside)
        assert ok, (name, inside, msg)


@pytest.mark.parametrize("block,key,allowed,default", CHOICES, ids=_ids(CHOICES))
def test_each_choice_and_only_those(block, key, allowed, default):
    _, values = _parse_allowed(allowed)
    for v in values:
        ok, msg = _accepted(block, key, v)
        assert ok, (key, v, msg)
    bogus = "no-such-choice" if not isinstance(values[0], bool) else 1    # 1 is not a YAML bool
    ok, msg = _accepted(block, key, bogus)
    assert not ok and f"{block}.{key} = {bogus!r}" in msg, msg


@pytest.mark.parametrize("block,key,allowed,default",
                         [r for r in ROWS if r[3] not in ("required", "none")],
                         ids=_ids([r for r in ROWS if r[3] not in ("required", "none")]))
def test_a_key_left_out_gets_the_documented_default(block, key, allowed, default):
    scene = "heap" if block == "heap" else "incline"
    out = config.resolve(dict(BASE[scene]))[0]
    got = out[block][key] if block in ("model", "numerics") else out[key]
    kind = _parse_allowed(allowed)
    if kind[0] == "choice":
        want = {"true": True, "false": False}.get(default, default)
        assert got == want and type(got) is type(want)
    else:
        want = _number(default)
        assert math.isclose(got, want, rel_tol=1e-12), (key, got, want)
        if kind[5]:
            assert isinstance(got, int) and not isinstance(got, bool)


@pytest.mark.parametrize("block,key", [(b, k) for b, k, a, d in ROWS if d == "required"])
def test_a_required_key_left_out_is_named(block, key):
    case = dict(BASE["heap" if block == "heap" else "incline"])
    del case[key]
    with pytest.raises(config.CaseError, match=f"missing key '{key}'"):
        config.resolve(case)


def test_true_restitutions_with_no_real_effective_restitution_are_refused_clearly():
    """e = 0.5, beta0 = 0: eq. (14) gives (1 - e_eff^2)/4 = 0.1875 + 1/7 - (1/49)(14/9) = 0.2986
    > 1/4, so e_eff^2 < 0: more dissipation than even e_eff = 0 stands for. The message says so
    (not 'nan'), names both keys and emits no RuntimeWarning."""
    import warnings
    case = dict(BASE["incline"], normal_restitution=0.5, tangential_restitution=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(config.CaseError) as err:
            config.resolve(case)
    msg = str(err.value)
    assert "normal_restitution = 0.5" in msg and "tangential_restitution = 0.0" in msg
    assert "nan" not in msg and "no real effective restitution" in msg


def test_the_table_in_the_docs_is_the_one_generated_from_the_dataclasses():
    # docs/inputs.md's table is written by config.inputs_table() from the fields' metadata, which the
    # checks read too: an edited range, default or reason in either place without the other fails here
    text = DOC.read_text(encoding="utf-8")
    body = text.split("<!-- ranges:begin -->\n", 1)[1].split("<!-- ranges:end -->", 1)[0]
    assert body == config.inputs_table()


def test_every_key_of_every_block_has_its_spec():
    # a field added to ModelOptions or Numerics without key(...) metadata would be accepted by no check
    from dataclasses import fields
    for block, cls in config.SCHEMA:
        from kinetic_bvp.schema import spec_of
        assert set(spec_of(cls)) == {f.name for f in fields(cls)}, block
