# Report fig. 1 (De Pascali/Erhart): N "ideal" free-floating manipulators squeezing the sphere,
# translation only, no rotation; null-space approach (the allocator is the comparison run).
# Chosen: constant squeeze 10 N per arm toward the centre from t = 0; min-jerk (+0.05, +0.05, +0.1) m
# from t = 0.5 s to 1.5 s; no initial offset; duration 2.5 s.
name: report_translation
description: "Report fig. 1: squeeze 10 N per arm, min-jerk translation (+0.05, +0.05, +0.1) m over t = 0.5-1.5 s"
duration: 2.5
controller: ideal_nullspace
translation:
  - {kind: min_jerk, start: 0.5, duration: 1.0, amplitude: [0.05, 0.05, 0.1]}
internal_wrench:
  squeeze: 10.0
