# The constrained form of the recommended residual design (issue 22 item 3): residual_mfid_ppo_fallback
# with one change, the internal-wrench term leaves the reward and becomes a cost under a Lagrange
# multiplier (PPO-Lagrangian, coop_envs.agents.constrained): the reward PPO sees is the contact-force
# (and pose, L1) improvement minus lambda times the internal wrench's degradation relative to the base,
# and lambda rises by dual ascent while the rollout's mean degradation is above 0 (no worse than the base).
# initial 1 starts at exactly the weighted-sum reward; lr 0.05: the per-decision cost is heavy-tailed (Gaussian
# exploration of std 0.05 around the zero residual costs 0.5-2.5 per decision on 6 of 8 training-mix
# episodes, 1e3 on 2: seeds 95000-95007), so a rollout's mean cost of ~1-50 moves lambda by ~0.05-2.5 per
# PPO iteration (1024 decisions). docs/residual_rl.md.
name: residual_mfid_ppo_lagrangian
description: "PPO-Lagrangian over cascade_pi_mfid: contact-force reward, internal-wrench degradation vs the base as a constraint (budget 0), fallback sigma 6, 20 min"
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
  reward_baseline: counterfactual
  reward_floor: [0.001, 0.01, 0.001]
  action_penalty: 70.0
  curriculum: {nominal_fraction: 0.3, single_episodes: 30}
scenarios: [wall_all_loops, free_motion_internal]
total_timesteps: 3000000
time_limit_s: 1200.0
n_envs: 2
vec_env: dummy
seed: 0
torch_threads: 1
net_arch: [64, 64]
learning_rate: 5.0e-05
gamma: 0.97
n_steps: 512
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
fallback_sigma: 6.0
constraint: {term: internal_wrench, budget: 0.0, lr: 0.05, initial: 1.0}
