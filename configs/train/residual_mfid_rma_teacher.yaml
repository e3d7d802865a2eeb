# The teacher of Rapid Motor Adaptation (docs/residual_rl.md, "Teacher and student"): the shipped
# agent's settings (residual_mfid_ppo_fallback) with the plant's parameters in the ACTOR's
# observation (env.privileged, role: teacher), on a reduced budget (98k decisions, at most 11 min). Not
# deployable: `coop-envs distill` turns it into a student that sees the deployable observation only.
name: residual_mfid_rma_teacher
description: "RMA teacher: residual PPO over cascade_pi_mfid whose actor sees the plant's parameters, 98k decisions"
algorithm: PPO
role: teacher
env:
  mismatch: randomized
  base: cascade_pi_mfid
  residual: setpoint
  setpoint_channels: [wall]
  gating: true
  history: 8
  features: true
  privileged: true
  reward: {internal_wrench: 3.0, pose: 100.0, effort: 1.0, squared: true}
  reward_baseline: counterfactual
  reward_floor: [0.001, 0.01, 0.001]
  action_penalty: 70.0
  curriculum: {nominal_fraction: 0.3, single_episodes: 30}
scenarios: [wall_all_loops, free_motion_internal]
total_timesteps: 98304
time_limit_s: 660.0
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
