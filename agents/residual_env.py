"""CoopImpedanceResidual-v1: a learner modulates (or adds a residual to) the cascade controller.

Inside, the plant is :class:`coop_envs.env.CoopImpedanceEnv` at 1 kHz (with the plant of a
:mod:`coop_envs.agents.mismatch` config) on the arms of ``ResidualEnvConfig.arm_model`` (the Philips
arm, or with the ``[robots]`` extra the Panda or UR5 pair in their default layout: nj = 6, 7, 6
joints per arm) and the cascade (:class:`coop_envs.baselines.cascade.CascadePolicy`,
with its own nominal models) supplies the **base action** at every physics step. The learner
decides at ``decision_hz`` (default 50 Hz = 20 physics steps per decision); its action ``a`` in
``Box(-1, 1)`` is held until the next decision. Action spaces (``ResidualEnvConfig.residual``):

- ``"setpoint"`` (default): the controller's modulation inputs
  (``CascadeController.set_modulation``), set once per decision, size 6 + 6N + 4 (+ 6N):
  ``d_pose`` = [position_scale a[0:3] (m); rotation_scale a[3:6] (rad)] on the commanded object
  pose; ``d_h_int`` = P (a[6:6+6N] * [internal_force_scale (N); internal_moment_scale (N m)] per arm),
  P = I - G^+ G the projector onto the internal subspace (Ker G, the nominal grasp at the measured
  object rotation), added to the desired internal wrench; ``gain_factors`` = 2^(gain_log2 a) (in
  [0.5, 2]) on the controller's wall stiffness S_env, object stiffness S_o, object damping B_o and
  internal stiffness S_i; with ``torque_channel`` also an EE wrench per arm w = a * [torque_force_scale;
  torque_moment_scale], projected out of the internal subspace, w_ext = (I - P) w, and applied as the
  joint torques tau_res = J^T w_ext (controller's model Jacobian at the decision), so that it can
  compensate gravity and friction deficits but cannot feed the internal wrench. The ``friction``
  channel (2 entries) sets the controller's joint-friction compensation, applied at every physics
  step inside the controller (tau += b qd + c tanh(qd / eps), every joint):
  b = friction_viscous max(a, 0) [N m s/rad], c = friction_coulomb max(a, 0) [N m].
  **Gating** (``gating``): the wall channels (d_pose z, the S_env factor) are zero until contact is
  commanded (the commanded contact force is > 0).
- ``"joint_torque"``: tau = torque_scale * a (N m per joint, nj N entries), added to the base torques;
- ``"ee_wrench"``: a wrench per arm at its end-effector, world axes,
  w_i = [force_scale a_f,i (N); moment_scale a_mu,i (N m)], mapped to joint torques
  tau_i = J_i^T w_i with the controller's model Jacobian J_i at that physics step.

``base="none"`` drops the cascade (the from-scratch learner): the ``joint_torque`` action is then
the whole torque, torque_scale = the torque limits. ``base="cascade_pi"`` is the cascade with the
integral set-point adaptation of ``configs/controllers/cascade_pi.yaml``, ``"cascade_fid"`` with the
online friction identification of ``configs/controllers/cascade_fid.yaml``, ``"cascade_pi_fid"``
with both, ``"cascade_mfid"`` / ``"cascade_pi_mfid"`` the same with the identified link-mass error
compensated as well (``configs/controllers/cascade_mfid.yaml``; :data:`ADAPTIVE_BASES`). With ``a = 0`` the
rollout is bit-identical to the base controller alone on the same plant.

Observation: see :func:`residual_observation_layout` (``env.obs_layout`` maps names to slices): the
current tracking errors, their integrals (reset when contact is commanded), the contact-phase flag,
joint state, base action and last action, a window of the last ``history`` decisions of the
identification signals, and explicit identification features; with ``privileged`` it ends with the
plant's parameters (:func:`privileged_features`), for an asymmetric critic only
(:class:`coop_envs.agents.policies.PrivilegedCriticPolicy`). On the fast path it is one compiled
call (:mod:`coop_envs.agents.obs_kernel`), with ``fast=False`` NumPy (the reference; same bits).

Reward per decision: the terms of :func:`coop_envs.task.reward_terms` (internal wrench, contact
force, pose; the effort term on the action ``a``, named ``residual``) averaged over the decision's
physics steps, plus ``termination`` = -termination_penalty per decision left when the inner env
terminates. With ``reward_baseline="counterfactual"`` the three tracking terms are instead the
**improvement over the base controller alone** on the same plant and seed (a counterfactual base
rollout, the twin: run at reset on the reference path; on the fast path in one compiled call at the first
decision whose action can move the plant, see :meth:`CoopImpedanceResidualEnv.reset`):
(term_agent - term_base) / scale, per decision, with scale the base's mean
|term| over the same phase (before / after the contact command) of that episode, at least
``reward_floor``; so 1 per term and decision means the base's error removed, 0 the base's
behaviour, and the sum over terms is comparable across plants; a negative (harmful) term is
multiplied by ``harm_weight``, so that trading one term's harm for another's equal gain scores
below the base. ``info["reward_terms"]`` holds
the terms and the reward is their sum. Termination and truncation are the inner env's.

The commanded object trajectory couples the commanded wall penetration to the commanded contact
force with the controller's wall model (T5.11 with S_env = ``CascadeConfig.environment``), not
with the plant's: the planner only knows the model, so a stiffer or softer plant wall shows up
as a contact-force error, as on a real set-up.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np
from coop_envs.agents.mismatch import MismatchConfig, PlantMismatch, load_mismatch
from coop_envs.agents.obs_kernel import OBS_CLIP, ObservationKernel, decode_setpoint_into, gain_factors_into
from coop_envs.baselines.cascade import CascadePolicy
from coop_envs.baselines.config import CascadeConfig, controller_variant, load_controller_config
from coop_envs.baselines.fused import RESIDUAL_TERMS, FusedLoop, reward_weight_vector
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from numpy.typing import NDArray

from coop_envs import core
from coop_envs.arm_model import EE_FRAME, ArmModel
from coop_envs.chain import chain_from_pinocchio
from coop_envs.config import from_dict, load_yaml, non_negative, positive, replace_nested
from coop_envs.env import DEFAULT_SCENARIO, CoopImpedanceEnv, ObservationLayout, as_action
from coop_envs.errors import ConfigError
from coop_envs.geometry import orientation_error
from coop_envs.params import ARM_MODELS, SceneParams, load_scene
from coop_envs.robots import joint_count, layout_overrides, torque_limits
from coop_envs.scenarios import References, ScenarioConfig, ScenarioReference, load_scenario
from coop_envs.task import RewardWeights, TerminationLimits, reward_terms

Array = NDArray[np.float64]

TRACKING_TERMS = ("internal_wrench", "contact_force", "pose")
GATED_POSE = 2  # d_pose z: the wall (contact) direction
GATED_GAIN = 0  # gain_factors[0]: the controller's wall stiffness S_env
PHILIPS_TORQUE_SCALE = (0.5, 0.5, 0.5, 0.05, 0.02, 0.02)  # [N m] per unit action, joints 1-6
URDF_TORQUE_SCALE_FRACTION = 0.1  # [-] of each joint's torque limit, per unit action (panda, ur5)


def _per_arm(n_arms: int, force: float, moment: float) -> Array:
    return np.tile([force] * 3 + [moment] * 3, n_arms)


def _const(value: float, size: int) -> Array:
    return np.full(size, value)


SETPOINT_CHANNELS = ("pose", "internal", "gains", "wall", "friction")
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


def _history_entry_parts(n_arms: int, n_action: int, nj: int) -> list[tuple[str, Array]]:
    """(name, per-entry scale) of one decision's identification signals in the history window."""
    return [
        ("contact_force", _const(5.0, 1)),
        ("penetration", _const(0.001, 1)),
        ("contact_force_error", _const(5.0, 1)),
        ("internal_wrench_error", _per_arm(n_arms, 0.2, 0.02)),
        ("base_torque", _const(0.1, nj * n_arms)),
        ("residual", _const(1.0, n_action)),
    ]


def _observation_parts(
    n_arms: int, n_action: int, history: int, features: bool, nj: int, privileged: bool = False
) -> list[tuple[str, Array]]:
    """(name, per-entry scale) of every observation part, in order; units as in the layout's doc."""
    nq = nj * n_arms
    parts = [
        ("pose_error", _const(0.002, 3)),
        ("rotation_error", _const(0.02, 3)),
        ("velocity_error", _const(0.02, 3)),
        ("angular_velocity_error", _const(0.2, 3)),
        ("internal_wrench_error", _per_arm(n_arms, 1.0, 0.1)),
        ("contact_force_error", _const(5.0, 1)),
        ("pose_error_integral", _const(0.005, 3)),
        ("rotation_error_integral", _const(0.01, 3)),
        ("internal_wrench_error_integral", _per_arm(n_arms, 0.2, 0.02)),
        ("contact_force_error_integral", _const(1.0, 1)),
        ("contact_force_command", _const(5.0, 1)),
        *([("contact_phase", _const(1.0, 1))] if history or features else []),
        ("phase", _const(1.0, 1)),
        ("q", _const(np.pi, nq)),
        ("qd", _const(2.0, nq)),
        ("base_action", _const(0.1, nq)),
        ("previous_residual", _const(1.0, n_action)),
    ]
    if history:
        entry = np.concatenate([s for _, s in _history_entry_parts(n_arms, n_action, nj)])
        parts.append(("history", np.tile(entry, history)))
    if features:
        parts += [("wall_stiffness_estimate", _const(1.0, 1)), ("gravity_deficit", _const(0.1, nq))]
    if privileged:
        parts.append(("privileged", _const(1.0, privileged_size(n_arms))))
    return parts


PRIVILEGED_SCALES = (1.0, 1.0, 0.1, 0.05, 0.005, 0.1, 1.0)
"""Scales of the scalar privileged features: log2 wall-stiffness ratio, relative object-mass error,
link-mass factor - 1, joint damping (N m s/rad), Coulomb friction (N m), mean actuator gain - 1,
sensor delay (physics steps); then the F/T bias per arm / [0.1 N; 0.01 N m] and the grasp offset
per arm / 2 mm."""


def privileged_size(n_arms: int) -> int:
    """Entries of the ``privileged`` observation part for N arms: 7 + 6N + 3N."""
    return len(PRIVILEGED_SCALES) + 9 * n_arms


def privileged_features(plant: PlantMismatch, nominal: SceneParams, bias: Array) -> Array:
    """The plant's parameters, relative to the nominal plant ``nominal`` and scaled to about 1
    (:data:`PRIVILEGED_SCALES`): what an asymmetric critic sees and the actor never does.

    ``bias`` (6N,): the F/T bias of this episode (fixed and randomly drawn, N and N m, the plant env's).
    Zero on the nominal plant."""
    n = nominal.n_arms
    wall = plant.wall_stiffness if plant.wall_stiffness is not None else nominal.wall.stiffness
    mass = plant.object_mass if plant.object_mass is not None else nominal.object.mass
    gains = np.asarray(plant.actuator_gain if plant.actuator_gain else (1.0,), dtype=float)
    offset = np.asarray(plant.grasp_offset, dtype=float).ravel() if plant.grasp_offset else np.zeros(3 * n)
    delay = plant.plant_sensor_noise().delay_steps
    raw = (np.log2(wall / nominal.wall.stiffness), mass / nominal.object.mass - 1.0, plant.link_mass_factor - 1.0,
           plant.joint_damping, plant.joint_frictionloss, float(gains.mean()) - 1.0, float(delay))
    return np.concatenate([np.asarray(raw) / PRIVILEGED_SCALES, bias / _per_arm(n, 0.1, 0.01), offset / 0.002])


# The parts integrated over the episode (sampled at the decisions), and what they integrate.
_INTEGRALS = {
    "pose_error_integral": "pose_error",
    "rotation_error_integral": "rotation_error",
    "internal_wrench_error_integral": "internal_wrench_error",
    "contact_force_error_integral": "contact_force_error",
}


def residual_observation_layout(
    n_arms: int, n_action: int | None = None, history: int = 0, features: bool = False, nj: int = 6,
    privileged: bool = False,
) -> ObservationLayout:
    """The learner's observation, in order; world axes; every entry is its value divided by its
    scale, then clipped to [-10, 10] (sizes for N arms of nj joints and an action of size A, by
    default the joint-torque action's nj N):

    ========================================  ======  ======================================
    part                                      size    value / scale
    ========================================  ======  ======================================
    ``pose_error``                            3       p_c - p_o / 2 mm
    ``rotation_error``                        3       e(R_o, R_c) / 0.02 rad
    ``velocity_error``                        3       v_c - v_o / 0.02 m/s
    ``angular_velocity_error``                3       w_c - w_o / 0.2 rad/s
    ``internal_wrench_error``                 6N      h_Id - h_I per arm / [1 N; 0.1 N m]
    ``contact_force_error``                   1       f_c - f (z, load cell) / 5 N
    ``pose_error_integral``                   3       integral of the pose error / 5 mm s
    ``rotation_error_integral``               3       / 0.01 rad s
    ``internal_wrench_error_integral``        6N      / [0.2 N s; 0.02 N m s]
    ``contact_force_error_integral``          1       / 1 N s
    ``contact_force_command``                 1       f_c / 5 N
    ``contact_phase``                         1       1 once contact is commanded (f_c > 0), else 0
    ``phase``                                 1       t / scenario duration
    ``q``, ``qd``                             njN     joint angles / pi rad, velocities / 2 rad/s
    ``base_action``                           njN     the base controller's next normalised action / 0.1
    ``previous_residual``                     A       the last action, in [-1, 1]
    ``history``                               k E     the last k decisions (oldest first) of the
                                                      E = 3 + 6N + njN + A signals below
    ``wall_stiffness_estimate``               1       f / (S_env,model d) when d > 0.1 mm, else 0
    ``gravity_deficit``                       njN     (tau_base - g_model(q)) / torque limit / 0.1
    ``privileged``                            7 + 9N  the plant's parameters (privileged_features):
                                                      only with ResidualEnvConfig.privileged, for
                                                      an asymmetric critic; the actor of
                                                      agents.policies.PrivilegedCriticPolicy
                                                      never sees them
    ========================================  ======  ======================================

    History entry (per decision): contact force f (z, load cell) / 5 N; penetration
    d = z_o + radius - z_wall of the controller's wall model / 1 mm; f_c - f / 5 N; h_Id - h_I per
    arm / [0.2 N; 0.02 N m]; base torque (normalised) / 0.1; the action. The window starts filled
    with the reset values. ``contact_phase`` exists when ``history > 0`` or ``features``, ``history``
    and the two features when their own setting is on (ResidualEnvConfig.history / .features).

    Measured quantities only: h_I is T3.43 on the measured wrenches with the measured
    (motion-capture) object pose and the nominal grasp points; the integrals are rectangle sums
    over the decisions, reset to zero when contact is commanded. ``base_action`` is zero for
    ``base="none"``. Default size for N = 2, setpoint (A = 22), k = 8, features on:
    105 + 8 * 49 + 13 = 510 floats; joint_torque (A = 12): 95 + 8 * 39 + 13 = 420; without history
    and features (the layout of the agents trained before the identification observation) 94.
    Two Pandas (nj = 7): setpoint 111 + 8 * 51 + 15 = 534, joint_torque (A = 14) 103 + 8 * 43 + 15 = 462,
    without history and features 102.
    """
    n_act = nj * n_arms if n_action is None else n_action
    slices: dict[str, slice] = {}
    start = 0
    for name, scale in _observation_parts(n_arms, n_act, history, features, nj, privileged):
        slices[name] = slice(start, start + scale.size)
        start += scale.size
    return ObservationLayout(slices, start)


@dataclass(frozen=True)
class SetpointScales:
    """Bounds of the ``setpoint`` action (value at |a| = 1)."""

    position: float = 0.001  # [m], commanded object position
    rotation: float = 0.01  # [rad], commanded object rotation (rotation vector)
    internal_force: float = 0.5  # [N], desired internal force per arm (before the projection)
    internal_moment: float = 0.05  # [N m], desired internal moment per arm
    gain_log2: float = 1.0  # [-], gain factor 2 ** (gain_log2 a): [0.5, 2] for 1
    torque_force: float = 0.5  # [N], torque channel: EE force per arm
    torque_moment: float = 0.05  # [N m], torque channel: EE moment per arm
    friction_viscous: float = 0.08  # [N m s/rad], friction channel: compensated viscous friction b
    friction_coulomb: float = 0.008  # [N m], friction channel: compensated Coulomb friction c
    deadband: float = 0.0  # [-]: |a| <= deadband decodes to exactly zero, then (|a| - deadband) / (1 - deadband)

    def __post_init__(self) -> None:
        if not 0.0 <= self.deadband < 1.0:
            raise ConfigError(f"setpoint.deadband: expected a number in [0, 1), got {self.deadband}")
        for name in ("position", "rotation", "internal_force", "internal_moment", "torque_force", "torque_moment",
                     "friction_viscous", "friction_coulomb"):
            non_negative(f"setpoint.{name}", getattr(self, name))
        non_negative("setpoint.gain_log2", self.gain_log2)


@dataclass(frozen=True)
class CurriculumConfig:
    """Training draws of the plant (per episode, on top of ``mismatch``'s ``randomize`` ranges).

    With probability ``nominal_fraction`` the plant is nominal; otherwise, for the first
    ``single_episodes`` episodes of a worker one randomly chosen mismatch group alone is active
    (single mismatches), after that the full mix of ``mismatch``'s ranges.
    """

    nominal_fraction: float = 0.25
    single_episodes: int = 100

    def __post_init__(self) -> None:
        if not 0.0 <= self.nominal_fraction <= 1.0:
            raise ConfigError(f"curriculum.nominal_fraction: expected a number in [0, 1], got {self.nominal_fraction}")
        non_negative("curriculum.single_episodes", self.single_episodes)


@dataclass(frozen=True)
class ResidualEnvConfig:
    """Configuration of CoopImpedanceResidual-v1 (see the module docstring); units SI.

    ``arm_model``: the arms (``philips``, or ``panda`` / ``ur5`` with the ``[robots]`` extra) in their
    default layout; the base controller models them (``CascadeConfig.for_scene``). ``torque_scale``
    [N m per unit action]: one number per joint (nj); None = the arm's default: (0.5, 0.5, 0.5, 0.05,
    0.02, 0.02) for the Philips arm, a tenth of each joint's torque limit for the URDF arms (Panda
    8.7 x4, 1.2 x3; UR5 15 x3, 2.8 x3), so that |a| <= 1 covers the heavy_links (+20%) gravity deficit
    on every joint (measured along wall_all_loops: Panda at most 5.74 N m, UR5 9.24 N m, on joint 2).
    ``initial_offset_std`` [m, rad]: a seeded Gaussian initial object-pose offset per axis, added to
    the scenario's fixed one, so that episodes differ even on a fixed plant. ``reward``: a YAML
    ``reward:`` block replaces the whole default (missing keys take RewardWeights's own defaults);
    its ``effort`` weight is the action penalty (term ``residual``, per unit mean squared action).
    ``termination_penalty``: per decision left in the episode when the inner env terminates.
    ``reward_floor``: the counterfactual normalisation's minimum scale per tracking term
    (internal wrench, contact force, pose; weighted reward units per physics step). ``harm_weight``:
    the factor on a counterfactual term that is negative (worse than the base), so that trading one
    term's harm for another's equal gain scores below the base (do no harm; 1 = symmetric).
    ``action_penalty``: when set, the ``residual`` term is -action_penalty * mean(|a|) per decision
    (L1) instead of reward.effort * mean(a^2); calibrated in docs/residual_rl.md so that an unneeded
    residual on the nominal plant costs about what it harms there.
    """

    scenario: str = DEFAULT_SCENARIO
    arm_model: str = "philips"  # philips | panda | ur5 (the last two: the [robots] extra)
    controller: str | None = None  # controller config name or YAML (default: the scenario's)
    variant: Literal["robust", "thesis"] = "robust"  # the base controller's variant (controller_variant)
    mismatch: str = "nominal"  # configs/mismatch/NAME.yaml or a path
    initial_offset_std: tuple[float, float] = (0.002, 0.01)  # [m], [rad]
    decision_hz: float = 50.0
    base: Literal[
        "cascade", "cascade_pi", "cascade_fid", "cascade_pi_fid", "cascade_mfid", "cascade_pi_mfid", "none"
    ] = "cascade"
    residual: Literal["setpoint", "ee_wrench", "joint_torque"] = "setpoint"
    setpoint: SetpointScales = field(default_factory=SetpointScales)
    setpoint_channels: tuple[str, ...] = ("pose", "internal", "gains")  # setpoint: the groups the action holds
    torque_channel: bool = False  # setpoint: add the projected torque channel
    gating: bool = True  # setpoint: wall channels zero until contact is commanded
    force_scale: float = 1.0  # [N] per unit action (ee_wrench)
    moment_scale: float = 0.1  # [N m] per unit action (ee_wrench)
    torque_scale: tuple[float, ...] | None = None  # [N m] per unit, joints 1-nj; None: the arm's default
    history: int = 8  # [decisions] in the identification window (0 = none)
    features: bool = True  # explicit identification features
    privileged: bool = False  # append the plant's parameters (``privileged``), for an asymmetric critic
    reward: RewardWeights = field(default_factory=lambda: RewardWeights(internal_wrench=3.0, pose=100.0, effort=1.0))
    reward_baseline: Literal["counterfactual", "none"] | None = None  # None: counterfactual unless base "none"
    reward_floor: tuple[float, float, float] = (0.1, 0.1, 0.1)
    harm_weight: float = 1.0  # counterfactual: a term worse than the base's counts harm_weight times
    action_penalty: float | None = None  # per unit mean |a| per decision (L1, replaces reward.effort's term)
    termination_penalty: float = 10.0
    limits: TerminationLimits = field(default_factory=TerminationLimits)
    curriculum: CurriculumConfig | None = None

    def __post_init__(self) -> None:
        positive("decision_hz", self.decision_hz)
        positive("force_scale", self.force_scale)
        positive("moment_scale", self.moment_scale)
        if len(self.initial_offset_std) != 2:
            raise ConfigError("initial_offset_std: expected [position m, rotation rad]")
        for v in self.initial_offset_std:
            non_negative("initial_offset_std", v)
        if self.arm_model not in ARM_MODELS or self.arm_model == "ideal":
            names = [a for a in ARM_MODELS if a != "ideal"]
            raise ConfigError(f"arm_model: expected one of {names}, got {self.arm_model!r}")
        if self.torque_scale is not None:
            nj = joint_count(self.arm_model)
            if len(self.torque_scale) != nj:
                raise ConfigError(
                    f"torque_scale: expected {nj} numbers (N m per joint of arm_model {self.arm_model!r}), "
                    f"got {len(self.torque_scale)}"
                )
            for v in self.torque_scale:
                positive("torque_scale", v)
        non_negative("termination_penalty", self.termination_penalty)
        non_negative("history", self.history)
        for v in self.reward_floor:
            positive("reward_floor", v)
        positive("harm_weight", self.harm_weight)
        if self.action_penalty is not None:
            non_negative("action_penalty", self.action_penalty)
        unknown = sorted(set(self.setpoint_channels) - set(SETPOINT_CHANNELS))
        if unknown or not self.setpoint_channels or len(set(self.setpoint_channels)) < len(self.setpoint_channels):
            raise ConfigError(f"setpoint_channels: expected distinct names from {list(SETPOINT_CHANNELS)}, "
                              f"got {list(self.setpoint_channels)}")
        if "wall" in self.setpoint_channels and {"pose", "gains"} & set(self.setpoint_channels):
            raise ConfigError("setpoint_channels: 'wall' is part of 'pose' and 'gains'; expected it without them")
        if self.base == "none" and self.residual != "joint_torque":
            raise ConfigError("base 'none' (from scratch) needs residual 'joint_torque' (the whole torque)")
        if self.base == "none" and self.reward_baseline == "counterfactual":
            raise ConfigError("base 'none' (from scratch) has no base rollout: expected reward_baseline 'none'")

    def joint_torque_scale(self) -> Array:
        """The ``joint_torque`` action's scale per joint of one arm [N m per unit]: ``torque_scale`` or
        the arm's default (see the class docstring)."""
        if self.torque_scale is not None:
            return np.asarray(self.torque_scale, dtype=float)
        if self.arm_model == "philips":
            return np.array(PHILIPS_TORQUE_SCALE)
        return URDF_TORQUE_SCALE_FRACTION * torque_limits(self.arm_model)

    @property
    def counterfactual(self) -> bool:
        """True when the tracking terms are improvements over a counterfactual base rollout."""
        return self.reward_baseline == "counterfactual" or (self.reward_baseline is None and self.base != "none")


def as_env_config(value: ResidualEnvConfig | Mapping[str, Any] | str | Path | None) -> ResidualEnvConfig:
    """A :class:`ResidualEnvConfig` from an instance, a mapping, a YAML path or None (defaults)."""
    if value is None:
        return ResidualEnvConfig()
    if isinstance(value, ResidualEnvConfig):
        return value
    if isinstance(value, Mapping):
        return from_dict(ResidualEnvConfig, dict(value), "config")
    return load_yaml(ResidualEnvConfig, value)


def residual_scenario(config: ResidualEnvConfig) -> ScenarioConfig:
    """The config's scenario with ``initial_offset_std`` as its random initial-offset parts."""
    scenario = load_scenario(config.scenario)
    offset = dataclasses.replace(
        scenario.initial_offset,
        random_position_std=config.initial_offset_std[0],
        random_rotvec_std=config.initial_offset_std[1],
    )
    return dataclasses.replace(scenario, initial_offset=offset)


# The classical adaptive baselines: the controller configs whose adaptive parts (the integral
# set-point adaptation, the friction identification) are added to the base controller.
ADAPTIVE_BASES: dict[str, tuple[str, ...]] = {
    "cascade": (), "cascade_pi": ("cascade_pi",), "cascade_fid": ("cascade_fid",),
    "cascade_pi_fid": ("cascade_pi", "cascade_fid"), "cascade_mfid": ("cascade_mfid",),
    "cascade_pi_mfid": ("cascade_pi", "cascade_mfid"),
}
_ADAPTIVE_FIELDS = {
    "cascade_pi": "adaptation", "cascade_fid": "friction_identification", "cascade_mfid": "friction_identification",
}


def with_adaptation(base: CascadeConfig, name: str) -> CascadeConfig:
    """``base`` with the adaptive parts of the adaptive baseline ``name`` (:data:`ADAPTIVE_BASES`):
    cascade_pi's ``adaptation``, cascade_fid's ``friction_identification``, on any base controller."""
    out = base
    for part in ADAPTIVE_BASES[name]:
        field_name = _ADAPTIVE_FIELDS[part]
        out = dataclasses.replace(out, **{field_name: getattr(load_controller_config(part), field_name)})
    return out if out is base else dataclasses.replace(out, name=f"{base.name}+{name.removeprefix('cascade_')}")


def base_controller_config(config: ResidualEnvConfig, scenario: ScenarioConfig) -> CascadeConfig:
    """The base controller: ``config.controller`` or the scenario's, as ``config.variant`` (robust by default,
    :func:`coop_envs.baselines.config.controller_variant`), with the adaptive parts of ``config.base``
    (:func:`with_adaptation`)."""
    cfg = controller_variant(load_controller_config(config.controller or scenario.controller), config.variant)
    return with_adaptation(cfg, config.base) if config.base in ADAPTIVE_BASES else cfg


class CoopImpedanceResidualEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """Residual learning on top of the cascade, on a (possibly mismatched) plant.

    Args:
        config: :class:`ResidualEnvConfig`, a mapping, a YAML path or None (defaults).
        mismatch: overrides ``config.mismatch``: a name, a YAML path or a :class:`MismatchConfig`.
        record: when True, ``info["trace"]`` holds the decision's per-physics-step series (for
            :mod:`coop_envs.agents.evaluate`).
        controller: overrides the base controller config (``config.controller``, else the scenario's);
            either way the controller models this env's arms (``CascadeConfig.for_scene``).
        arm_model: overrides ``config.arm_model`` (``gym.make(..., arm_model="panda")``).
        variant: overrides ``config.variant``, the base controller's variant (``CoopImpedanceResidual-v0``
            registers ``"thesis"``, the thesis-literal cascade; ``-v1`` the default, ``"robust"``).
        rest_reset: the plant env's reset into the welds' rest state (``CoopImpedanceEnv``; ``-v0``
            registers False, the reset of CoopImpedance-v0).
        render_mode: None, ``"rgb_array"`` or ``"human"``: the plant env's, one frame per decision.
    """

    # render_fps: one frame per decision; each instance sets it from its decision rate.
    metadata: ClassVar[dict[str, Any]] = {"render_modes": CoopImpedanceEnv.metadata["render_modes"], "render_fps": 50}

    def __init__(
        self,
        config: ResidualEnvConfig | Mapping[str, Any] | str | Path | None = None,
        mismatch: str | Path | MismatchConfig | None = None,
        record: bool = False,
        fast: bool = True,
        controller: CascadeConfig | None = None,
        render_mode: str | None = None,
        arm_model: str | None = None,
        variant: Literal["robust", "thesis"] | None = None,
        rest_reset: bool = True,
    ) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            modes = self.metadata["render_modes"]
            raise ConfigError(f"render_mode: expected one of {modes} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.config = as_env_config(config)
        if arm_model is not None:
            self.config = dataclasses.replace(self.config, arm_model=arm_model)
        if variant is not None:
            self.config = dataclasses.replace(self.config, variant=variant)
        cfg = self.config
        source = cfg.mismatch if mismatch is None else mismatch
        self.mismatch: MismatchConfig = source if isinstance(source, MismatchConfig) else load_mismatch(source)
        self.record = record
        self.fast = fast
        self.rest_reset = rest_reset
        self.scenario = residual_scenario(cfg)
        scene = load_scene()
        self.nominal_scene: SceneParams = replace_nested(
            scene, layout_overrides(cfg.arm_model, scene.n_arms), "arm_model"
        )
        self.controller_config: CascadeConfig = (
            controller if controller is not None else base_controller_config(cfg, self.scenario)
        ).for_scene(self.nominal_scene)
        n = self.nominal_scene.n_arms
        self.n_arms = n
        self.nj = nj = joint_count(cfg.arm_model)
        self.plant: PlantMismatch = self.mismatch.plant
        self.inner = self._make_inner(self.plant)
        self.dt = self.inner.dt
        self.steps_per_decision = round(1.0 / (cfg.decision_hz * self.dt))
        if self.steps_per_decision < 1 or abs(self.steps_per_decision * cfg.decision_hz * self.dt - 1.0) > 1e-9:
            raise ConfigError(
                f"decision_hz: expected a divisor of the physics rate {1 / self.dt:g} Hz, got {cfg.decision_hz}"
            )
        self.decisions_per_episode = round(self.scenario.duration * cfg.decision_hz)
        self.metadata = {**self.metadata, "render_fps": cfg.decision_hz}
        self._policy = CascadePolicy(self.controller_config, n) if cfg.base != "none" else None
        self._loop = FusedLoop(self._policy, self.controller_config, n, self.steps_per_decision) if fast else None
        self._limit = self.inner.action_scale
        self._torque_scale = np.tile(cfg.joint_torque_scale(), n) if cfg.base != "none" else self._limit
        self._wrench_scale = np.tile([cfg.force_scale] * 3 + [cfg.moment_scale] * 3, n)
        self._grasp_o = self.nominal_scene.grasp_points_object()
        self.n_action = action_size(cfg, n, nj)
        self._setpoint_idx = setpoint_indices(cfg, n) if cfg.residual == "setpoint" else np.zeros(0, np.intp)
        self._setpoint_full = np.zeros(10 + 12 * n + SETPOINT_FULL_EXTRA)
        sp = cfg.setpoint  # the setpoint action's scales (value at |a| = 1), per entry of its groups
        self._pose_scale = np.array([sp.position] * 3 + [sp.rotation] * 3)
        self._internal_scale = _per_arm(n, sp.internal_force, sp.internal_moment)
        self._friction_scale = np.array([sp.friction_viscous, sp.friction_coulomb])
        # The fast path decodes in compiled code (decode_setpoint_into), except the torque channel's
        # J^T w, which stays with the model arms' Pinocchio Jacobians of decode_setpoint.
        self._fast_decode = fast and not cfg.torque_channel
        self._quat_at = self.inner.obs_layout.slices["object_quat"].start
        self._decode_work = (np.zeros(4), np.zeros((n, 3)), np.zeros((6, 8)), np.zeros(6 * n))
        self.obs_layout = residual_observation_layout(n, self.n_action, cfg.history, cfg.features, nj, cfg.privileged)
        parts = _observation_parts(n, self.n_action, cfg.history, cfg.features, nj, cfg.privileged)
        self._obs_scale = np.concatenate([scale for _, scale in parts])
        self._entry_size = sum(scale.size for _, scale in _history_entry_parts(n, self.n_action, nj))
        self._history = np.zeros((max(cfg.history, 1), self._entry_size))
        self._integral = np.zeros(self.obs_layout.size)
        self._privileged = np.zeros(privileged_size(n))  # this episode's plant parameters (cfg.privileged)
        self._refs = References.allocate(n)  # the commanded references, for record=True
        self.action_space = spaces.Box(-1.0, 1.0, (self.n_action,), np.float32)
        self.observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (self.obs_layout.size,), np.float32)
        self._residual = np.zeros(self.n_action)
        self._no_torque = np.zeros(nj * n)
        self._base = np.zeros(nj * n)
        self._inner_obs = np.zeros(self.inner.obs_layout.size, np.float32)
        self._decisions = 0
        self._episodes = 0
        self._contact = False
        self._needs_reset = True
        # The controller's own model of the arms (Jacobian, gravity) for the torque channel and features.
        cc = self.controller_config
        g = np.asarray(cc.gravity)
        self._model_arms = [ArmModel(cc.arm, np.asarray(b), g, cc.arm_model, cc.base_rotvec(i))
                            for i, b in enumerate(cc.base_positions[:n])]
        self._twin: CoopImpedanceResidualEnv | None = None
        # The fast path runs the twin lazily: at the first decision whose action can move the plant
        # (_twin_pending until then; the seed it needs in _twin_seed). With only the gated wall channels
        # the action is inert until contact is commanded: until then the plant is the base's own, bit for bit.
        self._twin_pending = False
        self._twin_seed = 0
        self._inert_until_contact = (cfg.residual == "setpoint" and cfg.gating and not cfg.torque_channel
                                     and set(cfg.setpoint_channels) == {"wall"})
        self._base_terms = np.zeros((self.decisions_per_episode, len(TRACKING_TERMS)))
        self._base_scale = np.ones((2, len(TRACKING_TERMS)))
        # As a twin: per-decision reward-term sums and contact flags of its compiled episode (_twin_episode).
        self._twin_sums = np.zeros((self.decisions_per_episode, len(RESIDUAL_TERMS)))
        self._twin_flags = np.zeros(self.decisions_per_episode, dtype=np.bool_)
        self._ref_contact_z = self.inner.obs_layout.slices["ref_contact_force"].start + 2  # f_c (z) in the inner obs
        self._reward_vector = reward_weight_vector(cfg.reward)  # the reward weights as the fused decision takes them
        wall = self.controller_config.environment
        self._obs_kernel = ObservationKernel(
            self.inner.obs_layout.slices, self.obs_layout.slices, n, nj, self.n_action,
            np.array([cfg.decision_hz, self.scenario.duration, wall.object_radius, wall.wall_position, wall.stiffness]),
            self._grasp_o, [chain_from_pinocchio(arm.model, EE_FRAME) for arm in self._model_arms],
            self._obs_scale, self._limit,
        )

    def _make_inner(self, plant: PlantMismatch) -> CoopImpedanceEnv:
        """The plant env for ``plant``: its scene, sensor model and motor gains; the commands (the
        commanded penetration and internal wrench) planned with the controller's wall model and the
        nominal grasp points."""
        env = CoopImpedanceEnv(
            scenario=self.scenario,
            scene=plant.scene(self.nominal_scene),
            sensor_noise=plant.plant_sensor_noise(),
            limits=self.config.limits,
            fast=self.fast,
            render_mode=self.render_mode,
            rest_reset=self.rest_reset,
        )
        self._apply_gear(env, plant)
        env.reference = ScenarioReference(
            env.scenario, self.nominal_scene.grasp_points_object(), self.controller_config.environment.stiffness
        )
        return env

    def _apply_gear(self, env: CoopImpedanceEnv, plant: PlantMismatch) -> None:
        """The plant's motor gains into ``env``'s MuJoCo model (actuator_gear[:, 0])."""
        gear = plant.motor_gear(self.nominal_scene)
        if gear is not None:
            env.physics.model.actuator_gear[:, 0] = gear

    @property
    def base_policy(self) -> CascadePolicy | None:
        """The cascade supplying the base action (None for ``base="none"``)."""
        return self._policy

    # --- Gymnasium API -------------------------------------------------------------------------
    def _draw_plant(self) -> PlantMismatch:
        """The episode's plant: the mismatch's draw, or the curriculum's (nominal / single / mix)."""
        cur, ranges = self.config.curriculum, self.mismatch.randomize
        if cur is None or ranges is None:
            return self.mismatch.draw(self.np_random, self.nominal_scene)
        rng = self.np_random
        u, pick = rng.uniform(), int(rng.integers(len(ranges.groups()))) if ranges.groups() else 0
        if u < cur.nominal_fraction:
            ranges.draw(rng, self.nominal_scene)  # keep the variate count fixed
            return PlantMismatch()
        if self._episodes < cur.single_episodes:
            return ranges.draw(rng, self.nominal_scene, only=ranges.groups()[pick])
        return ranges.draw(rng, self.nominal_scene)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Draw the episode's plant (randomized mismatch) and reset the plant env and the cascade.

        The plant env is reset with ``seed`` when given, otherwise with a seed drawn from this
        env's generator, so that a seeded sequence of episodes is reproducible. With the
        counterfactual reward the base controller alone is run on the same plant and seed: here on
        the reference path (``fast=False``); on the fast path at the first decision whose action can
        move the plant (the first with contact commanded when only the gated wall channels act, so
        never in a scenario without contact), with the same rewards bit for bit (tests).
        """
        super().reset(seed=seed)
        if options:
            raise ValueError(f"reset options: expected none, got {sorted(options)}")
        plant = self._draw_plant()
        if plant != self.plant:
            if self.fast:  # same MjModel, new parameters (no rebuild)
                self.inner.set_plant(plant.scene(self.nominal_scene), plant.plant_sensor_noise())
                self._apply_gear(self.inner, plant)
            else:
                self.inner.close()
                self.inner = self._make_inner(plant)
            self.plant = plant
        inner_seed = seed if seed is not None else int(self.np_random.integers(2**31 - 1))
        if self.config.counterfactual:
            if self.fast:
                self._twin_pending, self._twin_seed = True, inner_seed
            else:
                self._run_counterfactual(inner_seed)
        obs, inner_info = self.inner.reset(seed=inner_seed)
        self._inner_obs = obs
        if self.config.privileged:
            self._privileged = privileged_features(self.plant, self.nominal_scene, self.inner._bias)
        if self._policy is not None:
            self._policy.reset()
        self._base = self._base_action(obs)
        self._residual[:] = 0.0
        self._integral[:] = 0.0
        self._decisions = 0
        self._episodes += 1
        self._contact = False
        self._needs_reset = False
        out = self._observe(integrate=False, fill_history=True)
        info = self._info(dict.fromkeys((*RESIDUAL_TERMS, "termination"), 0.0), inner_info, "", ())
        if self.record:
            info["trace"] = {}  # no decision taken yet
        return out, info

    def _info(self, terms: dict[str, float], inner: dict[str, Any], reason: str, warnings: tuple[str, ...]
              ) -> dict[str, Any]:
        """The info of ``reset`` (zero reward terms) and ``step``: the decision's reward terms, the inner
        env's state at its last physics step, why the episode ends ("" if it goes on), MuJoCo's warnings
        and the episode's plant."""
        return {
            "reward_terms": terms,
            "internal_wrench": inner["internal_wrench"],
            "contact_force": inner["contact_force"],
            "position_error": inner["position_error"],
            "rotation_error": inner["rotation_error"],
            "diverged": inner["diverged"],
            "termination_reason": reason,
            "mujoco_warnings": warnings,
            "time": inner["time"],
            "plant": self.plant,
        }

    def _run_counterfactual(self, inner_seed: int) -> None:
        """Run the base controller alone on this episode's plant and seed; keep its per-decision
        tracking terms and their per-phase mean magnitudes (the reward's normalisation)."""
        cfg = self.config
        twin_mismatch = MismatchConfig(name=self.mismatch.name, plant=self.plant)
        if self._twin is None:
            twin_cfg = dataclasses.replace(
                cfg, residual="joint_torque", reward_baseline="none", curriculum=None, history=0, features=False
            )
            self._twin = CoopImpedanceResidualEnv(
                twin_cfg, mismatch=twin_mismatch, controller=self.controller_config, fast=self.fast
            )
        elif self._twin.plant != self.plant:  # built once: its reset below switches it to this plant
            self._twin.mismatch = twin_mismatch
        twin = self._twin
        twin.reset(seed=inner_seed)
        terms = self._base_terms
        if twin._loop is not None and twin._loop.available(twin.inner):
            k = twin._twin_episode(terms)
            phase = twin._twin_flags.astype(int)
        else:
            k, phase = twin._stepped_twin_episode(terms)
        floor = np.asarray(cfg.reward_floor)
        for p in (0, 1):
            sel = phase[:k] == p
            mean = np.abs(terms[:k][sel]).mean(axis=0) if sel.any() else floor
            self._base_scale[p] = np.maximum(mean, floor)
        for j in range(k, len(terms)):  # the base ended early: its phase scale stands in
            terms[j] = -self._base_scale[phase[k - 1]]

    def _twin_episode(self, terms: Array) -> int:
        """This env's episode (just reset, zero action, as twin) in one compiled call
        (:meth:`coop_envs.baselines.fused.FusedLoop.episode_sums`): its per-decision tracking terms into
        ``terms`` and contact-phase flags into ``_twin_flags``; returns the decisions taken. The same
        bits as :meth:`_stepped_twin_episode` (tests/test_residual.py)."""
        assert self._loop is not None
        sums, flags = self._twin_sums, self._twin_flags
        k = self._loop.episode_sums(self.inner, self.steps_per_decision, self._base, self._reward_vector,
                                    self._ref_contact_z, sums, flags)
        self._needs_reset = True
        terms[:k] = sums[:k, : len(TRACKING_TERMS)] / self.steps_per_decision
        return k

    def _stepped_twin_episode(self, terms: Array) -> tuple[int, NDArray[np.int_]]:
        """:meth:`_twin_episode` by ``step`` calls with a zero action (the reference, and the path where
        the fused loop is not available): (decisions taken, contact-phase flag per decision)."""
        zero = np.zeros(self.action_space.shape, np.float32)
        phase = np.zeros(len(terms), dtype=int)
        k = 0
        while k < len(terms):
            _, _, terminated, truncated, info = self.step(zero)
            terms[k] = [info["reward_terms"][t] for t in TRACKING_TERMS]
            phase[k] = int(self._contact)
            k += 1
            if terminated or truncated:
                break
        return k, phase

    def _base_action(self, obs: NDArray[np.float32]) -> Array:
        """The cascade's normalised action for ``obs``, exactly as CascadePolicy.act gives it."""
        if self._policy is None:
            return np.zeros(self._limit.size)
        return self._policy.act(obs).astype(float)

    def _residual_action(self) -> Array:
        """The held residual as a normalised inner action, at the current physics step."""
        if self.config.residual == "setpoint":
            return self._no_torque  # applied through the controller's modulation inputs
        if self.config.residual == "joint_torque":
            return self._residual * self._torque_scale / self._limit
        assert self._policy is not None
        out = np.empty(self._limit.size)
        core.jt_wrench_into(self._policy.controller.jacobians, self._residual * self._wrench_scale, self._limit, out)
        return out

    def decode_setpoint(self, a: Array) -> tuple[Array, Array, Array, Array, Array]:
        """The modulation (d_pose (6,), d_h_int (6N,), gain_factors (4,), tau_res (nj N,), friction (2,))
        of a setpoint action ``a`` at the current state, dead band and gating applied (see the module
        docstring). The NumPy reference of the fast path's compiled
        :func:`coop_envs.agents.obs_kernel.decode_setpoint_into`; both project onto the internal
        subspace with the compiled :func:`coop_envs.agents.obs_kernel.project_internal` (a 6x6 solve
        LAPACK would round differently) and take the gain factors from
        :func:`coop_envs.agents.obs_kernel.gain_factors_into`, so the two agree bit for bit."""
        n, nj, sp = self.n_arms, self.nj, self.config.setpoint
        if sp.deadband > 0.0:  # a policy output that is small (noise of a do-nothing policy) acts not at all
            a = np.sign(a) * np.maximum(np.abs(a) - sp.deadband, 0.0) / (1.0 - sp.deadband)
        full = self._setpoint_full  # the whole modulation vector; channels outside the action stay 0
        full[self._setpoint_idx] = a
        d_pose = full[:6] * self._pose_scale
        gains_a = full[6 + 6 * n : 10 + 6 * n].copy()
        if self.config.gating and not self._contact:
            d_pose[GATED_POSE] = 0.0
            gains_a[GATED_GAIN] = 0.0
        quat = self.inner.obs_layout.get(self._inner_obs.astype(float), "object_quat")
        d_h = self._obs_kernel.project_internal(quat, full[6 : 6 + 6 * n] * self._internal_scale)
        tau = np.zeros(nj * n)
        if self.config.torque_channel:
            w = full[10 + 6 * n : 10 + 12 * n] * _per_arm(n, sp.torque_force, sp.torque_moment)
            w_ext = w - self._obs_kernel.project_internal(quat, w)
            q = self.inner.obs_layout.get(self._inner_obs.astype(float), "q").reshape(n, nj)
            for i, arm in enumerate(self._model_arms):
                tau[nj * i : nj * i + nj] = arm.jacobian(q[i]).T @ w_ext[6 * i : 6 * i + 6]
        friction = np.maximum(full[10 + 12 * n :], 0.0) * self._friction_scale
        gains = np.empty(4)
        gain_factors_into(gains_a, sp.gain_log2, gains)
        return d_pose, d_h, gains, tau, friction

    def _apply_setpoint(self) -> None:
        """The held setpoint action as the base controller's modulation: compiled on the fast path
        (without the torque channel), else :meth:`decode_setpoint` and ``set_modulation``."""
        assert self._policy is not None
        ctl = self._policy.controller
        if not self._fast_decode:
            ctl.set_modulation(*self.decode_setpoint(self._residual))
            return
        sp = self.config.setpoint
        q64, r_work, solve, h_work = self._decode_work
        q64[:] = self._inner_obs[self._quat_at : self._quat_at + 4]
        decode_setpoint_into(self._residual, self._setpoint_idx, self._setpoint_full, sp.deadband, self._pose_scale,
                             self._internal_scale, sp.gain_log2, self.config.gating and not self._contact, GATED_POSE,
                             GATED_GAIN, self._friction_scale, q64, self._grasp_o, r_work, solve, h_work,
                             ctl.modulation)

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Hold ``action`` for one decision (``steps_per_decision`` physics steps).

        With ``fast=True`` the decision is one compiled call
        (:func:`coop_envs.baselines.fused.run_steps`) and the observation another
        (:func:`coop_envs.agents.obs_kernel.observe`); otherwise the Python loop of inner ``env.step``
        calls and the NumPy observation. Both give the same results bit for bit.
        """
        if self._needs_reset:
            raise ResetNeeded("Cannot call env.step() before calling env.reset()")
        a = as_action(action, self.action_space.shape)
        np.minimum(np.maximum(a, -1.0, out=self._residual), 1.0, out=self._residual)  # clip (a is finite)
        if self._twin_pending and (self._contact or not self._inert_until_contact):
            self._twin_pending = False
            self._run_counterfactual(self._twin_seed)
        if self.config.residual == "setpoint" and self._policy is not None:
            self._apply_setpoint()
        trace: dict[str, list[Any]] = {}
        if self._loop is not None and self._loop.available(self.inner):
            sums, terminated, truncated, info = self._loop.decision(self, trace)
        else:
            sums, terminated, truncated, info = self._python_decision(trace)
        self._decisions += 1
        decision_terms = {k: v / self.steps_per_decision for k, v in sums.items()}
        if self.config.counterfactual:
            self._improvement_terms(decision_terms)
        if self.config.action_penalty is not None:
            decision_terms["residual"] = -self.config.action_penalty * float(np.mean(np.abs(self._residual)))
        left = max(self.decisions_per_episode - self._decisions, 0)
        decision_terms["termination"] = -self.config.termination_penalty * left if terminated else 0.0
        reward = float(sum(decision_terms.values()))
        if terminated or truncated:
            self._needs_reset = True
        out = self._info(decision_terms, info, self._termination_reason(info, terminated, truncated),
                         info.get("mujoco_warnings", ()))
        if self.record:
            out["trace"] = {k: np.asarray(v, dtype=float) for k, v in trace.items()}
            out["trace"]["reward"][-1] += decision_terms["termination"]
        return self._observe(integrate=True), reward, bool(terminated), bool(truncated), out

    def _termination_reason(self, info: dict[str, Any], terminated: bool, truncated: bool) -> str:
        """The inner env's reason for the decision's last physics step (the fused loop's info has none)."""
        if "termination_reason" in info:
            return str(info["termination_reason"])
        if terminated:
            return self.inner._termination_reason(bool(info["diverged"]), info) or "limit"
        return "time_limit" if truncated else ""
    def _improvement_terms(self, terms: dict[str, float]) -> None:
        """Replace the tracking terms of the decision just taken by their improvement over the
        counterfactual base rollout, normalised by the base's phase scale (module docstring).

        While the twin is pending (fast path) the plant has run the base's own steps so far, so every
        improvement is (x - x) / scale = 0.0, the value the twin's terms would give, bit for bit."""
        if self._twin_pending:
            for name in TRACKING_TERMS:
                terms[name] = 0.0
            return
        k = min(self._decisions - 1, len(self._base_terms) - 1)
        contact_end = float(self._inner_obs[self._ref_contact_z]) > 0.0
        scale = self._base_scale[int(contact_end)].tolist()  # Python floats: the same IEEE arithmetic, faster
        base = self._base_terms[k].tolist()
        for j, name in enumerate(TRACKING_TERMS):
            gain = (terms[name] - base[j]) / scale[j]
            terms[name] = gain if gain >= 0.0 else self.config.harm_weight * gain

    def _python_decision(self, trace: dict[str, list[Any]]) -> tuple[dict[str, float], bool, bool, dict[str, Any]]:
        """The decision as a Python loop of inner env steps: reward-term sums, terminated, truncated, last info."""
        weights = self.config.reward
        sums = dict.fromkeys(RESIDUAL_TERMS, 0.0)
        terminated = truncated = False
        info: dict[str, Any] = {}
        mujoco_warnings: list[str] = []
        for _ in range(self.steps_per_decision):
            obs, _, terminated, truncated, info = self.inner.step(self._base + self._residual_action())
            mujoco_warnings.extend(info["mujoco_warnings"])
            terms = reward_terms(
                weights,
                info["internal_wrench"],
                info["internal_wrench_desired"],
                info["contact_force"],
                info["contact_force_commanded"],
                info["position_error"],
                info["rotation_error"],
                self._residual,
            )
            terms["residual"] = terms.pop("effort")
            for k, v in terms.items():
                sums[k] += v
            if self.record:
                self._record(trace, info, sum(terms.values()) / self.steps_per_decision)
            self._inner_obs = obs
            if terminated or truncated:
                break
            self._base = self._base_action(obs)
        info = {**info, "mujoco_warnings": tuple(mujoco_warnings)}
        return sums, terminated, truncated, info

    def _record(self, trace: dict[str, list[Any]], info: dict[str, Any], reward: float) -> None:
        """Append one physics step to ``trace`` (the fields of coop_envs.baselines.evaluate.Rollout)."""
        ph, refs = self.inner.physics, self._refs
        self.inner.reference.evaluate(info["time"], refs)
        row = {
            "time": info["time"],
            "internal_wrench": info["internal_wrench"],
            "internal_wrench_desired": info["internal_wrench_desired"],
            "contact_force": info["contact_force"],
            "contact_force_commanded": info["contact_force_commanded"],
            "object_position_error": refs.p - ph.object_position(),
            "object_rotation_error": orientation_error(ph.object_rotation(), refs.R),
            "torque": info["torque"],
            "grasp_drift": [info["grasp_drift_position"], info["grasp_drift_rotation"]],
            "reward": reward,
            "clipped": info["action_clipped"],
        }
        for k, v in row.items():
            trace.setdefault(k, []).append(v)

    # --- observation ---------------------------------------------------------------------------
    def _errors(self) -> dict[str, Array]:
        """The tracking errors (SI units) at the current inner observation, by layout part name (reference
        path). The rotation error and the measured internal wrench come from the compiled primitive
        :func:`coop_envs.agents.obs_kernel.object_terms` that the fast path calls too: NumPy would
        compute their small matrix products and the 6x6 solve in BLAS/LAPACK's summation order, which
        compiled code cannot reproduce bit for bit."""
        o = self._inner_obs.astype(float)
        lay = self.inner.obs_layout
        rot_err, h_int = self._obs_kernel.object_terms(lay.get(o, "object_quat"), lay.get(o, "wrench"),
                                                       lay.get(o, "ref_rot"))
        f_err = lay.get(o, "ref_contact_force")[2:] - lay.get(o, "contact_force")[2:]
        return {
            "pose_error": lay.get(o, "ref_pos") - lay.get(o, "object_pos"),
            "rotation_error": rot_err,
            "velocity_error": lay.get(o, "ref_vel") - lay.get(o, "object_vel"),
            "angular_velocity_error": lay.get(o, "ref_angvel") - lay.get(o, "object_angvel"),
            "internal_wrench_error": lay.get(o, "ref_internal_wrench") - h_int,
            "contact_force_error": f_err,
        }

    def _observe(self, integrate: bool, fill_history: bool = False) -> NDArray[np.float32]:
        """The learner's observation; ``integrate``: add this decision's errors to the integrals
        (reset to zero when contact becomes commanded); ``fill_history``: fill the window (reset).

        With ``fast=True`` one compiled call (:func:`coop_envs.agents.obs_kernel.observe`) on the env's
        preallocated buffers; otherwise the NumPy reference :meth:`_observe_reference`. Both give the
        same float32 observation bit for bit and update the same state (integrals, window, contact flag).
        """
        if not self.fast:
            return self._observe_reference(integrate, fill_history)
        obs, self._contact = self._obs_kernel.observe(
            self._inner_obs, self._base, self._residual, self._integral, self._history, integrate, fill_history,
            self._contact,
        )
        if self.config.privileged:  # constant over the episode; the reference's arithmetic, entry by entry
            sl = self.obs_layout.slices["privileged"]
            obs[sl] = np.clip(self._privileged / self._obs_scale[sl], -OBS_CLIP, OBS_CLIP)
        return obs

    def _observe_reference(self, integrate: bool, fill_history: bool) -> NDArray[np.float32]:
        """:meth:`_observe` in NumPy (the reference). The gravity feature g(q) is the controller's arm
        model's by the compiled chain (:meth:`coop_envs.agents.obs_kernel.ObservationKernel.gravity`, the
        fast path's too; it equals Pinocchio's g(q) to 1e-12, not bit for bit)."""
        o = self._inner_obs.astype(float)
        lay = self.inner.obs_layout
        s = self.obs_layout.slices
        cfg = self.config
        out = np.empty(self.obs_layout.size)
        errors = self._errors()
        f_c = float(lay.get(o, "ref_contact_force")[2])
        contact = f_c > 0.0
        if contact and not self._contact:
            self._integral[:] = 0.0
        self._contact = contact
        for name, value in errors.items():
            out[s[name]] = value
        for name, source in _INTEGRALS.items():
            if integrate:
                self._integral[s[name]] += errors[source] / cfg.decision_hz
            out[s[name]] = self._integral[s[name]]
        out[s["contact_force_command"]] = f_c
        if "contact_phase" in s:
            out[s["contact_phase"]] = float(contact)
        out[s["phase"]] = lay.get(o, "time")[0] / self.scenario.duration
        q = lay.get(o, "q")
        out[s["q"]] = q
        out[s["qd"]] = lay.get(o, "qd")
        out[s["base_action"]] = self._base
        out[s["previous_residual"]] = self._residual
        if cfg.history or cfg.features:
            wall = self.controller_config.environment
            f = float(lay.get(o, "contact_force")[2])
            depth = float(lay.get(o, "object_pos")[2]) + wall.object_radius - wall.wall_position
            if cfg.history:
                entry = np.concatenate(
                    [[f, depth, float(errors["contact_force_error"][0])], errors["internal_wrench_error"],
                     self._base, self._residual]
                )
                if fill_history:
                    self._history[:] = entry
                else:
                    self._history[:-1] = self._history[1:]
                    self._history[-1] = entry
                out[s["history"]] = self._history.ravel()
            if cfg.features:
                out[s["wall_stiffness_estimate"]] = f / (wall.stiffness * depth) if depth > 1e-4 else 0.0
                g = self._obs_kernel.gravity(q)
                out[s["gravity_deficit"]] = self._base - g / self._limit
        if cfg.privileged:
            out[s["privileged"]] = self._privileged
        return np.clip(out / self._obs_scale, -OBS_CLIP, OBS_CLIP).astype(np.float32)

    def render(self) -> NDArray[np.uint8] | None:
        """The plant env's frame (see :meth:`CoopImpedanceEnv.render`), rendered once per decision."""
        return self.inner.render()

    def close(self) -> None:
        """Close the plant env (and the counterfactual twin)."""
        self.inner.close()
        if self._twin is not None:
            self._twin.close()
