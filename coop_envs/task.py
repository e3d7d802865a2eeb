"""The task layer: reward terms, termination limits and sensor-noise settings (typed, frozen).

It turns what the physics measured and what the scenario commands into named reward terms and
termination decisions; it holds no simulator state. Frames and units as in coop_envs.physics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from coop_envs.config import non_negative, positive
from coop_envs.errors import ConfigError
from coop_envs.geometry import orientation_error

Array = NDArray[np.float64]


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the (negative) reward terms; each term is -weight * error, per physics step.

    internal_wrench: per N of ||f_I - f_Id|| + moment_scale * ||mu_I - mu_Id|| (stacked over arms);
    contact_force: per N of ||f_ext - f_ext,c||; pose: per m of ||p_o - p_c|| + rotation_scale * ||e_R||;
    effort: per unit of the mean squared normalised action.
    """

    internal_wrench: float = 1.0
    contact_force: float = 1.0
    pose: float = 10.0
    effort: float = 0.01
    moment_scale: float = 10.0  # [N / (N m)]: 1 N m of internal moment counts as 10 N
    rotation_scale: float = 0.1  # [m / rad]: 1 rad of orientation error counts as 0.1 m

    def __post_init__(self) -> None:
        for name in ("internal_wrench", "contact_force", "pose", "effort", "moment_scale", "rotation_scale"):
            non_negative(name, getattr(self, name))


@dataclass(frozen=True)
class TerminationLimits:
    """Episode ends (terminated) when the object is "damaged" or the pose error is too large."""

    max_internal_force: float = 50.0  # [N], max over arms of ||f_I,i||
    max_internal_moment: float = 5.0  # [N m], max over arms of ||mu_I,i||
    max_position_error: float = 0.1  # [m], ||p_o - p_c||
    max_rotation_error: float = 0.5  # [rad], ||e(R_o, R_c)|| (sin of the angle)

    def __post_init__(self) -> None:
        for name in ("max_internal_force", "max_internal_moment", "max_position_error", "max_rotation_error"):
            positive(name, getattr(self, name))


@dataclass(frozen=True)
class SensorNoise:
    """Measurement noise added by the env (MuJoCo's sensor noise attribute does not act).

    Wrench noise: white Gaussian each step plus a bias (fixed vector, plus a Gaussian bias drawn per
    episode from the env's seeded generator). Motion capture: white Gaussian on position/rotation.
    """

    force_std: float = 0.0  # [N]
    torque_std: float = 0.0  # [N m]
    force_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [N], sensor axes = world axes
    torque_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [N m]
    random_bias_std: float = 0.0  # [N] / [N m], per episode, per component
    mocap_position_std: float = 0.0  # [m]
    mocap_rotation_std: float = 0.0  # [rad]

    def __post_init__(self) -> None:
        for name in ("force_std", "torque_std", "random_bias_std", "mocap_position_std", "mocap_rotation_std"):
            non_negative(name, getattr(self, name))
        if len(self.force_bias) != 3 or len(self.torque_bias) != 3:
            raise ConfigError("force_bias/torque_bias: expected 3 numbers each")


def wrench_error(h: Array, h_d: Array, moment_scale: float) -> float:
    """||f - f_d|| + moment_scale * ||mu - mu_d|| over stacked wrenches (6n,) [N]."""
    d = (h - h_d).reshape(-1, 2, 3)
    return float(np.sqrt(np.sum(d[:, 0] ** 2)) + moment_scale * np.sqrt(np.sum(d[:, 1] ** 2)))


def pose_errors(p: Array, r: Array, p_c: Array, r_c: Array) -> tuple[float, float]:
    """Position error ||p_c - p|| (m) and orientation error ||e(R, R_c)|| (rad, sin of the angle)."""
    return float(np.linalg.norm(p_c - p)), float(np.linalg.norm(orientation_error(r, r_c)))


def reward_terms(
    weights: RewardWeights,
    h_int: Array,
    h_int_d: Array,
    f_contact: Array,
    f_contact_c: Array,
    pos_err: float,
    rot_err: float,
    action: Array,
) -> dict[str, float]:
    """The weighted reward terms (each <= 0); the reward is their sum, in this order."""
    return {
        "internal_wrench": -weights.internal_wrench * wrench_error(h_int, h_int_d, weights.moment_scale),
        "contact_force": -weights.contact_force * float(np.linalg.norm(f_contact - f_contact_c)),
        "pose": -weights.pose * (pos_err + weights.rotation_scale * rot_err),
        "effort": -weights.effort * float(np.mean(action * action)),
    }


def damage(limits: TerminationLimits, h_int: Array) -> bool:
    """True when any arm's internal force or moment exceeds its limit."""
    w = h_int.reshape(-1, 2, 3)
    norms = np.linalg.norm(w, axis=2)
    return bool(np.any(norms[:, 0] > limits.max_internal_force) or np.any(norms[:, 1] > limits.max_internal_moment))
