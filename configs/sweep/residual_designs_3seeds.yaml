# Issue 22 item 5: the two training formulations of the recommended residual design, three training
# seeds each, on a reduced budget the shared 2-core machine affords (24,576 decisions = 24 PPO
# iterations of 1024, or 12 min of wall time, whichever comes first; do-no-harm validation in process
# every 8192 decisions on the validation seeds 90000+). weighted_sum is residual_mfid_ppo_fallback
# (contact force and internal wrench improvements summed); lagrangian is residual_mfid_ppo_lagrangian
# (the internal wrench's degradation vs the base as a PPO-Lagrangian constraint, budget 0; the same
# constraint block as configs/train/residual_mfid_ppo_lagrangian.yaml, checked by tests/test_constrained.py).
# The trial's own evaluation is nominal only (8 episodes): the held-out evaluation of every model is
# run once afterwards with `coop-envs evaluate` (docs/residual_rl.md).
name: residual_designs_3seeds
description: "weighted-sum vs PPO-Lagrangian residual PPO, 3 seeds each, 24,576 decisions per trial"
train: residual_mfid_ppo_fallback
overrides:
  total_timesteps: 24576
  time_limit_s: 720.0
  eval_every: 8192
  checkpoint_every: 4096
variants:
  weighted_sum: {}
  lagrangian: {constraint: {term: internal_wrench, budget: 0.0, lr: 0.05, initial: 1.0}}
grid:
  seed: [0, 1, 2]
search: grid
resources: {cpus: 1, torch_threads: 1, max_concurrent_trials: 2}
evaluation: {mismatches: [nominal], episodes: 8, seed: 0}
max_failures: 1
report_every: 4096
