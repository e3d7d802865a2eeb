# The previous committed residual agent (agents/trained/residual_setpoint_ppo; the committed one is now
# residual_fid_ppo): PPO on CoopImpedanceResidual-v0 over cascade_pi, with the set-point action
# restricted to the two wall channels (commanded object z
# +-1 mm and the factor on the controller's wall stiffness S_env in [0.5, 2]; both gated: zero until
# contact is commanded), the identification observation (8-decision history, wall-stiffness and
# gravity-deficit features), the counterfactual reward (improvement over cascade_pi alone on the same
# plant and seed, per-phase normalised), the L1 action penalty calibrated for these channels (harm
# on nominal 20 per unit |a| and decision at |a| = 0.3: `python scripts/residual_experiments.py calibrate`), VecNormalize, a
# curriculum (30% nominal, single mismatches first) on the TRAINING ranges (randomized), two
# scenarios (wall_all_loops, free_motion_internal; one per worker) and do-no-harm checkpoint
# selection on nominal. Budget: 20 min of wall time on this 2-core machine.
# Why the wall channels alone: with all 22 set-point channels the same PPO raised the nominal
# internal-wrench error above the 2% band at every evaluation (docs/residual_rl.md, "Action space").
name: residual_setpoint_ppo
description: "Residual PPO over cascade_pi: gated wall set-point channels, identification obs, counterfactual reward, 2 scenarios, 20 min"
algorithm: PPO
env:
  mismatch: randomized
  base: cascade_pi
  residual: setpoint
  setpoint_channels: [wall]
  gating: true
  history: 8
  features: true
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
