# A walled sidewalk with a tee junction, two obstacles and an oncoming pedestrian:
# the embedded default that `milo demo` renders.
name: demo_crossing
paths:
  - kind: polyline
    points: [[0, 0], [20, 0]]
    width_m: 2.0
    walls: left
  - kind: bezier
    points: [[10, 0], [10, -4], [13, -6], [16, -9]]
    width_m: 1.6
    walls: none
obstacles:
  - {shape: box, center: [5.0, 0.4], size_m: [0.6, 0.4], yaw_rad: 0.4}
  - {shape: cylinder, center: [14.0, -0.5], radius_m: 0.3}
pedestrians:
  - {route: [[20, -0.4], [0, -0.4]], speed_mps: 1.2, start_s: 2.0}
start: [1.0, 0.0, 0.0]
goal: {center: [19.0, 0.0], radius_m: 1.0}
handler: {side: right, handle_length_m: 1.0}
speed_mps: 0.9
time_limit_s: 40
