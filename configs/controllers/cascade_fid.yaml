# cascade_fid: a classical adaptive baseline -- all_loops plus the online identification of the
# plant's joint friction and its compensation inside the 1 kHz loop (CascadeConfig
# .friction_identification): recursive least squares (forgetting 0.999 per step, a 1 s memory) on
# the unmodelled joint torque tau - RNEA_model - J^T h with regressors RNEA_model (link-mass error),
# qd (viscous) and tanh(qd / 0.01 rad/s) (Coulomb), frozen while contact is commanded; the estimates
# minus a dead zone of 0.02 N m s/rad and 0.002 N m are compensated. Why and what it does:
# docs/controllers.md ("Adaptive baselines"), `coop-envs experiment compensation`.
# Evaluated beside the cascade by `coop-envs evaluate --policy residual`; usable as the residual's
# base (base: cascade_fid, or cascade_pi_fid with the set-point adaptation as well).
name: cascade_fid
description: "all_loops + online joint-friction identification (RLS, forgetting 0.999, frozen in contact) and compensation"
internal: {enabled: true}
object: {enabled: true, form: model}
friction_identification: {forgetting: 0.999, initial_covariance: 100.0, dead_zone: [0.02, 0.002], max_compensation: [0.1, 0.01]}
