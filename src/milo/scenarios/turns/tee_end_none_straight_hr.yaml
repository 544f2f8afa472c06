# written by bench/turns.py
name: tee_end_none_straight_hr
description: tee end junction, request none, straight approach, handler on the right
paths:
- kind: polyline
  points:
  - [0, 0]
  - [12.0, 0]
  width_m: 2.0
  walls: none
- kind: polyline
  points:
  - [12.0, 0]
  - [12.0, 15.0]
  width_m: 2.0
  walls: none
- kind: polyline
  points:
  - [12.0, 0]
  - [12.0, -15.0]
  width_m: 2.0
  walls: none
start: [1.0, 0.0, 0.0]
handler: {side: right, handle_length_m: 1.0}
speed_mps: 0.9
time_limit_s: 40.0
