# The interpolation stage of experiments/locomotive.yaml (the paper's Fig. 4): the smoke of
# a slow and a fast train deformed to a common trail and blended at t = 0.5, i.e. by speed.
# The experiment fills in `inputs`. The trail lies along x, so the centre line has one
# point per column (axis x), extracted from every frame (the trail grows as the train
# moves). Frame k of both inputs is used (speed: none): the chimney's position is tied to
# the time, and the interpolated line puts it in between.
name: locomotive_interp
centre_lines:
  first: auto
  second: auto
  auto: {threshold: 0.02, smooth: 2.0, axis: x, per_frame: true}
  control_points: 32
deformation: {variant: rigid, alpha: 1.0}
t: {kind: constant, value: 0.5}
speed: {mode: none}
