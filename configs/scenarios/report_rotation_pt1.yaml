# Report fig. 3 (De Pascali/Erhart): N "ideal" manipulators squeezing the sphere, constant rotation after a PT1-filtered velocity step.
# Chosen: constant squeeze 10 N per arm from t = 0; x velocity 0.1 m/s * sin(2 pi 1 Hz t) from t = 0
# (continuous start, x stays within 0.032 m); at t = 0.5 s a step to 0.04 m/s in z and to 0.4 rad/s
# about the axis (0, 1, 1)/sqrt(2), both steps through a PT1 filter with 50 ms; no initial offset; duration 2.5 s (0.08 m in z, 0.8 rad).
name: report_rotation_pt1
description: "Report fig. 3: as report_rotation_step, the velocity step filtered by a 50 ms PT1"
duration: 2.5
controller: ideal_nullspace
translation:
  - {kind: sine_velocity, start: 0.0, velocity: [0.1, 0.0, 0.0], frequency: 1.0, phase: 0.0}
  - {kind: velocity, start: 0.5, velocity: [0.0, 0.0, 0.04], pt1_time_constant: 0.05}
rotation:
  axis: [0.0, 1.0, 1.0]
  components:
    - {kind: velocity, start: 0.5, velocity: 0.4, pt1_time_constant: 0.05}
internal_wrench:
  squeeze: 10.0
