"""Tests of coop_envs.allocator: constraint algebra, internal-wrench definitions, allocator, R33."""

from __future__ import annotations

import numpy as np
import pytest

from coop_envs import allocator as al
from coop_envs.geometry import grasp_matrix, grasp_pinv, matrix_to_quat, rotvec_to_matrix, skew

Array = np.ndarray
RADIUS = 0.1  # sphere radius (m)
SYMMETRIC_4 = RADIUS * np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
OBJECT_INERTIA = np.diag([0.1, 0.1, 0.1, 4e-4, 4e-4, 4e-4])  # 0.1 kg sphere of radius 0.1 m
W_ROT = np.array([0.0, 0.4, 0.4])  # rad/s, the report's rotation


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def _grasp_points(rng: np.random.Generator, n: int) -> Array:
    v = rng.normal(size=(n, 3))
    return RADIUS * v / np.linalg.norm(v, axis=1, keepdims=True)


def _blocks(masses: list[float] | Array, inertias: list[float] | Array) -> Array:
    return np.array([np.diag([m, m, m, j, j, j]) for m, j in zip(masses, inertias, strict=True)])


def _random_blocks(rng: np.random.Generator, n: int) -> Array:
    return _blocks(rng.uniform(0.5, 3.0, n), rng.uniform(0.005, 0.03, n))


def _blkdiag(m_blocks: Array) -> Array:
    n = m_blocks.shape[0]
    out = np.zeros((6 * n, 6 * n))
    for i in range(n):
        out[6 * i : 6 * i + 6, 6 * i : 6 * i + 6] = m_blocks[i]
    return out


def _centripetal(p: Array, p_o: Array, w_o: Array) -> Array:
    """b = [S(w)^2 r_i; 0]: EE accelerations of a rigid motion with zero object acceleration."""
    b = np.zeros((p.shape[0], 6))
    b[:, 0:3] = (p - p_o) @ (skew(w_o) @ skew(w_o)).T
    return b.ravel()


def _contact_wrench(h_sum: Array, p: Array, p_o: Array, w_o: Array, m_blocks: Array, m_o: Array) -> Array:
    """EE-on-object wrenches of the full system M xdd = h_sum - h, M_o xdd_o = G h, xdd = G^T xdd_o + b (R34)."""
    g = grasp_matrix(p - p_o)
    m = _blkdiag(m_blocks)
    b = _centripetal(p, p_o, w_o)
    xdd_o = np.linalg.solve(m_o + g @ m @ g.T, g @ h_sum - g @ m @ b)
    return h_sum - m @ (g.T @ xdd_o + b)


def _oblique_projector(p: Array, m_blocks: Array) -> Array:
    """P_M = Abar^T (Abar M^-1 Abar^T)^-1 Abar M^-1."""
    a = al.relative_constraint_matrix(p)
    m_inv = np.linalg.inv(_blkdiag(m_blocks))
    return a.T @ np.linalg.solve(a @ m_inv @ a.T, a @ m_inv)


def _rigid_twists(p: Array, p_o: Array, v_o: Array, w_o: Array) -> Array:
    return np.concatenate([np.concatenate([v_o + np.cross(w_o, pi - p_o), w_o]) for pi in p])


@pytest.mark.parametrize("n", range(2, 7))
def test_kernel_of_grasp_matrix_is_image_of_abar_transpose(n: int) -> None:
    """Ker(G) = Im(Abar^T): G Abar^T = 0, ranks 6 and 6(N-1) add up to 6N, equal projectors."""
    rng = _rng(n)
    for _ in range(10):
        p_o = rng.normal(size=3)
        p = p_o + _grasp_points(rng, n)
        g = grasp_matrix(p - p_o)
        a = al.relative_constraint_matrix(p)
        assert a.shape == (6 * (n - 1), 6 * n)
        np.testing.assert_allclose(g @ a.T, 0.0, atol=1e-12)
        assert np.linalg.matrix_rank(a) == 6 * (n - 1)
        assert np.linalg.matrix_rank(g) == 6
        assert np.linalg.matrix_rank(np.vstack([g, a])) == 6 * n
        np.testing.assert_allclose(np.eye(6 * n) - grasp_pinv(g) @ g, a.T @ np.linalg.solve(a @ a.T, a), atol=1e-12)


@pytest.mark.parametrize("n", range(2, 7))
def test_abar_annihilates_rigid_twists_only(n: int) -> None:
    """Abar xd = 0 for any rigid motion of the grasped set, and not for a generic twist."""
    rng = _rng(10 + n)
    p_o = rng.normal(size=3)
    p = p_o + _grasp_points(rng, n)
    a = al.relative_constraint_matrix(p)
    for _ in range(10):
        np.testing.assert_allclose(a @ _rigid_twists(p, p_o, rng.normal(size=3), rng.normal(size=3)), 0.0, atol=1e-12)
    assert np.linalg.norm(a @ rng.normal(size=6 * n)) > 1e-3


def _rigid_motion(t: float, p_o0: Array, body: Array, u1: Array, u2: Array) -> tuple[Array, Array, Array]:
    """Object at p_o(t) = p_o0 + (0.3, -0.2, 0.1) t^2, R(t) = exp(S(u1 t)) exp(S(u2 t)); EE positions, twists, w."""
    r1 = rotvec_to_matrix(u1 * t)
    r = r1 @ rotvec_to_matrix(u2 * t)
    acc = np.array([0.3, -0.2, 0.1])
    p_o, v_o = p_o0 + acc * t * t, 2.0 * acc * t
    w = u1 + r1 @ u2
    p = p_o + body @ r.T
    return p, _rigid_twists(p, p_o, v_o, w), w


@pytest.mark.parametrize("n", [2, 4, 6])
def test_bias_matches_finite_differences(n: int) -> None:
    """bbar = -dAbar/dt xd = Abar xdd along a rigid motion with angular acceleration (central differences)."""
    rng = _rng(20 + n)
    p_o0, body, u1, u2 = rng.normal(size=3), _grasp_points(rng, n), rng.normal(size=3), rng.normal(size=3)
    t, dt = 0.37, 1e-5
    p, xd, w = _rigid_motion(t, p_o0, body, u1, u2)
    p_plus, xd_plus, _ = _rigid_motion(t + dt, p_o0, body, u1, u2)
    p_minus, xd_minus, _ = _rigid_motion(t - dt, p_o0, body, u1, u2)
    bbar = al.constraint_bias(p, w)
    assert np.linalg.norm(bbar) > 1e-2
    a_dot = (al.relative_constraint_matrix(p_plus) - al.relative_constraint_matrix(p_minus)) / (2 * dt)
    np.testing.assert_allclose(-a_dot @ xd, bbar, atol=1e-7)
    xdd = (xd_plus - xd_minus) / (2 * dt)
    np.testing.assert_allclose(al.relative_constraint_matrix(p) @ xdd, bbar, atol=1e-7)


@pytest.mark.parametrize("n", range(2, 7))
@pytest.mark.parametrize("w_o", [np.zeros(3), W_ROT])
def test_allocator_command_has_desired_internal_wrench(n: int, w_o: Array) -> None:
    """Definition 2 of h_x + h_w equals Abar^T z exactly, for random h_x, z; h_w lies in Ker(G)."""
    rng = _rng(30 + n)
    for _ in range(10):
        p_o = rng.normal(size=3)
        p = p_o + _grasp_points(rng, n)
        m_blocks = _random_blocks(rng, n)
        h_x = rng.normal(scale=5.0, size=6 * n)
        h_int_d = al.internal_from_z(p, rng.normal(scale=5.0, size=6 * (n - 1)))
        h_w = al.allocate(h_x, h_int_d, m_blocks, p, w_o)
        np.testing.assert_allclose(al.internal_wrench_gauss(h_x + h_w, p, w_o, m_blocks), h_int_d, atol=1e-9)
        np.testing.assert_allclose(grasp_matrix(p - p_o) @ h_w, 0.0, atol=1e-9)


def test_allocator_adds_desired_wrench_for_internal_free_motion_command() -> None:
    """For h_x = M (G^T a_o + b), free of internal wrench (Abar M^-1 h_x = bbar), h_w = h^int,d."""
    rng = _rng(40)
    p_o = np.zeros(3)
    p = _grasp_points(rng, 4)
    m_blocks = _random_blocks(rng, 4)
    h_x = _blkdiag(m_blocks) @ (grasp_matrix(p - p_o).T @ rng.normal(size=6) + _centripetal(p, p_o, W_ROT))
    h_int_d = al.squeeze_wrench(p, p_o, 10.0)
    np.testing.assert_allclose(al.allocate(h_x, h_int_d, m_blocks, p, W_ROT), h_int_d, atol=1e-9)
    np.testing.assert_allclose(al.nullspace_command(h_x, h_int_d), h_x + h_w_expected(h_x, h_int_d), atol=0)


def h_w_expected(h_x: Array, h_int_d: Array) -> Array:
    """The null-space approach adds the desired internal wrench unchanged."""
    return h_int_d


def test_nullspace_command_leaks_motion_command_into_internal_wrench() -> None:
    """With a generic h_x the null-space command's internal wrench (definition 2) misses h^int,d; the allocator's does not."""
    rng = _rng(41)
    p_o = np.zeros(3)
    m_blocks = _random_blocks(rng, 4)
    h_x = rng.normal(scale=5.0, size=24)
    h_int_d = al.squeeze_wrench(SYMMETRIC_4, p_o, 10.0)
    leak = al.internal_wrench_gauss(al.nullspace_command(h_x, h_int_d), SYMMETRIC_4, W_ROT, m_blocks) - h_int_d
    assert np.abs(leak).max() > 0.5
    h_alloc = h_x + al.allocate(h_x, h_int_d, m_blocks, SYMMETRIC_4, W_ROT)
    np.testing.assert_allclose(al.internal_wrench_gauss(h_alloc, SYMMETRIC_4, W_ROT, m_blocks), h_int_d, atol=1e-9)
