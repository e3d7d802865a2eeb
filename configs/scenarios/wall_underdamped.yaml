# Thesis fig. D.3: contact with the wall z = 0.4 m, all loops with the underdamped object impedance D_o = 0.02, B_o - B_env = 0.94, S_o - S_env = 19.74.
# Commanded: min-jerk +0.1 m in z from t = 0 to 0.5 s (the sphere surface goes from z = 0.3 to the
# wall), then a 5 N contact force ramping linearly in 5 ms from t = 0.5 s, held; the commanded z
# includes the 5 N / S_env penetration (T5.11). Chosen: initial offset 5 mm / 0.02 rad per axis,
# duration 1.5 s.
name: wall_underdamped
description: "Wall, all loops, underdamped object impedance: +0.1 m in z to the wall (t = 0-0.5 s), then 5 N contact force ramped in 5 ms"
thesis_figure: "D.3"
duration: 1.5
controller: all_loops_underdamped
initial_pose: {position: [-0.4, 0.0, 0.2], rotvec: [0.0, 0.0, 0.0]}
# Random part (item 8 of issue 10): drawn per episode from the reset seed, so episodes differ.
initial_offset: {position: [0.005, 0.005, 0.005], rotvec: [0.02, 0.02, 0.02], random_position_std: 0.001, random_rotvec_std: 0.005}
translation:
  - {kind: min_jerk, start: 0.0, duration: 0.5, amplitude: [0.0, 0.0, 0.1]}
contact:
  force: 5.0
  ramp: {start: 0.5, duration: 0.005, shape: linear}
  couple_position: true
