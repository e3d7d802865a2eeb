# Wrist force/torque sensors with white noise and a fixed bias (same on both sensors, world axes).
# The cascade feeds the measured wrenches forward (J^T h): 0.1 N / 0.005 N m of bias already
# drives it off the wall, 0.2 N / 0.01 N m makes it terminate; this config degrades it visibly.
name: sensor_noise_bias
description: "F/T sensors: noise 0.1 N / 0.005 N m (std) and bias (0.05, -0.05, 0.05) N, (0.002, 0.002, -0.002) N m"
plant:
  sensor_noise:
    force_std: 0.1
    torque_std: 0.005
    force_bias: [0.05, -0.05, 0.05]
    torque_bias: [0.002, 0.002, -0.002]
