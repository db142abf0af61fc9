# Wind-smoke plume at the paper's resolution (Fig. 3a: 180 steps, wind gradually
# strengthening). The same physical set-up as wind_quick.yaml at twice its resolution: a
# hot smoke ball at the floor and a wind blowing in from the left that ramps up over the run.
# Units: metres, seconds, m/s; see clfluid/config/simulation.py for every key.
name: wind_paper
grid:
  resolution: [100, 100, 50]    # (nx, ny, nz): the paper's 100 x 50 x 100 (width x depth x height)
  cell_size: 0.0096             # m  -> the same 0.96 m x 0.96 m x 0.48 m box
time:
  dt: 0.02                      # s (half the quick case: cells are half as big)
  steps: 180                    # 3.6 s of smoke
boundaries: {xlo: wall, xhi: open, ylo: wall, yhi: open, zlo: wall, zhi: wall}
fluid:
  buoyancy_alpha: 0.0
  buoyancy_beta: 2.0            # m/s^2 per K
  ambient_temperature: 0.0
  vorticity_epsilon: 0.25
wind:
  mode: inflow
  strength: {kind: ramp, start: 0.0, end: 0.6, t0: 0.0}   # m/s blowing in at x = 0, ramp to the end of the run
sources:
  - shape: sphere
    centre: [0.30, 0.10, 0.24]  # m
    radius: 0.06                # m
    density_rate: 4.0           # per second
    temperature: 1.0            # K above ambient
pressure:
  tolerance: 1.0e-3
  max_iterations: 100
  preconditioner: multigrid
probe:
  position: [0.30, 0.41, 0.245] # m: cell (31, 42, 25) here, the same point at any resolution
