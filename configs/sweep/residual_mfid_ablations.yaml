# Ablations of the committed residual design (issue 11): residual_mfid_ppo_fallback (gated wall
# set-point channels over cascade_pi_mfid, history + features, counterfactual squared reward, L1 70,
# fallback sigma 6) and one variant per design choice, one factor changed each, the same budget and the
# same held-out evaluation. Each action space carries its own L1 penalty, the harm on nominal per unit
# |a| of a constant action of magnitude 0.1 on that env (`coop-envs experiment
# calibrate`: wall channels 76, all 22 set-point channels 663, joint torques 708). The raw-reward
# variant drops the counterfactual normalisation and the L1 penalty (back to reward.effort * mean(a^2)).
name: residual_mfid_ablations
description: "Ablations of residual_mfid_ppo_fallback: full / all set-point channels / joint torques / no history+features / raw reward / no gating, 8 min each"
train: residual_mfid_ppo_fallback
overrides:
  time_limit_s: 480.0
variants:
  full: {}
  all_channels: {env.setpoint_channels: [pose, internal, gains], env.action_penalty: 663.0}
  joint_torque: {env.residual: joint_torque, env.action_penalty: 708.0}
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
