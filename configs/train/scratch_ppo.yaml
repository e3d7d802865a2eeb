# The from-scratch comparison: the same algorithm and 45 min budget, no cascade underneath: the
# learner's action is the whole normalised joint torque (torque / limit), at the same 50 Hz.
name: scratch_ppo
description: "From-scratch PPO (no base action: the action is the whole normalised torque), randomized mismatch, 45 min"
algorithm: PPO
env:
  scenario: wall_all_loops
  mismatch: randomized
  decision_hz: 50.0
  base: none
  residual: joint_torque
  reward: {internal_wrench: 3.0, contact_force: 1.0, pose: 100.0, effort: 1.0, moment_scale: 10.0, rotation_scale: 0.1}
  termination_penalty: 10.0
total_timesteps: 1000000
time_limit_s: 2700.0
n_envs: 2
vec_env: dummy
seed: 0
torch_threads: 1
net_arch: [128, 128]
learning_rate: 0.0003
gamma: 0.97
n_steps: 512
batch_size: 256
n_epochs: 10
log_std_init: -2.5
checkpoint_every: 20000
