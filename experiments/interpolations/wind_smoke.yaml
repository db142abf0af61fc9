# clfluid's default interpolation of the wind-smoke case (the stage interp of
# experiments/wind_smoke.yaml; the experiment fills in `inputs`): the calm and the windy
# plume, each with a centre curve tracked from its source to where its smoke ends or
# leaves the grid, matched station by station, deformed by the tube map (fold-free near
# the curves, mass kept) and blended with t ramping 0 -> 1, frame k with frame k.
# Why these settings: docs/validation.md (measured against held-out simulations).
# The paper's own setting is interpolations/wind_smoke_paper.yaml.
# Lengths are in cells of the view plane (x right, y up); see clfluid/config/interpolation.py.
name: wind_smoke_interp
centre_lines:
  first: auto
  second: auto
  auto: {method: track, threshold: 0.1, smooth: 2.0, per_frame: true, half_width: 0.15, min_radius: 0.125}
  correspondence: fraction      # the same fraction of each curve's length: fronts meet fronts
  step: 2.0
deformation: {method: tube, width: true, conserve_mass: true, falloff: [3.0, 6.0], space: view-plane}
t: {kind: ramp, start: 0.0, end: 1.0}   # calm at the first frame, windy at the last, like Fig. 3a's ramp
speed: {mode: none}             # the same simulated time from both inputs: the best alignment measured
