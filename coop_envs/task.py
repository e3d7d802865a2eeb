"""The task layer: reward terms, termination limits and sensor-noise settings (typed, frozen).

It turns what the physics measured and what the scenario commands into named reward terms and
termination decisions; it holds no simulator state. Frames and units as in coop_envs.physics.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from coop_envs import core
from coop_envs.config import check_finite, non_negative, positive
from coop_envs.errors import ConfigError

if TYPE_CHECKING:
    from coop_envs.env import CoopImpedanceEnv

Array = NDArray[np.float64]


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the (negative) reward terms; each term is -weight * error, per physics step.

    internal_wrench: per N of ||f_I - f_Id|| + moment_scale * ||mu_I - mu_Id|| (stacked over arms);
    contact_force: per N of ||f_ext - f_ext,c||; pose: per m of ||p_o - p_c|| + rotation_scale * ||e_R||;
    effort: per unit of the mean squared normalised action. With ``squared`` the three tracking errors
    enter squared (-weight * error^2, per N^2 or m^2): their mean over an episode is then the square of
    the RMS error the evaluation reports, so a policy cannot buy a lower mean error with rare large
    ones that the RMS counts (docs/residual_rl.md, "Squared reward: reward what is measured").
    """

    internal_wrench: float = 1.0
    contact_force: float = 1.0
    pose: float = 10.0
    effort: float = 0.01
    moment_scale: float = 10.0  # [N / (N m)]: 1 N m of internal moment counts as 10 N
    rotation_scale: float = 0.1  # [m / rad]: 1 rad of orientation error counts as 0.1 m
    squared: bool = False  # tracking terms -w e^2 instead of -w e

    def __post_init__(self) -> None:
        for name in ("internal_wrench", "contact_force", "pose", "effort", "moment_scale", "rotation_scale"):
            non_negative(name, getattr(self, name))


@dataclass(frozen=True)
class TerminationLimits:
    """Episode ends (terminated) when the object is "damaged" or the pose error is too large."""

    max_internal_force: float = 50.0  # [N], max over arms of ||f_I,i||
    # [N m], max over arms of ||mu_I,i||. 2 N m keeps the welds within their 1 mrad bound (0.88 mrad
    # there; 1.2 mrad at 5 N m), tests/test_fidelity.py::test_weld_rotational_margin.
    max_internal_moment: float = 2.0
    max_position_error: float = 0.1  # [m], ||p_o - p_c||
    max_rotation_error: float = 0.5  # [rad], ||e(R_o, R_c)|| (sin of the angle)

    def __post_init__(self) -> None:
        for name in ("max_internal_force", "max_internal_moment", "max_position_error", "max_rotation_error"):
            positive(name, getattr(self, name))


# The longest sensor delay [physics steps] (10 s at 1 kHz): the env keeps that many observations.
MAX_DELAY_STEPS = 10_000


@dataclass(frozen=True)
class SensorNoise:
    """Measurement noise added by the env (MuJoCo's sensor noise attribute does not act).

    Wrench noise: white Gaussian each step plus a bias (fixed vector, plus a Gaussian bias drawn per
    episode from the env's seeded generator). Motion capture: white Gaussian on position/rotation.
    Delay: every measured observation part (encoders, F/T sensors, motion capture, load cell)
    arrives ``delay_steps`` physics steps late (references and time are current); at reset the
    history is filled with the reset observation.
    """

    force_std: float = 0.0  # [N]
    torque_std: float = 0.0  # [N m]
    force_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [N], sensor axes = world axes
    torque_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [N m]
    random_bias_std: float = 0.0  # [N] / [N m], per episode, per component
    mocap_position_std: float = 0.0  # [m]
    mocap_rotation_std: float = 0.0  # [rad]
    delay_steps: int = 0  # [physics steps], extra delay of the measured parts

    def __post_init__(self) -> None:
        for name in ("force_std", "torque_std", "random_bias_std", "mocap_position_std", "mocap_rotation_std"):
            non_negative(name, getattr(self, name))
        check_finite(self)
        if (isinstance(self.delay_steps, bool) or not isinstance(self.delay_steps, int)
                or not 0 <= self.delay_steps <= MAX_DELAY_STEPS):
            raise ConfigError(f"delay_steps: expected an integer from 0 to {MAX_DELAY_STEPS}, got {self.delay_steps!r}")
        if len(self.force_bias) != 3 or len(self.torque_bias) != 3:
            raise ConfigError("force_bias/torque_bias: expected 3 numbers each")


def wrench_error(h: Array, h_d: Array, moment_scale: float) -> float:
    """||f - f_d|| + moment_scale * ||mu - mu_d|| over stacked wrenches (6n,) [N]."""
    return float(core.wrench_error(np.asarray(h, dtype=float), np.asarray(h_d, dtype=float), float(moment_scale)))


def pose_errors(p: Array, r: Array, p_c: Array, r_c: Array) -> tuple[float, float]:
    """Position error ||p_c - p|| (m) and orientation error ||e(R, R_c)|| (rad, sin of the angle)."""
    d = np.asarray(p_c, dtype=float) - np.asarray(p, dtype=float)
    rot = core.orientation_error_norm(np.ascontiguousarray(r, dtype=float).ravel(),
                                      np.ascontiguousarray(r_c, dtype=float).ravel())
    return float(core.norm3(d[0], d[1], d[2])), float(rot)


REWARD_TERMS = ("internal_wrench", "contact_force", "pose", "effort")
"""Names of the reward terms, in the order of :func:`reward_terms`."""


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
    """The weighted reward terms (each <= 0); the reward is their sum, in this order.

    internal_wrench: -w ||h_I - h_Id|| (see :func:`wrench_error`); contact_force: -w ||f - f_c||;
    pose: -w (pos_err + rotation_scale rot_err), each error squared with ``weights.squared``; effort:
    -w mean(a^2). Computed by the compiled
    :func:`coop_envs.core.reward_terms_into` that the fast path uses too.
    """
    out = np.empty(4)
    w = weights
    core.reward_terms_into(
        w.internal_wrench, w.contact_force, w.pose, w.effort, w.moment_scale, w.rotation_scale, w.squared,
        np.asarray(h_int, dtype=float), np.asarray(h_int_d, dtype=float), np.asarray(f_contact, dtype=float),
        np.asarray(f_contact_c, dtype=float), float(pos_err), float(rot_err), np.asarray(action, dtype=float), out,
    )
    return dict(zip(REWARD_TERMS, out.tolist(), strict=True))


def damage(limits: TerminationLimits, h_int: Array) -> bool:
    """True when any arm's internal force or moment exceeds its limit."""
    return bool(core.damage_value(np.asarray(h_int, dtype=float), limits.max_internal_force,
                                  limits.max_internal_moment))


# --- the env's termination rule ---
def termination_reason(env: CoopImpedanceEnv, diverged: bool, info: dict[str, Any]) -> str:
    """Why the episode terminates at this step, "" if it goes on: the first limit crossed, in the
    order of the termination rule (diverged, damage, position_error, rotation_error)."""
    if diverged:
        return "diverged"
    if damage(env.limits, info["internal_wrench"]):
        return "damage"
    if info["position_error"] > env.limits.max_position_error:
        return "position_error"
    if info["rotation_error"] > env.limits.max_rotation_error:
        return "rotation_error"
    return ""
