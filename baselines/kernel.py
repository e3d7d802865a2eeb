"""The cascade controller's per-step arithmetic, compiled with Numba (spec controllers.md §1-3).

Everything between the Pinocchio kinematics of the arms and their RNEA runs here in one call:
internal wrench (T3.43) and its low-pass, object impedance (T5.1/T5.14), desired EE trajectories
through the rigid grasp, internal-force impedance (T3.33), task-space inverse dynamics up to the
joint accelerations (T3.18/T3.19), and the integration of the loop states. In NumPy the same
steps cost about 600 small-array calls (≈250 µs); compiled they cost a few µs.

The 3x3 helpers are the closed forms of the orientation error e (T3.13), its Jacobian L (T3.16)
and dL/dt; tests/test_cascade.py checks them against the sum-of-columns definitions.
Conventions: world axes, SI units; wrenches [force; moment] that the EEs exert on the object;
rotation matrices body-to-world; all arrays float64 and C-contiguous.
"""

from __future__ import annotations

import numpy as np
from numba import njit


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
def rotate_impedance(x0: np.ndarray, q: np.ndarray) -> np.ndarray:
    """T X0 T^T with T = blkdiag(Q, Q) (a 6x6 task-space matrix X0 re-expressed after a rotation Q)."""
    t = np.zeros((6, 6))
    t[:3, :3] = q
    t[3:, 3:] = q
    return t @ x0 @ t.T


FORM_MODEL, FORM_MEASURED, FORM_CORRECTED = 0, 1, 2


@njit(cache=True)
def cascade_step(
    meas: tuple,
    refs: tuple,
    obj_d: tuple,
    ee_d: tuple,
    ee_r: tuple,
    h_filt: np.ndarray,
    corr: np.ndarray,
    gains: tuple,
    flags: tuple,
    qdd: np.ndarray,
    jth: np.ndarray,
) -> int:
    """One control step; fills qdd (n, 6) and jth = J_i^T h_i (n, 6); returns 1 if a damped inverse was used.

    meas = (p (n,3), R (n,3,3), J (n,6,6), Jdq (n,6), qd (n,6), h (n,6), p_o (3,), f_meas) from the
    controller's model and the observation; refs = (p, R, v, w, a, dw, h_int_d (n,6)) commanded;
    obj_d = x_od state (p, R, v, w, a, dw) and ee_r = x_ir state ((n,...) each), updated in place;
    ee_d: work arrays for x_id; h_filt (n,6): the filtered internal wrench (in/out); corr (1,): the
    integral correction c [N] of form "corrected" (in/out);
    gains = (grasp_r, grasp_rot, D^-1, B, S (n,6,6), rot0 (n,3,3), kp, kv, sel, s_o, b_o, d_o^-1 (6,),
    wall_z, radius, s_env, b_env, dt, alpha, singular_det, lambda^2, k_c, c_max): D^-1, B, S are in the
    axes of the EE rotations rot0; flags = (object_on, form (FORM_*), internal_on, first_step,
    hand_frame). With hand_frame the internal impedance is re-expressed in the EE's current axes:
    X_i = T X T^T, T = blkdiag(R_i rot0_i^T, R_i rot0_i^T).
    """
    p, rot, jac, jdq, qd, h, p_o, f_meas = meas
    pc, rc, vc, wc, ac, dwc, h_int_d = refs
    od_p, od_r, od_v, od_w, od_a, od_dw = obj_d
    er_p, er_r, er_v, er_w, er_a, er_dw = ee_r
    (grasp_r, grasp_rot, d_inv, b_imp, s_imp, rot0, kp, kv, sel, s_o, b_o, d_o_inv,
     wall_z, radius, s_env, b_env, dt, alpha, singular_det, lam2, k_c, c_max) = gains
    object_on, form, internal_on, first, hand_frame = flags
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
        if first:
            corr[0] = 0.0
        if form == FORM_MEASURED:
            f_d = f_meas
        else:
            pen_d = od_p[2] + radius - wall_z
            f_d = s_env * pen_d + b_env * od_v[2] if pen_d > 0.0 else 0.0
            if form == FORM_CORRECTED:
                f_d += corr[0]
                if f_c > 0.0:  # integrate the measured error only while contact is commanded
                    corr[0] = min(c_max, max(-c_max, corr[0] + dt * k_c * (f_c - f_meas)))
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
            if hand_frame:
                q_rel = rot[i] @ rot0[i].T
                di, bi, si = rotate_impedance(d_inv[i], q_rel), rotate_impedance(b_imp[i], q_rel), \
                    rotate_impedance(s_imp[i], q_rel)
            else:
                di, bi, si = d_inv[i], b_imp[i], s_imp[i]
            edd = di @ (h_int_d[i] - h_filt[i] - bi @ ed - si @ e)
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
