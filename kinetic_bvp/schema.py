"""Typed inputs: a dataclass field that carries its allowed values, unit and documentation.

Every key of a case file is a field of a dataclass -- :class:`kinetic_bvp.io.config.InclineCase`,
:class:`kinetic_bvp.io.config.HeapCase`, :class:`kinetic_bvp.physics.model.ModelOptions` (the
``model`` block), :class:`kinetic_bvp.scenes.incline.solver.Numerics` (``numerics``) -- declared
with :func:`key`.  The validation of :mod:`kinetic_bvp.io.config` and the table of
``docs/inputs.md`` are both generated from these declarations (:func:`spec_of`,
:func:`kinetic_bvp.io.config.inputs_table`), so they cannot disagree.  No dependencies: the
physics may use it.
"""
from __future__ import annotations

import math
import re
from dataclasses import MISSING, dataclass, field, fields


@dataclass(frozen=True)
class Spec:
    """What a key may hold: an interval (``lo``, ``hi``, open ends, ``whole`` for integers) or
    ``choices``; its ``meaning`` (in error messages), ``unit`` and ``why`` (the docs' reason)."""

    name: str
    default: object
    meaning: str
    why: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    whole: bool = False
    choices: tuple | None = None
    required: bool = False

    @property
    def interval(self) -> bool:
        return self.choices is None

    def allowed_text(self) -> str:
        """The allowed values as the docs write them: "(0, 90)", "[4, 20000], whole", "a, b"."""
        if self.choices is not None:
            return ", ".join(str(c).lower() if isinstance(c, bool) else str(c) for c in self.choices)
        s = f"{'(' if self.lo_open else '['}{number_text(self.lo)}, {number_text(self.hi)}{')' if self.hi_open else ']'}"
        return s + (", whole" if self.whole else "")

    def default_text(self) -> str:
        if self.required:
            return "required"
        if self.default is None:
            return "none"
        if isinstance(self.default, bool):
            return str(self.default).lower()
        if isinstance(self.default, str):
            return self.default
        return number_text(self.default)


def number_text(x) -> str:
    """A number as the docs write it: pi/k for pi over a small k, else %g with a short exponent."""
    x = float(x)
    for k in (1, 2, 3, 4, 6, 12):
        if x != 0 and math.isclose(x, math.pi / k, rel_tol=1e-12):
            return "pi" if k == 1 else f"pi/{k}"
    return re.sub(r"e\+?(-?)0*(\d)", r"e\1\2", f"{x:g}")          # 1e-06 -> 1e-6, 1e+06 -> 1e6


def key(default=None, *, why: str, meaning: str = "", unit: str = "", interval=None, whole: bool = False,
        choices=None, required: bool = False):
    """A dataclass field with its :class:`Spec` in the metadata.

    ``interval``: "(lo, hi]"-style as a tuple (lo, hi, lo_open, hi_open); ``choices``: the allowed
    values; ``required``: no default (the case must give it).
    """
    meta = {"meaning": meaning, "why": why, "unit": unit, "whole": whole, "required": required,
            "choices": tuple(choices) if choices is not None else None}
    if interval is not None:
        lo, hi, lo_open, hi_open = interval
        meta.update(lo=float(lo), hi=float(hi), lo_open=bool(lo_open), hi_open=bool(hi_open))
    return field(default=default, metadata={"spec": meta})


def spec_of(cls) -> dict:
    """name -> :class:`Spec` of every field of a dataclass declared with :func:`key`, in order."""
    out = {}
    for f in fields(cls):
        meta = f.metadata.get("spec")
        if meta is None:
            continue
        default = None if f.default is MISSING else f.default
        out[f.name] = Spec(name=f.name, default=default, **meta)
    return out
