"""The model-mismatch suite: the simulated plant differs from what the cascade controller assumes.

A mismatch config (``configs/mismatch/NAME.yaml``, strict YAML -> :class:`MismatchConfig`) changes
only the **plant** (the MuJoCo scene and the env's sensor model); the controller keeps its own
nominal models (``CascadeConfig.arm``: nominal link masses, no joint friction;
``CascadeConfig.environment``: S_env = 1e4 N/m). Either the config fixes one plant
(:class:`PlantMismatch`) or it draws one per episode from :class:`PlantRanges` with the env's
seeded generator (the ``randomized`` training distribution).

Fields of a plant, all optional (``None`` / 1.0 = as the nominal scene):

- ``object_mass`` [kg] of the grasped sphere (nominal 0.1);
- ``link_mass_factor`` [-]: every link mass and inertia of the plant's arms times this;
- ``joint_damping`` [N m s/rad] (viscous) and ``joint_frictionloss`` [N m] (Coulomb), per joint;
- ``wall_stiffness`` [N/m] (nominal and assumed by the controller: 1e4);
- ``sensor_noise``: the wrist force/torque sensors' white noise and bias
  (:class:`coop_envs.task.SensorNoise`, applied by the env to the observed wrenches).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from coop_envs.config import CONFIG_ROOT, load_yaml, non_negative, positive, replace_nested
from coop_envs.errors import ConfigError, UnknownNameError
from coop_envs.params import SceneParams
from coop_envs.task import SensorNoise

MISMATCH_DIR = CONFIG_ROOT / "mismatch"

Range = tuple[float, float]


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

    def __post_init__(self) -> None:
        if self.object_mass is not None:
            positive("object_mass", self.object_mass)
        positive("link_mass_factor", self.link_mass_factor)
        non_negative("joint_damping", self.joint_damping)
        non_negative("joint_frictionloss", self.joint_frictionloss)
        if self.wall_stiffness is not None:
            positive("wall_stiffness", self.wall_stiffness)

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
        return replace_nested(nominal, overrides, "plant")


@dataclass(frozen=True)
class PlantRanges:
    """Per-episode draws of a plant from five independent mismatch groups.

    Each group (object mass; link masses; joint friction; F/T sensor; wall) is active with
    probability ``active_probability``, else nominal (object 0.1 kg, factor 1, no friction, ideal
    sensor, 1e4 N/m), so that the learner also meets nominal and single-mismatch plants. An active
    group draws its parameters independently and uniformly in [low, high]; ``wall_stiffness``
    log-uniformly [N/m]; the sensor bias per component uniformly in [-force_bias, force_bias] [N]
    and [-torque_bias, torque_bias] [N m] (sensor axes = world axes, the same for every arm's
    sensor), its white-noise levels [N], [N m] uniformly.
    """

    object_mass: Range = (0.1, 0.5)  # [kg]
    link_mass_factor: Range = (1.0, 1.2)  # [-]
    joint_damping: Range = (0.0, 0.05)  # [N m s/rad]
    joint_frictionloss: Range = (0.0, 0.005)  # [N m]
    wall_stiffness: Range = (5.0e3, 2.0e4)  # [N/m], log-uniform
    force_std: Range = (0.0, 0.1)  # [N]
    torque_std: Range = (0.0, 0.005)  # [N m]
    force_bias: float = 0.05  # [N], max |bias| per component
    torque_bias: float = 0.002  # [N m], max |bias| per component
    active_probability: float = 0.5  # [-], per group and episode

    def __post_init__(self) -> None:
        for name in ("object_mass", "link_mass_factor", "joint_damping", "joint_frictionloss", "wall_stiffness",
                     "force_std", "torque_std"):
            _check_range(name, getattr(self, name))
        positive("object_mass[0]", self.object_mass[0])
        positive("link_mass_factor[0]", self.link_mass_factor[0])
        positive("wall_stiffness[0]", self.wall_stiffness[0])
        non_negative("force_bias", self.force_bias)
        non_negative("torque_bias", self.torque_bias)
        if not 0.0 <= self.active_probability <= 1.0:
            raise ConfigError(f"active_probability: expected a number in [0, 1], got {self.active_probability}")

    def draw(self, rng: np.random.Generator) -> PlantMismatch:
        """One plant from ``rng``; always draws the same number of variates, in field order."""
        active = rng.uniform(size=5) < self.active_probability
        u = rng.uniform(size=7)
        bias = rng.uniform(-1.0, 1.0, size=6)

        def lerp(r: Range, x: float) -> float:
            return float(r[0] + x * (r[1] - r[0]))

        lo, hi = self.wall_stiffness
        sensor = SensorNoise(
            force_std=lerp(self.force_std, u[5]),
            torque_std=lerp(self.torque_std, u[6]),
            force_bias=tuple(float(b) for b in self.force_bias * bias[:3]),
            torque_bias=tuple(float(b) for b in self.torque_bias * bias[3:]),
        )
        return PlantMismatch(
            object_mass=lerp(self.object_mass, u[0]) if active[0] else None,
            link_mass_factor=lerp(self.link_mass_factor, u[1]) if active[1] else 1.0,
            joint_damping=lerp(self.joint_damping, u[2]) if active[2] else 0.0,
            joint_frictionloss=lerp(self.joint_frictionloss, u[3]) if active[2] else 0.0,
            wall_stiffness=float(math.exp(lerp((math.log(lo), math.log(hi)), u[4]))) if active[4] else None,
            sensor_noise=sensor if active[3] else SensorNoise(),
        )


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

    def draw(self, rng: np.random.Generator) -> PlantMismatch:
        """The plant of the next episode (the fixed plant; or a draw from ``rng``)."""
        return self.plant if self.randomize is None else self.randomize.draw(rng)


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
