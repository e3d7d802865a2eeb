# Thesis fig. D.3: all loops, underdamped object impedance D_o=0.02, B_o-SB_env=0.94, S_o-SS_env=19.74.
name: all_loops_underdamped
description: "All loops, underdamped object impedance (D_o=0.02, B_o-B_env=0.94, S_o-S_env=19.74)"
internal: {enabled: true}
object:
  enabled: true
  form: model
  inertia: [0.02, 0.02, 0.02, 0.02, 0.02, 0.02]
  damping_net: [0.94, 0.94, 0.94, 0.94, 0.94, 0.94]
  stiffness_net: [19.74, 19.74, 19.74, 19.74, 19.74, 19.74]
