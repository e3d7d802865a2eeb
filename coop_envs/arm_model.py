"""The controller's model of one arm, in Pinocchio (spec system.md, controllers.md §1).

The Philips arm is built programmatically from :class:`~coop_envs.params.ArmParams` and a base
position, with the same structure as the MuJoCo arm that :mod:`coop_envs.scene` generates; a URDF
arm (``arm_model`` "panda" or "ur5") is parsed from the same URDF as its MJCF
(:func:`coop_envs.robots.build_robot_model`, base position and rotation, ``ArmParams.mass_factor``).
Passing parameters that differ from the plant's gives a mismatched model. With nj joints
(6 for the Philips arm and the UR5, 7 for the Panda), quantities after :meth:`ArmModel.update`:

- ``M``: joint-space inertia (nj x nj, kg m^2), ``nle``: C(q, qd) qd + g(q) (N m), ``gravity()``: g(q);
- ``p``, ``R``: end-effector (grasp) frame position (m) and rotation, world;
- ``J``: geometric Jacobian (6 x nj), rows [linear; angular], world-aligned at the EE frame;
- ``Jdot_qdot``: J_dot qd = [classical linear acceleration; angular acceleration] at qdd = 0.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from coop_envs.params import EE_FRAME, ArmParams, LinkParams, SceneParams

Array = NDArray[np.float64]


def _inertia(link: LinkParams) -> pin.Inertia:
    return pin.Inertia(link.mass, np.asarray(link.com, dtype=float), np.diag(link.inertia))


def build_arm_model(params: ArmParams, base_position: Array, gravity: Array) -> pin.Model:
    """Pinocchio model of one arm with its base at ``base_position`` (m, world, unrotated).

    ``gravity`` (m/s^2, world) sets the model's gravity; the thesis frame has it along -x.
    """
    model = pin.Model()
    model.name = "philips_arm"
    model.gravity = pin.Motion(np.asarray(gravity, dtype=float), np.zeros(3))
    ident = np.eye(3)
    axes = (pin.JointModelRZ, pin.JointModelRY, pin.JointModelRY, pin.JointModelRZ, pin.JointModelRY,
            pin.JointModelRX)
    offsets = (
        np.asarray(base_position, dtype=float),
        np.zeros(3),
        np.array([-params.upper_arm_length, 0.0, 0.0]),
        np.zeros(3),
        np.array([0.0, 0.0, params.forearm_length]),
        np.zeros(3),
    )
    parent = 0
    for k, (joint, offset) in enumerate(zip(axes, offsets, strict=True)):
        parent = model.addJoint(parent, joint(), pin.SE3(ident, offset), f"j{k + 1}")
        if k == 1:
            model.appendBodyToJoint(parent, _inertia(params.upper_arm), pin.SE3.Identity())
        elif k == 3:
            model.appendBodyToJoint(parent, _inertia(params.forearm), pin.SE3.Identity())
    tip = pin.SE3(ident, np.array([0.0, 0.0, params.hand_length]))
    model.appendBodyToJoint(parent, _inertia(params.hand), pin.SE3.Identity())
    model.appendBodyToJoint(
        parent, pin.Inertia(params.sensor_mass, tip.translation, np.zeros((3, 3))), pin.SE3.Identity()
    )
    model.addFrame(pin.Frame(EE_FRAME, parent, 0, tip, pin.FrameType.OP_FRAME))
    return model


class ArmModel:
    """Rigid-body quantities of one arm at a given state, from Pinocchio (see module docstring).

    ``arm_model``: "philips" (from ``params``) or a URDF arm of :mod:`coop_envs.robots`, whose base is
    also rotated by ``base_rotvec`` (rad, base to world).
    """

    def __init__(
        self,
        params: ArmParams,
        base_position: Array,
        gravity: Array,
        arm_model: str = "philips",
        base_rotvec: Array | tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        self.params = params
        self.arm_model = arm_model
        if arm_model == "philips":
            self.model = build_arm_model(params, base_position, gravity)
        else:
            from coop_envs.robots import build_robot_model

            self.model = build_robot_model(
                arm_model, base_position, np.asarray(base_rotvec, dtype=float), gravity, params.mass_factor,
                params.sensor_mass,
            )
        self.data = self.model.createData()
        self.frame_id = self.model.getFrameId(EE_FRAME)
        nj = self.nj = self.model.nv
        self.M = np.zeros((nj, nj))
        self.nle = np.zeros(nj)
        self.J = np.zeros((6, nj))
        self.Jdot_qdot = np.zeros(6)
        self.p = np.zeros(3)
        self.R = np.eye(3)
        self._zero = np.zeros(nj)
        self._lower = np.tril_indices(nj, -1)

    def update(self, q: Array, v: Array) -> None:
        """Compute M, nle, EE pose, J and J_dot qd at joint positions q (rad), velocities v (rad/s)."""
        model, data = self.model, self.data
        pin.computeAllTerms(model, data, q, v)  # FK with qdd = 0, M (upper triangle), nle, joint Jacobians
        m = data.M
        self.M[:] = m
        self.M[self._lower] = m.T[self._lower]
        self.nle[:] = data.nle
        self._frame_quantities()

    def update_kinematics(self, q: Array, v: Array) -> None:
        """Only the EE pose, J and J_dot qd (what the controller's 1 kHz loop needs)."""
        pin.forwardKinematics(self.model, self.data, q, v, self._zero)
        pin.computeJointJacobians(self.model, self.data, q)
        self._frame_quantities()

    def _frame_quantities(self) -> None:
        model, data, fid = self.model, self.data, self.frame_id
        pin.updateFramePlacement(model, data, fid)
        self.J[:] = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        self.Jdot_qdot[:3] = acc.linear
        self.Jdot_qdot[3:] = acc.angular
        pose = data.oMf[fid]
        self.p[:] = pose.translation
        self.R[:] = pose.rotation

    def inverse_dynamics(self, q: Array, v: Array, a: Array) -> Array:
        """M(q) a + C(q, v) v + g(q) (N m), by RNEA; a: joint accelerations (rad/s^2)."""
        return pin.rnea(self.model, self.data, q, v, a)

    def forward(self, q: Array) -> tuple[Array, Array]:
        """EE position (m) and rotation (world) at q, without touching the dynamic quantities."""
        pin.framesForwardKinematics(self.model, self.data, q)
        pose = self.data.oMf[self.frame_id]
        return pose.translation.copy(), pose.rotation.copy()

    def jacobian(self, q: Array) -> Array:
        """Geometric EE Jacobian (6 x nj, [linear; angular], world-aligned) at q."""
        return pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, pin.LOCAL_WORLD_ALIGNED)

    def gravity(self, q: Array) -> Array:
        """Gravity torques g(q) (N m)."""
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def coriolis(self, q: Array, v: Array) -> Array:
        """C(q, qd) qd (N m)."""
        return pin.nonLinearEffects(self.model, self.data, q, v) - self.gravity(q)

    def ee_inertia(self, q: Array) -> Array:
        """Task-space inertia at the EE, (J M^-1 J^T)^-1 (T4.14), at q."""
        m = pin.crba(self.model, self.data, q)
        m = np.triu(m) + np.triu(m, 1).T
        j = self.jacobian(q)
        return np.linalg.inv(j @ np.linalg.solve(m, j.T))


def scene_arm_models(scene: SceneParams) -> list[ArmModel]:
    """The plant's own (true) model of every arm of a scene with Philips or URDF arms."""
    g = np.asarray(scene.gravity, dtype=float)
    return [
        ArmModel(scene.arm, np.asarray(b, dtype=float), g, scene.arm_model, scene.base_rotvec(i))
        for i, b in enumerate(scene.base_positions)
    ]
