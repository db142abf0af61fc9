# A 2D family: the locomotive's smoke over a 3 x 3 grid of wind strength x train speed
# (issue: parameter families). Nine independent simulations: run them on a Dask cluster,
#   clfluid run experiments/family_grid.yaml --quick --workers 2   # docs/dask.md
# The family stage `loco` expands into loco_s0_v0.2, loco_s0_v0.3, ..., loco_s0.3_v0.4
# (s: the wind strength in m/s, v: the train's speed in m/s); the in-betweens of any point
# of the grid come from its four corners (clfluid.experiment.family.Family.bracket).
name: family_grid
description: >
  Smoke from the locomotive's chimney for three wind strengths (a wind blowing the way the
  train goes, 0 to 0.3 m/s) and three train speeds (0.2 to 0.4 m/s), the in-between of two speeds in
  still air by clfluid's default interpolation, and the timing of the whole family.
stages:
  loco:
    kind: simulate
    description: the locomotive at one wind strength and one train speed
    config: simulations/locomotive.yaml
    family:
      over: {wind.strength.value: [0, 0.15, 0.3], sources.0.moving_velocity.0: [0.2, 0.3, 0.4]}
      labels: {wind.strength.value: s, sources.0.moving_velocity.0: v}
  interp_speeds:
    kind: interpolate
    description: clfluid's default in-between of the slow and the fast train in still air
    config: interpolations/locomotive.yaml
    inputs: {first: loco_s0_v0.2, second: loco_s0_v0.4}
  # the in-betweens of the nodes held out from the grid's corners: the centre from all four
  # (bilinear weights), the middle of each edge from its two ends
  centre:
    kind: interpolate
    description: wind 0.15 m/s, train 0.3 m/s from the four corners
    config: interpolations/locomotive.yaml
    inputs: {members: [loco_s0_v0.2, loco_s0.3_v0.2, loco_s0_v0.4, loco_s0.3_v0.4]}
    options: {weights: [0.25, 0.25, 0.25, 0.25]}
  calm_mid:
    kind: interpolate
    description: still air, train 0.3 m/s from 0.2 and 0.4 m/s
    config: interpolations/locomotive.yaml
    inputs: {members: [loco_s0_v0.2, loco_s0_v0.4]}
    options: {weights: [0.5, 0.5]}
  windy_mid:
    kind: interpolate
    description: wind 0.3 m/s, train 0.3 m/s from 0.2 and 0.4 m/s
    config: interpolations/locomotive.yaml
    inputs: {members: [loco_s0.3_v0.2, loco_s0.3_v0.4]}
    options: {weights: [0.5, 0.5]}
  slow_mid:
    kind: interpolate
    description: train 0.2 m/s, wind 0.15 m/s from still air and 0.3 m/s
    config: interpolations/locomotive.yaml
    inputs: {members: [loco_s0_v0.2, loco_s0.3_v0.2]}
    options: {weights: [0.5, 0.5]}
  fast_mid:
    kind: interpolate
    description: train 0.4 m/s, wind 0.15 m/s from still air and 0.3 m/s
    config: interpolations/locomotive.yaml
    inputs: {members: [loco_s0_v0.4, loco_s0.3_v0.4]}
    options: {weights: [0.5, 0.5]}
  plane:
    kind: figure
    figure: family_plane
    description: the in-betweens beside the held-out simulations, laid out on the parameter plane
    inputs: {members: loco, interpolations: [centre, calm_mid, windy_mid, slow_mid, fast_mid]}
    options:
      keys: [wind.strength.value, sources.0.moving_velocity.0]
      labels: ["wind (m/s)", "train (m/s)"]
      frame: 0.75
  timing:
    kind: report
    description: the nine simulations, together, against one interpolation
    inputs: {inputs: loco, interpolation: interp_speeds}
    options:
      labels: {inputs: "the family's nine simulations, together"}
quick:
  simulate.grid.resolution: [64, 64, 32]
  simulate.grid.cell_size: 0.03
  simulate.time.dt: 0.04
  simulate.time.steps: 90
