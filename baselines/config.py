"""Typed, validated configuration of the cascade controller (configs/controllers/NAME.yaml).

Defaults are the thesis's values (spec controllers.md). Gains are diagonals of 6x6 matrices over
[translation x y z; rotation x y z]. Positive definiteness of diagonal matrices = all entries > 0.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from coop_envs.config import CONFIG_ROOT, load_named, positive
from coop_envs.errors import ConfigError
from coop_envs.params import ARM_MODELS, ArmParams, SceneParams

Vec6 = tuple[float, float, float, float, float, float]

CONTROLLER_DIR = CONFIG_ROOT / "controllers"


def _pd(name: str, diag: tuple[float, ...]) -> None:
    if len(diag) != 6:
        raise ConfigError(f"{name}: expected 6 diagonal entries, got {len(diag)}")
    bad = [v for v in diag if not v > 0]
    if bad:
        raise ConfigError(f"{name}: expected a positive definite (all entries > 0) diagonal, got {list(diag)}")


WrenchFeedforward = Literal["measured", "desired_internal", "desired_contact", "desired"]  # MotionLoopConfig


@dataclass(frozen=True)
class MotionLoopConfig:
    """Task-space inverse dynamics (T3.18, T3.19): K_p [1/s^2], K_v [1/s] (error dynamics T3.23)."""

    kp: Vec6 = (100.0,) * 6
    kv: Vec6 = (12.0,) * 6
    # Joint-space floor (not in the thesis; 0 = off): tau += joint_stiffness dq + joint_damping (dqd_r - qd)
    # with dq = J^-1 [p_ir - p; xi] and dqd_r = J^-1 [v_ir; w_ir], so that every joint has at least this
    # physical stiffness [N m/rad] and damping [N m s/rad] whatever its model inertia (K_p, K_v act through
    # M: K_p M_jj is 0.014 N m/rad at the Philips wrist). See ROBUST_JOINT_FLOOR and docs/robust_base.md.
    joint_stiffness: float = 0.0
    joint_damping: float = 0.0
    # "none": k dq + d (dqd_r - qd) as above. "stiffness" / "all": the floor's answer to a rigid-body error of
    # the held object (the part of its EE wrenches w_i = J_i^-T tau_floor,i that a common object displacement
    # explains), of its stiffness / of its stiffness and damping, is replaced by the dynamically consistent
    # wrenches of the same net object wrench, Lambda_i G_i^T a_o (every EE accelerated as one rigid body;
    # Lambda_i the model's EE inertia), which squeeze nothing; its answer to the hands' errors relative to
    # each other is kept (docs/robust_base.md).
    joint_floor_consistent: Literal["none", "stiffness", "all"] = "none"
    # The wrench h_ff of the feedforward tau += J^T h_ff (T3.19). "measured": the measured wrenches (the
    # thesis's). With a plant motor gain g the plant applies g J^T h, so (g - 1) of the measured wrench is fed
    # back positively through the stiff grasp and the wall (docs/robust_base.md, "Motor gain errors").
    # "desired_internal": their internal part (I - G^+ G) h replaced by the desired internal wrench;
    # "desired_contact": the measured contact force in their net part replaced by the object loop's desired one,
    # the difference distributed dynamically consistently (Lambda_i G_i^T a_o, as the consistent floor: every EE
    # accelerated as one rigid body); "desired": both.
    wrench_feedforward: WrenchFeedforward = "measured"
    # With "desired_contact"/"desired": the cutoff [Hz] of a first-order low-pass on the contact-force replacement
    # whose output is distributed statically (by G^+, no internal part: balanced by the grasp when the wall blocks
    # the motion), the rest dynamically consistently as above; 0 = all of it consistently.
    contact_feedforward_split_hz: float = 0.0

    def __post_init__(self) -> None:
        _pd("motion.kp", self.kp)
        _pd("motion.kv", self.kv)
        for name in ("joint_stiffness", "joint_damping", "contact_feedforward_split_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ConfigError(f"motion.{name}: expected a finite number >= 0, got {v}")
        if self.joint_floor_consistent not in ("none", "stiffness", "all"):
            raise ConfigError("motion.joint_floor_consistent: expected 'none', 'stiffness' or 'all', got "
                              f"{self.joint_floor_consistent!r}")
        if self.wrench_feedforward not in typing.get_args(WrenchFeedforward):
            *first, last = (repr(v) for v in typing.get_args(WrenchFeedforward))
            raise ConfigError(f"motion.wrench_feedforward: expected {', '.join(first)} or {last}, "
                              f"got {self.wrench_feedforward!r}")



@dataclass(frozen=True)
class InternalLoopConfig:
    """Internal-force impedance per arm (T3.33), tuned by T4.14-T4.17 at the initial configuration.

    D_i = (J M^-1 J^T)^-1 = Q Q^T, S_i = Q S_0 Q^T, B_i = 2 Q B_0 S_0^(1/2) Q^T, all times ``scale``.
    S_0 [1/s^2] (eigenfrequencies sqrt(S_0) rad/s), B_0 [-] (1 = critical damping).
    """

    enabled: bool = True
    s0: Vec6 = (100.0,) * 6
    b0: Vec6 = (1.0,) * 6
    scale: float = 1.0  # thesis fig. 4.7: D_i, B_i, S_i all x10
    # Axes in which D_i, S_i, B_i are held constant (docs/thesis_outcomes.md, "Internal impedance in the hand's frame"):
    # "hand": X_i = T X_i0 T^T with T = blkdiag(R_i R_i0^T, R_i R_i0^T) (R_i the EE rotation of the
    # controller's model now, R_i0 at the first step), so the impedance turns with the hand like its
    # task-space inertia Lambda_i(q) does; "world": frozen in world axes at q_i0 (thesis-literal);
    # "retune": T4.14-T4.17 re-evaluated from Lambda_i(q) at every step.
    frame: Literal["hand", "world", "retune"] = "hand"
    # First-order low-pass on the measured internal wrench [Hz] (0 = off, the thesis's loop). Not
    # needed with frame "hand" or "retune"; with "world" the loop leaves the discrete stability region
    # once Lambda_i(q) turns away from D_i (period-2 oscillation), which a filter masks.
    filter_hz: float = 0.0
    # Anti-windup (not in the thesis): the reference x_ir stays within [m, rad] of the desired x_id
    # (position distance, rotation angle); beyond, it is projected back and its outward velocity
    # removed. 0 = unbounded (the thesis's loop).
    reference_bound: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if len(self.reference_bound) != 2 or not all(math.isfinite(v) and v >= 0.0 for v in self.reference_bound):
            raise ConfigError(
                f"internal.reference_bound: expected [m, rad], 2 finite numbers >= 0, got {list(self.reference_bound)}")
        _pd("internal.s0", self.s0)
        _pd("internal.b0", self.b0)
        positive("internal.scale", self.scale)
        if self.filter_hz < 0:
            raise ConfigError(f"internal.filter_hz: expected >= 0, got {self.filter_hz}")


@dataclass(frozen=True)
class EnvironmentModel:
    """The controller's own model of the wall (T5.8); may differ from the plant's."""

    wall_position: float = 0.4  # z_env [m]
    stiffness: float = 1.0e4  # S_env [N/m]
    damping: float = 1.0  # B_env [N s/m]
    object_radius: float = 0.1  # [m]
    contact_directions: Vec6 = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0)  # diagonal of the selection Sigma

    def __post_init__(self) -> None:
        positive("environment.stiffness", self.stiffness)
        positive("environment.object_radius", self.object_radius)


@dataclass(frozen=True)
class ObjectLoopConfig:
    """Object impedance (T5.1, T5.14): D_o [kg], B_o [N s/m], S_o [N/m] (rotation: per rad).

    ``stiffness_net`` = S_o - Sigma S_env and ``damping_net`` = B_o - Sigma B_env must be positive
    definite (T5.14); the loop adds Sigma S_env, Sigma B_env of its environment model.
    ``form``: ``"model"`` is the thesis's form (desired contact force from the wall model at x_od),
    ``"measured"`` replaces it by the wall's measured contact force (load cell observation):
    positive force feedback of loop gain Sigma S_env / S_o ~ 0.99 (kept to show it);
    ``"corrected"`` is the model form plus a bounded integral correction c of the contact-force
    error, f_d = f_model(x_od) + c, dc/dt = k_c (f_cmd - f_meas) while contact is commanded
    (f_cmd > 0, observation ``ref_contact_force``), |c| <= c_max. Negative feedback: a force deficit
    raises c, which moves x_od into the wall by c / (S_o - Sigma S_env), and the measured force
    rises by S_wall times that; the integral loop's gain is k_c S_wall / (S_o - Sigma S_env) [1/s]
    (k_c = 0.02: ~2 1/s on the nominal wall, well below the 31 rad/s object impedance;
    c_max = 0.01 N: about +-1 N of contact force on the nominal wall).
    """

    enabled: bool = True
    form: Literal["model", "measured", "corrected"] = "model"
    inertia: Vec6 = (0.1,) * 6
    damping_net: Vec6 = (6.28,) * 6
    stiffness_net: Vec6 = (98.7,) * 6
    correction_gain: float = 0.02  # k_c [1/s], form "corrected" only (loop pole k_c S_env/S_net ≈ 2 /s)
    correction_bound: float = 0.01  # c_max [N], form "corrected" only (≈ ±1 N of contact force)

    def __post_init__(self) -> None:
        _pd("object.inertia", self.inertia)
        _pd("object.damping_net", self.damping_net)
        _pd("object.stiffness_net", self.stiffness_net)
        if not (self.correction_gain >= 0 and self.correction_bound >= 0):
            raise ConfigError(
                f"object.correction_gain, correction_bound: expected >= 0, got {self.correction_gain}, "
                f"{self.correction_bound}"
            )


@dataclass(frozen=True)
class NullspaceConfig:
    """Posture PD of redundant arms (nj > 6) in the null space of the task (docs/nullspace.md):
    qdd_0 = K_p (q_p - q) - K_d qd, q_p the grasp posture at the first control step; ignored for 6 joints."""

    kp: float = 25.0  # K_p [1/s^2], every joint
    kd: float = 10.0  # K_d [1/s], every joint

    def __post_init__(self) -> None:
        if self.kp < 0 or self.kd < 0:
            raise ConfigError(f"nullspace.kp/kd: expected >= 0, got {self.kp}, {self.kd}")


@dataclass(frozen=True)
class AdaptationConfig:
    """cascade_pi: integral set-point adaptation, updated every control step (all 0 = off).

    - desired internal wrench offset += ki_internal * dt * (h_Id - h_I measured), projected into Ker G;
    - object z set-point offset += ki_force * dt * (f_cmd - f_meas) while contact is commanded
      (f_cmd > 0), clipped to +-force_bound. Loop gain ki_force * S_wall [1/s].
    """

    ki_internal: float = 0.0  # [1/s]
    ki_force: float = 0.0  # [m/(N s)]
    force_bound: float = 0.005  # [m]

    def __post_init__(self) -> None:
        for name in ("ki_internal", "ki_force", "force_bound"):
            if getattr(self, name) < 0:
                raise ConfigError(f"adaptation.{name}: expected >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class FrictionIdentificationConfig:
    """Online identification of the plant's joint friction and its compensation (forgetting 0 = off).

    Every control step while no contact is commanded (f_cmd <= 0; frozen after), recursive least
    squares with forgetting factor ``forgetting`` on each joint's equation
    tau_prev - RNEA_model(q, qd, qdd) - J^T h = th0 RNEA_model + th1 qd + th2 tanh(qd / eps),
    qdd = (qd - qd_prev) / dt, th = (link-mass factor - 1, viscous b, Coulomb c), shared by every joint
    and arm, th(0) = 0, P(0) = initial_covariance I at each episode start. The compensation adds
    clip(th1 - dead_zone[0], 0, max_compensation[0]) qd + clip(th2 - dead_zone[1], 0, max_compensation[1])
    tanh(qd / eps) to the joint torques (eps = CascadeConfig.friction_velocity_scale). The dead zone
    keeps estimation noise on a frictionless plant from being fed back (docs/residual_rl.md).
    With ``max_mass_compensation`` > 0 the link-mass error is compensated as well (certainty
    equivalence on its regressor): the model's inverse dynamics RNEA_model(q, qd, qdd_des) times 1 + m,
    m = sign(th) clip(|th| - mass_dead_zone, 0, max_mass_compensation), where th is the consensus of
    per-joint estimates (scalar RLS per joint on the same equation, the shared friction estimates
    subtracted): over the joints whose regressor had an RMS of at least ``mass_excitation`` over the
    memory 1 / (1 - forgetting) steps, if at least ``mass_min_joints`` take part and all agree in sign,
    the least in magnitude, else 0. A link-mass error scales every joint alike; an actuator gain error
    (per joint, either sign) biases the shared th0 but not this consensus. Applied in free motion and
    in contact (with the estimates frozen there). 0 = not compensated (the per-joint estimates are not run).
    """

    forgetting: float = 0.0  # [-] per step, in (0, 1]; 0 = off
    initial_covariance: float = 100.0  # [-]
    dead_zone: tuple[float, float] = (0.02, 0.002)  # [N m s/rad, N m]
    max_compensation: tuple[float, float] = (0.1, 0.01)  # [N m s/rad, N m]
    mass_dead_zone: float = 0.01  # [-], on the link-mass factor - 1
    max_mass_compensation: float = 0.0  # [-], bound of |m|; 0 = the link-mass estimate is not fed back
    mass_excitation: float = 0.3  # [N m], regressor RMS a joint needs to take part in the consensus
    mass_min_joints: int = 3  # joints that must take part (Philips arms: joints 1-3 carry the gravity load)

    def __post_init__(self) -> None:
        if not 0.0 <= self.forgetting <= 1.0:
            raise ConfigError(f"friction_identification.forgetting: expected a number in [0, 1], got {self.forgetting}")
        positive("friction_identification.initial_covariance", self.initial_covariance)
        for name in ("dead_zone", "max_compensation"):
            v = getattr(self, name)
            if len(v) != 2 or min(v) < 0:
                raise ConfigError(f"friction_identification.{name}: expected 2 numbers >= 0, got {v!r}")
        for name in ("mass_dead_zone", "max_mass_compensation", "mass_excitation"):
            if not getattr(self, name) >= 0.0:
                raise ConfigError(f"friction_identification.{name}: expected a number >= 0, got {getattr(self, name)}")
        if self.mass_min_joints < 1:
            raise ConfigError(
                f"friction_identification.mass_min_joints: expected an integer >= 1, got {self.mass_min_joints}")
        if self.max_mass_compensation > 0.0 and not 0.0 < self.forgetting < 1.0:
            raise ConfigError(
                "friction_identification.forgetting: expected a number in (0, 1) with max_mass_compensation > 0"
                f" (its excitation test needs a finite memory), got {self.forgetting}")


@dataclass(frozen=True)
class CascadeConfig:
    """The whole cascade: loops, the controller's models of the arms and of the environment."""

    name: str = "all_loops"
    description: str = ""
    motion: MotionLoopConfig = field(default_factory=MotionLoopConfig)
    internal: InternalLoopConfig = field(default_factory=InternalLoopConfig)
    object: ObjectLoopConfig = field(default_factory=ObjectLoopConfig)
    environment: EnvironmentModel = field(default_factory=EnvironmentModel)
    adaptation: AdaptationConfig = field(default_factory=AdaptationConfig)
    arm: ArmParams = field(default_factory=ArmParams)  # the controller's model of every arm
    base_positions: tuple[tuple[float, float, float], ...] = ((0.0, 0.21, 0.0), (0.0, -0.21, 0.0))
    gravity: tuple[float, float, float] = (-9.81, 0.0, 0.0)
    timestep: float = 0.001  # [s], control period (= physics step)
    # Damped inverse of J: used when |det J| < singular_det; damping lambda [-] (Nakamura-Hanafusa).
    singular_det: float = 1e-4
    damping_lambda: float = 0.02
    # The controller's arms: "philips" (from ``arm``) or a URDF arm ("panda", "ur5"; ``arm`` supplies
    # mass_factor / sensor_mass), bases rotated by ``base_rotations`` (rotation vectors [rad]; () = none).
    arm_model: str = "philips"
    base_rotations: tuple[tuple[float, float, float], ...] = ()
    nullspace: NullspaceConfig = field(default_factory=NullspaceConfig)
    # Joint friction compensation tau += b qd + c tanh(qd / friction_velocity_scale) with the model's
    # (arm.joint_damping, arm.joint_frictionloss) plus the friction modulation; [rad/s].
    friction_velocity_scale: float = 0.01
    friction_identification: FrictionIdentificationConfig = field(default_factory=FrictionIdentificationConfig)
    # Orientation error of every loop: "thesis" = 1/2 vee(R_b R_a^T - R_a R_b^T) = sin(theta) axis with
    # its L of T3.16 (valid below pi/2; the thesis-literal form), "log" = theta axis (the log map, valid
    # over [0, pi]) with L = J_r^-1(e), the same form d/dt e = L^T w_b - L w_a (docs/robust_base.md).
    orientation_error: Literal["thesis", "log"] = "thesis"

    def __post_init__(self) -> None:
        if self.orientation_error not in ("thesis", "log"):
            raise ConfigError(f"orientation_error: expected 'thesis' or 'log', got {self.orientation_error!r}")
        if self.arm_model not in ARM_MODELS or self.arm_model == "ideal":
            names = [a for a in ARM_MODELS if a != "ideal"]
            raise ConfigError(f"arm_model: expected one of {names}, got {self.arm_model!r}")
        positive("timestep", self.timestep)
        positive("singular_det", self.singular_det)
        positive("damping_lambda", self.damping_lambda)
        positive("friction_velocity_scale", self.friction_velocity_scale)

    def s_o(self) -> np.ndarray:
        """S_o = (S_o - Sigma S_env) + Sigma S_env, diagonal (6,)."""
        sel = np.asarray(self.environment.contact_directions)
        return np.asarray(self.object.stiffness_net) + sel * self.environment.stiffness

    def b_o(self) -> np.ndarray:
        """B_o = (B_o - Sigma B_env) + Sigma B_env, diagonal (6,)."""
        sel = np.asarray(self.environment.contact_directions)
        return np.asarray(self.object.damping_net) + sel * self.environment.damping


    def for_scene(self, scene: SceneParams) -> CascadeConfig:
        """This config on the arms of ``scene``: its arm model, base layout and gravity (the controller's
        arm parameters ``arm`` stay this config's own, so a plant mismatch stays a mismatch)."""
        return dataclasses.replace(
            self,
            arm_model=scene.arm_model,
            base_positions=scene.base_positions,
            base_rotations=scene.base_rotations,
            gravity=scene.gravity,
        )

    def base_rotvec(self, i: int) -> tuple[float, float, float]:
        """Rotation vector (rad) of arm i's base; zero when ``base_rotations`` is empty."""
        return self.base_rotations[i] if self.base_rotations else (0.0, 0.0, 0.0)

    def torque_limits(self) -> np.ndarray:
        """Joint torque limits (N m) of one of the controller's arms: the Philips arm's or the URDF's."""
        if self.arm_model == "philips":
            return np.asarray(self.arm.torque_limit, dtype=float)
        from coop_envs.robots import torque_limits

        return torque_limits(self.arm_model)


# The robust variant of any cascade config (docs/robust_base.md): what
# ``coop-envs evaluate`` and CoopImpedanceResidual-v1 use by default; ``variant="thesis"`` keeps a
# config as the thesis wrote it (its dataclass defaults). Values and how they were chosen:
# - orientation error: the log map (valid over [0, pi]) in every loop;
# - joint-space floor k = 1 N m/rad, d = 0.03 N m s/rad (the thesis's K_p M_jj, K_v M_jj are 0.014 N m/rad and
#   0.0017 N m s/rad at the Philips wrist pitch): the pair kept from the candidates of docs/robust_base.md,
#   the only one whose nominal wall_all_loops episode survives 0.5 N m of unmodelled torque on each wrist
#   joint, 2 and 3 extra steps of sensor delay and a 0.6 kg object; stiffer or more damped floors lose the
#   delay margin first. Every joint's 1 kHz loop stays below spectral radius 1 with up to 2 steps of delay
#   (coop_envs.baselines.robustness.discrete_joint_radius, tests/test_robust_base.py);
# - internal reference bound 0.1 m / 0.5 rad: 8.5x / 7.5x the largest deviation of x_ir from x_id in the
#   nominal and 12 training-mix episodes of wall_all_loops (11.8 mm, 0.067 rad; seeds 95000-95011,
#   docs/robust_base.md); it keeps the reference away from theta = pi, where the log map changes branch.
ROBUST_JOINT_FLOOR = (1.0, 0.03)  # [N m/rad], [N m s/rad]
ROBUST_REFERENCE_BOUND = (0.1, 0.5)  # [m], [rad]
# "robust-consistent" (an option, not the default; docs/robust_base.md): robust with the floor's answer to a
# rigid-body error of the object made dynamically consistent (joint_floor_consistent "all"), which removes the
# floor's nominal internal-wrench excess, and k raised to 2 N m/rad, which restores the wrist's torque margin
# (0.43 -> 0.74 N m); it costs friction dose (0.41 -> 0.09 N m s/rad).
CONSISTENT_JOINT_FLOOR = (2.0, 0.03)  # [N m/rad], [N m s/rad]
# "robust-contact-ff" (an option, not the default; docs/robust_base.md, "Motor gain errors"): robust with the
# contact force fed forward as desired, not as measured (wrench_feedforward "desired_contact"), which removes the
# positive feedback (g - 1) f_contact of a plant motor gain g through the wall; the replacement's part below
# 0.5 Hz distributed statically (of 0, 0.2, 0.5 and 2 Hz the one whose nominal internal-wrench RMS, seeds
# 1000-1019, is within 1% of robust's; all consistently: +13%).
CONTACT_FF_SPLIT_HZ = 0.5  # [Hz]
Variant = Literal["robust", "thesis", "robust-consistent", "robust-contact-ff"]
VARIANTS: tuple[Variant, ...] = typing.get_args(Variant)


def controller_variant(config: CascadeConfig, variant: str) -> CascadeConfig:
    """``config`` as ``variant``: ``"thesis"`` = unchanged (the thesis-literal loops), ``"robust"`` = with the
    log-map orientation error, the joint-space floor and the internal-reference bound (ROBUST_*),
    ``"robust-consistent"`` = robust with the consistent floor (CONSISTENT_JOINT_FLOOR),
    ``"robust-contact-ff"`` = robust with the desired contact force fed forward (wrench_feedforward)."""
    if variant == "thesis":
        return config
    if variant not in VARIANTS:
        raise ConfigError(f"variant: expected one of {list(VARIANTS)}, got {variant!r}")
    consistent = variant == "robust-consistent"
    k, d = CONSISTENT_JOINT_FLOOR if consistent else ROBUST_JOINT_FLOOR
    motion = dataclasses.replace(config.motion, joint_stiffness=k, joint_damping=d,
                                 joint_floor_consistent="all" if consistent else config.motion.joint_floor_consistent)
    if variant == "robust-contact-ff":
        motion = dataclasses.replace(motion, wrench_feedforward="desired_contact",
                                     contact_feedforward_split_hz=CONTACT_FF_SPLIT_HZ)
    return dataclasses.replace(
        config,
        orientation_error="log",
        motion=motion,
        internal=dataclasses.replace(config.internal, reference_bound=ROBUST_REFERENCE_BOUND),
    )


def list_controller_configs() -> dict[str, str]:
    """Names of the cascade configs configs/controllers/*.yaml with their descriptions.

    ``ideal_*.yaml`` are :class:`coop_envs.baselines.ideal.IdealImpedanceConfig` files and are not listed.
    """
    paths = sorted(p for p in CONTROLLER_DIR.glob("*.yaml") if not p.stem.startswith("ideal_"))
    return {p.stem: load_controller_config(p).description for p in paths}


def load_controller_config(name_or_path: str | Path) -> CascadeConfig:
    """A controller config by name (configs/controllers/NAME.yaml) or by path to a YAML file."""
    return load_named(CascadeConfig, CONTROLLER_DIR, name_or_path, "controller config")
