"""The physics: every formula of the paper once, on numpy arrays and CasADi symbols alike.

:mod:`backend` (one formula, two array types), :mod:`constitutive` (Garzo-Dufty relations, the
effective restitution, chain length), :mod:`rheology` (the homogeneous-shear rheology),
:mod:`boundary` (Richman's bumpy base, the free surface), :mod:`model` (the incline's ODEs, its
parameters and options), :mod:`reference` (the paper's published numbers).  Physics imports no
numerics: nothing here knows of meshes or solvers.
"""
