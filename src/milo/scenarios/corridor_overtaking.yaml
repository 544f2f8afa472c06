# Paper, "Pedestrian Avoidance": people overtaking from behind (where the robot sees them only
# once they are beside it), the situation the paper's policy side-stepped in. The first passes on
# the left, the second close to the centre line.
name: corridor_overtaking
description: "Paper's weak spot: two people overtake from behind in a walled corridor (side-stepping?)."
paths:
  - kind: polyline
    points: [[-5, 0], [24, 0]]
    width_m: 2.4
    walls: both
pedestrians:
  - {route: [[-4.5, 0.6], [24, 0.6]], speed_mps: 1.5, start_s: 0.0}
  - {route: [[-4.5, 0.3], [24, 0.3]], speed_mps: 1.6, start_s: 4.0}
start: [1.0, 0.0, 0.0]
goal: {center: [22.0, 0.0], radius_m: 1.0}
handler: {side: right, handle_length_m: 1.0}
speed_mps: 0.9
time_limit_s: 50
