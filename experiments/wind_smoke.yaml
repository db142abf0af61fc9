# The paper's wind-smoke case (Tani et al., Fig. 1-3 and the timing comparison).
#   clfluid run experiments/wind_smoke.yaml            # paper resolution, (100, 100, 50), 180 steps
#   clfluid run experiments/wind_smoke.yaml --quick    # (48, 48, 24), 90 steps: 20-40 s on 2 cores
#     (about 10 s more on the very first run, while PoCL compiles the kernels)
# Stages refer to each other by name; each writes OUT/STAGE (OUT = runs/wind_smoke[-quick]).
# A stage whose resolved config is unchanged since its last run is skipped.
name: wind_smoke
description: >
  A hot smoke plume in a wind blowing in from the left. Two inputs (no wind, strong wind) are
  simulated once; the in-between smoke with t ramping 0 -> 1 comes from the paper's deformation
  and blend (interp_paper) and from clfluid's default, tracked curves and the tube map (interp),
  and is compared with a simulation whose wind strengthens gradually (Fig. 3a).
stages:
  calm:
    kind: simulate
    description: input D1, no wind
    config: simulations/wind_paper.yaml
    set: {wind.strength: {kind: constant, value: 0.0}}
  windy:
    kind: simulate
    description: input D2, strong wind (0.6 m/s inflow)
    config: simulations/wind_paper.yaml
    set: {wind.strength: {kind: constant, value: 0.6}}
  gradual:
    kind: simulate
    description: the reference a user would otherwise run, wind ramping 0 -> 0.6 m/s over the run (Fig. 3a)
    config: simulations/wind_paper.yaml
  interp_paper:
    kind: interpolate
    description: the paper's method, calm -> windy with t ramping 0 -> 1, speed-matched (Fig. 3b)
    config: interpolations/wind_smoke_paper.yaml
    inputs: {first: calm, second: windy}
  interp:
    kind: interpolate
    description: clfluid's default, tracked centre curves and the tube deformation, t ramping 0 -> 1
    config: interpolations/wind_smoke.yaml
    inputs: {first: calm, second: windy}
  render_calm: {kind: render, inputs: {run: calm}, config: renders/default.yaml, frames: "::3"}
  render_windy: {kind: render, inputs: {run: windy}, config: renders/default.yaml, frames: "::3"}
  render_gradual: {kind: render, inputs: {run: gradual}, config: renders/default.yaml, frames: "::3"}
  render_interp_paper: {kind: render, inputs: {run: interp_paper}, config: renders/default.yaml, frames: "::3"}
  render_interp: {kind: render, inputs: {run: interp}, config: renders/default.yaml, frames: "::3"}
  fig1_overview:
    kind: figure
    figure: overview
    description: Fig. 1, two inputs -> centre lines -> deformed fields -> blend
    inputs: {first: calm, second: windy, interpolation: interp_paper}
    options: {frame: 0.75, t: 0.5}
  overview_default:
    kind: figure
    figure: overview
    description: Fig. 1 for clfluid's default, the curves and the tube deformation
    inputs: {first: calm, second: windy, interpolation: interp}
    options: {frame: 0.75, t: 0.5}
  fig2_deformation:
    kind: figure
    figure: deformation
    description: Fig. 2, (a) the view-plane rigid MLS map on a grid, (b) applied to every depth slice
    inputs: {first: calm, interpolation: interp_paper}
    options: {frame: 0.75, t: 0.5}
  fig3_strips:
    kind: figure
    figure: strip
    description: Fig. 3, (a) simulated with the wind strengthening, (b) interpolated calm -> windy (the paper's method), (c) the same with clfluid's default
    inputs: {rows: [render_gradual, render_interp_paper, render_interp]}
    options:
      columns: 6
      labels: ["(a) simulated", "(b) paper's method", "(c) clfluid default"]
      title: "(a) a simulation whose wind strengthens 0 -> 0.6 m/s; (b, c) calm and windy inputs interpolated, t 0 -> 1"
  inputs_strips:
    kind: figure
    figure: strip
    description: the two inputs side by side over time
    inputs: {rows: [render_calm, render_windy]}
    options:
      columns: 6
      labels: ["D1: no wind", "D2: 0.6 m/s"]
      title: "The two inputs"
  compare:
    kind: figure
    figure: compare
    description: the interpolation against the gradual-wind simulation, beside a plain cross-fade and the inputs
    inputs: {first: calm, second: windy, interpolation: interp, reference: gradual}
  compare_paper:
    kind: figure
    figure: compare
    description: the same for the paper's method
    inputs: {first: calm, second: windy, interpolation: interp_paper, reference: gradual}
  timing:
    kind: report
    description: the paper's timing comparison, measured here
    inputs: {varying: gradual, inputs: [calm, windy], interpolation: interp_paper}
    options:
      paper_s: {varying: 174, inputs: 367, interpolation: 40}
      paper_grid: [100, 100, 50]
      paper_machine: "Intel Core i7-3770, 3.5 GB RAM, NVIDIA GeForce GTX 660 (paper section 7)"
quick:
  simulate.grid.resolution: [48, 48, 24]
  simulate.grid.cell_size: 0.02
  simulate.time.dt: 0.04
  simulate.time.steps: 90
  render.image.width: 256
  render.image.height: 256
