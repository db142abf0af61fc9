# Quick wind-smoke plume: the README's first command. A small grid with the paper's
# proportions (width x height x depth = 2 : 2 : 1), a hot smoke ball at the floor and a
# horizontal wind that strengthens linearly over the run (the paper's Fig. 3a, small).
# Units: metres, seconds, m/s; see clfluid/config/simulation.py for every key.
name: wind_quick
grid:
  resolution: [48, 48, 24]      # (nx, ny, nz)
  cell_size: 0.02               # m  -> a 0.96 m x 0.96 m x 0.48 m box
time:
  dt: 0.04                      # s
  steps: 90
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
  cell: [15, 20, 12]            # (i, j, k)
