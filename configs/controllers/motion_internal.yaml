# Thesis figs. 4.6, 4.9, 4.10 and D.1: motion + internal-force impedance (S_i0=100, B_i0=1).
name: motion_internal
description: "Motion + internal-force impedance (S_i0=100, B_i0=1)"
internal: {enabled: true}
object: {enabled: false}
