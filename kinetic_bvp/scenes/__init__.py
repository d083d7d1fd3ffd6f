"""The scenes: each owns its problem, its starts, its solution and its diagnosis.

:mod:`kinetic_bvp.scenes.incline` (the BVP of a steady flow down a bumpy incline, solved by the
generic core of :mod:`kinetic_bvp.bvp`) and :mod:`kinetic_bvp.scenes.heap` (the algebraic theory
of heap flows between frictional sidewalls).
"""
