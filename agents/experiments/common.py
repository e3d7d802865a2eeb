"""Shared pieces of the residual-RL experiments (:mod:`coop_envs.agents.experiments`): seeds, the
zero-residual env on ``wall_all_loops``, episode statistics, the mismatch groups and trained-agent loading.

Seeds: ``SEED0`` = ``HELD_OUT_SEED_BASE + 9000`` (+ k) lies in the held-out range but is used by no
reported evaluation (these experiments run the baseline controllers and feed no training or tuning);
``VALIDATION`` = 95000 (+ k) are tuning seeds, neither training (< 90000) nor evaluation seeds.
"""

from __future__ import annotations

import collections
from collections.abc import Callable
from typing import Any

import numpy as np
from coop_envs.agents.evaluate import (
    episode,
    episode_with_info,
    evaluation_config,
    load_model,
    resolve_model,
    run_config,
    tracking_metrics,
    vec_normalize_stats,
)
from coop_envs.agents.mismatch import MismatchConfig, PlantMismatch
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv, ResidualEnvConfig
from coop_envs.agents.train import HELD_OUT_SEED_BASE, TrainConfig

TYPES = ("nominal", "very_stiff_wall", "heavy_object", "heavy_links", "joint_friction", "sensor_noise_bias",
         "actuator_gain", "sensor_delay", "grasp_offset", "randomized", "randomized_heldout")


SEED0 = HELD_OUT_SEED_BASE + 9000


VALIDATION = 95000  # tuning seeds: neither training (< 90000) nor evaluation seeds


def _env(mismatch: str | MismatchConfig, base: str, residual: str = "joint_torque") -> CoopImpedanceResidualEnv:
    cfg = evaluation_config(ResidualEnvConfig(scenario="wall_all_loops", base=base, residual=residual))
    return CoopImpedanceResidualEnv(cfg, mismatch=mismatch, record=True)


def _run(env: CoopImpedanceResidualEnv, action: np.ndarray, episodes: int) -> tuple[dict[str, float], list[str]]:
    """Mean tracking metrics over ``episodes`` and each episode's termination reason."""
    start = env.scenario.contact.ramp.start if env.scenario.contact is not None else None
    metrics, reasons = [], []
    for k in range(episodes):
        r, info = episode_with_info(env, lambda obs: action, SEED0 + k)
        metrics.append(tracking_metrics(r, start))
        reasons.append(str(info["termination_reason"]))
    mean = {key: float(np.mean([m[key] for m in metrics])) for key in metrics[0]}
    return mean, reasons


def _row(label: str, m: dict[str, float], reasons: list[str]) -> str:
    counts = collections.Counter(reasons)
    ended = ", ".join(f"{n} {r}" for r, n in sorted(counts.items()) if r not in ("time_limit", ""))
    return (f"| {label} | {m['contact_force_error_rms']:.3f} | {m['internal_wrench_error_rms']:.4f} | "
            f"{m['terminated']:.2f} | {ended or '-'} |")


GROUPS = {"object_mass": ("object_mass",), "link_mass_factor": ("link_mass_factor",),
          "friction": ("joint_damping", "joint_frictionloss"), "sensor_noise": ("sensor_noise",),
          "wall_stiffness": ("wall_stiffness",), "actuator_gain": ("actuator_gain",),
          "sensor_delay": ("sensor_delay_steps",), "grasp_offset": ("grasp_offset",)}


def _active(plant: PlantMismatch) -> list[str]:
    """The mismatch groups (GROUPS) in which ``plant`` differs from the nominal plant."""
    nominal = PlantMismatch()
    return [g for g, fields in GROUPS.items() if any(getattr(plant, f) != getattr(nominal, f) for f in fields)]


def _mean_errors(env: CoopImpedanceResidualEnv, act: Callable[[np.ndarray], np.ndarray], seeds: range) -> np.ndarray:
    """Mean RMS contact-force and internal-wrench errors of ``act`` over episodes with ``seeds``."""
    start = env.scenario.contact.ramp.start
    ms = [tracking_metrics(episode(env, act, s), start) for s in seeds]
    return np.array([np.mean([m[key] for m in ms]) for key in ("contact_force_error_rms", "internal_wrench_error_rms")])


def _agent(path: str) -> tuple[TrainConfig, Any, Any]:
    """A trained agent (model.zip path or shipped name): its run config, SB3 model and VecNormalize."""
    model_path = resolve_model(path)
    config = run_config(model_path)
    return config, load_model(model_path, config), vec_normalize_stats(model_path, config)


class _LargestZ:
    """``act``, recording the largest |z| of any observation entry it sees, in the run's training
    standard deviations (VecNormalize's sqrt(var + epsilon)) from the training mean."""

    def __init__(self, act: Callable[[np.ndarray], np.ndarray], stats: object) -> None:
        self.act, self.mean = act, stats.obs_rms.mean  # type: ignore[attr-defined]
        self.scale = np.sqrt(stats.obs_rms.var + stats.epsilon)  # type: ignore[attr-defined]
        self.value = 0.0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        self.value = max(self.value, float(np.max(np.abs(obs - self.mean) / self.scale)))
        return self.act(obs)
