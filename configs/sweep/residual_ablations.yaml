# Ablations of the residual design (issue 11): the full design (configs/train/residual_setpoint_ppo.yaml:
# gated wall set-point channels) and one variant per design choice, each with one factor changed, the
# same budget and the same held-out evaluation. Each action space carries its own L1 penalty: the
# harm on nominal per unit |a| at m = 0.3 (`python scripts/residual_experiments.py calibrate`: wall
# channels 20, all 22 set-point channels 70, joint torques 50). The raw-reward variant drops the
# counterfactual normalisation and the L1 penalty (back to reward.effort * mean(a^2)).
name: residual_ablations
description: "Ablations: full / all set-point channels / joint torques / no history+features / raw reward / no gating, 6 min each"
train: residual_setpoint_ppo
overrides:
  time_limit_s: 360.0
variants:
  full: {}
  all_channels: {env.setpoint_channels: [pose, internal, gains], env.action_penalty: 70.0}
  joint_torque: {env.residual: joint_torque, env.action_penalty: 50.0}
  no_history: {env.history: 0, env.features: false}
  raw_reward: {env.reward_baseline: none, env.action_penalty: null}
  no_gating: {env.gating: false}
grid:
  seed: [0]
search: grid
resources: {cpus: 1, torch_threads: 1, max_concurrent_trials: 2}
evaluation: {mismatches: [randomized_heldout, nominal], episodes: 20, seed: 0}
max_failures: 1
report_every: 4096
