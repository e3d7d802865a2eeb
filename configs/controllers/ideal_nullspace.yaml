# Report (De Pascali/Erhart), figs. 1-3: task-space impedance of each "ideal" manipulator (eq. 19),
# geometrically consistent isotropic stiffness, desired internal wrench added through the null space.
# Gains: K_t = 1000 N/m, d_t = 63.25 N s/m (critical for 1 kg), K_r = 50 N m/rad, d_r = 1.414 N m s/rad
# (critical for 0.01 kg m^2); EE model 1 kg / 0.01 kg m^2, object feedforward 0.1 kg / 4e-4 kg m^2.
name: ideal_nullspace
description: "Ideal manipulators, impedance K_t=1000 N/m, K_r=50 N m/rad (critical damping), internal wrench via the null space"
approach: nullspace
ee_state: rigid_grasp
stiffness_translation: 1000.0
stiffness_rotation: 50.0
damping_translation: 63.25
damping_rotation: 1.414
ee_mass: 1.0
ee_inertia: 0.01
object_mass: 0.1
object_inertia: 4.0e-4
