"""Arms people own, from the URDFs of ``example-robot-data``: Franka Panda (7 DOF) and UR5 (6 DOF).

One source, two models: Pinocchio parses the robot's URDF (fingers locked closed with
``pin.buildReducedModel``: their mass becomes part of the hand), and the same reduced model is
written out as the MJCF of the simulated arm (one body per joint with the joint's lumped inertia,
the URDF's collision ``.stl`` meshes and finger boxes as non-colliding geoms, ``package://`` paths
resolved). The hand carries the force/torque sensor body (negligible mass) and the weld site at the
grasp frame: the URDF's tool centre point (Panda ``panda_hand_tcp``, 0.1034 m past the flange;
UR5 ``tool0`` plus a 0.1 m massless tool). Joints are torque-driven within the URDF's published
effort limits (Panda 87 N m x4, 12 N m x3; UR5 150 N m x3, 28 N m x3). ``tests/test_robots.py``
checks M, the bias forces, J and J_dot qd of the MJCF against Pinocchio, and the URDF as MuJoCo
itself compiles it against Pinocchio.

Bases are placed by a position and a rotation vector (world frame). In the thesis world frame
(x up, gravity along -x) an upright arm's base z axis points along world +x; see
:func:`default_layout`.

``example-robot-data`` is the optional ``[robots]`` extra; without it :func:`robots_dir` raises
:class:`RobotsUnavailableError` naming the extra.
"""

from __future__ import annotations

import functools
import importlib.metadata
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from coop_envs.errors import ConfigError, CoopEnvsError
from coop_envs.geometry import matrix_to_quat, matrix_to_rotvec, rotvec_to_matrix
from coop_envs.params import EE_FRAME, URDF_ARMS

Array = NDArray[np.float64]

INSTALL_HINT = "pip install 'coop-envs[robots]'"


class RobotsUnavailableError(CoopEnvsError, ImportError):
    """``example-robot-data`` (the ``[robots]`` extra) is not installed."""


@dataclass(frozen=True)
class RobotSpec:
    """Where a robot's URDF is and how this suite uses it."""

    urdf: str  # path below example-robot-data's robots/ directory
    ee_parent_frame: str  # URDF frame of the tool centre point
    tool_length: float  # [m] massless tool beyond that frame, along its z axis (the grasp frame)
    locked_joints: tuple[str, ...]  # locked at 0 (fingers closed), mass kept
    seed: tuple[float, ...]  # [rad] IK seed of either arm (the layout is symmetric) at the initial grasp
    base: tuple[float, float, float]  # [m] world position of the right arm's base (left: y negated)


ROBOTS: dict[str, RobotSpec] = {
    "panda": RobotSpec(
        "panda_description/urdf/panda.urdf",
        "panda_hand_tcp",
        0.0,
        ("panda_finger_joint1", "panda_finger_joint2"),
        (1.1188, 1.2107, -0.6452, -2.4491, -2.4601, 1.6803, -1.6382),
        (-0.4, 0.6, 0.2),
    ),
    "ur5": RobotSpec(
        "ur_description/urdf/ur5_robot.urdf",
        "tool0",
        0.1,
        (),
        (-0.2124, 0.2715, -1.5934, -1.8197, -1.3584, -1.5708),
        (-0.85, 0.8, 0.2),
    ),
}
if tuple(ROBOTS) != URDF_ARMS:
    raise RuntimeError(f"coop_envs.robots: expected specs for {URDF_ARMS}, got {tuple(ROBOTS)}")


def robots_dir() -> Path:
    """example-robot-data's ``robots/`` directory; RobotsUnavailableError naming the extra if absent."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:
        raise RobotsUnavailableError(
            f"the Panda and UR5 arms need example-robot-data (the [robots] extra): {INSTALL_HINT}"
        ) from exc
    root = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    if not root.is_dir():
        raise RobotsUnavailableError(f"example-robot-data: expected its robots at {root}, got no directory")
    return root


def robot_spec(arm_model: str) -> RobotSpec:
    """The spec of a URDF arm, ConfigError for any other name."""
    if arm_model not in ROBOTS:
        raise ConfigError(f"arm_model: expected one of {list(URDF_ARMS)}, got {arm_model!r}")
    return ROBOTS[arm_model]


@functools.cache
def _nominal(arm_model: str) -> tuple[pin.Model, pin.GeometryModel]:
    """Reduced Pinocchio model and collision geometry of the URDF (locked joints at 0), base at the origin."""
    spec = robot_spec(arm_model)
    root = robots_dir()
    urdf = str(root / spec.urdf)
    full = pin.buildModelFromUrdf(urdf)
    geom = pin.buildGeomFromUrdf(full, urdf, pin.COLLISION, package_dirs=[str(root.parent.parent)])
    lock = [full.getJointId(name) for name in spec.locked_joints]
    model, geom = pin.buildReducedModel(full, geom, lock, pin.neutral(full))
    for j in range(2, model.njoints):
        if model.parents[j] != j - 1:
            raise ConfigError(f"{arm_model}: expected a serial chain, joint {model.names[j]} is not")
    return model, geom


def joint_count(arm_model: str) -> int:
    """Actuated joints per arm: 6 for the Philips arm, 0 for ideal end-effectors, the URDF's otherwise."""
    if arm_model == "philips":
        return 6
    if arm_model == "ideal":
        return 0
    return _nominal(arm_model)[0].nq


def joint_names(arm_model: str) -> tuple[str, ...]:
    """The URDF's joint names of a URDF arm, base to hand."""
    model = _nominal(arm_model)[0]
    return tuple(model.names[1:])


def torque_limits(arm_model: str) -> Array:
    """Published joint torque limits (N m) from the URDF's ``effort`` attributes."""
    return np.array(_nominal(arm_model)[0].effortLimit, dtype=float)


def joint_ranges(arm_model: str) -> Array:
    """Joint position limits (rad), shape (nj, 2)."""
    model = _nominal(arm_model)[0]
    return np.column_stack([model.lowerPositionLimit, model.upperPositionLimit])


def ik_seed(arm_model: str) -> Array:
    """IK seed (rad) of either arm: the default layout's left arm is the right arm turned by pi about the
    vertical through the object, so the same joint angles serve both."""
    return np.array(robot_spec(arm_model).seed, dtype=float)


def _grasp_placement(model: pin.Model, spec: RobotSpec) -> tuple[int, pin.SE3]:
    """(last joint, placement of the grasp frame in that joint's frame)."""
    frame = model.frames[model.getFrameId(spec.ee_parent_frame)]
    tool = pin.SE3(np.eye(3), np.array([0.0, 0.0, spec.tool_length]))
    return frame.parentJoint, frame.placement * tool


def base_rotation(rotvec: tuple[float, float, float]) -> Array:
    """Base rotation matrix (base to world) from a rotation vector (rad)."""
    return rotvec_to_matrix(np.asarray(rotvec, dtype=float))


def build_robot_model(
    arm_model: str,
    base_position: Array,
    base_rotvec: Array,
    gravity: Array,
    mass_factor: float = 1.0,
    sensor_mass: float = 1e-8,
) -> pin.Model:
    """Pinocchio model of one URDF arm with its base at (``base_position`` m, ``base_rotvec`` rad), world.

    Every link mass and inertia is multiplied by ``mass_factor`` (model mismatch); the F/T sensor's
    ``sensor_mass`` (kg, point mass) sits at the grasp frame, named ``"ee"``, as in the MJCF.
    """
    spec = robot_spec(arm_model)
    model = _nominal(arm_model)[0].copy()
    model.gravity = pin.Motion(np.asarray(gravity, dtype=float), np.zeros(3))
    base = pin.SE3(base_rotation(tuple(base_rotvec)), np.asarray(base_position, dtype=float))
    model.jointPlacements[1] = base * model.jointPlacements[1]
    for j in range(1, model.njoints):
        ine = model.inertias[j]
        model.inertias[j] = pin.Inertia(ine.mass * mass_factor, ine.lever.copy(), ine.inertia * mass_factor)
    joint, tip = _grasp_placement(model, spec)
    model.appendBodyToJoint(joint, pin.Inertia(sensor_mass, tip.translation, np.zeros((3, 3))), pin.SE3.Identity())
    model.addFrame(pin.Frame(EE_FRAME, joint, 0, tip, pin.FrameType.OP_FRAME))
    return model


def mujoco_urdf_text(arm_model: str) -> str:
    """The robot's URDF as MuJoCo's own URDF compiler takes it (an independent parse for cross-checks):
    ``package://`` resolved, the ``.dae`` visuals dropped (the collision ``.stl`` meshes stay), paths kept,
    fixed links not fused. The fingers stay movable there."""
    root = robots_dir()
    text = (root / robot_spec(arm_model).urdf).read_text()
    text = text.replace("package://example-robot-data/robots/", f"{root}/")
    text = re.sub(r"<visual>.*?</visual>", "", text, flags=re.S)
    return text.replace("</robot>", '<mujoco><compiler strippath="false" fusestatic="false"/></mujoco></robot>')


# --- MJCF ------------------------------------------------------------------------------------------
def _f(v: Array | tuple[float, ...] | float) -> str:
    """Numbers at full double precision (the MJCF and Pinocchio models must agree to 1e-9)."""
    return " ".join(repr(float(x)) for x in np.atleast_1d(np.asarray(v, dtype=float)))


def _pose(placement: pin.SE3) -> str:
    return f'pos="{_f(placement.translation)}" quat="{_f(matrix_to_quat(placement.rotation))}"'


_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


def _axis(joint: pin.JointModel) -> tuple[float, ...]:
    name = joint.shortname()
    if name in _AXES:
        return _AXES[name]
    if name == "JointModelRevoluteUnaligned":
        return tuple(joint.extract().axis)
    raise ConfigError(f"URDF arm joints: expected revolute joints, got {name}")


def _geoms(geom: pin.GeometryModel, joint: int, mesh_prefix: str) -> list[str]:
    out = []
    for obj in geom.geometryObjects:
        if obj.parentJoint != joint:
            continue
        shape = obj.geometry
        if obj.meshPath.endswith((".stl", ".STL")):
            mesh = f"{mesh_prefix}{Path(obj.meshPath).stem}"
            out.append(f'<geom class="visual" type="mesh" mesh="{mesh}" {_pose(obj.placement)}/>')
        elif hasattr(shape, "halfSide"):
            out.append(f'<geom class="visual" type="box" size="{_f(shape.halfSide)}" {_pose(obj.placement)}/>')
    return out


def mesh_assets(arm_model: str) -> str:
    """The ``<mesh>`` assets (collision .stl files, absolute paths) of one robot, for ``<asset>``."""
    geom = _nominal(arm_model)[1]
    seen: dict[str, str] = {}
    for obj in geom.geometryObjects:
        if obj.meshPath.endswith((".stl", ".STL")):
            seen.setdefault(f"{arm_model}_{Path(obj.meshPath).stem}", obj.meshPath)
    return "".join(f'<mesh name="{name}" file="{path}"/>' for name, path in seen.items())


def arm_mjcf(
    arm_model: str,
    prefix: str,
    base_position: tuple[float, float, float],
    base_rotvec: tuple[float, float, float],
    mass_factor: float,
    joint_damping: float,
    joint_frictionloss: float,
    sensor_mass: float,
) -> str:
    """MJCF body tree of one URDF arm: joints ``{prefix}{urdf joint name}``, sensor body ``{prefix}ft``
    with site ``{prefix}grasp``; plant-only viscous ``joint_damping`` [N m s/rad] and Coulomb
    ``joint_frictionloss`` [N m] on every joint."""
    spec = robot_spec(arm_model)
    model, geom = _nominal(arm_model)
    mesh_prefix = f"{arm_model}_"
    base = pin.SE3(base_rotation(base_rotvec), np.asarray(base_position, dtype=float))
    ee_joint, tip = _grasp_placement(model, spec)
    opened = [f'<body name="{prefix}base" {_pose(base)}>', *_geoms(geom, 0, mesh_prefix)]
    # A visual pedestal from the base down to the floor plane x = -0.9 m (world), along the base's -z.
    drop = base_position[0] + 0.9
    if drop > 0 and abs(base.rotation[0, 2] - 1.0) < 1e-9:
        opened.append(
            f'<geom class="visual" type="cylinder" fromto="0 0 0 0 0 {-drop!r}" size="0.08" rgba="0.3 0.3 0.35 1"/>'
        )
    for j in range(1, model.njoints):
        ine = model.inertias[j]
        c = ine.inertia * mass_factor
        lo, hi = model.lowerPositionLimit[j - 1], model.upperPositionLimit[j - 1]
        full = _f((c[0, 0], c[1, 1], c[2, 2], c[0, 1], c[0, 2], c[1, 2]))
        opened += [
            f'<body name="{prefix}link{j}" {_pose(model.jointPlacements[j])}>',
            f'<joint name="{prefix}{model.names[j]}" axis="{_f(_axis(model.joints[j]))}" range="{_f((lo, hi))}"'
            f' damping="{joint_damping!r}" frictionloss="{joint_frictionloss!r}"/>',
            f'<inertial pos="{_f(ine.lever)}" mass="{ine.mass * mass_factor!r}" fullinertia="{full}"/>',
            *_geoms(geom, j, mesh_prefix),
        ]
        if j == ee_joint:
            if spec.tool_length > 0:
                start = tip.translation - tip.rotation[:, 2] * spec.tool_length
                opened.append(
                    f'<geom class="visual" type="capsule" fromto="{_f(start)} {_f(tip.translation)}" size="0.02"'
                    ' rgba="0.75 0.55 0.35 1"/>'
                )
            opened += [
                f'<body name="{prefix}ft" {_pose(tip)}>',
                f'<inertial pos="0 0 0" mass="{sensor_mass!r}" diaginertia="1e-12 1e-12 1e-12"/>',
                f'<site name="{prefix}grasp" size="0.008" rgba="1 0 0 1"/>',
                "</body>",
            ]
    closing = "</body>" * model.njoints
    return "\n".join(opened) + closing


# --- layout ------------------------------------------------------------------------------------------
def layout_overrides(arm_model: str, n_arms: int) -> dict[str, object]:
    """Scene overrides switching a scene to ``arm_model``: for URDF arms also their default bases."""
    if arm_model not in ROBOTS:
        return {"arm_model": arm_model}
    positions, rotations = default_layout(arm_model, n_arms)
    return {"arm_model": arm_model, "base_positions": positions, "base_rotations": rotations}


def default_layout(
    arm_model: str, n_arms: int
) -> tuple[tuple[tuple[float, float, float], ...], tuple[tuple[float, float, float], ...]]:
    """Base positions (m) and rotation vectors (rad) of two URDF arms facing each other across the object.

    Thesis frame (x up): the bases stand upright (base z along world +x) at the spec's ``base`` and at
    its image under a half turn about the vertical line through the initial object centre
    (-0.4, 0, 0.2) m, each base's x axis pointing at the other base. The spec's base and seed were
    chosen on a grid (height 0-0.45 m below the object, 0.5-0.8 m from it) by the smallest Yoshikawa
    manipulability over the initial grasp and the scenarios' extreme poses, joints inside their
    limits (docs/robots.md). Only two arms have a default layout.
    """
    if n_arms != 2:
        raise ConfigError(f"base_positions: URDF arms have a default layout for 2 arms, got n_arms = {n_arms}")
    x, y, z = robot_spec(arm_model).base
    # Right arm (y > 0): base x -> world -y, base y -> world -z, base z -> world +x; left: turned by pi about x.
    right = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    left = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    rotvecs = tuple(tuple(round(float(v), 15) for v in matrix_to_rotvec(r)) for r in (right, left))
    return ((x, y, z), (x, -y, 0.4 - z)), rotvecs
