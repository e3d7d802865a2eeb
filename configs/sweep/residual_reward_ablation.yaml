# Issue 23 item 2: is the counterfactual reward (improvement over a twin base episode, ~1.9x mj_step
# wherever it runs, docs/benchmarks.md) needed, or does a reward without the twin serve as well?
# Modelled exactly on residual_designs_3seeds.yaml (same train config, overrides, seeds, resources)
# with one variant, no_twin: env.reward_baseline none (the tracking terms are the plain per-step
# penalties, no base rollout at reset). The do-no-harm validation is unchanged: it still runs the base
# on the validation seeds 90000+ and compares against it, so model selection keeps its meaning.
# time_limit_s 1800 (not 720) so every trial reaches its full 24,576 decisions under machine load;
# an unequal budget would confound the ablation. Held-out evaluation runs once afterwards with
# `coop-envs evaluate` (docs/residual_rl.md).
name: residual_reward_ablation
description: "residual PPO without the counterfactual twin reward, 3 seeds, 24,576 decisions per trial"
train: residual_mfid_ppo_fallback
overrides:
  total_timesteps: 24576
  time_limit_s: 1800.0
  eval_every: 8192
  checkpoint_every: 4096
variants:
  no_twin: {env: {reward_baseline: none}}
grid:
  seed: [0, 1, 2]
search: grid
resources: {cpus: 1, torch_threads: 1, max_concurrent_trials: 2}
evaluation: {mismatches: [nominal], episodes: 8, seed: 0}
max_failures: 1
report_every: 4096
