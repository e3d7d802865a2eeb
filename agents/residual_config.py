"""The configuration of CoopImpedanceResidual-v2 (and -v1, -v0) (:class:`ResidualEnvConfig`, strict YAML) and what
follows from it alone: the episode's scenario (:func:`residual_scenario`) and the base controller
(:func:`base_controller_config`, the adaptive baselines of :data:`ADAPTIVE_BASES`).

The env itself is :class:`coop_envs.agents.residual_env.CoopImpedanceResidualEnv` (see that module's
docstring for the action spaces, observation and reward these settings choose); every name here is
re-exported from :mod:`coop_envs.agents.residual_env`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from coop_envs.agents.mismatch import MismatchConfig, PlantMismatch
from coop_envs.baselines.config import VARIANTS, CascadeConfig, Variant, controller_variant, load_controller_config
from numpy.typing import NDArray

from coop_envs.config import from_dict, load_yaml, non_negative, positive
from coop_envs.env import DEFAULT_SCENARIO
from coop_envs.errors import ConfigError
from coop_envs.params import ARM_MODELS, SceneParams
from coop_envs.robots import joint_count, torque_limits
from coop_envs.scenarios import ScenarioConfig, load_scenario
from coop_envs.task import RewardWeights, TerminationLimits

Array = NDArray[np.float64]

PHILIPS_TORQUE_SCALE = (0.5, 0.5, 0.5, 0.05, 0.02, 0.02)  # [N m] per unit action, joints 1-6
URDF_TORQUE_SCALE_FRACTION = 0.1  # [-] of each joint's torque limit, per unit action (panda, ur5)
SETPOINT_CHANNELS = ("pose", "internal", "gains", "wall", "friction")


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

    def draw(self, mismatch: MismatchConfig, rng: np.random.Generator, nominal: SceneParams, episodes: int
             ) -> PlantMismatch:
        """The plant of a worker's episode after ``episodes`` episodes: nominal, a single mismatch group of
        ``mismatch``'s ranges or their full mix (``mismatch.draw`` when it has no ranges)."""
        ranges = mismatch.randomize
        if ranges is None:
            return mismatch.draw(rng, nominal)
        u, pick = rng.uniform(), int(rng.integers(len(ranges.groups()))) if ranges.groups() else 0
        if u < self.nominal_fraction:
            ranges.draw(rng, nominal)  # keep the variate count fixed
            return PlantMismatch()
        if episodes < self.single_episodes:
            return ranges.draw(rng, nominal, only=ranges.groups()[pick])
        return ranges.draw(rng, nominal)


@dataclass(frozen=True)
class ResidualEnvConfig:
    """Configuration of CoopImpedanceResidual-v2 and -v1 (see :mod:`coop_envs.agents.residual_env`); units SI.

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
    variant: Variant = "robust"  # controller_variant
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
        if self.variant not in VARIANTS:
            raise ConfigError(f"variant: expected one of {list(VARIANTS)}, got {self.variant!r}")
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


def with_overrides(
    config: ResidualEnvConfig,
    arm_model: str | None = None,
    variant: Variant | None = None,
    default_reward_baseline: Literal["counterfactual", "none"] | None = None,
) -> ResidualEnvConfig:
    """``config`` with the residual env's constructor overrides: ``arm_model`` and ``variant`` replace its
    fields (None: kept); ``default_reward_baseline`` is the id's default for a config that leaves
    ``reward_baseline`` unset (None) and has a base (``CoopImpedanceResidual-v2`` registers ``"none"``)."""
    if default_reward_baseline not in (None, "counterfactual", "none"):
        raise ConfigError("default_reward_baseline: expected 'counterfactual', 'none' or None, "
                          f"got {default_reward_baseline!r}")
    changes: dict[str, Any] = {}
    if arm_model is not None:
        changes["arm_model"] = arm_model
    if variant is not None:
        changes["variant"] = variant
    if default_reward_baseline is not None and config.reward_baseline is None and config.base != "none":
        changes["reward_baseline"] = default_reward_baseline
    return dataclasses.replace(config, **changes) if changes else config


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
