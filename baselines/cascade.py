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
from numpy.typing import NDArray

from baselines.config import CascadeConfig
from baselines.policy import ControllerPolicy
from coop_envs.arm_model import ArmModel
from coop_envs.env import ObservationLayout, observation_layout
from coop_envs.errors import ConfigError
from coop_envs.geometry import (
    cross,
    orientation_error,
    orientation_error_jacobian,
    orientation_error_jacobian_dot,
    quat_to_matrix,
    rotvec_to_matrix,
    skew,
)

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

    def copy_from(self, other: Trajectory) -> None:
        """Set every field from ``other`` (same or broadcastable shape)."""
        self.p[:], self.R[:], self.v[:], self.w[:], self.a[:], self.dw[:] = (
            other.p, other.R, other.v, other.w, other.a, other.dw
        )

    def integrate(self, dt: float) -> None:
        """Semi-implicit Euler, with the exponential map for the rotations."""
        self.v += dt * self.a
        self.w += dt * self.dw
        self.p += dt * self.v
        for k in range(len(self.R)):
            self.R[k] = rotvec_to_matrix(dt * self.w[k]) @ self.R[k]


def _matvec(m: Array, x: Array) -> Array:
    """Batched m @ x: (k, i, j) x (k, j) -> (k, i)."""
    return (m @ x[..., None])[..., 0]


def _solve(m: Array, x: Array) -> Array:
    """Batched solve m y = x: (k, i, i), (k, i) -> (k, i)."""
    return np.linalg.solve(m, x[..., None])[..., 0]


class CascadeController:
    """Stateful cascade controller for one env instance; ``compute(obs)`` returns joint torques (N m).

    Every per-arm step is vectorised over the arms. Args:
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
        self.layout: ObservationLayout = observation_layout(n_arms, "philips")
        g = np.asarray(config.gravity)
        self.arms = [ArmModel(config.arm, np.asarray(b), g) for b in config.base_positions[:n_arms]]
        self.kp = np.asarray(config.motion.kp)
        self.kv = np.asarray(config.motion.kv)
        self.torque_limit = np.tile(np.asarray(config.arm.torque_limit), n_arms)
        self._sel = np.asarray(config.environment.contact_directions)
        self._s_o, self._b_o = config.s_o(), config.b_o()
        self._d_o_inv = 1.0 / np.asarray(config.object.inertia)
        self.dt = config.timestep
        fc = config.internal.filter_hz
        self._filter_alpha = 1.0 if fc == 0 else 1.0 - math.exp(-2.0 * math.pi * fc * self.dt)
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
        self.internal_wrench = np.zeros(6 * n_arms)  # last (filtered) h_I from the measured wrenches
        self.singular_steps = 0
        self._initialised = False
        # Work arrays: EE pose, Jacobian and J_dot qd of every arm, from the controller's model.
        self._p = np.zeros((n_arms, 3))
        self._rot = np.zeros((n_arms, 3, 3))
        self._jac = np.zeros((n_arms, 6, 6))
        self._jdq = np.zeros((n_arms, 6))
        self._g = np.zeros((6, 6 * n_arms))
        for i in range(n_arms):  # G = [G_1 ... G_n], G_i = [[I, 0], [S(r_i), I]]; S(r_i) set per step
            self._g[:3, 6 * i : 6 * i + 3] = np.eye(3)
            self._g[3:, 6 * i + 3 : 6 * i + 6] = np.eye(3)
        self._tau = np.zeros(6 * n_arms)

    def reset(self) -> None:
        """Forget the episode: the next ``compute`` re-reads the grasp and re-initialises the loops."""
        self._initialised = False
        self.singular_steps = 0

    # --- helpers -------------------------------------------------------------------------------
    def _contact_force(self, z: float, vz: float) -> float:
        """The controller's wall model: normal force (N) at object height z, rate vz (T5.8)."""
        env = self.config.environment
        d = z + env.object_radius - env.wall_position
        return env.stiffness * d + env.damping * vz if d > 0.0 else 0.0

    def _initialise(self, q: Array, p_o: Array, r_o: Array) -> None:
        cfg = self.config
        self.grasp_r[:] = (self._p - p_o) @ r_o
        self.grasp_rot[:] = r_o.T @ self._rot
        self.obj_d.copy_from(self.obj_c)
        self._desired_ee()
        self.ee_r.copy_from(self.ee_d)
        ic = cfg.internal
        for i, arm in enumerate(self.arms):
            d, s, b = impedance_tuning(arm.ee_inertia(q[i]), np.asarray(ic.s0), np.asarray(ic.b0), ic.scale)
            self.d_inv[i], self.b_imp[i], self.s_imp[i] = np.linalg.inv(d), b, s
        self._initialised = True

    def _desired_ee(self) -> None:
        """x_id from x_od through the rigid grasp (controllers.md §2)."""
        o, d = self.obj_d, self.ee_d
        r = self.grasp_r @ o.R[0].T  # r_id = R_od r_i^o, (n, 3)
        wxr = cross(o.w, r)
        d.p[:] = o.p + r
        d.R[:] = o.R @ self.grasp_rot
        d.v[:] = o.v + wxr
        d.w[:] = o.w
        d.a[:] = o.a + cross(o.dw, r) + cross(o.w, wxr)
        d.dw[:] = o.dw

    def _object_loop(self, f_meas: float) -> None:
        """Object impedance: sets the accelerations of x_od (its state is integrated after use)."""
        o, c = self.obj_d, self.obj_c
        if not self.config.object.enabled:
            o.copy_from(c)
            return
        l_mat = orientation_error_jacobian(o.R[0], c.R[0])
        l_dot = orientation_error_jacobian_dot(o.R[0], c.R[0], o.w[0], c.w[0])
        dx = np.empty(6)
        dxd = np.empty(6)
        dx[:3] = c.p[0] - o.p[0]
        dx[3:] = orientation_error(o.R[0], c.R[0])
        dxd[:3] = c.v[0] - o.v[0]
        dxd[3:] = l_mat.T @ c.w[0] - l_mat @ o.w[0]
        # Contact forces along the selected directions (only z for the wall): commanded from the
        # model at x_oc (T5.11), desired from the model at x_od (T5.12) or from the load cell.
        f_c = self._contact_force(c.p[0, 2], c.v[0, 2])
        f_d = self._contact_force(o.p[0, 2], o.v[0, 2]) if self.config.object.form == "model" else f_meas
        dxdd = self._d_o_inv * (self._sel * (f_c - f_d) - self._b_o * dxd - self._s_o * dx)
        o.a[0] = c.a[0] - dxdd[:3]
        # e = e(R_od, R_oc): e_dd = L_dot^T w_oc + L^T dw_oc - L_dot w_od - L dw_od, solved for dw_od.
        o.dw[0] = np.linalg.solve(l_mat, l_dot.T @ c.w[0] + l_mat.T @ c.dw[0] - l_dot @ o.w[0] - dxdd[3:])

    def _internal_loop(self, h_int_d: Array) -> None:
        """Internal-force impedance per arm (T3.33): sets the accelerations of x_ir."""
        d, r = self.ee_d, self.ee_r
        if not self.config.internal.enabled:
            r.copy_from(d)
            return
        l_mat = orientation_error_jacobian(d.R, r.R)
        l_t = np.swapaxes(l_mat, 1, 2)
        l_dot = orientation_error_jacobian_dot(d.R, r.R, d.w, r.w)
        l_dot_t = np.swapaxes(l_dot, 1, 2)
        e = np.concatenate([r.p - d.p, orientation_error(d.R, r.R)], axis=1)
        ed = np.concatenate([r.v - d.v, _matvec(l_t, r.w) - _matvec(l_mat, d.w)], axis=1)
        dh = (h_int_d - self.internal_wrench).reshape(self.n, 6)
        edd = _matvec(self.d_inv, dh - _matvec(self.b_imp, ed) - _matvec(self.s_imp, e))
        r.a[:] = d.a + edd[:, :3]
        # e = e(R_id, R_ir): L^T dw_ir = e_dd - L_dot^T w_ir + L_dot w_id + L dw_id.
        rhs = edd[:, 3:] - _matvec(l_dot_t, r.w) + _matvec(l_dot, d.w) + _matvec(l_mat, d.dw)
        r.dw[:] = _solve(l_t, rhs)

    def _motion_loop(self, q: Array, qd: Array, h: Array) -> None:
        """Inverse dynamics of every arm tracking x_ir (T3.18, T3.19); fills self._tau (N m)."""
        r = self.ee_r
        jac = self._jac
        twist = _matvec(jac, qd)
        v, w = twist[:, :3], twist[:, 3:]
        l_mat = orientation_error_jacobian(self._rot, r.R)
        l_t = np.swapaxes(l_mat, 1, 2)
        l_dot = orientation_error_jacobian_dot(self._rot, r.R, w, r.w)
        xi = orientation_error(self._rot, r.R)
        xid = _matvec(l_t, r.w) - _matvec(l_mat, w)
        kp, kv = self.kp, self.kv
        u = np.empty((self.n, 6))
        u[:, :3] = r.a + kv[:3] * (r.v - v) + kp[:3] * (r.p - self._p)
        rhs = _matvec(l_t, r.dw) + _matvec(np.swapaxes(l_dot, 1, 2), r.w) - _matvec(l_dot, w)
        u[:, 3:] = _solve(l_mat, rhs + kv[3:] * xid + kp[3:] * xi)
        u -= self._jdq
        dets = np.abs(np.linalg.det(jac))
        if np.all(dets >= self.config.singular_det):
            qdd = _solve(jac, u)
        else:  # damped least squares near a singularity (no NaN, bounded joint accelerations)
            self.singular_steps += 1
            lam2 = self.config.damping_lambda**2
            jjt = jac @ np.swapaxes(jac, 1, 2) + lam2 * np.eye(6)
            qdd = np.where((dets >= self.config.singular_det)[:, None], _solve(jac, u),
                           _matvec(np.swapaxes(jac, 1, 2), _solve(jjt, u)))
        jth = _matvec(np.swapaxes(jac, 1, 2), h)
        for i, arm in enumerate(self.arms):
            self._tau[6 * i : 6 * i + 6] = arm.inverse_dynamics(q[i], qd[i], qdd[i]) + jth[i]

    # --- main entry ----------------------------------------------------------------------------
    def compute(self, obs: NDArray[Any]) -> Array:
        """Joint torques (N m, shape (6n,), not clipped) for one observation (float array)."""
        lay = self.layout.slices
        o = np.asarray(obs, dtype=float)
        n = self.n
        q = o[lay["q"]].reshape(n, 6)
        qd = o[lay["qd"]].reshape(n, 6)
        h = o[lay["wrench"]]
        p_o = o[lay["object_pos"]]
        c = self.obj_c
        c.p[0], c.R[0], c.v[0] = o[lay["ref_pos"]], o[lay["ref_rot"]].reshape(3, 3), o[lay["ref_vel"]]
        c.w[0], c.a[0], c.dw[0] = o[lay["ref_angvel"]], o[lay["ref_acc"]], o[lay["ref_angacc"]]
        for i, arm in enumerate(self.arms):
            arm.update_kinematics(q[i], qd[i])
            self._p[i], self._rot[i], self._jac[i], self._jdq[i] = arm.p, arm.R, arm.J, arm.Jdot_qdot
        # Internal wrench (T3.43) from the measured wrenches and the grasp vectors r_i = p_i - p_o.
        g = self._g
        s_r = skew(self._p - p_o)
        for j in range(3):
            g[3:, j::6] = s_r[:, :, j].T
        h_int = h - g.T @ np.linalg.solve(g @ g.T, g @ h)
        if not self._initialised:
            quat = o[lay["object_quat"]]
            self._initialise(q, p_o, quat_to_matrix(quat / np.linalg.norm(quat)))
            self.internal_wrench[:] = h_int
        else:  # first-order low-pass (see InternalLoopConfig.filter_hz)
            self.internal_wrench += self._filter_alpha * (h_int - self.internal_wrench)
        self._object_loop(float(o[lay["contact_force"]][2]))
        self._desired_ee()
        self._internal_loop(o[lay["ref_internal_wrench"]])
        self._motion_loop(q, qd, h.reshape(n, 6))
        # Advance the loop states to the next control instant.
        if self.config.object.enabled:
            self.obj_d.integrate(self.dt)
        if self.config.internal.enabled:
            self.ee_r.integrate(self.dt)
        return self._tau


class CascadePolicy(ControllerPolicy[CascadeController]):
    """The cascade controller as a policy over the env's normalised action space (torque / limit).

    See :mod:`baselines.policy` for ``reset``, ``act`` and the SB3-compatible ``predict``.
    """

    def __init__(self, config: CascadeConfig, n_arms: int = 2) -> None:
        self.config = config
        self.n_arms = n_arms
        scale = np.tile(np.asarray(config.arm.torque_limit), n_arms)
        super().__init__(lambda: CascadeController(config, n_arms), scale)
