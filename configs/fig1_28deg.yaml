# Fig. 1 / Fig. 2 of Jenkins & Berzi: steady flow over a bumpy base at 28 degrees.
scene: incline
name: fig1_28deg
description: Paper's Fig. 1 and Fig. 2 case, e = 0.60, c = 0.50, psi = pi/3
inclination_deg: 28
# hold-up (volume of grains per unit base area) in particle diameters; each is its own case
# At 28 deg the model has two steady solutions at each of these hold-ups, one with a dense base
# (pinned at nu = 0.49 at hold-ups 5 and 6) and one with a collisional base layer; they meet at a
# fold at hold-up 3.08. Fig. 1 follows the one reached from the dense 22-deg flow by continuation
# in inclination at hold-up 10 (the chain's start); docs/model.md gives both.
holdup: [5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24]
restitution: 0.60        # effective e (eq. 14); e = 0.92, beta0 = 0.25 for the glass beads
chain_constant: 0.50     # c of eq. (17)
bumpiness: pi/3          # psi, radians
top_pressure: 0.037      # eq. (39): p = 0.037 rho_s g d at the top
top_flux_coefficient: 1.0  # eq. (41)
model:
  branch_width: 0        # the switch at nu = 0.49 as exact interfaces (docs/model.md)
  branch_blend: consistent  # its reading: p continuous, nu jumps (docs/model.md)
  chain_rule: max
  chain_width: 0         # the chain-length switch of (33) as an exact interface too
  eta_dense: leading
  base_dense: leading
numerics:                # chosen by the work-precision study (docs/benchmarks.md)
  intervals: 50
  degree: 3
  scheme: legendre
  defect_tol: 1.0e-3
