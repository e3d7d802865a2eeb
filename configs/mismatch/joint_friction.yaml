# Viscous and Coulomb friction in every plant joint, absent from the controller's model. The
# cascade has no margin for unmodelled joint torques of either sign: this config ends 5 of 12
# episodes in "damage" (seeds 109100-109111), compensating it at 1 kHz ends none, and compensating
# friction the nominal plant does not have ends all 12 (docs/residual_rl.md,
# `coop-envs experiment compensation`).
name: joint_friction
description: "Plant joint friction: viscous 0.05 N m s/rad + Coulomb 0.005 N m per joint (not modelled)"
plant: {joint_damping: 0.05, joint_frictionloss: 0.005}
