# written by bench/turns.py
name: tee_left_none_curved_hr
description: tee left junction, request none, curved approach, handler on the right
paths:
- kind: bezier
  points:
  - [0, -3]
  - [5, -3]
  - [8, 0]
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
  - [27.0, 0]
  width_m: 2.0
  walls: none
start: [1.0, -3.0, 0.0]
handler: {side: right, handle_length_m: 1.0}
speed_mps: 0.9
time_limit_s: 40.0
goal:
  center: [21.0, 0.0]
  radius_m: 1.0
