# The teacher sweep of milo_cnn_v10's model card (policies/README.md, "Why discount 0.85"): the BEV
# planner around v9's teacher (clearance 0.4 m at cost 4), one setting changed at a time, each on the
# validation seeds 2000003 / 3000003, 500 episodes each at the training resolution (40 px).
#   milo sweep sweeps/v10_teacher.yaml --workers 2          # 10 trials, ~1.5 min each on one core
name: v10_teacher
trial: teacher
search: grid
episodes: 500
validation_seeds: 2
fixed:
  handler_model: rigid                   # the paper's handler, which the card's figures were measured with
  imitation_mpc_clearance_m: 0.4
  imitation_mpc_clearance_cost: 4.0
variants:
  - {}                                   # v9's teacher
  - {imitation_mpc_change_cost: 0.0}
  - {imitation_mpc_change_cost: 0.1}
  - {imitation_mpc_temperature: 0.7}
  - {imitation_mpc_hold_steps: 8}
  - {imitation_mpc_robot_offroad_cost: 2.0, imitation_mpc_handler_offroad_cost: 1.0}
  - {imitation_mpc_discount: 0.85}       # v10's teacher
  - {imitation_mpc_clearance_m: 0.45}
  - {imitation_mpc_clearance_cost: 6.0}
  - {imitation_mpc_slow_cost: 1.5}
