"""Scenarios: named, versioned task references for the cooperative-manipulation suite.

A scenario (one YAML file in ``configs/scenarios/``, see spec scenarios.md) says what the object is
commanded to do: its pose trajectory, the desired internal wrench, the commanded wall-contact force,
an external disturbance, the initial pose offset and which controller configuration the baseline
uses. :class:`ScenarioReference` turns a :class:`ScenarioConfig` into analytic references that the
environment samples at 1 kHz with :meth:`ScenarioReference.evaluate`.

Frames and units: world frame (gravity along -x, wall plane z = 0.4 m), metres, radians, seconds,
newtons. Rotation matrices map object to world axes. Every trajectory is closed-form: position,
velocity and acceleration are exact derivatives of each other wherever the profile is smooth; the
only exceptions are the deliberate steps documented per profile kind (a raw velocity step, a sine
velocity starting at a non-zero phase, and the kinks of a linear ramp), where the derivative jumps
and the acceleration carries no impulse.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from coop_envs.config import CONFIG_ROOT, load_yaml, non_negative, positive
from coop_envs.errors import ConfigError, UnknownNameError
from coop_envs.geometry import min_jerk, rotvec_to_matrix, skew

Array = NDArray[np.float64]
# Fixed-length vectors are typed as variable-length tuples and their length is checked in
# __post_init__ (coop_envs.config cannot convert fixed-length tuple types yet).
Vec3 = tuple[float, ...]
Vec6 = tuple[float, ...]
ProfileKind = Literal["min_jerk", "velocity", "sine_velocity"]
RampShape = Literal["linear", "min_jerk"]

SCENARIO_DIR = CONFIG_ROOT / "scenarios"
DEFAULT_SCENARIO = "wall_all_loops"

# Fields each profile kind uses besides ``kind`` and ``start``; every other field must keep its default.
_KIND_FIELDS: dict[str, frozenset[str]] = {
    "min_jerk": frozenset({"duration", "amplitude"}),
    "velocity": frozenset({"velocity", "pt1_time_constant"}),
    "sine_velocity": frozenset({"velocity", "frequency", "phase"}),
}


def _check_length(name: str, value: tuple[float, ...], n: int) -> None:
    """Raise ConfigError unless ``value`` has ``n`` entries."""
    if len(value) != n:
        raise ConfigError(f"{name}: expected {n} numbers, got {len(value)}: {list(value)!r}")


def _ramp(u: float, duration: float, shape: RampShape) -> tuple[float, float, float]:
    """Ramp from 0 to 1 over ``duration`` (s) starting at u = 0 (s): value, d/dt (1/s), d2/dt2 (1/s^2).

    A zero duration is a step at u = 0. A linear ramp has zero second derivative (its kinks carry no
    impulse); a min-jerk ramp is a quintic with zero velocity and acceleration at both ends.
    """
    if duration <= 0.0:
        return (1.0, 0.0, 0.0) if u >= 0.0 else (0.0, 0.0, 0.0)
    if shape == "linear":
        if u <= 0.0:
            return 0.0, 0.0, 0.0
        if u >= duration:
            return 1.0, 0.0, 0.0
        return u / duration, 1.0 / duration, 0.0
    s, ds, dds = min_jerk(u / duration)
    return s, ds / duration, dds / (duration * duration)


@dataclass(frozen=True)
class ProfileComponent:
    """One additive component of a motion profile: a scalar shape s(t) times a weight.

    Shared part of :class:`TranslationComponent` and :class:`RotationComponent`. Before ``start``
    every kind contributes nothing. Kinds (u = t - start, s):

    - ``min_jerk``: quintic from 0 to ``amplitude`` over ``duration``; weight = amplitude.
    - ``velocity``: constant ``velocity`` from ``start`` on. Without filter (``pt1_time_constant``
      = 0) the velocity steps at ``start``: position u*v, acceleration zero (the jump carries no
      impulse). With a PT1 filter tau: velocity v (1 - exp(-u/tau)), position
      v (u - tau (1 - exp(-u/tau))), acceleration v exp(-u/tau)/tau. Weight = velocity.
    - ``sine_velocity``: velocity = v sin(2 pi f u + phase), integrated in closed form so that the
      position is continuous (zero) at ``start``: position v (cos(phase) - cos(2 pi f u + phase))
      / (2 pi f). With a non-zero phase the velocity steps at ``start``. Weight = velocity.
    """

    kind: ProfileKind
    start: float = 0.0
    """Start time (s)."""
    duration: float = 0.0
    """Duration of the min-jerk blend (s); min_jerk only."""
    pt1_time_constant: float = 0.0
    """First-order filter time constant of the velocity step (s), 0 = raw step; velocity only."""
    frequency: float = 0.0
    """Frequency of the velocity sine (Hz); sine_velocity only."""
    phase: float = 0.0
    """Phase of the velocity sine at ``start`` (rad); sine_velocity only."""

    def __post_init__(self) -> None:
        where = type(self).__name__
        non_negative(f"{where}.start", self.start)
        non_negative(f"{where}.pt1_time_constant", self.pt1_time_constant)
        if self.kind == "min_jerk":
            positive(f"{where}.duration", self.duration)
        if self.kind == "sine_velocity":
            positive(f"{where}.frequency", self.frequency)
        used = _KIND_FIELDS[self.kind] | {"kind", "start"}
        for f in dataclasses.fields(self):
            if f.name not in used and getattr(self, f.name) != f.default:
                raise ConfigError(
                    f"{where}.{f.name}: expected no value for kind {self.kind!r} (uses {sorted(used)}), "
                    f"got {getattr(self, f.name)!r}"
                )

    @property
    def weight(self) -> float | Vec3:
        """What the shape multiplies: ``amplitude`` for min_jerk, ``velocity`` otherwise."""
        return getattr(self, "amplitude" if self.kind == "min_jerk" else "velocity")

    def shape(self, t: float) -> tuple[float, float, float]:
        """Shape s(t) and its first and second time derivatives at time ``t`` (s)."""
        u = t - self.start
        if u < 0.0:
            return 0.0, 0.0, 0.0
        if self.kind == "min_jerk":
            return _ramp(u, self.duration, "min_jerk")
        if self.kind == "velocity":
            tau = self.pt1_time_constant
            if tau == 0.0:
                return u, 1.0, 0.0
            decay = math.exp(-u / tau)
            return u - tau * (1.0 - decay), 1.0 - decay, decay / tau
        omega = 2.0 * math.pi * self.frequency
        arg = omega * u + self.phase
        return (math.cos(self.phase) - math.cos(arg)) / omega, math.sin(arg), omega * math.cos(arg)


@dataclass(frozen=True)
class TranslationComponent(ProfileComponent):
    """Additive translation component of the commanded object position (world axes)."""

    amplitude: Vec3 = (0.0, 0.0, 0.0)
    """Displacement of a min-jerk blend (m, world)."""
    velocity: Vec3 = (0.0, 0.0, 0.0)
    """Constant velocity, or amplitude of the velocity sine (m/s, world)."""

    def __post_init__(self) -> None:
        _check_length("TranslationComponent.amplitude", self.amplitude, 3)
        _check_length("TranslationComponent.velocity", self.velocity, 3)
        super().__post_init__()


@dataclass(frozen=True)
class RotationComponent(ProfileComponent):
    """Additive component of the rotation angle theta(t) about :attr:`RotationConfig.axis`."""

    amplitude: float = 0.0
    """Angle of a min-jerk blend (rad)."""
    velocity: float = 0.0
    """Constant angular rate, or amplitude of the angular-rate sine (rad/s)."""


@dataclass(frozen=True)
class RotationConfig:
    """Commanded rotation about one fixed world axis: R_c(t) = exp(S(axis) theta(t)) R_0.

    Hence omega = axis theta_dot and omega_dot = axis theta_ddot (rad/s, rad/s^2, world), exactly.
    """

    axis: Vec3 = (1.0, 0.0, 0.0)
    """Rotation axis direction (world); normalised on use, must be non-zero."""
    components: tuple[RotationComponent, ...] = ()
    """Additive components of theta(t) (rad)."""

    def __post_init__(self) -> None:
        _check_length("RotationConfig.axis", self.axis, 3)
        if not math.hypot(*self.axis) > 1e-9:
            raise ConfigError(f"RotationConfig.axis: expected a non-zero vector, got {self.axis!r}")


@dataclass(frozen=True)
class PoseConfig:
    """Commanded object pose at t = 0 (world): centre position (m) and rotation vector (rad)."""

    position: Vec3 = (-0.4, 0.0, 0.2)
    rotvec: Vec3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _check_length("PoseConfig.position", self.position, 3)
        _check_length("PoseConfig.rotvec", self.rotvec, 3)


@dataclass(frozen=True)
class InitialOffsetConfig:
    """Actual minus commanded object pose at t = 0 (world axes).

    The actual orientation is R = rotvec_to_matrix(rotvec offset) R_c(0). The random parts are
    zero-mean Gaussian per axis, drawn from the environment's seeded generator.
    """

    position: Vec3 = (0.0, 0.0, 0.0)
    """Fixed position offset (m)."""
    rotvec: Vec3 = (0.0, 0.0, 0.0)
    """Fixed rotation-vector offset (rad)."""
    random_position_std: float = 0.0
    """Standard deviation of the random position offset per axis (m)."""
    random_rotvec_std: float = 0.0
    """Standard deviation of the random rotation-vector offset per axis (rad)."""

    def __post_init__(self) -> None:
        _check_length("InitialOffsetConfig.position", self.position, 3)
        _check_length("InitialOffsetConfig.rotvec", self.rotvec, 3)
        non_negative("InitialOffsetConfig.random_position_std", self.random_position_std)
        non_negative("InitialOffsetConfig.random_rotvec_std", self.random_rotvec_std)


@dataclass(frozen=True)
class RampConfig:
    """A ramp from 0 to 1 starting at ``start`` (s) and lasting ``duration`` (s; 0 = step)."""

    start: float = 0.0
    duration: float = 0.0
    shape: RampShape = "min_jerk"

    def __post_init__(self) -> None:
        non_negative("RampConfig.start", self.start)
        non_negative("RampConfig.duration", self.duration)

    def value(self, t: float) -> tuple[float, float, float]:
        """Ramp value at time ``t`` (s) and its first and second time derivatives."""
        return _ramp(t - self.start, self.duration, self.shape)


@dataclass(frozen=True)
class InternalWrenchConfig:
    """Desired internal wrench: the wrench each EE exerts on the object, at its grasp point.

    Both parts are given in the object frame and rotated to world axes by the commanded rotation
    R_c(t) (forces and moments alike), then scaled by the ramp. For arm i with grasp vector r_i
    (object frame) the squeeze force is ``squeeze`` * (-r_i/|r_i|), moment zero. The squeeze has zero
    net force only for symmetric grasps (e.g. two arms at +-y, four at +-y and +-z); it never has
    a net moment about the centre.
    """

    squeeze: float = 0.0
    """Force of each EE on the object toward the centre (N): > 0 compression, < 0 tension."""
    per_arm: tuple[Vec6, ...] = ()
    """Extra wrench per arm [f (N); mu (N m)] in the object frame; empty or one row per arm."""
    ramp: RampConfig = field(default_factory=RampConfig)

    def __post_init__(self) -> None:
        for i, wrench in enumerate(self.per_arm):
            _check_length(f"InternalWrenchConfig.per_arm[{i}]", wrench, 6)


@dataclass(frozen=True)
class ContactConfig:
    """Commanded wall contact: force the object exerts on the wall, along +z world.

    f_c(t) = ``force`` * ramp(t). With ``couple_position`` the commanded object position along z
    gets + f_c(t)/S_env (thesis T5.11: position and force coupled by the wall model), and its
    velocity and acceleration the ramp's derivatives over S_env.
    """

    force: float = 5.0
    """Contact force magnitude once ramped up (N)."""
    ramp: RampConfig = field(default_factory=lambda: RampConfig(duration=0.005, shape="linear"))
    """Force ramp; contact is commanded from ``ramp.start`` on (thesis: linear, 5 ms)."""
    couple_position: bool = True

    def __post_init__(self) -> None:
        non_negative("ContactConfig.force", self.force)


@dataclass(frozen=True)
class DisturbanceConfig:
    """External wrench at the object centre (world): scale * sum_k sin(2 pi f_k (t - start) + phi_k)."""

    frequencies: tuple[float, ...]
    """Sine frequencies (Hz)."""
    scale: Vec6
    """Per-component scale [force (N); moment (N m)], world axes."""
    phases: tuple[float, ...] = ()
    """Sine phases (rad), one per frequency; empty = all zero."""
    start: float = 0.0
    """Start time (s); zero wrench before."""

    def __post_init__(self) -> None:
        _check_length("DisturbanceConfig.scale", self.scale, 6)
        non_negative("DisturbanceConfig.start", self.start)
        for i, f in enumerate(self.frequencies):
            positive(f"DisturbanceConfig.frequencies[{i}]", f)
        if self.phases and len(self.phases) != len(self.frequencies):
            raise ConfigError(
                f"DisturbanceConfig.phases: expected {len(self.frequencies)} phases (one per frequency) "
                f"or none, got {len(self.phases)}"
            )


@dataclass(frozen=True)
class ScenarioConfig:
    """A complete scenario, as loaded from ``configs/scenarios/<name>.yaml``."""

    name: str
    """Stable identifier, equal to the file stem."""
    description: str
    """One-line summary, including the chosen amplitudes."""
    duration: float
    """Episode length (s)."""
    controller: str
    """Name of the controller config (``configs/controllers/<controller>.yaml``) the baseline uses."""
    thesis_figure: str = ""
    """Thesis figure reproduced, e.g. "4.5"; "" if none."""
    initial_pose: PoseConfig = field(default_factory=PoseConfig)
    initial_offset: InitialOffsetConfig = field(default_factory=InitialOffsetConfig)
    translation: tuple[TranslationComponent, ...] = ()
    """Additive components of the commanded position p_c(t) - p_c(0) (m, world)."""
    rotation: RotationConfig = field(default_factory=RotationConfig)
    internal_wrench: InternalWrenchConfig = field(default_factory=InternalWrenchConfig)
    contact: ContactConfig | None = None
    """None: no wall contact commanded."""
    disturbance: DisturbanceConfig | None = None

    def __post_init__(self) -> None:
        if not self.name or "\n" in self.description:
            raise ConfigError(
                f"ScenarioConfig: expected a non-empty name and a one-line description, "
                f"got name {self.name!r}, description {self.description!r}"
            )
        if not self.controller:
            raise ConfigError("ScenarioConfig.controller: expected a controller config name, got ''")
        positive("ScenarioConfig.duration", self.duration)


@dataclass(slots=True)
class References:
    """Preallocated references at one instant, filled in place by :meth:`ScenarioReference.evaluate`.

    All quantities in world axes.
    """

    p: Array
    """Commanded object position (m), (3,)."""
    R: Array
    """Commanded object rotation, object to world, (3, 3)."""
    v: Array
    """Commanded object velocity (m/s), (3,)."""
    w: Array
    """Commanded object angular velocity (rad/s), (3,)."""
    a: Array
    """Commanded object acceleration (m/s^2), (3,)."""
    dw: Array
    """Commanded object angular acceleration (rad/s^2), (3,)."""
    h_int: Array
    """Desired internal wrench, EE on object, stacked [f_1; mu_1; f_2; mu_2; ...] (N, N m), (6n,)."""
    f_contact: Array
    """Commanded contact force of the object on the wall (N), (3,)."""
    disturbance: Array
    """External disturbance wrench at the object centre [f; mu] (N, N m), (6,)."""
    contact_active: bool
    """True once wall contact is commanded."""

    @classmethod
    def allocate(cls, n_arms: int) -> References:
        """Zero references (identity rotation) for ``n_arms`` arms."""
        z = np.zeros
        return cls(z(3), np.eye(3), z(3), z(3), z(3), z(3), z(6 * n_arms), z(3), z(6), False)


class ScenarioReference:
    """Analytic references of one scenario for a given grasp and wall stiffness.

    Args:
        config: the scenario.
        grasp_vectors: r_o, grasp points minus object centre in the object frame (m), (n_arms, 3).
        wall_stiffness: S_env (N/m), used to couple the commanded z position to the contact force.
    """

    def __init__(self, config: ScenarioConfig, grasp_vectors: Array, wall_stiffness: float) -> None:
        r_o = np.asarray(grasp_vectors, dtype=float)
        if r_o.ndim != 2 or r_o.shape[1] != 3 or r_o.shape[0] == 0:
            raise ConfigError(f"grasp_vectors: expected shape (n_arms, 3), got {r_o.shape}")
        norms = np.linalg.norm(r_o, axis=1)
        if not np.all(norms > 1e-9):
            raise ConfigError(f"grasp_vectors: expected non-zero vectors, got norms {norms.tolist()}")
        positive("wall_stiffness", wall_stiffness)
        self._key = (config, r_o.tobytes(), float(wall_stiffness))
        self.config = config
        self.n_arms = r_o.shape[0]
        self._s_env = float(wall_stiffness)
        self._p0 = np.array(config.initial_pose.position)
        self._translation = [(c, np.array(c.weight)) for c in config.translation]

        # R_c = exp(S(k) theta) R_0 = R_0 + sin(theta) S(k) R_0 + (1 - cos(theta)) S(k)^2 R_0.
        rot = config.rotation
        self._axis = np.array(rot.axis) / math.hypot(*rot.axis)
        self._rotation = [(c, float(c.weight)) for c in rot.components]
        self._r0 = rotvec_to_matrix(np.array(config.initial_pose.rotvec))
        k = skew(self._axis)
        self._k_r0 = k @ self._r0
        self._k2_r0 = k @ self._k_r0

        iw = config.internal_wrench
        if iw.per_arm and len(iw.per_arm) != self.n_arms:
            raise ConfigError(
                f"{config.name}.internal_wrench.per_arm: expected {self.n_arms} wrenches (one per arm), "
                f"got {len(iw.per_arm)}"
            )
        wrench = np.zeros((self.n_arms, 2, 3))  # object frame, [arm, force/moment, axis]
        wrench[:, 0] = -iw.squeeze * r_o / norms[:, None]
        if iw.per_arm:
            wrench += np.array(iw.per_arm).reshape(self.n_arms, 2, 3)
        self._wrench_o = wrench.reshape(2 * self.n_arms, 3)

        dist = config.disturbance
        if dist is not None:
            self._dist_omega = 2.0 * np.pi * np.array(dist.frequencies)
            self._dist_phase = np.array(dist.phases) if dist.phases else np.zeros(len(dist.frequencies))
            self._dist_scale = np.array(dist.scale)

    def initial_offset(self, rng: np.random.Generator) -> tuple[Array, Array]:
        """Actual minus commanded object pose at t = 0: position (m, (3,)) and rotvec (rad, (3,)).

        The fixed offset plus the seeded Gaussian part (always drawn, so the generator advances
        the same way whatever the standard deviations).
        """
        off = self.config.initial_offset
        dp = np.array(off.position) + rng.normal(0.0, off.random_position_std, 3)
        drv = np.array(off.rotvec) + rng.normal(0.0, off.random_rotvec_std, 3)
        return dp, drv

    def evaluate(self, t: float, out: References) -> None:
        """Fill ``out`` with the references at time ``t`` (s); allocation-light, for a 1 kHz loop."""
        out.p[:] = self._p0
        out.v[:] = 0.0
        out.a[:] = 0.0
        for comp, weight in self._translation:
            s, ds, dds = comp.shape(t)
            out.p += s * weight
            out.v += ds * weight
            out.a += dds * weight

        theta = theta_d = theta_dd = 0.0
        for comp, weight in self._rotation:
            s, ds, dds = comp.shape(t)
            theta += s * weight
            theta_d += ds * weight
            theta_dd += dds * weight
        np.multiply(self._k_r0, math.sin(theta), out=out.R)
        out.R += (1.0 - math.cos(theta)) * self._k2_r0
        out.R += self._r0
        np.multiply(self._axis, theta_d, out=out.w)
        np.multiply(self._axis, theta_dd, out=out.dw)

        scale = self.config.internal_wrench.ramp.value(t)[0]
        out.h_int[:] = (self._wrench_o @ out.R.T).ravel()
        out.h_int *= scale

        contact = self.config.contact
        out.f_contact[:] = 0.0
        out.contact_active = self.contact_active(t)
        if contact is not None:
            c, dc, ddc = contact.ramp.value(t)
            out.f_contact[2] = contact.force * c
            if contact.couple_position:
                gain = contact.force / self._s_env
                out.p[2] += gain * c
                out.v[2] += gain * dc
                out.a[2] += gain * ddc

        dist = self.config.disturbance
        if dist is None or t < dist.start:
            out.disturbance[:] = 0.0
        else:
            total = float(np.sin(self._dist_omega * (t - dist.start) + self._dist_phase).sum())
            np.multiply(self._dist_scale, total, out=out.disturbance)


    def contact_active(self, t: float) -> bool:
        """True once wall contact is commanded (at time ``t``, s)."""
        contact = self.config.contact
        return contact is not None and t >= contact.ramp.start

    def table(self, t0: float, dt: float, n_rows: int) -> Array:
        """The references at t_k (t_0 = ``t0``, t_k+1 = t_k + ``dt``, the way MuJoCo advances its time),
        one row per step k < ``n_rows``; columns :data:`TABLE_COLUMNS` (world axes, SI units).

        Computed once per (scenario, grasp, wall stiffness, t0, dt, n_rows) and shared by every
        instance in the process (read-only: do not write into it).
        """
        key = (self._key, float(t0), float(dt), int(n_rows))
        cached = _TABLES.get(key)
        if cached is not None:
            return cached
        refs = References.allocate(self.n_arms)
        out = np.empty((n_rows, 34 + 6 * self.n_arms))
        t = float(t0)
        for k in range(n_rows):
            self.evaluate(t, refs)
            out[k] = np.concatenate(
                [refs.p, refs.R.ravel(), refs.v, refs.w, refs.a, refs.dw, refs.h_int, refs.f_contact, refs.disturbance,
                 [t]]
            )
            t += dt
        out.setflags(write=False)
        if len(_TABLES) >= _MAX_TABLES:
            _TABLES.pop(next(iter(_TABLES)))
        _TABLES[key] = out
        return out


TABLE_COLUMNS = ("p (3)", "R (9, row-major)", "v (3)", "w (3)", "a (3)", "dw (3)", "h_int (6n)", "f_contact (3)",
                 "disturbance (6)", "t (1)")
"""Columns of :meth:`ScenarioReference.table`, in order (the fields of :class:`References`, then the time)."""
_TABLES: dict[tuple[object, ...], Array] = {}
_MAX_TABLES = 64


def _scenario_paths() -> dict[str, Path]:
    """Scenario name (file stem) -> YAML path, sorted by name."""
    return {p.stem: p for p in sorted(SCENARIO_DIR.glob("*.yaml"))}


def list_scenarios() -> dict[str, str]:
    """All stored scenarios: name -> one-line description, sorted by name."""
    return {name: load_scenario(path).description for name, path in _scenario_paths().items()}


def load_scenario(name_or_path: str | Path) -> ScenarioConfig:
    """Load a scenario by name (``configs/scenarios/<name>.yaml``) or from a ``.yaml`` path.

    Raises:
        UnknownNameError: no stored scenario has that name (the message lists the valid names).
        ConfigError: the file is malformed, or its ``name`` differs from its file stem.
    """
    if isinstance(name_or_path, Path) or name_or_path.endswith(".yaml"):
        path = Path(name_or_path)
    else:
        paths = _scenario_paths()
        if name_or_path not in paths:
            raise UnknownNameError(f"unknown scenario {name_or_path!r}; valid names: {sorted(paths)}")
        path = paths[name_or_path]
    try:
        config = load_yaml(ScenarioConfig, path)
    except ConfigError as exc:  # __post_init__ errors do not carry the file name: add it.
        if str(path) in str(exc):
            raise
        raise ConfigError(f"{path}: {exc}") from exc
    if config.name != path.stem:
        raise ConfigError(f"{path}: expected name {path.stem!r} (the file stem), got {config.name!r}")
    return config


__all__ = [
    "DEFAULT_SCENARIO",
    "SCENARIO_DIR",
    "TABLE_COLUMNS",
    "ContactConfig",
    "DisturbanceConfig",
    "InitialOffsetConfig",
    "InternalWrenchConfig",
    "PoseConfig",
    "ProfileComponent",
    "RampConfig",
    "References",
    "RotationComponent",
    "RotationConfig",
    "ScenarioConfig",
    "ScenarioReference",
    "TranslationComponent",
    "list_scenarios",
    "load_scenario",
]
