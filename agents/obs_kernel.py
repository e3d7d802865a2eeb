"""The residual learner's observation (CoopImpedanceResidual-v2, -v1, -v0) as one Numba-compiled call.

:func:`observe` computes, from the plant env's float32 observation, what the reference
``ResidualObservation.observe_reference`` computes with NumPy (the parts of
:func:`coop_envs.agents.residual_observation.residual_observation_layout`), writing the float32 observation
into a preallocated buffer and updating the error integrals and the history window in place, without
allocating. Elementwise arithmetic (differences, the integrals' ``error / decision_hz``, the scaling,
clipping and float32 rounding) is done with the same IEEE operations in the same order as NumPy, so
the two paths agree bit for bit.

Where NumPy would hand a small reduction to BLAS, LAPACK or Pinocchio (the quaternion norm, the
grasp vectors R r_i, the orientation error R_c R_o^T, the 6x6 solve of the internal-wrench
projection, the gravity torques), whose summation order (and use of FMA) cannot be reproduced, both
paths call the same compiled primitives instead: :func:`object_terms`, :func:`project_internal`,
:func:`gain_factors_into` and :func:`gravity_into`. :func:`decode_setpoint_into` is the fast path's
decoding of a ``setpoint`` action into the cascade's modulation inputs (reference:
``SetpointDecoder.decode``).

Conventions: world axes, SI units (m, rad, N, N m, s); wrenches [force; moment] EE on object;
rotation matrices body to world, row-major 9-vectors.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from coop_envs.baselines import kernel
from coop_envs.baselines.kernel import unit_quat_rot3
from numba import njit
from numpy.typing import NDArray

from coop_envs import chain, core
from coop_envs.chain import Chain, chain_fk, chain_link_inertias, chain_rnea, chain_work
from coop_envs.mjcall import cache_depends_on

Array = NDArray[np.float64]

OBS_CLIP = 10.0  # every learner-observation entry (value / scale) is clipped to [-OBS_CLIP, OBS_CLIP]

# Parts of the plant env's observation that observe() reads (their start offsets, in this order, form
# the first entries of the offsets table ``idx``).
INNER_PARTS = ("q", "qd", "wrench", "object_pos", "object_quat", "object_vel", "object_angvel", "contact_force",
               "ref_pos", "ref_rot", "ref_vel", "ref_angvel", "ref_internal_wrench", "ref_contact_force", "time")
(IN_Q, IN_QD, IN_WRENCH, IN_OBJ_POS, IN_OBJ_QUAT, IN_OBJ_VEL, IN_OBJ_ANGVEL, IN_CONTACT, IN_REF_POS, IN_REF_ROT,
 IN_REF_VEL, IN_REF_ANGVEL, IN_REF_HINT, IN_REF_CONTACT, IN_TIME) = range(len(INNER_PARTS))
# Parts of the learner's observation that observe() writes (start offsets, -1 when absent), after INNER_PARTS.
OUT_PARTS = ("pose_error", "rotation_error", "velocity_error", "angular_velocity_error", "internal_wrench_error",
             "contact_force_error", "pose_error_integral", "rotation_error_integral", "internal_wrench_error_integral",
             "contact_force_error_integral", "contact_force_command", "contact_phase", "phase", "q", "qd",
             "base_action", "previous_residual", "history", "wall_stiffness_estimate", "gravity_deficit")
O0 = len(INNER_PARTS)
(OUT_POSE, OUT_ROT, OUT_VEL, OUT_ANGVEL, OUT_HINT, OUT_FORCE, OUT_POSE_INT, OUT_ROT_INT, OUT_HINT_INT, OUT_FORCE_INT,
 OUT_FORCE_CMD, OUT_PHASE_FLAG, OUT_PHASE, OUT_Q, OUT_QD, OUT_BASE, OUT_RESIDUAL, OUT_HISTORY, OUT_WALL_EST,
 OUT_GRAVITY) = range(O0, O0 + len(OUT_PARTS))
# Sizes, after the offsets: arms, joints per arm, action size.
S_N, S_NJ, S_ACTION = O0 + len(OUT_PARTS), O0 + len(OUT_PARTS) + 1, O0 + len(OUT_PARTS) + 2
IDX_SIZE = S_ACTION + 1

# Float parameters ``fp``: decision rate (Hz), scenario duration (s), and the controller's wall model:
# object radius (m), wall position (m, z), wall stiffness (N/m).
F_DECISION_HZ, F_DURATION, F_RADIUS, F_WALL_Z, F_WALL_S = range(5)


def offsets_table(inner: Mapping[str, slice], learner: Mapping[str, slice], n_arms: int, nj: int,
                  n_action: int) -> NDArray[np.int64]:
    """The int64 table ``idx`` of :func:`observe`: start offsets of INNER_PARTS in the plant env's
    observation, of OUT_PARTS in the learner's (-1 when absent), then n_arms, nj, n_action."""
    idx = np.full(IDX_SIZE, -1, dtype=np.int64)
    for k, name in enumerate(INNER_PARTS):
        idx[k] = inner[name].start
    for k, name in enumerate(OUT_PARTS):
        if name in learner:
            idx[O0 + k] = learner[name].start
    idx[S_N], idx[S_NJ], idx[S_ACTION] = n_arms, nj, n_action
    return idx


@njit(cache=True)
def object_terms(quat: Array, wrench: Array, ref_rot: Array, grasp_o: Array, r_work: Array, solve_work: Array,
                 rot_err: Array, h_int: Array) -> None:
    """The rotation error and the measured internal wrench at the measured object pose.

    ``quat`` (4,): measured object quaternion [w, x, y, z] (renormalised here, as the controller's
    kernel does); ``wrench`` (6n,): measured EE wrenches; ``ref_rot`` (9,): commanded rotation R_c
    (row-major); ``grasp_o`` (n, 3): nominal grasp points in object axes (m). Writes ``rot_err`` (3,)
    = e(R_o, R_c) (T3.13, rad) and ``h_int`` (6n,) = (I - G^+ G) h (T3.43) with G of the grasp vectors
    r_i = R_o r_i^o (world axes, into ``r_work`` (n, 3)); ``solve_work`` (6, 8) is the scratch of
    :func:`coop_envs.core.internal_wrench_into`.
    """
    r = unit_quat_rot3(quat[0], quat[1], quat[2], quat[3])
    rot_err[0], rot_err[1], rot_err[2] = core.orientation_error_vec(r, ref_rot)
    _grasp_vectors(r, grasp_o, r_work)
    core.internal_wrench_into(wrench, r_work, solve_work, h_int)


@njit(cache=True, inline="always")
def _grasp_vectors(r: tuple, grasp_o: Array, r_work: Array) -> None:
    """r_work[i] = R r_i^o (world axes, m): the grasp vectors at rotation ``r`` (row-major 9-tuple)."""
    for i in range(grasp_o.shape[0]):
        g0, g1, g2 = grasp_o[i, 0], grasp_o[i, 1], grasp_o[i, 2]
        for j in range(3):
            r_work[i, j] = r[3 * j] * g0 + r[3 * j + 1] * g1 + r[3 * j + 2] * g2


@njit(cache=True)
def project_internal(quat: Array, grasp_o: Array, h: Array, r_work: Array, solve_work: Array, out: Array) -> None:
    """out (6n,) = (I - G^+ G) h (T3.43): the part of the stacked wrenches ``h`` (6n,, [N; N m]) in the
    internal subspace of the nominal grasp ``grasp_o`` (n, 3, object axes, m) at the object rotation of
    ``quat`` (4,, [w, x, y, z], renormalised); scratch as :func:`object_terms`."""
    _grasp_vectors(unit_quat_rot3(quat[0], quat[1], quat[2], quat[3]), grasp_o, r_work)
    core.internal_wrench_into(h, r_work, solve_work, out)


@njit(cache=True)
def gain_factors_into(a: Array, gain_log2: float, out: Array) -> None:
    """out = 2^(gain_log2 a), the setpoint action's gain factors (-); compiled for both paths, as NumPy's
    vectorised power and libm's pow round differently in the last bit."""
    for j in range(a.shape[0]):
        out[j] = 2.0 ** (gain_log2 * a[j])


@njit(cache=True)
def decode_setpoint_into(a: Array, channels: NDArray[np.intp], full: Array, deadband: float, pose_scale: Array,
                         internal_scale: Array, gain_log2: float, gate: bool, gated_pose: int, gated_gain: int,
                         friction_scale: Array, quat: Array, grasp_o: Array, r_work: Array, solve_work: Array,
                         h_work: Array, mod: Array) -> None:
    """A ``setpoint`` action ``a`` (the channels ``channels`` of the full modulation, in [-1, 1]) decoded
    into the cascade's modulation vector ``mod`` [d_pose (6) | d_h_int (6n) | gain factors (4) |
    tau_res (nj n) | friction (2)] (CascadeController.set_modulation's layout), exactly as
    ``SetpointDecoder.decode`` (the NumPy reference) with the torque channel off:
    the dead band; d_pose = pose_scale a (m, rad); d_h_int = the internal projection
    (:func:`project_internal`, at the measured ``quat``) of internal_scale a (N, N m); gain factors
    2^(gain_log2 a) (:func:`gain_factors_into`); friction = friction_scale max(a, 0) (N m s/rad, N m);
    tau_res = 0. With ``gate`` (gating on, no contact commanded) d_pose[gated_pose] and the gated_gain
    factor's action are zero. Scratch: ``full`` (the full action layout of
    residual_env.setpoint_indices: d_pose, internal wrench, gain factors, torque channel (6n),
    friction) and ``h_work`` (6n,)."""
    for j in range(full.shape[0]):
        full[j] = 0.0
    for j in range(a.shape[0]):
        x = a[j]
        if deadband > 0.0:
            x = np.sign(x) * max(abs(x) - deadband, 0.0) / (1.0 - deadband)
        full[channels[j]] = x
    n6 = h_work.shape[0]
    for j in range(6):
        mod[j] = full[j] * pose_scale[j]
    for j in range(n6):
        h_work[j] = full[6 + j] * internal_scale[j]
    project_internal(quat, grasp_o, h_work, r_work, solve_work, mod[6 : 6 + n6])
    g = 6 + n6
    gain_factors_into(full[g : g + 4], gain_log2, mod[g : g + 4])
    if gate:
        mod[gated_pose] = 0.0
        mod[g + gated_gain] = 1.0  # 2^0
    f, ff = mod.shape[0] - 2, full.shape[0] - 2  # the friction entries of mod and of full
    for j in range(g + 4, f):
        mod[j] = 0.0
    for j in range(2):
        mod[f + j] = max(full[ff + j], 0.0) * friction_scale[j]


@njit(cache=True)
def gravity_into(chains: tuple, wk: tuple, p_ee: Array, r_ee: Array, zero: Array, q: Array, out: Array) -> None:
    """Gravity torques g(q) (N m) of every arm's model into ``out`` (n nj,) at q (n nj,, rad): arm i's
    chain (``chains``: the Chain arrays stacked over arms) by Newton-Euler at zero velocity and
    acceleration. Scratch: ``wk`` one arm's ChainWork, ``p_ee`` (3,), ``r_ee`` (3, 3), ``zero`` (nj,) zeros."""
    nj = zero.shape[0]
    for i in range(chains[0].shape[0]):
        ch = (chains[0][i], chains[1][i], chains[2][i], chains[3][i], chains[4][i], chains[5][i], chains[6][i],
              chains[7][i], chains[8][i], chains[9][i])
        chain_fk(ch, q[nj * i:nj * i + nj], wk, p_ee, r_ee)
        chain_link_inertias(ch, wk)
        chain_rnea(ch, wk, zero, zero, out[nj * i:nj * i + nj])


@njit(cache=True)
def _difference(val: Array, dst: int, o: Array, a: int, b: int, size: int) -> None:
    """val[dst:dst+size] = o[a:a+size] - o[b:b+size]."""
    for k in range(size):
        val[dst + k] = o[a + k] - o[b + k]


@njit(cache=True)
def _integrate(val: Array, integral: Array, dst: int, src: int, size: int, hz: float, integrate: bool) -> None:
    """integral[dst:dst+size] += val[src:src+size] / hz (when ``integrate``); val[dst:dst+size] = the integral."""
    for k in range(size):
        if integrate:
            integral[dst + k] += val[src + k] / hz
        val[dst + k] = integral[dst + k]


@njit(cache=True)
def observe(o32: np.ndarray, idx: np.ndarray, fp: Array, grasp_o: Array, chains: tuple, wk: tuple,
            r_work: Array, solve_work: Array, p_ee: Array, r_ee: Array, zero: Array,
            base: Array, residual: Array, scale: Array, limit: Array, integral: Array, history: Array,
            o64: Array, h_int: Array, grav: Array, val: Array, out: np.ndarray,
            integrate: bool, fill_history: bool, was_contact: bool) -> bool:
    """The learner's observation into ``out`` (float32, the layout's size); returns the contact flag
    (commanded contact force f_c > 0).

    Inputs: ``o32`` the plant env's observation (float32); ``idx`` :func:`offsets_table`; ``fp`` the
    ``F_*`` parameters; ``grasp_o`` (n, 3) nominal grasp points, object axes (m); ``chains`` the
    controller's arm models (see :func:`gravity_into`); ``base`` (nj n,) the base action, ``residual``
    (A,) the held action; ``scale`` (layout size) each entry's scale; ``limit`` (nj n,) torque limits
    (N m). State, updated in place: ``integral`` (layout size, the integral parts' entries) and
    ``history`` (k, E), the window, oldest row first. Scratch: ``wk``, ``r_work``, ``solve_work``,
    ``p_ee``, ``r_ee``, ``zero`` (see :func:`object_terms`, :func:`gravity_into`), ``o64`` (the plant
    observation's size), ``h_int`` (6n,), ``grav`` (nj n,), ``val`` (layout size, the unscaled values).
    ``integrate``: add this decision's errors / decision_hz to the integrals; ``fill_history``: fill
    the whole window with this decision's entry (reset); ``was_contact``: the previous contact flag
    (the integrals restart at zero when contact becomes commanded).
    """
    n, nj, n_action = idx[S_N], idx[S_NJ], idx[S_ACTION]
    n6, nq = 6 * n, nj * n
    for k in range(o64.shape[0]):
        o64[k] = o32[k]
    quat, wrench, ref_rot = idx[IN_OBJ_QUAT], idx[IN_WRENCH], idx[IN_REF_ROT]
    rot = idx[OUT_ROT]
    object_terms(o64[quat:quat + 4], o64[wrench:wrench + n6], o64[ref_rot:ref_rot + 9], grasp_o, r_work, solve_work,
                 val[rot:rot + 3], h_int)
    _difference(val, idx[OUT_POSE], o64, idx[IN_REF_POS], idx[IN_OBJ_POS], 3)
    _difference(val, idx[OUT_VEL], o64, idx[IN_REF_VEL], idx[IN_OBJ_VEL], 3)
    _difference(val, idx[OUT_ANGVEL], o64, idx[IN_REF_ANGVEL], idx[IN_OBJ_ANGVEL], 3)
    hint, ref_hint = idx[OUT_HINT], idx[IN_REF_HINT]
    for k in range(n6):
        val[hint + k] = o64[ref_hint + k] - h_int[k]
    f_c = o64[idx[IN_REF_CONTACT] + 2]
    f = o64[idx[IN_CONTACT] + 2]
    f_err = f_c - f
    val[idx[OUT_FORCE]] = f_err
    contact = f_c > 0.0
    if contact and not was_contact:
        integral[:] = 0.0
    hz = fp[F_DECISION_HZ]
    _integrate(val, integral, idx[OUT_POSE_INT], idx[OUT_POSE], 3, hz, integrate)
    _integrate(val, integral, idx[OUT_ROT_INT], rot, 3, hz, integrate)
    _integrate(val, integral, idx[OUT_HINT_INT], hint, n6, hz, integrate)
    _integrate(val, integral, idx[OUT_FORCE_INT], idx[OUT_FORCE], 1, hz, integrate)
    val[idx[OUT_FORCE_CMD]] = f_c
    if idx[OUT_PHASE_FLAG] >= 0:
        val[idx[OUT_PHASE_FLAG]] = 1.0 if contact else 0.0
    val[idx[OUT_PHASE]] = o64[idx[IN_TIME]] / fp[F_DURATION]
    q, qd = idx[IN_Q], idx[IN_QD]
    for k in range(nq):
        val[idx[OUT_Q] + k] = o64[q + k]
        val[idx[OUT_QD] + k] = o64[qd + k]
        val[idx[OUT_BASE] + k] = base[k]
    for k in range(n_action):
        val[idx[OUT_RESIDUAL] + k] = residual[k]
    depth = o64[idx[IN_OBJ_POS] + 2] + fp[F_RADIUS] - fp[F_WALL_Z]  # into the controller's wall model (m)
    if idx[OUT_HISTORY] >= 0:
        rows, width = history.shape
        if not fill_history:
            for r in range(rows - 1):
                for k in range(width):
                    history[r, k] = history[r + 1, k]
        entry = history[rows - 1]
        entry[0], entry[1], entry[2] = f, depth, f_err
        for k in range(n6):
            entry[3 + k] = val[hint + k]
        for k in range(nq):
            entry[3 + n6 + k] = base[k]
        for k in range(n_action):
            entry[3 + n6 + nq + k] = residual[k]
        if fill_history:
            for r in range(rows - 1):
                history[r, :] = entry
        h0 = idx[OUT_HISTORY]
        for r in range(rows):
            for k in range(width):
                val[h0 + r * width + k] = history[r, k]
    if idx[OUT_WALL_EST] >= 0:
        val[idx[OUT_WALL_EST]] = f / (fp[F_WALL_S] * depth) if depth > 1e-4 else 0.0
        gravity_into(chains, wk, p_ee, r_ee, zero, o64[q:q + nq], grav)
        g0 = idx[OUT_GRAVITY]
        for k in range(nq):
            val[g0 + k] = base[k] - grav[k] / limit[k]
    for k in range(val.shape[0]):
        v = val[k] / scale[k]
        if v < -OBS_CLIP:
            v = -OBS_CLIP
        elif v > OBS_CLIP:
            v = OBS_CLIP
        out[k] = np.float32(v)
    return contact


class ObservationKernel:
    """The buffers of :func:`observe` for one residual env, and Python access to the shared primitives.

    Args:
        inner, learner: the slices of the plant env's and the learner's observation layouts.
        n_arms, nj, n_action: arms, joints per arm, action size.
        fp: the ``F_*`` parameters (decision rate, duration, the controller's wall model).
        grasp_o: (n, 3) nominal grasp points in object axes (m).
        chains: the controller's model of each arm (:mod:`coop_envs.chain`).
        scale, limit: every learner-observation entry's scale; the torque limits (nj n,, N m). Held by
            reference: the env's own arrays.
    """

    def __init__(self, inner: Mapping[str, slice], learner: Mapping[str, slice], n_arms: int, nj: int,
                 n_action: int, fp: Array, grasp_o: Array, chains: list[Chain], scale: Array, limit: Array) -> None:
        self.idx = offsets_table(inner, learner, n_arms, nj, n_action)
        self.fp = np.asarray(fp, dtype=float)
        self.grasp_o = np.ascontiguousarray(grasp_o, dtype=float)
        self.chains = tuple(np.ascontiguousarray(np.stack(parts)) for parts in zip(*chains, strict=True))
        self.scale, self.limit = scale, limit
        size = max(s.stop for s in learner.values())
        self._wk = chain_work(nj)
        self._r_work, self._solve = np.zeros((n_arms, 3)), np.zeros((6, 8))
        self._p_ee, self._r_ee, self._zero = np.zeros(3), np.zeros((3, 3)), np.zeros(nj)
        self._o64 = np.zeros(max(s.stop for s in inner.values()))
        self._h_int, self._grav = np.zeros(6 * n_arms), np.zeros(nj * n_arms)
        self._val = np.zeros(size)
        self._out = np.zeros(size, np.float32)

    def object_terms(self, quat: Array, wrench: Array, ref_rot: Array) -> tuple[Array, Array]:
        """(e(R_o, R_c) (3,), measured h_I (6n,)) of :func:`object_terms` (new arrays; float64 inputs)."""
        rot_err, h_int = np.empty(3), np.empty(self._h_int.size)
        object_terms(quat, wrench, ref_rot, self.grasp_o, self._r_work, self._solve, rot_err, h_int)
        return rot_err, h_int

    def project_internal(self, quat: Array, h: Array) -> Array:
        """(I - G^+ G) h (6n,) at the object rotation of ``quat`` (:func:`project_internal`; a new array;
        float64 inputs)."""
        out = np.empty(self._h_int.size)
        project_internal(quat, self.grasp_o, h, self._r_work, self._solve, out)
        return out

    def gravity(self, q: Array) -> Array:
        """g(q) (n nj,, N m) of the controller's arm models at q (n nj,, rad, float64); a new array."""
        out = np.empty(self._grav.size)
        gravity_into(self.chains, self._wk, self._p_ee, self._r_ee, self._zero, q, out)
        return out

    def observe(self, o32: NDArray[np.float32], base: Array, residual: Array, integral: Array, history: Array,
                integrate: bool, fill_history: bool, was_contact: bool) -> tuple[NDArray[np.float32], bool]:
        """(The learner's observation (a new float32 array), the contact flag); see :func:`observe`."""
        contact = observe(o32, self.idx, self.fp, self.grasp_o, self.chains, self._wk, self._r_work, self._solve,
                          self._p_ee, self._r_ee, self._zero, base, residual, self.scale, self.limit, integral,
                          history, self._o64, self._h_int, self._grav, self._val, self._out,
                          integrate, fill_history, was_contact)
        return self._out.copy(), bool(contact)


for _fn in (object_terms, project_internal, gain_factors_into, decode_setpoint_into, gravity_into, observe):
    cache_depends_on(_fn, core, chain, kernel)
