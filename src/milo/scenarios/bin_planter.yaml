# Paper, "Static Obstacle Avoidance": start top right facing left, then a tight right turn around
# a rubbish bin at the inner corner (the handler's side) and past a planter after the turn.
# The paper's comfort lines are 0.25 m and 0.5 m around the obstacles.
name: bin_planter
description: "Paper's static obstacles: tight right turn around a bin at the inner corner, then a planter; comfort lines 0.25/0.5 m."
paths:
  - kind: polyline
    points: [[10, 0], [2, 0], [2, 8]]
    width_m: 2.0
    walls: none
obstacles:
  - {shape: cylinder, center: [3.5, 0.6], radius_m: 0.3, height_m: 0.9}     # rubbish bin
  - {shape: box, center: [1.45, 4.0], size_m: [1.0, 0.5], yaw_rad: 1.5708, height_m: 0.6}  # planter
start: [9.0, 0.0, 3.14159]
goal: {center: [2.0, 7.2], radius_m: 0.8}
handler: {side: right, handle_length_m: 1.0}
speed_mps: 0.9
time_limit_s: 40
