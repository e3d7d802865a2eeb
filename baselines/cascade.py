"""The thesis's cascade controller (spec controllers.md §1-3) and its policy wrapper.

Loops, outermost first, each switchable off (then it passes its input through):

1. object impedance (T5.1/T5.14): commanded object trajectory x_oc -> desired x_od;
2. internal-force impedance per arm (T3.33-T3.39, tuned by T4.14-T4.17): desired EE trajectory
   x_id (from x_od through the rigid grasp) -> reference x_ir, so that the internal wrench
   (T3.43, from the measured wrenches) tracks its desired value;
3. task-space inverse dynamics per arm (T3.18, T3.19): x_ir -> joint torques.

The controller sees only the observation (see coop_envs.env.observation_layout) and its own
Pinocchio model of the arms (CascadeConfig.arm, possibly different from the plant). The grasp
(r_i^o, R_i^o) is read once per episode from the first observation: FK of its model and the
motion-capture object pose. The object's dynamics are not used. Units: SI, world axes.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from coop_envs.baselines.config import CascadeConfig
from coop_envs.baselines.kernel import FORM_CORRECTED, FORM_MEASURED, FORM_MODEL, cascade_step, desired_ee
from coop_envs.baselines.nullspace import nullspace_qdd, nullspace_work
from coop_envs.baselines.policy import ControllerPolicy
from numpy.typing import NDArray

from coop_envs.arm_model import ArmModel
from coop_envs.env import ObservationLayout, observation_layout
from coop_envs.errors import ConfigError
from coop_envs.geometry import quat_to_matrix

Array = NDArray[np.float64]


def impedance_tuning(d: Array, s0: Array, b0: Array, scale: float) -> tuple[Array, Array, Array]:
    """T4.14-T4.17: D = Q Q^T (Cholesky), S = Q S_0 Q^T, B = 2 Q B_0 S_0^(1/2) Q^T, all x ``scale``."""
    q = np.linalg.cholesky(d)
    s = q @ np.diag(s0) @ q.T
    b = 2.0 * q @ np.diag(b0 * np.sqrt(s0)) @ q.T
    return scale * d, scale * s, scale * b


class Trajectory:
    """Trajectory points of k frames, stacked: position (k,3) m, rotation (k,3,3), velocity (k,3) m/s,
    angular velocity (k,3) rad/s, accelerations (k,3) m/s^2 and rad/s^2; world axes."""

    __slots__ = ("R", "a", "dw", "p", "v", "w")

    def __init__(self, k: int) -> None:
        self.p, self.v, self.a = np.zeros((k, 3)), np.zeros((k, 3)), np.zeros((k, 3))
        self.R = np.tile(np.eye(3), (k, 1, 1))
        self.w, self.dw = np.zeros((k, 3)), np.zeros((k, 3))

    def fields(self) -> tuple[Array, Array, Array, Array, Array, Array]:
        """(p, R, v, w, a, dw), the order the kernel takes."""
        return self.p, self.R, self.v, self.w, self.a, self.dw

    def first(self) -> tuple[Array, Array, Array, Array, Array, Array]:
        """(p, R, v, w, a, dw) of frame 0, as views."""
        return self.p[0], self.R[0], self.v[0], self.w[0], self.a[0], self.dw[0]


class CascadeController:
    """Stateful cascade controller for one env instance; ``compute(obs)`` returns joint torques (N m).

    Python does the Pinocchio calls (EE kinematics before, RNEA after); everything in between is
    one compiled call, :func:`coop_envs.baselines.kernel.cascade_step`. Args:
        config: the controller config (gains, loops, its own models of arms and wall).
        n_arms: number of arms (the config's base_positions must cover them).
    """

    def __init__(self, config: CascadeConfig, n_arms: int) -> None:
        if len(config.base_positions) < n_arms:
            raise ConfigError(
                f"base_positions: expected at least {n_arms} arm bases, got {len(config.base_positions)}"
            )
        self.config = config
        self.n = n_arms
        self.layout: ObservationLayout = observation_layout(n_arms, config.arm_model)
        g = np.asarray(config.gravity)
        self.arms = [
            ArmModel(config.arm, np.asarray(b), g, config.arm_model, config.base_rotvec(i))
            for i, b in enumerate(config.base_positions[:n_arms])
        ]
        self.nj = nj = self.arms[0].nj
        env = config.environment
        fc = config.internal.filter_hz
        self.dt = config.timestep
        # Per-episode state.
        self.obj_c = Trajectory(1)  # x_oc, from the observation
        self.obj_d = Trajectory(1)  # x_od
        self.ee_d = Trajectory(n_arms)  # x_id
        self.ee_r = Trajectory(n_arms)  # x_ir
        self.grasp_r = np.zeros((n_arms, 3))  # r_i^o, object frame [m]
        self.grasp_rot = np.zeros((n_arms, 3, 3))  # R_i^o
        self.d_inv = np.zeros((n_arms, 6, 6))  # D_i^-1 [1/kg]
        self.b_imp = np.zeros((n_arms, 6, 6))  # B_i [N s/m]
        self.s_imp = np.zeros((n_arms, 6, 6))  # S_i [N/m]
        self.imp_rot = np.tile(np.eye(3), (n_arms, 1, 1))  # EE rotations whose axes D_i, B_i, S_i are in
        self.correction = np.zeros(1)  # c [N] of object.form "corrected"
        self.internal_wrench = np.zeros((n_arms, 6))  # filtered h_I from the measured wrenches
        self.singular_steps = 0
        self._initialised = False
        sel = np.asarray(env.contact_directions)
        self._gains = (
            self.grasp_r,
            self.grasp_rot,
            self.d_inv,
            self.b_imp,
            self.s_imp,
            self.imp_rot,
            np.asarray(config.motion.kp, dtype=float),
            np.asarray(config.motion.kv, dtype=float),
            sel,
            config.s_o(),
            config.b_o(),
            1.0 / np.asarray(config.object.inertia),
            env.wall_position,
            env.object_radius,
            env.stiffness,
            env.damping,
            self.dt,
            1.0 if fc == 0 else 1.0 - math.exp(-2.0 * math.pi * fc * self.dt),
            config.singular_det,
            config.damping_lambda**2,
            config.object.correction_gain,
            config.object.correction_bound,
        )
        self._form = {"model": FORM_MODEL, "measured": FORM_MEASURED, "corrected": FORM_CORRECTED}[config.object.form]
        # Work arrays: EE pose, Jacobian and J_dot qd of every arm (controller's model), outputs.
        self._p = np.zeros((n_arms, 3))
        self._rot = np.zeros((n_arms, 3, 3))
        self._jac = np.zeros((n_arms, 6, 6))
        self._jdq = np.zeros((n_arms, 6))
        self._qdd = np.zeros((n_arms, 6))
        self._jth = np.zeros((n_arms, 6))
        self._tau = np.zeros(nj * n_arms)
        # Redundant arms (nj > 6): the kernel works in task space (identity "Jacobian", EE twists for
        # qd), returning rhs = u - J_dot qd in _qdd; nullspace_qdd resolves it with the posture PD
        # (docs/nullspace.md). The posture q_p is the first observation's q.
        self._redundant = nj > 6
        self._jfull = np.zeros((n_arms, 6, nj))
        self._twist = np.zeros((n_arms, 6))
        self._qdd_joint = np.zeros(nj)
        self._q_posture = np.zeros((n_arms, nj))
        ns = config.nullspace
        self._ns_gains = (np.full(nj, ns.kp), np.full(nj, ns.kd))
        self._ns_work = nullspace_work(nj)

    def reset(self) -> None:
        """Forget the episode: the next ``compute`` re-reads the grasp and re-initialises the loops."""
        self._initialised = False
        self.singular_steps = 0

    def _initialise(self, q: Array, p_o: Array, r_o: Array) -> None:
        """Grasp from FK and motion capture; x_od = x_oc(0), x_ir = x_id(0); tuning at q_i0 (T4.14-4.17)."""
        self.grasp_r[:] = (self._p - p_o) @ r_o
        self.grasp_rot[:] = r_o.T @ self._rot
        for dst, src in zip(self.obj_d.fields(), self.obj_c.fields(), strict=True):
            dst[:] = src
        desired_ee(self.obj_d.first(), self.grasp_r, self.grasp_rot, self.ee_d.fields())
        for dst, src in zip(self.ee_r.fields(), self.ee_d.fields(), strict=True):
            dst[:] = src
        self._tune(q)

    def _tune(self, q: Array) -> None:
        """D_i, B_i, S_i from Lambda_i(q) of the controller's model (T4.14-4.17), in the axes of the
        current EE rotations (self._rot)."""
        ic = self.config.internal
        for i, arm in enumerate(self.arms):
            d, s, b = impedance_tuning(arm.ee_inertia(q[i]), np.asarray(ic.s0), np.asarray(ic.b0), ic.scale)
            self.d_inv[i], self.b_imp[i], self.s_imp[i] = np.linalg.inv(d), b, s
        self.imp_rot[:] = self._rot

    def compute(self, obs: NDArray[Any]) -> Array:
        """Joint torques (N m, shape (6n,), not clipped) for one observation (float array)."""
        lay = self.layout.slices
        o = np.asarray(obs, dtype=float)
        n, nj = self.n, self.nj
        q = o[lay["q"]].reshape(n, nj)
        qd = o[lay["qd"]].reshape(n, nj)
        h = o[lay["wrench"]].reshape(n, 6)
        p_o = o[lay["object_pos"]]
        c = self.obj_c
        c.p[0], c.R[0], c.v[0] = o[lay["ref_pos"]], o[lay["ref_rot"]].reshape(3, 3), o[lay["ref_vel"]]
        c.w[0], c.a[0], c.dw[0] = o[lay["ref_angvel"]], o[lay["ref_acc"]], o[lay["ref_angacc"]]
        for i, arm in enumerate(self.arms):
            if self._redundant:
                arm.update(q[i], qd[i])  # M too, for the null-space resolution
                self._jfull[i], self._jac[i], self._twist[i] = arm.J, np.eye(6), arm.J @ qd[i]
                self._p[i], self._rot[i], self._jdq[i] = arm.p, arm.R, arm.Jdot_qdot
            else:
                arm.update_kinematics(q[i], qd[i])
                self._p[i], self._rot[i], self._jac[i], self._jdq[i] = arm.p, arm.R, arm.J, arm.Jdot_qdot
        first = not self._initialised
        if first:
            quat = o[lay["object_quat"]]
            self._initialise(q, p_o, quat_to_matrix(quat / np.linalg.norm(quat)))
            self._q_posture[:] = q
            self._initialised = True
        elif self.config.internal.enabled and self.config.internal.frame == "retune":
            self._tune(q)
        cfg = self.config
        meas = (self._p, self._rot, self._jac, self._jdq, self._twist if self._redundant else qd, h, p_o,
                float(o[lay["contact_force"]][2]))
        refs = (*c.first()[:6], o[lay["ref_internal_wrench"]].reshape(n, 6))
        flags = (cfg.object.enabled, self._form, cfg.internal.enabled, first, cfg.internal.frame != "world")
        self.singular_steps += cascade_step(
            meas, refs, self.obj_d.first(), self.ee_d.fields(), self.ee_r.fields(), self.internal_wrench,
            self.correction, self._gains, flags, self._qdd, self._jth,
        )
        if not self._redundant:
            for i, arm in enumerate(self.arms):
                self._tau[6 * i : 6 * i + 6] = arm.inverse_dynamics(q[i], qd[i], self._qdd[i]) + self._jth[i]
            return self._tau
        kp, kd = self._ns_gains
        for i, arm in enumerate(self.arms):
            self.singular_steps += nullspace_qdd(
                self._jfull[i], arm.M, self._qdd[i], q[i], qd[i], self._q_posture[i], kp, kd, cfg.singular_det,
                cfg.damping_lambda**2, self._ns_work, self._qdd_joint,
            )
            tau = arm.inverse_dynamics(q[i], qd[i], self._qdd_joint) + self._jfull[i].T @ h[i]
            self._tau[nj * i : nj * i + nj] = tau
        return self._tau


class CascadePolicy(ControllerPolicy[CascadeController]):
    """The cascade controller as a policy over the env's normalised action space (torque / limit).

    See :mod:`coop_envs.baselines.policy` for ``reset``, ``act`` and the SB3-compatible ``predict``.
    """

    def __init__(self, config: CascadeConfig, n_arms: int = 2) -> None:
        self.config = config
        self.n_arms = n_arms
        scale = np.tile(config.torque_limits(), n_arms)
        super().__init__(lambda: CascadeController(config, n_arms), scale)
