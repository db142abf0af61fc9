# A family of wind-smoke plumes: one simulation per constant wind strength (issue: parameter
# families). The five members are independent, so they run side by side on a Dask cluster:
#   clfluid run experiments/wind_family.yaml --quick               # one after another
#   clfluid run experiments/wind_family.yaml --quick --workers 2   # two at a time (docs/dask.md)
# The family stage `wind` expands into the simulate stages wind_s0, wind_s0.15, ..., wind_s0.6;
# other stages name a member (wind_s0.6) or the whole family (wind).
name: wind_family
description: >
  The wind-smoke plume of wind_smoke.yaml at five constant wind strengths from calm to
  0.6 m/s, the in-between of the two ends by clfluid's default interpolation, and the
  timing of the family against that interpolation.
stages:
  wind:
    kind: simulate
    description: the plume at a constant wind strength (m/s), one member per value
    config: simulations/wind_paper.yaml
    set: {wind.strength: {kind: constant, value: 0.0}}
    family:
      over: {wind.strength.value: [0, 0.15, 0.3, 0.45, 0.6]}
      labels: {wind.strength.value: s}
  interp_ends:
    kind: interpolate
    description: clfluid's default in-between of the calm and the strongest member at t = 0.5
    config: interpolations/wind_smoke.yaml
    inputs: {first: wind_s0, second: wind_s0.6}
    set: {t: {kind: constant, value: 0.5}}
  timing:
    kind: report
    description: the family's simulations, together, against the interpolation of its ends
    inputs: {inputs: wind, interpolation: interp_ends}
    options:
      labels: {inputs: "the family's five simulations, together"}
quick:
  simulate.grid.resolution: [48, 48, 24]
  simulate.grid.cell_size: 0.02
  simulate.time.dt: 0.04
  simulate.time.steps: 90
