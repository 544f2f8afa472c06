# A 3 m shopping street (shop fronts on the left) with real people from the UCY Zara recording:
# a couple walking toward the robot side by side, a third person oncoming later and one who
# overtakes from behind. Timing and shape are the recording's; only placement and start times are chosen.
name: zara_sidewalk
description: "3 m shopping street with four real UCY Zara walkers: an oncoming couple, one more oncoming, one overtaking."
paths:
  - kind: polyline
    points: [[-6, 0], [24, 0]]
    width_m: 3.0
    walls: left
pedestrians:
  - {trajectory: pedestrians/crowds_zara01_train.txt, id: 1, offset: [19.0, 0.9], start_s: 0.0}
  - {trajectory: pedestrians/crowds_zara01_train.txt, id: 2, offset: [19.0, 0.4], start_s: 0.0}
  - {trajectory: pedestrians/crowds_zara01_train.txt, id: 12, offset: [23.0, -1.2], start_s: 6.0}
  - {trajectory: pedestrians/crowds_zara01_train.txt, id: 10, offset: [-5.5, -0.2], start_s: 1.0}
start: [1.0, 0.0, 0.0]
goal: {center: [20.0, 0.0], radius_m: 1.0}
handler: {side: right, handle_length_m: 1.0}
speed_mps: 0.9
time_limit_s: 50
