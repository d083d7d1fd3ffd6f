"""Studies on top of the scenes: :mod:`runner` (a case file), :mod:`sweep` (parameter sweeps,
parallel and resumable), :mod:`envelope` (where steady flows exist), :mod:`fit` (material
parameters from measured flows), :mod:`baseline` (scipy's ``solve_bvp`` on the same problem),
:mod:`jacobian` (inspection of the collocation Jacobian).  Studies use scenes only through their
public functions."""
