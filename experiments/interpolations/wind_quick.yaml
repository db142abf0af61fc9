# Interpolation between a calm and a windy quick plume (the paper's Fig. 3b, small).
# Make the inputs first, from the repository root:
#   clfluid simulate experiments/simulations/wind_quick.yaml --out runs/calm  --set 'wind.strength={kind: constant, value: 0.0}'
#   clfluid simulate experiments/simulations/wind_quick.yaml --out runs/windy --set 'wind.strength={kind: constant, value: 0.6}'
# then: clfluid interpolate experiments/interpolations/wind_quick.yaml --out runs/wind_interp
# Lengths are in cells of the view plane (x right, y up); see clfluid/config/interpolation.py.
name: wind_quick_interp
inputs:                         # paths in a file are relative to the file's folder: runs/ of the root
  first: ../../runs/calm        # D1, t = 0
  second: ../../runs/windy      # D2, t = 1
centre_lines:
  first: auto                   # a curve tracked from the source in each frame's depth-integrated density
  second: auto
  auto: {method: track, threshold: 0.1, smooth: 2.0, per_frame: true}
deformation: {method: tube}     # clfluid's default; {method: mls, variant: rigid} with auto.method: rows is the paper's
t: {kind: ramp, start: 0.0, end: 1.0}   # over the output frames
speed: {mode: none}             # frame k of both inputs
