# written by bench/turns.py
name: tee_right_right_late_straight_hr
description: tee right junction, request right (late), straight approach, handler on the right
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
  - [12.0, -15.0]
  width_m: 2.0
  walls: none
- kind: polyline
  points:
  - [12.0, 0]
  - [27.0, 0]
  width_m: 2.0
  walls: none
start: [1.0, 0.0, 0.0]
handler: {side: right, handle_length_m: 1.0}
speed_mps: 0.9
time_limit_s: 40.0
goal:
  center: [12.0, -9.0]
  radius_m: 1.0
dpad:
- {t_s: 8.3, button: right}
