# The training distribution: per episode, five independent mismatch groups (object mass, link
# masses, joint friction, F/T sensor noise+bias, wall stiffness) are each active with probability
# 0.5 (else nominal), an active one drawn uniformly between nominal and its named value (wall:
# log-uniform between the soft and the stiff wall; sensor bias: uniform per component within
# +-the named bias), from the env's seeded generator. Evaluation uses held-out seeds
# (coop_envs.agents.train.HELD_OUT_SEED_BASE and up) that training never uses.
name: randomized
description: "Per-episode draws, each group active w.p. 0.5 (object 0.1-0.5 kg, links x1-1.2, friction, F/T noise+bias, wall 5e3-2e4 N/m)"
randomize:
  object_mass: [0.1, 0.5]
  link_mass_factor: [1.0, 1.2]
  joint_damping: [0.0, 0.05]
  joint_frictionloss: [0.0, 0.005]
  wall_stiffness: [5000.0, 20000.0]
  force_std: [0.0, 0.1]
  torque_std: [0.0, 0.005]
  force_bias: 0.05
  torque_bias: 0.002
  active_probability: 0.5
