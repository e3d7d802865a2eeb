"""The action of CoopImpedanceResidual-v2 (and -v1, -v0): its size for each action space (:func:`action_size`) and
the ``setpoint`` action's decoding into the cascade's modulation inputs (:func:`setpoint_indices`,
:class:`SetpointDecoder`; the channels are described in :mod:`coop_envs.agents.residual_env`). Every
public name here is re-exported from :mod:`coop_envs.agents.residual_env`.
"""

from __future__ import annotations

import numpy as np
from coop_envs.agents.obs_kernel import ObservationKernel, decode_setpoint_into, gain_factors_into
from coop_envs.agents.residual_config import SETPOINT_CHANNELS, ResidualEnvConfig
from coop_envs.agents.residual_observation import per_arm
from coop_envs.baselines.cascade import CascadeController
from numpy.typing import NDArray

from coop_envs.arm_model import ArmModel
from coop_envs.env import ObservationLayout

Array = NDArray[np.float64]

GATED_POSE = 2  # d_pose z: the wall (contact) direction
GATED_GAIN = 0  # gain_factors[0]: the controller's wall stiffness S_env
SETPOINT_FULL_EXTRA = 2  # the friction channel's (b, c), after the torque channel's 6N


def setpoint_indices(config: ResidualEnvConfig, n_arms: int) -> NDArray[np.intp]:
    """Where a ``setpoint`` action's entries go in the full modulation vector [d_pose (6), internal
    wrench (6N), gain factors (4), torque channel (6N), friction (2)]: the groups of
    ``setpoint_channels`` in that order (the torque channel, with ``torque_channel``, before
    ``friction``); ``wall`` is the two gated wall channels alone (d_pose z and the S_env factor)."""
    groups = {
        "pose": np.arange(6),
        "internal": np.arange(6, 6 + 6 * n_arms),
        "gains": np.arange(6 + 6 * n_arms, 10 + 6 * n_arms),
        "wall": np.array([GATED_POSE, 6 + 6 * n_arms + GATED_GAIN]),
    }
    parts = [groups[c] for c in SETPOINT_CHANNELS if c in config.setpoint_channels and c != "friction"]
    if config.torque_channel:
        parts.append(np.arange(10 + 6 * n_arms, 10 + 12 * n_arms))
    if "friction" in config.setpoint_channels:
        parts.append(np.arange(10 + 12 * n_arms, 10 + 12 * n_arms + SETPOINT_FULL_EXTRA))
    return np.concatenate(parts)


def action_size(config: ResidualEnvConfig, n_arms: int, nj: int) -> int:
    """Size of the action for ``config``'s action space, ``n_arms`` arms of ``nj`` joints each."""
    if config.residual == "joint_torque":
        return nj * n_arms
    if config.residual == "ee_wrench":
        return 6 * n_arms
    return len(setpoint_indices(config, n_arms))


class SetpointDecoder:
    """The ``setpoint`` action as the base controller's modulation inputs
    (:meth:`coop_envs.baselines.cascade.CascadeController.set_modulation`): :meth:`decode` in NumPy (the
    reference), :meth:`apply` compiled on the fast path (without the torque channel), the same bits.

    Args:
        config: the env's config (``residual``, ``setpoint``, ``setpoint_channels``, ``torque_channel``,
            ``gating``).
        n_arms, nj: arms and joints per arm.
        inner_layout: the plant env's observation layout (the measured object rotation, the joint angles).
        grasp_o: the nominal grasp points in the object frame (N, 3) [m].
        model_arms: the controller's model arms (the torque channel's Jacobians).
        kernel: the observation's compiled primitives (the projection onto the internal subspace).
        fast: decode in compiled code (:func:`coop_envs.agents.obs_kernel.decode_setpoint_into`).
    """

    def __init__(self, config: ResidualEnvConfig, n_arms: int, nj: int, inner_layout: ObservationLayout,
                 grasp_o: Array, model_arms: list[ArmModel], kernel: ObservationKernel, fast: bool) -> None:
        n = n_arms
        self.config, self.n_arms, self.nj = config, n_arms, nj
        self.inner_layout, self.grasp_o, self.model_arms, self.kernel = inner_layout, grasp_o, model_arms, kernel
        self.idx = setpoint_indices(config, n) if config.residual == "setpoint" else np.zeros(0, np.intp)
        self.full = np.zeros(10 + 12 * n + SETPOINT_FULL_EXTRA)
        sp = config.setpoint  # the setpoint action's scales (value at |a| = 1), per entry of its groups
        self.pose_scale = np.array([sp.position] * 3 + [sp.rotation] * 3)
        self.internal_scale = per_arm(n, sp.internal_force, sp.internal_moment)
        self.friction_scale = np.array([sp.friction_viscous, sp.friction_coulomb])
        # The fast path decodes in compiled code (decode_setpoint_into), except the torque channel's
        # J^T w, which stays with the model arms' Pinocchio Jacobians of decode.
        self.fast = fast and not config.torque_channel
        self.quat_at = inner_layout.slices["object_quat"].start
        self.work = (np.zeros(4), np.zeros((n, 3)), np.zeros((6, 8)), np.zeros(6 * n))

    def decode(self, a: Array, inner_obs: NDArray[np.float32], contact: bool
               ) -> tuple[Array, Array, Array, Array, Array]:
        """The modulation (d_pose (6,), d_h_int (6N,), gain_factors (4,), tau_res (nj N,), friction (2,))
        of a setpoint action ``a`` at the plant observation ``inner_obs`` (``contact``: contact commanded),
        dead band and gating applied (see :mod:`coop_envs.agents.residual_env`). The NumPy reference of
        the fast path's compiled :func:`coop_envs.agents.obs_kernel.decode_setpoint_into`; both project
        onto the internal subspace with the compiled :func:`coop_envs.agents.obs_kernel.project_internal`
        (a 6x6 solve LAPACK would round differently) and take the gain factors from
        :func:`coop_envs.agents.obs_kernel.gain_factors_into`, so the two agree bit for bit."""
        n, nj, sp = self.n_arms, self.nj, self.config.setpoint
        if sp.deadband > 0.0:  # a policy output that is small (noise of a do-nothing policy) acts not at all
            a = np.sign(a) * np.maximum(np.abs(a) - sp.deadband, 0.0) / (1.0 - sp.deadband)
        full = self.full  # the whole modulation vector; channels outside the action stay 0
        full[self.idx] = a
        d_pose = full[:6] * self.pose_scale
        gains_a = full[6 + 6 * n : 10 + 6 * n].copy()
        if self.config.gating and not contact:
            d_pose[GATED_POSE] = 0.0
            gains_a[GATED_GAIN] = 0.0
        quat = self.inner_layout.get(inner_obs.astype(float), "object_quat")
        d_h = self.kernel.project_internal(quat, full[6 : 6 + 6 * n] * self.internal_scale)
        tau = np.zeros(nj * n)
        if self.config.torque_channel:
            w = full[10 + 6 * n : 10 + 12 * n] * per_arm(n, sp.torque_force, sp.torque_moment)
            w_ext = w - self.kernel.project_internal(quat, w)
            q = self.inner_layout.get(inner_obs.astype(float), "q").reshape(n, nj)
            for i, arm in enumerate(self.model_arms):
                tau[nj * i : nj * i + nj] = arm.jacobian(q[i]).T @ w_ext[6 * i : 6 * i + 6]
        friction = np.maximum(full[10 + 12 * n :], 0.0) * self.friction_scale
        gains = np.empty(4)
        gain_factors_into(gains_a, sp.gain_log2, gains)
        return d_pose, d_h, gains, tau, friction

    def apply(self, controller: CascadeController, a: Array, inner_obs: NDArray[np.float32], contact: bool) -> None:
        """The setpoint action ``a`` as ``controller``'s modulation: compiled on the fast path (without the
        torque channel), else :meth:`decode` and ``set_modulation``."""
        if not self.fast:
            controller.set_modulation(*self.decode(a, inner_obs, contact))
            return
        sp = self.config.setpoint
        q64, r_work, solve, h_work = self.work
        q64[:] = inner_obs[self.quat_at : self.quat_at + 4]
        decode_setpoint_into(a, self.idx, self.full, sp.deadband, self.pose_scale, self.internal_scale, sp.gain_log2,
                             self.config.gating and not contact, GATED_POSE, GATED_GAIN, self.friction_scale, q64,
                             self.grasp_o, r_work, solve, h_work, controller.modulation)
