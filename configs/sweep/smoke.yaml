# The smoke sweep of the test suite: 2 seeds x 2 training mismatches = 4 trials of a few seconds
# each (tiny PPO, a wall-time limit per trial), each evaluated on one held-out episode of a mismatch
# none of them is trained on. It checks the machinery (Tune, retries, reporting, aggregation), not
# the agent: its numbers mean nothing.
name: smoke
description: "Machinery check: 2 seeds x 2 training mismatches, seconds per trial, 1 held-out episode"
train: residual_mfid_ppo_fallback
overrides:
  total_timesteps: 96
  time_limit_s: 10.0
  n_envs: 1
  net_arch: [16, 16]
  n_steps: 32
  batch_size: 16
  n_epochs: 1
  checkpoint_every: 100000
grid:
  seed: [0, 1]
  env.mismatch: [nominal, soft_wall]
search: grid
resources: {cpus: 1, torch_threads: 1, max_concurrent_trials: 0}
evaluation: {mismatches: [stiff_wall], episodes: 1, seed: 0}
max_failures: 2
report_every: 32
