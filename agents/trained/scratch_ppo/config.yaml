name: scratch_ppo
description: 'From-scratch PPO (no base action: the action is the whole normalised
  torque), randomized mismatch, 45 min'
algorithm: PPO
env:
  scenario: wall_all_loops
  controller: null
  mismatch: randomized
  initial_offset_std:
  - 0.002
  - 0.01
  decision_hz: 50.0
  base: none
  residual: joint_torque
  force_scale: 0.1
  moment_scale: 0.002
  torque_scale:
  - 0.2
  - 0.2
  - 0.1
  - 0.01
  - 0.01
  - 0.01
  reward:
    internal_wrench: 3.0
    contact_force: 1.0
    pose: 100.0
    effort: 1.0
    moment_scale: 10.0
    rotation_scale: 0.1
  termination_penalty: 10.0
  limits:
    max_internal_force: 50.0
    max_internal_moment: 5.0
    max_position_error: 0.1
    max_rotation_error: 0.5
  history: 0
  features: false
  reward_baseline: none
total_timesteps: 1000000
n_envs: 2
vec_env: dummy
seed: 0
torch_threads: 1
net_arch:
- 128
- 128
learning_rate: 0.0003
gamma: 0.97
batch_size: 256
buffer_size: 200000
learning_starts: 2000
critic_warmup: 10000
actor_lr_factor: 0.1
tau: 0.005
gradient_steps: 2
ent_coef: auto_0.1
target_entropy: null
log_std_init: -2.5
action_noise_std: 0.1
n_steps: 512
n_epochs: 10
checkpoint_every: 20000
time_limit_s: 2700.0
save_replay_buffer: true
progress_bar: true
