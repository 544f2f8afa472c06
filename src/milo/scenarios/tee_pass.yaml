# A sidewalk along a building (wall on the left) passing a tee junction on the right; someone
# comes out of the side street and turns into the sidewalk toward the robot.
name: tee_pass
description: "Passing a tee junction on the right while someone comes out of the side street toward the robot."
paths:
  - kind: polyline
    points: [[0, 0], [20, 0]]
    width_m: 2.0
    walls: left
  - kind: polyline
    points: [[10, 0], [10, -10]]
    width_m: 1.8
    walls: both
pedestrians:
  - {route: [[10, -8], [10, -0.3], [0, -0.3]], speed_mps: 1.0, start_s: 2.0}
start: [1.0, 0.0, 0.0]
goal: {center: [19.0, 0.0], radius_m: 1.0}
handler: {side: right, handle_length_m: 1.0}
speed_mps: 0.9
time_limit_s: 45
