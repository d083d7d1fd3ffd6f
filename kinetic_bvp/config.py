"""Case files: schema, defaults, overrides, validation with helpful errors.

A case file is YAML.  The ``scene`` key chooses what is assembled:

* ``incline`` (default): steady flow over a rigid bumpy base (the BVP).
  Top-level keys: ``inclination_deg``, ``holdup`` (particle diameters; a number
  or a list, each entry run as its own case), ``restitution`` (the effective e)
  or ``normal_restitution`` + ``tangential_restitution`` (e_eff from eq. 14),
  ``chain_constant`` (c), ``bumpiness`` (psi in radians; a number or an
  expression such as ``pi/3``), ``top_pressure`` (0.037 of eq. 39),
  ``top_flux_coefficient`` (1 of eq. 41), and the blocks ``model`` (see
  :class:`kinetic_bvp.model.ModelOptions`) and ``numerics`` (see
  :class:`kinetic_bvp.solver.Numerics`).
* ``heap``: the algebraic theory of a heap flow between sidewalls.
  Keys: ``inclination_deg`` (number or list), ``width_over_d``,
  ``sidewall_friction``, ``yield_ratio``, ``restitution``, ``chain_constant``.

Errors are :class:`CaseError` (a ``ValueError``) and name the key, the value
and the allowed range; an unknown key names the closest valid key.
"""
from __future__ import annotations

import copy
import difflib
import math
import re
from dataclasses import fields
from pathlib import Path

import yaml

from . import model as mdl
from .constitutive import effective_restitution


class CaseError(ValueError):
    """A case file or override that cannot be run; the message says why and what is allowed."""


# key: (default, lower, upper, lower_open, upper_open, meaning)
INCLINE_KEYS = {
    "inclination_deg": (None, 0.0, 90.0, True, True, "inclination of the base in degrees"),
    "holdup": (None, 0.0, 1000.0, True, False, "volume of grains per unit base area, in diameters"),
    "restitution": (0.60, 0.0, 1.0, True, True, "effective coefficient of restitution e"),
    "normal_restitution": (None, 0.0, 1.0, False, False, "true normal restitution (with tangential_restitution)"),
    "tangential_restitution": (None, -1.0, 1.0, False, False, "tangential restitution beta0 (eq. 12-14)"),
    "chain_constant": (0.50, 0.0, 10.0, True, False, "chain-length constant c of eq. (17)"),
    "bumpiness": (math.pi / 3, 0.0, math.pi / 2, True, False, "bumpiness psi of the base, radians"),
    "top_pressure": (0.037, 0.0, 1.0, True, False, "top pressure / (rho_s g d), eq. (39)"),
    "top_flux_coefficient": (1.0, 0.0, 10.0, False, False, "coefficient of eq. (41)"),
}
HEAP_KEYS = {
    "inclination_deg": (None, 0.0, 90.0, True, True, "inclination of the heap surface in degrees"),
    "width_over_d": (None, 0.0, 1e6, True, False, "channel width W/d"),
    "sidewall_friction": (0.25, 0.0, 2.0, True, False, "sidewall friction coefficient mu_w"),
    "yield_ratio": (0.40, 0.0, 2.0, True, False, "stress ratio alpha at the base of the flow"),
    "restitution": (0.60, 0.0, 1.0, True, True, "effective coefficient of restitution e"),
    "chain_constant": (0.50, 0.0, 10.0, True, False, "chain-length constant c"),
}
COMMON_KEYS = {"scene", "name", "description", "model", "numerics", "figure"}

MODEL_RANGES = {
    "branch_width": (0.0, 0.1), "chain_width": (0.0, 1.0),
    "nu_switch": (0.3, 0.59), "nu_singular": (0.5, 0.74), "torquato_coefficient": (0.1, 5.0),
}
MODEL_CHOICES = {"branch_blend": ("consistent", "piecewise"), "chain_rule": ("max", "printed"),
                 "eta_dense": ("leading", "gd99", "zero"), "base_dense": ("leading", "full")}
NUMERICS_RANGES = {
    "intervals": (4, 20000), "degree": (1, 7), "grading": (0.0, 1.0), "defect_tol": (1e-12, 1e-2),
    "max_refinements": (0, 20), "max_intervals": (4, 200000), "ipopt_tol": (1e-14, 1e-4),
    "max_iter": (1, 100000), "verify_tol": (1e-14, 1e-2), "anchor_inclination_deg": (1.0, 89.0),
    "anchor_holdup": (0.1, 100.0), "ipopt_max_intervals": (0, 200000),
    "path_defect_factor": (1.0, 1e8), "time_limit_s": (0.1, 86400.0),
}
NUMERICS_INTEGERS = {"intervals", "degree", "max_refinements", "max_intervals", "max_iter", "ipopt_max_intervals"}
NUMERICS_CHOICES = {"scheme": ("radau", "legendre"), "transformed": (True, False),
                    "method": ("auto", "newton", "ipopt")}


def _suggest(key, valid):
    close = difflib.get_close_matches(key, sorted(valid), n=1, cutoff=0.5)
    return f"; did you mean '{close[0]}'?" if close else f"; valid keys: {', '.join(sorted(valid))}"


_PI_EXPR = re.compile(r"^\s*([0-9.]*)\s*\*?\s*pi\s*(/\s*([0-9.]+))?\s*$")


def parse_angle(key, value):
    """A number, or an expression 'pi', 'pi/3', '2*pi/5' (radians)."""
    if isinstance(value, bool):
        raise CaseError(f"{key} = {value!r} is not a number")
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, str):
        m = _PI_EXPR.match(value)
        if m:
            num = float(m.group(1)) if m.group(1) else 1.0
            den = float(m.group(3)) if m.group(3) else 1.0
            return num * math.pi / den
        try:
            return float(value)
        except ValueError:
            pass
    raise CaseError(f"{key} = {value!r} is not a number or an expression like 'pi/3'")


def _check_range(key, value, spec):
    _, lo, hi, lo_open, hi_open, meaning = spec
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise CaseError(f"{key} = {value!r} must be a finite number ({meaning})")
    bad = (value <= lo if lo_open else value < lo) or (value >= hi if hi_open else value > hi)
    if bad:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise CaseError(f"{key} = {value!r} is out of range: allowed {lb}{lo:g}, {hi:g}{rb} ({meaning})")


def _check_block(block_name, block, ranges, choices, valid_names, integers=()):
    if block is None:
        return {}
    if not isinstance(block, dict):
        raise CaseError(f"{block_name} must be a mapping of keys to values, not {block!r}")
    for k, v in block.items():
        if k not in valid_names:
            raise CaseError(f"unknown key '{block_name}.{k}'" + _suggest(k, valid_names))
        if k in ranges:
            lo, hi = ranges[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise CaseError(f"{block_name}.{k} = {v!r} is not a number: allowed [{lo:g}, {hi:g}]")
            if not (lo <= v <= hi):
                raise CaseError(f"{block_name}.{k} = {v!r} is out of range: allowed [{lo:g}, {hi:g}]")
        if k in integers and (isinstance(v, bool) or not isinstance(v, int)):
            raise CaseError(f"{block_name}.{k} = {v!r} must be a whole number")
        if k in choices and v not in choices[k]:
            raise CaseError(f"{block_name}.{k} = {v!r} is not allowed: choose one of {list(choices[k])}")
    return dict(block)


class _Loader(yaml.SafeLoader):
    """YAML's safe loader that also reads 1e-3 and 5E+2 as numbers (YAML 1.2; PyYAML's
    1.1 resolver wants a dot and a signed exponent, 1.0e-3, and reads 1e-3 as a string)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                |\.[0-9_]+(?:[eE][-+][0-9]+)?
                |[-+]?\.(?:inf|Inf|INF)
                |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def yaml_load(text: str):
    """Parse YAML text with :class:`_Loader`."""
    return yaml.load(text, Loader=_Loader)


def load_yaml(path) -> dict:
    path = Path(path)
    if not path.exists():
        raise CaseError(f"case file {path} does not exist")
    try:
        data = yaml_load(path.read_text())
    except yaml.YAMLError as err:
        raise CaseError(f"{path}: not valid YAML: {err}") from None
    if not isinstance(data, dict):
        raise CaseError(f"{path}: a case file is a mapping of keys to values")
    data.setdefault("name", path.stem)
    return data


def _coerce(value: str):
    """Value of a --set override: parsed as YAML (numbers, lists, booleans), else the string."""
    try:
        return yaml_load(value)
    except yaml.YAMLError:
        return value


def apply_overrides(case: dict, overrides) -> dict:
    """Apply ``key=value`` overrides (dotted keys reach into blocks: ``numerics.intervals=120``)."""
    case = copy.deepcopy(case)
    for item in overrides or ():
        if "=" not in item:
            raise CaseError(f"--set expects key=value, got {item!r}")
        key, value = item.split("=", 1)
        key = key.strip()
        target = case
        parts = key.split(".")
        for part in parts[:-1]:
            target = target.setdefault(part, {})
            if not isinstance(target, dict):
                raise CaseError(f"--set {key}: '{part}' is not a block")
        target[parts[-1]] = _coerce(value)
    return case


def resolve(case: dict) -> list[dict]:
    """Validate a case and expand it into fully resolved single cases (defaults filled in)."""
    case = copy.deepcopy(case)
    scene = case.get("scene", "incline")
    if scene not in ("incline", "heap"):
        raise CaseError(f"scene = {scene!r} is not allowed: choose 'incline' or 'heap'")
    keys = INCLINE_KEYS if scene == "incline" else HEAP_KEYS
    valid = set(keys) | COMMON_KEYS
    for k in case:
        if k not in valid:
            raise CaseError(f"unknown key '{k}' for a {scene} case" + _suggest(k, valid))
    if scene == "heap":
        for k in ("model", "numerics"):
            if k in case:
                raise CaseError(f"'{k}' is not used by a heap case (the algebraic theory has no BVP)")
    out = {"scene": scene, "name": str(case.get("name", "case"))}
    if "description" in case:
        out["description"] = case["description"]
    list_key = "holdup" if scene == "incline" else "inclination_deg"
    for k, spec in keys.items():
        default = spec[0]
        if k not in case:
            if default is None and k not in ("normal_restitution", "tangential_restitution"):
                raise CaseError(f"missing key '{k}' ({spec[5]})")
            if default is not None:
                out[k] = default
            continue
        v = case[k]
        _no_steady_solution(scene, k, v)
        if k == "bumpiness":
            v = parse_angle(k, v)
        if k == list_key and isinstance(v, list):
            if not v:
                raise CaseError(f"{k} is an empty list")
            for x in v:
                _check_range(k, x, spec)
        else:
            _check_range(k, v, spec)
        out[k] = v
    if scene == "incline":
        has_true = ("normal_restitution" in case) or ("tangential_restitution" in case)
        if has_true:
            if "restitution" in case:
                raise CaseError("give either 'restitution' (the effective e) or 'normal_restitution' with "
                                "'tangential_restitution' (e_eff from eq. 14), not both")
            if not ("normal_restitution" in case and "tangential_restitution" in case):
                raise CaseError("'normal_restitution' and 'tangential_restitution' go together (eq. 14)")
            eff = float(effective_restitution(case["normal_restitution"], case["tangential_restitution"]))
            if not (0.0 < eff < 1.0):
                raise CaseError(f"normal_restitution = {case['normal_restitution']}, tangential_restitution = "
                                f"{case['tangential_restitution']} give an effective restitution {eff:.3f} "
                                "outside (0, 1)")
            out["restitution"] = eff
        from .solver import Numerics  # local import: solver imports config-free modules only
        mnames = {f.name for f in fields(mdl.ModelOptions)}
        nnames = {f.name for f in fields(Numerics)}
        model = _check_block("model", case.get("model"), MODEL_RANGES, MODEL_CHOICES, mnames)
        numerics = _check_block("numerics", case.get("numerics"), NUMERICS_RANGES, NUMERICS_CHOICES, nnames,
                                NUMERICS_INTEGERS)
        opts = mdl.ModelOptions(**model)
        _check_blend(opts, out["restitution"])
        out["model"] = opts.as_dict()
        out["numerics"] = Numerics(**numerics).__dict__.copy()
    values = out[list_key] if isinstance(out[list_key], list) else [out[list_key]]
    cases = []
    for v in values:
        c = copy.deepcopy(out)
        c[list_key] = float(v)
        c["id"] = f"{list_key}_{float(v):g}"
        cases.append(c)
    return cases


def _no_steady_solution(scene, key, value):
    """Inputs for which the physics admits no steady flow: say so, not just 'out of range'."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return
    if key == "restitution" and value >= 1.0:
        raise CaseError(f"restitution = {value!r}: no steady solution exists for elastic grains (e >= 1): "
                        "collisions dissipate no energy, so the work of gravity cannot be balanced and the "
                        "flow accelerates; allowed (0, 1)")
    if key == "inclination_deg" and value <= 0.0:
        raise CaseError(f"inclination_deg = {value!r}: no steady flow on a level or upward base (no driving "
                        "force); allowed (0, 90)")


def _check_blend(opts: mdl.ModelOptions, e: float):
    """The consistent blend needs p/T increasing in nu across the switch (else (32) is singular)."""
    import numpy as np
    if opts.branch_blend != "consistent":
        return
    if opts.branch_width == 0:
        raise CaseError("model.branch_width = 0 (a sharp switch) needs model.branch_blend: piecewise; the "
                        "consistent blend differentiates p/T, which jumps at nu = 0.49")
    nu = np.linspace(opts.nu_switch - 6 * opts.branch_width, opts.nu_switch + 6 * opts.branch_width, 801)
    m = mdl.material_functions(nu, np.ones_like(nu), np.ones_like(nu), e, 0.5, opts)
    if np.min(m.dphi_dnu) <= 0:
        w = opts.branch_width
        raise CaseError(f"model.branch_width = {w:g} is too small for the consistent blend at restitution "
                        f"{e:g}: p/T then decreases with nu near {opts.nu_switch} (p/T jumps down across the "
                        "switch), which makes (32) singular. Use a larger width or branch_blend: piecewise.")


def load_cases(path, overrides=()) -> list[dict]:
    """Read, override, validate and expand a case file."""
    return resolve(apply_overrides(load_yaml(path), overrides))


def theta_of(case: dict):
    """Parameter vector of an incline case."""
    from .incline import theta_vector
    return theta_vector(case["inclination_deg"], case["holdup"], case["restitution"],
                        case["chain_constant"], case["bumpiness"], case["top_pressure"],
                        case["top_flux_coefficient"])
