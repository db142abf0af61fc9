# The paper's steam-locomotive case (Tani et al., Fig. 4 and its timing).
#   clfluid run experiments/locomotive.yaml            # paper resolution, (200, 200, 100), 180 steps
#   clfluid run experiments/locomotive.yaml --quick    # (64, 64, 32), 90 steps: about 25 s on 2 cores
# Stages refer to each other by name; each writes OUT/STAGE (OUT = runs/locomotive[-quick]).
name: locomotive
description: >
  Smoke from the chimney of a train moving to the right through still air. A slow (0.2 m/s)
  and a fast (0.4 m/s) train are simulated once; the smoke of a train at the speed in between
  comes from the paper's deformation and blend at t = 0.5 (interp_paper) and from clfluid's
  default, tracked curves and the tube map (interp), and is compared with a simulation at
  0.3 m/s (the run it replaces).
stages:
  slow:
    kind: simulate
    description: input D1, train at 0.2 m/s
    config: simulations/locomotive.yaml
    set: {sources.0.moving_velocity: [0.2, 0.0, 0.0]}
  fast:
    kind: simulate
    description: input D2, train at 0.4 m/s
    config: simulations/locomotive.yaml
    set: {sources.0.moving_velocity: [0.4, 0.0, 0.0]}
  middle:
    kind: simulate
    description: the reference a user would otherwise run, train at 0.3 m/s
    config: simulations/locomotive.yaml
    set: {sources.0.moving_velocity: [0.3, 0.0, 0.0]}
  interp_paper:
    kind: interpolate
    description: the paper's method, slow and fast blended at t = 0.5 (Fig. 4)
    config: interpolations/locomotive_paper.yaml
    inputs: {first: slow, second: fast}
  interp:
    kind: interpolate
    description: clfluid's default, tracked centre curves and the tube deformation, at t = 0.5
    config: interpolations/locomotive.yaml
    inputs: {first: slow, second: fast}
  render_slow: {kind: render, inputs: {run: slow}, config: renders/default.yaml, frames: "::3"}
  render_fast: {kind: render, inputs: {run: fast}, config: renders/default.yaml, frames: "::3"}
  render_middle: {kind: render, inputs: {run: middle}, config: renders/default.yaml, frames: "::3"}
  render_interp_paper: {kind: render, inputs: {run: interp_paper}, config: renders/default.yaml, frames: "::3"}
  render_interp: {kind: render, inputs: {run: interp}, config: renders/default.yaml, frames: "::3"}
  fig1_overview:
    kind: figure
    figure: overview
    description: the inputs' trails, their centre lines, the deformed fields and the blend
    inputs: {first: slow, second: fast, interpolation: interp}
    options: {frame: 0.8}
  fig4_strips:
    kind: figure
    figure: strip
    description: Fig. 4, slow / interpolated (paper's method, clfluid default) / simulated in-between / fast trains over time
    inputs: {rows: [render_slow, render_interp_paper, render_interp, render_middle, render_fast]}
    options:
      columns: 5
      labels: ["0.2 m/s", "paper's method", "clfluid default", "0.3 m/s", "0.4 m/s"]
      title: "Trains at 0.2 and 0.4 m/s (simulated), their interpolation at t = 0.5, and a simulation at 0.3 m/s"
  compare:
    kind: figure
    figure: compare
    description: the interpolation against the 0.3 m/s simulation, beside a plain cross-fade and the inputs
    inputs: {first: slow, second: fast, interpolation: interp, reference: middle}
  compare_paper:
    kind: figure
    figure: compare
    description: the same for the paper's method
    inputs: {first: slow, second: fast, interpolation: interp_paper, reference: middle}
  timing:
    kind: report
    description: the paper's timing comparison, measured here
    inputs: {reference: middle, inputs: [slow, fast], interpolation: interp_paper}
    options:
      # the paper gives "simulation 40 min" without saying for how many runs; it is put
      # beside one simulation here
      paper_s: {reference: 2400, interpolation: 360}
      paper_grid: [200, 200, 100]
      paper_machine: "Intel Core i7-3770, 3.5 GB RAM, NVIDIA GeForce GTX 660 (paper section 7)"
quick:
  simulate.grid.resolution: [64, 64, 32]
  simulate.grid.cell_size: 0.03
  simulate.time.dt: 0.04
  simulate.time.steps: 90
  render.image.width: 256
  render.image.height: 256
