"""The model-mismatch suite: the simulated plant differs from what the cascade controller assumes.

A mismatch config (``configs/mismatch/NAME.yaml``, strict YAML -> :class:`MismatchConfig`) changes
only the **plant** (the MuJoCo scene, its motors and the env's sensor model); the controller keeps
its own nominal models (``CascadeConfig.arm``: nominal link masses, no joint friction, ideal motors;
``CascadeConfig.environment``: S_env = 1e4 N/m) and the planner of the commanded trajectory keeps
the nominal grasp points and the controller's wall model. Either the config fixes one plant
(:class:`PlantMismatch`) or it draws one per episode from :class:`PlantRanges` with the env's
seeded generator.

Fields of a plant, all optional (``None`` / 1.0 / 0 = as the nominal scene):

- ``object_mass`` [kg] of the grasped sphere (nominal 0.1);
- ``link_mass_factor`` [-]: every link mass and inertia of the plant's arms times this;
- ``joint_damping`` [N m s/rad] (viscous) and ``joint_frictionloss`` [N m] (Coulomb), per joint;
- ``wall_stiffness`` [N/m] (nominal and assumed by the controller: 1e4);
- ``sensor_noise``: the wrist force/torque sensors' white noise, bias and delay
  (:class:`coop_envs.task.SensorNoise`, applied by the env to what it observes);
- ``actuator_gain`` [-]: the plant motor's torque per commanded torque (MuJoCo ``actuator_gear``;
  1.1 = 10% more torque than commanded), the same on every arm: one factor per joint (nj: 6 for
  the Philips arm and the UR5, 7 for the Panda) or a single factor for every joint;
- ``sensor_delay_steps``: extra physics steps (1 ms each) by which every measured observation part
  (encoders, F/T sensors, motion capture, load cell) arrives late; references and time stay current;
- ``grasp_offset`` [m]: per arm, a vector in the object frame added to the nominal grasp point,
  then projected back onto the sphere (a 2 mm tangential vector moves the grasp 2 mm along the
  surface). The plant's arms are welded there; the commanded internal wrench and the learner's
  observation use the nominal grasp points (the controller measures its grasp by FK at reset).

**Held out.** ``randomized`` (the training distribution) and ``randomized_heldout`` (evaluation
only) draw from disjoint ranges, and the held-out one adds types training never sees (F/T bias,
actuator gain error, sensor delay, grasp offset); :func:`overlap` checks two range sets are disjoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from coop_envs.config import CONFIG_ROOT, load_yaml, non_negative, positive, replace_nested
from coop_envs.errors import ConfigError, UnknownNameError
from coop_envs.params import SceneParams
from coop_envs.robots import joint_count
from coop_envs.task import MAX_DELAY_STEPS, SensorNoise

MISMATCH_DIR = CONFIG_ROOT / "mismatch"

Range = tuple[float, float]
Vec3 = tuple[float, float, float]


def _check_range(name: str, r: Range) -> None:
    non_negative(f"{name}[0]", r[0])
    if r[1] < r[0]:
        raise ConfigError(f"{name}: expected [low, high] with low <= high, got {list(r)}")


@dataclass(frozen=True)
class PlantMismatch:
    """One concrete plant, as deviations from the nominal scene (see the module docstring)."""

    object_mass: float | None = None  # [kg]
    link_mass_factor: float = 1.0  # [-]
    joint_damping: float = 0.0  # [N m s/rad]
    joint_frictionloss: float = 0.0  # [N m]
    wall_stiffness: float | None = None  # [N/m]
    sensor_noise: SensorNoise = field(default_factory=SensorNoise)
    actuator_gain: tuple[float, ...] = ()  # [-], per joint 1-nj or one for all (every arm); () = ideal motors
    sensor_delay_steps: int = 0  # [physics steps]
    grasp_offset: tuple[Vec3, ...] = ()  # [m], per arm, object frame; () = nominal grasps

    def __post_init__(self) -> None:
        if self.object_mass is not None:
            positive("object_mass", self.object_mass)
        positive("link_mass_factor", self.link_mass_factor)
        non_negative("joint_damping", self.joint_damping)
        non_negative("joint_frictionloss", self.joint_frictionloss)
        if self.wall_stiffness is not None:
            positive("wall_stiffness", self.wall_stiffness)
        for g in self.actuator_gain:
            positive("actuator_gain", g)
        if not isinstance(self.sensor_delay_steps, int) or not 0 <= self.sensor_delay_steps <= MAX_DELAY_STEPS:
            raise ConfigError(f"sensor_delay_steps: expected an integer from 0 to {MAX_DELAY_STEPS}, "
                              f"got {self.sensor_delay_steps!r}")
        for i, v in enumerate(self.grasp_offset):
            if len(v) != 3:
                raise ConfigError(f"grasp_offset[{i}]: expected 3 numbers [m], got {len(v)}")

    def scene(self, nominal: SceneParams) -> SceneParams:
        """The plant's scene: ``nominal`` with this mismatch applied (the controller never sees it)."""
        arm = replace_nested(
            nominal.arm.scaled(self.link_mass_factor),
            {"joint_damping": self.joint_damping, "joint_frictionloss": self.joint_frictionloss},
            "plant.arm",
        )
        overrides: dict[str, object] = {"arm": arm}
        if self.object_mass is not None:
            overrides["object"] = {"mass": self.object_mass}
        if self.wall_stiffness is not None:
            overrides["wall"] = {"stiffness": self.wall_stiffness}
        if self.grasp_offset:
            if len(self.grasp_offset) != nominal.n_arms:
                raise ConfigError(
                    f"grasp_offset: expected {nominal.n_arms} offsets (one per arm), got {len(self.grasp_offset)}"
                )
            points = nominal.grasp_points_object() + np.asarray(self.grasp_offset, dtype=float)
            overrides["grasp_directions"] = tuple(tuple(float(x) for x in p / np.linalg.norm(p)) for p in points)
        return replace_nested(nominal, overrides, "plant")

    def plant_sensor_noise(self) -> SensorNoise:
        """The env's sensor model: ``sensor_noise`` with ``sensor_delay_steps`` added to its delay."""
        if not self.sensor_delay_steps:
            return self.sensor_noise
        return replace(self.sensor_noise, delay_steps=self.sensor_noise.delay_steps + self.sensor_delay_steps)

    def motor_gear(self, nominal: SceneParams) -> np.ndarray | None:
        """The plant's MuJoCo ``actuator_gear[:, 0]`` (nj n_arms,) for the arms of ``nominal``, or None
        for ideal motors; raises ConfigError unless ``actuator_gain`` has 1 or nj factors."""
        if not self.actuator_gain:
            return None
        nj = joint_count(nominal.arm_model)
        if len(self.actuator_gain) not in (1, nj):
            raise ConfigError(
                f"actuator_gain: expected 1 factor (every joint) or {nj} (joints 1-{nj} of arm_model "
                f"{nominal.arm_model!r}), got {len(self.actuator_gain)}"
            )
        per_arm = np.broadcast_to(np.asarray(self.actuator_gain, dtype=float), nj)
        return np.tile(per_arm, nominal.n_arms)


@dataclass(frozen=True)
class SensorRanges:
    """F/T sensor draws: white-noise levels [N], [N m] uniformly in [low, high]; bias per component
    uniformly in [-force_bias, force_bias] (N), [-torque_bias, torque_bias] (N m) (world axes, the
    same on every arm's sensor)."""

    force_std: Range = (0.0, 0.1)  # [N]
    torque_std: Range = (0.0, 0.005)  # [N m]
    force_bias: float = 0.0  # [N], max |bias| per component
    torque_bias: float = 0.0  # [N m], max |bias| per component

    def __post_init__(self) -> None:
        _check_range("sensor.force_std", self.force_std)
        _check_range("sensor.torque_std", self.torque_std)
        non_negative("sensor.force_bias", self.force_bias)
        non_negative("sensor.torque_bias", self.torque_bias)


GROUPS = ("object_mass", "link_mass_factor", "friction", "sensor", "wall_stiffness", "actuator_gain_error",
          "sensor_delay_steps", "grasp_offset")


@dataclass(frozen=True)
class PlantRanges:
    """Per-episode draws of a plant from independent mismatch groups (``None`` = never drawn).

    Each group present is active with probability ``active_probability``, else nominal, so that
    the learner also meets nominal and single-mismatch plants. An active group draws uniformly in
    [low, high]: ``object_mass`` [kg]; ``link_mass_factor`` [-]; the friction group
    ``joint_damping`` [N m s/rad] and ``joint_frictionloss`` [N m] (both present or both None);
    ``sensor`` (:class:`SensorRanges`); ``wall_stiffness`` [N/m] log-uniformly;
    ``actuator_gain_error`` [-]: per joint (nj of ``nominal``'s arm model) a magnitude in the range
    with a random sign (gain 1 +- e); ``sensor_delay_steps``: an integer in [low, high];
    ``grasp_offset`` [m]: per arm a magnitude in the range along a random direction tangent to the
    sphere at the nominal grasp.
    The number of variates drawn per episode is fixed (reproducible from the seed).
    """

    object_mass: Range | None = None  # [kg]
    link_mass_factor: Range | None = None  # [-]
    joint_damping: Range | None = None  # [N m s/rad]
    joint_frictionloss: Range | None = None  # [N m]
    sensor: SensorRanges | None = None
    wall_stiffness: Range | None = None  # [N/m], log-uniform
    actuator_gain_error: Range | None = None  # [-], magnitude, random sign per joint
    sensor_delay_steps: tuple[int, int] | None = None  # [physics steps]
    grasp_offset: Range | None = None  # [m], magnitude per arm
    active_probability: float = 0.5  # [-], per group and episode

    def __post_init__(self) -> None:
        for name in ("object_mass", "link_mass_factor", "joint_damping", "joint_frictionloss", "wall_stiffness",
                     "actuator_gain_error", "grasp_offset"):
            r = getattr(self, name)
            if r is not None:
                _check_range(name, r)
        for name in ("object_mass", "link_mass_factor", "wall_stiffness"):
            r = getattr(self, name)
            if r is not None:
                positive(f"{name}[0]", r[0])
        if (self.joint_damping is None) != (self.joint_frictionloss is None):
            raise ConfigError("joint_damping, joint_frictionloss: expected both ranges or neither (one group)")
        if self.actuator_gain_error is not None and self.actuator_gain_error[1] >= 1.0:
            raise ConfigError(f"actuator_gain_error: expected magnitudes < 1, got {list(self.actuator_gain_error)}")
        if self.sensor_delay_steps is not None:
            lo, hi = self.sensor_delay_steps
            if not 0 <= lo <= hi <= MAX_DELAY_STEPS:
                raise ConfigError(f"sensor_delay_steps: expected [low, high] with 0 <= low <= high <= "
                                  f"{MAX_DELAY_STEPS}, got {[lo, hi]}")
        if not 0.0 <= self.active_probability <= 1.0:
            raise ConfigError(f"active_probability: expected a number in [0, 1], got {self.active_probability}")

    def groups(self) -> tuple[str, ...]:
        """The mismatch groups this distribution draws (names of :data:`GROUPS`)."""
        present = {
            "object_mass": self.object_mass,
            "link_mass_factor": self.link_mass_factor,
            "friction": self.joint_damping,
            "sensor": self.sensor,
            "wall_stiffness": self.wall_stiffness,
            "actuator_gain_error": self.actuator_gain_error,
            "sensor_delay_steps": self.sensor_delay_steps,
            "grasp_offset": self.grasp_offset,
        }
        return tuple(g for g in GROUPS if present[g] is not None)

    def draw(self, rng: np.random.Generator, nominal: SceneParams, only: str | None = None) -> PlantMismatch:
        """One plant from ``rng`` for a scene like ``nominal`` (its grasp points, arm count, joints per arm);
        ``only``: that group alone is active (a single mismatch; the same variates are drawn)."""
        n, nj = nominal.n_arms, joint_count(nominal.arm_model)
        if only is not None and only not in self.groups():
            raise ConfigError(f"only: expected one of {list(self.groups())}, got {only!r}")
        active = rng.uniform(size=len(GROUPS)) < self.active_probability
        if only is not None:
            active = np.array([g == only for g in GROUPS])
        u = rng.uniform(size=9)
        bias = rng.uniform(-1.0, 1.0, size=6)
        gain_u = rng.uniform(size=nj)
        gain_sign = np.where(rng.uniform(size=nj) < 0.5, -1.0, 1.0)
        grasp_u = rng.uniform(size=n)
        grasp_dir = rng.normal(size=(n, 3))
        on = dict(zip(GROUPS, active, strict=True))

        def lerp(r: Range, x: float) -> float:
            return float(r[0] + x * (r[1] - r[0]))

        kw: dict[str, object] = {}
        if self.object_mass is not None and on["object_mass"]:
            kw["object_mass"] = lerp(self.object_mass, u[0])
        if self.link_mass_factor is not None and on["link_mass_factor"]:
            kw["link_mass_factor"] = lerp(self.link_mass_factor, u[1])
        if self.joint_damping is not None and self.joint_frictionloss is not None and on["friction"]:
            kw["joint_damping"] = lerp(self.joint_damping, u[2])
            kw["joint_frictionloss"] = lerp(self.joint_frictionloss, u[3])
        if self.wall_stiffness is not None and on["wall_stiffness"]:
            lo, hi = self.wall_stiffness
            kw["wall_stiffness"] = float(math.exp(lerp((math.log(lo), math.log(hi)), u[4])))
        if self.sensor is not None and on["sensor"]:
            s = self.sensor
            kw["sensor_noise"] = SensorNoise(
                force_std=lerp(s.force_std, u[5]),
                torque_std=lerp(s.torque_std, u[6]),
                force_bias=tuple(float(b) for b in s.force_bias * bias[:3]),
                torque_bias=tuple(float(b) for b in s.torque_bias * bias[3:]),
            )
        if self.actuator_gain_error is not None and on["actuator_gain_error"]:
            e = [lerp(self.actuator_gain_error, x) for x in gain_u]
            kw["actuator_gain"] = tuple(float(1.0 + sg * ei) for sg, ei in zip(gain_sign, e, strict=True))
        if self.sensor_delay_steps is not None and on["sensor_delay_steps"]:
            lo_d, hi_d = self.sensor_delay_steps
            kw["sensor_delay_steps"] = int(min(lo_d + math.floor(u[7] * (hi_d - lo_d + 1)), hi_d))
        if self.grasp_offset is not None and on["grasp_offset"]:
            r = nominal.grasp_points_object()
            radial = r / np.linalg.norm(r, axis=1, keepdims=True)
            tangent = grasp_dir - np.sum(grasp_dir * radial, axis=1, keepdims=True) * radial
            tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
            mags = [lerp(self.grasp_offset, x) for x in grasp_u]
            kw["grasp_offset"] = tuple(tuple(float(c) for c in m * t) for m, t in zip(mags, tangent, strict=True))
        return PlantMismatch(**kw)  # type: ignore[arg-type]


def _interval(r: Range | tuple[int, int] | None) -> tuple[float, float] | None:
    return None if r is None else (float(r[0]), float(r[1]))


def overlap(a: PlantRanges, b: PlantRanges) -> dict[str, tuple[tuple[float, float], tuple[float, float]]]:
    """The scalar ranges in which ``a`` and ``b`` share values (closed intervals), by field name.

    Sensor noise levels and biases count as one field each; a group absent from either side (or a
    zero bias) never overlaps.
    The nominal value of a group (drawn when inactive) is not a shared range.
    """
    fields: dict[str, tuple[tuple[float, float] | None, tuple[float, float] | None]] = {}
    for name in ("object_mass", "link_mass_factor", "joint_damping", "joint_frictionloss", "wall_stiffness",
                 "actuator_gain_error", "sensor_delay_steps", "grasp_offset"):
        fields[name] = (_interval(getattr(a, name)), _interval(getattr(b, name)))
    sa, sb = a.sensor, b.sensor
    for name in ("force_std", "torque_std"):
        fields[f"sensor.{name}"] = (
            None if sa is None else _interval(getattr(sa, name)),
            None if sb is None else _interval(getattr(sb, name)),
        )
    for name in ("force_bias", "torque_bias"):
        va = None if sa is None or getattr(sa, name) == 0 else (-getattr(sa, name), getattr(sa, name))
        vb = None if sb is None or getattr(sb, name) == 0 else (-getattr(sb, name), getattr(sb, name))
        fields[f"sensor.{name}"] = (va, vb)
    out = {}
    for name, (ra, rb) in fields.items():
        if ra is not None and rb is not None and max(ra[0], rb[0]) <= min(ra[1], rb[1]):
            out[name] = (ra, rb)
    return out


@dataclass(frozen=True)
class MismatchConfig:
    """A named mismatch: a fixed ``plant``, or per-episode draws from ``randomize`` (not both)."""

    name: str
    description: str = ""
    plant: PlantMismatch = field(default_factory=PlantMismatch)
    randomize: PlantRanges | None = None

    def __post_init__(self) -> None:
        if self.randomize is not None and self.plant != PlantMismatch():
            raise ConfigError(f"{self.name}: expected either 'plant' or 'randomize', got both")

    @property
    def randomized(self) -> bool:
        """True when the plant is drawn per episode."""
        return self.randomize is not None

    def draw(self, rng: np.random.Generator, nominal: SceneParams) -> PlantMismatch:
        """The plant of the next episode (the fixed plant; or a draw from ``rng`` for ``nominal``)."""
        return self.plant if self.randomize is None else self.randomize.draw(rng, nominal)


def list_mismatches() -> dict[str, str]:
    """Names of configs/mismatch/*.yaml with their descriptions."""
    return {p.stem: load_mismatch(p).description for p in sorted(MISMATCH_DIR.glob("*.yaml"))}


def load_mismatch(name_or_path: str | Path) -> MismatchConfig:
    """A mismatch config by name (configs/mismatch/NAME.yaml) or by path to a YAML file."""
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = MISMATCH_DIR / f"{name_or_path}.yaml"
        if not path.exists():
            valid = sorted(p.stem for p in MISMATCH_DIR.glob("*.yaml"))
            raise UnknownNameError(f"unknown mismatch config {name_or_path!r}; valid names: {valid}")
    return load_yaml(MismatchConfig, path)
