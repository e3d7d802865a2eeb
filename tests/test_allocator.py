"""Tests of coop_envs.allocator: constraint algebra, internal-wrench definitions, allocator, R33."""

from __future__ import annotations

import numpy as np
import pytest

from coop_envs import allocator as al
from coop_envs.geometry import grasp_matrix, grasp_pinv, matrix_to_quat, rotvec_to_matrix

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


def _contact_wrench(h_sum: Array, p: Array, p_o: Array, w_o: Array, m_blocks: Array, m_o: Array) -> Array:
    """EE-on-object wrenches h: M xdd = h_sum - h, M_o xdd_o = G h, xdd = G^T xdd_o + b (R34)."""
    g = grasp_matrix(p - p_o)
    m = _blkdiag(m_blocks)
    b = al.rigid_bias(p, p_o, w_o)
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
        np.testing.assert_allclose(
            np.eye(6 * n) - grasp_pinv(g) @ g, a.T @ np.linalg.solve(a @ a.T, a), atol=1e-12
        )


@pytest.mark.parametrize("n", range(2, 7))
def test_abar_annihilates_rigid_twists_only(n: int) -> None:
    """Abar xd = 0 for any rigid motion of the grasped set, and not for a generic twist."""
    rng = _rng(10 + n)
    p_o = rng.normal(size=3)
    p = p_o + _grasp_points(rng, n)
    a = al.relative_constraint_matrix(p)
    for _ in range(10):
        np.testing.assert_allclose(
            a @ _rigid_twists(p, p_o, rng.normal(size=3), rng.normal(size=3)), 0.0, atol=1e-12
        )
    assert np.linalg.norm(a @ rng.normal(size=6 * n)) > 1e-3


def _rigid_motion(t: float, p_o0: Array, body: Array, u1: Array, u2: Array) -> tuple[Array, Array, Array]:
    """p_o(t) = p_o0 + (0.3, -0.2, 0.1) t^2, R(t) = exp(S(u1 t)) exp(S(u2 t)): EE positions, twists, w."""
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
    h_x = _blkdiag(m_blocks) @ (grasp_matrix(p - p_o).T @ rng.normal(size=6) + al.rigid_bias(p, p_o, W_ROT))
    h_int_d = al.squeeze_wrench(p, p_o, 10.0)
    np.testing.assert_allclose(al.allocate(h_x, h_int_d, m_blocks, p, W_ROT), h_int_d, atol=1e-9)
    np.testing.assert_array_equal(al.nullspace_command(h_x, h_int_d), h_x + h_int_d)


def test_nullspace_command_leaks_motion_command_into_internal_wrench() -> None:
    """Generic h_x: the null-space command misses h^int,d (definition 2), the allocator's command does not."""
    rng = _rng(41)
    p_o = np.zeros(3)
    m_blocks = _random_blocks(rng, 4)
    h_x = rng.normal(scale=5.0, size=24)
    h_int_d = al.squeeze_wrench(SYMMETRIC_4, p_o, 10.0)
    leak = (
        al.internal_wrench_gauss(al.nullspace_command(h_x, h_int_d), SYMMETRIC_4, W_ROT, m_blocks) - h_int_d
    )
    assert np.abs(leak).max() > 0.5
    h_alloc = h_x + al.allocate(h_x, h_int_d, m_blocks, SYMMETRIC_4, W_ROT)
    np.testing.assert_allclose(
        al.internal_wrench_gauss(h_alloc, SYMMETRIC_4, W_ROT, m_blocks), h_int_d, atol=1e-9
    )


def _random_system(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    """Random object centre, grasp points, EE inertias, applied EE wrenches and angular velocity."""
    p_o = rng.normal(size=3)
    p = p_o + _grasp_points(rng, n)
    m_blocks = _random_blocks(rng, n)
    return p_o, p, m_blocks, rng.normal(scale=5.0, size=6 * n), rng.normal(size=3)


@pytest.mark.parametrize("n", [2, 4, 5])
def test_definitions_1_and_2_agree_for_massless_object(n: int) -> None:
    """Object removed (M_o = 0, so G h = 0): definition 1 of the contact wrench = definition 2 of h^Sigma."""
    rng = _rng(50 + n)
    p_o, p, m_blocks, h_sum, w_o = _random_system(rng, n)
    h = _contact_wrench(h_sum, p, p_o, w_o, m_blocks, np.zeros((6, 6)))
    np.testing.assert_allclose(
        al.internal_wrench_nullspace(h, p, p_o), al.internal_wrench_gauss(h_sum, p, w_o, m_blocks), atol=1e-9
    )


@pytest.mark.parametrize("n", [2, 4, 6])
def test_definition_2_is_oblique_projection(n: int) -> None:
    """Definition 2 = P_M (contact wrench) = P_M (definition 3), P_M the M^-1-weighted projector on Ker(G)."""
    rng = _rng(60 + n)
    p_o, p, m_blocks, h_sum, w_o = _random_system(rng, n)
    proj = _oblique_projector(p, m_blocks)
    h_int = al.internal_wrench_gauss(h_sum, p, w_o, m_blocks)
    h = _contact_wrench(h_sum, p, p_o, w_o, m_blocks, OBJECT_INERTIA)
    np.testing.assert_allclose(h_int, proj @ h, atol=1e-9)
    np.testing.assert_allclose(
        h_int, proj @ al.internal_wrench_reduced(h_sum, p, p_o, w_o, m_blocks), atol=1e-9
    )


@pytest.mark.parametrize("n", [2, 4])
def test_definitions_1_and_2_agree_for_scalar_inertias(n: int) -> None:
    """M_i = m I6 for all arms (P_M orthogonal): definitions 1 and 2 agree for a massive, rotating object."""
    rng = _rng(70 + n)
    p_o = np.zeros(3)
    p = SYMMETRIC_4[:n]
    m_blocks = _blocks([1.3] * n, [1.3] * n)
    h_sum = rng.normal(scale=5.0, size=6 * n)
    h = _contact_wrench(h_sum, p, p_o, W_ROT, m_blocks, OBJECT_INERTIA)
    np.testing.assert_allclose(
        al.internal_wrench_nullspace(h, p, p_o),
        al.internal_wrench_gauss(h_sum, p, W_ROT, m_blocks),
        atol=1e-9,
    )


@pytest.mark.parametrize("n", [2, 4])
def test_definitions_in_translation_with_equal_inertias(n: int) -> None:
    """Symmetric grasp, equal EEs, translation: defs 1, 2 give the squeeze, def 3 adds the push."""
    p_o = np.zeros(3)
    p = SYMMETRIC_4[:n]
    m_blocks = _blocks([1.0] * n, [0.01] * n)
    squeeze = al.squeeze_wrench(p, p_o, 10.0)
    push = np.tile([1.0, 2.0, -1.0, 0.0, 0.0, 0.0], n)
    h_sum = push + squeeze
    h = _contact_wrench(h_sum, p, p_o, np.zeros(3), m_blocks, OBJECT_INERTIA)
    np.testing.assert_allclose(al.internal_wrench_nullspace(h, p, p_o), squeeze, atol=1e-9)
    np.testing.assert_allclose(al.internal_wrench_gauss(h_sum, p, np.zeros(3), m_blocks), squeeze, atol=1e-9)
    np.testing.assert_allclose(
        al.internal_wrench_reduced(h_sum, p, p_o, np.zeros(3), m_blocks), h_sum, atol=1e-12
    )


@pytest.mark.parametrize("n", [2, 4])
def test_all_definitions_agree_in_steady_rotation(n: int) -> None:
    """Steady rotation, command M b + Abar^T z (sphere not accelerated): all definitions give Abar^T z."""
    rng = _rng(80 + n)
    p_o = np.zeros(3)
    p = SYMMETRIC_4[:n]
    m_blocks = _random_blocks(rng, n)
    h_int_d = al.internal_from_z(p, rng.normal(scale=5.0, size=6 * (n - 1)))
    h_sum = _blkdiag(m_blocks) @ al.rigid_bias(p, p_o, W_ROT) + h_int_d
    h = _contact_wrench(h_sum, p, p_o, W_ROT, m_blocks, OBJECT_INERTIA)
    np.testing.assert_allclose(al.internal_wrench_nullspace(h, p, p_o), h_int_d, atol=1e-9)
    np.testing.assert_allclose(al.internal_wrench_gauss(h_sum, p, W_ROT, m_blocks), h_int_d, atol=1e-9)
    np.testing.assert_allclose(al.internal_wrench_reduced(h_sum, p, p_o, W_ROT, m_blocks), h_int_d, atol=1e-9)


def test_definitions_1_and_2_differ_with_unequal_inertias() -> None:
    """N = 4, unequal EE masses, pure translational push: definitions 1 and 2 differ by more than 10 mN."""
    p_o = np.zeros(3)
    m_blocks = _blocks([1.0, 2.0, 1.5, 0.7], [0.01, 0.02, 0.015, 0.007])
    h_sum = np.tile([1.0, 2.0, -1.0, 0.0, 0.0, 0.0], 4) + al.squeeze_wrench(SYMMETRIC_4, p_o, 10.0)
    h = _contact_wrench(h_sum, SYMMETRIC_4, p_o, np.zeros(3), m_blocks, OBJECT_INERTIA)
    d1 = al.internal_wrench_nullspace(h, SYMMETRIC_4, p_o)
    d2 = al.internal_wrench_gauss(h_sum, SYMMETRIC_4, np.zeros(3), m_blocks)
    assert np.abs(d1 - d2).max() > 1e-2


def test_definitions_1_and_2_differ_under_angular_acceleration() -> None:
    """N = 2, equal non-scalar EE inertias, moments accelerating the rotation: definitions 1 and 2 differ."""
    p_o = np.zeros(3)
    p = SYMMETRIC_4[:2]
    m_blocks = _blocks([1.0, 1.0], [0.01, 0.01])
    h_sum = np.tile([0.0, 0.0, 0.0, 0.3, 0.0, 0.0], 2)
    h = _contact_wrench(h_sum, p, p_o, np.zeros(3), m_blocks, OBJECT_INERTIA)
    d1 = al.internal_wrench_nullspace(h, p, p_o)
    d2 = al.internal_wrench_gauss(h_sum, p, np.zeros(3), m_blocks)
    assert np.abs(d1 - d2).max() > 1e-2


def test_two_arm_internal_forces_are_opposite() -> None:
    """N = 2, definition 1: f_I2 = -f_I1 for random wrenches and grasps."""
    rng = _rng(90)
    for _ in range(10):
        p_o = rng.normal(size=3)
        p = p_o + _grasp_points(rng, 2)
        h_i = al.internal_wrench_nullspace(rng.normal(size=12), p, p_o)
        np.testing.assert_allclose(h_i[6:9], -h_i[0:3], atol=1e-12)


def test_squeeze_wrench_is_radial_and_internal() -> None:
    """Symmetric 4-arm grasp: squeeze forces have the given magnitude, point to the centre, lie in Ker(G)."""
    p_o = np.array([0.5, 0.0, 0.3])
    p = p_o + SYMMETRIC_4
    h = al.squeeze_wrench(p, p_o, 10.0).reshape(4, 6)
    np.testing.assert_allclose(h[:, 0:3], -10.0 * SYMMETRIC_4 / RADIUS, atol=1e-12)
    np.testing.assert_allclose(h[:, 3:6], 0.0, atol=1e-12)
    np.testing.assert_allclose(grasp_matrix(SYMMETRIC_4) @ h.ravel(), 0.0, atol=1e-12)


def test_stiffness_moment_vanishes_at_desired_orientation() -> None:
    """h^K has zero moment for R = R_d and the force K_t (p - p_d)."""
    rng = _rng(100)
    r_d = rotvec_to_matrix(rng.normal(size=3))
    p, p_d = rng.normal(size=3), rng.normal(size=3)
    h_k = al.geometric_stiffness_wrench(p, r_d, p_d, r_d, 800.0, 12.0)
    np.testing.assert_allclose(h_k, np.concatenate([800.0 * (p - p_d), np.zeros(3)]), atol=1e-12)


def test_stiffness_wrench_is_potential_gradient() -> None:
    """h^K = dV/dx by central differences (translation, world-frame rotation increments R -> exp(S(d)) R)."""
    rng = _rng(101)
    k_t, k_r, eps = 800.0, 12.0, 1e-6
    for _ in range(10):
        r, r_d = rotvec_to_matrix(rng.normal(size=3)), rotvec_to_matrix(rng.normal(size=3))
        p, p_d = rng.normal(size=3), rng.normal(size=3)
        grad = np.zeros(6)
        for k in range(3):
            e = eps * np.eye(3)[k]
            grad[k] = (
                al.stiffness_potential(p + e, r, p_d, r_d, k_t, k_r)
                - al.stiffness_potential(p - e, r, p_d, r_d, k_t, k_r)
            ) / (2 * eps)
            grad[3 + k] = (
                al.stiffness_potential(p, rotvec_to_matrix(e) @ r, p_d, r_d, k_t, k_r)
                - al.stiffness_potential(p, rotvec_to_matrix(-e) @ r, p_d, r_d, k_t, k_r)
            ) / (2 * eps)
        np.testing.assert_allclose(al.geometric_stiffness_wrench(p, r, p_d, r_d, k_t, k_r), grad, atol=1e-6)


def test_stiffness_moment_equals_quaternion_form() -> None:
    """Moment = 2 K_r eta eps of the unit quaternion of R R_d^T (Caccavale et al. 2008, isotropic)."""
    rng = _rng(102)
    for _ in range(10):
        r, r_d = rotvec_to_matrix(rng.normal(size=3)), rotvec_to_matrix(rng.normal(size=3))
        q = matrix_to_quat(r @ r_d.T)
        moment = al.geometric_stiffness_wrench(np.zeros(3), r, np.zeros(3), r_d, 1.0, 12.0)[3:]
        np.testing.assert_allclose(moment, 2.0 * 12.0 * q[0] * q[1:], atol=1e-12)


def _open_question(p_d: Array, m_blocks: Array, rotvec: Array, k_r: float, translation: Array) -> Array:
    n = p_d.shape[0]
    r_d = np.array([rotvec_to_matrix(np.array([0.3, -0.2, 0.1]) * i) for i in range(n)])
    return al.open_question_residual(
        p_d, r_d, rotvec_to_matrix(rotvec), np.zeros(3), translation, m_blocks, 1000.0, k_r
    )


@pytest.mark.parametrize("n", range(2, 7))
def test_open_question_pure_translation(n: int) -> None:
    """R33, pure translation error: Abar M^-1 h^K = 0 for equal EE masses, nonzero for unequal ones."""
    rng = _rng(110 + n)
    p_d = _grasp_points(rng, n)
    t = np.array([0.01, 0.02, -0.01])
    np.testing.assert_allclose(
        _open_question(p_d, _blocks([1.0] * n, [0.01] * n), np.zeros(3), 10.0, t), 0.0, atol=1e-12
    )
    assert np.abs(_open_question(p_d, _random_blocks(rng, n), np.zeros(3), 10.0, t)).max() > 0.1


@pytest.mark.parametrize("n", range(2, 7))
def test_open_question_rotation_creates_internal_wrench(n: int) -> None:
    """R33, random rotations of random grasps: Abar M^-1 h^K != 0 for equal and for unequal inertias."""
    rng = _rng(120 + n)
    for m_blocks in (_blocks([1.0] * n, [0.01] * n), _random_blocks(rng, n)):
        for _ in range(10):
            p_d = _grasp_points(rng, n)
            rotvec = rng.uniform(0.05, 0.5) * rng.normal(size=3)
            assert (
                np.abs(_open_question(p_d, m_blocks, rotvec, 50.0, rng.normal(scale=0.01, size=3))).max()
                > 1e-2
            )


def test_open_question_closed_form() -> None:
    """Equal inertias: force rows (K_t/m)(Q - I) d + (K_r/j) sin(th) (Q d) x u (d: desired dr_j1), moment 0"""
    rng = _rng(130)
    n, m, j, k_t, k_r = 4, 1.0, 0.01, 1000.0, 50.0
    p_d = _grasp_points(rng, n)
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    th = 0.4
    q = rotvec_to_matrix(th * u)
    res = _open_question(p_d, _blocks([m] * n, [j] * n), th * u, k_r, np.zeros(3)).reshape(n - 1, 6)
    d = p_d[1:] - p_d[0]
    expected = (k_t / m) * d @ (q - np.eye(3)).T + (k_r / j) * np.sin(th) * np.cross(d @ q.T, u)
    np.testing.assert_allclose(res[:, 0:3], expected, atol=1e-9)
    np.testing.assert_allclose(res[:, 3:6], 0.0, atol=1e-9)


@pytest.mark.parametrize(("k_r", "order"), [(10.0, 2), (50.0, 1)])
def test_open_question_order_in_rotation_angle(k_r: float, order: int) -> None:
    """Residual ~ th^2 if K_t/m = K_r/j (1000/1 = 10/0.01), ~ th otherwise (symmetric N = 4, axis (0,1,1))."""
    m_blocks = _blocks([1.0] * 4, [0.01] * 4)
    axis = np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)
    small, large = (
        np.abs(_open_question(SYMMETRIC_4, m_blocks, th * axis, k_r, np.zeros(3))).max()
        for th in (1e-3, 1e-2)
    )
    assert large / small == pytest.approx(10.0**order, rel=0.02)
