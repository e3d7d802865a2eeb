"""MJCF generation from :class:`~coop_envs.params.SceneParams` (nothing hand-edited).

Scene layout (thesis frame, x up): N arms (Philips 6-DOF or "ideal" free-floating end-effectors)
each welded at its grasp site to the sphere; a 6-axis force/torque sensor (force + torque sensors
on a massless-ish sensor body between hand and weld) per arm; the wall is drawn as a visual plate
only: its force is computed by :mod:`coop_envs.physics` from the penalty model of eq. 5.8, which
gives exactly S_env and B_env (MuJoCo's own contact solref would be scaled by the effective mass).
Contacts are disabled: the only interactions are the welds and the wall penalty force.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from coop_envs.geometry import matrix_to_quat
from coop_envs.params import URDF_ARMS, ArmParams, LinkParams, SceneParams

Array = NDArray[np.float64]

JOINT_NAMES = ("shoulder_roll", "shoulder_pitch", "elbow_pitch", "forearm_yaw", "wrist_pitch", "wrist_yaw")


def arm_joint_names(arm_model: str) -> tuple[str, ...]:
    """Joint names (without the ``arm{i}_`` prefix) of one arm: the Philips arm's or the URDF's."""
    if arm_model == "philips":
        return JOINT_NAMES
    from coop_envs.robots import joint_names

    return joint_names(arm_model)
_JOINT_AXES = ("0 0 1", "0 1 0", "0 1 0", "0 0 1", "0 1 0", "1 0 0")


def action_scale(scene: SceneParams) -> Array:
    """Physical value of action 1.0 per actuator: joint torque limits (N m) of every arm, or for
    ideal EEs the force (N) and moment (N m) limits; shape (nj n_arms,), nj = 6 for ideal EEs."""
    if scene.arm_model == "philips":
        per_arm = np.asarray(scene.arm.torque_limit, dtype=float)
    elif scene.arm_model in URDF_ARMS:
        from coop_envs.robots import torque_limits

        per_arm = torque_limits(scene.arm_model)
    else:
        per_arm = np.array([scene.ideal_force_limit] * 3 + [scene.ideal_moment_limit] * 3)
    return np.tile(per_arm, scene.n_arms)


def _fmt(v: Array | tuple[float, ...]) -> str:
    return " ".join(f"{float(x):.12g}" for x in v)


def grasp_rotation(direction: Array) -> Array:
    """Rotation of a grasp frame in the object frame, for an outward surface direction ``direction``.

    z points into the object (along -direction: the hand points at the centre); x is the object's
    x axis (up, at identity pose) projected on the tangent plane, or its z axis if that is parallel.
    For the right arm (direction +y) this is Rx(+pi/2), for the left arm (-y) Rx(-pi/2).
    """
    z = -np.asarray(direction, dtype=float)
    z /= np.linalg.norm(z)
    x = np.array([1.0, 0.0, 0.0])
    if abs(z @ x) > 0.9:
        x = np.array([0.0, 0.0, 1.0])
    x = x - (x @ z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _inertial(link: LinkParams) -> str:
    return f'<inertial pos="{_fmt(link.com)}" mass="{link.mass:.12g}" diaginertia="{_fmt(link.inertia)}"/>'


def _joints(prefix: str, first: int, arm: ArmParams) -> str:
    out = []
    for k in (first, first + 1):
        out.append(
            f'<joint name="{prefix}{JOINT_NAMES[k]}" axis="{_JOINT_AXES[k]}" damping="{arm.joint_damping:.12g}"'
            f' frictionloss="{arm.joint_frictionloss:.12g}"/>'
        )
    return "".join(out)


def _philips_arm(i: int, base: tuple[float, float, float], arm: ArmParams) -> str:
    """MJCF of arm i: bodies upper_arm (j1, j2), forearm (j3, j4), hand (j5, j6), sensor body."""
    p = f"arm{i}_"
    return f"""
    <body name="{p}base" pos="{_fmt(base)}">
      <geom class="visual" type="sphere" size="0.06" rgba="0.3 0.3 0.35 1"/>
      <body name="{p}upper_arm">
        {_joints(p, 0, arm)}{_inertial(arm.upper_arm)}
        <geom class="visual" type="capsule" fromto="0 0 0 {-arm.upper_arm_length:.12g} 0 0" size="0.0525"/>
        <body name="{p}forearm" pos="{-arm.upper_arm_length:.12g} 0 0">
          {_joints(p, 2, arm)}{_inertial(arm.forearm)}
          <geom class="visual" type="capsule" fromto="0 0 0 0 0 {arm.forearm_length:.12g}" size="0.0325"/>
          <body name="{p}hand" pos="0 0 {arm.forearm_length:.12g}">
            {_joints(p, 4, arm)}{_inertial(arm.hand)}
            <geom class="visual" type="box" pos="0 0 {0.5 * arm.hand_length:.12g}"
                  size="0.019 0.04 {0.5 * arm.hand_length - 0.01:.12g}" rgba="0.75 0.55 0.35 1"/>
            <body name="{p}ft" pos="0 0 {arm.hand_length:.12g}">
              <inertial pos="0 0 0" mass="{arm.sensor_mass:.12g}" diaginertia="1e-12 1e-12 1e-12"/>
              <site name="{p}grasp" size="0.008" rgba="1 0 0 1"/>
            </body>
          </body>
        </body>
      </body>
    </body>"""


def _urdf_arm(scene: SceneParams, i: int, actuators: list[str]) -> str:
    """MJCF of URDF arm i (coop_envs.robots); appends its torque motors (published limits) to ``actuators``."""
    from coop_envs.robots import arm_mjcf, joint_names, torque_limits

    arm = scene.arm
    body = arm_mjcf(
        scene.arm_model, f"arm{i}_", scene.base_positions[i], scene.base_rotvec(i), arm.mass_factor,
        arm.joint_damping, arm.joint_frictionloss, arm.sensor_mass,
    )
    for name, lim in zip(joint_names(scene.arm_model), torque_limits(scene.arm_model), strict=True):
        actuators.append(f'<motor name="arm{i}_{name}" joint="arm{i}_{name}" ctrlrange="{-lim:.12g} {lim:.12g}"/>')
    return body


def _ideal_arm(i: int, pos: Array, quat: Array, scene: SceneParams) -> str:
    """MJCF of "ideal" manipulator i: a free-floating EE body at its grasp point, wrench-driven."""
    p = f"arm{i}_"
    m, inertia = scene.ideal_ee_mass, scene.ideal_ee_inertia
    return f"""
    <body name="{p}ee" pos="{_fmt(pos)}" quat="{_fmt(quat)}">
      <freejoint name="{p}free"/>
      <inertial pos="0 0 0" mass="{m:.12g}" diaginertia="{inertia:.12g} {inertia:.12g} {inertia:.12g}"/>
      <geom class="visual" type="box" pos="0 0 -0.03" size="0.03 0.03 0.03" rgba="0.75 0.55 0.35 1"/>
      <body name="{p}ft">
        <inertial pos="0 0 0" mass="{scene.arm.sensor_mass:.12g}" diaginertia="1e-12 1e-12 1e-12"/>
        <site name="{p}grasp" size="0.008" rgba="1 0 0 1"/>
      </body>
    </body>"""


def _camera(pos: Array, target: Array) -> str:
    """A fixed camera at ``pos`` looking at ``target`` with world x (up) as the image's up."""
    f = target - pos
    f /= np.linalg.norm(f)
    right = np.cross(f, np.array([1.0, 0.0, 0.0]))
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    return f'<camera name="overview" pos="{_fmt(pos)}" xyaxes="{_fmt(right)} {_fmt(up)}" fovy="50"/>'


def build_mjcf(scene: SceneParams, object_position: Array, object_rotation: Array) -> str:
    """The scene's MJCF text, with the object at the given pose (m, world) in its default state.

    The grasp sites on the object are placed from ``scene.grasp_directions``; ideal end-effectors
    start at their grasp frames. Philips arms start at q = 0 (the env solves IK at reset).
    """
    obj = scene.object
    r_o = scene.grasp_points_object()
    bodies: list[str] = []
    sites: list[str] = []
    welds: list[str] = []
    actuators: list[str] = []
    sensors: list[str] = []
    solref, solimp = _fmt(scene.weld.solref), _fmt(scene.weld.solimp)
    for i in range(scene.n_arms):
        rot = grasp_rotation(scene.grasp_directions[i])
        sites.append(
            f'<site name="object_grasp{i}" pos="{_fmt(r_o[i])}" quat="{_fmt(matrix_to_quat(rot))}" size="0.006"/>'
        )
        if scene.arm_model == "philips":
            bodies.append(_philips_arm(i, scene.base_positions[i], scene.arm))
            for k, name in enumerate(JOINT_NAMES):
                lim = scene.arm.torque_limit[k]
                actuators.append(
                    f'<motor name="arm{i}_{name}" joint="arm{i}_{name}" ctrlrange="{-lim:.12g} {lim:.12g}"/>'
                )
        elif scene.arm_model != "ideal":
            bodies.append(_urdf_arm(scene, i, actuators))
        else:
            world_rot = object_rotation @ rot
            pos = object_position + object_rotation @ r_o[i]
            bodies.append(_ideal_arm(i, pos, matrix_to_quat(world_rot), scene))
        welds.append(
            f'<weld name="grasp{i}" site1="arm{i}_grasp" site2="object_grasp{i}" solref="{solref}" solimp="{solimp}"/>'
        )
        sensors.append(f'<force name="arm{i}_force" site="arm{i}_grasp"/>')
        sensors.append(f'<torque name="arm{i}_torque" site="arm{i}_grasp"/>')
    meshes = ""
    if scene.arm_model not in ("philips", "ideal"):
        from coop_envs.robots import mesh_assets

        meshes = mesh_assets(scene.arm_model)
    wall = scene.wall
    centre = np.asarray(object_position, dtype=float)
    if scene.arm_model in ("philips", "ideal"):
        cam = _camera(centre + np.array([0.35, 1.3, -0.75]), centre + np.array([0.05, 0.0, 0.05]))
    else:  # the URDF arms' bases stand farther out
        cam = _camera(centre + np.array([0.9, 0.4, -1.9]), centre + np.array([0.15, 0.0, 0.1]))
    return f"""<mujoco model="coop_impedance">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{scene.timestep:.12g}" gravity="{_fmt(scene.gravity)}" integrator="{scene.integrator}">
    <flag contact="disable"/>
  </option>
  <visual><global offwidth="640" offheight="480"/></visual>
  <default>
    <default class="visual"><geom contype="0" conaffinity="0" rgba="0.55 0.6 0.7 1"/></default>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256" rgb1="0.85 0.85 0.85"
             rgb2="0.7 0.7 0.7"/>
    <material name="grid" texture="grid" texrepeat="6 6"/>{meshes}
  </asset>
  <worldbody>
    <light pos="0.8 0.6 -0.4" dir="-0.6 -0.4 0.5" diffuse="0.8 0.8 0.8"/>
    <light pos="0.8 -0.6 -0.4" dir="-0.6 0.4 0.5" diffuse="0.4 0.4 0.4"/>
    {cam}
    <geom name="floor" class="visual" type="plane" pos="-0.9 0 0" zaxis="1 0 0" size="1 1 0.01" material="grid"/>
    <geom name="wall" class="visual" type="box" pos="{centre[0]:.12g} 0 {wall.position + 0.01:.12g}"
          size="0.35 0.45 0.01" rgba="0.4 0.6 0.8 {0.6 if wall.enabled else 0.0}"/>
    {"".join(bodies)}
    <body name="object" pos="{_fmt(object_position)}" quat="{_fmt(matrix_to_quat(object_rotation))}">
      <freejoint name="object"/>
      <inertial pos="0 0 0" mass="{obj.mass:.12g}" diaginertia="{_fmt([obj.inertia] * 3)}"/>
      <geom class="visual" type="sphere" size="{obj.radius:.12g}" rgba="0.85 0.25 0.2 1"/>
      {"".join(sites)}
    </body>
  </worldbody>
  <equality>{"".join(welds)}</equality>
  <actuator>{"".join(actuators)}</actuator>
  <sensor>{"".join(sensors)}</sensor>
</mujoco>
"""
