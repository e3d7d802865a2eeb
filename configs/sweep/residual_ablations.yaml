# Ablations of the residual design (issue 11): the full design (configs/train/residual_setpoint_ppo.yaml)
# and one variant per design choice, each with one factor changed, the same 10-minute budget and
# the same held-out evaluation. The joint_torque variant carries its own calibrated L1 penalty (226;
# docs/residual_rl.md); the raw-reward variant drops the counterfactual normalisation and the L1
# penalty (back to reward.effort * mean(a^2)).
name: residual_ablations
description: "Ablations: full / joint_torque action / no history+features / raw reward / no gating, 10 min each"
train: residual_setpoint_ppo
overrides:
  time_limit_s: 600.0
variants:
  full: {}
  joint_torque: {env.residual: joint_torque, env.action_penalty: 226.0}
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
