# The validation study (issue #13): does an in-between look like the simulation it replaces?
#   clfluid run experiments/validation.yaml            # paper grids: wind (100, 100, 50), locomotive (200, 200, 100)
#   clfluid run experiments/validation.yaml --quick    # (48, 48, 24) and (64, 64, 32), 90 steps: a couple of minutes
#   clfluid run experiments/validation.yaml --stages wind_validate   # one case
#   clfluid report runs/validation                     # the tables again, from validation.json
# Each case simulates a family of three, interpolates the outer two at t = 0.5 and scores the
# interpolations, a cross-fade and each input against the held-out middle member
# (clfluid/validation/study.py; docs/validation.md says how to add a case).
name: validation
description: >
  Interpolations at t = 0.5 scored against held-out simulations of the in-between parameter:
  the wind family (constant inflow 0 / 0.3 / 0.6 m/s) in the paper's box and in one 1.8x
  wider and taller that keeps its smoke, a wind blowing towards the camera (0 / 0.1 / 0.2
  m/s^2), and the locomotive (0.2 / 0.3 / 0.4 m/s).
stages:
  # --- wind: 0 and 0.6 m/s interpolated, 0.3 m/s held out ---------------------------------
  wind_calm:
    kind: simulate
    description: wind D1, no wind
    config: simulations/wind_paper.yaml
    set: {wind.strength: {kind: constant, value: 0.0}}
  wind_mid:
    kind: simulate
    description: wind reference (held out), constant 0.3 m/s inflow
    config: simulations/wind_paper.yaml
    set: {wind.strength: {kind: constant, value: 0.3}}
  wind_windy:
    kind: simulate
    description: wind D2, constant 0.6 m/s inflow
    config: simulations/wind_paper.yaml
    set: {wind.strength: {kind: constant, value: 0.6}}
  wind_interp:
    kind: interpolate
    description: the interpolation config's own settings, t = 0.5
    config: interpolations/wind_smoke.yaml
    inputs: {first: wind_calm, second: wind_windy}
    set: {t: {kind: constant, value: 0.5}}
  wind_interp_paper:
    kind: interpolate
    description: the paper's setting (row-by-row lines, rigid MLS, D1 played at v2/v1 its speed), t = 0.5
    config: interpolations/wind_smoke_paper.yaml
    inputs: {first: wind_calm, second: wind_windy}
    set: {t: {kind: constant, value: 0.5}}
  # a guide: the 0.3 m/s plume simulated on a grid 1.5625x coarser over the same box (about a
  # quarter of the full simulation's cost), and the in-between it guides (clfluid/deform/guide.py)
  wind_guide:
    kind: simulate
    description: wind guide, constant 0.3 m/s inflow on (64, 64, 32)
    config: simulations/wind_paper.yaml
    set: {wind.strength: {kind: constant, value: 0.3}, grid.resolution: [64, 64, 32], grid.cell_size: 0.015,
          time.dt: 0.03, time.steps: 120}
  wind_interp_guided:
    kind: interpolate
    description: the interpolation config's own settings guided by the coarse 0.3 m/s simulation, t = 0.5
    config: interpolations/wind_smoke.yaml
    inputs: {first: wind_calm, second: wind_windy, guide: wind_guide}
    set: {t: {kind: constant, value: 0.5}}
  wind_validate:
    kind: validate
    description: the wind interpolations against the 0.3 m/s simulation
    inputs: {first: wind_calm, second: wind_windy, reference: wind_mid, guide: wind_guide,
             interpolation: [wind_interp, wind_interp_paper, wind_interp_guided]}
    options:
      title: "wind 0 and 0.6 m/s at t = 0.5 vs 0.3 m/s"
      # before the smoke leaves the grid (30..75), and most of the run (30..177)
      windows: {early: [30, 75], late: [30, 177]}
      windows_at: 180
      labels: {wind_interp: "interpolation (default)", wind_interp_paper: "interpolation (paper setting)",
               wind_interp_guided: "interpolation guided by (64, 64, 32)"}

  # --- wind in a box that keeps its smoke: the same family, 1.8x wider and taller ----------
  # (smoke leaves the paper's box from frame 75 on and no method can recover it; here the
  # plumes stay inside for most of the run, so the late window measures the method itself)
  wide_calm:
    kind: simulate
    description: wide-box wind D1, no wind
    config: simulations/wind_paper.yaml
    set: {wind.strength: {kind: constant, value: 0.0}, grid.resolution: [180, 180, 50]}
  wide_mid:
    kind: simulate
    description: wide-box wind reference (held out), constant 0.3 m/s inflow
    config: simulations/wind_paper.yaml
    set: {wind.strength: {kind: constant, value: 0.3}, grid.resolution: [180, 180, 50]}
  wide_windy:
    kind: simulate
    description: wide-box wind D2, constant 0.6 m/s inflow
    config: simulations/wind_paper.yaml
    set: {wind.strength: {kind: constant, value: 0.6}, grid.resolution: [180, 180, 50]}
  wide_interp:
    kind: interpolate
    description: the interpolation config's own settings, t = 0.5
    config: interpolations/wind_smoke.yaml
    inputs: {first: wide_calm, second: wide_windy}
    set: {t: {kind: constant, value: 0.5}}
  wide_interp_paper:
    kind: interpolate
    description: the paper's setting, t = 0.5
    config: interpolations/wind_smoke_paper.yaml
    inputs: {first: wide_calm, second: wide_windy}
    set: {t: {kind: constant, value: 0.5}}
  wide_validate:
    kind: validate
    description: the wide-box wind interpolations against the 0.3 m/s simulation
    inputs: {first: wide_calm, second: wide_windy, reference: wide_mid,
             interpolation: [wide_interp, wide_interp_paper]}
    options:
      title: "wind in a 1.8x box, 0 and 0.6 m/s at t = 0.5 vs 0.3 m/s"
      windows: {early: [30, 75], late: [30, 177]}
      windows_at: 180
      labels: {wide_interp: "interpolation (default)", wide_interp_paper: "interpolation (paper setting)"}

  # --- depth motion: a wind blowing towards the camera, ramping to 0 / 0.1 / 0.2 m/s^2 ------
  # (a view-plane map cannot see the plume bend in depth; deformation.space: volume can)
  depth_calm:
    kind: simulate
    description: depth-wind D1, no wind
    config: simulations/depth_wind.yaml
    set: {wind.strength.end: 0.0}
  depth_mid:
    kind: simulate
    description: depth-wind reference (held out), wind ramping to 0.1 m/s^2 towards the camera
    config: simulations/depth_wind.yaml
    set: {wind.strength.end: 0.1}
  depth_windy:
    kind: simulate
    description: depth-wind D2, wind ramping to 0.2 m/s^2 towards the camera
    config: simulations/depth_wind.yaml
    set: {wind.strength.end: 0.2}
  depth_interp_volume:
    kind: interpolate
    description: the default settings with deformation.space volume (3D curves, the volume tube map), t = 0.5
    config: interpolations/wind_smoke.yaml
    inputs: {first: depth_calm, second: depth_windy}
    set: {t: {kind: constant, value: 0.5}, deformation.space: volume}
  depth_interp:
    kind: interpolate
    description: the interpolation config's own settings (view plane), t = 0.5
    config: interpolations/wind_smoke.yaml
    inputs: {first: depth_calm, second: depth_windy}
    set: {t: {kind: constant, value: 0.5}}
  depth_interp_paper:
    kind: interpolate
    description: the paper's setting, t = 0.5
    config: interpolations/wind_smoke_paper.yaml
    inputs: {first: depth_calm, second: depth_windy}
    set: {t: {kind: constant, value: 0.5}}
  depth_validate:
    kind: validate
    description: the depth-wind interpolations against the 0.1 m/s^2 simulation
    inputs: {first: depth_calm, second: depth_windy, reference: depth_mid,
             interpolation: [depth_interp_volume, depth_interp, depth_interp_paper]}
    options:
      title: "depth wind 0 and 0.2 m/s^2 at t = 0.5 vs 0.1 m/s^2"
      windows: {early: [30, 75], late: [30, 177]}
      windows_at: 180
      labels: {depth_interp_volume: "interpolation (space: volume)", depth_interp: "interpolation (default, view plane)",
               depth_interp_paper: "interpolation (paper setting)"}

  # --- locomotive: 0.2 and 0.4 m/s interpolated, 0.3 m/s held out --------------------------
  loco_slow:
    kind: simulate
    description: locomotive D1, train at 0.2 m/s
    config: simulations/locomotive.yaml
    set: {sources.0.moving_velocity: [0.2, 0.0, 0.0]}
  loco_mid:
    kind: simulate
    description: locomotive reference (held out), train at 0.3 m/s
    config: simulations/locomotive.yaml
    set: {sources.0.moving_velocity: [0.3, 0.0, 0.0]}
  loco_fast:
    kind: simulate
    description: locomotive D2, train at 0.4 m/s
    config: simulations/locomotive.yaml
    set: {sources.0.moving_velocity: [0.4, 0.0, 0.0]}
  loco_interp:
    kind: interpolate
    description: the interpolation config's own settings (t = 0.5)
    config: interpolations/locomotive.yaml
    inputs: {first: loco_slow, second: loco_fast}
  loco_interp_paper:
    kind: interpolate
    description: the paper's setting (column-by-column lines, rigid MLS, frame k of both inputs), t = 0.5
    config: interpolations/locomotive_paper.yaml
    inputs: {first: loco_slow, second: loco_fast}
  loco_guide:
    kind: simulate
    description: locomotive guide, train at 0.3 m/s on (128, 128, 64)
    config: simulations/locomotive.yaml
    set: {sources.0.moving_velocity: [0.3, 0.0, 0.0], grid.resolution: [128, 128, 64], grid.cell_size: 0.015,
          time.dt: 0.03, time.steps: 120}
  loco_interp_guided:
    kind: interpolate
    description: the interpolation config's own settings guided by the coarse 0.3 m/s simulation (t = 0.5)
    config: interpolations/locomotive.yaml
    inputs: {first: loco_slow, second: loco_fast, guide: loco_guide}
  loco_validate:
    kind: validate
    description: the locomotive interpolations against the 0.3 m/s simulation
    inputs: {first: loco_slow, second: loco_fast, reference: loco_mid, guide: loco_guide,
             interpolation: [loco_interp, loco_interp_paper, loco_interp_guided]}
    options:
      title: "locomotive 0.2 and 0.4 m/s at t = 0.5 vs 0.3 m/s"
      windows: {early: [30, 75], late: [30, 177]}
      windows_at: 180
      labels: {loco_interp: "interpolation (default)", loco_interp_paper: "interpolation (paper setting)",
               loco_interp_guided: "interpolation guided by (128, 128, 64)"}

  # --- all cases -------------------------------------------------------------------------
  validation_figure:
    kind: figure
    figure: validation
    description: per case D1, D2, reference, interpolation, cross-fade, difference, and image L1 over frames
    inputs: {cases: [wind_validate, wide_validate, depth_validate, loco_validate]}
    options: {frame: 0.75}
quick:
  simulate.grid.resolution: [48, 48, 24]
  simulate.grid.cell_size: 0.02
  simulate.time.dt: 0.04
  simulate.time.steps: 90
  # the wide wind box and the locomotive's are larger: their own quick grids
  wide_calm.grid.resolution: [86, 86, 24]
  wide_mid.grid.resolution: [86, 86, 24]
  wide_windy.grid.resolution: [86, 86, 24]
  loco_slow.grid.resolution: [64, 64, 32]
  loco_slow.grid.cell_size: 0.03
  loco_mid.grid.resolution: [64, 64, 32]
  loco_mid.grid.cell_size: 0.03
  loco_fast.grid.resolution: [64, 64, 32]
  loco_fast.grid.cell_size: 0.03
  # the guides 1.5x coarser than the quick inputs, over the same boxes
  wind_guide.grid.resolution: [32, 32, 16]
  wind_guide.grid.cell_size: 0.03
  wind_guide.time.dt: 0.06
  wind_guide.time.steps: 60
  loco_guide.grid.resolution: [48, 48, 24]
  loco_guide.grid.cell_size: 0.04
  loco_guide.time.dt: 0.05
  loco_guide.time.steps: 72
