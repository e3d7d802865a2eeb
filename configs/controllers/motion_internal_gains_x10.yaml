# Thesis fig. 4.7: internal impedance with D_i, B_i, S_i all multiplied by 10.
name: motion_internal_gains_x10
description: "Motion + internal impedance with D_i, B_i, S_i x10"
internal: {enabled: true, scale: 10.0}
object: {enabled: false}
