# Quick version of depth_wind.yaml (the same box, source and wind at (48, 48, 24) and
# dt = 0.04 s): a smoke plume bent towards the camera, for tests and quick looks.
# Units: metres, seconds, m/s, m/s^2; see clfluid/config/simulation.py for every key.
name: depth_quick
grid:
  resolution: [48, 48, 24]      # (nx, ny, nz)
  cell_size: 0.02               # m  -> a 0.96 m x 0.96 m x 0.48 m box
time:
  dt: 0.04                      # s
  steps: 90                     # 3.6 s of smoke
# Open wherever air comes in or smoke goes out: the force-mode wind accelerates the air
# of the whole box, so the upwind faces (xlo, zhi) must let air in and the downwind ones
# (xhi, zlo: the front, towards the camera) let the smoke out. Floor wall, ceiling open.
boundaries: {xlo: open, xhi: open, ylo: wall, yhi: open, zlo: open, zhi: open}
fluid:
  buoyancy_alpha: 0.0
  buoyancy_beta: 2.0            # m/s^2 per K
  ambient_temperature: 0.0
  vorticity_epsilon: 0.25
wind:
  mode: force
  strength: {kind: ramp, start: 0.0, end: 0.2, t0: 0.0}   # m/s^2, ramp to the end of the run
  direction: [0.5, -0.87]       # (dx, dz), normalised: 60 degrees off +x towards the camera
  y_range: null
sources:
  - shape: sphere
    centre: [0.30, 0.10, 0.30]  # m: a little behind mid-depth, so the bent plume stays in the box longer
    radius: 0.06                # m
    density_rate: 4.0           # per second
    temperature: 1.0            # K above ambient
pressure:
  tolerance: 1.0e-3
  max_iterations: 100
  preconditioner: multigrid
probe:
  position: [0.30, 0.41, 0.245] # m
