"""Small dense linear algebra for the compiled controllers (Numba): k x k systems on preallocated
scratch (k <= max(6, nj)), scalar loops, no allocation and no np.linalg.

Used by the cascade kernel (:mod:`coop_envs.baselines.kernel`) and the redundant arms' null-space
resolution (:mod:`coop_envs.baselines.nullspace`), so that both compute the same quantity with the same
operations in the same order.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from coop_envs import jit

Array = NDArray[np.float64]
jit.install_compile_notice()


@njit(cache=True)
def cholesky(a: Array, k: int) -> float:
    """In place: the lower Cholesky factor L of the SPD a[:k, :k], its strict upper triangle zeroed;
    returns det(a) (0, with a partly factorised, if a is not positive definite)."""
    det = 1.0
    for j in range(k):
        s = a[j, j]
        for m in range(j):
            s -= a[j, m] * a[j, m]
        if s <= 0.0:
            return 0.0
        d = math.sqrt(s)
        det *= s
        a[j, j] = d
        for i in range(j + 1, k):
            s = a[i, j]
            for m in range(j):
                s -= a[i, m] * a[j, m]
            a[i, j] = s / d
        for i in range(j):
            a[i, j] = 0.0
    return det


@njit(cache=True)
def cholesky_solve(lf: Array, b: Array, x: Array, k: int) -> None:
    """x = (L L^T)^-1 b with L the factor from :func:`cholesky` (x may alias b)."""
    for i in range(k):
        s = b[i]
        for m in range(i):
            s -= lf[i, m] * x[m]
        x[i] = s / lf[i, i]
    for i in range(k - 1, -1, -1):
        s = x[i]
        for m in range(i + 1, k):
            s -= lf[m, i] * x[m]
        x[i] = s / lf[i, i]


@njit(cache=True)
def inverse_task_inertia(jac: Array, mass: Array, nj: int, chol: Array, y: Array, col: Array, out: Array) -> None:
    """out = J M^-1 J^T (6 x 6, the inverse of the task-space inertia Lambda, T4.14) for the geometric
    Jacobian jac (6, nj) and the joint-space inertia mass (nj, nj); leaves the Cholesky factor of M in
    ``chol`` (nj, nj) and Y = M^-1 J^T in ``y`` (nj, 6); col: scratch (nj,)."""
    for a in range(nj):
        for b in range(nj):
            chol[a, b] = mass[a, b]
    cholesky(chol, nj)
    for c in range(6):  # column c of Y
        for a in range(nj):
            col[a] = jac[c, a]
        cholesky_solve(chol, col, col, nj)
        for a in range(nj):
            y[a, c] = col[a]
    for r in range(6):
        for c in range(6):
            acc = 0.0
            for a in range(nj):
                acc += jac[r, a] * y[a, c]
            out[r, c] = acc


@njit(cache=True)
def lu_factor(a: Array, piv: NDArray[np.int64], k: int) -> float:
    """In place LU with partial pivoting of a[:k, :k]; returns det(a)."""
    det = 1.0
    for j in range(k):
        p = j
        big = abs(a[j, j])
        for i in range(j + 1, k):
            if abs(a[i, j]) > big:
                big, p = abs(a[i, j]), i
        piv[j] = p
        if p != j:
            det = -det
            for m in range(k):
                a[j, m], a[p, m] = a[p, m], a[j, m]
        d = a[j, j]
        det *= d
        if d == 0.0:
            continue
        for i in range(j + 1, k):
            f = a[i, j] / d
            a[i, j] = f
            for m in range(j + 1, k):
                a[i, m] -= f * a[j, m]
    return det


@njit(cache=True)
def lu_solve(lu: Array, piv: NDArray[np.int64], b: Array, x: Array, k: int) -> None:
    """x = a^-1 b from :func:`lu_factor` (x may alias b)."""
    for i in range(k):
        x[i] = b[i]
    for j in range(k):
        p = piv[j]
        if p != j:
            x[j], x[p] = x[p], x[j]
    for i in range(k):
        s = x[i]
        for m in range(i):
            s -= lu[i, m] * x[m]
        x[i] = s
    for i in range(k - 1, -1, -1):
        s = x[i]
        for m in range(i + 1, k):
            s -= lu[i, m] * x[m]
        x[i] = s / lu[i, i]


@njit(cache=True)
def spd_inverse(a: Array, out: Array, col: Array, k: int) -> None:
    """out = a^-1 for SPD a (a is overwritten by its Cholesky factor); col: scratch (k,)."""
    cholesky(a, k)
    for j in range(k):
        for i in range(k):
            col[i] = 1.0 if i == j else 0.0
        cholesky_solve(a, col, col, k)
        for i in range(k):
            out[i, j] = col[i]


@njit(cache=True)
def matvec6(m: Array, v: Array, out: Array, s: float) -> None:
    """out = s * m v for 6x6 m."""
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += m[i, j] * v[j]
        out[i] = s * acc
