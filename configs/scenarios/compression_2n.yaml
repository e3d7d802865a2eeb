# Thesis fig. 4.9: free motion in z with a desired 2 N squeeze (internal force along y for the +-y
# grasp), motion + internal impedance loops.
# Chosen: min-jerk +0.05 m in z from t = 0.1 s to 0.6 s, no rotation; squeeze min-jerk ramp 0 -> 2 N
# from t = 0.2 s to 0.7 s; initial offset 5 mm / 0.02 rad per axis; duration 1.5 s.
name: compression_2n
description: "Squeeze 2 N (min-jerk ramp t = 0.2-0.7 s) while moving +0.05 m in z (t = 0.1-0.6 s); offset 5 mm, 0.02 rad"
thesis_figure: "4.9"
duration: 1.5
controller: motion_internal
initial_pose: {position: [-0.4, 0.0, 0.2], rotvec: [0.0, 0.0, 0.0]}
# Random part (item 8 of issue 10): drawn per episode from the reset seed, so episodes differ.
initial_offset: {position: [0.005, 0.005, 0.005], rotvec: [0.02, 0.02, 0.02], random_position_std: 0.001, random_rotvec_std: 0.005}
translation:
  - {kind: min_jerk, start: 0.1, duration: 0.5, amplitude: [0.0, 0.0, 0.05]}
internal_wrench:
  squeeze: 2.0
  ramp: {start: 0.2, duration: 0.5, shape: min_jerk}
