# Render settings for `clfluid render RUN_DIR --out DIR --config experiments/renders/default.yaml`.
# These are the built-in defaults, written out; see clfluid/config/render.py for every key
# (a key that the chosen projection does not read is refused, so fov is left commented).
# Axes: x right, y up, z depth (the default camera looks along +z). Colours linear RGB.
name: default
image: {width: 512, height: 512}          # pixels
camera:
  projection: orthographic                # or perspective
  yaw: 0.0                                # degrees about the up axis; 90 looks along +x
  elevation: 0.0                          # degrees above the horizontal plane
  zoom: 1.0                               # 1 fits the volume into the image
  # fov: 30.0                             # degrees, vertical: with projection: perspective only
smoke:
  extinction: 30.0                        # 1/m per unit density: optical depth = extinction * density * metres
  albedo: 0.9                             # scattering / extinction
  density_scale: 1.0
light:                                    # directional light, single scattering
  direction: [-0.5, 1.0, -0.5]            # towards the light: from the upper left, in front
  colour: [1.0, 1.0, 1.0]
  intensity: 1.2
  anisotropy: 0.0                         # Henyey-Greenstein g; > 0 scatters forwards
  shadows: true                           # self-shadowing (a light pass per frame)
ambient: {colour: [0.6, 0.7, 0.9], intensity: 0.25}
background: [0.02, 0.02, 0.03, 1.0]       # linear RGBA; alpha 0 for a transparent background
march:
  step: 1.0                               # voxels
  min_transmittance: 1.0e-4               # early ray termination
  skip_optical_depth: 1.0e-4              # empty-space skipping of faint haze (0: exact)
  block: 8                                # voxels per skipping block edge
output: {exposure: 0.0, exr: true, png: true}   # exposure in stops, PNG only
animation: {gif: false, mp4: false, fps: 24}    # from the PNGs: animation.gif / animation.mp4
scene:                                    # what is drawn besides the smoke
  obstacles: false                        # the run's obstacles (from its run.json), opaque matte boxes
  obstacle_colour: [0.45, 0.42, 0.38]
  box: false                              # the domain's 12 edges
  box_colour: [0.35, 0.35, 0.35]
  box_width: 1.5                          # pixels
