"""The ideal manipulators' impedance controller (:mod:`coop_envs.baselines.ideal`) as ONE Numba-compiled step.

:func:`ideal_step` has the signature of the cascade's :func:`coop_envs.baselines.kernel.controller_step`
(``fn(obs, state, params, mod, tau) -> int`` on the same packed buffer types), so the fused loop
(:mod:`coop_envs.baselines.fused`) runs it inside its compiled per-step loop. It computes what
:meth:`coop_envs.baselines.ideal.IdealImpedanceController.compute_numpy` computes (spec controllers.md
§4; the same equations, there with numpy and np.linalg), without allocating:

    u_i = h_i^Sigma - M_i g,  h^Sigma = h^x + h^w,
    h_i^x = M_i xdd_i^d - D_i (xd_i - xd_i^d) - h_i^K(x_i, x_i^d) + (G^+ [m_o (a_c - g); I_o dw_c])_i,

with h^K the geometric stiffness wrench [K_t (p - p_d); K_r e(R_d, R)], e the thesis's sin(theta) axis
(T3.13, valid below pi/2; default) or the log map theta axis (``orientation_error: log``, valid over
[0, pi]; the cascade's :func:`coop_envs.baselines.kernel.log_error3`), and h^w = h^int,d
(``nullspace``) or the allocator R32, h^w = Abar^T (Abar M^-1 Abar^T)^-1 (bbar - Abar M^-1 (h^x - h^int,d))
(``allocator``; Abar of R28, bbar its velocity-product term, solved by Cholesky). Conventions: world
axes, SI units, wrenches [force; moment] at the grasp points, rotation matrices body to world.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from coop_envs.baselines.kernel import (
    add3,
    cross3,
    grasp_gram,
    log_error3,
    mm3,
    mtm3,
    mtv3,
    mv3,
    orientation_error3,
    pack,
    sub3,
    unit_quat_rot3,
    view1,
    view2,
    view3,
)
from coop_envs.baselines.linalg import cholesky, cholesky_solve
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]

# --- Integer parameters (params' ip): switches and observation offsets. ---
II_N, II_ALLOCATOR, II_MEASURED = 0, 1, 2
II_OBJ_POS, II_OBJ_QUAT, II_OBJ_VEL, II_OBJ_ANGVEL, II_EE_POS, II_EE_QUAT, II_EE_TWIST = 3, 4, 5, 6, 7, 8, 9
II_REF_POS, II_REF_ROT, II_REF_VEL, II_REF_ANGVEL, II_REF_ACC, II_REF_ANGACC, II_REF_HINT = 10, 11, 12, 13, 14, 15, 16
II_LOG = 17  # 1: the log-map orientation error (kernel.log_error3), 0: the thesis's sin(theta) axis (T3.13)
II_SIZE = 18
OBS_OFFSETS = {
    II_OBJ_POS: "object_pos", II_OBJ_QUAT: "object_quat", II_OBJ_VEL: "object_vel", II_OBJ_ANGVEL: "object_angvel",
    II_EE_POS: "ee_pos", II_EE_QUAT: "ee_quat", II_EE_TWIST: "ee_twist", II_REF_POS: "ref_pos",
    II_REF_ROT: "ref_rot", II_REF_VEL: "ref_vel", II_REF_ANGVEL: "ref_angvel", II_REF_ACC: "ref_acc",
    II_REF_ANGACC: "ref_angacc", II_REF_HINT: "ref_internal_wrench",
}

# --- Float parameters (params' fp). ---
IF_KT, IF_KR, IF_DT, IF_DR, IF_M, IF_J, IF_MO, IF_IO, IF_G = 0, 1, 2, 3, 4, 5, 6, 7, 8  # IF_G: 3 entries
IF_SIZE = 11

STATE_FIELDS = ("ob", "grasp_r", "grasp_rot", "motion", "p", "gram", "y", "abar", "w", "z", "hd")
PARAM_FIELDS = ("fp",)


def state_shapes(n: int, obs_size: int) -> dict[str, tuple[int, ...]]:
    """Shapes of the float state fields for n arms (see IdealState)."""
    c = 6 * (n - 1)
    return {"ob": (obs_size,), "grasp_r": (n, 3), "grasp_rot": (n, 3, 3), "motion": (6 * n,), "p": (n, 3),
            "gram": (6, 6), "y": (6,), "abar": (c, 6 * n), "w": (c, c), "z": (c,), "hd": (6 * n,)}


class IdealState(NamedTuple):
    """Mutable state and scratch (views of the state buffers), n arms."""

    ist: NDArray[np.int64]  # [initialised]
    ob: Array  # the observation as float64
    grasp_r: Array  # (n, 3) r_i^o, object frame [m]
    grasp_rot: Array  # (n, 3, 3) R_i^o
    motion: Array  # (6n,) h^x of this step (incl. the feedforward) [N; N m]
    p: Array  # (n, 3) the fed-back EE positions [m]
    gram: Array  # (6, 6) Cholesky factor of G G^T
    y: Array  # (6,) scratch
    abar: Array  # (6(n-1), 6n) Abar (R28)
    w: Array  # (6(n-1), 6(n-1)) Abar M^-1 Abar^T, then its Cholesky factor
    z: Array  # (6(n-1),) scratch
    hd: Array  # (6n,) scratch: M^-1 (h^x - h^int,d)


@njit(cache=True)
def unpack_ideal(state: tuple, params: tuple) -> tuple[IdealState, Array, NDArray[np.int64]]:
    """The views of the packed (sf, si) state and (pf, ip, tab) params: (state, fp, ip)."""
    sf, si = state
    pf, ip, tab = params
    st = IdealState(si, view1(sf, tab, 0), view2(sf, tab, 1), view3(sf, tab, 2), view1(sf, tab, 3),
                    view2(sf, tab, 4), view2(sf, tab, 5), view1(sf, tab, 6), view2(sf, tab, 7), view2(sf, tab, 8),
                    view1(sf, tab, 9), view1(sf, tab, 10))
    return st, view1(pf, tab, len(STATE_FIELDS)), ip


@njit(cache=True)
def _vec3(ob: Array, o: int) -> tuple:
    return (ob[o], ob[o + 1], ob[o + 2])


@njit(cache=True)
def _quat_rot(ob: Array, o: int) -> tuple:
    """Rotation (9-tuple) of the observation's quaternion at ``o``, renormalised."""
    return unit_quat_rot3(ob[o], ob[o + 1], ob[o + 2], ob[o + 3])


@njit(cache=True)
def _allocate(st: IdealState, n: int, m: float, j: float, w_o: tuple, hint: Array, out: Array) -> None:
    """out += h^w of the allocator R32 for the command st.motion and the desired internal wrench
    ``hint`` (6n,), EE inertias M_i = blkdiag(m I, j I), EE positions st.p, object angular velocity w_o."""
    a, w, z, hd = st.abar, st.w, st.z, st.hd
    c, k6 = 6 * (n - 1), 6 * n
    for r in range(c):
        for col in range(k6):
            a[r, col] = 0.0
    p0 = (st.p[0, 0], st.p[0, 1], st.p[0, 2])
    for k in range(n - 1):
        jj = k + 1
        d = sub3((st.p[jj, 0], st.p[jj, 1], st.p[jj, 2]), p0)
        r0 = 6 * k
        for e in range(3):
            a[r0 + e, e] = -1.0
            a[r0 + e, 6 * jj + e] = 1.0
            a[r0 + 3 + e, 3 + e] = -1.0
            a[r0 + 3 + e, 6 * jj + 3 + e] = 1.0
        # S(d) in the force rows' angular columns of arm 0.
        a[r0, 4], a[r0, 5] = -d[2], d[1]
        a[r0 + 1, 3], a[r0 + 1, 5] = d[2], -d[0]
        a[r0 + 2, 3], a[r0 + 2, 4] = -d[1], d[0]
        # bbar block: [S(w_o)^2 d; 0] = w_o x (w_o x d).
        b = cross3(w_o, cross3(w_o, d))
        for e in range(3):
            z[r0 + e] = b[e]
            z[r0 + 3 + e] = 0.0
    for i in range(n):
        for e in range(3):
            hd[6 * i + e] = (st.motion[6 * i + e] - hint[6 * i + e]) / m
            hd[6 * i + 3 + e] = (st.motion[6 * i + 3 + e] - hint[6 * i + 3 + e]) / j
    for r in range(c):
        s = z[r]
        for col in range(k6):
            s -= a[r, col] * hd[col]
        z[r] = s
        for r2 in range(c):
            acc = 0.0
            for col in range(k6):
                acc += a[r, col] * a[r2, col] / (m if col % 6 < 3 else j)
            w[r, r2] = acc
    cholesky(w, c)
    cholesky_solve(w, z, z, c)
    for col in range(k6):
        s = 0.0
        for r in range(c):
            s += a[r, col] * z[r]
        out[col] += s


@njit(cache=True)
def ideal_step(obs: Array, state: tuple, params: tuple, mod: Array, tau: Array) -> int:
    """One step of the ideal impedance controller: the commanded EE wrenches u (6n,) [N; N m, world,
    not clipped] into ``tau``, from the observation (float32 or float64). ``mod`` is unused (the
    cascade's modulation slot of the shared signature). Returns 0."""
    st, fp, ip = unpack_ideal(state, params)
    n = ip[II_N]
    ob = st.ob
    for k in range(ob.shape[0]):
        ob[k] = obs[k]
    p_o, r_o = _vec3(ob, ip[II_OBJ_POS]), _quat_rot(ob, ip[II_OBJ_QUAT])
    v_o, w_o = _vec3(ob, ip[II_OBJ_VEL]), _vec3(ob, ip[II_OBJ_ANGVEL])
    if st.ist[0] == 0:  # the grasp from the first observation (EE and object poses)
        for i in range(n):
            d = sub3(_vec3(ob, ip[II_EE_POS] + 3 * i), p_o)
            g = mtv3(r_o, d)
            gr = mtm3(r_o, _quat_rot(ob, ip[II_EE_QUAT] + 4 * i))
            for e in range(3):
                st.grasp_r[i, e] = g[e]
                for f in range(3):
                    st.grasp_rot[i, e, f] = gr[3 * e + f]
        st.ist[0] = 1
    p_c, v_c, w_c = _vec3(ob, ip[II_REF_POS]), _vec3(ob, ip[II_REF_VEL]), _vec3(ob, ip[II_REF_ANGVEL])
    o = ip[II_REF_ROT]
    r_c = (ob[o], ob[o + 1], ob[o + 2], ob[o + 3], ob[o + 4], ob[o + 5], ob[o + 6], ob[o + 7], ob[o + 8])
    a_c, dw_c = _vec3(ob, ip[II_REF_ACC]), _vec3(ob, ip[II_REF_ANGACC])
    kt, kr, dt_, dr, m, j = fp[IF_KT], fp[IF_KR], fp[IF_DT], fp[IF_DR], fp[IF_M], fp[IF_J]
    measured = ip[II_MEASURED] != 0
    log = ip[II_LOG] != 0
    for i in range(n):
        gr_i = (st.grasp_r[i, 0], st.grasp_r[i, 1], st.grasp_r[i, 2])
        rot_i = (st.grasp_rot[i, 0, 0], st.grasp_rot[i, 0, 1], st.grasp_rot[i, 0, 2],
                 st.grasp_rot[i, 1, 0], st.grasp_rot[i, 1, 1], st.grasp_rot[i, 1, 2],
                 st.grasp_rot[i, 2, 0], st.grasp_rot[i, 2, 1], st.grasp_rot[i, 2, 2])
        if measured:
            p, r = _vec3(ob, ip[II_EE_POS] + 3 * i), _quat_rot(ob, ip[II_EE_QUAT] + 4 * i)
            v, w = _vec3(ob, ip[II_EE_TWIST] + 6 * i), _vec3(ob, ip[II_EE_TWIST] + 6 * i + 3)
        else:  # the object's measured motion through the rigid grasp
            arm = mv3(r_o, gr_i)
            p, r, v, w = add3(p_o, arm), mm3(r_o, rot_i), add3(v_o, cross3(w_o, arm)), w_o
        arm_d = mv3(r_c, gr_i)
        wxr = cross3(w_c, arm_d)
        p_d, r_d, v_d = add3(p_c, arm_d), mm3(r_c, rot_i), add3(v_c, wxr)
        a_d = add3(add3(a_c, cross3(dw_c, arm_d)), cross3(w_c, wxr))
        e = log_error3(r_d, r) if log else orientation_error3(r_d, r)
        for k in range(3):
            st.p[i, k] = p[k]
            st.motion[6 * i + k] = m * a_d[k] - dt_ * (v[k] - v_d[k]) - kt * (p[k] - p_d[k])
            st.motion[6 * i + 3 + k] = j * dw_c[k] - dr * (w[k] - w_c[k]) - kr * e[k]
    g = (fp[IF_G], fp[IF_G + 1], fp[IF_G + 2])
    mo = fp[IF_MO]
    if mo > 0.0:  # + G^+ w_ff = G^T (G G^T)^-1 w_ff
        y = st.y
        io = fp[IF_IO]
        for k in range(3):
            y[k] = mo * (a_c[k] - g[k])
            y[3 + k] = io * dw_c[k]
        grasp_gram(st.p, n, p_o, st.gram)
        cholesky_solve(st.gram, y, y, 6)
        ym = (y[3], y[4], y[5])
        for i in range(n):
            rxm = cross3((st.p[i, 0] - p_o[0], st.p[i, 1] - p_o[1], st.p[i, 2] - p_o[2]), ym)
            for k in range(3):
                st.motion[6 * i + k] += y[k] - rxm[k]
                st.motion[6 * i + 3 + k] += ym[k]
    hint = ob[ip[II_REF_HINT]:ip[II_REF_HINT] + 6 * n]
    for k in range(6 * n):
        tau[k] = st.motion[k]
    if ip[II_ALLOCATOR] != 0:
        _allocate(st, n, m, j, w_o, hint, tau)
    else:
        for k in range(6 * n):
            tau[k] += hint[k]
    for i in range(n):
        for k in range(3):
            tau[6 * i + k] -= m * g[k]
    return 0


def pack_ideal(n: int, obs_size: int, fp: Array, ip: NDArray[np.int64]) -> tuple[tuple, tuple, dict[str, Array]]:
    """The packed (state, params) of :func:`ideal_step` for n arms, and numpy views of the state fields."""
    tab = np.zeros((len(STATE_FIELDS) + len(PARAM_FIELDS), 5), np.int64)
    sf, views = pack(state_shapes(n, obs_size), tab, 0)
    pf, pv = pack({"fp": (IF_SIZE,)}, tab, len(STATE_FIELDS))
    pv["fp"][:] = fp
    si = np.zeros(1, np.int64)
    views["ist"] = si
    return (sf, si), (pf, ip, tab), views
