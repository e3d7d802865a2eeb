# The residual agent over seeds, judged on the held-out mismatch distribution (randomized_heldout:
# ranges and types training never draws) and on the nominal plant (do no harm). Short budget: 10 min
# of training wall time per seed (time_limit_s; three seeds share this 2-core machine at once), 8
# held-out episodes per mismatch. For results worth citing raise time_limit_s (the committed agent
# had 45 min) and evaluation.episodes (>= 40).
name: residual_heldout
description: "residual_ppo x 3 seeds, 10 min training each, evaluated on randomized_heldout and nominal (8 episodes)"
train: residual_ppo
overrides:
  time_limit_s: 600.0
grid:
  seed: [0, 1, 2]
search: grid
resources: {cpus: 0.6, torch_threads: 1, max_concurrent_trials: 3}
evaluation: {mismatches: [randomized_heldout, nominal], episodes: 8, seed: 0}
max_failures: 1
report_every: 2048
