# cascade_pi: the classical adaptive baseline of issue 11 -- all_loops plus the integral set-point
# adaptation (CascadeConfig.adaptation, updated every control step): the measured internal-wrench
# error is integrated into the desired internal wrench (ki_internal, kept in Ker G) and, while
# contact is commanded, the contact-force error into the object's z set-point (ki_force, clipped to
# +-force_bound). Loop gains: ki_force * S_wall = 10 /s on the nominal 1e4 N/m wall (20 /s, 30 /s
# on the 2e4, 3e4 N/m held-out walls), ki_internal = 10 /s. Chosen from {(1e-3, 5), (2e-3, 20)} on
# nominal / stiff_wall / sensor_noise_bias / heavy_links (docs/residual_rl.md); evaluated beside the
# cascade by `coop-envs evaluate --policy residual` and usable as the residual's base (base: cascade_pi).
name: cascade_pi
description: "all_loops + integral set-point adaptation (ki_internal 10 /s, ki_force 1e-3 m/(N s), bound 5 mm)"
internal: {enabled: true}
object: {enabled: true, form: model}
adaptation: {ki_internal: 10.0, ki_force: 0.001, force_bound: 0.005}
