# A walled street ends in a tee (a wall straight ahead); the route continues to the right, where
# the handler asks to turn (D-pad right). Neither controller reads the D-pad yet, and the
# costmap's tie rule prefers the right arm: this scenario favours the costmap on success.
name: tee_end
description: "Walled street ending in a tee, route continues right (D-pad right, not read by either controller)."
paths:
  - kind: polyline
    points: [[0, -10], [0, 0]]
    width_m: 1.8
    walls: both
  - kind: polyline
    points: [[-9, 0], [9, 0]]
    width_m: 2.0
    walls: left
start: [0.0, -9.0, 1.5708]
goal: {center: [8.0, 0.0], radius_m: 1.0}
handler: {side: right, handle_length_m: 1.0}
speed_mps: 0.9
time_limit_s: 45
dpad: [{t_s: 6.0, button: right}]
