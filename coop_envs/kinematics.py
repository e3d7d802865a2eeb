"""Inverse kinematics to the grasp configuration and the grasp frames of the sphere.

The grasp frame of arm i in the object frame has origin r_i^o (on the sphere's surface) and
rotation :func:`coop_envs.scene.grasp_rotation`. IK is Newton's method with a damped least-squares
step on the 6-D pose error, started from the elbow-down seed of the arm's side (deterministic).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from coop_envs.arm_model import ArmModel
from coop_envs.errors import CoopEnvsError
from coop_envs.geometry import grasp_matrix, grasp_pinv, matrix_to_quat, orientation_error
from coop_envs.params import SceneParams
from coop_envs.scene import grasp_rotation

if TYPE_CHECKING:
    from coop_envs.physics import CoopPhysics

Array = NDArray[np.float64]

# Elbow-down seed of the right arm (base at +y) for a grasp on the sphere's +y side [rad]; the
# left arm's seed is its mirror image through the x-z plane (joints about z and x change sign).
RIGHT_ARM_SEED = np.array([-0.22, -0.2, -0.15, 0.24, 0.35, 1.65])
_MIRROR = np.array([-1.0, 1.0, 1.0, -1.0, 1.0, -1.0])


def grasp_frames(scene: SceneParams, p_o: Array, r_o: Array) -> list[tuple[Array, Array]]:
    """World poses (position m, rotation) of every grasp frame for object pose (p_o, R_o = r_o)."""
    r_obj = scene.grasp_points_object()
    return [
        (p_o + r_o @ r_obj[i], r_o @ grasp_rotation(scene.grasp_directions[i])) for i in range(scene.n_arms)
    ]


def solve_ik(
    arm: ArmModel, p_target: Array, r_target: Array, seed: Array, tol: float = 1e-12, max_iter: int = 200
) -> Array:
    """Joint angles (rad) putting the EE frame at (p_target, r_target), started from ``seed``.

    Redundant arms (nj > 6) take the minimum-norm damped step plus a pull towards ``seed`` in the
    Jacobian's null space (gain 0.5 per iteration, while the error exceeds 1e-6), so the redundancy
    is resolved near the seed.
    Raises CoopEnvsError if the pose error does not fall below ``tol`` (m, rad) in ``max_iter``.
    """
    q = np.array(seed, dtype=float)
    nj = q.size
    err = np.inf
    for _ in range(max_iter):
        p, r = arm.forward(q)
        e = np.concatenate([p_target - p, orientation_error(r, r_target)])
        err = float(np.max(np.abs(e)))
        if err < tol:
            return q
        jac = arm.jacobian(q)
        if nj == 6:
            q = q + np.linalg.solve(jac.T @ jac + 1e-10 * np.eye(6), jac.T @ e)
        else:
            pinv = jac.T @ np.linalg.inv(jac @ jac.T + 1e-10 * np.eye(6))
            q += pinv @ e
            if err > 1e-6:
                q = q + 0.5 * (np.eye(nj) - pinv @ jac) @ (seed - q)
    raise CoopEnvsError(f"IK did not converge to the grasp pose: residual {err:.3g} (expected < {tol:g})")


def seed_for(base_position: tuple[float, float, float], arm_model: str = "philips") -> Array:
    """The IK seed of an arm whose base is at ``base_position`` (m, world): elbow-down for the Philips
    arm, :func:`coop_envs.robots.ik_seed` for a URDF arm."""
    if arm_model != "philips":
        from coop_envs.robots import ik_seed

        return ik_seed(arm_model)
    return RIGHT_ARM_SEED * (_MIRROR if base_position[1] < 0 else 1.0)


def manipulability(jac: Array) -> float:
    """Yoshikawa's manipulability sqrt(det(J J^T)) of a 6 x nj geometric Jacobian."""
    return float(np.sqrt(max(np.linalg.det(jac @ jac.T), 0.0)))


def place_at_grasps(ph: CoopPhysics, scene: SceneParams, ik_arms: list[ArmModel], p_o: Array, r_o: Array,
                    rest: bool, fast: bool = True) -> None:
    """Put the arms on their grasps of the object pose (p_o, r_o) (IK, elbow-down seeds; ideal EEs directly),
    velocities zero, and hold the object in static equilibrium (CoopImpedanceEnv.reset): with ``rest`` the
    welds then settle into their rest deformation (:meth:`CoopPhysics.settle`, its fast path or with
    ``fast=False`` its reference; the same bits), else they start unstrained."""
    frames = grasp_frames(scene, p_o, r_o)
    if scene.arm_model != "ideal":
        q = np.array(
            [
                solve_ik(arm, p, r, seed_for(scene.base_positions[i], scene.arm_model))
                for i, (arm, (p, r)) in enumerate(zip(ik_arms, frames, strict=True))
            ]
        )
        ph.set_state(q, p_o, matrix_to_quat(r_o))
    else:
        ph.set_state(None, p_o, matrix_to_quat(r_o))
        ph.set_ideal_ee_poses(np.array([f[0] for f in frames]), np.array([matrix_to_quat(f[1]) for f in frames]))
    # Static equilibrium: the object's weight shared through G^+ (no internal wrench), so the
    # first observation is the state the episode starts from, not one of unactuated arms.
    weight = np.zeros(6)
    weight[:3] = scene.object.mass * np.asarray(scene.gravity)
    hold = -(grasp_pinv(grasp_matrix(ph.grasp_points() - p_o)) @ weight).reshape(scene.n_arms, 6)
    if rest:
        ph.settle(hold, fast=fast)  # the welds' rest deformation: no acceleration at t = 0
    else:
        ph.hold_static(hold)
