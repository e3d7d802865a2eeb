# Residual PPO over cascade_pi_fid: the committed design of residual_setpoint_ppo (gated wall set-point
# channels, identification observation, counterfactual reward, L1 penalty 20, VecNormalize, curriculum,
# two scenarios, do-no-harm selection, 20 min) on the classical adaptive base that also identifies and
# compensates the plant's joint friction online (configs/controllers/cascade_fid.yaml): the friction
# is what ends the held-out episodes, and a 50 Hz set-point residual cannot compensate it
# (docs/residual_rl.md, "What stops the damage").
name: residual_fid_ppo
description: "Residual PPO over cascade_pi_fid: gated wall set-point channels, identification obs, counterfactual reward, 2 scenarios, 20 min"
algorithm: PPO
env:
  mismatch: randomized
  base: cascade_pi_fid
  residual: setpoint
  setpoint_channels: [wall]
  gating: true
  history: 8
  features: true
  reward_baseline: counterfactual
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
