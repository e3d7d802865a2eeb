# The recommended residual agent (agents/trained/residual_mfid_ppo_fallback): PPO on the two gated wall
# set-point channels over cascade_pi_mfid (the cascade with integral set-point adaptation, online
# joint-friction identification and link-mass compensation), squared counterfactual tracking reward,
# L1 action penalty 70, do-no-harm selection on 8 validation episodes per plant, fallback to the base
# beyond 6 training standard deviations of the observation; 20 min. docs/residual_rl.md.
name: residual_mfid_ppo_fallback
description: "Residual PPO over cascade_pi_mfid, squared reward, fallback to the base beyond 6 sigma of the training observations, 8-episode do-no-harm selection, 20 min"
algorithm: PPO
env:
  mismatch: randomized
  base: cascade_pi_mfid
  residual: setpoint
  setpoint_channels: [wall]
  gating: true
  history: 8
  features: true
  reward: {internal_wrench: 3.0, pose: 100.0, effort: 1.0, squared: true}
  reward_baseline: counterfactual
  reward_floor: [0.001, 0.01, 0.001]
  action_penalty: 70.0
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
eval_every: 8000
eval_episodes: 8
eval_mismatch: randomized
harm_tolerance: 0.02
checkpoint_every: 4000
progress_bar: false
fallback_sigma: 6.0
