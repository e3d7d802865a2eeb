"""The compiled per-step core of CoopImpedance-v1 (Numba): everything ``env.step`` does around ``mj_step``.

One call before ``mj_step`` (:func:`pre_step`: action check and clip, wall force, disturbance, actuator
commands, state backup) and one after (:func:`post_step`: divergence check, measured wrenches, the
observation written into a float32 buffer, true internal wrench, pose errors, reward terms, damage and
termination, grasp drift), working in place on MjData's arrays (numpy views taken once) and
preallocated buffers. The numerical primitives here are also what the reference (``fast=False``)
path calls (:mod:`coop_envs.task`, :mod:`coop_envs.physics`), so that both paths compute every
float with the same operations in the same order and give bit-identical results.

Conventions as in :mod:`coop_envs.physics`: world axes; h_i = [force N; moment N m] EE i on the
object at its grasp; rotation matrices row-major, body to world; time in s.

Packed arguments (built by :class:`EnvCore`):

- ``ii`` int64: header (``I_*`` constants) followed by index tables at the offsets the header gives;
- ``pp`` float64: wall model, limits, reward weights (``P_*``), then action scale, sensor bias and
  white-noise standard deviations (nu, 6n, 6n) from ``P_ARRAYS`` on;
- ``views``: MjData arrays (qpos, qvel, xfrc_applied, ctrl, sensordata, site_xpos, site_xmat,
  xpos, xquat, xmat, warning counters);
- ``table``: the scenario's references per step (:data:`coop_envs.scenarios.TABLE_COLUMNS`);
- ``info`` float64: the step's scalars (``K_*``) and vectors (from ``K_VECTORS``: h_I, h_Id, f_c, f, torque).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from coop_envs import jit, mjcall
from coop_envs.mjcall import call_mj_step
from coop_envs.mjwarnings import DIVERGENCE_WARNINGS

if TYPE_CHECKING:
    from coop_envs.env import CoopImpedanceEnv

if TYPE_CHECKING:
    from coop_envs.params import WallParams
    from coop_envs.physics import CoopPhysics
    from coop_envs.task import RewardWeights, TerminationLimits

jit.install_compile_notice()

# --- int header -------------------------------------------------------------------------------
I_N, I_IDEAL, I_OBJ_QPOS, I_OBJ_DOF, I_OBJ_BODY, I_NQ, I_NV = 0, 1, 2, 3, 4, 5, 6
I_WARN = 7  # 3 entries: the divergence warnings' indices
I_WALL_ON, I_WALL_LINEAR = 10, 11
I_ARM_QPOS, I_ARM_DOF, I_FT, I_ARM_SITES, I_OBJ_SITES, I_EE_BODIES, I_EE_DOF = 12, 13, 14, 15, 16, 17, 18
I_OBS = 19  # 16 entries: start of each observation part (see env.observation_layout), -1 if absent
I_NU = 35  # actuator commands (action size): nj per arm (6 wrench components for an ideal EE)
I_EE_QPOS = 36  # offset of the ideal EEs' free-joint qpos addresses
I_SAME_INSTANT = 37  # 1: ideal EE pose and twist from qpos/qvel (the object's instant); 0: EE pose from xpos/xquat
I_HEADER = 38
# Observation parts, in the order of I_OBS's entries.
OBS_PARTS = ("q", "qd", "ee_pos", "ee_quat", "ee_twist", "wrench", "object_pos", "object_quat", "object_vel",
             "object_angvel", "contact_force", "ref_pos", "ref_rot", "ref_vel", "ref_angvel", "ref_acc")
# The remaining parts follow ref_acc contiguously: ref_angacc, ref_internal_wrench, ref_contact_force, time.

# --- float params ------------------------------------------------------------------------------
P_WALL_Z, P_WALL_S, P_WALL_B, P_WALL_EXP, P_WALL_LAMBDA, P_RADIUS = 0, 1, 2, 3, 4, 5
P_MAX_F, P_MAX_M, P_MAX_POS, P_MAX_ROT = 6, 7, 8, 9
P_W_INT, P_W_CONTACT, P_W_POSE, P_W_EFFORT, P_MOMENT_SCALE, P_ROT_SCALE = 10, 11, 12, 13, 14, 15
P_SQUARED = 16  # RewardWeights.squared (1.0 or 0.0)
P_ARRAYS = 17  # then action_scale (nu), bias (6n), white-noise std (6n)

# --- info scalars ------------------------------------------------------------------------------
K_POS_ERR, K_ROT_ERR, K_DRIFT_POS, K_DRIFT_ROT = 0, 1, 2, 3
K_TERMS = 4  # internal_wrench, contact_force, pose, effort
K_REWARD, K_TERMINATED, K_CONTACT, K_TIME, K_CLIPPED, K_DIVERGED, K_DAMAGE = 8, 9, 10, 11, 12, 13, 14
K_VECTORS = 16  # then h_I (6n), h_Id (6n), f_contact commanded (3), f_contact (3), torque (nu)

# --- reference table columns (see coop_envs.scenarios.ScenarioReference.table) ------------------
T_P, T_R, T_V, T_W, T_A, T_DW, T_H = 0, 3, 12, 15, 18, 21, 24  # then f_contact (3), disturbance (6), time (1)


# --- primitives (shared with the reference path) -----------------------------------------------
@njit(cache=True)
def wall_force_value(
    z: float, z_dot: float, radius: float, wall_z: float, stiffness: float, damping: float,
    exponent: float, lam: float, enabled: bool, linear: bool,
) -> float:
    """Normal force (N, +z) of the sphere on the wall, never pulling (thesis eq. 5.8)."""
    d = z + radius - wall_z
    if d <= 0.0 or not enabled:
        return 0.0
    if linear:
        f = stiffness * d + damping * z_dot
    else:
        f = stiffness * d**exponent * (1.0 + lam * z_dot)
    return max(f, 0.0)


@njit(cache=True)
def orientation_error_vec(ra: np.ndarray | tuple, rb: np.ndarray | tuple) -> tuple[float, float, float]:
    """e(R_a, R_b) = 1/2 vee(R_b R_a^T - R_a R_b^T) (T3.13) for row-major 3x3 matrices given as
    9-vectors or 9-tuples (no allocation)."""
    # m = R_b R_a^T; e = 1/2 (m21 - m12, m02 - m20, m10 - m01)
    m01 = rb[0] * ra[3] + rb[1] * ra[4] + rb[2] * ra[5]
    m02 = rb[0] * ra[6] + rb[1] * ra[7] + rb[2] * ra[8]
    m10 = rb[3] * ra[0] + rb[4] * ra[1] + rb[5] * ra[2]
    m12 = rb[3] * ra[6] + rb[4] * ra[7] + rb[5] * ra[8]
    m20 = rb[6] * ra[0] + rb[7] * ra[1] + rb[8] * ra[2]
    m21 = rb[6] * ra[3] + rb[7] * ra[4] + rb[8] * ra[5]
    return 0.5 * (m21 - m12), 0.5 * (m02 - m20), 0.5 * (m10 - m01)


@njit(cache=True)
def orientation_error_norm(ra: np.ndarray | tuple, rb: np.ndarray | tuple) -> float:
    """||e(R_a, R_b)|| (T3.13; sin of the angle), see :func:`orientation_error_vec`."""
    e0, e1, e2 = orientation_error_vec(ra, rb)
    return math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)


@njit(cache=True)
def quat_to_rot(q: np.ndarray) -> tuple[float, float, float, float, float, float, float, float, float]:
    """Rotation matrix (row-major 9-tuple, no allocation) of the unit quaternion q = [w, x, y, z]."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return (w * w + x * x - y * y - z * z, 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
            2.0 * (x * y + w * z), w * w - x * x + y * y - z * z, 2.0 * (y * z - w * x),
            2.0 * (x * z - w * y), 2.0 * (y * z + w * x), w * w - x * x - y * y + z * z)


@njit(cache=True)
def quat_to_matrix_into(q: np.ndarray, out: np.ndarray) -> None:
    """Rotation matrix (row-major 9-vector ``out``) of the unit quaternion q = [w, x, y, z]."""
    r = quat_to_rot(q)
    for k in range(9):
        out[k] = r[k]


@njit(cache=True)
def norm3(x: float, y: float, z: float) -> float:
    """Euclidean norm of (x, y, z)."""
    return math.sqrt(x * x + y * y + z * z)


@njit(cache=True)
def internal_wrench_into(h: np.ndarray, r: np.ndarray, work: np.ndarray, out: np.ndarray) -> None:
    """h_I = (I - G^+ G) h (T3.43) into ``out`` (6n,); h (6n,) stacked wrenches, r (n, 3) grasp vectors.

    G G^T y = G h is solved by Gaussian elimination with partial pivoting on the 6x6 system
    (G G^T is symmetric positive definite for n >= 1); then h_I = h - G^T y. ``work`` (6, 8) float64
    scratch (overwritten, no allocation): columns 0-6 the augmented system [G G^T | G h], column 7 y.
    """
    n = r.shape[0]
    a = work
    for j in range(6):
        for k in range(7):
            a[j, k] = 0.0
    # G G^T = [[n I, -sum S(r_i)], [sum S(r_i), sum (I - S(r_i)^2)]]; G h = [sum f_i; sum (mu_i + r_i x f_i)]
    for i in range(n):
        x, y, z = r[i, 0], r[i, 1], r[i, 2]
        fx, fy, fz = h[6 * i], h[6 * i + 1], h[6 * i + 2]
        a[0, 6] += fx
        a[1, 6] += fy
        a[2, 6] += fz
        a[3, 6] += h[6 * i + 3] + (y * fz - z * fy)
        a[4, 6] += h[6 * i + 4] + (z * fx - x * fz)
        a[5, 6] += h[6 * i + 5] + (x * fy - y * fx)
        # S(r) = [[0, -z, y], [z, 0, -x], [-y, x, 0]]; lower-left block S(r), upper-right S(r)^T = -S(r)
        a[3, 1] += -z
        a[3, 2] += y
        a[4, 0] += z
        a[4, 2] += -x
        a[5, 0] += -y
        a[5, 1] += x
        # I - S^2 = I + (|r|^2 I - r r^T)
        rr = x * x + y * y + z * z
        a[3, 3] += 1.0 + rr - x * x
        a[4, 4] += 1.0 + rr - y * y
        a[5, 5] += 1.0 + rr - z * z
        a[3, 4] += -x * y
        a[3, 5] += -x * z
        a[4, 5] += -y * z
    for k in range(3):
        a[k, k] = float(n)
    for j in range(3):
        for k in range(3):
            a[j, 3 + k] = a[3 + k, j]  # upper-right block = lower-left transposed
    a[4, 3] = a[3, 4]
    a[5, 3] = a[3, 5]
    a[5, 4] = a[4, 5]
    # Gaussian elimination with partial pivoting, then back substitution.
    for c in range(6):
        piv = c
        best = abs(a[c, c])
        for rrow in range(c + 1, 6):
            if abs(a[rrow, c]) > best:
                best = abs(a[rrow, c])
                piv = rrow
        if piv != c:
            for k in range(7):
                tmp = a[c, k]
                a[c, k] = a[piv, k]
                a[piv, k] = tmp
        for rrow in range(c + 1, 6):
            f = a[rrow, c] / a[c, c]
            for k in range(c, 7):
                a[rrow, k] -= f * a[c, k]
    yv = a[:, 7]
    for c in range(5, -1, -1):
        s = a[c, 6]
        for k in range(c + 1, 6):
            s -= a[c, k] * yv[k]
        yv[c] = s / a[c, c]
    # h_I = h - G^T y; G_i^T y = [y_f - S(r_i) y_m ... ] : force part y_f + r_i x ... (G_i^T = [[I, S(r)^T], [0, I]])
    for i in range(n):
        x, y, z = r[i, 0], r[i, 1], r[i, 2]
        m0, m1, m2 = yv[3], yv[4], yv[5]
        # S(r)^T m = -(r x m) = m x r
        out[6 * i] = h[6 * i] - (yv[0] + (m1 * z - m2 * y))
        out[6 * i + 1] = h[6 * i + 1] - (yv[1] + (m2 * x - m0 * z))
        out[6 * i + 2] = h[6 * i + 2] - (yv[2] + (m0 * y - m1 * x))
        out[6 * i + 3] = h[6 * i + 3] - m0
        out[6 * i + 4] = h[6 * i + 4] - m1
        out[6 * i + 5] = h[6 * i + 5] - m2


@njit(cache=True)
def wrench_error(h: np.ndarray, h_d: np.ndarray, moment_scale: float) -> float:
    """||f - f_d|| + moment_scale ||mu - mu_d|| over stacked wrenches (6n,) [N]."""
    sf = 0.0
    sm = 0.0
    for i in range(h.shape[0] // 6):
        for k in range(3):
            df = h[6 * i + k] - h_d[6 * i + k]
            dm = h[6 * i + 3 + k] - h_d[6 * i + 3 + k]
            sf += df * df
            sm += dm * dm
    return math.sqrt(sf) + moment_scale * math.sqrt(sm)


@njit(cache=True)
def reward_terms_into(
    w_int: float, w_contact: float, w_pose: float, w_effort: float, moment_scale: float, rotation_scale: float,
    squared: bool, h_int: np.ndarray, h_int_d: np.ndarray, f_contact: np.ndarray, f_contact_c: np.ndarray,
    pos_err: float, rot_err: float, action: np.ndarray, out: np.ndarray,
) -> None:
    """The four weighted reward terms (each <= 0) into out[0:4]: internal wrench, contact force, pose, effort;
    with ``squared`` the three tracking errors enter squared (RewardWeights.squared)."""
    e_int = wrench_error(h_int, h_int_d, moment_scale)
    e_contact = norm3(f_contact[0] - f_contact_c[0], f_contact[1] - f_contact_c[1], f_contact[2] - f_contact_c[2])
    e_pose = pos_err + rotation_scale * rot_err
    if squared:
        e_int, e_contact, e_pose = e_int * e_int, e_contact * e_contact, e_pose * e_pose
    out[0] = -w_int * e_int
    out[1] = -w_contact * e_contact
    out[2] = -w_pose * e_pose
    s = 0.0
    for k in range(action.shape[0]):
        s += action[k] * action[k]
    out[3] = -w_effort * (s / action.shape[0])


@njit(cache=True)
def damage_value(h_int: np.ndarray, max_force: float, max_moment: float) -> bool:
    """True when any arm's ||f_I,i|| > max_force or ||mu_I,i|| > max_moment."""
    for i in range(h_int.shape[0] // 6):
        j = 6 * i
        if norm3(h_int[j], h_int[j + 1], h_int[j + 2]) > max_force:
            return True
        if norm3(h_int[j + 3], h_int[j + 4], h_int[j + 5]) > max_moment:
            return True
    return False


@njit(cache=True)
def ee_wrenches_into(sensordata: np.ndarray, site_xmat: np.ndarray, ft: np.ndarray, sites: np.ndarray,
                     out: np.ndarray) -> None:
    """h_i = R_site [f; mu]_sensor (world axes) into out (6n,); ft (n, 6) sensordata indices."""
    for i in range(sites.shape[0]):
        rot = site_xmat[sites[i]]
        for part in range(2):
            a = sensordata[ft[i, 3 * part]]
            b = sensordata[ft[i, 3 * part + 1]]
            c = sensordata[ft[i, 3 * part + 2]]
            for k in range(3):
                out[6 * i + 3 * part + k] = rot[3 * k] * a + rot[3 * k + 1] * b + rot[3 * k + 2] * c


@njit(cache=True)
def grasp_drift_max(site_xpos: np.ndarray, site_xmat: np.ndarray, arm_sites: np.ndarray,
                    obj_sites: np.ndarray) -> tuple[float, float]:
    """Max over arms of the weld violation: position (m) and ||e(R_arm, R_object site)|| (rad)."""
    dp = 0.0
    dr = 0.0
    for i in range(arm_sites.shape[0]):
        a, b = arm_sites[i], obj_sites[i]
        p = norm3(site_xpos[a, 0] - site_xpos[b, 0], site_xpos[a, 1] - site_xpos[b, 1],
                  site_xpos[a, 2] - site_xpos[b, 2])
        e = orientation_error_norm(site_xmat[a], site_xmat[b])
        if i == 0 or p > dp:
            dp = p
        if i == 0 or e > dr:
            dr = e
    return dp, dr


# --- the per-step core ---------------------------------------------------------------------------
@njit(cache=True)
def pre_step(action: np.ndarray, ii: np.ndarray, pp: np.ndarray, views: tuple, table: np.ndarray, row: int,
             act: np.ndarray, backup: tuple) -> int:
    """Before mj_step: returns -1 (nothing touched) if the action is not finite, else the number of
    entries outside [-1, 1]; clips into ``act``, applies wall force, disturbance and commands, backs up
    qpos/qvel and the divergence warning counters."""
    qpos, qvel, xfrc, ctrl, _sd, _sx, _sm, _xp, _xq, _xm, warn = views
    qbak, vbak, wbak = backup
    m = action.shape[0]
    for k in range(m):
        if not math.isfinite(action[k]):
            return -1
    n = ii[I_N]
    clipped = 0
    scale = pp[P_ARRAYS:P_ARRAYS + m]
    for k in range(m):
        a = action[k]
        if abs(a) > 1.0:
            clipped += 1
        act[k] = min(max(a, -1.0), 1.0)
    oq, od, ob = ii[I_OBJ_QPOS], ii[I_OBJ_DOF], ii[I_OBJ_BODY]
    f = wall_force_value(qpos[oq + 2], qvel[od + 2], pp[P_RADIUS], pp[P_WALL_Z], pp[P_WALL_S], pp[P_WALL_B],
                         pp[P_WALL_EXP], pp[P_WALL_LAMBDA], ii[I_WALL_ON] != 0, ii[I_WALL_LINEAR] != 0)
    base = T_H + 6 * n + 3
    for k in range(6):
        xfrc[ob, k] = table[row, base + k]
    xfrc[ob, 2] -= f
    if ii[I_IDEAL] != 0:
        ee = ii[I_EE_BODIES]
        for i in range(n):
            for k in range(6):
                xfrc[ii[ee + i], k] = act[6 * i + k] * scale[6 * i + k]
    else:
        for k in range(m):
            ctrl[k] = act[k] * scale[k]
    for k in range(qpos.shape[0]):
        qbak[k] = qpos[k]
    for k in range(qvel.shape[0]):
        vbak[k] = qvel[k]
    for j in range(3):
        wbak[j] = warn[ii[I_WARN + j]]
    return clipped


@njit(cache=True)
def diverged(ii: np.ndarray, views: tuple, backup: tuple) -> bool:
    """After mj_step: a divergence warning fired, or qpos/qvel are not finite."""
    qpos, qvel = views[0], views[1]
    warn = views[10]
    wbak = backup[2]
    for j in range(3):
        if warn[ii[I_WARN + j]] != wbak[j]:
            return True
    for k in range(qpos.shape[0]):
        if not math.isfinite(qpos[k]):
            return True
    for k in range(qvel.shape[0]):
        if not math.isfinite(qvel[k]):
            return True
    return False


@njit(cache=True)
def observe(ii: np.ndarray, pp: np.ndarray, views: tuple, table: np.ndarray, row: int, time: float,
            noise: np.ndarray, use_noise: bool, h: np.ndarray, obs: np.ndarray) -> float:
    """Measured wrenches into ``h`` (6n, noise-free) and the observation into ``obs`` (float32).

    ``noise`` (6n): standard-normal draws (used when ``use_noise``); returns the wall force (N, z).
    """
    qpos, qvel, _xf, _ct, sd, _sxpos, sxmat, xpos, xquat, xmat, _w = views
    n = ii[I_N]
    oq, od = ii[I_OBJ_QPOS], ii[I_OBJ_DOF]
    o = ii[I_OBS:I_OBS + 16]
    ee_wrenches_into(sd, sxmat, ii[ii[I_FT]:ii[I_FT] + 6 * n].reshape(n, 6), ii[ii[I_ARM_SITES]:ii[I_ARM_SITES] + n],
                     h)
    f_ext = wall_force_value(qpos[oq + 2], qvel[od + 2], pp[P_RADIUS], pp[P_WALL_Z], pp[P_WALL_S], pp[P_WALL_B],
                             pp[P_WALL_EXP], pp[P_WALL_LAMBDA], ii[I_WALL_ON] != 0, ii[I_WALL_LINEAR] != 0)
    if ii[I_IDEAL] != 0:
        eb, ed = ii[I_EE_BODIES], ii[I_EE_DOF]
        for i in range(n):
            b = ii[eb + i]
            dof = ii[ed + i]
            w0, w1, w2 = qvel[dof + 3], qvel[dof + 4], qvel[dof + 5]
            for k in range(3):
                obs[o[4] + 6 * i + k] = qvel[dof + k]
            if ii[I_SAME_INSTANT] != 0:  # qpos/qvel's instant, as the object's pose and twist below
                adr = ii[ii[I_EE_QPOS] + i]
                for k in range(3):
                    obs[o[2] + 3 * i + k] = qpos[adr + k]
                for k in range(4):
                    obs[o[3] + 4 * i + k] = qpos[adr + 3 + k]
                er = quat_to_rot(qpos[adr + 3:adr + 7])
                for k in range(3):
                    obs[o[4] + 6 * i + 3 + k] = er[3 * k] * w0 + er[3 * k + 1] * w1 + er[3 * k + 2] * w2
            else:  # the v0 observation: pose of the last mj_forward (one step older than qpos after mj_step)
                for k in range(3):
                    obs[o[2] + 3 * i + k] = xpos[b, k]
                for k in range(4):
                    obs[o[3] + 4 * i + k] = xquat[b, k]
                rm = xmat[b]
                for k in range(3):
                    obs[o[4] + 6 * i + 3 + k] = rm[3 * k] * w0 + rm[3 * k + 1] * w1 + rm[3 * k + 2] * w2
    else:
        aq, ad = ii[I_ARM_QPOS], ii[I_ARM_DOF]
        for k in range(ii[I_NU]):
            obs[o[0] + k] = qpos[ii[aq + k]]
            obs[o[1] + k] = qvel[ii[ad + k]]
    nu = ii[I_NU]
    bias = pp[P_ARRAYS + nu:P_ARRAYS + nu + 6 * n]
    std = pp[P_ARRAYS + nu + 6 * n:P_ARRAYS + nu + 12 * n]
    for k in range(6 * n):
        w = h[k] + bias[k]
        if use_noise:
            w = w + noise[k] * std[k]
        obs[o[5] + k] = w
    for k in range(3):
        obs[o[6] + k] = qpos[oq + k]
    for k in range(4):
        obs[o[7] + k] = qpos[oq + 3 + k]
    rm = quat_to_rot(qpos[oq + 3:oq + 7])  # qpos/qvel's instant (xmat is one step older)
    w0, w1, w2 = qvel[od + 3], qvel[od + 4], qvel[od + 5]
    for k in range(3):
        obs[o[8] + k] = qvel[od + k]
        obs[o[9] + k] = rm[3 * k] * w0 + rm[3 * k + 1] * w1 + rm[3 * k + 2] * w2
    obs[o[10]] = 0.0
    obs[o[10] + 1] = 0.0
    obs[o[10] + 2] = f_ext
    # ref_pos .. ref_contact_force are the table's first 27 + 6n columns, contiguous in the observation.
    start = o[11]
    for k in range(T_H + 6 * n + 3):
        obs[start + k] = table[row, k]
    obs[start + T_H + 6 * n + 3] = time
    return f_ext


@njit(cache=True)
def step_info(ii: np.ndarray, pp: np.ndarray, views: tuple, table: np.ndarray, row: int, row_d: int,
              h: np.ndarray, f_ext: float, act: np.ndarray, info: np.ndarray, work: tuple) -> bool:
    """The step's info scalars/vectors into ``info`` (see the ``K_*`` constants); returns terminated
    (without the divergence flag, which the caller adds). ``work``: scratch (grasp vectors (n, 3),
    :func:`internal_wrench_into`'s (6, 8)), overwritten.

    Same-instant pairing: the internal wrench is that of the sensor instant (after mj_step: t_k,
    sensors, site and body positions), paired with the desired one of reference row ``row_d`` (the
    sensor instant's); pose errors and contact force are those of qpos's instant, row ``row``."""
    qpos, _qv, _xf, _ct, _sd, sxpos, sxmat, xpos, _xq, _xm, _w = views
    n = ii[I_N]
    oq, ob = ii[I_OBJ_QPOS], ii[I_OBJ_BODY]
    arm_sites = ii[ii[I_ARM_SITES]:ii[I_ARM_SITES] + n]
    obj_sites = ii[ii[I_OBJ_SITES]:ii[I_OBJ_SITES] + n]
    r_work, solve_work = work
    for i in range(n):
        for k in range(3):
            r_work[i, k] = sxpos[arm_sites[i], k] - xpos[ob, k]
    h_int = info[K_VECTORS:K_VECTORS + 6 * n]
    internal_wrench_into(h, r_work, solve_work, h_int)
    h_d = info[K_VECTORS + 6 * n:K_VECTORS + 12 * n]
    for k in range(6 * n):
        h_d[k] = table[row_d, T_H + k]
    fc = info[K_VECTORS + 12 * n:K_VECTORS + 12 * n + 3]
    for k in range(3):
        fc[k] = table[row, T_H + 6 * n + k]
    pos_err = norm3(table[row, T_P] - qpos[oq], table[row, T_P + 1] - qpos[oq + 1],
                    table[row, T_P + 2] - qpos[oq + 2])
    rot_err = orientation_error_norm(quat_to_rot(qpos[oq + 3:oq + 7]), table[row, T_R:T_R + 9])
    fv = info[K_VECTORS + 12 * n + 3:K_VECTORS + 12 * n + 6]  # the contact force [0, 0, f_ext] (N)
    fv[0] = 0.0
    fv[1] = 0.0
    fv[2] = f_ext
    reward_terms_into(pp[P_W_INT], pp[P_W_CONTACT], pp[P_W_POSE], pp[P_W_EFFORT], pp[P_MOMENT_SCALE],
                      pp[P_ROT_SCALE], pp[P_SQUARED] != 0.0, h_int, h_d, fv, fc, pos_err, rot_err, act,
                      info[K_TERMS:K_TERMS + 4])
    s = 0.0
    for k in range(4):
        s += info[K_TERMS + k]
    info[K_REWARD] = s
    dp, dr = grasp_drift_max(sxpos, sxmat, arm_sites, obj_sites)
    info[K_POS_ERR], info[K_ROT_ERR], info[K_DRIFT_POS], info[K_DRIFT_ROT] = pos_err, rot_err, dp, dr
    info[K_CONTACT] = f_ext
    dmg = damage_value(h_int, pp[P_MAX_F], pp[P_MAX_M])
    info[K_DAMAGE] = 1.0 if dmg else 0.0
    nu = ii[I_NU]
    scale = pp[P_ARRAYS:P_ARRAYS + nu]
    tq = info[K_VECTORS + 12 * n + 6:K_VECTORS + 12 * n + 6 + nu]
    for k in range(nu):
        tq[k] = act[k] * scale[k]
    return dmg or pos_err > pp[P_MAX_POS] or rot_err > pp[P_MAX_ROT]


def pack_ints(physics: CoopPhysics, obs_slices: Mapping[str, slice], same_instant: bool = True) -> np.ndarray:
    """The int64 array ``ii`` of a :class:`coop_envs.physics.CoopPhysics` and an observation layout;
    ``same_instant``: ideal EE poses of qpos's instant (see :data:`I_SAME_INSTANT`)."""
    ph = physics
    m = ph.model
    n = ph.n_arms
    wall = ph.scene.wall
    header = np.full(I_HEADER, -1, dtype=np.int64)
    header[I_N], header[I_IDEAL] = n, int(ph.ideal)
    header[I_OBJ_QPOS], header[I_OBJ_DOF] = ph.object_qpos.start, ph.object_dof.start
    header[I_OBJ_BODY], header[I_NQ], header[I_NV] = ph.object_body, m.nq, m.nv
    header[I_WARN:I_WARN + 3] = DIVERGENCE_WARNINGS
    header[I_WALL_ON], header[I_WALL_LINEAR] = int(wall.enabled), int(wall.model == "linear")
    header[I_NU] = 6 * n if ph.ideal else ph.arm_qpos.size
    header[I_SAME_INSTANT] = int(same_instant)
    for k, name in enumerate(OBS_PARTS):
        if name in obs_slices:
            header[I_OBS + k] = obs_slices[name].start
    if ph.ideal:
        ee_bodies = np.asarray(ph.ee_bodies, dtype=np.int64)
        ee_dof = np.array([m.jnt_dofadr[m.body_jntadr[b]] for b in ee_bodies], dtype=np.int64)
        ee_qpos = np.array([m.jnt_qposadr[m.body_jntadr[b]] for b in ee_bodies], dtype=np.int64)
    else:
        ee_bodies = ee_dof = ee_qpos = np.zeros(0, dtype=np.int64)
    tables = [
        (I_ARM_QPOS, np.asarray(ph.arm_qpos, dtype=np.int64).ravel()),
        (I_ARM_DOF, np.asarray(ph.arm_dof, dtype=np.int64).ravel()),
        (I_FT, ph.ft_index.ravel()),
        (I_ARM_SITES, np.asarray(ph.arm_sites, dtype=np.int64)),
        (I_OBJ_SITES, np.asarray(ph.object_sites, dtype=np.int64)),
        (I_EE_BODIES, ee_bodies),
        (I_EE_DOF, ee_dof),
        (I_EE_QPOS, ee_qpos),
    ]
    parts = [header]
    offset = I_HEADER
    for slot, arr in tables:
        header[slot] = offset
        parts.append(arr)
        offset += arr.size
    return np.concatenate(parts)


def pack_floats(wall: WallParams, radius: float, limits: TerminationLimits, weights: RewardWeights,
                action_scale: np.ndarray,
                bias: np.ndarray, noise_std: np.ndarray) -> np.ndarray:
    """The float64 array ``pp``: wall model (WallParams), sphere radius (m), TerminationLimits,
    RewardWeights, then action scale (nu), wrench bias and white-noise std (6n each)."""
    w, lim, rw = wall, limits, weights
    head = [w.position, w.stiffness, w.damping, w.hc_exponent, w.hc_lambda, radius,
            lim.max_internal_force, lim.max_internal_moment, lim.max_position_error,
            lim.max_rotation_error,
            rw.internal_wrench, rw.contact_force, rw.pose, rw.effort, rw.moment_scale,
            rw.rotation_scale, float(rw.squared)]
    return np.concatenate([np.array(head, dtype=float), action_scale, bias, noise_std])


@njit(cache=True)
def post_step(ii: np.ndarray, pp: np.ndarray, views: tuple, backup: tuple, table: np.ndarray, row: int,
              row_d: int, time: float, check: bool, noise: np.ndarray, use_noise: bool, h: np.ndarray, obs: np.ndarray,
              act: np.ndarray, info: np.ndarray, work: tuple) -> int:
    """After mj_step: if ``check`` and the step diverged, return 1 and compute nothing (the caller
    restores the state and calls again with ``check=False``); else the observation (:func:`observe`)
    and info (:func:`step_info`) at reference rows ``row`` (qpos's instant) and ``row_d`` (the
    sensors' instant); returns 2 if terminated (damage, pose error), else 0. ``work``: see :func:`step_info`."""
    if check and diverged(ii, views, backup):
        return 1
    f_ext = observe(ii, pp, views, table, row, time, noise, use_noise, h, obs)
    return 2 if step_info(ii, pp, views, table, row, row_d, h, f_ext, act, info, work) else 0


@njit(cache=True)
def step_once(step_addr: int, m_addr: int, d_addr: int, action: np.ndarray, ii: np.ndarray, pp: np.ndarray,
              views: tuple, backup: tuple, table: np.ndarray, row: int, noise: np.ndarray, use_noise: bool,
              h: np.ndarray, obs: np.ndarray, act: np.ndarray, info: np.ndarray, work: tuple) -> tuple[int, int]:
    """One physics step in one call: :func:`pre_step`, ``mj_step`` (through its address,
    :mod:`coop_envs.mjcall`) and :func:`post_step` at reference row ``row + 1`` (sensors at ``row``),
    the time from the reference table. Returns (clipped, code): clipped = -1 (nothing done) for a
    non-finite action; code as :func:`post_step`'s (1: diverged, left to the caller's restore)."""
    clipped = pre_step(action, ii, pp, views, table, row, act, backup)
    if clipped < 0:
        return clipped, 0
    call_mj_step(step_addr, m_addr, d_addr)
    time = table[row + 1, T_H + 6 * ii[I_N] + 9]
    return clipped, post_step(ii, pp, views, backup, table, row + 1, row, time, True, noise, use_noise, h, obs, act,
                              info, work)


@njit(cache=True)
def accumulate_terms(weights: np.ndarray, info: np.ndarray, effort_action: np.ndarray, n: int, sums: np.ndarray,
                     terms: np.ndarray) -> float:
    """Reward terms of the step in ``info`` with ``weights`` (RewardWeights field order, ``squared`` as
    1.0 / 0.0) and the effort on ``effort_action``, into ``terms`` (4) and added to ``sums`` (4); returns
    their sum."""
    v = K_VECTORS
    reward_terms_into(weights[0], weights[1], weights[2], weights[3], weights[4], weights[5], weights[6] != 0.0,
                      info[v:v + 6 * n], info[v + 6 * n:v + 12 * n], info[v + 12 * n + 3:v + 12 * n + 6],
                      info[v + 12 * n:v + 12 * n + 3], info[K_POS_ERR], info[K_ROT_ERR], effort_action, terms)
    s = 0.0
    for j in range(4):
        sums[j] += terms[j]
        s += terms[j]
    return s


@njit(cache=True)
def jt_wrench_into(jac: np.ndarray, wrench: np.ndarray, limit: np.ndarray, out: np.ndarray) -> None:
    """Normalised joint torques J_i^T w_i / limit of EE wrenches ``wrench`` (6n,) [N; N m], Jacobians
    ``jac`` (n, 6, nj), into ``out`` (n nj,)."""
    n, nj = jac.shape[0], jac.shape[2]
    for i in range(n):
        for j in range(nj):
            s = 0.0
            for r in range(6):
                s += jac[i, r, j] * wrench[6 * i + r]
            out[nj * i + j] = s / limit[nj * i + j]


@njit(cache=True)
def delay_measured(obs: np.ndarray, measured: np.ndarray, buf: np.ndarray, pos: int) -> int:
    """The measured parts of ``obs`` (indices ``measured``) replaced by the ring buffer's oldest entry,
    which takes the current ones (sensor delay of ``buf.shape[0]`` steps); returns the next position.

    The compiled twin of ``CoopImpedanceEnv._delay_measured`` after the first step (the buffer is
    filled at reset in Python)."""
    for j in range(measured.shape[0]):
        current = np.float64(obs[measured[j]])
        obs[measured[j]] = buf[pos, j]
        buf[pos, j] = current
    return (pos + 1) % buf.shape[0]


mjcall.cache_depends_on(step_once, mjcall)


# --- an env's packed settings and buffers (CoopImpedanceEnv) ---
def build_env_buffers(env: CoopImpedanceEnv) -> None:
    """Pack the physics, task and noise settings for :mod:`coop_envs.core` and allocate its buffers."""
    n, ph, noise = env.n_arms, env.physics, env.sensor_noise
    env._views = ph.views()
    env._backup = ph.backups()
    env._ii = pack_ints(ph, env.obs_layout.slices, env.same_instant_ee)
    std = np.tile(np.array([noise.force_std] * 3 + [noise.torque_std] * 3), n)
    env._white_noise = bool(noise.force_std > 0 or noise.torque_std > 0)
    env._mocap_noise = bool(noise.mocap_position_std > 0 or noise.mocap_rotation_std > 0)
    env._pp = pack_floats(env.scene.wall, env.scene.object.radius, env.limits, env.reward_weights,
                                env.action_scale, env._bias, std)
    nu = env.action_scale.size
    env._bias_slot = slice(P_ARRAYS + nu, P_ARRAYS + nu + 6 * n)
    env._obs32 = np.zeros(env.obs_layout.size, np.float32)
    env._act = np.zeros(nu)
    env._h = np.zeros(6 * n)
    env._noise = np.zeros(6 * n)
    env._info_buf = np.zeros(K_VECTORS + 12 * n + 6 + nu)
    env._work = (np.zeros((n, 3)), np.zeros((6, 8)))  # step_info's scratch
    env._table = np.zeros((1, 34 + 6 * n))
    env._row = 0
