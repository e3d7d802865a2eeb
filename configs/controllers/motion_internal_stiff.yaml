# Thesis fig. 4.8: stiffer internal impedance, S_i0 = 2000 (B_i0 = 1 keeps it critically damped).
name: motion_internal_stiff
description: "Motion + internal impedance with S_i0 = 2000"
internal: {enabled: true, s0: [2000.0, 2000.0, 2000.0, 2000.0, 2000.0, 2000.0]}
object: {enabled: false}
