# The SAC alternative to residual_ppo (the default algorithm of `coop-envs train`), with the
# residual-specific safeguards of agents/train.py: policy-driven warm-up (learning_starts), critic
# warm-up on base-policy transitions (critic_warmup gradient steps with the actor frozen) and a
# 30x smaller actor learning rate. Measured (docs/residual_rl.md): when the actor starts to learn
# its returns still fall from about -340 to -850 before recovering (-495 after 27k decisions,
# 15 min), while PPO improved steadily on the same env; hence residual_ppo is the committed agent.
name: residual_sac
description: "Residual SAC (joint torques, 50 Hz) on the randomized mismatch distribution, wall_all_loops"
algorithm: SAC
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
batch_size: 256
buffer_size: 200000
learning_starts: 2000
critic_warmup: 5000
actor_lr_factor: 0.03
gradient_steps: 2
ent_coef: auto_0.1
target_entropy: -24.0
log_std_init: -3.0
checkpoint_every: 20000
