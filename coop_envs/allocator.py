"""Internal-wrench definitions and the internal-force allocator for N rigidly grasping arms.

Implements spec controllers.md section 4 (the De Pascali / Erhart report, equations R26-R34) for
"ideal" manipulators whose end-effectors (EEs) are free 6-DOF bodies with task-space inertia M_i:
M_i xdd_i = h_i^Sigma - h_i, where h_i^Sigma is the total wrench applied to EE body i (actuation,
gravity, ...) and h_i the wrench EE i exerts on the object at its grasp point.

Conventions (as in coop_envs.geometry):
- world axes throughout; positions in m, forces in N, moments in N m;
- stacked EE wrenches h = [f_1; mu_1; ...; f_N; mu_N], shape (6N,), each the wrench EE i exerts
  on the object at its grasp point p_i (moment about p_i);
- stacked EE twists xd = [v_1; w_1; ...; v_N; w_N] (m/s, rad/s), accelerations likewise;
- p: EE (grasp-point) positions, shape (N, 3); p_o: object centre, shape (3,); grasp vectors
  r_i = p_i - p_o; m_blocks: EE inertias M_i, shape (N, 6, 6) (kg and kg m^2 blocks).

Sign conventions settled here (the report's OCR signs are not legible):
- R28 rows follow from v_j = v_1 + w x (p_j - p_1), w_j = w_1, i.e. v_j - v_1 + S(dr_j1) w_1 = 0.
- Gauss's principle applied to M xdd = h^Sigma + h^c subject to Abar xdd = bbar gives the
  constraint wrench acting ON the EE bodies, h^c = Abar^T (Abar M^-1 Abar^T)^-1 (bbar -
  Abar M^-1 h^Sigma) (R29 as printed). By Newton's third law the EEs exert -h^c on the object;
  every internal wrench returned below is in that "EE on object" convention, so that all three
  definitions can be compared with the measured h, and a squeeze has forces pointing to the centre.
- In that convention the allocator R32 reads h_w = Abar^T (Abar M^-1 Abar^T)^-1 (bbar -
  Abar M^-1 (h^x - h^int,d)) (the report prints "+ h^int,d"; with "+" a motion command free of
  internal wrench would give h_w = -h^int,d, contradicting the report's own "h_w^x = h^int,d").

Answer to the report's open question R33 (does Abar M^-1 h^K vanish?): no, in general; it
vanishes exactly only for pure translation with equal EE masses, and to first order in the
rotation angle only if K_t/m_i = K_r/j_i is the same for all arms. Derivation and numbers in
docs/open_question.md.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from coop_envs import core
from coop_envs.geometry import internal_wrench, orientation_error, skew

if TYPE_CHECKING:
    from coop_envs.env import CoopImpedanceEnv

Array = NDArray[np.float64]


def relative_constraint_matrix(p: Array) -> Array:
    """Abar (R28): rigid-grasp constraints between the EEs with the object eliminated.

    One 6-row block per arm j = 2..N, on the stacked EE twists (world axes):
    [[-I3, S(dr_j1), ..., I3 (arm j), 0], [0, -I3, ..., 0, I3 (arm j)]], dr_j1 = p_j - p_1 (m),
    so that Abar xd = 0 exactly for any rigid-body motion of the grasped set. p: (N, 3).
    Returns shape (6(N-1), 6N); Im(Abar^T) = Ker(G).
    """
    n = p.shape[0]
    a = np.zeros((6 * (n - 1), 6 * n))
    eye = np.eye(3)
    for k, j in enumerate(range(1, n)):
        rows = slice(6 * k, 6 * k + 3), slice(6 * k + 3, 6 * k + 6)
        a[rows[0], 0:3] = -eye
        a[rows[0], 3:6] = skew(p[j] - p[0])
        a[rows[0], 6 * j : 6 * j + 3] = eye
        a[rows[1], 3:6] = -eye
        a[rows[1], 6 * j + 3 : 6 * j + 6] = eye
    return a


def constraint_bias(p: Array, w_o: Array) -> Array:
    """bbar: velocity-product term of the acceleration-level constraint Abar xdd = bbar (R28/R29).

    Differentiating Abar xd = 0 along a rigid motion with angular velocity w_o (rad/s, world) gives
    bbar = -Abar_dot xd; block j is [S(w_o)^2 dr_j1; 0] (m/s^2), the relative centripetal
    acceleration of grasp point j with respect to grasp point 1. Returns shape (6(N-1),).
    """
    s2 = skew(w_o) @ skew(w_o)
    b = np.zeros((p.shape[0] - 1, 6))
    b[:, 0:3] = (p[1:] - p[0]) @ s2.T
    return b.ravel()


def rigid_bias(p: Array, p_o: Array, w_o: Array) -> Array:
    """b = [S(w_o)^2 r_1; 0; ...; S(w_o)^2 r_N; 0] (m/s^2, rad/s^2), r_i = p_i - p_o (R26 b', R33, R34).

    The EE accelerations of a rigid motion with angular velocity w_o (rad/s) and zero object
    acceleration, so that xdd = G^T xdd_o + b; Abar b = bbar. Returns (6N,).
    """
    b = np.zeros((p.shape[0], 6))
    b[:, 0:3] = (p - p_o) @ (skew(w_o) @ skew(w_o)).T
    return b.ravel()


def _block_diag_inverse(m_blocks: Array) -> Array:
    """M^-1 for M = blkdiag(M_1, ..., M_N); m_blocks: (N, 6, 6). Returns (6N, 6N)."""
    n = m_blocks.shape[0]
    out = np.zeros((6 * n, 6 * n))
    for i in range(n):
        out[6 * i : 6 * i + 6, 6 * i : 6 * i + 6] = np.linalg.inv(m_blocks[i])
    return out


def _gauss_constraint_wrench(a: Array, m_inv: Array, rhs: Array) -> Array:
    """Abar^T (Abar M^-1 Abar^T)^-1 rhs: the wrench in Im(Abar^T) whose M^-1-image meets the constraint."""
    return a.T @ np.linalg.solve(a @ m_inv @ a.T, rhs)


def internal_wrench_nullspace(h: Array, p: Array, p_o: Array) -> Array:
    """Definition 1 (T3.43): h_I = (I - G^+ G) h, orthogonal projection onto Ker(G).

    h: measured EE-on-object wrenches (6N,); p: (N, 3) grasp points; p_o: (3,) object centre (m).
    For N = 2 this gives f_I2 = -f_I1. Returns (6N,) in N, N m.
    """
    return internal_wrench(h, p - p_o)


def internal_wrench_gauss(h_sum: Array, p: Array, w_o: Array, m_blocks: Array) -> Array:
    """Definition 2, De Pascali et al. (R29): h_int = Abar^T (Abar M^-1 Abar^T)^-1 (Abar M^-1 h^Sigma - bbar).

    h_sum = h^Sigma (6N,): the total wrench applied to the EE bodies other than the grasp contact
    (actuation command h^x + h^d + h_w, gravity on the EEs, ...), i.e. M xdd = h^Sigma - h. The
    printed R29 (Gauss's principle, object removed) is the constraint wrench on the EEs; this
    returns its negative, the internal wrench the EEs exert on the object. w_o: object angular
    velocity (rad/s) entering bbar; m_blocks: (N, 6, 6).

    Equivalently h_int = P_M (h^Sigma - M b) with the M^-1-oblique projector onto Ker(G)
    P_M = Abar^T (Abar M^-1 Abar^T)^-1 Abar M^-1, i.e. P_M applied to definition 3; and, since
    P_M M G^T = 0, h_int = P_M h for the contact wrench h of the real system with any object.
    So definitions 1 and 2 coincide when G h = 0 (massless object / object not accelerated) or
    when M_i = m I6 for all i; they differ otherwise (e.g. unequal masses, angular acceleration).
    """
    a = relative_constraint_matrix(p)
    m_inv = _block_diag_inverse(m_blocks)
    return _gauss_constraint_wrench(a, m_inv, a @ m_inv @ h_sum - constraint_bias(p, w_o))


def internal_wrench_reduced(h_sum: Array, p: Array, p_o: Array, w_o: Array, m_blocks: Array) -> Array:
    """Definition 3, Erhart & Hirche reduced system (R26, R27): h_int,i = h_i^Sigma - M_i [S(w_o)^2 r_i; 0].

    Reading of R26: object removed, A' = I, b' = [S(w_o)^2 r_1; 0; ...] (the EE accelerations of a
    rigid motion with angular velocity w_o and zero object acceleration), so Gauss's principle
    yields the constraint wrench on EE i, M_i b'_i - h_i^Sigma (R27: force M_i S(w_o)^2 r_i - f_i^Sigma,
    moment -t_i^Sigma for block-diagonal M_i). Returned with the opposite sign (EE on object): the
    applied wrench minus the centripetal term. Every wrench that would accelerate the object counts
    as internal here, so the result is in general not in Ker(G). Inputs as for definitions 1, 2.
    """
    b = rigid_bias(p, p_o, w_o).reshape(-1, 6)
    return h_sum - np.einsum("nij,nj->ni", m_blocks, b).ravel()


def allocate(h_x: Array, h_int_desired: Array, m_blocks: Array, p: Array, w_o: Array) -> Array:
    """Internal-force allocator (R32): h_w = Abar^T (Abar M^-1 Abar^T)^-1 (bbar - Abar M^-1 (h^x - h^int,d)).

    Derivation (Gauss's principle): definition 2 of the command h^x + h_w must equal
    h^int,d = Abar^T z. With h_w in Im(Abar^T) = Ker(G) (so it never changes the object motion),
    h_w = Abar^T y gives Abar^T [W (Abar M^-1 h^x - bbar) + y] = Abar^T z, W = (Abar M^-1 Abar^T)^-1,
    hence y = z + W (bbar - Abar M^-1 h^x), which is the formula above. For h^x free of internal
    wrench (Abar M^-1 h^x = bbar) it reduces to h_w = h^int,d, as the report states.

    h_x: motion-inducing command applied to the EEs (6N,); h_int_desired: desired EE-on-object
    internal wrench (6N,), normally internal_from_z(p, z) (otherwise its P_M projection is
    realised); m_blocks: (N, 6, 6); p: (N, 3); w_o: object angular velocity (rad/s).
    Returns the interaction wrench h_w (6N,) to add: the command is h_x + h_w.
    """
    a = relative_constraint_matrix(p)
    m_inv = _block_diag_inverse(m_blocks)
    return _gauss_constraint_wrench(a, m_inv, constraint_bias(p, w_o) - a @ m_inv @ (h_x - h_int_desired))


def nullspace_command(h_x: Array, h_int_desired: Array) -> Array:
    """Null-space approach: the command h_x + h^int,d (6N,), with h^int,d in Ker(G) added unchanged."""
    return h_x + h_int_desired


def internal_from_z(p: Array, z: Array) -> Array:
    """Desired internal wrench h^int,d = Abar^T z (6N,), z of shape (6(N-1),), N and N m.

    Block j of z is the wrench pair "+z_j on arm j, -z_j on arm 1 (plus the moment of the lever
    dr_j1)": a self-equilibrated load between arm 1 and arm j.
    """
    return relative_constraint_matrix(p).T @ z


def squeeze_wrench(p: Array, p_o: Array, magnitude: float) -> Array:
    """Squeezing internal wrench: forces of `magnitude` (N) from each grasp point toward p_o, no moments.

    Projected onto Ker(G) by definition 1, so for a balanced grasp (unit vectors toward the centre
    summing to zero, e.g. symmetric set-ups and any two-arm grasp through the centre) it is exactly
    radial; otherwise it is the nearest internal wrench. Returns (6N,).
    """
    r = p - p_o
    h = np.zeros((p.shape[0], 6))
    h[:, 0:3] = -magnitude * r / np.linalg.norm(r, axis=1, keepdims=True)
    return internal_wrench_nullspace(h.ravel(), p, p_o)


def geometric_stiffness_wrench(p: Array, r: Array, p_d: Array, r_d: Array, k_t: float, k_r: float) -> Array:
    """Geometrically consistent isotropic stiffness wrench h^K(x, x^d) (Caccavale et al. 2008).

    Force K_t (p - p_d) (K_t in N/m, positions in m); moment 2 K_r eta eps = K_r sin(theta) u (K_r in
    N m/rad), world axes, where {eta, eps} is the unit quaternion and theta u the rotation vector of
    R R_d^T (desired to actual). This is the isotropic case of Caccavale's 2 E^T(eta, eps) K eps,
    E = eta I - S(eps), since S(eps) eps = 0; computed as K_r e(R_d, R) with e of T3.13. It is the
    gradient of stiffness_potential; the moment vanishes for R = R_d. h^K is the restoring term
    on the left of the impedance law, so the controller applies -h^K. Returns [force; moment] (6,).
    """
    return np.concatenate([k_t * (p - p_d), k_r * orientation_error(r_d, r)])


def stiffness_potential(p: Array, r: Array, p_d: Array, r_d: Array, k_t: float, k_r: float) -> float:
    """Potential of geometric_stiffness_wrench (J): 1/2 K_t |p - p_d|^2 + 2 K_r |eps|^2.

    2 K_r |eps|^2 = K_r (1 - cos theta) with cos theta = (tr(R R_d^T) - 1) / 2.
    """
    dp = p - p_d
    return 0.5 * k_t * float(dp @ dp) + k_r * (1.0 - 0.5 * (np.trace(r @ r_d.T) - 1.0))


def open_question_residual(
    p_d: Array,
    r_d: Array,
    rotation: Array,
    centre: Array,
    translation: Array,
    m_blocks: Array,
    k_t: float,
    k_r: float,
) -> Array:
    """Abar M^-1 h^K(x, x^d) (R33) for EE poses rigidly displaced from their desired poses.

    Desired EE poses p_d (N, 3), r_d (N, 3, 3); actual poses p_i = centre + Q (p_d,i - centre) +
    translation, R_i = Q R_d,i with Q = rotation (3, 3), i.e. the whole grasped set displaced as
    one rigid body. Abar is evaluated at the actual positions. Zero means the stiffness term of
    the motion command carries no internal wrench by definition 2 (then h_w = h^int,d, R33).
    Returns (6(N-1),) in m/s^2 and rad/s^2.
    """
    p = (p_d - centre) @ rotation.T + centre + translation
    h_k = np.concatenate(
        [geometric_stiffness_wrench(p[i], rotation @ r_d[i], p_d[i], r_d[i], k_t, k_r) for i in range(len(p))]
    )
    return relative_constraint_matrix(p) @ _block_diag_inverse(m_blocks) @ h_k


# --- the env's internal wrench (CoopImpedanceEnv.true_internal_wrench / .internal_wrench_definitions) ---
def true_internal_wrench(env: CoopImpedanceEnv, h: Array | None = None) -> Array:
    """h_I = (I - G^+ G) h (T3.43) on the simulated (noise-free) wrenches h (default: read now)
    and the true grasp geometry of the same instant (site and body positions, not qpos)."""
    ph = env.physics
    h = ph.ee_wrenches().ravel() if h is None else h
    out = np.empty(6 * env.n_arms)
    r = ph.grasp_points() - ph.object_position_at_sensors()  # the sensors' instant (t_k after a step)
    core.internal_wrench_into(np.asarray(h, dtype=float), r, env._work[1], out)
    return out


def internal_wrench_definitions(env: CoopImpedanceEnv, command: Array) -> dict[str, Array]:
    """The three internal-wrench definitions of controllers.md §4 on the true state, (6N,) each.

    ``command``: the physical actuator command of the last step. Definitions 2 and 3 need each
    EE's inertia M_i and the total wrench h^Sigma_i applied to it other than the grasp: for ideal
    EEs M_i = diag(m I, j I) and h^Sigma_i = command_i + m_i g; for Philips arms the task-space
    inertia Lambda_i = (J M^-1 J^T)^-1 of the plant and h^Sigma_i = J^-T (tau_i - C qd - g) +
    Lambda_i J_dot qd (so that Lambda_i xdd_i = h^Sigma_i - h_i).
    """
    ph, n, sc = env.physics, env.n_arms, env.scene
    p, p_o = ph.grasp_points().copy(), ph.object_position_at_sensors().copy()
    w_o = ph.object_twist()[3:]
    m_blocks = np.zeros((n, 6, 6))
    h_sum = np.zeros((n, 6))
    if ph.ideal:
        m_blocks[:] = np.diag([sc.ideal_ee_mass] * 3 + [sc.ideal_ee_inertia] * 3)
        h_sum[:] = command.reshape(n, 6)
        h_sum[:, :3] += sc.ideal_ee_mass * np.asarray(sc.gravity)
    else:
        q, qd = ph.arm_q(), ph.arm_qd()
        nj = q.shape[1]
        for i, arm in enumerate(env._ik_arms):
            arm.update(q[i], qd[i])
            lam = np.linalg.inv(arm.J @ np.linalg.solve(arm.M, arm.J.T))
            m_blocks[i] = lam
            tau = command[nj * i : nj * i + nj] - arm.nle
            # J^-T (tau - nle) for 6 joints; its dynamically consistent form Lambda J M^-1 (tau - nle)
            # for redundant arms (equal when J is square).
            jt_inv = np.linalg.solve(arm.J.T, tau) if nj == 6 else lam @ arm.J @ np.linalg.solve(arm.M, tau)
            h_sum[i] = jt_inv + lam @ arm.Jdot_qdot
    h = h_sum.ravel()
    return {
        "nullspace": internal_wrench(ph.ee_wrenches().ravel(), p - p_o),
        "gauss": internal_wrench_gauss(h, p, w_o, m_blocks),
        "reduced": internal_wrench_reduced(h, p, p_o, w_o, m_blocks),
    }
