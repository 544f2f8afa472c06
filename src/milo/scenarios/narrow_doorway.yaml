# An indoor corridor with a 1.0 m doorway: robot and handler cannot pass side by side. The simulated
# handle holds its angles for the episode, so the robot has to shift sideways to bring the handler
# through the gap.
name: narrow_doorway
description: "1.0 m doorway in a corridor: the handler (at a fixed handle offset) only fits if the robot shifts to line the pair up with the gap."
paths:
  - kind: polyline
    points: [[0, 0], [16, 0]]
    width_m: 2.4
    walls: both
obstacles:
  - {shape: box, center: [8.0, 0.85], size_m: [0.25, 0.7]}    # door frame, left
  - {shape: box, center: [8.0, -0.85], size_m: [0.25, 0.7]}   # door frame, right
start: [1.0, 0.0, 0.0]
goal: {center: [15.0, 0.0], radius_m: 1.0}
handler: {side: right, handle_length_m: 1.0}
speed_mps: 0.9
time_limit_s: 45
