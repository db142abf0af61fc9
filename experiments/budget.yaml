# What a budget buys (issue: guided in-betweens): the routes to one held-out member, priced in compute
#   clfluid run experiments/budget.yaml            # slow: the paper's grids, 14 simulations (~30 min on 2 cores)
#   clfluid run experiments/budget.yaml --quick    # (48, 48, 24) and (64, 64, 32): a few minutes
# For the wind plume at 0.3 m/s and the locomotive at 0.3 m/s, each held out of a family
# around it, scored against its own simulation (clfluid/validation/budget.py):
#   - coarse simulations of the target on three coarser grids over the same box;
#   - in-betweens (the default interpolation) from the members 1, 2 and 3 places away, that is
#     +-0.075, 0.15, 0.3 m/s of wind and +-0.025, 0.05, 0.1 m/s of train speed (the widest
#     pairs are the validation study's);
#   - in-betweens from the two widest pairs, guided by each coarse simulation.
# The cost is compute (run.json) as a share of the target's own simulation, measured in the run.
name: budget
description: >
  Coarse simulations, in-betweens of members further and further apart and guided in-betweens
  of the wind plume and the locomotive, scored against the held-out simulation and priced in
  compute as a share of it.
stages:
  # --- wind: the target 0.3 m/s and members around it ------------------------------------
  wind:
    kind: simulate
    description: the plume at a constant wind strength (m/s), one member per value
    config: simulations/wind_paper.yaml
    set: {wind.strength: {kind: constant, value: 0.0}}
    family:
      over: {wind.strength.value: [0, 0.15, 0.225, 0.3, 0.375, 0.45, 0.6]}
      labels: {wind.strength.value: s}
  wind_c48:
    kind: simulate
    description: the 0.3 m/s plume on (48, 48, 24), the same box
    config: simulations/wind_paper.yaml
    set: {wind.strength: {kind: constant, value: 0.3}, grid.resolution: [48, 48, 24], grid.cell_size: 0.02,
          time.dt: 0.04, time.steps: 90}
  wind_c64:
    kind: simulate
    description: the 0.3 m/s plume on (64, 64, 32), the same box
    config: simulations/wind_paper.yaml
    set: {wind.strength: {kind: constant, value: 0.3}, grid.resolution: [64, 64, 32], grid.cell_size: 0.015,
          time.dt: 0.03, time.steps: 120}
  wind_c80:
    kind: simulate
    description: the 0.3 m/s plume on (80, 80, 40), the same box
    config: simulations/wind_paper.yaml
    set: {wind.strength: {kind: constant, value: 0.3}, grid.resolution: [80, 80, 40], grid.cell_size: 0.012,
          time.dt: 0.025, time.steps: 144}
  wind_budget:
    kind: budget_study
    description: the 0.3 m/s plume by every route, against its simulation and its compute
    config: interpolations/wind_smoke.yaml
    inputs: {family: wind, coarse: [wind_c48, wind_c64, wind_c80]}
    options:
      target: 0.3
      spacings: [1, 2, 3]
      guided_spacings: [2, 3]
      # before the smoke leaves the grid (30..75), and most of the run (30..177)
      windows: {early: [30, 75], late: [30, 177]}
      windows_at: 180

  # --- locomotive: the target 0.3 m/s and members around it -------------------------------
  loco:
    kind: simulate
    description: the locomotive at a train speed (m/s), one member per value
    config: simulations/locomotive.yaml
    family:
      over: {sources.0.moving_velocity.0: [0.2, 0.25, 0.275, 0.3, 0.325, 0.35, 0.4]}
      labels: {sources.0.moving_velocity.0: v}
  loco_c96:
    kind: simulate
    description: the train at 0.3 m/s on (96, 96, 48), the same box
    config: simulations/locomotive.yaml
    set: {sources.0.moving_velocity: [0.3, 0.0, 0.0], grid.resolution: [96, 96, 48], grid.cell_size: 0.02,
          time.dt: 0.04, time.steps: 90}
  loco_c128:
    kind: simulate
    description: the train at 0.3 m/s on (128, 128, 64), the same box
    config: simulations/locomotive.yaml
    set: {sources.0.moving_velocity: [0.3, 0.0, 0.0], grid.resolution: [128, 128, 64], grid.cell_size: 0.015,
          time.dt: 0.03, time.steps: 120}
  loco_c160:
    kind: simulate
    description: the train at 0.3 m/s on (160, 160, 80), the same box
    config: simulations/locomotive.yaml
    set: {sources.0.moving_velocity: [0.3, 0.0, 0.0], grid.resolution: [160, 160, 80], grid.cell_size: 0.012,
          time.dt: 0.025, time.steps: 144}
  loco_budget:
    kind: budget_study
    description: the train at 0.3 m/s by every route, against its simulation and its compute
    config: interpolations/locomotive.yaml
    inputs: {family: loco, coarse: [loco_c96, loco_c128, loco_c160]}
    options:
      target: 0.3
      spacings: [1, 2, 3]
      guided_spacings: [2, 3]
      windows: {early: [30, 75], late: [30, 177]}
      windows_at: 180

  budget_figure:
    kind: figure
    figure: budget
    description: image L1 (both windows) and detail against compute, per case
    inputs: {studies: [wind_budget, loco_budget]}
    options:
      titles: {wind_budget: "wind plume, 0.3 m/s", loco_budget: "locomotive, train at 0.3 m/s"}
quick:
  simulate.grid.resolution: [48, 48, 24]
  simulate.grid.cell_size: 0.02
  simulate.time.dt: 0.04
  simulate.time.steps: 90
  # the coarse runs coarser than the quick members, over the same boxes
  wind_c48.grid.resolution: [24, 24, 12]
  wind_c48.grid.cell_size: 0.04
  wind_c64.grid.resolution: [32, 32, 16]
  wind_c64.grid.cell_size: 0.03
  wind_c80.grid.resolution: [40, 40, 20]
  wind_c80.grid.cell_size: 0.024
  loco.grid.resolution: [64, 64, 32]
  loco.grid.cell_size: 0.03
  loco_c96.grid.resolution: [32, 32, 16]
  loco_c96.grid.cell_size: 0.06
  loco_c128.grid.resolution: [40, 40, 20]
  loco_c128.grid.cell_size: 0.048
  loco_c160.grid.resolution: [48, 48, 24]
  loco_c160.grid.cell_size: 0.04
