"""The thesis's cascade controller (spec controllers.md §1-3) and its policy wrapper.

Loops, outermost first, each switchable off (then it passes its input through):

1. object impedance (T5.1/T5.14): commanded object trajectory x_oc -> desired x_od;
2. internal-force impedance per arm (T3.33-T3.39, tuned by T4.14-T4.17): desired EE trajectory
   x_id (from x_od through the rigid grasp) -> reference x_ir, so that the internal wrench
   (T3.43, from the measured wrenches) tracks its desired value;
3. task-space inverse dynamics per arm (T3.18, T3.19): x_ir -> joint torques.

The controller sees only the observation (see coop_envs.env.observation_layout) and its own
model of the arms (CascadeConfig.arm, possibly different from the plant): a Pinocchio model,
read once into the compiled chain of :mod:`coop_envs.chain`. The grasp (r_i^o, R_i^o) is read once
per episode from the first observation: FK of its model and the motion-capture object pose. The
object's dynamics are not used. Units: SI, world axes.

The whole per-step computation is one compiled call,
:func:`coop_envs.baselines.kernel.controller_step`; ``compute(obs)`` calls it, and compiled loops
call it through :meth:`CascadeController.kernel_args`, so both give bit-identical torques.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin
from coop_envs.baselines.config import CascadeConfig
from coop_envs.baselines.kernel import (
    FF_DESIRED_CONTACT,
    FF_DESIRED_INTERNAL,
    FORM_CORRECTED,
    FORM_MEASURED,
    FORM_MODEL,
    FP_ALPHA,
    FP_B_ENV,
    FP_CMAX,
    FP_DT,
    FP_FF_ALPHA,
    FP_FID_BMAX,
    FP_FID_CMAX,
    FP_FID_DB,
    FP_FID_DC,
    FP_FID_DM,
    FP_FID_LAM,
    FP_FID_MINFO,
    FP_FID_MJOINTS,
    FP_FID_MMAX,
    FP_FID_P0,
    FP_FRIC_B,
    FP_FRIC_C,
    FP_FRIC_EPS,
    FP_JD,
    FP_JK,
    FP_KC,
    FP_KI_FORCE,
    FP_KI_INT,
    FP_LAM2,
    FP_RADIUS,
    FP_RB_R,
    FP_RB_T,
    FP_S_ENV,
    FP_SCALE,
    FP_SING_DET,
    FP_SIZE,
    FP_WALL_Z,
    FP_ZBOUND,
    FRAME_HAND,
    FRAME_RETUNE,
    FRAME_WORLD,
    G_B0,
    G_BO,
    G_DOINV,
    G_KP,
    G_KV,
    G_S0,
    G_SEL,
    G_SO,
    IP_CONTACT,
    IP_FEEDFORWARD,
    IP_FLOOR_GRASP,
    IP_FORM,
    IP_FRAME,
    IP_INTERNAL_ON,
    IP_LOG,
    IP_N,
    IP_NJ,
    IP_OBJ_POS,
    IP_OBJ_QUAT,
    IP_OBJECT_ON,
    IP_Q,
    IP_QD,
    IP_REF_ACC,
    IP_REF_ANGACC,
    IP_REF_ANGVEL,
    IP_REF_CONTACT,
    IP_REF_HINT,
    IP_REF_POS,
    IP_REF_ROT,
    IP_REF_VEL,
    IP_SIZE,
    IP_WRENCH,
    IS_SINGULAR,
    N_ROWS,
    STATE_FIELDS,
    controller_step,
    pack,
    state_shapes,
)
from coop_envs.baselines.policy import ControllerPolicy, kernel_observation
from numpy.typing import NDArray

from coop_envs.arm_model import EE_FRAME, ArmModel
from coop_envs.chain import Chain, chain_from_pinocchio
from coop_envs.env import ObservationLayout, observation_layout
from coop_envs.errors import ConfigError

Array = NDArray[np.float64]

_FORMS = {"model": FORM_MODEL, "measured": FORM_MEASURED, "corrected": FORM_CORRECTED}
_FRAMES = {"hand": FRAME_HAND, "world": FRAME_WORLD, "retune": FRAME_RETUNE}
_FLOOR_MODES = {"none": 0, "stiffness": 1, "all": 2}
_FEEDFORWARDS = {"measured": 0, "desired_internal": FF_DESIRED_INTERNAL, "desired_contact": FF_DESIRED_CONTACT,
                 "desired": FF_DESIRED_INTERNAL | FF_DESIRED_CONTACT}
_OBS_OFFSETS = {
    IP_Q: "q", IP_QD: "qd", IP_WRENCH: "wrench", IP_OBJ_POS: "object_pos", IP_OBJ_QUAT: "object_quat",
    IP_CONTACT: "contact_force", IP_REF_POS: "ref_pos", IP_REF_ROT: "ref_rot", IP_REF_VEL: "ref_vel",
    IP_REF_ANGVEL: "ref_angvel", IP_REF_ACC: "ref_acc", IP_REF_ANGACC: "ref_angacc",
    IP_REF_HINT: "ref_internal_wrench", IP_REF_CONTACT: "ref_contact_force",
}


class CascadeController:
    """Stateful cascade controller for one env instance; ``compute(obs)`` returns joint torques (N m).

    Args:
        config: the controller config (gains, loops, its own models of arms and wall).
        n_arms: number of arms (the config's base_positions must cover them).
        models: the controller's Pinocchio models of the arms (serial revolute chains, any joint
            count; default: ``config.arm_model`` arms of ``config.arm`` at ``config.base_positions``,
            rotated by ``config.base_rotations``).
        frame: their end-effector (grasp) frame.
        layout: the observation layout (default: ``observation_layout(n_arms, config.arm_model)``).

    The compiled step is ``fn(obs, state, params, modulation, tau) -> int`` from :meth:`kernel_args`
    (:func:`coop_envs.baselines.kernel.controller_step`); ``reset()`` re-arms it for a new episode
    in place, so compiled callers keep their references.
    """

    def __init__(
        self,
        config: CascadeConfig,
        n_arms: int,
        models: Sequence[pin.Model] | None = None,
        frame: str = EE_FRAME,
        layout: ObservationLayout | None = None,
    ) -> None:
        if len(config.base_positions) < n_arms:
            raise ConfigError(
                f"base_positions: expected at least {n_arms} arm bases, got {len(config.base_positions)}"
            )
        self.config = config
        self.n = n = n_arms
        g = np.asarray(config.gravity)
        # Pinocchio models of config's arms (config.arm_model: Philips or URDF; reset-time work, reference).
        self.arms: list[ArmModel] = []
        if models is None:
            self.arms = [
                ArmModel(config.arm, np.asarray(b), g, config.arm_model, config.base_rotvec(i))
                for i, b in enumerate(config.base_positions[:n_arms])
            ]
            models = [a.model for a in self.arms]
        elif len(models) != n_arms:
            raise ConfigError(f"models: expected {n_arms} Pinocchio arm models, got {len(models)}")
        chains = [chain_from_pinocchio(m, frame) for m in models]
        self.nj = nj = chains[0].axis.shape[0]
        if any(c.axis.shape[0] != nj for c in chains):
            raise ConfigError(f"models: expected arms of equal joint count, got {[c.axis.shape[0] for c in chains]}")
        self.layout: ObservationLayout = layout or observation_layout(n_arms, config.arm_model)
        lay = self.layout.slices
        if lay["q"].stop - lay["q"].start != n * nj:
            raise ConfigError(f"observation: expected {n * nj} joint positions, got {lay['q'].stop - lay['q'].start}")
        tab = np.zeros((N_ROWS, 5), np.int64)
        self._sf, self.views = pack(state_shapes(n, nj, self.layout.size), tab, 0)
        shapes = {"fp": (FP_SIZE,), "g6": (8, 6)}
        shapes.update({f: (n, *a.shape) for f, a in zip(Chain._fields, chains[0], strict=True)})
        shapes.update({"nskp": (nj,), "nskd": (nj,)})
        pf, pv = pack(shapes, tab, len(STATE_FIELDS))
        pv["fp"][:], pv["g6"][:] = self._float_params(), self._gain_rows()
        for f in Chain._fields:
            pv[f][:] = [getattr(c, f) for c in chains]
        pv["nskp"][:], pv["nskd"][:] = config.nullspace.kp, config.nullspace.kd
        self._si = np.zeros(4 + max(6, nj), np.int64)
        self.state = (self._sf, self._si)
        self.params = (pf, self._int_params(), tab)
        self._obs_shape = (self.layout.size,)
        self.modulation = np.zeros(10 + 6 * n + n * nj + 2)
        self.tau = np.zeros(n * nj)
        self.reset()

    def _int_params(self) -> NDArray[np.int64]:
        cfg, lay = self.config, self.layout.slices
        ip = np.zeros(IP_SIZE, np.int64)
        ip[IP_N], ip[IP_NJ] = self.n, self.nj
        for k, name in _OBS_OFFSETS.items():
            ip[k] = lay[name].start
        ip[IP_OBJECT_ON] = cfg.object.enabled
        ip[IP_FORM] = _FORMS[cfg.object.form]
        ip[IP_INTERNAL_ON] = cfg.internal.enabled
        ip[IP_FRAME] = _FRAMES[cfg.internal.frame]
        ip[IP_LOG] = cfg.orientation_error == "log"
        ip[IP_FLOOR_GRASP] = _FLOOR_MODES[cfg.motion.joint_floor_consistent]
        ip[IP_FEEDFORWARD] = _FEEDFORWARDS[cfg.motion.wrench_feedforward]
        return ip

    def _float_params(self) -> Array:
        cfg, env, ad = self.config, self.config.environment, self.config.adaptation
        fc = cfg.internal.filter_hz
        fp = np.zeros(FP_SIZE)
        fp[FP_WALL_Z], fp[FP_RADIUS], fp[FP_S_ENV], fp[FP_B_ENV] = (
            env.wall_position, env.object_radius, env.stiffness, env.damping)
        fp[FP_DT] = cfg.timestep
        fp[FP_ALPHA] = 1.0 if fc == 0 else 1.0 - math.exp(-2.0 * math.pi * fc * cfg.timestep)
        fp[FP_SING_DET], fp[FP_LAM2] = cfg.singular_det, cfg.damping_lambda**2
        fp[FP_SCALE] = cfg.internal.scale
        fp[FP_KC], fp[FP_CMAX] = cfg.object.correction_gain, cfg.object.correction_bound
        fp[FP_KI_INT], fp[FP_KI_FORCE], fp[FP_ZBOUND] = ad.ki_internal, ad.ki_force, ad.force_bound
        fp[FP_FRIC_B], fp[FP_FRIC_C] = cfg.arm.joint_damping, cfg.arm.joint_frictionloss
        fp[FP_FRIC_EPS] = cfg.friction_velocity_scale
        fid = cfg.friction_identification
        fp[FP_FID_LAM], fp[FP_FID_P0] = fid.forgetting, fid.initial_covariance
        (fp[FP_FID_DB], fp[FP_FID_DC]), (fp[FP_FID_BMAX], fp[FP_FID_CMAX]) = fid.dead_zone, fid.max_compensation
        fp[FP_FID_DM], fp[FP_FID_MMAX] = fid.mass_dead_zone, fid.max_mass_compensation
        if fid.max_mass_compensation > 0.0:  # forgetting in (0, 1) then (FrictionIdentificationConfig)
            fp[FP_FID_MINFO] = fid.mass_excitation**2 / (1.0 - fid.forgetting)
        fp[FP_FID_MJOINTS] = fid.mass_min_joints
        fp[FP_JK], fp[FP_JD] = cfg.motion.joint_stiffness, cfg.motion.joint_damping
        fp[FP_RB_T], fp[FP_RB_R] = cfg.internal.reference_bound
        fh = cfg.motion.contact_feedforward_split_hz
        fp[FP_FF_ALPHA] = 0.0 if fh == 0 else 1.0 - math.exp(-2.0 * math.pi * fh * cfg.timestep)
        return fp

    def _gain_rows(self) -> Array:
        cfg = self.config
        g6 = np.zeros((8, 6))
        g6[G_KP], g6[G_KV] = cfg.motion.kp, cfg.motion.kv
        g6[G_SEL] = cfg.environment.contact_directions
        g6[G_SO], g6[G_BO] = cfg.s_o(), cfg.b_o()
        g6[G_DOINV] = 1.0 / np.asarray(cfg.object.inertia)
        g6[G_S0], g6[G_B0] = cfg.internal.s0, cfg.internal.b0
        return g6

    def kernel_args(self) -> tuple[Any, tuple, tuple, Array, Array]:
        """(controller_step, state, params, modulation, tau) for compiled callers (no copies)."""
        return controller_step, self.state, self.params, self.modulation, self.tau

    def reset(self) -> None:
        """Forget the episode: the next step re-reads the grasp and re-initialises the loops; the
        modulation returns to neutral (zero offsets, unit gain factors, zero torque residual)."""
        self._si[:] = 0
        self.set_modulation()

    def set_modulation(
        self,
        d_pose: Array | None = None,
        d_h_int: Array | None = None,
        gain_factors: Array | None = None,
        tau_res: Array | None = None,
        friction: Array | None = None,
    ) -> None:
        """Set-point/gain/torque modulation, held until changed (INTERFACES.md); None = neutral.

        d_pose (6,): x_oc <- (p_c + d_pose[:3] (m), exp(d_pose[3:]) R_c) (world axes); d_h_int (n, 6) or
        (6n,): added to the desired internal wrench [N; N m] (the caller keeps it in Ker G);
        gain_factors (4,): factors on [S_env (wall model), S_o, B_o, S_i] (1 = nominal);
        tau_res (n nj,): added to the joint torques [N m]; friction (2,): [b (N m s/rad), c (N m)] added
        to the model's joint friction, compensated at every step as tau += b qd + c tanh(qd / eps).
        """
        n, m = self.n, self.modulation
        parts = ((d_pose, 0, 6, 0.0), (d_h_int, 6, 6 * n, 0.0), (gain_factors, 6 + 6 * n, 4, 1.0),
                 (tau_res, 10 + 6 * n, n * self.nj, 0.0), (friction, 10 + 6 * n + n * self.nj, 2, 0.0))
        for value, start, size, neutral in parts:
            if value is None:
                m[start : start + size] = neutral
                continue
            v = np.asarray(value, dtype=float).ravel()
            if v.shape != (size,) or not np.all(np.isfinite(v)):
                raise ConfigError(f"modulation: expected {size} finite numbers, got shape {np.shape(value)}")
            m[start : start + size] = v

    @property
    def internal_wrench(self) -> Array:
        """(n, 6) the (filtered) internal wrench of the last step, from the measured wrenches [N; N m]."""
        return self.views["hfilt"]

    @property
    def friction_estimate(self) -> Array:
        """The friction identification's estimate (link-mass factor - 1 [-], b [N m s/rad], c [N m]);
        zeros with the identification off (FrictionIdentificationConfig)."""
        return self.views["fid_th"]

    @property
    def mass_compensation(self) -> float:
        """The link-mass error m [-] the controller compensates (RNEA_model times 1 + m); 0 without the
        compensation or while the per-joint estimates disagree (FrictionIdentificationConfig)."""
        return float(self.views["fid_mass"][0])

    @property
    def singular_steps(self) -> int:
        """Steps since reset that used the damped inverse of J."""
        return int(self._si[IS_SINGULAR])

    @property
    def jacobians(self) -> Array:
        """(n, 6, nj) EE Jacobians of the controller's model at the last step's q."""
        return self.views["jac"]

    def compute(self, obs: NDArray[Any]) -> Array:
        """Joint torques (N m, shape (n nj,), not clipped) for one observation (float array)."""
        controller_step(kernel_observation(obs, self._obs_shape), self.state, self.params, self.modulation, self.tau)
        return self.tau


class CascadePolicy(ControllerPolicy[CascadeController]):
    """The cascade controller as a policy over the env's normalised action space (torque / limit).

    See :mod:`coop_envs.baselines.policy` for ``reset``, ``act`` and the SB3-compatible ``predict``.
    """

    def __init__(self, config: CascadeConfig, n_arms: int = 2) -> None:
        self.config = config
        self.n_arms = n_arms
        scale = np.tile(config.torque_limits(), n_arms)
        super().__init__(functools.partial(CascadeController, config, n_arms), scale)  # picklable
