# Thesis fig. 4.10: free motion with a disturbance force at the object centre, sum of sines at 2, 7
# and 19 Hz scaled 0.1 N (x), 0.05 N (y), 0.05 N (z); motion + internal impedance loops.
# Chosen: translation as the free-motion scenarios (min-jerk +0.05 m x, +0.05 m z, t = 0.1-0.6 s),
# no rotation; sines with zero phase from t = 0; initial offset 5 mm / 0.02 rad; duration 1.5 s.
name: disturbance
description: "Sines at 2, 7, 19 Hz x (0.1, 0.05, 0.05) N on the object from t = 0, moving +0.05 m x and z (t = 0.1-0.6 s)"
thesis_figure: "4.10"
duration: 1.5
controller: motion_internal
initial_pose: {position: [-0.4, 0.0, 0.2], rotvec: [0.0, 0.0, 0.0]}
# Random part (item 8 of issue 10): drawn per episode from the reset seed, so episodes differ.
initial_offset: {position: [0.005, 0.005, 0.005], rotvec: [0.02, 0.02, 0.02], random_position_std: 0.001, random_rotvec_std: 0.005}
translation:
  - {kind: min_jerk, start: 0.1, duration: 0.5, amplitude: [0.05, 0.0, 0.05]}
disturbance:
  frequencies: [2.0, 7.0, 19.0]
  phases: [0.0, 0.0, 0.0]
  scale: [0.1, 0.05, 0.05, 0.0, 0.0, 0.0]
  start: 0.0
