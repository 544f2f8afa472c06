# The shipped policy's recipe (policies/README.md, "milo_cnn_v10: model card"): the encoder
# pretrained to foretell contacts, DAgger from the BEV planner for 180 rounds, six late rounds
# validated, the best exported and evaluated held out. On the 2-core machine of session 14 it took
# 52.6 min (the encoder's 98 s included), and a 3.5 min validation.
#
#   milo train --config configs/milo_cnn_v10.yaml
#
# v10 was trained, validated and evaluated with the paper's rigid handler in the paper's worlds;
# the recipe keeps that (handler_model: rigid) so that it makes the same policy.
name: milo_cnn_v10
run_dir: runs/milo_cnn_v10
export: runs/milo_cnn_v10/policy
train:
  num_envs: 128
  num_steps_per_env: 16
  reward_coeffs: [coll_off_robot=-2.0, coll_off_handler=-1.0, ahead_contact=-3.0]
  time_budget_s: 5000
  handler_model: rigid
pretrain_encoder: {}
imitation:
  steps_per_round: 64
  updates_per_round: 200
  expert_share_decay: 0.7
  max_frames: 600000
  rounds: 180
  critic_weight: 0
  mirror: true
  final_lr_ratio: 0.1
  regret_weight: 0.05
  mpc:
    clearance_m: 0.4
    clearance_cost: 4
    discount: 0.85
validate_rounds: [120, 140, 150, 160, 170, 179]
validate_episodes: 500
heldout_episodes: 500
