name: residual_mfid_ppo_fallback
description: Residual PPO over cascade_pi_mfid, squared reward, fallback to the base
  beyond 6 sigma of the training observations, 8-episode do-no-harm selection, 20
  min
algorithm: PPO
env:
  scenario: wall_all_loops
  arm_model: philips
  controller: null
  variant: robust
  mismatch: randomized
  initial_offset_std:
  - 0.002
  - 0.01
  decision_hz: 50.0
  base: cascade_pi_mfid
  residual: setpoint
  setpoint:
    position: 0.001
    rotation: 0.01
    internal_force: 0.5
    internal_moment: 0.05
    gain_log2: 1.0
    torque_force: 0.5
    torque_moment: 0.05
    friction_viscous: 0.08
    friction_coulomb: 0.008
    deadband: 0.0
  setpoint_channels:
  - wall
  torque_channel: false
  gating: true
  force_scale: 1.0
  moment_scale: 0.1
  torque_scale: null
  history: 8
  features: true
  privileged: false
  reward:
    internal_wrench: 3.0
    contact_force: 1.0
    pose: 100.0
    effort: 1.0
    moment_scale: 10.0
    rotation_scale: 0.1
    squared: true
  reward_baseline: counterfactual
  reward_floor:
  - 0.001
  - 0.01
  - 0.001
  harm_weight: 1.0
  action_penalty: 70.0
  termination_penalty: 10.0
  limits:
    max_internal_force: 50.0
    max_internal_moment: 2.0
    max_position_error: 0.1
    max_rotation_error: 0.5
  curriculum:
    nominal_fraction: 0.3
    single_episodes: 30
total_timesteps: 3000000
n_envs: 2
vec_env: dummy
seed: 0
torch_threads: 1
net_arch:
- 64
- 64
learning_rate: 5.0e-05
gamma: 0.97
batch_size: 256
buffer_size: 200000
learning_starts: 2000
critic_warmup: 5000
actor_lr_factor: 0.03
tau: 0.005
gradient_steps: 2
ent_coef: auto_0.1
target_entropy: null
log_std_init: -3.0
action_noise_std: 0.1
n_steps: 512
n_epochs: 4
checkpoint_every: 4000
time_limit_s: 1200.0
save_replay_buffer: true
progress_bar: false
scenarios:
- wall_all_loops
- free_motion_internal
normalize: true
eval_every: 8000
eval_episodes: 8
eval_mismatch: randomized
harm_tolerance: 0.02
privileged_critic: false
fallback_sigma: 6.0
