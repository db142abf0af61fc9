# The paper's setting (Tani et al., Fig. 4), kept to reproduce it: the smoke of a slow and
# a fast train deformed to a common trail by the rigid MLS map and blended at t = 0.5, i.e.
# by speed. The stage interp_paper of experiments/locomotive.yaml; the experiment fills in
# `inputs`. clfluid's default is interpolations/locomotive.yaml. The trail lies along x,
# so the centre line has one point per column (axis x), extracted from every frame (the
# trail grows as the train moves). Frame k of both inputs is used (speed: none): the chimney's position is tied to
# the time, and the interpolated line puts it in between.
name: locomotive_interp_paper
centre_lines:
  first: auto
  second: auto
  auto: {method: rows, threshold: 0.02, smooth: 2.0, axis: x, per_frame: true}
  control_points: 32
deformation: {method: mls, variant: rigid, alpha: 1.0}
t: {kind: constant, value: 0.5}
speed: {mode: none}
