# residual_fid_ppo with an asymmetric critic: the env appends the plant's parameters to the
# observation (env.privileged) and agents.policies.PrivilegedCriticPolicy lets only the value function
# see them (the actor's copy of those entries is zero), so the advantages come from a critic that knows
# the plant while the policy acts on measured signals only. Otherwise identical to residual_fid_ppo
# (same seed, budget and do-no-harm selection): the A/B of docs/residual_rl.md, "Privileged critic".
name: residual_fid_ppo_privileged
description: "Residual PPO over cascade_pi_fid, privileged critic: gated wall set-point channels, identification obs, counterfactual reward, 2 scenarios, 20 min"
algorithm: PPO
privileged_critic: true
env:
  mismatch: randomized
  base: cascade_pi_fid
  residual: setpoint
  setpoint_channels: [wall]
  gating: true
  history: 8
  features: true
  privileged: true
  reward_baseline: counterfactual
  action_penalty: 20.0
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
eval_every: 4000
eval_episodes: 2
eval_mismatch: randomized
harm_tolerance: 0.02
checkpoint_every: 4000
progress_bar: false
