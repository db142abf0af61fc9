# Smoke plume bent towards the camera: motion along the depth axis, which the paper's
# view-plane deformation cannot see (issue #13 part 5, "True 3D"). The set-up of
# wind_paper.yaml (same box, source, buoyancy, 180 steps) with a force-mode wind that
# blows mostly along -z, i.e. towards the camera (it sits on the z = 0 side looking
# along +z), and a little along +x, ramping up over the run.
# Units: metres, seconds, m/s, m/s^2; see clfluid/config/simulation.py for every key.
name: depth_wind
grid:
  resolution: [100, 100, 50]    # (nx, ny, nz): the paper's grid
  cell_size: 0.0096             # m  -> a 0.96 m x 0.96 m x 0.48 m box
time:
  dt: 0.02                      # s
  steps: 180                    # 3.6 s of smoke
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
