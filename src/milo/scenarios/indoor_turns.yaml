# An indoor corridor, 1.6 m between walls, with a left and then a right 90 degree corner.
name: indoor_turns
description: "1.6 m walled indoor corridor with a left and a right 90 degree corner."
paths:
  - kind: polyline
    points: [[0, 0], [8, 0], [8, 6], [15, 6]]
    width_m: 1.6
    walls: both
start: [1.0, 0.0, 0.0]
goal: {center: [14.0, 6.0], radius_m: 0.8}
handler: {side: right, handle_length_m: 1.0}
speed_mps: 0.9
time_limit_s: 50
