# How dense must a family be? (issue: parameter families)
#   clfluid run experiments/family_density.yaml            # the paper's wind grid, 9 members: ~5 min + the study
#   clfluid run experiments/family_density.yaml --quick    # (48, 48, 24), 90 steps
# Nine wind-smoke plumes at constant wind 0, 0.075, ..., 0.6 m/s. Every member with
# neighbours 1, 2 or 4 members away on both sides is interpolated from them (clfluid's
# default interpolation, linear weights) and scored against its own simulation, beside the
# cross-fade of the same neighbours (clfluid/validation/density.py); spacing 4 is the
# validation study's wind case, 0 and 0.6 m/s for 0.3 m/s.
name: family_density
description: >
  Each member of a nine-member wind family interpolated from neighbours further and further
  apart: how the in-between's error grows with the family's spacing.
stages:
  wind:
    kind: simulate
    description: the plume at a constant wind strength (m/s), one member per value
    config: simulations/wind_paper.yaml
    set: {wind.strength: {kind: constant, value: 0.0}}
    family:
      over: {wind.strength.value: [0, 0.075, 0.15, 0.225, 0.3, 0.375, 0.45, 0.525, 0.6]}
      labels: {wind.strength.value: s}
  density:
    kind: family_study
    description: every member from its neighbours at spacings 1, 2 and 4, against its own simulation
    config: interpolations/wind_smoke.yaml
    inputs: {family: wind}
    options:
      spacings: [1, 2, 4]
      # before the smoke leaves the grid (30..75), and most of the run (30..177)
      windows: {early: [30, 75], late: [30, 177]}
      windows_at: 180
  density_figure:
    kind: figure
    figure: density
    description: the in-between's image error against the spacing of its neighbours
    inputs: {study: density}
    options: {parameter: "wind strength of the held-out member (m/s)", window: late}
quick:
  simulate.grid.resolution: [48, 48, 24]
  simulate.grid.cell_size: 0.02
  simulate.time.dt: 0.04
  simulate.time.steps: 90
