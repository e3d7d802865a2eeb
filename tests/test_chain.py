"""The compiled serial-chain arm model against Pinocchio (FK, Jacobian, J_dot qd, RNEA, M)."""

from __future__ import annotations

import importlib.metadata

import numpy as np
import pinocchio as pin
import pytest

from coop_envs.arm_model import EE_FRAME, ArmModel
from coop_envs.chain import ChainModel, chain_from_pinocchio
from coop_envs.errors import ConfigError
from coop_envs.params import ArmParams

TOL = 1e-12


def _panda() -> pin.Model:
    """Panda arm from example-robot-data's URDF, fingers locked, with armature (7 revolute joints)."""
    dist = importlib.metadata.distribution("example-robot-data")  # the [robots] extra, part of the test install
    urdf = dist.locate_file("cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf")
    full = pin.buildModelFromUrdf(str(urdf))
    fingers = [full.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")]
    model = pin.buildReducedModel(full, fingers, pin.neutral(full))
    model.armature[:] = np.linspace(0.05, 0.3, model.nv)
    return model


def _philips(mass_factor: float, base_y: float) -> pin.Model:
    return ArmModel(ArmParams().scaled(mass_factor), np.array([0.0, base_y, 0.0]), np.array([-9.81, 0.0, 0.0])).model


def _max_errors(model: pin.Model, frame: str, seed: int) -> np.ndarray:
    """Largest |compiled - Pinocchio| of p, R, J, J_dot qd, RNEA, M over 25 random states."""
    cm = ChainModel(model, frame)
    data, fid = model.createData(), model.getFrameId(frame)
    rng = np.random.default_rng(seed)
    worst = np.zeros(6)
    for _ in range(25):
        q, qd, qdd = rng.uniform(-3, 3, model.nq), 2 * rng.normal(size=model.nv), 5 * rng.normal(size=model.nv)
        cm.update(q, qd)
        pin.forwardKinematics(model, data, q, qd, np.zeros(model.nv))
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        jac = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        m = pin.crba(model, data, q)
        m = np.triu(m) + np.triu(m, 1).T
        errs = [
            cm.p - data.oMf[fid].translation,
            cm.R - data.oMf[fid].rotation,
            cm.J - jac,
            cm.Jdot_qdot - np.r_[acc.linear, acc.angular],
            cm.rnea(qd, qdd) - pin.rnea(model, data, q, qd, qdd),
            cm.mass_matrix() - m,
        ]
        worst = np.maximum(worst, [np.abs(e).max() for e in errs])
    return worst


@pytest.mark.parametrize(("mass_factor", "base_y"), [(1.0, 0.21), (1.0, -0.21), (1.4, 0.21), (0.7, -0.21)])
def test_philips_chain_matches_pinocchio(mass_factor: float, base_y: float) -> None:
    """Philips arm, nominal and mismatched masses: p, R, J, J_dot qd, RNEA and M equal Pinocchio's to 1e-12."""
    assert np.all(_max_errors(_philips(mass_factor, base_y), EE_FRAME, 0) < TOL)


def test_panda_chain_matches_pinocchio() -> None:
    """7-DOF Panda (URDF placements with rotations, armature), nominal and with links 1.3x heavy: equal to 1e-12."""
    model = _panda()
    assert np.all(_max_errors(model, "panda_hand_tcp", 1) < TOL)
    for k in range(1, model.njoints):
        model.inertias[k] = pin.Inertia(1.3 * model.inertias[k].mass, model.inertias[k].lever,
                                        1.3 * model.inertias[k].inertia)
    assert np.all(_max_errors(model, "panda_hand_tcp", 2) < TOL)


def test_chain_rejects_non_revolute_joints() -> None:
    """A prismatic joint or a frame not at the chain's end is rejected, naming the problem."""
    model = pin.Model()
    model.addJoint(0, pin.JointModelPZ(), pin.SE3.Identity(), "slide")
    model.addFrame(pin.Frame("tip", 1, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    with pytest.raises(ConfigError, match="revolute"):
        chain_from_pinocchio(model, "tip")
    with pytest.raises(ConfigError, match="frame named"):
        chain_from_pinocchio(_philips(1.0, 0.21), "no_such_frame")
