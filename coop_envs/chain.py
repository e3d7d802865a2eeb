"""A compiled rigid-body model of a serial chain of revolute joints (the controller's 1 kHz arm model).

The chain is read once from a Pinocchio model (joint placements, axes, link inertias, armature,
gravity and one operational frame), so it serves the Philips arm of :mod:`coop_envs.arm_model` as
well as a 7-DOF Panda loaded from its URDF; any mismatch of the controller's arm parameters is in
the Pinocchio model it is read from. Every function below is Numba-compiled, allocation-free and
works on arrays the caller preallocates (:class:`ChainModel` does that for Python callers):

- :func:`chain_fk`: joint frames in world axes and the EE frame pose;
- :func:`chain_jacobian`: geometric EE Jacobian (6 x nj, rows [linear; angular], world axes at the EE
  point: Pinocchio's LOCAL_WORLD_ALIGNED, the convention of :class:`coop_envs.arm_model.ArmModel`);
- :func:`chain_velocities`: joint-frame velocities and J_dot qd = [classical linear; angular]
  acceleration of the EE frame at qdd = 0;
- :func:`chain_rnea`: M(q) qdd + C(q, qd) qd + g(q) + armature * qdd (Newton-Euler, world axes);
- :func:`chain_crba`: M(q) (+ armature on the diagonal), from the links' Jacobians.

Units: SI (m, rad, kg, kg m^2, N m). Chain arrays (all float64, C-contiguous), nj joints:
``plac_r`` (nj,3,3), ``plac_p`` (nj,3): joint k's placement in joint k-1's frame (joint 0: in the
world); ``axis`` (nj,3): unit rotation axis in the joint frame; ``mass`` (nj,), ``com`` (nj,3),
``inertia`` (nj,3,3): link k's mass, centre of mass and rotational inertia about it, joint frame;
``armature`` (nj,); ``ee_r`` (3,3), ``ee_p`` (3,): EE frame in the last joint's frame; ``gravity`` (3,).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numba import njit
from numpy.typing import NDArray

from coop_envs import jit
from coop_envs.errors import ConfigError

Array = NDArray[np.float64]
jit.install_compile_notice()


class Chain(NamedTuple):
    """The chain's constant arrays (see module docstring); passed to the compiled functions as a tuple."""

    plac_r: Array
    plac_p: Array
    axis: Array
    mass: Array
    com: Array
    inertia: Array
    armature: Array
    ee_r: Array
    ee_p: Array
    gravity: Array


class ChainWork(NamedTuple):
    """Per-state work arrays of one chain, nj joints: joint frames (rotation ``r`` (nj,3,3), origin
    ``p`` (nj,3), world axis ``z`` (nj,3)), velocities ``w`` (nj,3), accelerations ``dw``, ``a``
    (nj,3), link forces ``f``, moments ``n`` (nj,3), centres of mass ``c`` (nj,3) and rotational
    inertias ``iw`` (nj,3,3), all world axes."""

    r: Array
    p: Array
    z: Array
    w: Array
    dw: Array
    a: Array
    f: Array
    n: Array
    c: Array
    iw: Array


def chain_from_pinocchio(model: pin.Model, frame: str) -> Chain:
    """The chain of ``model`` up to its operational frame ``frame``.

    Raises ConfigError unless every joint is a 1-DOF revolute joint about its origin and the
    joints form one serial chain (joint k's parent is joint k-1) ending at the frame's joint.
    """
    nj = model.njoints - 1
    if not model.existFrame(frame):
        raise ConfigError(f"chain: expected a frame named {frame!r} in model {model.name!r}")
    fr = model.frames[model.getFrameId(frame)]
    if fr.parentJoint != nj:
        raise ConfigError(f"chain: expected frame {frame!r} on the last joint {nj}, got joint {fr.parentJoint}")
    axis = np.zeros((nj, 3))
    for k in range(1, nj + 1):
        jm = model.joints[k]
        if model.parents[k] != k - 1 or jm.nq != 1 or jm.nv != 1:
            raise ConfigError(
                f"chain: expected a serial chain of 1-DOF joints, got joint {k} ({jm.shortname()}, "
                f"parent {model.parents[k]})"
            )
        jd = jm.createData()
        jm.calc(jd, np.zeros(1))
        s = np.asarray(jd.S).reshape(6)
        if np.any(s[:3] != 0.0) or abs(np.linalg.norm(s[3:]) - 1.0) > 1e-12:
            raise ConfigError(f"chain: expected revolute joints about their origin, got {jm.shortname()} at joint {k}")
        axis[k - 1] = s[3:]
    plac = [model.jointPlacements[k] for k in range(1, nj + 1)]
    links = [model.inertias[k] for k in range(1, nj + 1)]
    return Chain(
        plac_r=np.array([x.rotation for x in plac]),
        plac_p=np.array([x.translation for x in plac]),
        axis=axis,
        mass=np.array([x.mass for x in links]),
        com=np.array([x.lever for x in links]),
        inertia=np.array([x.inertia for x in links]),
        armature=np.array(model.armature, dtype=float).copy(),
        ee_r=np.array(fr.placement.rotation),
        ee_p=np.array(fr.placement.translation),
        gravity=np.array(model.gravity.linear),
    )


def chain_work(nj: int) -> ChainWork:
    """Zeroed work arrays for a chain of ``nj`` joints."""
    return ChainWork(
        np.zeros((nj, 3, 3)), np.zeros((nj, 3)), np.zeros((nj, 3)), np.zeros((nj, 3)),
        np.zeros((nj, 3)), np.zeros((nj, 3)), np.zeros((nj, 3)), np.zeros((nj, 3)),
        np.zeros((nj, 3)), np.zeros((nj, 3, 3)),
    )


@njit(cache=True)
def chain_fk(chain: tuple, q: Array, wk: tuple, p_ee: Array, r_ee: Array) -> None:
    """Joint frames (wk.r, wk.p, wk.z) and the EE pose (p_ee (3,), r_ee (3,3)) at q (rad)."""
    plac_r, plac_p, axis = chain[0], chain[1], chain[2]
    ee_r, ee_p = chain[7], chain[8]
    jr, jp, jz = wk[0], wk[1], wk[2]
    nj = q.shape[0]
    for k in range(nj):
        # Parent frame (the world for joint 0).
        if k == 0:
            p00, p01, p02, p10, p11, p12, p20, p21, p22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
            o0, o1, o2 = 0.0, 0.0, 0.0
        else:
            pr = jr[k - 1]
            p00, p01, p02 = pr[0, 0], pr[0, 1], pr[0, 2]
            p10, p11, p12 = pr[1, 0], pr[1, 1], pr[1, 2]
            p20, p21, p22 = pr[2, 0], pr[2, 1], pr[2, 2]
            o0, o1, o2 = jp[k - 1, 0], jp[k - 1, 1], jp[k - 1, 2]
        t = plac_p[k]
        jp[k, 0] = o0 + p00 * t[0] + p01 * t[1] + p02 * t[2]
        jp[k, 1] = o1 + p10 * t[0] + p11 * t[1] + p12 * t[2]
        jp[k, 2] = o2 + p20 * t[0] + p21 * t[1] + p22 * t[2]
        # a = parent rotation times the placement rotation.
        pl = plac_r[k]
        a00 = p00 * pl[0, 0] + p01 * pl[1, 0] + p02 * pl[2, 0]
        a01 = p00 * pl[0, 1] + p01 * pl[1, 1] + p02 * pl[2, 1]
        a02 = p00 * pl[0, 2] + p01 * pl[1, 2] + p02 * pl[2, 2]
        a10 = p10 * pl[0, 0] + p11 * pl[1, 0] + p12 * pl[2, 0]
        a11 = p10 * pl[0, 1] + p11 * pl[1, 1] + p12 * pl[2, 1]
        a12 = p10 * pl[0, 2] + p11 * pl[1, 2] + p12 * pl[2, 2]
        a20 = p20 * pl[0, 0] + p21 * pl[1, 0] + p22 * pl[2, 0]
        a21 = p20 * pl[0, 1] + p21 * pl[1, 1] + p22 * pl[2, 1]
        a22 = p20 * pl[0, 2] + p21 * pl[1, 2] + p22 * pl[2, 2]
        # Joint rotation about the unit axis u by q (Rodrigues).
        u0, u1, u2 = axis[k, 0], axis[k, 1], axis[k, 2]
        s, c = math.sin(q[k]), math.cos(q[k])
        v = 1.0 - c
        b00, b01, b02 = c + v * u0 * u0, v * u0 * u1 - s * u2, v * u0 * u2 + s * u1
        b10, b11, b12 = v * u0 * u1 + s * u2, c + v * u1 * u1, v * u1 * u2 - s * u0
        b20, b21, b22 = v * u0 * u2 - s * u1, v * u1 * u2 + s * u0, c + v * u2 * u2
        r = jr[k]
        r[0, 0] = a00 * b00 + a01 * b10 + a02 * b20
        r[0, 1] = a00 * b01 + a01 * b11 + a02 * b21
        r[0, 2] = a00 * b02 + a01 * b12 + a02 * b22
        r[1, 0] = a10 * b00 + a11 * b10 + a12 * b20
        r[1, 1] = a10 * b01 + a11 * b11 + a12 * b21
        r[1, 2] = a10 * b02 + a11 * b12 + a12 * b22
        r[2, 0] = a20 * b00 + a21 * b10 + a22 * b20
        r[2, 1] = a20 * b01 + a21 * b11 + a22 * b21
        r[2, 2] = a20 * b02 + a21 * b12 + a22 * b22
        # World axis: the placement-rotated axis (the joint's own rotation leaves it unchanged).
        jz[k, 0] = a00 * u0 + a01 * u1 + a02 * u2
        jz[k, 1] = a10 * u0 + a11 * u1 + a12 * u2
        jz[k, 2] = a20 * u0 + a21 * u1 + a22 * u2
    r = jr[nj - 1]
    for i in range(3):
        p_ee[i] = jp[nj - 1, i] + r[i, 0] * ee_p[0] + r[i, 1] * ee_p[1] + r[i, 2] * ee_p[2]
        for j in range(3):
            r_ee[i, j] = r[i, 0] * ee_r[0, j] + r[i, 1] * ee_r[1, j] + r[i, 2] * ee_r[2, j]


@njit(cache=True)
def chain_jacobian(wk: tuple, p_ee: Array, jac: Array) -> None:
    """Geometric EE Jacobian jac (6, nj) after :func:`chain_fk`: column k = [z_k x (p_ee - p_k); z_k]."""
    jp, jz = wk[1], wk[2]
    for k in range(jac.shape[1]):
        d0, d1, d2 = p_ee[0] - jp[k, 0], p_ee[1] - jp[k, 1], p_ee[2] - jp[k, 2]
        z0, z1, z2 = jz[k, 0], jz[k, 1], jz[k, 2]
        jac[0, k] = z1 * d2 - z2 * d1
        jac[1, k] = z2 * d0 - z0 * d2
        jac[2, k] = z0 * d1 - z1 * d0
        jac[3, k], jac[4, k], jac[5, k] = z0, z1, z2


@njit(cache=True)
def _propagate(wk: tuple, qd: Array, qdd: Array, l0: float, l1: float, l2: float, use_qdd: bool) -> None:
    """Joint-frame angular velocities w, accelerations dw and origin accelerations a (world axes)
    after :func:`chain_fk`, from a base at rest with linear acceleration (l0, l1, l2); qdd enters
    only if ``use_qdd``. Revolute joints about their origin: a joint moves no origin of its own."""
    jp, jz, jw, jdw, ja = wk[1], wk[2], wk[3], wk[4], wk[5]
    w0 = w1 = w2 = 0.0
    e0 = e1 = e2 = 0.0
    for k in range(qd.shape[0]):
        if k > 0:  # the parent's origin acceleration carried over the lever arm d = p_k - p_(k-1)
            d0, d1, d2 = jp[k, 0] - jp[k - 1, 0], jp[k, 1] - jp[k - 1, 1], jp[k, 2] - jp[k - 1, 2]
            c0, c1, c2 = w1 * d2 - w2 * d1, w2 * d0 - w0 * d2, w0 * d1 - w1 * d0
            l0 += e1 * d2 - e2 * d1 + w1 * c2 - w2 * c1
            l1 += e2 * d0 - e0 * d2 + w2 * c0 - w0 * c2
            l2 += e0 * d1 - e1 * d0 + w0 * c1 - w1 * c0
        ja[k, 0], ja[k, 1], ja[k, 2] = l0, l1, l2
        z0, z1, z2 = jz[k, 0], jz[k, 1], jz[k, 2]
        qk = qd[k]
        # dw_k = dw_(k-1) + (w_(k-1) x z_k) qd_k + z_k qdd_k;  w_k = w_(k-1) + z_k qd_k.
        e0 += (w1 * z2 - w2 * z1) * qk
        e1 += (w2 * z0 - w0 * z2) * qk
        e2 += (w0 * z1 - w1 * z0) * qk
        if use_qdd:
            e0 += z0 * qdd[k]
            e1 += z1 * qdd[k]
            e2 += z2 * qdd[k]
        w0 += z0 * qk
        w1 += z1 * qk
        w2 += z2 * qk
        jw[k, 0], jw[k, 1], jw[k, 2] = w0, w1, w2
        jdw[k, 0], jdw[k, 1], jdw[k, 2] = e0, e1, e2


@njit(cache=True)
def chain_velocities(wk: tuple, qd: Array, p_ee: Array, jdq: Array) -> None:
    """J_dot qd (6,) of the EE frame after :func:`chain_fk`: its [classical linear; angular]
    acceleration at qdd = 0 without gravity (fills wk.w, wk.dw, wk.a with those values)."""
    _propagate(wk, qd, qd, 0.0, 0.0, 0.0, False)
    jp, jw, jdw, ja = wk[1], wk[3], wk[4], wk[5]
    k = qd.shape[0] - 1
    d0, d1, d2 = p_ee[0] - jp[k, 0], p_ee[1] - jp[k, 1], p_ee[2] - jp[k, 2]
    w0, w1, w2 = jw[k, 0], jw[k, 1], jw[k, 2]
    e0, e1, e2 = jdw[k, 0], jdw[k, 1], jdw[k, 2]
    c0, c1, c2 = w1 * d2 - w2 * d1, w2 * d0 - w0 * d2, w0 * d1 - w1 * d0
    jdq[0] = ja[k, 0] + e1 * d2 - e2 * d1 + w1 * c2 - w2 * c1
    jdq[1] = ja[k, 1] + e2 * d0 - e0 * d2 + w2 * c0 - w0 * c2
    jdq[2] = ja[k, 2] + e0 * d1 - e1 * d0 + w0 * c1 - w1 * c0
    jdq[3], jdq[4], jdq[5] = e0, e1, e2


@njit(cache=True)
def chain_link_inertias(chain: tuple, wk: tuple) -> None:
    """World centres of mass wk.c and rotational inertias wk.iw = R I R^T of every link, after :func:`chain_fk`."""
    com, inertia = chain[4], chain[5]
    jr, jp, jc, jiw = wk[0], wk[1], wk[8], wk[9]
    for k in range(jr.shape[0]):
        r, ik, cl = jr[k], inertia[k], com[k]
        for i in range(3):
            jc[k, i] = jp[k, i] + r[i, 0] * cl[0] + r[i, 1] * cl[1] + r[i, 2] * cl[2]
        for i in range(3):  # iw = r (ik r^T), symmetric: fill the upper triangle and mirror it
            t0 = ik[0, 0] * r[i, 0] + ik[0, 1] * r[i, 1] + ik[0, 2] * r[i, 2]
            t1 = ik[1, 0] * r[i, 0] + ik[1, 1] * r[i, 1] + ik[1, 2] * r[i, 2]
            t2 = ik[2, 0] * r[i, 0] + ik[2, 1] * r[i, 1] + ik[2, 2] * r[i, 2]
            for j in range(i, 3):
                jiw[k, j, i] = jiw[k, i, j] = r[j, 0] * t0 + r[j, 1] * t1 + r[j, 2] * t2


@njit(cache=True)
def chain_rnea(chain: tuple, wk: tuple, qd: Array, qdd: Array, tau: Array) -> None:
    """tau = M(q) qdd + C(q, qd) qd + g(q) + armature * qdd (N m) after :func:`chain_fk` and
    :func:`chain_link_inertias` at q (recursive Newton-Euler, world axes; overwrites wk.w/dw/a)."""
    mass, armature, grav = chain[3], chain[6], chain[9]
    jp, jz, jw, jdw, ja, jf, jn, jc, jiw = wk[1], wk[2], wk[3], wk[4], wk[5], wk[6], wk[7], wk[8], wk[9]
    _propagate(wk, qd, qdd, -grav[0], -grav[1], -grav[2], True)
    nj = qd.shape[0]
    for k in range(nj):
        d0, d1, d2 = jc[k, 0] - jp[k, 0], jc[k, 1] - jp[k, 1], jc[k, 2] - jp[k, 2]
        w0, w1, w2 = jw[k, 0], jw[k, 1], jw[k, 2]
        e0, e1, e2 = jdw[k, 0], jdw[k, 1], jdw[k, 2]
        c0, c1, c2 = w1 * d2 - w2 * d1, w2 * d0 - w0 * d2, w0 * d1 - w1 * d0
        m = mass[k]
        jf[k, 0] = m * (ja[k, 0] + e1 * d2 - e2 * d1 + w1 * c2 - w2 * c1)
        jf[k, 1] = m * (ja[k, 1] + e2 * d0 - e0 * d2 + w2 * c0 - w0 * c2)
        jf[k, 2] = m * (ja[k, 2] + e0 * d1 - e1 * d0 + w0 * c1 - w1 * c0)
        iw = jiw[k]
        h0 = iw[0, 0] * w0 + iw[0, 1] * w1 + iw[0, 2] * w2
        h1 = iw[1, 0] * w0 + iw[1, 1] * w1 + iw[1, 2] * w2
        h2 = iw[2, 0] * w0 + iw[2, 1] * w1 + iw[2, 2] * w2
        # Moment about the joint origin: I dw + w x (I w) + d x f.
        jn[k, 0] = iw[0, 0] * e0 + iw[0, 1] * e1 + iw[0, 2] * e2 + w1 * h2 - w2 * h1 + d1 * jf[k, 2] - d2 * jf[k, 1]
        jn[k, 1] = iw[1, 0] * e0 + iw[1, 1] * e1 + iw[1, 2] * e2 + w2 * h0 - w0 * h2 + d2 * jf[k, 0] - d0 * jf[k, 2]
        jn[k, 2] = iw[2, 0] * e0 + iw[2, 1] * e1 + iw[2, 2] * e2 + w0 * h1 - w1 * h0 + d0 * jf[k, 1] - d1 * jf[k, 0]
    for k in range(nj - 1, -1, -1):
        if k < nj - 1:  # add the child's wrench, its moment moved from p_(k+1) to p_k
            d0, d1, d2 = jp[k + 1, 0] - jp[k, 0], jp[k + 1, 1] - jp[k, 1], jp[k + 1, 2] - jp[k, 2]
            f0, f1, f2 = jf[k + 1, 0], jf[k + 1, 1], jf[k + 1, 2]
            jf[k, 0] += f0
            jf[k, 1] += f1
            jf[k, 2] += f2
            jn[k, 0] += jn[k + 1, 0] + d1 * f2 - d2 * f1
            jn[k, 1] += jn[k + 1, 1] + d2 * f0 - d0 * f2
            jn[k, 2] += jn[k + 1, 2] + d0 * f1 - d1 * f0
        tau[k] = jz[k, 0] * jn[k, 0] + jz[k, 1] * jn[k, 1] + jz[k, 2] * jn[k, 2] + armature[k] * qdd[k]


@njit(cache=True)
def chain_crba(chain: tuple, wk: tuple, m_out: Array) -> None:
    """Joint-space inertia M(q) (nj, nj) + diag(armature) after :func:`chain_fk` and
    :func:`chain_link_inertias`: M_ij = sum over links k >= max(i, j) of
    m_k (z_i x (c_k - p_i)) . (z_j x (c_k - p_j)) + z_i . I_k z_j."""
    mass, armature = chain[3], chain[6]
    jp, jz, jc, jiw = wk[1], wk[2], wk[8], wk[9]
    nj = jp.shape[0]
    for i in range(nj):
        for j in range(i, nj):
            zi0, zi1, zi2 = jz[i, 0], jz[i, 1], jz[i, 2]
            zj0, zj1, zj2 = jz[j, 0], jz[j, 1], jz[j, 2]
            acc = 0.0
            for k in range(j, nj):
                a0, a1, a2 = jc[k, 0] - jp[i, 0], jc[k, 1] - jp[i, 1], jc[k, 2] - jp[i, 2]
                b0, b1, b2 = jc[k, 0] - jp[j, 0], jc[k, 1] - jp[j, 1], jc[k, 2] - jp[j, 2]
                u0, u1, u2 = zi1 * a2 - zi2 * a1, zi2 * a0 - zi0 * a2, zi0 * a1 - zi1 * a0
                v0, v1, v2 = zj1 * b2 - zj2 * b1, zj2 * b0 - zj0 * b2, zj0 * b1 - zj1 * b0
                iw = jiw[k]
                acc += mass[k] * (u0 * v0 + u1 * v1 + u2 * v2)
                acc += zi0 * (iw[0, 0] * zj0 + iw[0, 1] * zj1 + iw[0, 2] * zj2)
                acc += zi1 * (iw[1, 0] * zj0 + iw[1, 1] * zj1 + iw[1, 2] * zj2)
                acc += zi2 * (iw[2, 0] * zj0 + iw[2, 1] * zj1 + iw[2, 2] * zj2)
            if i == j:
                acc += armature[i]
            m_out[i, j] = acc
            m_out[j, i] = acc


class ChainModel:
    """Python access to the compiled chain (tests, reset-time work): quantities after :meth:`update`.

    ``p``, ``R``: EE position (m) and rotation; ``J`` (6, nj) and ``Jdot_qdot`` (6,) as in
    :class:`coop_envs.arm_model.ArmModel`; :meth:`rnea` and :meth:`mass_matrix` at the last q.
    """

    def __init__(self, model: pin.Model, frame: str) -> None:
        self.chain = chain_from_pinocchio(model, frame)
        self.nj = nj = self.chain.axis.shape[0]
        self.work = chain_work(nj)
        self.p, self.R = np.zeros(3), np.eye(3)
        self.J, self.Jdot_qdot = np.zeros((6, nj)), np.zeros(6)
        self.M, self.tau = np.zeros((nj, nj)), np.zeros(nj)

    def update(self, q: Array, qd: Array) -> None:
        """EE pose, J, J_dot qd and the link inertias at q (rad), qd (rad/s)."""
        q, qd = np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(qd, dtype=float)
        chain_fk(self.chain, q, self.work, self.p, self.R)
        chain_jacobian(self.work, self.p, self.J)
        chain_velocities(self.work, qd, self.p, self.Jdot_qdot)
        chain_link_inertias(self.chain, self.work)

    def rnea(self, qd: Array, qdd: Array) -> Array:
        """Inverse dynamics (N m) at the last updated q."""
        chain_rnea(self.chain, self.work, np.ascontiguousarray(qd, dtype=float),
                   np.ascontiguousarray(qdd, dtype=float), self.tau)
        return self.tau

    def mass_matrix(self) -> Array:
        """M(q) (kg m^2) at the last updated q."""
        chain_crba(self.chain, self.work, self.M)
        return self.M
