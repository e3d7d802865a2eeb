"""Joint accelerations of a redundant arm: task-space inverse dynamics plus a null-space posture PD.

For an arm with nj > 6 joints the task (the EE's 6-D acceleration command ``rhs`` = u - J_dot qd of
T3.18/T3.19) leaves nj - 6 joint directions free. Khatib's dynamically consistent resolution
(docs/nullspace.md derives it):

    Lambda = (J M^-1 J^T)^-1,   J_bar = M^-1 J^T Lambda,   qdd_0 = K_p (q_p - q) - K_d qd,
    qdd    = J_bar rhs + (I - J_bar J) qdd_0  =  qdd_0 + J_bar (rhs - J qdd_0),

so that J qdd = rhs whatever the posture gains, and the posture torque M (I - J_bar J) qdd_0 =
N^T M qdd_0 (N^T = I - J^T J_bar^T) produces no EE acceleration (J M^-1 N^T = 0): the posture PD
cannot disturb the EE's motion or the wrench it exerts. The joint torques are then
tau = M qdd + C qd + g + J^T h as for 6 joints.

Near a singularity (sqrt(det(J J^T)) < ``singular_det``, which is |det J| for a square J, the 6-DOF
criterion) J M^-1 J^T + lambda^2 I replaces J M^-1 J^T (damped least squares, weighted by M^-1).

Everything is compiled with Numba, in scalar loops over preallocated work arrays (no allocation):
M and J M^-1 J^T are factorised by Cholesky. Units: rad, rad/s, rad/s^2; K_p [1/s^2], K_d [1/s].
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from coop_envs.baselines.linalg import cholesky, cholesky_solve, inverse_task_inertia
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]


class NullspaceWork(NamedTuple):
    """Work arrays of :func:`nullspace_qdd` for nj joints."""

    chol_m: Array  # (nj, nj) Cholesky factor of M
    y: Array  # (nj, 6) M^-1 J^T
    a: Array  # (6, 6) J M^-1 J^T (+ lambda^2 I), then its Cholesky factor
    jjt: Array  # (6, 6) J J^T, then its Cholesky factor
    qdd0: Array  # (nj,) posture acceleration
    z: Array  # (6,)


def nullspace_work(nj: int) -> NullspaceWork:
    """Preallocated work arrays for an arm of ``nj`` joints."""
    return NullspaceWork(
        np.zeros((nj, nj)), np.zeros((nj, 6)), np.zeros((6, 6)), np.zeros((6, 6)), np.zeros(nj), np.zeros(6)
    )


@njit(cache=True)
def nullspace_qdd(
    jac: Array,
    mass: Array,
    rhs: Array,
    q: Array,
    qd: Array,
    q_posture: Array,
    kp: Array,
    kd: Array,
    singular_det: float,
    lam2: float,
    work: tuple,
    qdd_out: Array,
) -> int:
    """qdd = qdd_0 + M^-1 J^T (J M^-1 J^T)^-1 (rhs - J qdd_0) (see module docstring); returns 1 if damped.

    jac (6, nj) geometric Jacobian; mass (nj, nj) symmetric M(q); rhs (6,) task acceleration minus
    J_dot qd; q, qd, q_posture (nj,); kp, kd (nj,) posture gains; work from :func:`nullspace_work`.
    """
    chol_m, y, a, jjt, qdd0, z = work
    nj = q.shape[0]
    inverse_task_inertia(jac, mass, nj, chol_m, y, qdd_out, a)  # qdd_out: scratch, overwritten below
    for r in range(6):
        for c in range(6):
            t = 0.0
            for k in range(nj):
                t += jac[r, k] * jac[c, k]
            jjt[r, c] = t
    damped = 0
    if math.sqrt(max(cholesky(jjt, 6), 0.0)) < singular_det:
        damped = 1
        for r in range(6):
            a[r, r] += lam2
    cholesky(a, 6)
    for i in range(nj):
        qdd0[i] = kp[i] * (q_posture[i] - q[i]) - kd[i] * qd[i]
    for r in range(6):
        s = rhs[r]
        for k in range(nj):
            s -= jac[r, k] * qdd0[k]
        z[r] = s
    cholesky_solve(a, z, z, 6)
    for i in range(nj):
        s = qdd0[i]
        for c in range(6):
            s += y[i, c] * z[c]
        qdd_out[i] = s
    return damped
