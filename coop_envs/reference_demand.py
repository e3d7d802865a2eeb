"""What a scenario's commanded motion demands of the arms (Philips or URDF): joint torques, manipulability.

An open-loop estimate, with no controller and no simulation, on a time grid (default 10 ms):

1. reference IK: at every t, :func:`~coop_envs.kinematics.solve_ik` puts each EE frame on its grasp
   frame for the commanded object pose, warm-started from the previous solution (the first from the
   elbow-down seed), so the branch is the one the environment resets to;
2. joint velocities and accelerations by central finite differences of that IK solution;
3. the object's required wrench about its centre, from the commanded motion, the commanded contact
   force and the disturbance: w_o = [m_o (a - g) + f_c - f_dist; I_o dw - mu_dist] (sphere: no
   gyroscopic term), shared between the arms by the grasp matrix as h = G^+ w_o + h_Id (for two
   arms at +-y each arm carries half of the force), h_Id the desired internal wrench;
4. per arm, inverse dynamics of the reference motion: tau_i = M_i qdd_i + C_i qd_i + g_i + J_i^T h_i.

Approximations: the object follows its command exactly (no tracking error, no initial offset), the
wall force equals its command (no impact), the arms' models are the plant's (no mismatch), and
finite differences smear steps in the commanded velocity over one grid interval.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from coop_envs.arm_model import scene_arm_models
from coop_envs.errors import ConfigError
from coop_envs.geometry import grasp_matrix, grasp_pinv
from coop_envs.kinematics import grasp_frames, manipulability, seed_for, solve_ik
from coop_envs.params import SceneParams
from coop_envs.scenarios import References, ScenarioConfig, ScenarioReference

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ReferenceDemand:
    """Time series of the reference motion's demand on the arms, on the grid ``t`` (s)."""

    t: Array
    """Grid times (s), (T,)."""
    q: Array
    """Reference IK joint angles (rad), (T, n_arms, nj)."""
    torque: Array
    """Inverse-dynamics joint torques (N m), (T, n_arms, nj)."""
    manipulability: Array
    """Yoshikawa manipulability of each arm's geometric Jacobian, (T, n_arms)."""

    @property
    def peak_torque(self) -> float:
        """Largest absolute joint torque over time, arms and joints (N m)."""
        return float(np.abs(self.torque).max())

    def peak_torque_ratio(self, limits: Array) -> float:
        """Largest |tau_j| / limit_j over time, arms and joints; ``limits`` (N m) per joint, (nj,) or (n_arms nj,)."""
        lim = np.asarray(limits, dtype=float).reshape(-1, self.torque.shape[2])[0]
        return float((np.abs(self.torque) / lim).max())

    @property
    def min_manipulability(self) -> float:
        """Smallest manipulability over time and arms."""
        return float(self.manipulability.min())


def reference_demand(scene: SceneParams, scenario: ScenarioConfig, dt: float = 0.01) -> ReferenceDemand:
    """Torques and manipulability along ``scenario``'s commanded motion (see the module docstring).

    ``scene`` must have Philips or URDF arms (else ConfigError); raises CoopEnvsError if the IK fails on the way.
    """
    if scene.arm_model == "ideal":
        raise ConfigError(f"scene.arm_model: expected an arm with joints, got {scene.arm_model!r}")
    gravity = np.asarray(scene.gravity, dtype=float)
    arms = scene_arm_models(scene)
    n = scene.n_arms
    ref = ScenarioReference(scenario, scene.grasp_points_object(), scene.wall.stiffness)
    refs = References.allocate(n)
    t = np.arange(0.0, scenario.duration + 0.5 * dt, dt)
    q = np.zeros((t.size, n, arms[0].nj))
    wrenches = np.zeros((t.size, n, 6))
    seeds = [seed_for(b, scene.arm_model) for b in scene.base_positions]
    obj = scene.object
    for k, tk in enumerate(t):
        ref.evaluate(float(tk), refs)
        frames = grasp_frames(scene, refs.p, refs.R)
        for i, (p, r) in enumerate(frames):
            q[k, i] = seeds[i] = solve_ik(arms[i], p, r, seeds[i])
        w_o = np.concatenate(
            [
                obj.mass * (refs.a - gravity) + refs.f_contact - refs.disturbance[:3],
                obj.inertia * refs.dw - refs.disturbance[3:],
            ]
        )
        r_world = np.array([p for p, _ in frames]) - refs.p
        wrenches[k] = (grasp_pinv(grasp_matrix(r_world)) @ w_o + refs.h_int).reshape(n, 6)
    qd = np.gradient(q, dt, axis=0)
    qdd = np.gradient(qd, dt, axis=0)
    torque = np.zeros_like(q)
    manip = np.zeros((t.size, n))
    for k in range(t.size):
        for i, arm in enumerate(arms):
            arm.update(q[k, i], qd[k, i])
            torque[k, i] = arm.M @ qdd[k, i] + arm.nle + arm.J.T @ wrenches[k, i]
            manip[k, i] = manipulability(arm.J)
    return ReferenceDemand(t, q, torque, manip)
