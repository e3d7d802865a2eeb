"""The cascade controller's whole 1 kHz step as ONE Numba-compiled function (spec controllers.md §1-3).

:func:`controller_step` takes the observation, the controller's state and parameters (tuples of
preallocated arrays, :class:`KernelState` / :class:`KernelParams`), the modulation inputs and the
output torque buffer, and computes, without allocating and without np.linalg:

1. the controller's arm model at the measured q, qd (:mod:`coop_envs.chain`: EE pose, J, J_dot qd,
   link inertias; M when the internal loop re-tunes);
2. the internal wrench h_I = (I - G^+ G) h (T3.43) from the measured wrenches, optionally low-passed;
3. the object impedance (T5.1/T5.14): x_oc -> x_od; the desired contact force from the controller's
   wall model (``model``), the load cell (``measured``), or the model plus a bounded integral
   correction of the commanded-minus-measured force (``corrected``);
4. the desired EE trajectories x_id through the rigid grasp;
5. the internal-force impedance (T3.33): x_id -> x_ir, with D_i, S_i, B_i constant in the hand frame
   (default), frozen in world axes at q_i0 (thesis-literal) or re-tuned from Lambda_i(q) every step;
6. task-space inverse dynamics (T3.18/T3.19) to the joint accelerations, with the damped inverse of
   J near singularities, and RNEA: tau = M qdd + C qd + g + J^T h_ff (+ the torque residual), h_ff the
   measured wrenches or, with IP_FEEDFORWARD, parts of them replaced by desired ones;
7. the integration of the loop states and of the cascade_pi set-point adaptation.

Small-matrix maths is scalar: 3-vectors and 3x3 matrices are tuples (row-major), 6x6 systems are
solved by Cholesky/LU on preallocated scratch. Conventions: world axes, SI units; wrenches
[force; moment] that the EEs exert on the object; rotation matrices body-to-world.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from coop_envs.baselines.linalg import (
    cholesky,
    cholesky_solve,
    inverse_task_inertia,
    lu_factor,
    lu_solve,
    matvec6,
    spd_inverse,
)
from coop_envs.baselines.nullspace import NullspaceWork, nullspace_qdd, nullspace_work
from numba import njit
from numpy.typing import NDArray

from coop_envs.chain import (
    Chain,
    ChainWork,
    chain_crba,
    chain_fk,
    chain_jacobian,
    chain_link_inertias,
    chain_rnea,
    chain_velocities,
    chain_work,
)

Array = NDArray[np.float64]

# --- Integer parameters (KernelParams.ip): observation offsets and switches. ---
IP_N, IP_NJ = 0, 1
IP_Q, IP_QD, IP_WRENCH, IP_OBJ_POS, IP_OBJ_QUAT, IP_CONTACT = 2, 3, 4, 5, 6, 7
IP_REF_POS, IP_REF_ROT, IP_REF_VEL, IP_REF_ANGVEL, IP_REF_ACC, IP_REF_ANGACC = 8, 9, 10, 11, 12, 13
IP_REF_HINT, IP_REF_CONTACT = 14, 15
IP_OBJECT_ON, IP_FORM, IP_INTERNAL_ON, IP_FRAME, IP_LOG = 16, 17, 18, 19, 20  # IP_LOG: log-map orientation error
# IP_FLOOR_GRASP: the joint-space floor's answer to a rigid-body error of the held object made dynamically
# consistent (_consistent_floor, after every arm's torques are known; MotionLoopConfig.joint_floor_consistent):
# 0 off, 1 its stiffness's, 2 its stiffness's and damping's.
IP_FLOOR_GRASP = 21
# IP_FEEDFORWARD: the wrench h_ff fed forward as J^T h_ff (MotionLoopConfig.wrench_feedforward), bits: 0 = the
# measured wrenches (T3.19); FF_DESIRED_INTERNAL: their internal part replaced by the desired internal wrench;
# FF_DESIRED_CONTACT: the measured contact force in their net part replaced by the object loop's desired one.
IP_FEEDFORWARD = 22
IP_SIZE = 23
FF_DESIRED_INTERNAL, FF_DESIRED_CONTACT = 1, 2
FORM_MODEL, FORM_MEASURED, FORM_CORRECTED = 0, 1, 2
FRAME_HAND, FRAME_WORLD, FRAME_RETUNE = 0, 1, 2

# --- Float parameters (KernelParams.fp). ---
FP_WALL_Z, FP_RADIUS, FP_S_ENV, FP_B_ENV, FP_DT, FP_ALPHA, FP_SING_DET, FP_LAM2 = 0, 1, 2, 3, 4, 5, 6, 7
FP_SCALE, FP_KC, FP_CMAX, FP_KI_INT, FP_KI_FORCE, FP_ZBOUND = 8, 9, 10, 11, 12, 13
FP_FRIC_B, FP_FRIC_C, FP_FRIC_EPS = 14, 15, 16  # model joint friction b [N m s/rad], c [N m], eps [rad/s]
# Online friction identification (FrictionIdentificationConfig): RLS forgetting (0 = off), P(0) scale,
# dead zones and bounds of the compensated (b, c); dead zone and bound of the compensated link-mass
# factor - 1 (bound 0 = not compensated), the RLS information 1 / P a joint needs to take part in it
# [(N m)^2] and how many joints must take part.
FP_FID_LAM, FP_FID_P0, FP_FID_DB, FP_FID_DC, FP_FID_BMAX, FP_FID_CMAX = 17, 18, 19, 20, 21, 22
FP_FID_DM, FP_FID_MMAX, FP_FID_MINFO, FP_FID_MJOINTS = 23, 24, 25, 26
# Joint-space stiffness/damping floor [N m/rad, N m s/rad] of the motion loop and the internal loop's
# reference bound [m, rad] (0 = unbounded) (MotionLoopConfig.joint_floor, InternalLoopConfig.reference_bound).
FP_JK, FP_JD, FP_RB_T, FP_RB_R = 27, 28, 29, 30
# FF_DESIRED_CONTACT's split: the per-step factor of the low-pass whose output is distributed statically (by G^+),
# the rest dynamically consistently (0: all of it consistently) (MotionLoopConfig.contact_feedforward_split_hz).
FP_FF_ALPHA = 31
FP_SIZE = 32

# --- Rows of KernelParams.g6 (diagonals of 6x6 gains). ---
G_KP, G_KV, G_SEL, G_SO, G_BO, G_DOINV, G_S0, G_B0 = 0, 1, 2, 3, 4, 5, 6, 7

# --- Integer state (KernelState.ist). ---
IS_INIT, IS_SINGULAR, IS_FID_PREV = 0, 1, 2  # IS_FID_PREV: the identification holds a previous step

# --- Trajectory slots of KernelState (p, r, v, w, a, dw): x_oc, x_od, then x_id and x_ir per arm. ---
SLOT_OC, SLOT_OD = 0, 1


@njit(cache=True, inline="always")
def slot_id(i: int) -> int:
    """Slot of x_id of arm i."""
    return 2 + i


# The kernel's arrays live in a few flat buffers (one argument each: a Python call unboxes 5 arrays,
# not 60); params.tab holds each field's (offset, d0, d1, d2, d3) in its buffer, and the kernel
# rebuilds the views below (no allocation) on every call; the fused loop (baselines/fused.py) rebuilds
# them once per call of many steps and runs step_unpacked on them.
# The arm model's arrays are coop_envs.chain's Chain (params, stacked over arms) and ChainWork (state,
# fields prefixed "w", stacked over arms); the null-space work is NullspaceWork's (prefixed "ns_").
CHAIN_WORK_FIELDS = tuple("w" + f for f in ChainWork._fields)
NULLSPACE_FIELDS = tuple("ns_" + f for f in NullspaceWork._fields)
STATE_FIELDS = (
    "ob", "tp", "tr", "tv", "tw", "ta", "tdw", "grasp_r", "grasp_rot", "r0", "dinv", "bimp", "simp",
    "hint", "hfilt", "hoff", "hmeas", "gram", "sc", "p", "r", "jac", "jdq", "qdd", "mm", "sm", "sv",
    *CHAIN_WORK_FIELDS, "qpost", *NULLSPACE_FIELDS, "fid_th", "fid_p", "fid_qd", "fid_tau", "fid_v",
    "fid_m", "fid_mass", "floor_m", "ffc",
)
PARAM_FIELDS = ("fp", "g6", *Chain._fields, "nskp", "nskd")


def state_shapes(n: int, nj: int, obs_size: int) -> dict[str, tuple[int, ...]]:
    """Shapes of the float state fields for n arms of nj joints (see KernelState)."""
    k, s = max(6, nj), 2 + 2 * n
    work = {f: (n, *a.shape) for f, a in zip(CHAIN_WORK_FIELDS, chain_work(nj), strict=True)}
    ns = {f: a.shape for f, a in zip(NULLSPACE_FIELDS, nullspace_work(nj), strict=True)}
    return {
        "ob": (obs_size,), "tp": (s, 3), "tr": (s, 3, 3), "tv": (s, 3), "tw": (s, 3), "ta": (s, 3),
        "tdw": (s, 3), "grasp_r": (n, 3), "grasp_rot": (n, 3, 3), "r0": (n, 3, 3), "dinv": (n, 6, 6),
        "bimp": (n, 6, 6), "simp": (n, 6, 6), "hint": (n, 6), "hfilt": (n, 6), "hoff": (n, 6),
        "hmeas": (n, 6), "gram": (6, 6), "sc": (2,), "p": (n, 3), "r": (n, 3, 3), "jac": (n, 6, nj),
        "jdq": (n, 6), "qdd": (n, nj), "mm": (n, nj, nj), "sm": (6, k, k), "sv": (12, k),
        **work, "qpost": (n, nj), **ns,
        "fid_th": (3,), "fid_p": (3, 3), "fid_qd": (n, nj), "fid_tau": (n, nj), "fid_v": (2, nj),
        "fid_m": (2, nj), "fid_mass": (1,), "floor_m": (n, 2, 6, 6), "ffc": (1,),
    }


def pack(shapes: dict[str, tuple[int, ...]], tab: NDArray[np.int64], row0: int) -> tuple[Array, dict[str, Array]]:
    """A zeroed flat buffer holding the fields ``shapes`` (in order), their rows tab[row0 + k] =
    (offset, d0, d1, d2, d3) and numpy views of them (sharing the buffer)."""
    sizes = [int(np.prod(sh)) for sh in shapes.values()]
    buf = np.zeros(sum(sizes))
    views, off = {}, 0
    for k, ((name, sh), size) in enumerate(zip(shapes.items(), sizes, strict=True)):
        tab[row0 + k, 0] = off
        tab[row0 + k, 1 : 1 + len(sh)] = sh
        views[name] = buf[off : off + size].reshape(sh)
        off += size
    return buf, views


N_ROWS = len(STATE_FIELDS) + len(PARAM_FIELDS)


class KernelParams(NamedTuple):
    """Constant parameters (views of params' buffer), n arms of nj joints."""

    ip: NDArray[np.int64]  # IP_* entries
    fp: Array  # FP_* entries
    g6: Array  # (8, 6) diagonals G_*
    chain: Chain  # the controller's arm model, each array stacked over arms (leading axis n)
    nskp: Array  # (nj,) null-space posture K_p [1/s^2] (redundant arms)
    nskd: Array  # (nj,) null-space posture K_d [1/s]


class KernelState(NamedTuple):
    """Mutable state and scratch (views of state's buffers), n arms of nj joints, K = max(6, nj)."""

    ist: NDArray[np.int64]  # IS_* entries
    piv: NDArray[np.int64]  # (K,) LU pivots
    ob: Array  # the observation as float64
    tp: Array  # (2 + 2n, 3) positions of the trajectory slots [m]
    tr: Array  # (2 + 2n, 3, 3) rotations
    tv: Array  # (2 + 2n, 3) velocities [m/s]
    tw: Array  # (2 + 2n, 3) angular velocities [rad/s]
    ta: Array  # (2 + 2n, 3) accelerations [m/s^2]
    tdw: Array  # (2 + 2n, 3) angular accelerations [rad/s^2]
    grasp_r: Array  # (n, 3) r_i^o, object frame [m]
    grasp_rot: Array  # (n, 3, 3) R_i^o
    r0: Array  # (n, 3, 3) R_i0, EE rotation at the first step (hand-frame impedance)
    dinv: Array  # (n, 6, 6) D_i^-1 (at q_i0, or at q when re-tuning)
    bimp: Array  # (n, 6, 6) B_i
    simp: Array  # (n, 6, 6) S_i
    hint: Array  # (n, 6) internal wrench h_I of this step, from the measured wrenches [N; N m]
    hfilt: Array  # (n, 6) its low-passed value (= hint with the filter off)
    hoff: Array  # (n, 6) cascade_pi offset of the desired internal wrench [N; N m]
    hmeas: Array  # (n, 6) scratch: the measured wrenches; then the adaptation's update
    gram: Array  # (6, 6) Cholesky factor of G G^T of this step
    sc: Array  # (2,) [force correction c (N), cascade_pi z set-point offset (m)]
    p: Array  # (n, 3) EE positions from the controller's model [m]
    r: Array  # (n, 3, 3) EE rotations
    jac: Array  # (n, 6, nj) EE Jacobians
    jdq: Array  # (n, 6) J_dot qd
    qdd: Array  # (n, nj) joint accelerations of the motion loop [rad/s^2]
    mm: Array  # (n, nj, nj) joint-space inertia
    sm: Array  # (6, K, K) scratch matrices
    sv: Array  # (12, K) scratch vectors
    work: ChainWork  # the arm model's work arrays, each stacked over arms (leading axis n)
    qpost: Array  # (n, nj) posture of the null-space PD: q at the first step (redundant arms)
    ns: NullspaceWork  # work arrays of the null-space resolution (redundant arms)
    fid_th: Array  # (3,) friction identification estimate [mass factor - 1 (-), b (N m s/rad), c (N m)]
    fid_p: Array  # (3, 3) its RLS covariance
    fid_qd: Array  # (n, nj) qd of the previous step [rad/s]
    fid_tau: Array  # (n, nj) the torques of the previous step [N m]
    fid_v: Array  # (2, nj) scratch: [RNEA at the measured acceleration, measured acceleration]
    fid_m: Array  # (2, nj) per-joint link-mass estimates (factor - 1) [-] and their RLS covariances
    fid_mass: Array  # (1,) the compensated link-mass error m [-] (updated with the estimates)
    floor_m: Array  # (n, 2, 6, 6) the consistent floor's Lambda_i and (J_i J_i^T)^-1 at the current step
    ffc: Array  # (1,) the low-passed contact-force replacement f_ff - f_meas of FF_DESIRED_CONTACT [N]


@njit(cache=True, inline="always")
def view1(buf: Array, tab: NDArray[np.int64], f: int) -> Array:
    """Field f of a packed buffer (see :func:`pack`) as a 1-D view; view2 .. view4 likewise."""
    o = tab[f, 0]
    return buf[o : o + tab[f, 1]]


@njit(cache=True, inline="always")
def view2(buf: Array, tab: NDArray[np.int64], f: int) -> Array:
    o, a, b = tab[f, 0], tab[f, 1], tab[f, 2]
    return buf[o : o + a * b].reshape((a, b))


@njit(cache=True, inline="always")
def view3(buf: Array, tab: NDArray[np.int64], f: int) -> Array:
    o, a, b, c = tab[f, 0], tab[f, 1], tab[f, 2], tab[f, 3]
    return buf[o : o + a * b * c].reshape((a, b, c))


@njit(cache=True, inline="always")
def view4(buf: Array, tab: NDArray[np.int64], f: int) -> Array:
    o, a, b, c, d = tab[f, 0], tab[f, 1], tab[f, 2], tab[f, 3], tab[f, 4]
    return buf[o : o + a * b * c * d].reshape((a, b, c, d))


@njit(cache=True)
def unpack(state: tuple, params: tuple) -> tuple[KernelState, KernelParams]:
    """The views of the packed (sf, si) state and (pf, ip, tab) params."""
    sf, si = state
    pf, ip, tab = params
    nj = ip[IP_NJ]
    k = max(6, nj)
    st = KernelState(
        si[:4], si[4 : 4 + k], view1(sf, tab, 0),
        view2(sf, tab, 1), view3(sf, tab, 2), view2(sf, tab, 3), view2(sf, tab, 4), view2(sf, tab, 5),
        view2(sf, tab, 6), view2(sf, tab, 7), view3(sf, tab, 8), view3(sf, tab, 9), view3(sf, tab, 10),
        view3(sf, tab, 11), view3(sf, tab, 12), view2(sf, tab, 13), view2(sf, tab, 14), view2(sf, tab, 15),
        view2(sf, tab, 16), view2(sf, tab, 17), view1(sf, tab, 18), view2(sf, tab, 19), view3(sf, tab, 20),
        view3(sf, tab, 21), view2(sf, tab, 22), view2(sf, tab, 23), view3(sf, tab, 24), view3(sf, tab, 25),
        view2(sf, tab, 26),
        ChainWork(view4(sf, tab, 27), view3(sf, tab, 28), view3(sf, tab, 29), view3(sf, tab, 30),
                  view3(sf, tab, 31), view3(sf, tab, 32), view3(sf, tab, 33), view3(sf, tab, 34),
                  view3(sf, tab, 35), view4(sf, tab, 36)),
        view2(sf, tab, 37),
        NullspaceWork(view2(sf, tab, 38), view2(sf, tab, 39), view2(sf, tab, 40), view2(sf, tab, 41),
                      view1(sf, tab, 42), view1(sf, tab, 43)),
        view1(sf, tab, 44), view2(sf, tab, 45), view2(sf, tab, 46), view2(sf, tab, 47), view2(sf, tab, 48),
        view2(sf, tab, 49), view1(sf, tab, 50), view4(sf, tab, 51), view1(sf, tab, 52),
    )
    q = 53  # first params row
    chain = Chain(view4(pf, tab, q + 2), view3(pf, tab, q + 3), view3(pf, tab, q + 4), view2(pf, tab, q + 5),
                  view3(pf, tab, q + 6), view4(pf, tab, q + 7), view2(pf, tab, q + 8), view3(pf, tab, q + 9),
                  view2(pf, tab, q + 10), view2(pf, tab, q + 11))
    prm = KernelParams(ip, view1(pf, tab, q), view2(pf, tab, q + 1), chain, view1(pf, tab, q + 12),
                       view1(pf, tab, q + 13))
    return st, prm


@njit(cache=True, inline="always")
def _chain(prm: KernelParams, i: int) -> Chain:
    """Arm i's chain."""
    c = prm.chain
    return Chain(c.plac_r[i], c.plac_p[i], c.axis[i], c.mass[i], c.com[i], c.inertia[i], c.armature[i], c.ee_r[i],
                 c.ee_p[i], c.gravity[i])


@njit(cache=True, inline="always")
def _work(st: KernelState, i: int) -> ChainWork:
    """Arm i's chain work arrays."""
    w = st.work
    return ChainWork(w.r[i], w.p[i], w.z[i], w.w[i], w.dw[i], w.a[i], w.f[i], w.n[i], w.c[i], w.iw[i])


# ----------------------------------------------------------------------------------------------
# 3-vectors and 3x3 matrices as tuples.
# ----------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _row(a: Array, i: int) -> tuple:
    return (a[i, 0], a[i, 1], a[i, 2])


@njit(cache=True, inline="always")
def _put(a: Array, i: int, v: tuple) -> None:
    a[i, 0], a[i, 1], a[i, 2] = v[0], v[1], v[2]


@njit(cache=True, inline="always")
def _mat(a: Array) -> tuple:
    return (a[0, 0], a[0, 1], a[0, 2], a[1, 0], a[1, 1], a[1, 2], a[2, 0], a[2, 1], a[2, 2])


@njit(cache=True, inline="always")
def _put_mat(a: Array, m: tuple) -> None:
    a[0, 0], a[0, 1], a[0, 2] = m[0], m[1], m[2]
    a[1, 0], a[1, 1], a[1, 2] = m[3], m[4], m[5]
    a[2, 0], a[2, 1], a[2, 2] = m[6], m[7], m[8]


@njit(cache=True, inline="always")
def add3(a: tuple, b: tuple) -> tuple:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(cache=True, inline="always")
def sub3(a: tuple, b: tuple) -> tuple:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True, inline="always")
def scale3(s: float, a: tuple) -> tuple:
    return (s * a[0], s * a[1], s * a[2])


@njit(cache=True, inline="always")
def cross3(a: tuple, b: tuple) -> tuple:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True, inline="always")
def mv3(m: tuple, v: tuple) -> tuple:
    """m v."""
    return (
        m[0] * v[0] + m[1] * v[1] + m[2] * v[2],
        m[3] * v[0] + m[4] * v[1] + m[5] * v[2],
        m[6] * v[0] + m[7] * v[1] + m[8] * v[2],
    )


@njit(cache=True, inline="always")
def mtv3(m: tuple, v: tuple) -> tuple:
    """m^T v."""
    return (
        m[0] * v[0] + m[3] * v[1] + m[6] * v[2],
        m[1] * v[0] + m[4] * v[1] + m[7] * v[2],
        m[2] * v[0] + m[5] * v[1] + m[8] * v[2],
    )


@njit(cache=True, inline="always")
def mm3(a: tuple, b: tuple) -> tuple:
    """a b."""
    return (
        a[0] * b[0] + a[1] * b[3] + a[2] * b[6], a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
        a[0] * b[2] + a[1] * b[5] + a[2] * b[8],
        a[3] * b[0] + a[4] * b[3] + a[5] * b[6], a[3] * b[1] + a[4] * b[4] + a[5] * b[7],
        a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
        a[6] * b[0] + a[7] * b[3] + a[8] * b[6], a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
        a[6] * b[2] + a[7] * b[5] + a[8] * b[8],
    )


@njit(cache=True, inline="always")
def mmt3(a: tuple, b: tuple) -> tuple:
    """a b^T."""
    return (
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2], a[0] * b[3] + a[1] * b[4] + a[2] * b[5],
        a[0] * b[6] + a[1] * b[7] + a[2] * b[8],
        a[3] * b[0] + a[4] * b[1] + a[5] * b[2], a[3] * b[3] + a[4] * b[4] + a[5] * b[5],
        a[3] * b[6] + a[4] * b[7] + a[5] * b[8],
        a[6] * b[0] + a[7] * b[1] + a[8] * b[2], a[6] * b[3] + a[7] * b[4] + a[8] * b[5],
        a[6] * b[6] + a[7] * b[7] + a[8] * b[8],
    )


@njit(cache=True, inline="always")
def mtm3(a: tuple, b: tuple) -> tuple:
    """a^T b."""
    return (
        a[0] * b[0] + a[3] * b[3] + a[6] * b[6], a[0] * b[1] + a[3] * b[4] + a[6] * b[7],
        a[0] * b[2] + a[3] * b[5] + a[6] * b[8],
        a[1] * b[0] + a[4] * b[3] + a[7] * b[6], a[1] * b[1] + a[4] * b[4] + a[7] * b[7],
        a[1] * b[2] + a[4] * b[5] + a[7] * b[8],
        a[2] * b[0] + a[5] * b[3] + a[8] * b[6], a[2] * b[1] + a[5] * b[4] + a[8] * b[7],
        a[2] * b[2] + a[5] * b[5] + a[8] * b[8],
    )


@njit(cache=True, inline="always")
def _half_trace_minus(m: tuple) -> tuple:
    t = 0.5 * (m[0] + m[4] + m[8])
    return (t - 0.5 * m[0], -0.5 * m[1], -0.5 * m[2], -0.5 * m[3], t - 0.5 * m[4], -0.5 * m[5],
            -0.5 * m[6], -0.5 * m[7], t - 0.5 * m[8])


@njit(cache=True)
def unit_quat_rot3(qw: float, qx: float, qy: float, qz: float) -> tuple:
    """Rotation matrix (row-major 9-tuple) of the quaternion [w, x, y, z], renormalised first."""
    qn = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw, qx, qy, qz = qw / qn, qx / qn, qy / qn, qz / qn
    return (1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw),
            2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw),
            2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy))


@njit(cache=True)
def orientation_error3(r_a: tuple, r_b: tuple) -> tuple:
    """e(R_a, R_b) = 1/2 vee(R_b R_a^T - R_a R_b^T) (T3.13)."""
    m = mmt3(r_b, r_a)
    return (0.5 * (m[7] - m[5]), 0.5 * (m[2] - m[6]), 0.5 * (m[3] - m[1]))


@njit(cache=True)
def error_jacobian3(r_a: tuple, r_b: tuple) -> tuple:
    """L(R_a, R_b) = 1/2 (tr(R_a R_b^T) I - R_a R_b^T) (T3.16)."""
    return _half_trace_minus(mmt3(r_a, r_b))


@njit(cache=True)
def error_jacobian_dot3(r_a: tuple, r_b: tuple, w_a: tuple, w_b: tuple) -> tuple:
    """d/dt L(R_a, R_b) for angular velocities w_a, w_b (world): half_trace_minus(S(w_a) M - M S(w_b))."""
    m = mmt3(r_a, r_b)
    # S(w_a) M: row i = w_a x (column j of M) ... written out per entry.
    sa = (0.0, -w_a[2], w_a[1], w_a[2], 0.0, -w_a[0], -w_a[1], w_a[0], 0.0)
    sb = (0.0, -w_b[2], w_b[1], w_b[2], 0.0, -w_b[0], -w_b[1], w_b[0], 0.0)
    x = mm3(sa, m)
    y = mm3(m, sb)
    return _half_trace_minus((x[0] - y[0], x[1] - y[1], x[2] - y[2], x[3] - y[3], x[4] - y[4], x[5] - y[5],
                              x[6] - y[6], x[7] - y[7], x[8] - y[8]))


@njit(cache=True)
def log_error3(r_a: tuple, r_b: tuple) -> tuple:
    """e = theta * axis of R_b R_a^T (world axes; the rotation vector, log map), valid for every angle
    theta in [0, pi]. From the unit quaternion of R_b R_a^T (Shepperd's method, scalar part >= 0)."""
    m = mmt3(r_b, r_a)
    tr = m[0] + m[4] + m[8]
    if tr >= m[0] and tr >= m[4] and tr >= m[8]:
        w = 0.5 * math.sqrt(max(1.0 + tr, 0.0))
        f = 0.25 / w
        x, y, z = f * (m[7] - m[5]), f * (m[2] - m[6]), f * (m[3] - m[1])
    elif m[0] >= m[4] and m[0] >= m[8]:
        x = 0.5 * math.sqrt(max(1.0 + 2.0 * m[0] - tr, 0.0))
        f = 0.25 / x
        w, y, z = f * (m[7] - m[5]), f * (m[1] + m[3]), f * (m[2] + m[6])
    elif m[4] >= m[8]:
        y = 0.5 * math.sqrt(max(1.0 + 2.0 * m[4] - tr, 0.0))
        f = 0.25 / y
        w, x, z = f * (m[2] - m[6]), f * (m[1] + m[3]), f * (m[5] + m[7])
    else:
        z = 0.5 * math.sqrt(max(1.0 + 2.0 * m[8] - tr, 0.0))
        f = 0.25 / z
        w, x, y = f * (m[3] - m[1]), f * (m[2] + m[6]), f * (m[5] + m[7])
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    sv = math.sqrt(x * x + y * y + z * z)
    # theta = 2 atan2(|v|, w); e = theta v / |v| (-> 2 v / w for small |v|).
    k = 2.0 * math.atan2(sv, w) / sv if sv > 1e-12 else 2.0 / w
    return (k * x, k * y, k * z)


@njit(cache=True, inline="always")
def _log_c(th: float) -> tuple:
    """(c, dc/dtheta) of J_r^-1(e) = I + S(e) / 2 + c S(e)^2, c = 1/theta^2 - cot(theta / 2) / (2 theta)."""
    if th < 0.05:  # series: c = 1/12 + theta^2/720 + theta^4/30240 + O(theta^6)
        t2 = th * th
        return 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0, th / 360.0 + t2 * th / 7560.0
    h = 0.5 * th
    cot = math.cos(h) / math.sin(h)
    csc2 = 1.0 + cot * cot
    return 1.0 / (th * th) - cot / (2.0 * th), -2.0 / (th * th * th) + cot / (2.0 * th * th) + csc2 / (4.0 * th)


@njit(cache=True, inline="always")
def _skew3(v: tuple) -> tuple:
    return (0.0, -v[2], v[1], v[2], 0.0, -v[0], -v[1], v[0], 0.0)


@njit(cache=True)
def log_jacobian3(e: tuple) -> tuple:
    """L = J_r^-1(e) for the log-map error e: d/dt e = L^T w_b - L w_a (L^T = J_l^-1(e)), the same form
    as the thesis's L of T3.16, so that every loop's equations keep their structure."""
    th = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    s = _skew3(e)
    return _log_jacobian(s, mm3(s, s), _log_c(th)[0])


@njit(cache=True, inline="always")
def _log_jacobian(s: tuple, s2: tuple, c: float) -> tuple:
    """:func:`log_jacobian3` from S(e), S(e)^2 and c(theta)."""
    return (1.0 + 0.5 * s[0] + c * s2[0], 0.5 * s[1] + c * s2[1], 0.5 * s[2] + c * s2[2],
            0.5 * s[3] + c * s2[3], 1.0 + 0.5 * s[4] + c * s2[4], 0.5 * s[5] + c * s2[5],
            0.5 * s[6] + c * s2[6], 0.5 * s[7] + c * s2[7], 1.0 + 0.5 * s[8] + c * s2[8])


@njit(cache=True, inline="always")
def _log_jacobian_dot(e: tuple, ed: tuple, th: float, c: float, dc: float, s: tuple, s2: tuple) -> tuple:
    """d/dt J_r^-1(e) along d/dt e = ed: S(ed) / 2 + c' theta_dot S(e)^2 + c (S(ed) S(e) + S(e) S(ed)),
    with theta = |e|, (c, c') = :func:`_log_c` (theta), S(e) and S(e)^2 those of :func:`log_jacobian3`."""
    thd = (e[0] * ed[0] + e[1] * ed[1] + e[2] * ed[2]) / th if th > 1e-12 else 0.0
    sd = _skew3(ed)
    a, b = mm3(sd, s), mm3(s, sd)
    k = dc * thd
    return (0.5 * sd[0] + k * s2[0] + c * (a[0] + b[0]), 0.5 * sd[1] + k * s2[1] + c * (a[1] + b[1]),
            0.5 * sd[2] + k * s2[2] + c * (a[2] + b[2]), 0.5 * sd[3] + k * s2[3] + c * (a[3] + b[3]),
            0.5 * sd[4] + k * s2[4] + c * (a[4] + b[4]), 0.5 * sd[5] + k * s2[5] + c * (a[5] + b[5]),
            0.5 * sd[6] + k * s2[6] + c * (a[6] + b[6]), 0.5 * sd[7] + k * s2[7] + c * (a[7] + b[7]),
            0.5 * sd[8] + k * s2[8] + c * (a[8] + b[8]))


@njit(cache=True, inline="always")
def orientation_terms(log: bool, r_a: tuple, r_b: tuple, w_a: tuple, w_b: tuple) -> tuple:
    """(e, L, L_dot, e_dot) of the orientation error from R_a to R_b with d/dt e = L^T w_b - L w_a:
    the log map (``log``, valid over [0, pi]) or the thesis's sin(theta) axis form (T3.13/T3.16,
    valid below pi/2). The log map's theta = |e|, c(theta), S(e) and S(e)^2 are computed once for
    L and L_dot (theta is not the log error's own 2 atan2(|v|, w), which can differ in the last bit)."""
    if log:
        e = log_error3(r_a, r_b)
        th = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        c, dc = _log_c(th)
        s = _skew3(e)
        s2 = mm3(s, s)
        lm = _log_jacobian(s, s2, c)
        ed = sub3(mtv3(lm, w_b), mv3(lm, w_a))
        return e, lm, _log_jacobian_dot(e, ed, th, c, dc, s, s2), ed
    lm = error_jacobian3(r_a, r_b)
    return (orientation_error3(r_a, r_b), lm, error_jacobian_dot3(r_a, r_b, w_a, w_b),
            sub3(mtv3(lm, w_b), mv3(lm, w_a)))


@njit(cache=True)
def solve3(m: tuple, b: tuple) -> tuple:
    """x with m x = b (Cramer's rule)."""
    c0 = m[4] * m[8] - m[5] * m[7]
    c1 = m[5] * m[6] - m[3] * m[8]
    c2 = m[3] * m[7] - m[4] * m[6]
    det = m[0] * c0 + m[1] * c1 + m[2] * c2
    x0 = b[0] * c0 + b[1] * (m[2] * m[7] - m[1] * m[8]) + b[2] * (m[1] * m[5] - m[2] * m[4])
    x1 = b[0] * c1 + b[1] * (m[0] * m[8] - m[2] * m[6]) + b[2] * (m[2] * m[3] - m[0] * m[5])
    x2 = b[0] * c2 + b[1] * (m[1] * m[6] - m[0] * m[7]) + b[2] * (m[0] * m[4] - m[1] * m[3])
    return (x0 / det, x1 / det, x2 / det)


@njit(cache=True)
def transpose3(m: tuple) -> tuple:
    return (m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8])


@njit(cache=True)
def rodrigues3(rv: tuple) -> tuple:
    """Rotation matrix of the rotation vector rv (rad)."""
    x, y, z = rv[0], rv[1], rv[2]
    th2 = x * x + y * y + z * z
    if th2 < 1e-16:
        s, c = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        s, c = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    return (1.0 - c * (y * y + z * z), c * x * y - s * z, c * x * z + s * y,
            c * x * y + s * z, 1.0 - c * (x * x + z * z), c * y * z - s * x,
            c * x * z - s * y, c * y * z + s * x, 1.0 - c * (x * x + y * y))


# ----------------------------------------------------------------------------------------------
# Controller pieces.
# ----------------------------------------------------------------------------------------------


@njit(cache=True)
def desired_ee(st: KernelState, n: int) -> None:
    """x_id of every arm from x_od through the rigid grasp (controllers.md §2)."""
    tp, tr, tv, tw, ta, tdw = st.tp, st.tr, st.tv, st.tw, st.ta, st.tdw
    p, rot, v = _row(tp, SLOT_OD), _mat(tr[SLOT_OD]), _row(tv, SLOT_OD)
    w, a, dw = _row(tw, SLOT_OD), _row(ta, SLOT_OD), _row(tdw, SLOT_OD)
    for i in range(n):
        s = slot_id(i)
        r = mv3(rot, _row(st.grasp_r, i))
        wxr = cross3(w, r)
        _put(tp, s, add3(p, r))
        _put_mat(tr[s], mm3(rot, _mat(st.grasp_rot[i])))
        _put(tv, s, add3(v, wxr))
        _put(tw, s, w)
        _put(ta, s, add3(add3(a, cross3(dw, r)), cross3(w, wxr)))
        _put(tdw, s, dw)


@njit(cache=True)
def _copy_slot(st: KernelState, dst: int, src: int) -> None:
    for k in range(3):
        st.tp[dst, k], st.tv[dst, k], st.tw[dst, k] = st.tp[src, k], st.tv[src, k], st.tw[src, k]
        st.ta[dst, k], st.tdw[dst, k] = st.ta[src, k], st.tdw[src, k]
        for m in range(3):
            st.tr[dst, k, m] = st.tr[src, k, m]


@njit(cache=True)
def _bound_reference(st: KernelState, sd: int, sr: int, bound_t: float, bound_r: float) -> None:
    """Anti-windup of the internal loop's reference x_ir (slot sr) about the desired x_id (slot sd): a
    deviation beyond bound_t [m] (position) or bound_r [rad] (rotation angle of R_ir R_id^T) is projected
    back onto the bound, and the relative velocity's outward component removed (0 = unbounded)."""
    if bound_t > 0.0:
        d = sub3(_row(st.tp, sr), _row(st.tp, sd))
        nd = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        if nd > bound_t:
            u = scale3(1.0 / nd, d)
            _put(st.tp, sr, add3(_row(st.tp, sd), scale3(bound_t, u)))
            rv = sub3(_row(st.tv, sr), _row(st.tv, sd))
            out = rv[0] * u[0] + rv[1] * u[1] + rv[2] * u[2]
            if out > 0.0:
                _put(st.tv, sr, sub3(_row(st.tv, sr), scale3(out, u)))
    if bound_r > 0.0:
        e = log_error3(_mat(st.tr[sd]), _mat(st.tr[sr]))
        th = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        if th > bound_r:
            u = scale3(1.0 / th, e)
            _put_mat(st.tr[sr], mm3(rodrigues3(scale3(bound_r, u)), _mat(st.tr[sd])))
            rw = sub3(_row(st.tw, sr), _row(st.tw, sd))
            out = rw[0] * u[0] + rw[1] * u[1] + rw[2] * u[2]
            if out > 0.0:
                _put(st.tw, sr, sub3(_row(st.tw, sr), scale3(out, u)))


@njit(cache=True)
def _integrate(st: KernelState, s: int, dt: float) -> None:
    """Semi-implicit Euler of slot s, exponential map for the rotation."""
    v = add3(_row(st.tv, s), scale3(dt, _row(st.ta, s)))
    w = add3(_row(st.tw, s), scale3(dt, _row(st.tdw, s)))
    _put(st.tv, s, v)
    _put(st.tw, s, w)
    _put(st.tp, s, add3(_row(st.tp, s), scale3(dt, v)))
    _put_mat(st.tr[s], mm3(rodrigues3(scale3(dt, w)), _mat(st.tr[s])))


@njit(cache=True)
def grasp_gram(p: Array, n: int, p_o: tuple, a: Array) -> None:
    """a = G G^T (6x6) for the grasp vectors r_i = p_i - p_o (T3.9), p (n, 3), then its Cholesky factor."""
    sr0 = sr1 = sr2 = 0.0
    q00 = q01 = q02 = q11 = q12 = q22 = 0.0
    for i in range(n):
        r0, r1, r2 = p[i, 0] - p_o[0], p[i, 1] - p_o[1], p[i, 2] - p_o[2]
        sr0 += r0
        sr1 += r1
        sr2 += r2
        rr = r0 * r0 + r1 * r1 + r2 * r2
        q00 += rr - r0 * r0
        q11 += rr - r1 * r1
        q22 += rr - r2 * r2
        q01 -= r0 * r1
        q02 -= r0 * r2
        q12 -= r1 * r2
    for i in range(6):
        for j in range(6):
            a[i, j] = 0.0
    fn = float(n)
    for k in range(3):
        a[k, k] = fn
        a[3 + k, 3 + k] = fn
    # Lower-left block sum S(r_i), upper-right its transpose; lower-right sum S S^T + n I.
    a[3, 1], a[3, 2], a[4, 0], a[4, 2], a[5, 0], a[5, 1] = -sr2, sr1, sr2, -sr0, -sr1, sr0
    for i in range(3):
        for j in range(3):
            a[j, 3 + i] = a[3 + i, j]
    a[3, 3] += q00
    a[4, 4] += q11
    a[5, 5] += q22
    a[3, 4] = a[4, 3] = q01
    a[3, 5] = a[5, 3] = q02
    a[4, 5] = a[5, 4] = q12
    cholesky(a, 6)


@njit(cache=True)
def _project_internal(st: KernelState, n: int, p_o: tuple, lf: Array, h: Array, out: Array, y: Array) -> None:
    """out = (I - G^+ G) h (T3.43), stacked (n, 6), with lf the Cholesky factor of G G^T; y: scratch (>= 6)."""
    for k in range(6):
        y[k] = 0.0
    for i in range(n):
        r = (st.p[i, 0] - p_o[0], st.p[i, 1] - p_o[1], st.p[i, 2] - p_o[2])
        f = _row(h, i)
        m = cross3(r, f)
        for k in range(3):
            y[k] += f[k]
            y[3 + k] += m[k] + h[i, 3 + k]
    cholesky_solve(lf, y, y, 6)
    ym = (y[3], y[4], y[5])
    for i in range(n):
        r = (st.p[i, 0] - p_o[0], st.p[i, 1] - p_o[1], st.p[i, 2] - p_o[2])
        rxm = cross3(r, ym)
        for k in range(3):
            out[i, k] = h[i, k] - y[k] + rxm[k]
            out[i, 3 + k] = h[i, 3 + k] - ym[k]


@njit(cache=True)
def _task_inertia_inverse(st: KernelState, i: int, nj: int, out: Array) -> None:
    """out = J M^-1 J^T (6x6, the inverse of Lambda_i, T4.14) of arm i at the current q (needs st.mm[i])."""
    inverse_task_inertia(st.jac[i], st.mm[i], nj, st.sm[0], st.sm[1], st.sv[11], out)


@njit(cache=True)
def _tune(st: KernelState, g6: Array, scale: float, a_inv: Array, dinv: Array, bimp: Array, simp: Array) -> None:
    """T4.14-T4.17 from a_inv = J M^-1 J^T (destroyed): D^-1 = a_inv / scale; Lambda = a_inv^-1 = Q Q^T,
    S = scale Q S_0 Q^T, B = 2 scale Q B_0 S_0^(1/2) Q^T."""
    q, col = st.sm[2], st.sv[11]
    for r in range(6):
        for c in range(6):
            dinv[r, c] = a_inv[r, c] / scale
    spd_inverse(a_inv, q, col, 6)  # q = Lambda, then its Cholesky factor
    cholesky(q, 6)  # strict upper triangle zeroed
    for r in range(6):
        for c in range(6):
            s_acc = b_acc = 0.0
            for m in range(min(r, c) + 1):
                s_acc += q[r, m] * g6[G_S0, m] * q[c, m]
                b_acc += q[r, m] * g6[G_B0, m] * math.sqrt(g6[G_S0, m]) * q[c, m]
            simp[r, c] = scale * s_acc
            bimp[r, c] = scale * 2.0 * b_acc


@njit(cache=True)
def controller_step(obs: Array, state: tuple, params: tuple, mod: Array, tau: Array) -> int:
    """One control step of the cascade: joint torques tau (n nj,) [N m] from the observation.

    obs: the env observation (float32 or float64, read as float64); state = (sf, si): float64 and
    int64 buffers, updated in place; params = (pf, ip, tab): constant float64 buffer, int64
    switches/offsets, int64 field table; mod: [d_pose (6) | d_h_int (6n) | gain_factors (4) |
    tau_res (n nj) | friction (2)] (see CascadeController.set_modulation). Returns 1 if a damped
    inverse of J was used, else 0.
    """
    st, prm = unpack(state, params)
    return step_unpacked(obs, st, prm, mod, tau)


@njit(cache=True, inline="always")
def step_unpacked(obs: Array, st: KernelState, prm: KernelParams, mod: Array, tau: Array) -> int:
    """:func:`controller_step` on the views of :func:`unpack`. Inlined into its callers, so that a
    compiled loop unpacks once per call rather than once per step (the ~50 views cost about 2 µs)."""
    ip, fp, g6 = prm.ip, prm.fp, prm.g6
    n, nj = ip[IP_N], ip[IP_NJ]
    ob = st.ob
    for k in range(ob.shape[0]):
        ob[k] = obs[k]
    first = st.ist[IS_INIT] == 0
    oq, oqd, owr = ip[IP_Q], ip[IP_QD], ip[IP_WRENCH]
    m_hint, m_gain, m_tau = 6, 6 + 6 * n, 10 + 6 * n
    g_env, g_so, g_bo, g_si = mod[m_gain], mod[m_gain + 1], mod[m_gain + 2], mod[m_gain + 3]
    retune = ip[IP_FRAME] == FRAME_RETUNE
    floor = fp[FP_JK] > 0.0 or fp[FP_JD] > 0.0
    floor_grasp = floor and ip[IP_FLOOR_GRASP] != 0  # the consistent floor needs M(q) every step
    ff_contact = (ip[IP_FEEDFORWARD] & FF_DESIRED_CONTACT) != 0  # and so does the consistent contact feedforward

    # 1. The controller's arm model at the measured state.
    for i in range(n):
        ch, wk = _chain(prm, i), _work(st, i)
        q, qd = ob[oq + i * nj : oq + (i + 1) * nj], ob[oqd + i * nj : oqd + (i + 1) * nj]
        chain_fk(ch, q, wk, st.p[i], st.r[i])
        chain_jacobian(wk, st.p[i], st.jac[i])
        chain_velocities(wk, qd, st.p[i], st.jdq[i])
        chain_link_inertias(ch, wk)
        if first or retune or nj != 6 or floor_grasp or ff_contact:
            chain_crba(ch, wk, st.mm[i])

    if first:
        # A new episode: the corrected form's c and the cascade_pi offsets start from zero (before
        # x_oc below reads the z offset).
        st.sc[0] = 0.0
        st.sc[1] = 0.0
        for i in range(n):
            for k in range(6):
                st.hoff[i, k] = 0.0
        st.ist[IS_FID_PREV] = 0
        for r in range(3):
            st.fid_th[r] = 0.0
            for c in range(3):
                st.fid_p[r, c] = fp[FP_FID_P0] if r == c else 0.0
        for a in range(nj):
            st.fid_m[0, a] = 0.0
            st.fid_m[1, a] = fp[FP_FID_P0]
        st.fid_mass[0] = 0.0
        st.ffc[0] = 0.0

    # Commanded object trajectory x_oc, with the set-point modulation and the cascade_pi z offset.
    o = ip[IP_REF_POS]
    _put(st.tp, SLOT_OC, (ob[o] + mod[0], ob[o + 1] + mod[1], ob[o + 2] + mod[2] + st.sc[1]))
    o = ip[IP_REF_ROT]
    rc_obs = (ob[o], ob[o + 1], ob[o + 2], ob[o + 3], ob[o + 4], ob[o + 5], ob[o + 6], ob[o + 7], ob[o + 8])
    if mod[3] != 0.0 or mod[4] != 0.0 or mod[5] != 0.0:
        rc_obs = mm3(rodrigues3((mod[3], mod[4], mod[5])), rc_obs)
    _put_mat(st.tr[SLOT_OC], rc_obs)
    for k in range(3):
        st.tv[SLOT_OC, k] = ob[ip[IP_REF_VEL] + k]
        st.tw[SLOT_OC, k] = ob[ip[IP_REF_ANGVEL] + k]
        st.ta[SLOT_OC, k] = ob[ip[IP_REF_ACC] + k]
        st.tdw[SLOT_OC, k] = ob[ip[IP_REF_ANGACC] + k]
    o = ip[IP_OBJ_POS]
    p_o = (ob[o], ob[o + 1], ob[o + 2])

    if first:
        # Grasp from FK and motion capture; x_od = x_oc; x_ir = x_id; tuning at q_i0 (T4.14-T4.17).
        o = ip[IP_OBJ_QUAT]
        r_o = unit_quat_rot3(ob[o], ob[o + 1], ob[o + 2], ob[o + 3])
        for i in range(n):
            _put(st.grasp_r, i, mtv3(r_o, sub3(_row(st.p, i), p_o)))
            _put_mat(st.grasp_rot[i], mtm3(r_o, _mat(st.r[i])))
            _put_mat(st.r0[i], _mat(st.r[i]))
            for a in range(nj):
                st.qpost[i, a] = ob[oq + i * nj + a]
            _task_inertia_inverse(st, i, nj, st.sm[5])
            _tune(st, g6, fp[FP_SCALE], st.sm[5], st.dinv[i], st.bimp[i], st.simp[i])
        _copy_slot(st, SLOT_OD, SLOT_OC)
        desired_ee(st, n)
        for i in range(n):
            _copy_slot(st, 2 + n + i, slot_id(i))
        st.ist[IS_INIT] = 1

    # 2. Internal wrench (T3.43) with r_i = p_i - p_o, and its low-pass.
    gram, h = st.gram, st.hmeas
    for i in range(n):
        for k in range(6):
            h[i, k] = ob[owr + 6 * i + k]
    grasp_gram(st.p, n, p_o, gram)
    _project_internal(st, n, p_o, gram, h, st.hint, st.sv[0])
    alpha = fp[FP_ALPHA]
    for i in range(n):
        for k in range(6):
            if first:
                st.hfilt[i, k] = st.hint[i, k]
            else:
                st.hfilt[i, k] += alpha * (st.hint[i, k] - st.hfilt[i, k])

    # 3. Object impedance (T5.1): accelerations of x_od.
    s_env, b_env = g_env * fp[FP_S_ENV], fp[FP_B_ENV]
    wall, radius = fp[FP_WALL_Z], fp[FP_RADIUS]
    pc, rc, vc, wc = _row(st.tp, SLOT_OC), _mat(st.tr[SLOT_OC]), _row(st.tv, SLOT_OC), _row(st.tw, SLOT_OC)
    pen_c = pc[2] + radius - wall
    f_c = s_env * pen_c + b_env * vc[2] if pen_c > 0.0 else 0.0
    f_meas = ob[ip[IP_CONTACT] + 2]
    form = ip[IP_FORM]
    log = ip[IP_LOG] != 0
    f_ff = f_c  # the contact force fed forward with FF_DESIRED_CONTACT: the object loop's f_d when it runs
    if ip[IP_OBJECT_ON] != 0:
        od_p, od_r, od_v, od_w = _row(st.tp, SLOT_OD), _mat(st.tr[SLOT_OD]), _row(st.tv, SLOT_OD), _row(st.tw, SLOT_OD)
        dxr, lm, ld, dvr = orientation_terms(log, od_r, rc, od_w, wc)
        dxp = sub3(pc, od_p)
        dvp = sub3(vc, od_v)
        if form == FORM_MEASURED:
            f_d = f_meas
        else:  # wall model at x_od (T5.12), plus the bounded correction c for "corrected"
            pen_d = od_p[2] + radius - wall
            f_d = s_env * pen_d + b_env * od_v[2] if pen_d > 0.0 else 0.0
            if form == FORM_CORRECTED:
                f_d += st.sc[0]
        f_ff = f_d
        df = f_c - f_d
        dd = st.sv[1]
        for k in range(3):
            dd[k] = g6[G_DOINV, k] * (g6[G_SEL, k] * df - g_bo * g6[G_BO, k] * dvp[k] - g_so * g6[G_SO, k] * dxp[k])
            dd[3 + k] = g6[G_DOINV, 3 + k] * (
                g6[G_SEL, 3 + k] * df - g_bo * g6[G_BO, 3 + k] * dvr[k] - g_so * g6[G_SO, 3 + k] * dxr[k]
            )
        for k in range(3):
            st.ta[SLOT_OD, k] = st.ta[SLOT_OC, k] - dd[k]
        # e = e(R_od, R_oc): e_dd = L_dot^T w_oc + L^T dw_oc - L_dot w_od - L dw_od, solved for dw_od.
        rhs = sub3(sub3(add3(mtv3(ld, wc), mtv3(lm, _row(st.tdw, SLOT_OC))), mv3(ld, od_w)), (dd[3], dd[4], dd[5]))
        _put(st.tdw, SLOT_OD, solve3(lm, rhs))
    else:
        _copy_slot(st, SLOT_OD, SLOT_OC)

    # 4. Desired EE trajectories.
    desired_ee(st, n)

    # 5-6. Internal-force impedance (T3.33) and task-space inverse dynamics (T3.18/T3.19) per arm.
    frame = ip[IP_FRAME]
    # Joint friction compensation b qd + c tanh(qd / eps): the model's (b, c), the modulation's and,
    # with the identification on, its estimate (updated here, frozen while contact is commanded).
    fric_b, fric_c = fp[FP_FRIC_B] + mod[m_tau + n * nj], fp[FP_FRIC_C] + mod[m_tau + n * nj + 1]
    identify = fp[FP_FID_LAM] > 0.0
    if identify:
        if st.ist[IS_FID_PREV] != 0 and ob[ip[IP_REF_CONTACT] + 2] <= 0.0:
            for i in range(n):
                qd_i, h_i = ob[oqd + i * nj : oqd + (i + 1) * nj], ob[owr + 6 * i : owr + 6 * i + 6]
                _identify_friction(prm, st, i, nj, qd_i, h_i)
            if fp[FP_FID_MMAX] > 0.0:
                st.fid_mass[0] = _mass_compensation(fp, st.fid_m, nj)
        st.ist[IS_FID_PREV] = 1
        fric_b += min(max(st.fid_th[1] - fp[FP_FID_DB], 0.0), fp[FP_FID_BMAX])
        fric_c += min(max(st.fid_th[2] - fp[FP_FID_DC], 0.0), fp[FP_FID_CMAX])
    fric = fric_b != 0.0 or fric_c != 0.0
    # Link-mass compensation (certainty equivalence on the regressor RNEA_model), in free motion and in
    # contact: the model's inverse dynamics times 1 + m (m of _mass_compensation, held with the estimates).
    mass = st.fid_mass[0]

    # The feedforward's contact-force replacement dw = [0, 0, f_ff - f_meas, 0, 0, 0] (object wrench; the wall's
    # normal force acts along z through the object's centre). Its low-passed part (st.ffc, FP_FF_ALPHA) is
    # distributed statically, arm i's share G_i^T (G G^T)^-1 dw_lp (st.sv[0]), which has no internal part; the rest
    # dynamically consistently, Lambda_i G_i^T a_o, a_o = (sum_j G_j Lambda_j G_j^T)^-1 (dw - dw_lp) (st.sv[1];
    # Lambda_i in st.floor_m[i, 0]), which accelerates every EE as one rigid body and so squeezes nothing.
    ffm = ip[IP_FEEDFORWARD]
    if ffm & FF_DESIRED_CONTACT:
        big, y, ys = st.sm[4], st.sv[1], st.sv[0]
        for r in range(6):
            y[r] = ys[r] = 0.0
            for c in range(6):
                big[r, c] = 0.0
        for i in range(n):
            lam = st.floor_m[i, 0]
            lam[:, :] = _arm_metric(st, i, nj, True)[:6, :6]
            _add_ggt((st.p[i, 0] - p_o[0], st.p[i, 1] - p_o[1], st.p[i, 2] - p_o[2]), lam, big, st.sv[9], st.sv[8])
        dfc = f_ff - f_meas
        st.ffc[0] += fp[FP_FF_ALPHA] * (dfc - st.ffc[0])
        if cholesky(big, 6) > 0.0:
            y[2] = dfc - st.ffc[0]
            cholesky_solve(big, y, y, 6)
        ys[2] = st.ffc[0]
        cholesky_solve(gram, ys, ys, 6)

    singular = 0
    kp, kv = g6[G_KP], g6[G_KV]
    e6, ed6, u6, t6 = st.sv[2], st.sv[3], st.sv[4], st.sv[5]
    for i in range(n):
        sd, sr = slot_id(i), 2 + n + i
        d_p, d_r, d_v, d_w = _row(st.tp, sd), _mat(st.tr[sd]), _row(st.tv, sd), _row(st.tw, sd)
        if ip[IP_INTERNAL_ON] != 0:
            if fp[FP_RB_T] > 0.0 or fp[FP_RB_R] > 0.0:
                _bound_reference(st, sd, sr, fp[FP_RB_T], fp[FP_RB_R])
            er_p, er_r, er_v, er_w = _row(st.tp, sr), _mat(st.tr[sr]), _row(st.tv, sr), _row(st.tw, sr)
            er, lm, ld, edr = orientation_terms(log, d_r, er_r, d_w, er_w)
            ep, edp = sub3(er_p, d_p), sub3(er_v, d_v)
            dh = st.sv[6]
            tr_ = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
            for k in range(6):
                dh[k] = mod[m_hint + 6 * i + k] + ob[ip[IP_REF_HINT] + 6 * i + k] + st.hoff[i, k] - st.hfilt[i, k]
            if frame == FRAME_HAND:
                # Gains constant in the EE frame: X = T X_0 T^T, T = blkdiag(R_i R_i0^T, R_i R_i0^T).
                tr_ = mmt3(_mat(st.r[i]), _mat(st.r0[i]))
                ep, er, edp, edr = mtv3(tr_, ep), mtv3(tr_, er), mtv3(tr_, edp), mtv3(tr_, edr)
                a3, b3 = mtv3(tr_, (dh[0], dh[1], dh[2])), mtv3(tr_, (dh[3], dh[4], dh[5]))
                dh[0], dh[1], dh[2], dh[3], dh[4], dh[5] = a3[0], a3[1], a3[2], b3[0], b3[1], b3[2]
            for k in range(3):
                e6[k], e6[3 + k], ed6[k], ed6[3 + k] = ep[k], er[k], edp[k], edr[k]
            if frame == FRAME_RETUNE:  # T4.14-T4.17 at the current q (overwrites the q_i0 tuning)
                _task_inertia_inverse(st, i, nj, st.sm[5])
                _tune(st, g6, fp[FP_SCALE], st.sm[5], st.dinv[i], st.bimp[i], st.simp[i])
            matvec6(st.bimp[i], ed6, u6, 1.0)
            matvec6(st.simp[i], e6, t6, g_si)
            for k in range(6):
                u6[k] = dh[k] - u6[k] - t6[k]
            matvec6(st.dinv[i], u6, t6, 1.0)  # e_dd
            edd_p, edd_r = (t6[0], t6[1], t6[2]), (t6[3], t6[4], t6[5])
            if frame == FRAME_HAND:
                edd_p, edd_r = mv3(tr_, edd_p), mv3(tr_, edd_r)
            _put(st.ta, sr, add3(_row(st.ta, sd), edd_p))
            # e = e(R_id, R_ir): L^T dw_ir = e_dd - L_dot^T w_ir + L_dot w_id + L dw_id.
            rhs = add3(add3(sub3(edd_r, mtv3(ld, er_w)), mv3(ld, d_w)), mv3(lm, _row(st.tdw, sd)))
            _put(st.tdw, sr, solve3(transpose3(lm), rhs))
        else:
            _copy_slot(st, sr, sd)

        # Task-space inverse dynamics up to the joint accelerations.
        jac = st.jac[i]
        qd = ob[oqd + i * nj : oqd + (i + 1) * nj]
        tw6 = st.sv[7]
        for r in range(6):
            acc = 0.0
            for a in range(nj):
                acc += jac[r, a] * qd[a]
            tw6[r] = acc
        w = (tw6[3], tw6[4], tw6[5])
        rr, er_r, er_w = _mat(st.r[i]), _mat(st.tr[sr]), _row(st.tw, sr)
        xi, lm, ld, xid = orientation_terms(log, rr, er_r, w, er_w)
        rhs6 = st.sv[8]
        for k in range(3):
            rhs6[k] = (st.ta[sr, k] + kv[k] * (st.tv[sr, k] - tw6[k]) + kp[k] * (st.tp[sr, k] - st.p[i, k])
                       - st.jdq[i, k])
        b = add3(add3(mtv3(lm, _row(st.tdw, sr)), mtv3(ld, er_w)), scale3(-1.0, mv3(ld, w)))
        b = (b[0] + kv[3] * xid[0] + kp[3] * xi[0], b[1] + kv[4] * xid[1] + kp[4] * xi[1],
             b[2] + kv[5] * xid[2] + kp[5] * xi[2])
        ua = solve3(lm, b)
        for k in range(3):
            rhs6[3 + k] = ua[k] - st.jdq[i, 3 + k]
        qdd = st.qdd[i]
        lu = st.sm[0]
        if nj == 6:
            for r in range(6):
                for c in range(6):
                    lu[r, c] = jac[r, c]
            det = lu_factor(lu, st.piv, 6)
            sing_i = abs(det) < fp[FP_SING_DET]
            if not sing_i:
                lu_solve(lu, st.piv, rhs6, qdd, 6)
            else:
                _damped(jac, rhs6, qdd, fp[FP_LAM2], st, nj)
        else:
            # Redundant arm: dynamically consistent inverse plus the null-space posture PD (Khatib,
            # docs/nullspace.md): qdd = qdd_0 + M^-1 J^T (J M^-1 J^T)^-1 (rhs - J qdd_0).
            sing_i = nullspace_qdd(jac, st.mm[i], rhs6, ob[oq + i * nj : oq + (i + 1) * nj], qd, st.qpost[i],
                                   prm.nskp, prm.nskd, fp[FP_SING_DET], fp[FP_LAM2], st.ns, qdd) != 0
        singular |= sing_i
        # RNEA and the measured-wrench feedforward J^T h; then the torque residual and the friction model.
        ch, wk = _chain(prm, i), _work(st, i)
        tq = tau[i * nj : (i + 1) * nj]
        chain_rnea(ch, wk, qd, qdd, tq)
        # Joint-space floor k dq + d (dqd_r - qd): dq = J^-1 [dp; xi], dqd_r = J^-1 [v_ir; w_ir].
        err, vel, dq, dqd = st.sv[2], st.sv[3], st.sv[4], st.sv[5]
        if floor:
            for k in range(3):
                err[k], err[3 + k] = st.tp[sr, k] - st.p[i, k], xi[k]
                vel[k], vel[3 + k] = st.tv[sr, k], er_w[k]
            lam2 = fp[FP_LAM2] if sing_i else 0.0
            if floor_grasp:
                # The floor's EE wrench w = (J J^T + lam2 I)^-1 k [dp; xi] (J^T w = k dq), with mode 2 plus
                # d (J J^T + lam2 I)^-1 [v_ir - v; w_ir - w] (J qd = tw6; the range-space part of d (dqd_r - qd)),
                # for _consistent_floor after the loop.
                _damped(jac, err, dq, lam2, st, nj)
                for r in range(6):
                    st.hmeas[i, r] = fp[FP_JK] * st.sv[9, r]
                if ip[IP_FLOOR_GRASP] == 2:
                    rel = st.sv[10]
                    for r in range(6):
                        rel[r] = vel[r] - tw6[r]
                    _damped(jac, rel, st.sv[6], lam2, st, nj)
                    for r in range(6):
                        st.hmeas[i, r] += fp[FP_JD] * st.sv[9, r]
            elif nj == 6 and not sing_i:
                lu_solve(lu, st.piv, err, dq, 6)
            else:
                _damped(jac, err, dq, lam2, st, nj)
            if nj == 6 and not sing_i:
                lu_solve(lu, st.piv, vel, dqd, 6)
            else:
                _damped(jac, vel, dqd, lam2, st, nj)
        hff = st.sv[8]  # the fed-forward wrench (IP_FEEDFORWARD)
        for r in range(6):
            hff[r] = ob[owr + 6 * i + r]
        if ffm & FF_DESIRED_INTERNAL:
            for k in range(6):
                hff[k] += mod[m_hint + 6 * i + k] + ob[ip[IP_REF_HINT] + 6 * i + k] + st.hoff[i, k] - st.hint[i, k]
        if ffm & FF_DESIRED_CONTACT:
            rv = (st.p[i, 0] - p_o[0], st.p[i, 1] - p_o[1], st.p[i, 2] - p_o[2])
            va, vs, lam = _grasp_t(rv, st.sv[1]), _grasp_t(rv, st.sv[0]), st.floor_m[i, 0]
            for r in range(6):
                hff[r] += (lam[r, 0] * va[0] + lam[r, 1] * va[1] + lam[r, 2] * va[2] + lam[r, 3] * va[3]
                           + lam[r, 4] * va[4] + lam[r, 5] * va[5]) + vs[r]
        for a in range(nj):
            acc = 0.0
            for r in range(6):
                acc += jac[r, a] * hff[r]
            if mass != 0.0:
                tq[a] *= 1.0 + mass
            tq[a] += acc + mod[m_tau + i * nj + a]
            if fric:
                tq[a] += fric_b * qd[a] + fric_c * math.tanh(qd[a] / fp[FP_FRIC_EPS])
            if floor:
                tq[a] += fp[FP_JK] * dq[a] + fp[FP_JD] * (dqd[a] - qd[a])
            if identify:  # the identification's previous step
                st.fid_qd[i, a] = qd[a]
                st.fid_tau[i, a] = tq[a]

    if floor_grasp and singular == 0:
        _consistent_floor(st, n, nj, p_o, tau, identify)

    # 7. Advance the loop states and the adaptation to the next control instant.
    dt = fp[FP_DT]
    f_cmd = ob[ip[IP_REF_CONTACT] + 2]  # the commanded contact force (observation)
    if ip[IP_OBJECT_ON] != 0:
        _integrate(st, SLOT_OD, dt)
        if form == FORM_CORRECTED and f_cmd > 0.0:
            c = st.sc[0] + dt * fp[FP_KC] * (f_cmd - f_meas)
            st.sc[0] = min(max(c, -fp[FP_CMAX]), fp[FP_CMAX])
    if ip[IP_INTERNAL_ON] != 0:
        for i in range(n):
            _integrate(st, 2 + n + i, dt)
    ki = fp[FP_KI_INT]
    if ki != 0.0:
        err = st.hmeas
        for i in range(n):
            for k in range(6):
                hd = mod[m_hint + 6 * i + k] + ob[ip[IP_REF_HINT] + 6 * i + k]
                err[i, k] = st.hoff[i, k] + ki * dt * (hd - st.hfilt[i, k])
        _project_internal(st, n, p_o, gram, err, st.hoff, st.sv[0])  # keep the offset in Ker G
    if fp[FP_KI_FORCE] != 0.0 and f_cmd > 0.0:
        z = st.sc[1] + fp[FP_KI_FORCE] * dt * (f_cmd - f_meas)
        st.sc[1] = min(max(z, -fp[FP_ZBOUND]), fp[FP_ZBOUND])
    st.ist[IS_SINGULAR] += singular
    return singular


@njit(cache=True, inline="always")
def _grasp_t(r: tuple, a: Array) -> tuple:
    """G_i^T a = [a_lin + a_ang x r; a_ang]: the EE twist (or acceleration) of a rigid-body motion a of the
    object (about its centre) at the grasp point r = p_i - p_o, as a 6-tuple."""
    c = cross3((a[3], a[4], a[5]), r)
    return (a[0] + c[0], a[1] + c[1], a[2] + c[2], a[3], a[4], a[5])


@njit(cache=True)
def _arm_metric(st: KernelState, i: int, nj: int, inertia: bool) -> Array:
    """In st.sm[3]: arm i's EE inertia Lambda_i = (J M^-1 J^T)^-1 at the current q (``inertia``, needs st.mm[i]
    at q), else (J J^T)^-1, the EE stiffness per unit joint stiffness (J^-T J^-1 for six joints)."""
    jac, a = st.jac[i], st.sm[5]
    if inertia:
        _task_inertia_inverse(st, i, nj, a)
    else:
        for r in range(6):
            for c in range(6):
                acc = 0.0
                for k in range(nj):
                    acc += jac[r, k] * jac[c, k]
                a[r, c] = acc
    spd_inverse(a, st.sm[3], st.sv[11], 6)
    return st.sm[3]


@njit(cache=True)
def _add_ggt(rv: tuple, m: Array, big: Array, unit: Array, u: Array) -> None:
    """big += G_i m G_i^T for the grasp vector rv (unit, u: scratch 6-vectors)."""
    for c in range(6):
        for k in range(6):
            unit[k] = 1.0 if k == c else 0.0
        v = _grasp_t(rv, unit)
        for r in range(6):
            u[r] = m[r, 0] * v[0] + m[r, 1] * v[1] + m[r, 2] * v[2] + m[r, 3] * v[3] + m[r, 4] * v[4] + m[r, 5] * v[5]
        mu = cross3(rv, (u[0], u[1], u[2]))
        for k in range(3):
            big[k, c] += u[k]
            big[3 + k, c] += mu[k] + u[3 + k]


@njit(cache=True)
def _consistent_floor(st: KernelState, n: int, nj: int, p_o: tuple, tau: Array, identify: bool) -> None:
    """The part of the joint-space floor's EE wrenches w_i (st.hmeas, tau_i = J_i^T w_i) that answers a
    rigid-body error of the held object, made dynamically consistent.

    The floor acts as the EE stiffness K_i = (J_i J_i^T)^-1 (per unit joint stiffness) on its error e_i, so
    w_i = K_i e_i. Its rigid-body part is w_rig,i = K_i G_i^T d, d = (sum_j G_j K_j G_j^T)^-1 sum_j G_j w_j (the
    object displacement whose wrenches have the same net object wrench; w_i - w_rig,i has none: it answers
    the hands' errors relative to each other, as before). w_rig,i is replaced by w'_i = Lambda_i G_i^T a_o,
    a_o = (sum_j G_j Lambda_j G_j^T)^-1 sum_j G_j w_j: the same net object wrench, accelerating every EE as one
    rigid body (Lambda_i the model's EE inertia), so that it squeezes nothing. tau_i (and the
    identification's previous torques) change by J_i^T (w'_i - w_rig,i)."""
    big, cmat, acc6, dis6, unit, u = st.sm[4], st.sm[2], st.sv[10], st.sv[6], st.sv[9], st.sv[8]
    for r in range(6):
        acc6[r] = 0.0
        for c in range(6):
            big[r, c] = cmat[r, c] = 0.0
    for i in range(n):
        rv = (st.p[i, 0] - p_o[0], st.p[i, 1] - p_o[1], st.p[i, 2] - p_o[2])
        f = (st.hmeas[i, 0], st.hmeas[i, 1], st.hmeas[i, 2])
        m = cross3(rv, f)
        for k in range(3):
            acc6[k] += f[k]
            acc6[3 + k] += m[k] + st.hmeas[i, 3 + k]
        lam, km = st.floor_m[i, 0], st.floor_m[i, 1]
        lam[:, :] = _arm_metric(st, i, nj, True)[:6, :6]
        km[:, :] = _arm_metric(st, i, nj, False)[:6, :6]
        _add_ggt(rv, lam, big, unit, u)
        _add_ggt(rv, km, cmat, unit, u)
    for r in range(6):
        dis6[r] = acc6[r]
    if cholesky(big, 6) <= 0.0 or cholesky(cmat, 6) <= 0.0:
        return
    cholesky_solve(big, acc6, acc6, 6)  # a_o
    cholesky_solve(cmat, dis6, dis6, 6)  # d
    corr = st.sv[7]
    for i in range(n):
        rv = (st.p[i, 0] - p_o[0], st.p[i, 1] - p_o[1], st.p[i, 2] - p_o[2])
        va, vd = _grasp_t(rv, acc6), _grasp_t(rv, dis6)
        lam, km = st.floor_m[i, 0], st.floor_m[i, 1]  # computed above, at this step's q
        for r in range(6):
            corr[r] = (lam[r, 0] * va[0] + lam[r, 1] * va[1] + lam[r, 2] * va[2] + lam[r, 3] * va[3]
                       + lam[r, 4] * va[4] + lam[r, 5] * va[5])
        for r in range(6):
            corr[r] -= (km[r, 0] * vd[0] + km[r, 1] * vd[1] + km[r, 2] * vd[2] + km[r, 3] * vd[3]
                        + km[r, 4] * vd[4] + km[r, 5] * vd[5])
        jac = st.jac[i]
        for a in range(nj):
            d = 0.0
            for r in range(6):
                d += jac[r, a] * corr[r]
            tau[i * nj + a] += d
            if identify:
                st.fid_tau[i, a] += d


@njit(cache=True)
def _identify_friction(prm: KernelParams, st: KernelState, i: int, nj: int, qd: Array, h: Array) -> None:
    """One recursive-least-squares step of the friction identification on arm i's nj joint equations
    tau_prev - RNEA(q, qd, qdd) - J^T h = th0 RNEA + th1 qd + th2 tanh(qd / eps), qdd = (qd - qd_prev) / dt
    (the unmodelled joint torque: link-mass error, viscous and Coulomb friction), forgetting lambda.
    Needs the arm model at the current q (section 1); overwrites the chain work's w/dw/a."""
    fp = prm.fp
    rn, qdd = st.fid_v[0], st.fid_v[1]
    for a in range(nj):
        qdd[a] = (qd[a] - st.fid_qd[i, a]) / fp[FP_DT]
    chain_rnea(_chain(prm, i), _work(st, i), qd, qdd, rn)
    lam, th, pm, jac = fp[FP_FID_LAM], st.fid_th, st.fid_p, st.jac[i]
    for a in range(nj):
        jth = 0.0
        for r in range(6):
            jth += jac[r, a] * h[r]
        d = st.fid_tau[i, a] - rn[a] - jth
        f0, f1, f2 = rn[a], qd[a], math.tanh(qd[a] / fp[FP_FRIC_EPS])
        p0 = pm[0, 0] * f0 + pm[0, 1] * f1 + pm[0, 2] * f2
        p1 = pm[1, 0] * f0 + pm[1, 1] * f1 + pm[1, 2] * f2
        p2 = pm[2, 0] * f0 + pm[2, 1] * f1 + pm[2, 2] * f2
        den = lam + f0 * p0 + f1 * p1 + f2 * p2
        g0, g1, g2 = p0 / den, p1 / den, p2 / den
        e = d - (f0 * th[0] + f1 * th[1] + f2 * th[2])
        th[0] += g0 * e
        th[1] += g1 * e
        th[2] += g2 * e
        gs, ps = (g0, g1, g2), (p0, p1, p2)
        for r in range(3):
            for c in range(3):
                pm[r, c] = (pm[r, c] - gs[r] * ps[c]) / lam
        if fp[FP_FID_MMAX] > 0.0:
            # Joint a's own link-mass estimate: scalar RLS on the same equation with the shared friction
            # estimates subtracted, d - th1 f1 - th2 f2 = th0_a f0 (both arms' joint a pooled).
            pa = st.fid_m[1, a]
            ka = pa * f0 / (lam + f0 * f0 * pa)
            st.fid_m[0, a] += ka * (d - th[1] * f1 - th[2] * f2 - f0 * st.fid_m[0, a])
            st.fid_m[1, a] = (pa - ka * f0 * pa) / lam


@njit(cache=True)
def _mass_compensation(fp: Array, fid_m: Array, nj: int) -> float:
    """The compensated link-mass error m: the error (factor - 1) every excited joint agrees on,
    0 while its magnitude is within the dead zone FP_FID_DM (a threshold, not a shrinkage: above it the
    estimate itself), clipped to FP_FID_MMAX. Joint a takes part when its
    information 1 / P_a reached FP_FID_MINFO (that of a regressor RNEA_model of RMS mass_excitation over
    the RLS memory, summed over the arms); with at least FP_FID_MJOINTS of them and one sign among their
    estimates, the agreed error is the estimate of least magnitude, else 0. A link-mass error scales every
    joint's inverse dynamics alike; a per-joint error (an actuator gain) does not, and is not fed back."""
    count, pos, neg, least = 0, 0, 0, math.inf
    for a in range(nj):
        if 1.0 / fid_m[1, a] >= fp[FP_FID_MINFO]:
            count += 1
            v = fid_m[0, a]
            pos += v > 0.0
            neg += v < 0.0
            least = min(least, abs(v))
    if count < fp[FP_FID_MJOINTS] or (pos > 0 and neg > 0):
        return 0.0
    if least <= fp[FP_FID_DM]:  # a threshold: below it 0, above it the estimate itself (no shrinkage)
        return 0.0
    m = min(least, fp[FP_FID_MMAX])
    return m if pos > 0 else -m


@njit(cache=True)
def _damped(jac: Array, rhs: Array, qdd: Array, lam2: float, st: KernelState, nj: int) -> None:
    """qdd = J^T (J J^T + lam2 I)^-1 rhs (damped least squares; lam2 = 0: minimum-norm inverse)."""
    a, y = st.sm[1], st.sv[9]
    for r in range(6):
        for c in range(6):
            acc = lam2 if r == c else 0.0
            for k in range(nj):
                acc += jac[r, k] * jac[c, k]
            a[r, c] = acc
    cholesky(a, 6)
    cholesky_solve(a, rhs, y, 6)
    for k in range(nj):
        acc = 0.0
        for r in range(6):
            acc += jac[r, k] * y[r]
        qdd[k] = acc
