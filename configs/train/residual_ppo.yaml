# The committed residual agent (agents/trained/residual_ppo): PPO on CoopImpedanceResidual-v0, the
# residual as joint torques on top of the cascade, trained on the randomized mismatch distribution
# of the default scenario (wall_all_loops), for 45 min of wall time on the 2-core machine
# (time_limit_s; total_timesteps is only an upper bound). Two envs in one process (DummyVecEnv):
# on 2 shared cores one process per training was faster than SubprocVecEnv.
name: residual_ppo
description: "Residual PPO (joint torques, 50 Hz) on the randomized mismatch distribution, wall_all_loops, 45 min"
algorithm: PPO
env:
  scenario: wall_all_loops
  mismatch: randomized
  decision_hz: 50.0
  base: cascade
  residual: joint_torque
  torque_scale: [0.5, 0.5, 0.5, 0.05, 0.02, 0.02]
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
log_std_init: -3.0
checkpoint_every: 20000
