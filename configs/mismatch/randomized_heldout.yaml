# The HELD-OUT evaluation distribution: only ranges and types the training distribution
# (randomized) never draws. Eight groups, each active w.p. 0.35: object 0.4-0.6 kg, links x1.15-1.25,
# joint friction 0.04-0.06 N m s/rad + 0.004-0.006 N m, F/T noise above training's plus a bias,
# wall 2e4-3e4 N/m, and the unseen types: actuator gain error 2-10% per joint (random sign), one
# extra step of sensor delay, grasp points 2 mm off along the sphere. Never train on it.
name: randomized_heldout
description: "Held-out draws only (each group w.p. 0.35): object 0.4-0.6 kg, links x1.15-1.25, friction, F/T bias, wall 2e4-3e4, gain +-2-10%, delay 1 step, grasp 2 mm"
randomize:
  object_mass: [0.4, 0.6]
  link_mass_factor: [1.15, 1.25]
  joint_damping: [0.04, 0.06]
  joint_frictionloss: [0.004, 0.006]
  sensor: {force_std: [0.06, 0.1], torque_std: [0.003, 0.005], force_bias: 0.05, torque_bias: 0.002}
  wall_stiffness: [20000.0, 30000.0]
  actuator_gain_error: [0.02, 0.1]
  sensor_delay_steps: [1, 1]
  grasp_offset: [0.002, 0.002]
  active_probability: 0.35
