# The interpolation stage of experiments/wind_smoke.yaml (the paper's Fig. 3b): the calm
# and the windy plume deformed to a common centre line and blended with t ramping 0 -> 1,
# speed-matched. The experiment fills in `inputs` from its simulate stages.
# Lengths are in cells of the view plane (x right, y up); see clfluid/config/interpolation.py.
name: wind_smoke_interp
centre_lines:
  first: auto
  second: auto
  auto: {threshold: 0.02, smooth: 2.0, axis: y, per_frame: true}   # one line per frame: the plume grows
  control_points: 32
deformation: {variant: rigid, alpha: 1.0}
t: {kind: ramp, start: 0.0, end: 1.0}   # calm at the first frame, windy at the last, like Fig. 3a's ramp
speed: {mode: paper}            # D1 played at v2/v1 times its speed (probe means from run.json)
