# The paper's setting (Tani et al., Fig. 3b), kept to reproduce it: the calm and the
# windy plume deformed to a common centre line (one point per height row) by the rigid
# MLS map and blended with t ramping 0 -> 1, speed-matched by the probe. The stage
# interp_paper of experiments/wind_smoke.yaml; the experiment fills in `inputs`.
# clfluid's default is interpolations/wind_smoke.yaml (docs/validation.md says why).
# Lengths are in cells of the view plane (x right, y up); see clfluid/config/interpolation.py.
name: wind_smoke_interp_paper
centre_lines:
  first: auto
  second: auto
  auto: {method: rows, threshold: 0.02, smooth: 2.0, axis: y, per_frame: true}   # one line per frame: the plume grows
  control_points: 32
deformation: {method: mls, variant: rigid, alpha: 1.0}
t: {kind: ramp, start: 0.0, end: 1.0}   # calm at the first frame, windy at the last, like Fig. 3a's ramp
speed: {mode: paper}            # D1 played at v2/v1 times its speed (probe means from run.json)
