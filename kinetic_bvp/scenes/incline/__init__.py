"""The incline scene: steady dense flow down a bumpy incline (the paper's Sec. 2-4).

:mod:`problem` (the scene as a :class:`~kinetic_bvp.bvp.problem.BVP`, in the transformed or
physical states), :mod:`starts` (dense-core guesses and shooting from the free surface),
:mod:`solver` (``InclineSolver``: anchors, continuation and refinement on the generic core),
:mod:`solution` (profiles, verification, save and load), :mod:`diagnosis` (what a solution is
physically and why a case failed), :mod:`sensitivity` (implicit-function
derivatives of H, U and q), :mod:`figures` (the profile and overview figures).
"""
