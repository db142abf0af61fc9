# Steam-locomotive smoke at the paper's resolution (Fig. 4): a chimney moving to the right at
# the train's speed through still air, puffing hot smoke upwards. The paper's 200 x 100 x 200
# grid (width x depth x height). The train's speed is sources[0].moving_velocity; the
# experiment (experiments/locomotive.yaml) sets it per stage.
# Units: metres, seconds, m/s; see clfluid/config/simulation.py for every key.
name: locomotive
grid:
  resolution: [200, 200, 100]   # (nx, ny, nz)
  cell_size: 0.0096             # m -> a 1.92 m x 1.92 m x 0.96 m box
time:
  dt: 0.02                      # s
  steps: 180                    # 3.6 s
boundaries: {xlo: open, xhi: open, ylo: wall, yhi: open, zlo: wall, zhi: wall}
fluid:
  buoyancy_alpha: 0.0
  buoyancy_beta: 1.5            # m/s^2 per K
  ambient_temperature: 0.0
  vorticity_epsilon: 0.25
wind: {mode: force, strength: {kind: constant, value: 0.0}}   # still air: the train moves, not the wind
sources:
  - shape: sphere
    centre: [0.25, 0.30, 0.48]  # m: the chimney top at time 0
    radius: 0.05                # m
    density_rate: 5.0           # per second
    temperature: 1.0            # K above ambient
    velocity: [0.0, 0.6, 0.0]   # m/s: the exhaust blows upwards
    moving_velocity: [0.3, 0.0, 0.0]   # m/s: the train's speed
pressure:
  tolerance: 1.0e-3
  max_iterations: 100
  preconditioner: multigrid
probe:
  position: [0.96, 0.60, 0.48]  # m: a fixed point above the track, mid-way
