# Issue 23: does the proposed fast config (residual_mfid_ppo_v2_fast: the twin-free reward, 8 native
# workers with n_steps 128, i.e. the same 1024 decisions per PPO update, validation in another process)
# learn as well as the two earlier 3-seed designs? Modelled exactly on residual_reward_ablation.yaml
# (same overrides and seeds); the train config is the only change. It has no variants: its reward is
# already the twin-free one (reward_baseline none). time_limit_s 1800 so every trial reaches its full
# 24,576 decisions under machine load. One trial at a time: eval_process true starts a second process
# for the validation, so a trial uses up to 2 processes on the shared 2-core machine. Held-out
# evaluation runs once afterwards with `coop-envs evaluate` (docs/residual_rl.md).
name: residual_v2_fast_3seeds
description: "the proposed fast config (v2 reward, 8 native workers, validation in another process), 3 seeds, 24,576 decisions per trial"
train: residual_mfid_ppo_v2_fast
overrides:
  total_timesteps: 24576
  time_limit_s: 1800.0
  eval_every: 8192
  checkpoint_every: 4096
grid:
  seed: [0, 1, 2]
search: grid
resources: {cpus: 1, torch_threads: 1, max_concurrent_trials: 1}
evaluation: {mismatches: [nominal], episodes: 8, seed: 0}
max_failures: 1
report_every: 4096
