# The residual agent (configs/train/residual_setpoint_ppo.yaml) over three seeds, judged on the
# held-out mismatch distribution (randomized_heldout: ranges and types training never draws) and
# on the nominal plant (do no harm). 8 min of training wall time per seed (two trials at a time
# on this 2-core machine), 20 held-out episodes per mismatch and seed.
name: residual_heldout
description: "residual_setpoint_ppo x 3 seeds, 8 min training each, evaluated on randomized_heldout and nominal (20 episodes)"
train: residual_setpoint_ppo
overrides:
  time_limit_s: 480.0
grid:
  seed: [0, 1, 2]
search: grid
resources: {cpus: 1, torch_threads: 1, max_concurrent_trials: 2}
evaluation: {mismatches: [randomized_heldout, nominal], episodes: 20, seed: 0}
max_failures: 1
report_every: 4096
