# Held-out type: the plant's motors give +-10% of the commanded torque (alternating per joint;
# MuJoCo actuator gear), the controller assumes ideal motors.
name: actuator_gain
description: "Plant motor gains +10% / -10% alternating over joints 1-6 (controller: ideal motors)"
plant: {actuator_gain: [1.1, 0.9, 1.1, 0.9, 1.1, 0.9]}
