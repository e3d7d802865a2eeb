# The TRAINING distribution: per episode, five independent mismatch groups (object mass, link
# masses, joint friction, F/T sensor white noise, wall stiffness) are each active with probability
# 0.5 (else nominal), an active one drawn uniformly in its range (wall: log-uniform), from the env's
# seeded generator. Its ranges exclude everything randomized_heldout and the single held-out
# configs evaluate: no F/T bias, no actuator gain error, no sensor delay, no grasp offset; object
# <= 0.3 kg (held out: 0.5), links <= +10% (held out: +20%), wall 5e3-1.5e4 N/m (held out: 2e4, 3e4),
# friction below the joint_friction config's.
name: randomized
description: "Training draws, each group active w.p. 0.5: object 0.1-0.3 kg, links x1-1.1, friction, F/T noise (no bias), wall 5e3-1.5e4 N/m"
randomize:
  object_mass: [0.1, 0.3]
  link_mass_factor: [1.0, 1.1]
  joint_damping: [0.0, 0.03]
  joint_frictionloss: [0.0, 0.003]
  sensor: {force_std: [0.0, 0.05], torque_std: [0.0, 0.0025], force_bias: 0.0, torque_bias: 0.0}
  wall_stiffness: [5000.0, 15000.0]
  active_probability: 0.5
