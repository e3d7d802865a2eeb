"""Rollouts of a policy on a scenario, the metrics of spec scenarios.md, and thesis-style figures.

Metric names (part of the interface; N, N m, m, rad, s; "settled" = the last ``SETTLED_WINDOW``
seconds of the episode). Nothing is skipped at the start: the env resets into static equilibrium
(``CoopPhysics.hold_static``), so the first observation is the state the episode starts from.
Every sample pairs quantities of one instant (``info`` and the physics' qpos-based pose).

- ``internal_force_peak`` / ``_rms`` / ``_peak_settled`` / ``_rms_settled``: max over arms of ||f_I,i||
- ``internal_moment_peak`` / ``_rms`` / ``_peak_settled`` / ``_rms_settled``: same for ||mu_I,i||
- ``internal_force_error_final``: max over arms of ||f_I,i - f_Id,i|| at the end
- ``position_error_rms`` / ``_final`` (m), ``rotation_error_rms`` / ``_final`` (rad, sin of angle)
- ``contact_force_overshoot_pct``: 100 (max f_z - f_c) / f_c after contact is commanded (0 if none)
- ``contact_force_settling_time``: time after the contact command starts from which |f_z - f_c|
  stays within 2% of f_c (NaN if never); ``contact_force_steady_state_error``: mean |f_z - f_c|
  in the settled window
- ``peak_torque`` (N m), ``grasp_drift_max_position`` (m), ``grasp_drift_max_rotation`` (rad),
  ``grasp_drift_ok`` (below 0.1 mm and 1 mrad), ``clipped_actions``, ``episode_return``,
  ``steps``, ``terminated``
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from coop_envs.baselines.cascade import CascadePolicy
from coop_envs.baselines.fused import DIVERGED, TERMINATED, FusedLoop, record_series, record_width, reward_weight_vector
from coop_envs.baselines.ideal import IdealImpedancePolicy
from numpy.typing import NDArray

from coop_envs.env import CoopImpedanceEnv
from coop_envs.geometry import orientation_error

SETTLED_WINDOW = 0.5  # [s]
DRIFT_LIMITS = (1e-4, 1e-3)  # [m], [rad]


class Policy(Protocol):
    """What evaluate() needs of a policy."""

    def reset(self, seed: int | None = None) -> None: ...

    def act(self, obs: NDArray[Any]) -> NDArray[np.float32]: ...


@dataclass
class Rollout:
    """Time series of one episode (arrays over steps)."""

    time: NDArray[np.float64]
    internal_wrench: NDArray[np.float64]  # (T, 6n)
    internal_wrench_desired: NDArray[np.float64]
    contact_force: NDArray[np.float64]  # (T, 3)
    contact_force_commanded: NDArray[np.float64]
    object_position_error: NDArray[np.float64]  # (T, 3), commanded - actual
    object_rotation_error: NDArray[np.float64]  # (T, 3), e(R_o, R_c)
    torque: NDArray[np.float64]  # (T, 6n)
    grasp_drift: NDArray[np.float64]  # (T, 2)
    reward: NDArray[np.float64]
    clipped: int
    terminated: bool

    def arrays(self) -> dict[str, NDArray[Any]]:
        """The series as a dict for np.savez."""
        return {k: v for k, v in self.__dict__.items() if isinstance(v, np.ndarray)}


def rollout(env: CoopImpedanceEnv, policy: Policy, seed: int | None) -> Rollout:
    """Run one episode of ``policy`` on ``env`` (a CoopImpedanceEnv, or one from ``gym.make``) and record it.

    The cascade or the ideal manipulators' (compiled) impedance on a bare fast env runs the whole
    episode in one compiled call (:mod:`coop_envs.baselines.fused`); other policies, a wrapped env or
    ``fast=False`` step through the Gym API (physics and references read from ``env.unwrapped``).
    Both give the same series.
    """
    if isinstance(policy, CascadePolicy | IdealImpedancePolicy) and env.unwrapped is env:
        loop = FusedLoop(policy, None, env.n_arms, round(env.scenario.duration / env.dt) + 1)
        if loop.available(env):
            return _rollout_fused(env, policy, loop, seed)
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    rec: dict[str, list[Any]] = {k: [] for k in Rollout.__dataclass_fields__ if k not in ("clipped", "terminated")}
    clipped = 0
    base: CoopImpedanceEnv = env.unwrapped  # type: ignore[assignment]
    ph = base.physics
    while True:
        obs, reward, terminated, truncated, info = env.step(policy.act(obs))
        refs = base.references
        rec["time"].append(info["time"])
        rec["internal_wrench"].append(info["internal_wrench"])
        rec["internal_wrench_desired"].append(info["internal_wrench_desired"])
        rec["contact_force"].append(info["contact_force"])
        rec["contact_force_commanded"].append(info["contact_force_commanded"])
        rec["object_position_error"].append(refs.p - ph.object_position())
        rec["object_rotation_error"].append(orientation_error(ph.object_rotation(), refs.R))
        rec["torque"].append(info["torque"])
        rec["grasp_drift"].append([info["grasp_drift_position"], info["grasp_drift_rotation"]])
        rec["reward"].append(reward)
        clipped += info["action_clipped"]
        if terminated or truncated:
            break
    arrays = {k: np.asarray(v, dtype=float) for k, v in rec.items()}
    return Rollout(**arrays, clipped=clipped, terminated=bool(terminated))


def _rollout_fused(env: CoopImpedanceEnv, policy: CascadePolicy | IdealImpedancePolicy, loop: FusedLoop,
                   seed: int | None) -> Rollout:
    """:func:`rollout` of the policy as one compiled call of every physics step of the episode."""
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    base = policy.act(obs).astype(float)
    n = env.n_arms
    rec = np.zeros((env._max_steps, record_width(n, env.action_scale.size)))
    k, code, _ = loop.run(env, env._max_steps, base, None, None, reward_weight_vector(env.reward_weights), env._act,
                          rec)
    series = record_series(rec[:k], n)
    clipped = int(series.pop("clipped").sum())
    return Rollout(**series, clipped=clipped, terminated=code in (TERMINATED, DIVERGED))


def _per_arm_norms(w: NDArray[np.float64], part: int) -> NDArray[np.float64]:
    """||force|| (part 0) or ||moment|| (part 1) per arm, max over arms: (T,)."""
    return np.linalg.norm(w.reshape(len(w), -1, 2, 3)[:, :, part], axis=2).max(axis=1)


def settling_time(t: NDArray[np.float64], f: NDArray[np.float64], target: float, start: float,
                  band: float = 0.02) -> float:
    """Time after ``start`` [s] from which |f - target| stays within ``band`` x target: 0 if it never
    leaves the band, NaN if it is outside at the last sample."""
    outside = np.flatnonzero((t >= start) & (np.abs(f - target) > band * target))
    if outside.size == 0:
        return 0.0
    if outside[-1] == len(t) - 1:
        return math.nan
    return float(t[outside[-1] + 1] - start)


def metrics(r: Rollout, contact_start: float | None) -> dict[str, float | bool | int]:
    """The scenario metrics of one rollout (see the module docstring)."""
    t = r.time
    settled = t >= t[-1] - SETTLED_WINDOW
    out: dict[str, float | bool | int] = {}
    for name, part in (("force", 0), ("moment", 1)):
        n = _per_arm_norms(r.internal_wrench, part)
        settled_n = _per_arm_norms(r.internal_wrench[settled], part)
        out[f"internal_{name}_peak"] = float(n.max())
        out[f"internal_{name}_rms"] = float(np.sqrt(np.mean(n**2)))
        out[f"internal_{name}_peak_settled"] = float(settled_n.max())
        out[f"internal_{name}_rms_settled"] = float(np.sqrt(np.mean(settled_n**2)))
    err = _per_arm_norms(r.internal_wrench - r.internal_wrench_desired, 0)
    out["internal_force_error_final"] = float(err[-1])
    pe = np.linalg.norm(r.object_position_error, axis=1)
    re = np.linalg.norm(r.object_rotation_error, axis=1)
    out["position_error_rms"] = float(np.sqrt(np.mean(pe**2)))
    out["position_error_final"] = float(pe[-1])
    out["rotation_error_rms"] = float(np.sqrt(np.mean(re**2)))
    out["rotation_error_final"] = float(re[-1])
    f, fc = r.contact_force[:, 2], r.contact_force_commanded[:, 2]
    if contact_start is not None and fc[-1] > 0:
        target = fc[-1]
        after = t >= contact_start
        out["contact_force_overshoot_pct"] = float(max(0.0, 100.0 * (f[after].max() - target) / target))
        out["contact_force_settling_time"] = settling_time(t, f, target, contact_start)
        out["contact_force_steady_state_error"] = float(np.mean(np.abs(f[settled] - target)))
    else:
        out["contact_force_overshoot_pct"] = 0.0
        out["contact_force_settling_time"] = 0.0
        out["contact_force_steady_state_error"] = float(np.mean(np.abs(f[settled])))
    out["peak_torque"] = float(np.abs(r.torque).max())
    out["grasp_drift_max_position"] = float(r.grasp_drift[:, 0].max())
    out["grasp_drift_max_rotation"] = float(r.grasp_drift[:, 1].max())
    out["grasp_drift_ok"] = bool(
        out["grasp_drift_max_position"] < DRIFT_LIMITS[0] and out["grasp_drift_max_rotation"] < DRIFT_LIMITS[1]
    )
    out["clipped_actions"] = int(r.clipped)
    out["episode_return"] = float(r.reward.sum())
    out["steps"] = len(t)
    out["terminated"] = bool(r.terminated)
    return out


def mean_metrics(per_episode: list[dict[str, float | bool | int]]) -> dict[str, float]:
    """Mean of each metric over episodes (booleans: fraction true)."""
    return {k: float(np.mean([float(m[k]) for m in per_episode])) for k in per_episode[0]}


def plot_rollouts(runs: dict[str, Rollout], title: str, path: Path) -> None:
    """Thesis-style figure: object position and orientation error, contact force against its
    command; internal forces and moments of arm 1; joint torques of arm 1. One line style per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 3, figsize=(15, 7), sharex=True)
    styles = ["-", "--", ":", "-."]
    for k, (label, r) in enumerate(runs.items()):
        ls = styles[k % len(styles)]
        pre = f"{label}: " if len(runs) > 1 else ""
        for j, axis in enumerate("xyz"):
            ax[0, 0].plot(r.time, 1e3 * r.object_position_error[:, j], ls, color=f"C{j}", label=f"{pre}Δp_{axis}")
            ax[0, 1].plot(r.time, 1e3 * r.object_rotation_error[:, j], ls, color=f"C{j}", label=f"{pre}e_{axis}")
            ax[1, 0].plot(r.time, r.internal_wrench[:, j], ls, color=f"C{j}", label=f"{pre}f_I1,{axis}")
            ax[1, 1].plot(r.time, r.internal_wrench[:, 3 + j], ls, color=f"C{j}", label=f"{pre}μ_I1,{axis}")
        ax[0, 2].plot(r.time, r.contact_force[:, 2], ls, color=f"C{k}", label=f"{pre}f_ext,z")
        if k == 0:
            ax[0, 2].plot(r.time, r.contact_force_commanded[:, 2], color="k", lw=0.8, label="commanded")
            for j in range(6):
                ax[1, 2].plot(r.time, r.torque[:, j], color=f"C{j}", label=f"τ_1,{j + 1}")
    labels = (
        ("object position error [mm]", "object orientation error [mrad]", "contact force (object on wall) [N]"),
        ("internal force, arm 1 [N]", "internal moment, arm 1 [N m]", f"arm 1 torques [N m] ({next(iter(runs))})"),
    )
    for a, lab in zip(ax.flat, (x for row in labels for x in row), strict=True):
        a.set_ylabel(lab)
        a.grid(alpha=0.3)
        a.legend(fontsize=7, ncol=2)
    for a in ax[1]:
        a.set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
