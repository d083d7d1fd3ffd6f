# Fit of the chain constant c and the bumpiness psi to Pouliquen's (1999) flow rule
#   kinetic-bvp fit configs/fit_pouliquen.yaml -o output/fit_pouliquen      (docs/fit.md)
name: fit_pouliquen
description: >-
  c and psi fitted to points of Pouliquen's flow rule U/(gH)^1/2 = 0.136 H/h_stop (glass beads,
  h_stop of Forterre & Pouliquen 2003), sampled above h_stop at 23, 25 and 27 deg; the flow depth
  of each point is imposed and its hold-up solved for; e = 0.60 held at the paper's value
base:                    # keys of an incline case file shared by every point (material, model, numerics)
  restitution: 0.60      # effective e (eq. 14), held fixed
  chain_constant: 0.50   # the paper's values are the initial values of the free parameters
  bumpiness: pi/3
  top_pressure: 0.037
  top_flux_coefficient: 1.0
free:                    # the fitted parameters, with bounds (initial value: the base value)
  chain_constant: {bounds: [0.05, 2.0]}
  bumpiness: {bounds: [0.1, pi/2]}
data:
  pouliquen:             # points of the flow rule (kinetic_bvp.reference), H > h_stop
    inclination_deg: [23, 25, 27]      # h_stop/d = 8.5, 3.5, 1.7
    H_over_d: [12, 18, 26]
    U_relative_sigma: 0.05             # stated uncertainty of U, relative
compare: {restitution: 0.60, chain_constant: 0.50, bumpiness: pi/3}   # the paper's parameters
fit:
  approach: levenberg-marquardt        # reduced-space steps, then IPOPT on the joint NLP
  hessian: exact
  starts:                              # a second start: from the paper's values the steps end on psi's
    - {chain_constant: 0.3, bumpiness: 0.9}   # upper bound (chi2 169); from here at the lower minimum (125)
