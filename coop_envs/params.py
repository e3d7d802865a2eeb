"""Typed, frozen parameters of the simulated set-up (spec system.md); loadable from YAML.

Frames: world frame of the thesis, x up (gravity along -x), z towards the wall. Every arm shares the
same kinematic structure; its base is placed by translation only (the bases are not rotated: the
left arm's posture is the mirror of the right arm's through its joint angles, which is equivalent
to the thesis's base rotated by pi about x_0 with alpha_2 = pi).

Arm structure (zero configuration: upper arm hanging along -x, elbow bent 90 deg, forearm and hand
pointing along +z), joints in order:

====  ======================  =====  ========================================
 j    name                    axis   located at
====  ======================  =====  ========================================
 1    shoulder roll           z      shoulder (base origin)
 2    shoulder pitch          y      shoulder
 3    elbow pitch             y      elbow, a2 = 0.32 m below the shoulder
 4    forearm yaw             z      elbow (axis along the forearm)
 5    wrist pitch             y      wrist, d4 = 0.28 m along the forearm
 6    wrist yaw               x      wrist
====  ======================  =====  ========================================

The end-effector frame T_i is at the hand tip, a6 = 0.20 m from the wrist along the hand. Joints
1-2, 3-4 and 5-6 intersect, so links 1, 3, 5 of the thesis have no body here (their mass is zero
in the thesis); the DH structure of table 4.1 (alpha = +-pi/2 between these pairs) is preserved.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coop_envs.config import CONFIG_ROOT, check_finite, load_yaml, non_negative, positive
from coop_envs.errors import ConfigError

Vec3 = tuple[float, float, float]

# Arms of example-robot-data's URDFs (coop_envs.robots; the [robots] extra).
# The smallest physics step [s] (100 kHz), and the most physics steps in an episode: the env tabulates
# its references per step, (34 + 6N) floats each (at most 560 MB for 6 arms).
MIN_TIMESTEP = 1e-5
MAX_EPISODE_STEPS = 1_000_000


def check_episode_steps(duration: float, timestep: float, scenario: str) -> None:
    """Raise ConfigError unless an episode of ``duration`` s takes at most MAX_EPISODE_STEPS steps."""
    steps = duration / timestep
    if steps > MAX_EPISODE_STEPS:
        raise ConfigError(
            f"scenario {scenario!r}: expected at most {MAX_EPISODE_STEPS} physics steps per episode "
            f"(duration / timestep), got {steps:.4g} (duration {duration:g} s, timestep {timestep:g} s)"
        )

URDF_ARMS = ("panda", "ur5")
EE_FRAME = "ee"  # the end-effector frame every arm model (Pinocchio and chain) names at the grasp point
ARM_MODELS = ("philips", "ideal", *URDF_ARMS)


def _check_vec(name: str, value: tuple[float, ...], n: int) -> None:
    if len(value) != n:
        raise ConfigError(f"{name}: expected {n} numbers, got {len(value)}")


@dataclass(frozen=True)
class LinkParams:
    """Rigid link: mass (kg), centre of mass (m) and diagonal inertia about it (kg m^2), body frame.

    Body frames are world-aligned at the zero configuration (see module docstring).
    """

    mass: float
    com: Vec3
    inertia: Vec3

    def __post_init__(self) -> None:
        positive("mass", self.mass)
        for i, v in enumerate(self.inertia):
            positive(f"inertia[{i}]", v)


@dataclass(frozen=True)
class ArmParams:
    """One Philips Experimental Robot Arm (6 DOF, spec system.md tables 4.1/4.2).

    Inertias are the thesis's (table 4.2, appendix C) re-expressed in our body frames: the upper arm
    lies along x (I_xx small), the forearm and the hand along z (I_zz small).
    """

    upper_arm_length: float = 0.32  # a2 [m]
    forearm_length: float = 0.28  # d4 [m]
    hand_length: float = 0.20  # a6 [m], wrist to end-effector frame (grasp point)
    upper_arm: LinkParams = LinkParams(2.9, (-0.16, 0.0, 0.0), (4.0e-3, 2.67e-2, 2.67e-2))
    forearm: LinkParams = LinkParams(0.8, (0.0, 0.0, 0.14), (5.4e-3, 5.4e-3, 4.225e-4))
    hand: LinkParams = LinkParams(0.2, (0.0, 0.0, 0.05), (3.467e-4, 2.641e-4, 1.307e-4))
    # Force/torque sensor body between hand and grasp: negligible mass [kg], point-like.
    sensor_mass: float = 1e-8
    # Joint torque limits [N m], joints 1..6. Not in the thesis: generous, documented choice
    # (nominal scenarios peak at a few N m; see `coop-envs scenarios --peak-torque`).
    torque_limit: tuple[float, float, float, float, float, float] = (40.0, 40.0, 20.0, 10.0, 10.0, 10.0)
    # Plant-only joint friction (the thesis neglects it): viscous [N m s/rad], Coulomb [N m].
    joint_damping: float = 0.0
    joint_frictionloss: float = 0.0
    # URDF arms (panda, ur5) only: every link mass and inertia of the URDF times this [-] (the
    # Philips arm's links above are scaled by ``scaled`` directly).
    mass_factor: float = 1.0

    def __post_init__(self) -> None:
        for name in ("upper_arm_length", "forearm_length", "hand_length", "sensor_mass", "mass_factor"):
            positive(name, getattr(self, name))
        _check_vec("torque_limit", self.torque_limit, 6)
        for i, v in enumerate(self.torque_limit):
            positive(f"torque_limit[{i}]", v)
        non_negative("joint_damping", self.joint_damping)
        non_negative("joint_frictionloss", self.joint_frictionloss)

    def scaled(self, mass_factor: float) -> ArmParams:
        """Copy with every link mass and inertia multiplied by ``mass_factor`` (model mismatch)."""

        def s(link: LinkParams) -> LinkParams:
            return LinkParams(link.mass * mass_factor, link.com, tuple(mass_factor * i for i in link.inertia))

        return ArmParams(
            self.upper_arm_length,
            self.forearm_length,
            self.hand_length,
            s(self.upper_arm),
            s(self.forearm),
            s(self.hand),
            self.sensor_mass,
            self.torque_limit,
            self.joint_damping,
            self.joint_frictionloss,
            self.mass_factor * mass_factor,
        )


@dataclass(frozen=True)
class ObjectParams:
    """The grasped rigid sphere: radius (m), mass (kg); inertia (2/5) m r^2 (kg m^2) each axis."""

    radius: float = 0.1
    mass: float = 0.1

    def __post_init__(self) -> None:
        positive("radius", self.radius)
        positive("mass", self.mass)

    @property
    def inertia(self) -> float:
        """Principal moment of inertia (kg m^2)."""
        return 0.4 * self.mass * self.radius**2


@dataclass(frozen=True)
class WallParams:
    """Compliant frictionless wall z_w = position (thesis eq. 5.8).

    ``model``: ``"linear"`` is the thesis's spring-damper, force S d + B d_dot while penetrating d>0
    (the force is never allowed to pull: clipped at zero); ``"hunt_crossley"`` is
    S d^n (1 + lambda d_dot), the thesis's recommended alternative without the impact jump.
    """

    position: float = 0.4  # z_env [m]
    stiffness: float = 1.0e4  # S_env [N/m] (hunt_crossley: N/m^n)
    damping: float = 1.0  # B_env [N s/m]
    model: str = "linear"
    hc_exponent: float = 1.5  # n, hunt_crossley only
    hc_lambda: float = 0.1  # lambda [s/m], hunt_crossley only
    enabled: bool = True

    def __post_init__(self) -> None:
        positive("stiffness", self.stiffness)
        non_negative("damping", self.damping)
        if self.model not in ("linear", "hunt_crossley"):
            raise ConfigError(f"model: expected 'linear' or 'hunt_crossley', got {self.model!r}")


@dataclass(frozen=True)
class WeldParams:
    """Soft weld of each grasp (MuJoCo equality): solref (time constant s, damping ratio), solimp."""

    solref: tuple[float, float] = (0.002, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.99, 0.999, 0.001, 0.5, 2.0)


@dataclass(frozen=True)
class SceneParams:
    """Everything that defines the simulated scene. Positions in m (world), time in s."""

    n_arms: int = 2
    # "philips" (thesis arm, 6 DOF), "ideal" (free-floating end-effectors), or a URDF arm from
    # example-robot-data (the [robots] extra, see coop_envs.robots): "panda" (7 DOF), "ur5" (6 DOF).
    arm_model: str = "philips"
    arm: ArmParams = ArmParams()
    # Base positions of the arms (m, world). Default: right arm y = +0.21, left arm y = -0.21.
    base_positions: tuple[Vec3, ...] = ((0.0, 0.21, 0.0), (0.0, -0.21, 0.0))
    # Base rotations (rotation vectors, rad, base to world), one per arm; () = unrotated bases.
    base_rotations: tuple[Vec3, ...] = ()
    object: ObjectParams = ObjectParams()
    wall: WallParams = WallParams()
    weld: WeldParams = WeldParams()
    gravity: Vec3 = (-9.81, 0.0, 0.0)  # [m/s^2], thesis frame: x up
    timestep: float = 0.001  # [s], 1 kHz physics
    integrator: str = "implicitfast"
    # Grasp points on the sphere, as unit directions in the object frame (scaled by the radius).
    grasp_directions: tuple[Vec3, ...] = ((0.0, 1.0, 0.0), (0.0, -1.0, 0.0))
    ideal_ee_mass: float = 1.0  # [kg], "ideal" free-floating end-effectors only
    ideal_ee_inertia: float = 0.01  # [kg m^2], "ideal" end-effectors only
    ideal_force_limit: float = 50.0  # [N], action scale of an ideal EE's commanded force
    ideal_moment_limit: float = 5.0  # [N m], action scale of an ideal EE's commanded moment

    def __post_init__(self) -> None:
        check_finite(self)
        if not 2 <= self.n_arms <= 6:
            raise ConfigError(f"n_arms: expected 2 to 6, got {self.n_arms}")
        if self.arm_model not in ARM_MODELS:
            raise ConfigError(f"arm_model: expected one of {list(ARM_MODELS)}, got {self.arm_model!r}")
        if self.arm_model != "ideal" and self.n_arms != len(self.base_positions):
            raise ConfigError(
                f"base_positions: expected {self.n_arms} positions, got {len(self.base_positions)}"
            )
        if self.base_rotations and len(self.base_rotations) != len(self.base_positions):
            raise ConfigError(
                f"base_rotations: expected {len(self.base_positions)} rotation vectors or none, "
                f"got {len(self.base_rotations)}"
            )
        if len(self.grasp_directions) != self.n_arms:
            raise ConfigError(
                f"grasp_directions: expected {self.n_arms} directions, got {len(self.grasp_directions)}"
            )
        for name in ("timestep", "ideal_ee_mass", "ideal_ee_inertia", "ideal_force_limit", "ideal_moment_limit"):
            positive(name, getattr(self, name))
        if self.timestep < MIN_TIMESTEP:
            raise ConfigError(f"timestep: expected at least {MIN_TIMESTEP:g} s, got {self.timestep!r}")
        if self.timestep > self.weld.solref[0] / 2:
            raise ConfigError(
                f"timestep: expected at most weld.solref[0] / 2 = {self.weld.solref[0] / 2:g} s (MuJoCo needs the "
                f"weld's time constant to span at least two steps), got {self.timestep!r}"
            )
        if self.integrator not in ("Euler", "implicitfast", "implicit", "RK4"):
            raise ConfigError(f"integrator: expected a MuJoCo integrator name, got {self.integrator!r}")
        if 0 < self.weld.solref[0] < 2 * self.timestep:  # MuJoCo would clamp it silently (refsafe)
            raise ConfigError(
                f"weld.solref: expected a time constant >= 2 timestep = {2 * self.timestep} s, "
                f"got {self.weld.solref[0]}"
            )

    def base_rotvec(self, i: int) -> Vec3:
        """Rotation vector (rad) of arm i's base; zero when ``base_rotations`` is empty."""
        return self.base_rotations[i] if self.base_rotations else (0.0, 0.0, 0.0)

    def grasp_points_object(self) -> np.ndarray:
        """Grasp points r_i^o in the object frame (m), shape (n_arms, 3)."""
        d = np.asarray(self.grasp_directions, dtype=float)
        return self.object.radius * d / np.linalg.norm(d, axis=1, keepdims=True)


def load_scene(path: str | Path | None = None) -> SceneParams:
    """Scene parameters from a YAML file (default: configs/scene/default.yaml)."""
    return load_yaml(SceneParams, path or CONFIG_ROOT / "scene" / "default.yaml")
