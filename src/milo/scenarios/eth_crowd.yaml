# A 4 m promenade with real people from the ETH recording (biwi_eth): four walk toward the robot,
# one overtakes from behind. Their timing and shape are the recording's; only placement and
# start times are chosen, so that every track stays on the promenade. (biwi_eth walkers are
# fast: ~1.8-2.5 m/s with the data's 0.4 s per 10 frames.)
name: eth_crowd
description: "4 m promenade with five real ETH (biwi_eth) walkers: four oncoming, one overtaking."
paths:
  - kind: polyline
    points: [[-6, 0], [24, 0]]
    width_m: 4.0
    walls: none
pedestrians:
  - {trajectory: pedestrians/biwi_eth.txt, id: 2, offset: [20.0, -0.9], start_s: 2.0}
  - {trajectory: pedestrians/biwi_eth.txt, id: 3, offset: [21.0, -0.8], start_s: 4.0}
  - {trajectory: pedestrians/biwi_eth.txt, id: 14, offset: [22.0, 0.0], start_s: 7.0}
  - {trajectory: pedestrians/biwi_eth.txt, id: 17, offset: [23.0, -0.2], start_s: 10.0}
  - {trajectory: pedestrians/biwi_eth.txt, id: 70, offset: [-3.0, -1.6], start_s: 0.0}
start: [1.0, 0.0, 0.0]
goal: {center: [20.0, 0.0], radius_m: 1.0}
handler: {side: right, handle_length_m: 1.0}
speed_mps: 0.9
time_limit_s: 50
