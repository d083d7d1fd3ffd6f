"""Case files: schema, defaults, overrides, validation with helpful errors.

A case file is YAML.  The ``scene`` key chooses what is assembled:

* ``incline`` (default): steady flow over a rigid bumpy base (the BVP).
  Top-level keys: ``inclination_deg``, ``holdup`` (particle diameters; a number
  or a list, each entry run as its own case), ``restitution`` (the effective e)
  or ``normal_restitution`` + ``tangential_restitution`` (e_eff from eq. 14),
  ``chain_constant`` (c), ``bumpiness`` (psi in radians; a number or an
  expression such as ``pi/3``), ``top_pressure`` (0.037 of eq. 39),
  ``top_flux_coefficient`` (1 of eq. 41), and the blocks ``model`` (see
  :class:`kinetic_bvp.physics.model.ModelOptions`) and ``numerics`` (see
  :class:`kinetic_bvp.scenes.incline.solver.Numerics`).
* ``heap``: the algebraic theory of a heap flow between sidewalls.
  Keys: ``inclination_deg`` (number or list), ``width_over_d``,
  ``sidewall_friction``, ``yield_ratio``, ``restitution``, ``chain_constant``.

Errors are :class:`CaseError` (a ``ValueError``) and name the file, the key,
the value and the allowed range; an unknown key names the closest valid key.

Reading is bounded (:func:`read_yaml_file`, :class:`_Loader`): a file of at most
:data:`MAX_FILE_BYTES`, UTF-8, YAML without duplicate keys, with at most
:data:`MAX_ALIASES` aliases, :data:`MAX_NODES` nodes once aliases are expanded and
nesting :data:`MAX_DEPTH` deep, all checked before anything is expanded.  Free-text
keys (``name``, ``description``) must be strings; ``name`` becomes a folder and
obeys :data:`kinetic_bvp.io.files.PATH_PART_RULE` (the default name, a file's stem, is
sanitised instead).  Booleans must be YAML booleans (``true``/``false``).
"""
from __future__ import annotations

import copy
import difflib
import math
import re
from dataclasses import dataclass, fields
from pathlib import Path

import yaml

from . import files as kio
from ..physics import model as mdl
from ..physics.constitutive import effective_restitution
from ..scenes import DEFAULT_SCENE, SCENES
from ..scenes.incline.numerics import Numerics
from ..schema import key, spec_of


class CaseError(ValueError):
    """A case file or override that cannot be run; the message says why and what is allowed."""


@dataclass(frozen=True)
class InclineCase:
    """The top-level keys of an incline case file (the ``model`` block is
    :class:`~kinetic_bvp.physics.model.ModelOptions`, ``numerics``
    :class:`~kinetic_bvp.scenes.incline.solver.Numerics`); each field's metadata holds its
    allowed values, unit, meaning and reason (:func:`kinetic_bvp.schema.key`)."""

    inclination_deg: float | None = key(None, unit="deg", meaning="inclination of the base in degrees",
        interval=(0.0, 90.0, True, True), required=True,
        why="no driving force at 0; 90 is a wall")
    holdup: float | None = key(None, unit="d", meaning="volume of grains per unit base area, in diameters",
        interval=(0.0, 1000.0, True, False), required=True,
        why="grains per unit base area, in d; 1000 d is far beyond any measured flow")
    restitution: float | None = key(0.6, meaning="effective coefficient of restitution e",
        interval=(0.0, 1.0, True, True),
        why="JB: \"We take e = 0.60\"; e = 1 dissipates nothing, so there is no steady flow")
    normal_restitution: float | None = key(None, meaning="true normal restitution (with tangential_restitution)",
        interval=(0.0, 1.0, True, False),
        why="e of eq. (14), with `tangential_restitution` instead of `restitution`; at e = 0 eq. (14) gives no e_eff in (0, 1) for any beta_0")
    tangential_restitution: float | None = key(None, meaning="tangential restitution beta0 (eq. 12-14)",
        interval=(-1.0, 1.0, False, False),
        why="beta_0 of eqs. (12)-(14), from -1 (smooth) to 1 (perfectly rough)")
    chain_constant: float | None = key(0.5, meaning="chain-length constant c of eq. (17)",
        interval=(0.0, 10.0, True, False),
        why="JB: c = 0.50; the chain length of (20) vanishes at c = 0")
    bumpiness: float | None = key(math.pi / 3, unit="rad", meaning="bumpiness psi of the base, radians",
        interval=(0.0, math.pi / 2, True, False),
        why="JB: psi = pi/3; psi = 0 is a flat wall with unbounded slip (37)")
    top_pressure: float | None = key(0.037, unit="rho_s g d", meaning="top pressure / (rho_s g d), eq. (39)",
        interval=(0.0, 1.0, True, False),
        why="eq. (39), p = 0.037 rho_s g d at the top (NOTES.md)")
    top_flux_coefficient: float | None = key(1.0, meaning="coefficient of eq. (41)",
        interval=(0.0, 10.0, False, False),
        why="eq. (41), coefficient 1 as printed (NOTES.md)")


@dataclass(frozen=True)
class HeapCase:
    """The keys of a heap case file (the algebraic theory of :mod:`kinetic_bvp.scenes.heap.theory`)."""

    inclination_deg: float | None = key(None, unit="deg", meaning="inclination of the heap surface in degrees",
        interval=(0.0, 90.0, True, True), required=True,
        why="the free surface's slope")
    width_over_d: float | None = key(None, unit="d", meaning="channel width W/d",
        interval=(0.0, 1000000.0, True, False), required=True,
        why="the channel width W/d")
    sidewall_friction: float | None = key(0.25, meaning="sidewall friction coefficient mu_w",
        interval=(0.0, 2.0, True, False),
        why="mu_w of Fig. 3")
    yield_ratio: float | None = key(0.4, meaning="stress ratio alpha at the base of the flow",
        interval=(0.0, 2.0, True, False),
        why="alpha of Fig. 3, the stress ratio at the base of the flow")
    restitution: float | None = key(0.6, meaning="effective coefficient of restitution e",
        interval=(0.0, 1.0, True, True),
        why="as for the incline")
    chain_constant: float | None = key(0.5, meaning="chain-length constant c",
        interval=(0.0, 10.0, True, False),
        why="JB: c = 0.50")


def _key_table(cls) -> dict:
    """key -> (default, lower, upper, lower_open, upper_open, meaning), the form the checks read."""
    return {k: (None if sp.required else sp.default, sp.lo, sp.hi, sp.lo_open, sp.hi_open, sp.meaning)
            for k, sp in spec_of(cls).items()}


def _ranges(cls) -> dict:
    return {k: (int(sp.lo), int(sp.hi)) if sp.whole else (sp.lo, sp.hi)
            for k, sp in spec_of(cls).items() if sp.interval}


def _choices(cls) -> dict:
    return {k: sp.choices for k, sp in spec_of(cls).items() if not sp.interval}


#: The blocks of a case file and the dataclass that declares each (the order of docs/inputs.md).
SCHEMA = (("incline", InclineCase), ("heap", HeapCase), ("model", mdl.ModelOptions), ("numerics", Numerics))


def inputs_table() -> str:
    """The table of every key of a case file, as docs/inputs.md shows it between its
    ``ranges`` markers: generated from the dataclasses' field metadata (``tests/interface/test_ranges.py``
    checks that the page holds exactly this text, and that the code behaves as it says)."""
    lines = ["| block | key | allowed | default | unit | why |", "|---|---|---|---|---|---|"]
    for block, cls in SCHEMA:
        for k, sp in spec_of(cls).items():
            lines.append(f"| {block} | `{k}` | {sp.allowed_text()} | {sp.default_text()} | {sp.unit} | {sp.why} |")
    return "\n".join(lines) + "\n"


# the checks' tables, generated from the dataclasses (docs/inputs.md is generated from them too)
INCLINE_KEYS = _key_table(InclineCase)
HEAP_KEYS = _key_table(HeapCase)
CASE_KEYS = {"incline": INCLINE_KEYS, "heap": HEAP_KEYS}      # by scene (kinetic_bvp.scenes.SCENES)
COMMON_KEYS = {"scene", "name", "description", "model", "numerics"}
MAX_DESCRIPTION = 10000         # characters of the free-text description
MAX_LIST_CASES = 10000          # entries of a hold-up (or heap inclination) list

MODEL_RANGES = _ranges(mdl.ModelOptions)
MODEL_CHOICES = _choices(mdl.ModelOptions)
NUMERICS_RANGES = _ranges(Numerics)
NUMERICS_CHOICES = _choices(Numerics)
NUMERICS_INTEGERS = {k for k, sp in spec_of(Numerics).items() if sp.whole}



def _suggest(key, valid):
    if not isinstance(key, str):
        return f"; keys are names (a {type(key).__name__} is not); valid keys: {', '.join(sorted(valid))}"
    close = difflib.get_close_matches(key, sorted(valid), n=1, cutoff=0.5)
    return f"; did you mean '{close[0]}'?" if close else f"; valid keys: {', '.join(sorted(valid))}"


_NUM = r"(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?"
_PI_EXPR = re.compile(rf"^\s*(?:({_NUM})\s*\*?\s*)?pi\s*(?:/\s*({_NUM}))?\s*$")


def parse_angle(key, value):
    """A number, or an expression 'pi', 'pi/3', '2*pi/5', '0.5pi' (radians)."""
    if isinstance(value, bool):
        raise CaseError(f"{key} = {value!r} is not a number")
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, str):
        m = _PI_EXPR.match(value)
        if m:
            num = float(m.group(1)) if m.group(1) else 1.0
            den = float(m.group(2)) if m.group(2) else 1.0
            if den == 0.0:
                raise CaseError(f"{key} = {value!r} divides by zero: give a number or an expression like 'pi/3'")
            out = num * math.pi / den
            if not math.isfinite(out):
                raise CaseError(f"{key} = {value!r} is not a finite angle")
            return out
        if re.fullmatch(rf"\s*[-+]?{_NUM}\s*", value):
            return float(value)
    raise CaseError(f"{key} = {value!r} is not a number or an expression like 'pi/3', '2*pi/5'")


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
        if k in ranges and not (isinstance(v, bool) or not isinstance(v, (int, float))) and not math.isfinite(v):
            lo, hi = ranges[k]
            raise CaseError(f"{block_name}.{k} = {v!r} must be a finite number: allowed [{lo:g}, {hi:g}]")
        if k in ranges:
            lo, hi = ranges[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise CaseError(f"{block_name}.{k} = {v!r} is not a number: allowed [{lo:g}, {hi:g}]")
            if not (lo <= v <= hi):
                raise CaseError(f"{block_name}.{k} = {v!r} is out of range: allowed [{lo:g}, {hi:g}]")
        if k in integers and (isinstance(v, bool) or not isinstance(v, int)):
            raise CaseError(f"{block_name}.{k} = {v!r} must be a whole number")
        if k in choices and not _is_choice(v, choices[k]):
            allowed = ", ".join(repr(c).lower() if isinstance(c, bool) else repr(c) for c in choices[k])
            raise CaseError(f"{block_name}.{k} = {v!r} is not allowed: choose one of {allowed}")
    return dict(block)


def _is_choice(value, allowed) -> bool:
    """``value`` is one of ``allowed`` with the same type (1 is not True, 0.0 is not False)."""
    return any(type(value) is type(c) and value == c for c in allowed)


MAX_FILE_BYTES = 1_000_000     # a case, sweep or fit file
MAX_ALIASES = 100              # YAML aliases (*name) in one document
MAX_NODES = 100_000            # nodes of a document with its aliases expanded
MAX_DEPTH = 50                 # nesting of sequences and mappings


class YAMLLimitError(yaml.YAMLError):
    """A YAML document beyond the documented limits, or with a duplicate key."""


class _Loader(yaml.SafeLoader):
    """YAML's safe loader, bounded and strict.

    * reads 1e-3 and 5E+2 as numbers (YAML 1.2; PyYAML's 1.1 resolver wants a dot and
      a signed exponent, 1.0e-3, and reads 1e-3 as a string);
    * refuses a duplicate key in a mapping (YAML says keys are unique; PyYAML keeps the last);
    * refuses more than :data:`MAX_ALIASES` aliases, nesting deeper than :data:`MAX_DEPTH`,
      and a document of more than :data:`MAX_NODES` nodes once its aliases are expanded,
      counted on the composed node graph before any Python object is built (an alias
      "bomb" of a few hundred bytes would otherwise expand to gigabytes when written out).
    """

    def __init__(self, stream):
        super().__init__(stream)
        self._aliases = 0
        self._depth = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                ev = self.peek_event()
                raise YAMLLimitError(f"more than {MAX_ALIASES} aliases (*name) at line {ev.start_mark.line + 1}: "
                                     "aliases are limited to keep the expanded document small")
            return super().compose_node(parent, index)
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                ev = self.peek_event()
                raise YAMLLimitError(f"nesting deeper than {MAX_DEPTH} levels at line {ev.start_mark.line + 1}")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def get_single_node(self):
        node = super().get_single_node()
        if node is not None and self._aliases:
            _check_expanded_size(node)
        return node

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    hash(key)
                except TypeError:
                    continue              # reported by the base constructor ("unhashable key")
                if key in seen:
                    raise YAMLLimitError(f"duplicate key {key!r} at line {key_node.start_mark.line + 1} (first at "
                                         f"line {seen[key] + 1}): each key may appear once")
                seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


def _check_expanded_size(root):
    """Count the nodes of the document with every alias expanded (memoised: O(nodes))."""
    memo = {}

    def size(node):
        k = id(node)
        if k in memo:
            return memo[k]
        memo[k] = 1                      # a cycle (recursive alias) counts once, then is refused below
        if isinstance(node, yaml.SequenceNode):
            n = 1 + sum(size(c) for c in node.value)
        elif isinstance(node, yaml.MappingNode):
            n = 1 + sum(size(a) + size(b) for a, b in node.value)
        else:
            n = 1
        memo[k] = n
        if n > MAX_NODES:
            raise YAMLLimitError(f"the document expands to more than {MAX_NODES} nodes through its aliases "
                                 f"(at line {node.start_mark.line + 1})")
        return n
    size(root)


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                |\.[0-9_]+(?:[eE][-+][0-9]+)?
                |[-+]?\.(?:inf|Inf|INF)
                |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def yaml_load(text: str):
    """Parse YAML text with :class:`_Loader` (bounded, no duplicate keys)."""
    return yaml.load(text, Loader=_Loader)


def yaml_error_text(err: Exception) -> str:
    """A YAML error as one line: what is wrong and where."""
    if isinstance(err, YAMLLimitError):
        return str(err)
    problem = getattr(err, "problem", None) or str(err)
    mark = getattr(err, "problem_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    ctx = getattr(err, "context", None)
    text = f"{problem}{where}" + (f" ({ctx})" if ctx else "")
    return " ".join(text.split())


def read_yaml_file(path, what: str = "case file"):
    """Read and parse a YAML file; every way it can fail is a one-line :class:`CaseError`
    naming the file: missing, a folder, too large, unreadable, not UTF-8, not valid YAML,
    beyond the limits of :class:`_Loader`."""
    p = Path(path)
    try:
        if not p.exists():
            raise CaseError(f"{what} {path} does not exist")
        if p.is_dir():
            raise CaseError(f"{what} {path} is a folder; give a YAML file")
        if not p.is_file():
            raise CaseError(f"{what} {path} is not a regular file (a device, pipe or socket); give a YAML file")
        with open(p, "rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)      # never more, whatever the size claims
        if len(raw) > MAX_FILE_BYTES:
            raise CaseError(f"{what} {path} has more than {MAX_FILE_BYTES} bytes: at most {MAX_FILE_BYTES} are read")
    except OSError as err:
        raise CaseError(f"{what} {path} cannot be read: {err.strerror or err}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise CaseError(f"{what} {path} is not UTF-8 text (byte {err.start}: {raw[err.start:err.start + 1]!r}); "
                        "save it as UTF-8") from None
    if "\x00" in text:
        raise CaseError(f"{what} {path} is not a text file (it holds NUL bytes)")
    try:
        return yaml_load(text)
    except yaml.YAMLError as err:
        raise CaseError(f"{what} {path}: not valid YAML: {yaml_error_text(err)}") from None


def load_yaml(path, what: str = "case file") -> dict:
    """A case (or fit) file as a mapping; its ``name`` defaults to the file's stem, sanitised
    to :data:`kinetic_bvp.io.files.PATH_PART_RULE`."""
    data = read_yaml_file(path, what)
    if not isinstance(data, dict):
        raise CaseError(f"{what} {path}: a {what} is a mapping of keys to values, not "
                        f"{'an empty file' if data is None else 'a ' + type(data).__name__}")
    data.setdefault("name", kio.sanitise_path_part(Path(path).stem))
    return data


def _coerce(value: str):
    """Value of a --set override: parsed as YAML (numbers, lists, booleans), else the string."""
    try:
        return yaml_load(value)
    except (yaml.YAMLError, RecursionError):
        return value


def apply_overrides(case: dict, overrides) -> dict:
    """Apply ``key=value`` overrides (dotted keys reach into blocks: ``numerics.intervals=120``)."""
    case = copy.deepcopy(case)
    for item in overrides or ():
        if not isinstance(item, str):
            raise CaseError(f"--set expects key=value text, got {item!r}")
        try:
            item.encode("utf-8")
        except UnicodeEncodeError:
            raise CaseError(f"--set {ascii(item)}: not UTF-8 text") from None
        if "=" not in item:
            raise CaseError(f"--set expects key=value, got {item!r}")
        key, value = item.split("=", 1)
        key = key.strip()
        parts = key.split(".")
        if not all(parts):
            raise CaseError(f"--set {item!r}: the key {key!r} is empty or has an empty part; "
                            "use key=value or block.key=value")
        target = case
        for part in parts[:-1]:
            if target.get(part) is None:           # absent, or an empty block in the file (numerics:)
                target[part] = {}
            target = target[part]
            if not isinstance(target, dict):
                raise CaseError(f"--set {key}: '{part}' is not a block (it holds {target!r})")
        target[parts[-1]] = _coerce(value)
    return case


def resolve(case: dict) -> list[dict]:
    """Validate a case and expand it into fully resolved single cases (defaults filled in)."""
    if not isinstance(case, dict):
        raise CaseError(f"a case is a mapping of keys to values, not {type(case).__name__}")
    case = copy.deepcopy(case)
    scene = case.get("scene", DEFAULT_SCENE)
    if not isinstance(scene, str) or scene not in SCENES:
        raise CaseError(f"scene = {scene!r} is not allowed: choose " + " or ".join(map(repr, SCENES)))
    sc = SCENES[scene]
    keys = CASE_KEYS[scene]
    valid = set(keys) | COMMON_KEYS
    for k in case:
        if k not in valid:
            article = "an" if scene == "incline" else "a"
            raise CaseError(f"unknown key '{k}' for {article} {scene} case" + _suggest(k, valid))
    for k in ("model", "numerics"):
        if k in case and k not in sc.blocks:
            raise CaseError(f"'{k}' is not used by a {scene} case (the algebraic theory has no BVP)")
    out = {"scene": scene, "name": kio.check_path_part("name", case.get("name", "case"))}
    if "description" in case:
        out["description"] = check_free_text("description", case["description"])
    list_key = sc.list_key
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
            if len(v) > MAX_LIST_CASES:
                raise CaseError(f"{k} lists {len(v)} values: at most {MAX_LIST_CASES} cases per file "
                                "(use a sweep for more)")
            for x in v:
                _check_range(k, x, spec)
        else:
            _check_range(k, v, spec)
        out[k] = v
    if sc.bvp:
        has_true = ("normal_restitution" in case) or ("tangential_restitution" in case)
        if has_true:
            if "restitution" in case:
                raise CaseError("give either 'restitution' (the effective e) or 'normal_restitution' with "
                                "'tangential_restitution' (e_eff from eq. 14), not both")
            if not ("normal_restitution" in case and "tangential_restitution" in case):
                raise CaseError("'normal_restitution' and 'tangential_restitution' go together (eq. 14)")
            import numpy as np
            with np.errstate(invalid="ignore"):         # e_eff^2 < 0 -> NaN, reported below
                eff = float(effective_restitution(np.float64(case["normal_restitution"]),
                                                  np.float64(case["tangential_restitution"])))
            if math.isnan(eff):
                raise CaseError(f"normal_restitution = {case['normal_restitution']}, tangential_restitution = "
                                f"{case['tangential_restitution']}: eq. (14) gives (1 - e_eff^2)/4 above 1/4, "
                                "more dissipation than even e_eff = 0 stands for, so there is no real "
                                "effective restitution; raise normal_restitution or move "
                                "tangential_restitution towards -1 or 1")
            if not (0.0 < eff < 1.0):
                raise CaseError(f"normal_restitution = {case['normal_restitution']}, tangential_restitution = "
                                f"{case['tangential_restitution']} give an effective restitution {eff:.3f} "
                                "outside (0, 1)")
            out["restitution"] = eff
        mnames = {f.name for f in fields(mdl.ModelOptions)}
        nnames = {f.name for f in fields(Numerics)}
        model = _check_block("model", case.get("model"), MODEL_RANGES, MODEL_CHOICES, mnames)
        numerics = _check_block("numerics", case.get("numerics"), NUMERICS_RANGES, NUMERICS_CHOICES, nnames,
                                NUMERICS_INTEGERS)
        opts = mdl.ModelOptions(**model)
        num = Numerics(**numerics)
        _check_cross_keys(opts, num)
        _check_blend(opts, out["restitution"], num)
        out["model"] = opts.as_dict()
        out["numerics"] = num.__dict__.copy()
    values = out[list_key] if isinstance(out[list_key], list) else [out[list_key]]
    cases = []
    for v in values:
        c = copy.deepcopy(out)
        c[list_key] = float(v)
        c["id"] = f"{list_key}_{float(v):g}"
        cases.append(c)
    return cases


def check_free_text(key, value, limit: int = MAX_DESCRIPTION) -> str:
    """A free-text key (``description``): a string of printable text, at most ``limit`` characters."""
    if not isinstance(value, str):
        raise CaseError(f"{key} = {_short(value)} must be text (a string), not a {type(value).__name__}; "
                        "quote it if YAML reads it as something else")
    if len(value) > limit:
        raise CaseError(f"{key} has {len(value)} characters: at most {limit}")
    if any(ord(ch) < 32 and ch not in "\t\n\r" for ch in value):
        raise CaseError(f"{key} = {_short(value)} holds control characters")
    return value


def _short(value, n: int = 60) -> str:
    r = repr(value)
    return r if len(r) <= n else r[:n - 3] + "..."


def _check_cross_keys(opts, num):
    """Constraints between keys, each with its own message."""
    if not opts.nu_switch < opts.nu_singular:
        raise CaseError(f"model.nu_switch = {opts.nu_switch:g} must be below model.nu_singular = "
                        f"{opts.nu_singular:g}: the dense branch lies between the switch and the singularity "
                        "(0.49 and 0.60 in the paper)")
    edge = opts.nu_switch + 3 * opts.branch_width
    if opts.branch_width > 0 and edge >= opts.nu_singular:
        raise CaseError(f"model.branch_width = {opts.branch_width:g} is too wide: the blend around "
                        f"model.nu_switch = {opts.nu_switch:g} reaches nu = {edge:.3g} (3 widths), at or beyond "
                        f"model.nu_singular = {opts.nu_singular:g}; allowed below "
                        f"{(opts.nu_singular - opts.nu_switch) / 3:.3g}")
    if num.intervals > num.max_intervals:
        raise CaseError(f"numerics.intervals = {num.intervals} exceeds numerics.max_intervals = "
                        f"{num.max_intervals}: the initial mesh must fit under the refinement cap")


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


def _check_blend(opts: mdl.ModelOptions, e: float, num=None):
    """The consistent blend needs p/T increasing in nu across the switch (else (32) is singular).
    With exact interfaces (branch_width 0) the blend is the smoothed start, of width
    numerics.homotopy_width."""
    import numpy as np
    from dataclasses import replace
    if opts.branch_blend != "consistent":
        return
    name = "model.branch_width"
    if opts.branch_width == 0:
        if num is None:
            return
        name, opts = "numerics.homotopy_width", replace(opts, branch_width=num.homotopy_width)
    nu = np.linspace(opts.nu_switch - 6 * opts.branch_width, opts.nu_switch + 6 * opts.branch_width, 801)
    m = mdl.material_functions(nu, np.ones_like(nu), np.ones_like(nu), e, 0.5, opts)
    if not np.all(np.isfinite(m.dphi_dnu)) or np.min(m.dphi_dnu) <= 0:
        w = opts.branch_width
        raise CaseError(f"{name} = {w:g} is too small for the consistent blend at restitution "
                        f"{e:g}: p/T then decreases with nu near {opts.nu_switch} (p/T jumps down across the "
                        "switch), which makes (32) singular. Use a larger width or branch_blend: piecewise.")


def load_cases(path, overrides=()) -> list[dict]:
    """Read, override, validate and expand a case file (errors name the file)."""
    with in_file(path):
        return resolve(apply_overrides(load_yaml(path), overrides))


class in_file:
    """Context manager: a :class:`CaseError` raised inside names ``path`` (once)."""

    def __init__(self, path, what: str = ""):
        self.prefix = f"{what + ' ' if what else ''}{path}: "
        self.path = str(path)

    def __enter__(self):
        return self

    def __exit__(self, typ, err, tb):
        if isinstance(err, CaseError) and self.path not in str(err):
            raise CaseError(self.prefix + str(err)) from None
        return False


def theta_of(case: dict):
    """Parameter vector of an incline case."""
    from ..scenes.incline.problem import theta_vector
    return theta_vector(case["inclination_deg"], case["holdup"], case["restitution"],
                        case["chain_constant"], case["bumpiness"], case["top_pressure"],
                        case["top_flux_coefficient"])
