# clfluid's default interpolation of the locomotive case (the stage interp of
# experiments/locomotive.yaml; the experiment fills in `inputs`): the smoke of a slow and a
# fast train, each trail's centre curve tracked from the chimney (where the train is at
# that frame) along the trail, matched station by station, deformed by the tube map and
# blended at t = 0.5, i.e. by speed, frame k with frame k (the chimney's position is tied
# to the time). Why these settings: docs/validation.md. The paper's own setting is
# interpolations/locomotive_paper.yaml. Unlike a rising plume, the trail's starting puff
# leaves a haze that drifts to the wall: a threshold of 0.2 ends the curve at the puff, and
# the stretch for curves reaching the edge (made for a dense column leaving the grid) is off.
name: locomotive_interp
centre_lines:
  first: auto
  second: auto
  auto: {method: track, threshold: 0.2, smooth: 2.0, per_frame: true, half_width: 0.15, min_radius: 0.125}
  correspondence: fraction
  step: 2.0
  stretch_leaving: false
deformation: {method: tube, width: true, conserve_mass: true, falloff: [3.0, 6.0], space: view-plane}
t: {kind: constant, value: 0.5}
speed: {mode: none}
