# The committed residual agent (agents/trained/residual_setpoint_ppo): PPO on CoopImpedanceResidual-v0
# with the setpoint action space (commanded-pose offset +-1 mm / 0.01 rad, internal-wrench offset in
# Ker G +-0.5 N / 0.05 N m, gain factors [0.5, 2] on S_env, S_o, B_o, S_i; wall channels gated until
# contact is commanded) over cascade_pi, the identification observation (8-decision history,
# wall-stiffness and gravity-deficit features), the counterfactual reward (improvement over the base
# alone on the same plant and seed, per-phase normalised), the calibrated L1 action penalty,
# VecNormalize, a curriculum (30% nominal, single mismatches first) on the TRAINING ranges
# (randomized), two scenarios (wall_all_loops, free_motion_internal; one per worker), and do-no-harm
# checkpoint selection on nominal. Budget: 25 min of wall time on the shared 2-core machine.
name: residual_setpoint_ppo
description: "Residual PPO, setpoint action over cascade_pi, identification obs, counterfactual reward, 2 scenarios, 25 min"
algorithm: PPO
env:
  mismatch: randomized
  base: cascade_pi
  residual: setpoint
  gating: true
  history: 8
  features: true
  reward_baseline: counterfactual
  action_penalty: 100.0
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
