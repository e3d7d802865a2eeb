"""Test reference only: the cascade as it was before the scalar kernel (numpy kernel + Pinocchio).

Kept verbatim (kernel maths of commit d13c4ea's coop_envs/baselines/kernel.py, the controller of its
cascade.py) so tests/test_cascade.py can check that the compiled controller_step computes the same
equations: D_i, S_i, B_i frozen in world axes at q_i0 and the internal-wrench low-pass (the only
configuration both define). Not part of the package.
"""
# ruff: noqa
from __future__ import annotations

import numpy as np
from numba import njit
import math
from typing import Any
from numpy.typing import NDArray
from coop_envs.arm_model import ArmModel
from coop_envs.env import ObservationLayout, observation_layout
from coop_envs.errors import ConfigError
from coop_envs.geometry import quat_to_matrix
Array = NDArray[np.float64]


@njit(cache=True)
def skew3(v: np.ndarray) -> np.ndarray:
    """S(v) with S(v) x = v cross x."""
    m = np.zeros((3, 3))
    m[0, 1], m[0, 2], m[1, 2] = -v[2], v[1], -v[0]
    m[1, 0], m[2, 0], m[2, 1] = v[2], -v[1], v[0]
    return m


@njit(cache=True)
def orientation_error3(r_a: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    """e(R_a, R_b) = 1/2 vee(R_b R_a^T - R_a R_b^T) (T3.13)."""
    m = r_b @ r_a.T
    return 0.5 * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])


@njit(cache=True)
def _half_trace_minus(m: np.ndarray) -> np.ndarray:
    out = -0.5 * m
    t = 0.5 * (m[0, 0] + m[1, 1] + m[2, 2])
    for k in range(3):
        out[k, k] += t
    return out


@njit(cache=True)
def error_jacobian3(r_a: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    """L(R_a, R_b) = 1/2 (tr(R_a R_b^T) I - R_a R_b^T) (T3.16)."""
    return _half_trace_minus(r_a @ r_b.T)


@njit(cache=True)
def error_jacobian_dot3(r_a: np.ndarray, r_b: np.ndarray, w_a: np.ndarray, w_b: np.ndarray) -> np.ndarray:
    """d/dt L(R_a, R_b) for angular velocities w_a, w_b (world)."""
    m = r_a @ r_b.T
    return _half_trace_minus(skew3(w_a) @ m - m @ skew3(w_b))


@njit(cache=True)
def rodrigues3(rv: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector rv (rad)."""
    th2 = rv[0] * rv[0] + rv[1] * rv[1] + rv[2] * rv[2]
    if th2 < 1e-16:
        s, c = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = np.sqrt(th2)
        s, c = np.sin(th) / th, (1.0 - np.cos(th)) / th2
    k = skew3(rv)
    return np.eye(3) + s * k + c * (k @ k)


@njit(cache=True)
def desired_ee(
    od: tuple, grasp_r: np.ndarray, grasp_rot: np.ndarray, out: tuple
) -> None:
    """x_id of every arm from x_od = (p, R, v, w, a, dw) through the rigid grasp (controllers.md §2)."""
    p, rot, v, w, a, dw = od
    d_p, d_r, d_v, d_w, d_a, d_dw = out
    for i in range(grasp_r.shape[0]):
        r = rot @ grasp_r[i]
        wxr = np.cross(w, r)
        d_p[i] = p + r
        d_r[i] = rot @ grasp_rot[i]
        d_v[i] = v + wxr
        d_w[i] = w
        d_a[i] = a + np.cross(dw, r) + np.cross(w, wxr)
        d_dw[i] = dw


@njit(cache=True)
def _integrate(p: np.ndarray, r: np.ndarray, v: np.ndarray, w: np.ndarray, a: np.ndarray, dw: np.ndarray,
               dt: float) -> None:
    """Semi-implicit Euler of one frame, exponential map for the rotation."""
    v += dt * a
    w += dt * dw
    p += dt * v
    r[:] = rodrigues3(dt * w) @ r


@njit(cache=True)
def cascade_step(
    meas: tuple,
    refs: tuple,
    obj_d: tuple,
    ee_d: tuple,
    ee_r: tuple,
    h_filt: np.ndarray,
    gains: tuple,
    flags: tuple,
    qdd: np.ndarray,
    jth: np.ndarray,
) -> int:
    """One control step; fills qdd (n, 6) and jth = J_i^T h_i (n, 6); returns 1 if a damped inverse was used.

    meas = (p (n,3), R (n,3,3), J (n,6,6), Jdq (n,6), qd (n,6), h (n,6), p_o (3,), f_meas) from the
    controller's model and the observation; refs = (p, R, v, w, a, dw, h_int_d (n,6)) commanded;
    obj_d = x_od state (p, R, v, w, a, dw) and ee_r = x_ir state ((n,...) each), updated in place;
    ee_d: work arrays for x_id; h_filt (n,6): the filtered internal wrench (in/out);
    gains = (grasp_r, grasp_rot, D^-1, B, S (n,6,6), kp, kv, sel, s_o, b_o, d_o^-1 (6,), wall_z,
    radius, s_env, b_env, dt, alpha, singular_det, lambda^2); flags = (object_on, model_form,
    internal_on, first_step).
    """
    p, rot, jac, jdq, qd, h, p_o, f_meas = meas
    pc, rc, vc, wc, ac, dwc, h_int_d = refs
    od_p, od_r, od_v, od_w, od_a, od_dw = obj_d
    er_p, er_r, er_v, er_w, er_a, er_dw = ee_r
    (grasp_r, grasp_rot, d_inv, b_imp, s_imp, kp, kv, sel, s_o, b_o, d_o_inv,
     wall_z, radius, s_env, b_env, dt, alpha, singular_det, lam2) = gains
    object_on, model_form, internal_on, first = flags
    n = p.shape[0]

    # Internal wrench (T3.43) with the grasp vectors r_i = p_i - p_o, then the low-pass.
    g = np.zeros((6, 6 * n))
    hv = np.empty(6 * n)
    for i in range(n):
        for k in range(3):
            g[k, 6 * i + k] = 1.0
            g[3 + k, 6 * i + 3 + k] = 1.0
        g[3:, 6 * i : 6 * i + 3] = skew3(p[i] - p_o)
        hv[6 * i : 6 * i + 6] = h[i]
    h_int = hv - g.T @ np.linalg.solve(g @ g.T, g @ hv)
    for i in range(n):
        for k in range(6):
            if first:
                h_filt[i, k] = h_int[6 * i + k]
            else:
                h_filt[i, k] += alpha * (h_int[6 * i + k] - h_filt[i, k])

    # Object impedance (T5.1): accelerations of x_od.
    if object_on:
        lm = error_jacobian3(od_r, rc)
        ld = error_jacobian_dot3(od_r, rc, od_w, wc)
        dx = np.empty(6)
        dxd = np.empty(6)
        dx[:3] = pc - od_p
        dx[3:] = orientation_error3(od_r, rc)
        dxd[:3] = vc - od_v
        dxd[3:] = lm.T @ wc - lm @ od_w
        # Contact forces (controller's wall model, T5.8): commanded at x_oc (T5.11), desired at
        # x_od (T5.12) or measured by the load cell.
        pen_c = pc[2] + radius - wall_z
        f_c = s_env * pen_c + b_env * vc[2] if pen_c > 0.0 else 0.0
        if model_form:
            pen_d = od_p[2] + radius - wall_z
            f_d = s_env * pen_d + b_env * od_v[2] if pen_d > 0.0 else 0.0
        else:
            f_d = f_meas
        dxdd = d_o_inv * (sel * (f_c - f_d) - b_o * dxd - s_o * dx)
        od_a[:] = ac - dxdd[:3]
        # e = e(R_od, R_oc): e_dd = L_dot^T w_oc + L^T dw_oc - L_dot w_od - L dw_od, solved for dw_od.
        od_dw[:] = np.linalg.solve(lm, ld.T @ wc + lm.T @ dwc - ld @ od_w - dxdd[3:])
    else:
        od_p[:], od_r[:], od_v[:], od_w[:], od_a[:], od_dw[:] = pc, rc, vc, wc, ac, dwc

    desired_ee(obj_d, grasp_r, grasp_rot, ee_d)
    d_p, d_r, d_v, d_w, d_a, d_dw = ee_d

    singular = 0
    for i in range(n):
        # Internal-force impedance (T3.33): accelerations of x_ir.
        if internal_on:
            lm = error_jacobian3(d_r[i], er_r[i])
            ld = error_jacobian_dot3(d_r[i], er_r[i], d_w[i], er_w[i])
            e = np.empty(6)
            ed = np.empty(6)
            e[:3] = er_p[i] - d_p[i]
            e[3:] = orientation_error3(d_r[i], er_r[i])
            ed[:3] = er_v[i] - d_v[i]
            ed[3:] = lm.T @ er_w[i] - lm @ d_w[i]
            edd = d_inv[i] @ (h_int_d[i] - h_filt[i] - b_imp[i] @ ed - s_imp[i] @ e)
            er_a[i] = d_a[i] + edd[:3]
            # e = e(R_id, R_ir): L^T dw_ir = e_dd - L_dot^T w_ir + L_dot w_id + L dw_id.
            er_dw[i] = np.linalg.solve(lm.T.copy(), edd[3:] - ld.T @ er_w[i] + ld @ d_w[i] + lm @ d_dw[i])
        else:
            er_p[i], er_r[i], er_v[i], er_w[i], er_a[i], er_dw[i] = d_p[i], d_r[i], d_v[i], d_w[i], d_a[i], d_dw[i]

        # Task-space inverse dynamics (T3.18, T3.19) up to the joint accelerations.
        twist = jac[i] @ qd[i]
        w = twist[3:].copy()
        lm = error_jacobian3(rot[i], er_r[i])
        ld = error_jacobian_dot3(rot[i], er_r[i], w, er_w[i])
        xi = orientation_error3(rot[i], er_r[i])
        xid = lm.T @ er_w[i] - lm @ w
        u = np.empty(6)
        u[:3] = er_a[i] + kv[:3] * (er_v[i] - twist[:3]) + kp[:3] * (er_p[i] - p[i])
        u[3:] = np.linalg.solve(lm, lm.T @ er_dw[i] + ld.T @ er_w[i] - ld @ w + kv[3:] * xid + kp[3:] * xi)
        rhs = u - jdq[i]
        if abs(np.linalg.det(jac[i])) >= singular_det:
            qdd[i] = np.linalg.solve(jac[i], rhs)
        else:  # damped least squares near a singularity (no NaN, bounded joint accelerations)
            singular = 1
            qdd[i] = jac[i].T @ np.linalg.solve(jac[i] @ jac[i].T + lam2 * np.eye(6), rhs)
        jth[i] = jac[i].T @ h[i]

    # Advance the loop states to the next control instant.
    if object_on:
        _integrate(od_p, od_r, od_v, od_w, od_a, od_dw, dt)
    if internal_on:
        for i in range(n):
            _integrate(er_p[i], er_r[i], er_v[i], er_w[i], er_a[i], er_dw[i], dt)
    return singular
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
        self.layout: ObservationLayout = observation_layout(n_arms, "philips")
        g = np.asarray(config.gravity)
        self.arms = [ArmModel(config.arm, np.asarray(b), g) for b in config.base_positions[:n_arms]]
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
        )
        # Work arrays: EE pose, Jacobian and J_dot qd of every arm (controller's model), outputs.
        self._p = np.zeros((n_arms, 3))
        self._rot = np.zeros((n_arms, 3, 3))
        self._jac = np.zeros((n_arms, 6, 6))
        self._jdq = np.zeros((n_arms, 6))
        self._qdd = np.zeros((n_arms, 6))
        self._jth = np.zeros((n_arms, 6))
        self._tau = np.zeros(6 * n_arms)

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
        ic = self.config.internal
        for i, arm in enumerate(self.arms):
            d, s, b = impedance_tuning(arm.ee_inertia(q[i]), np.asarray(ic.s0), np.asarray(ic.b0), ic.scale)
            self.d_inv[i], self.b_imp[i], self.s_imp[i] = np.linalg.inv(d), b, s

    def compute(self, obs: NDArray[Any]) -> Array:
        """Joint torques (N m, shape (6n,), not clipped) for one observation (float array)."""
        lay = self.layout.slices
        o = np.asarray(obs, dtype=float)
        n = self.n
        q = o[lay["q"]].reshape(n, 6)
        qd = o[lay["qd"]].reshape(n, 6)
        h = o[lay["wrench"]].reshape(n, 6)
        p_o = o[lay["object_pos"]]
        c = self.obj_c
        c.p[0], c.R[0], c.v[0] = o[lay["ref_pos"]], o[lay["ref_rot"]].reshape(3, 3), o[lay["ref_vel"]]
        c.w[0], c.a[0], c.dw[0] = o[lay["ref_angvel"]], o[lay["ref_acc"]], o[lay["ref_angacc"]]
        for i, arm in enumerate(self.arms):
            arm.update_kinematics(q[i], qd[i])
            self._p[i], self._rot[i], self._jac[i], self._jdq[i] = arm.p, arm.R, arm.J, arm.Jdot_qdot
        first = not self._initialised
        if first:
            quat = o[lay["object_quat"]]
            self._initialise(q, p_o, quat_to_matrix(quat / np.linalg.norm(quat)))
            self._initialised = True
        cfg = self.config
        meas = (self._p, self._rot, self._jac, self._jdq, qd, h, p_o, float(o[lay["contact_force"]][2]))
        refs = (*c.first()[:6], o[lay["ref_internal_wrench"]].reshape(n, 6))
        flags = (cfg.object.enabled, cfg.object.form == "model", cfg.internal.enabled, first)
        self.singular_steps += cascade_step(
            meas, refs, self.obj_d.first(), self.ee_d.fields(), self.ee_r.fields(), self.internal_wrench,
            self._gains, flags, self._qdd, self._jth,
        )
        for i, arm in enumerate(self.arms):
            self._tau[6 * i : 6 * i + 6] = arm.inverse_dynamics(q[i], qd[i], self._qdd[i]) + self._jth[i]
        return self._tau


