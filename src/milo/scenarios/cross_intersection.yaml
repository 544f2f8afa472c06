# Straight through a cross intersection of two open sidewalks while a pedestrian crosses from the
# left; a bollard stands just past the crossing.
name: cross_intersection
description: "Straight through an open cross intersection while a pedestrian crosses; a bollard just past it."
paths:
  - kind: polyline
    points: [[0, 0], [20, 0]]
    width_m: 2.0
    walls: none
  - kind: polyline
    points: [[10, -9], [10, 9]]
    width_m: 2.0
    walls: none
obstacles:
  - {shape: cylinder, center: [13.5, 0.55], radius_m: 0.15, height_m: 1.0}   # bollard
pedestrians:
  - {route: [[10.2, 8], [10.2, -8]], speed_mps: 1.2, start_s: 3.0}
start: [1.0, 0.0, 0.0]
goal: {center: [19.0, 0.0], radius_m: 1.0}
handler: {side: right, handle_length_m: 1.0}
speed_mps: 0.9
time_limit_s: 45
