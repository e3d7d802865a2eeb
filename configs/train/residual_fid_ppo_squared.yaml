# residual_fid_ppo with the tracking reward squared (RewardWeights.squared): the evaluation scores RMS
# errors, and with the linear reward the learner bought a lower mean contact-force error with rare large
# internal-wrench errors that the mean hardly sees and the RMS counts (docs/residual_rl.md, "Reward what
# is measured"). The counterfactual floors are rescaled to the squared terms (about 1/7 of the base's
# nominal contact-phase internal-wrench term, 1/60 of its contact-force term); everything else as
# residual_fid_ppo (same seed, budget, L1 penalty and do-no-harm selection).
name: residual_fid_ppo_squared
description: "Residual PPO over cascade_pi_fid, squared tracking reward: gated wall set-point channels, identification obs, counterfactual reward, 2 scenarios, 20 min"
algorithm: PPO
env:
  mismatch: randomized
  base: cascade_pi_fid
  residual: setpoint
  setpoint_channels: [wall]
  gating: true
  history: 8
  features: true
  reward: {internal_wrench: 3.0, pose: 100.0, effort: 1.0, squared: true}
  reward_baseline: counterfactual
  reward_floor: [0.001, 0.01, 0.001]
  action_penalty: 20.0
  curriculum: {nominal_fraction: 0.3, single_episodes: 30}
scenarios: [wall_all_loops, free_motion_internal]
total_timesteps: 3000000
time_limit_s: 1200.0
n_envs: 2
vec_env: dummy
seed: 0
torch_threads: 1
net_arch: [64, 64]
learning_rate: 5.0e-05
gamma: 0.97
n_steps: 512
batch_size: 256
n_epochs: 4
log_std_init: -3.0
normalize: true
eval_every: 4000
eval_episodes: 2
eval_mismatch: randomized
harm_tolerance: 0.02
checkpoint_every: 4000
progress_bar: false
