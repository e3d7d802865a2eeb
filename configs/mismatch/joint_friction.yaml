# Viscous and Coulomb friction in every plant joint, absent from the controller's model. The
# cascade's force feedforward makes it very sensitive to unmodelled joint torques: with
# Coulomb 0.05 N m it diverges within 0.26 s (internal force > 50 N), with 0.005 N m (this config)
# it survives but the contact force settles at ~7.4 N instead of 5 N.
name: joint_friction
description: "Plant joint friction: viscous 0.05 N m s/rad + Coulomb 0.005 N m per joint (not modelled)"
plant: {joint_damping: 0.05, joint_frictionloss: 0.005}
