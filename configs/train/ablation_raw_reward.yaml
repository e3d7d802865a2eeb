# Ablation of residual_setpoint_ppo (see its comments); one factor changed, same budget.
name: ablation_raw_reward
description: "Ablation (short run): as residual_setpoint_ppo with the raw (not counterfactual-normalised) reward and the default effort penalty"
algorithm: PPO
env:
  mismatch: randomized
  base: cascade_pi
  residual: setpoint
  gating: true
  history: 8
  features: true
  reward_baseline: none
  curriculum: {nominal_fraction: 0.3, single_episodes: 30}
scenarios: [wall_all_loops, free_motion_internal]
total_timesteps: 3000000
time_limit_s: 1500.0
n_envs: 2
vec_env: dummy
seed: 0
torch_threads: 1
net_arch: [64, 64]
learning_rate: 0.0003
gamma: 0.97
n_steps: 128
batch_size: 64
n_epochs: 5
log_std_init: -3.0
normalize: true
eval_every: 4000
eval_episodes: 2
eval_mismatch: randomized
harm_tolerance: 0.02
checkpoint_every: 4000
progress_bar: false
