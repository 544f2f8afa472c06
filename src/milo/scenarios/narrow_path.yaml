# A 1.1 m garden path without walls (the narrowest public walkway width the generator uses),
# curving, with a post at its right edge: there is no room for the handler beside the robot.
name: narrow_path
description: "1.1 m curving garden path without walls and a post at its edge: the handler stays on it only if the robot walks off-centre."
paths:
  - kind: bezier
    points: [[0, 0], [6, 0], [8, -3], [16, -3]]
    width_m: 1.1
    walls: none
obstacles:
  - {shape: cylinder, center: [11.5, -3.3], radius_m: 0.12, height_m: 1.0}   # post
start: [0.8, 0.0, 0.0]
goal: {center: [15.2, -3.0], radius_m: 0.8}
handler: {side: right, handle_length_m: 1.0}
speed_mps: 0.9
time_limit_s: 50
