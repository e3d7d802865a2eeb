"""Rotations, orientation errors and grasp-matrix algebra (thesis ch. 3, spec controllers.md).

Conventions: vectors and wrenches in world axes; a wrench is [force (N); moment (N m)]; a twist is
[linear velocity (m/s); angular velocity (rad/s)]; rotation matrices map body to world axes.
Everything here is plain numpy on small arrays and allocation-light enough for a 1 kHz loop.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


_SKEW_INDEX = np.array([[0, 2, 1], [2, 0, 0], [1, 0, 0]])
_SKEW_SIGN = np.array([[0.0, -1.0, 1.0], [1.0, 0.0, -1.0], [-1.0, 1.0, 0.0]])
_EYE3 = np.eye(3)
_VEE_PLUS = np.array([7, 2, 3])  # flat indices of m[2,1], m[0,2], m[1,0]
_VEE_MINUS = np.array([5, 6, 1])  # flat indices of m[1,2], m[2,0], m[0,1]


def skew(x: Array) -> Array:
    """S(x): the 3x3 skew-symmetric matrix with S(x) y = x cross y; x (..., 3) -> (..., 3, 3)."""
    return x[..., _SKEW_INDEX] * _SKEW_SIGN


def _swap(m: Array) -> Array:
    return np.swapaxes(m, -1, -2)


def orientation_error(r_a: Array, r_b: Array) -> Array:
    """e(R_a, R_b) = 1/2 (n_a x n_b + s_a x s_b + a_a x a_b) (T3.13), world axes.

    Equals sin(angle) * axis of the rotation R_b R_a^T that takes frame a to frame b. Computed as
    1/2 vee(R_b R_a^T - R_a R_b^T), since sum_k a_k x b_k = vee(R_b R_a^T - R_a R_b^T).
    Broadcasts over leading axes: (..., 3, 3) -> (..., 3).
    """
    m = (r_b @ _swap(r_a)).reshape(*r_a.shape[:-2], 9)
    return 0.5 * (m[..., _VEE_PLUS] - m[..., _VEE_MINUS])


def rotvec_to_matrix(rv: Array) -> Array:
    """Exponential map: rotation vector (rad, world axes) to rotation matrix (Rodrigues).

    Scalar arithmetic: on a single 3-vector this is several times faster than numpy's array ops.
    """
    x, y, z = float(rv[0]), float(rv[1]), float(rv[2])
    th2 = x * x + y * y + z * z
    if th2 < 1e-16:  # second-order Taylor expansion
        s, c = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        s, c = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    return np.array(
        [
            [1.0 - c * (y * y + z * z), c * x * y - s * z, c * x * z + s * y],
            [c * x * y + s * z, 1.0 - c * (x * x + z * z), c * y * z - s * x],
            [c * x * z - s * y, c * y * z + s * x, 1.0 - c * (x * x + y * y)],
        ]
    )


def matrix_to_rotvec(r: Array) -> Array:
    """Logarithm map: rotation matrix to rotation vector (rad), for angles below pi."""
    c = np.clip(0.5 * (np.trace(r) - 1.0), -1.0, 1.0)
    theta = float(np.arccos(c))
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if theta < 1e-9:
        return 0.5 * w
    return theta / (2.0 * np.sin(theta)) * w


def quat_to_matrix(q: Array) -> Array:
    """Unit quaternion [w, x, y, z] (MuJoCo order) to rotation matrix."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(r: Array) -> Array:
    """Rotation matrix to unit quaternion [w, x, y, z] with w >= 0."""
    tr = np.trace(r)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = np.empty(4)
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def grasp_matrix(r: Array) -> Array:
    """G = [G_1 ... G_n], G_i = [[I, 0], [S(r_i), I]] (T3.9); r: (n, 3) grasp vectors p_i - p_o.

    G maps the stacked wrenches h = [h_1; ...; h_n] (at the grasp points) to the net wrench on the
    object about its centre. Shape (6, 6n).
    """
    n = r.shape[0]
    g = np.zeros((6, n, 6))
    g[:3, :, :3] = _EYE3[:, None, :]
    g[3:, :, 3:] = _EYE3[:, None, :]
    g[3:, :, :3] = np.swapaxes(skew(r), 0, 1)
    return g.reshape(6, 6 * n)


def grasp_pinv(g: Array) -> Array:
    """Moore-Penrose inverse G^+ = G^T (G G^T)^-1 (G has full row rank for n >= 1)."""
    return g.T @ np.linalg.inv(g @ g.T)


def internal_wrench(h: Array, r: Array) -> Array:
    """h_I = (I - G^+ G) h (T3.43): the part of the stacked wrenches in the null space of G.

    h: stacked EE-on-object wrenches, shape (6n,); r: grasp vectors, shape (n, 3). Returns (6n,).
    """
    g = grasp_matrix(r)
    return h - g.T @ np.linalg.solve(g @ g.T, g @ h)


def min_jerk(s: float) -> tuple[float, float, float]:
    """Minimum-jerk (quintic) blend at normalised time s in [0, 1]: value, d/ds, d2/ds2."""
    if s <= 0.0:
        return 0.0, 0.0, 0.0
    if s >= 1.0:
        return 1.0, 0.0, 0.0
    s2 = s * s
    s3 = s2 * s
    return (
        10 * s3 - 15 * s3 * s + 6 * s3 * s2,
        30 * s2 - 60 * s3 + 30 * s3 * s,
        60 * s - 180 * s2 + 120 * s3,
    )

