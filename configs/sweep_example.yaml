# A small sweep over the Fig. 1 material (docs/sweeps.md):
#   kinetic-bvp sweep configs/sweep_example.yaml -o output/sweep_example --workers 2
# Two chains of 5 hold-ups each (one per inclination), resumable: run it again and every case is skipped.
base: fig1_25deg.yaml          # relative to this file
mode: grid
vary:
  inclination_deg: [24, 25]
  holdup: {start: 8, stop: 12, step: 1}
