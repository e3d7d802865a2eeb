# The thesis's set-up (spec system.md): two Philips arms, the 0.1 kg / 0.1 m sphere, the wall at
# z = 0.4 m with S_env = 1e4 N/m and B_env = 1 N s/m, gravity along -x, 1 kHz physics.
# Omitted fields take the defaults of coop_envs.params.SceneParams (documented there).
n_arms: 2
arm_model: philips
base_positions: [[0.0, 0.21, 0.0], [0.0, -0.21, 0.0]]
grasp_directions: [[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]]
object: {radius: 0.1, mass: 0.1}
wall: {position: 0.4, stiffness: 10000.0, damping: 1.0, model: linear}
gravity: [-9.81, 0.0, 0.0]
timestep: 0.001
integrator: implicitfast
