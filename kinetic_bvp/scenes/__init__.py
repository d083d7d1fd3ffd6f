"""The scenes: each owns its problem, its starts, its solution and its diagnosis.

:mod:`kinetic_bvp.scenes.incline` (the BVP of a steady flow down a bumpy incline, solved by the
generic core of :mod:`kinetic_bvp.bvp`) and :mod:`kinetic_bvp.scenes.heap` (the algebraic theory
of heap flows between frictional sidewalls).
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Scene:
    """What the rest of the package needs to know of a scene, in one place.

    ``list_key``: the key a case file may give as a list (one case per entry); ``blocks``: the
    blocks of a case file it takes; ``bvp``: whether it is solved as a boundary-value problem (the
    Jacobian report, fits and sensitivities apply); ``chained``: whether its cases that differ only
    in ``list_key`` form a continuation chain (warm starts, one task of a sweep).
    """

    name: str
    list_key: str
    blocks: tuple = ()
    bvp: bool = False
    chained: bool = False


SCENES = {
    "incline": Scene("incline", "holdup", ("model", "numerics"), bvp=True, chained=True),
    "heap": Scene("heap", "inclination_deg"),
}
DEFAULT_SCENE = "incline"


def scene_of(case: dict) -> Scene:
    """The :class:`Scene` of a case dict (the default when it names none)."""
    return SCENES[case.get("scene", DEFAULT_SCENE)]
