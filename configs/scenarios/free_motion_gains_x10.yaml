# Thesis fig. 4.7: free motion, motion + internal impedance with D_i, B_i, S_i x10.
# Chosen (OCR shows no amplitudes): min-jerk from t = 0.1 s to 0.6 s, +0.05 m in x, +0.05 m in z,
# +0.2 rad about x; initial offset 5 mm per axis and 0.02 rad per axis; duration 1.5 s.
name: free_motion_gains_x10
description: "Free motion, internal impedance D, B, S x10: min-jerk +0.05 m x, +0.05 m z, +0.2 rad about x over t = 0.1-0.6 s; offset 5 mm, 0.02 rad"
thesis_figure: "4.7"
duration: 1.5
controller: motion_internal_gains_x10
initial_pose: {position: [-0.4, 0.0, 0.2], rotvec: [0.0, 0.0, 0.0]}
# Random part (item 8 of issue 10): drawn per episode from the reset seed, so episodes differ.
initial_offset: {position: [0.005, 0.005, 0.005], rotvec: [0.02, 0.02, 0.02], random_position_std: 0.001, random_rotvec_std: 0.005}
translation:
  - {kind: min_jerk, start: 0.1, duration: 0.5, amplitude: [0.05, 0.0, 0.05]}
rotation:
  axis: [1.0, 0.0, 0.0]
  components:
    - {kind: min_jerk, start: 0.1, duration: 0.5, amplitude: 0.2}
