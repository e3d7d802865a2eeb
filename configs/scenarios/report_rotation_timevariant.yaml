# Report, time-variant rotation (no figure): N "ideal" manipulators squeezing the sphere while the
# angular velocity varies sinusoidally, so the angular acceleration varies permanently.
# Chosen: constant squeeze 10 N per arm from t = 0; x velocity 0.1 m/s * sin(2 pi 1 Hz t); angular
# velocity 1 rad/s * sin(2 pi 1 Hz t) about (0, 1, 1)/sqrt(2) (angle 0 .. 0.32 rad, angular
# acceleration amplitude 6.3 rad/s^2), both from t = 0; no initial offset; duration 3 s (3 periods).
name: report_rotation_timevariant
description: "Report: squeeze 10 N, angular velocity 1 rad/s sin(2 pi 1 Hz t) about (0,1,1), x velocity 0.1 m/s sin(2 pi 1 Hz t)"
duration: 3.0
controller: ideal_nullspace
translation:
  - {kind: sine_velocity, start: 0.0, velocity: [0.1, 0.0, 0.0], frequency: 1.0, phase: 0.0}
rotation:
  axis: [0.0, 1.0, 1.0]
  components:
    - {kind: sine_velocity, start: 0.0, velocity: 1.0, frequency: 1.0, phase: 0.0}
internal_wrench:
  squeeze: 10.0
