# Paper, "Pedestrian Avoidance": two people walk toward robot and handler in an indoor corridor
# at a fixed pace, one on each half of the corridor.
name: corridor_oncoming
description: "Paper's pedestrian test: two people walk toward robot and handler in a walled corridor."
paths:
  - kind: polyline
    points: [[0, 0], [22, 0]]
    width_m: 2.4
    walls: both
pedestrians:
  - {route: [[21.5, 0.55], [0, 0.55]], speed_mps: 1.1, start_s: 0.0}
  - {route: [[21.5, -0.35], [0, -0.35]], speed_mps: 1.0, start_s: 1.5}
start: [1.0, 0.0, 0.0]
goal: {center: [20.0, 0.0], radius_m: 1.0}
handler: {side: right, handle_length_m: 1.0}
speed_mps: 0.9
time_limit_s: 50
