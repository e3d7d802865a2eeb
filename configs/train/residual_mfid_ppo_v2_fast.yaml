# Proposed (issue 23), not yet the shipped agent: residual_mfid_ppo_fallback on CoopImpedanceResidual-v2's
# reward and laid out for throughput. Differences, each a learning change except the last two:
# - reward_baseline: none: the plain squared tracking penalties, no counterfactual twin episode (v2's default;
#   3 seeds trained as well as the counterfactual on the validation score, docs/envs/CoopImpedanceResidual-v0.md);
# - n_envs 8 (4 workers per scenario) with n_steps 128: the same 1024 decisions per PPO update, batch 256,
#   4 epochs; the native vector env steps the 8 in one compiled call and SB3 runs one forward per 8 decisions;
# - vec_env: native and eval_process: true: bit-identical training and selection to dummy / in-process
#   (tests/test_vector_env.py, tests/test_residual.py); the validation runs in another process.
# Its decisions/s against the old code: docs/benchmarks.md, "Training throughput".
name: residual_mfid_ppo_v2_fast
description: "residual_mfid_ppo_fallback on the twin-free reward (v2), 8 native workers, validation in another process, 20 min"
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
  reward_baseline: none
  reward_floor: [0.001, 0.01, 0.001]
  action_penalty: 70.0
  curriculum: {nominal_fraction: 0.3, single_episodes: 30}
scenarios: [wall_all_loops, free_motion_internal]
total_timesteps: 3000000
time_limit_s: 1200.0
n_envs: 8
vec_env: native
seed: 0
torch_threads: 1
net_arch: [64, 64]
learning_rate: 5.0e-05
gamma: 0.97
n_steps: 128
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
eval_process: true
fallback_sigma: 6.0
