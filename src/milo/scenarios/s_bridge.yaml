# Paper, "Path Following": an S-shaped wooden bridge in a park, no walls, floor segmentation only.
# The start (on the bridge's entry, facing a little off its axis) needs at least two turns,
# left then right; the handler walks on the right. Leaving the deck is the handler's collision
# with the course boundary (coll_off_handler).
name: s_bridge
description: "Paper's path following: S-bridge without walls, two turns, handler on the right; does the handler stay on the deck?"
paths:
  - kind: bezier
    points: [[0, 0], [8, 0], [8, 6], [16, 6]]
    width_m: 1.8
    walls: none
start: [0.8, 0.0, -0.2]
goal: {center: [15.2, 6.0], radius_m: 0.8}
handler: {side: right, handle_length_m: 1.0}
speed_mps: 0.9
time_limit_s: 60
