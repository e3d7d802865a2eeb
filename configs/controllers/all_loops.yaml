# Thesis fig. 5.4: motion + internal-force impedance + object impedance, thesis gains (defaults).
name: all_loops
description: "All three loops, thesis gains (K_p=100, K_v=12, S_i0=100, B_i0=1, D_o=0.1, 5 Hz object impedance)"
internal: {enabled: true}
object: {enabled: true, form: model}
