# cascade_mfid: cascade_fid with the identified link-mass error compensated as well. The same online
# identification (RLS on the unmodelled joint torque tau - RNEA_model - J^T h, regressors RNEA_model,
# qd, tanh(qd / 0.01 rad/s), forgetting 0.999, frozen while contact is commanded) and friction
# compensation; in addition the model's inverse dynamics RNEA_model(q, qd, qdd_des) is scaled by 1 + m,
# m = the link-mass estimate minus a dead zone of 0.01, clipped to +-0.5. The dead zone is 10x the
# estimate's largest error on the training distribution's draws (randomized, links x1-1.1: |error|
# <= 0.001), so a plant whose links are nominal gets exactly cascade_fid's torques. Why and what it
# does: docs/controllers.md ("Adaptive baselines"), `coop-envs experiment mass-compensation`.
# Usable as the residual's base (base: cascade_mfid, or cascade_pi_mfid with the set-point adaptation).
name: cascade_mfid
description: "cascade_fid + compensation of the identified link-mass error (dead zone 0.01, bound 0.5)"
internal: {enabled: true}
object: {enabled: true, form: model}
friction_identification: {forgetting: 0.999, initial_covariance: 100.0, dead_zone: [0.02, 0.002], max_compensation: [0.1, 0.01], mass_dead_zone: 0.01, max_mass_compensation: 0.5, mass_excitation: 0.3, mass_min_joints: 3}
