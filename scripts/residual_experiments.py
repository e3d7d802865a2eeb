"""The experiments behind docs/residual_rl.md: where the held-out error comes from, whether the
set-point residual can reach it, the contact-force / internal-wrench trade-off of the wall channels
on the nominal plant, and the calibration of the L1 action penalty.

Experiments on ``wall_all_loops`` (zero residual = the base controller alone), seeds
``HELD_OUT_SEED_BASE + 9000 + k`` (1-3) and validation seeds 95000 + k (4, 5; never evaluation seeds):

1. ``types``: the cascade and cascade_pi on each single held-out mismatch type (and on the two
   randomized mixes): RMS contact-force and internal-wrench errors, and the fraction of episodes
   that end early with their termination reasons.
2. ``friction``: the joint-friction config split into its two parts (viscous damping alone, dry
   friction alone, both), to show which one ends the episodes.
3. ``authority``: the largest constant set-point action on each gain channel (factor 0.5 and 2 on
   S_env, S_o, B_o, S_i) on ``joint_friction``, and the object position error under ``heavy_links``
   against the set-point channel's +-1 mm bound.
4. ``tradeoff``: constant wall-channel actions (commanded z offset, S_env factor) over cascade_pi on
   the nominal plant: contact-phase RMS contact-force and internal-wrench errors.
5. ``calibrate``: the harm on the nominal plant (counterfactual tracking terms per decision) of a
   constant action of random sign and magnitude m = 0.1, 0.3 on every channel, per action space (and
   on the envs of the residual_fid_ppo and residual_fid_ppo_squared configs: linear and squared reward);
   harm / m is the L1 penalty per unit mean |a| at which an unneeded residual costs what it harms.
6. ``throughput``: decisions per thread-CPU second with and without the counterfactual twin.
7. ``attribution``: ``randomized_heldout`` draws (cascade): for every draw that ends early, the
   episode re-run with each active mismatch group removed alone (same plant otherwise, same seed),
   to show which group the early end follows.
8. ``compensation``: the cascade with a joint-friction compensation tau += b qd + c tanh(qd / eps)
   added at every physics step (1 kHz, through the controller's torque modulation), with (b, c) the
   plant's true values, half of them, a constant guess, or identified online by recursive least
   squares from tau - RNEA_model(q, qd, qdd) - J^T h (the unmodelled joint torque; regressors
   RNEA_model, qd, tanh(qd / eps); forgetting 0.999). Seeds ``HELD_OUT_SEED_BASE + 9100 + k``.
9. ``solver``: ``joint_friction`` (cascade) with MuJoCo's default solver settings and with 1000
   iterations, tolerance 1e-14 and 200 line-search iterations: whether the damage follows the solver.
10. ``adaptive``: the four classical baselines (cascade, cascade_pi, cascade_fid, cascade_pi_fid) on
   nominal, joint_friction and randomized_heldout (seeds ``HELD_OUT_SEED_BASE + 9100 + k``), both
   scenarios: RMS over the steps run and over the whole horizon (``*_rms_horizon``), early ends.
11. ``fid_sensitivity``: cascade_fid with its dead zone halved and 1.5x, and forgetting 0.99 / 0.9999
   instead of 0.999, on nominal and randomized_heldout (wall_all_loops, seeds as ``adaptive``).
12. ``gains``: cascade_pi_fid on ``randomized_heldout`` (seeds ``HELD_OUT_SEED_BASE + 9100 + k``): every
   draw that still ends early, re-run with the plant's actuator gains compensated exactly (the
   normalised action divided by the gain, every physics step), to show whether the gain error is what
   ends it.
13. ``split``: cascade and cascade_fid on ``randomized_heldout`` (seeds as ``adaptive``): the
   contact-force RMS over the episodes both complete and over those the cascade ends early.
14. ``mean_rms --model M [M ...]``: each agent against its base on the nominal plant (seeds
   95000 + k), contact phase: the ratios agent / base of the per-step internal-wrench error's mean,
   RMS and 99th percentile and of the contact-force error's mean and RMS; whether a learner that
   lowers the mean error (what a linear reward counts) raises the RMS (what the evaluation counts).
15. ``headroom``: what the committed design's two wall channels can buy over cascade_pi_fid: a grid
   of constant contact-phase actions (z offset, S_env factor) on nominal, the training mix and the
   held-out mix (seeds ``HELD_OUT_SEED_BASE + 9200 + k``); the per-episode best (an oracle that knows
   the plant) and the best single constant, with where the base's episodes end.
16. ``no_contact``: cascade_pi_fid on held-out draws (seeds as 15): the episodes that never touch the
   wall while contact is commanded, their active groups and object z error.
17. ``pose_integral``: the naive remedy for 16, as an experiment: the object position error integrated
   into the commanded position at the decision rate before contact (held after), over cascade_pi_fid.
18. ``extrapolation --model M [M ...]``: each agent against its base, without and with its run's
   fallback, and the best constant wall action, on single walls from 5e3 to 3e4 N/m (training:
   5e3-1.5e4), seeds 95000 + k: whether the learner's effect follows the wall's distance from the
   training range.
19. ``fallback --model M [M ...]``: the fallback's sigma from off to 4: the largest |z| seen on
   nominal and training-mix episodes (seeds 95000 + k), and per sigma the errors vs the base and the
   fraction of decisions in fallback on nominal, the training mix and the held-out mix (seeds as 15).
20. ``mass_compensation``: the classical remedy for 16 (cascade_pi_mfid, the identified link-mass error
   compensated in the kernel), its bound and dead zone varied: whether the held-out contacts follow the
   compensation, and what it costs on nominal and the training mix.

Run: ``python scripts/residual_experiments.py EXPERIMENT [--episodes N] [--model M ...]`` (``--model``:
experiments 14, 18, 19).
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import math
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from coop_envs.agents.evaluate import (
    MOMENT_WEIGHT,
    commanded_force_profile,
    episode,
    episode_with_info,
    evaluation_config,
    load_model,
    load_policy,
    policy_act,
    resolve_model,
    run_config,
    tracking_metrics,
    vec_normalize_stats,
)
from coop_envs.agents.mismatch import MismatchConfig, PlantMismatch
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv, ResidualEnvConfig, base_controller_config
from coop_envs.agents.train import HELD_OUT_SEED_BASE, TrainConfig, load_train_config
from coop_envs.baselines.evaluate import Rollout

from coop_envs.config import CONFIG_ROOT
from coop_envs.task import wrench_error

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


def types(episodes: int) -> None:
    print("| mismatch / base | contact-force RMS [N] | internal-wrench RMS [N-eq] | ended early | reasons |")
    print("|---|---|---|---|---|")
    for name in TYPES:
        for base in ("cascade", "cascade_pi"):
            env = _env(name, base)
            m, reasons = _run(env, np.zeros(env.action_space.shape, np.float32), episodes)
            print(_row(f"{name} / {base}", m, reasons), flush=True)


def friction(episodes: int) -> None:
    print("| plant joint friction (cascade) | contact-force RMS [N] | internal-wrench RMS [N-eq] | ended early "
          "| reasons |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for label, plant in (("damping 0.05 N m s/rad alone", "{joint_damping: 0.05}"),
                             ("dry friction 0.005 N m alone", "{joint_frictionloss: 0.005}"),
                             ("both (joint_friction)", "{joint_damping: 0.05, joint_frictionloss: 0.005}")):
            path = Path(tmp) / "friction.yaml"
            path.write_text(f'name: friction_part\ndescription: "{label}"\nplant: {plant}\n')
            env = _env(str(path), "cascade")
            m, reasons = _run(env, np.zeros(env.action_space.shape, np.float32), episodes)
            print(_row(label, m, reasons), flush=True)


def authority(episodes: int) -> None:
    env = _env("joint_friction", "cascade_pi", residual="setpoint")
    na = env.action_space.shape[0]
    print("| joint_friction, cascade_pi + constant set-point action | contact-force RMS [N] | "
          "internal-wrench RMS [N-eq] | ended early | reasons |")
    print("|---|---|---|---|---|")
    for j, gain in enumerate(("S_env", "S_o", "B_o", "S_i")):
        for v in (0.0, 1.0, -1.0) if j == 0 else (1.0, -1.0):
            a = np.zeros(na, np.float32)
            a[na - 4 + j] = v
            label = "zero" if v == 0.0 else f"{gain} x{2.0 ** v:g}"
            m, reasons = _run(env, a, episodes)
            print(_row(label, m, reasons), flush=True)
    env = _env("heavy_links", "cascade_pi")
    r = episode(env, lambda obs: np.zeros(env.action_space.shape, np.float32), SEED0)
    late = r.time > 1.0
    err = np.abs(r.object_position_error[late]).mean(axis=0) * 1e3
    print(f"\nheavy_links, cascade_pi, t > 1 s: mean |object position error| per axis (x, y, z) = "
          f"{err.round(2).tolist()} mm; set-point bound {env.config.setpoint.position * 1e3:g} mm; "
          f"mean contact force {float(np.mean(r.contact_force[late, 2])):.2f} N (commanded 5 N)")


def tradeoff(episodes: int) -> None:
    cfg = evaluation_config(ResidualEnvConfig(base="cascade_pi", setpoint_channels=("wall",)))
    env = CoopImpedanceResidualEnv(cfg, mismatch="nominal", record=True)
    start = env.scenario.contact.ramp.start
    print("| wall action (z offset, S_env factor) | contact-phase contact-force RMS [N] | "
          "contact-phase internal-wrench RMS [N-eq] |")
    print("|---|---|---|")
    for z, s in ((0.0, 0.0), (0.25, 0.0), (0.5, 0.0), (-0.5, 0.0), (1.0, 0.0), (0.0, -0.5), (0.0, -1.0), (0.0, 0.5)):
        a = np.array([z, s], np.float32)
        ms = [tracking_metrics(episode(env, lambda obs, a=a: a, VALIDATION + k), start) for k in range(episodes)]
        cf = np.mean([m["contact_force_error_rms_contact"] for m in ms])
        iw = np.mean([m["internal_wrench_error_rms_contact"] for m in ms])
        label = f"{z * cfg.setpoint.position * 1e3:+.2f} mm, x{2.0 ** (cfg.setpoint.gain_log2 * s):.2f}"
        print(f"| {label} | {cf:.3f} | {iw:.4f} |", flush=True)


def calibrate(episodes: int) -> None:
    print("| action space | m | harm per decision | harm / m |")
    print("|---|---|---|---|")
    committed = {name: dataclasses.replace(load_train_config(CONFIG_ROOT / "train" / f"{name}.yaml").env,
                                           curriculum=None)
                 for name in ("residual_fid_ppo", "residual_fid_ppo_squared", "residual_mfid_ppo_fallback")}
    mfid = committed["residual_mfid_ppo_fallback"]
    for label, cfg in (("setpoint, all channels", ResidualEnvConfig(base="cascade_pi")),
                       ("setpoint, wall channels", ResidualEnvConfig(base="cascade_pi", setpoint_channels=("wall",))),
                       ("joint_torque", ResidualEnvConfig(base="cascade_pi", residual="joint_torque")),
                       *((f"{name}'s env", c) for name, c in committed.items()),
                       ("residual_mfid_ppo_fallback's env, all set-point channels",
                        dataclasses.replace(mfid, setpoint_channels=ResidualEnvConfig.setpoint_channels)),
                       ("residual_mfid_ppo_fallback's env, joint_torque",
                        dataclasses.replace(mfid, residual="joint_torque"))):
        env = CoopImpedanceResidualEnv(cfg, mismatch="nominal")
        rng = np.random.default_rng(0)
        for m in (0.1, 0.3):
            harms = []
            for k in range(episodes):
                a = (m * np.sign(rng.uniform(-1.0, 1.0, env.action_space.shape))).astype(np.float32)
                env.reset(seed=VALIDATION + k)
                total, n, done = 0.0, 0, False
                while not done:
                    _, _, terminated, truncated, info = env.step(a)
                    total += sum(info["reward_terms"][t] for t in ("internal_wrench", "contact_force", "pose"))
                    n += 1
                    done = terminated or truncated
                harms.append(-total / n)
            harm = float(np.mean(harms))
            print(f"| {label} | {m} | {harm:.2f} | {harm / m:.0f} |", flush=True)


def throughput(episodes: int) -> None:
    """Decisions per thread-CPU second of the committed design's env (zero action, wall_all_loops),
    with and without the counterfactual twin, alternating, 15 s each (``episodes`` rounds)."""
    import time

    from coop_envs.agents.train import load_train_config, worker_env_config

    env_config = worker_env_config(load_train_config("residual_setpoint_ppo"), 0)
    variants = {"counterfactual": env_config,
                "raw": dataclasses.replace(env_config, reward_baseline="none", action_penalty=None)}
    for _ in range(episodes):
        for label, cfg in variants.items():
            env = CoopImpedanceResidualEnv(cfg)
            env.reset(seed=VALIDATION)
            zero = np.zeros(env.action_space.shape, np.float32)
            n, k, t0 = 0, 0, time.thread_time()
            while time.thread_time() - t0 < 15.0:
                *_, terminated, truncated, _ = env.step(zero)
                n += 1
                if terminated or truncated:
                    k += 1
                    env.reset(seed=VALIDATION + k)
            print(f"{label}: {n / (time.thread_time() - t0):.0f} decisions per thread-CPU second", flush=True)


GROUPS = {"object_mass": ("object_mass",), "link_mass_factor": ("link_mass_factor",),
          "friction": ("joint_damping", "joint_frictionloss"), "sensor_noise": ("sensor_noise",),
          "wall_stiffness": ("wall_stiffness",), "actuator_gain": ("actuator_gain",),
          "sensor_delay": ("sensor_delay_steps",), "grasp_offset": ("grasp_offset",)}


def _active(plant: PlantMismatch) -> list[str]:
    """The mismatch groups (GROUPS) in which ``plant`` differs from the nominal plant."""
    nominal = PlantMismatch()
    return [g for g, fields in GROUPS.items() if any(getattr(plant, f) != getattr(nominal, f) for f in fields)]


def attribution(episodes: int) -> None:
    env = _env("randomized_heldout", "cascade")
    zero = np.zeros(env.action_space.shape, np.float32)
    nominal = PlantMismatch()
    print("| seed | active groups | reason | without ... (reason, one re-run per active group) |")
    print("|---|---|---|---|")
    for k in range(episodes):
        seed = SEED0 + 100 + k
        _, info = episode_with_info(env, lambda obs: zero, seed)
        plant, active = env.plant, _active(env.plant)
        reason = str(info["termination_reason"])
        removed = []
        if reason != "time_limit":
            for g in active:
                single = dataclasses.replace(plant, **{f: getattr(nominal, f) for f in GROUPS[g]})
                e2 = _env(MismatchConfig(name=f"without_{g}", plant=single), "cascade")
                _, info2 = episode_with_info(e2, lambda obs: zero, seed)
                removed.append(f"{g}: {info2['termination_reason']}")
                e2.close()
        print(f"| {seed} | {', '.join(active) or '-'} | {reason} | {'; '.join(removed) or '-'} |", flush=True)


class FrictionRLS:
    """Recursive least squares for theta = (mass factor - 1, b [N m s/rad], c [N m]) in
    tau - RNEA_model(q, qd, qdd) - J^T h = theta_0 RNEA_model + theta_1 qd + theta_2 tanh(qd / eps),
    one scalar equation per joint and step; qdd by the backward difference of qd over one step."""

    def __init__(self, env: CoopImpedanceResidualEnv, eps: float, forgetting: float = 0.999) -> None:
        self.arms, self.eps, self.lam = env._model_arms, eps, forgetting
        self.theta = np.zeros(3)
        self.p = np.eye(3) * 100.0
        self.prev: tuple[np.ndarray, ...] | None = None

    def update(self, q: np.ndarray, qd: np.ndarray, h: np.ndarray, tau: np.ndarray, dt: float) -> None:
        if self.prev is not None:
            q0, qd0, h0, tau0 = self.prev
            for i, arm in enumerate(self.arms):
                rnea = arm.inverse_dynamics(q0[i], qd0[i], (qd[i] - qd0[i]) / dt)
                d = tau0[i] - rnea - arm.jacobian(q0[i]).T @ h0[i]
                phis = np.stack([rnea, qd0[i], np.tanh(qd0[i] / self.eps)], axis=1)
                for phi, dj in zip(phis, d, strict=True):
                    pphi = self.p @ phi
                    gain = pphi / (self.lam + phi @ pphi)
                    self.theta = self.theta + gain * (dj - phi @ self.theta)
                    self.p = (self.p - np.outer(gain, pphi)) / self.lam
        self.prev = (q.copy(), qd.copy(), h.copy(), tau.copy())


def _compensated(env: CoopImpedanceResidualEnv, seed: int, mode: str, eps: float) -> tuple[str, float, float]:
    """One episode of the base cascade with 1 kHz friction compensation ``mode``: termination reason,
    RMS contact-force and internal-wrench errors over the steps run (as tracking_metrics)."""
    env.reset(seed=seed)
    inner, policy = env.inner, env.base_policy
    assert policy is not None
    lay, n, nj, dt = inner.obs_layout, env.n_arms, env.nj, float(inner.physics.model.opt.timestep)  # dt [s]
    truth = {"true": (env.plant.joint_damping, env.plant.joint_frictionloss),
             "half": (0.5 * env.plant.joint_damping, 0.5 * env.plant.joint_frictionloss),
             "guess": (0.03, 0.003), "none": (0.0, 0.0)}
    rls = FrictionRLS(env, eps) if mode == "identified" else None
    obs = env._inner_obs
    cf, iw = [], []
    while True:
        o = obs.astype(float)
        q, qd = lay.get(o, "q").reshape(n, nj), lay.get(o, "qd").reshape(n, nj)
        if rls is not None:
            rls.update(q, qd, lay.get(o, "wrench").reshape(n, 6), policy.controller.tau.reshape(n, nj), dt)
            b, c = np.clip(rls.theta[1:], 0.0, None)
        else:
            b, c = truth[mode]
        policy.controller.set_modulation(tau_res=(b * qd + c * np.tanh(qd / eps)).ravel())
        obs, _, terminated, truncated, info = inner.step(policy.act(obs))
        cf.append(float(np.linalg.norm(np.asarray(info["contact_force"]) - info["contact_force_commanded"])))
        iw.append(wrench_error(info["internal_wrench"], info["internal_wrench_desired"], MOMENT_WEIGHT))
        if terminated or truncated:
            break
    reason = inner._termination_reason(bool(info["diverged"]), info) or "time_limit"
    return reason, float(np.sqrt(np.mean(np.square(cf)))), float(np.sqrt(np.mean(np.square(iw))))


def compensation(episodes: int) -> None:
    eps = 0.01  # [rad/s], the tanh's velocity scale
    print("| plant | compensation (b, c) | ended early | reasons | contact-force RMS [N] | "
          "internal-wrench RMS [N-eq] |")
    print("|---|---|---|---|---|---|")
    for mismatch, modes in (("nominal", ("none", "guess", "identified")),
                            ("joint_friction", ("none", "true", "half", "identified")),
                            ("randomized_heldout", ("none", "true", "identified"))):
        env = _env(mismatch, "cascade")
        for mode in modes:
            runs = [_compensated(env, SEED0 + 100 + k, mode, eps) for k in range(episodes)]
            counts = collections.Counter(r for r, _, _ in runs if r != "time_limit")
            label = {"none": "none", "true": "the plant's (b, c)", "half": "half the plant's", "guess": "0.03, 0.003",
                     "identified": "identified (RLS)"}[mode]
            print(f"| {mismatch} | {label} | {sum(counts.values())}/{episodes} | "
                  f"{', '.join(f'{v} {r}' for r, v in sorted(counts.items())) or '-'} | "
                  f"{np.mean([x for _, x, _ in runs]):.3f} | {np.mean([x for _, _, x in runs]):.4f} |", flush=True)


def solver(episodes: int) -> None:
    print("| joint_friction (cascade), solver | per episode: reason, contact-force RMS [N], "
          "internal-wrench RMS [N-eq] |")
    print("|---|---|")
    for label, settings in (("default", {}), ("1000 iterations, tol 1e-14", {"iterations": 1000, "tolerance": 1e-14,
                                                                             "ls_iterations": 200})):
        env = _env("joint_friction", "cascade")
        opt = env.inner.physics.model.opt
        for name, value in settings.items():
            setattr(opt, name, value)
        zero, rows = np.zeros(env.action_space.shape, np.float32), []
        for k in range(episodes):
            r, info = episode_with_info(env, lambda obs, zero=zero: zero, SEED0 + k)
            m = tracking_metrics(r, env.scenario.contact.ramp.start)
            rows.append(f"{info['termination_reason']} {m['contact_force_error_rms']:.6f} "
                        f"{m['internal_wrench_error_rms']:.6f}")
        print(f"| {label} (iterations {opt.iterations}, tol {opt.tolerance:g}) | {'; '.join(rows)} |", flush=True)


def adaptive(episodes: int) -> None:
    print("| scenario | plant | base | ended early | CF RMS run / horizon [N] | IW RMS run / horizon [N-eq] |")
    print("|---|---|---|---|---|---|")
    for scenario in ("wall_all_loops", "free_motion_internal"):
        for mismatch in ("nominal", "joint_friction", "randomized_heldout"):
            for base in ("cascade", "cascade_pi", "cascade_fid", "cascade_pi_fid"):
                cfg = evaluation_config(ResidualEnvConfig(scenario=scenario, base=base, residual="joint_torque"))
                env = CoopImpedanceResidualEnv(cfg, mismatch=mismatch, record=True)
                contact = env.scenario.contact
                start, horizon = (contact.ramp.start if contact else None), commanded_force_profile(env)
                zero = np.zeros(env.action_space.shape, np.float32)
                ms = [tracking_metrics(episode(env, lambda obs, zero=zero: zero, SEED0 + 100 + k), start, horizon)
                      for k in range(episodes)]
                mean = {key: float(np.mean([m[key] for m in ms])) for key in ms[0]}
                print(f"| {scenario} | {mismatch} | {base} | {sum(m['terminated'] for m in ms):.0f}/{episodes} | "
                      f"{mean['contact_force_error_rms']:.3f} / {mean['contact_force_error_rms_horizon']:.3f} | "
                      f"{mean['internal_wrench_error_rms']:.4f} / {mean['internal_wrench_error_rms_horizon']:.4f} |",
                      flush=True)


def fid_sensitivity(episodes: int) -> None:
    from coop_envs.agents.evaluate import commanded_force_profile
    from coop_envs.agents.residual_env import with_adaptation
    from coop_envs.baselines.config import load_controller_config

    print("| forgetting | dead zone (b, c) | plant | ended early | CF RMS run / horizon [N] | "
          "IW RMS run / horizon [N-eq] |")
    print("|---|---|---|---|---|---|")
    fid = with_adaptation(load_controller_config("all_loops"), "cascade_fid")
    ident = fid.friction_identification
    for lam, dz in ((0.999, 1.0), (0.999, 0.5), (0.999, 1.5), (0.99, 1.0), (0.9999, 1.0)):
        dead = (dz * ident.dead_zone[0], dz * ident.dead_zone[1])
        ctrl = dataclasses.replace(fid, friction_identification=dataclasses.replace(ident, forgetting=lam,
                                                                                    dead_zone=dead))
        for mismatch in ("nominal", "randomized_heldout"):
            cfg = evaluation_config(ResidualEnvConfig(scenario="wall_all_loops", residual="joint_torque"))
            env = CoopImpedanceResidualEnv(cfg, mismatch=mismatch, record=True, controller=ctrl)
            start, horizon = env.scenario.contact.ramp.start, commanded_force_profile(env)
            zero = np.zeros(env.action_space.shape, np.float32)
            ms = [tracking_metrics(episode(env, lambda obs, zero=zero: zero, SEED0 + 100 + k), start, horizon)
                  for k in range(episodes)]
            mean = {key: float(np.mean([m[key] for m in ms])) for key in ms[0]}
            ended = sum(m["terminated"] for m in ms)
            print(f"| {lam} | {dead[0]:g}, {dead[1]:g} | {mismatch} | {ended:.0f}/{episodes} | "
                  f"{mean['contact_force_error_rms']:.3f} / {mean['contact_force_error_rms_horizon']:.3f} | "
                  f"{mean['internal_wrench_error_rms']:.4f} / {mean['internal_wrench_error_rms_horizon']:.4f} |",
                  flush=True)


def _gain_compensated(env: CoopImpedanceResidualEnv, seed: int) -> str:
    """One episode of the base alone with the plant's actuator gains divided out of every command."""
    env.reset(seed=seed)
    gain = np.asarray(env.plant.actuator_gain or (1.0,), dtype=float)
    gain = np.tile(gain, env.n_arms) if gain.size == env.nj else gain
    policy, obs = env.base_policy, env._inner_obs
    assert policy is not None
    while True:
        obs, _, terminated, truncated, info = env.inner.step(policy.act(obs) / gain)
        if terminated or truncated:
            return env.inner._termination_reason(bool(info["diverged"]), info) or "time_limit"


def gains(episodes: int) -> None:
    env = _env("randomized_heldout", "cascade_pi_fid")
    zero = np.zeros(env.action_space.shape, np.float32)
    print("| seed | active groups | reason (cascade_pi_fid) | with the plant's actuator gains compensated |")
    print("|---|---|---|---|")
    ended = fixed = 0
    for k in range(episodes):
        seed = SEED0 + 100 + k
        _, info = episode_with_info(env, lambda obs: zero, seed)
        reason = str(info["termination_reason"])
        if reason == "time_limit":
            continue
        plant, active = env.plant, _active(env.plant)
        compensated = _gain_compensated(env, seed) if plant.actuator_gain else "- (no gain error)"
        ended += 1
        fixed += compensated == "time_limit"
        print(f"| {seed} | {', '.join(active)} | {reason} | {compensated} |", flush=True)
    print(f"\n{ended} of {episodes} draws end early; {fixed} of them run to the time limit with the gains compensated")


def split(episodes: int) -> None:
    runs = {}
    for base in ("cascade", "cascade_fid"):
        env = _env("randomized_heldout", base)
        zero = np.zeros(env.action_space.shape, np.float32)
        start = env.scenario.contact.ramp.start
        runs[base] = [tracking_metrics(episode(env, lambda obs, zero=zero: zero, SEED0 + 100 + k), start)
                      for k in range(episodes)]
    both = [k for k in range(episodes) if not any(runs[b][k]["terminated"] for b in runs)]
    lost = [k for k in range(episodes) if runs["cascade"][k]["terminated"]]
    print("| base | CF RMS, episodes both complete [N] | CF RMS, episodes the cascade ends early [N] | "
          "their durations [s] |")
    print("|---|---|---|---|")
    for base, ms in runs.items():
        durations = ", ".join(f"{ms[k]['duration']:.2f}" for k in lost)
        print(f"| {base} | {np.mean([ms[k]['contact_force_error_rms'] for k in both]):.3f} ({len(both)}) | "
              f"{np.mean([ms[k]['contact_force_error_rms'] for k in lost]):.3f} ({len(lost)}) | {durations} |")


def headroom(episodes: int) -> None:
    """How much the committed design's two wall channels can buy: every constant contact-phase action
    of a grid (commanded z offset, S_env factor; gated, so zero before contact) over cascade_pi_fid on
    nominal, on the training mix and on the held-out mix, per episode; the per-episode oracle (the
    grid point with the lowest CF / CF_base + IW / IW_base, i.e. a policy that knows the plant) and
    the best single constant (plant-blind), each as 1 - mean / base-mean, with the episodes split by
    where the base's episode ends; then the held-out episodes the oracle changes, one row each."""
    cfg = load_train_config(CONFIG_ROOT / "train" / "residual_fid_ppo_squared.yaml").env
    cfg = evaluation_config(dataclasses.replace(cfg, scenario="wall_all_loops"))
    grid = [(z, s) for z in (-1.0, -0.5, -0.25, 0.0, 0.25, 0.5) for s in (-1.0, -0.5, -0.25, 0.0, 0.5)]
    base_index = grid.index((0.0, 0.0))
    print("| plant | base episodes: complete / end in contact / end before contact | oracle CF | oracle IW | "
          "best constant (z, S_env) | its CF | its IW |")
    print("|---|---|---|---|---|---|---|")
    for plant in ("nominal", "randomized", "randomized_heldout"):
        env = CoopImpedanceResidualEnv(cfg, mismatch=plant, record=True)
        start = env.scenario.contact.ramp.start
        cf = np.zeros((len(grid), episodes))
        iw = np.zeros((len(grid), episodes))
        ends = collections.Counter()
        plants = []
        for k in range(episodes):
            for g, a in enumerate(grid):
                action = np.array(a, np.float32)
                m = tracking_metrics(episode(env, lambda obs, action=action: action, SEED0 + 200 + k), start)
                cf[g, k], iw[g, k] = m["contact_force_error_rms"], m["internal_wrench_error_rms"]
                if g == base_index:
                    ends["complete" if not m["terminated"] else
                         "in contact" if m["duration"] > start else "before contact"] += 1
                    plants.append((env.plant, m["duration"]))
        cf0, iw0 = cf[base_index], iw[base_index]
        rel = cf / np.maximum(cf0, 1e-9) + iw / np.maximum(iw0, 1e-9)
        pick = np.argmin(rel, axis=0)
        cols = np.arange(episodes)
        best = int(np.argmin(cf.mean(axis=1) / cf0.mean() + iw.mean(axis=1) / iw0.mean()))

        def gain(x: np.ndarray, x0: np.ndarray) -> str:
            return f"{100 * (1 - x.mean() / x0.mean()):+.1f}%"

        z, s = grid[best]
        label = f"{z * cfg.setpoint.position * 1e3:+.2f} mm, x{2.0 ** (cfg.setpoint.gain_log2 * s):.2f}"
        print(f"| {plant} | {ends['complete']} / {ends['in contact']} / {ends['before contact']} | "
              f"{gain(cf[pick, cols], cf0)} | {gain(iw[pick, cols], iw0)} | {label} | {gain(cf[best], cf0)} | "
              f"{gain(iw[best], iw0)} |", flush=True)
        if plant == "randomized_heldout":
            detail = []
            for k in np.flatnonzero(rel[pick, cols] < rel[base_index] - 1e-9):  # strictly better than the base
                plant_k, end = plants[k]
                wall = f"{plant_k.wall_stiffness:.3g}" if plant_k.wall_stiffness is not None else "-"
                detail.append(f"| {SEED0 + 200 + k} | {', '.join(_active(plant_k))} | {wall} "
                              f"| {cf0[k]:.3f} / {iw0[k]:.3f} (ends {end:.2f} s) | {grid[pick[k]]} | "
                              f"{cf[pick[k], k]:.3f} / {iw[pick[k], k]:.3f} |")
    print("\n| held-out seed | active groups | wall [N/m] | base CF / IW (end) | oracle (z, S_env) | its CF / IW |")
    print("|---|---|---|---|---|---|")
    print("\n".join(detail), flush=True)


def _touches(r: Rollout, start: float) -> bool:
    """Whether rollout ``r`` touches the wall (contact force >= 0.1 N) once contact is commanded (t >= start)."""
    return bool(np.any(np.linalg.norm(r.contact_force[r.time >= start], axis=1) >= 0.1))


def no_contact(episodes: int) -> None:
    """cascade_pi_fid alone on held-out draws (seeds ``HELD_OUT_SEED_BASE + 9200 + k``): the episodes
    that never touch the wall while contact is commanded (contact force below 0.1 N throughout), with
    their active mismatch groups and the mean object x (gravity) and z (wall) position errors
    (commanded - actual) over the contact phase, against cascade_pi's 5 mm set-point bound and the wall
    channel's 1 mm; whether the same draw with nominal links (link mass factor 1) touches; and how often
    each group is active in those episodes and in all of them."""
    env = _env("randomized_heldout", "cascade_pi_fid", residual="setpoint")
    start = env.scenario.contact.ramp.start
    zero = np.zeros(env.action_space.shape, np.float32)
    rows, missed, total = [], collections.Counter(), collections.Counter()
    n_missed = 0
    for k in range(episodes):
        r = episode(env, lambda obs: zero, SEED0 + 200 + k)
        active = _active(env.plant)
        total.update(active)
        c = r.time >= start
        if c.any() and not _touches(r, start):
            n_missed += 1
            missed.update(active)
            dx, _, dz = 1e3 * np.mean(r.object_position_error[c], axis=0)
            touches = "-"
            if "link_mass_factor" in active:  # the same draw with nominal links: does it reach the wall?
                light = dataclasses.replace(env.plant, link_mass_factor=1.0)
                e2 = _env(MismatchConfig(name="light_links", plant=light), "cascade_pi_fid", residual="setpoint")
                r2 = episode(e2, lambda obs: zero, SEED0 + 200 + k)
                touches = "yes" if _touches(r2, start) else "no"
                e2.close()
            rows.append(f"| {SEED0 + 200 + k} | {', '.join(active)} | {dx:+.2f} | {dz:+.2f} | {r.time[-1]:.2f} | "
                        f"{touches} |")
    print(f"{n_missed} of {episodes} episodes reach the contact phase and never touch the wall\n")
    print("| seed | active groups | mean x error, contact phase [mm] | mean z error [mm] | ended at [s] | "
          "touches with nominal links |")
    print("|---|---|---|---|---|---|")
    print("\n".join(rows))
    print("\n| group | active in the no-contact episodes | in all episodes |\n|---|---|---|")
    for g in GROUPS:
        print(f"| {g} | {missed[g]} of {n_missed} | {total[g]} of {episodes} |")


def mass_compensation(episodes: int) -> None:
    """cascade_pi_mfid with its link-mass compensation varied: the bound (0 = cascade_pi_fid's torques;
    0.5 = the config), the dead zone, and how many joints the consensus needs (1: any excited joint's
    estimate alone). On the held-out mix (seeds as 15): how many draws touch the wall once contact is
    commanded, how many end early, the mean RMS errors over the steps run and over the horizon, and the
    internal-wrench error over the draws that every variant completes; the errors on nominal and the
    training mix (seeds 95000 + k). First the shared estimate's error |th0 - (link-mass factor - 1)| at
    the contact command on the training mix, which sets the dead zone, and on the held-out draws with
    nominal links how often the shared estimate and the compensated consensus m leave zero, with and
    without an actuator gain error (what the consensus is for)."""
    env = _env("randomized", "cascade_pi_mfid", residual="setpoint")
    zero = np.zeros(env.action_space.shape, np.float32)
    err = []
    for k in range(episodes):
        r = episode(env, lambda obs: zero, VALIDATION + k)
        if r.time[-1] >= env.scenario.contact.ramp.start:
            err.append(abs(env.base_policy.controller.friction_estimate[0] - (env.plant.link_mass_factor - 1.0)))
    print(f"training mix, {len(err)} of {episodes} draws reach the contact command: largest |th0 - (factor - 1)| "
          f"= {max(err):.4f}, median {np.median(err):.4f}\n")
    # The shared estimate against the compensated consensus m on the held-out draws with nominal links
    # (values at the end of the episode, i.e. frozen at the contact command when it came).
    held = _env("randomized_heldout", "cascade_pi_mfid", residual="setpoint")
    counts = collections.Counter()
    for k in range(episodes):
        episode(held, lambda obs: zero, SEED0 + 200 + k)
        if held.plant.link_mass_factor == 1.0:
            gain = "with a gain error" if "actuator_gain" in _active(held.plant) else "without"
            ctrl = held.base_policy.controller
            counts[gain, "draws"] += 1
            counts[gain, "shared"] += abs(ctrl.friction_estimate[0]) > 0.01
            counts[gain, "m"] += ctrl.mass_compensation != 0.0
    for gain in ("with a gain error", "without"):
        print(f"held-out draws with nominal links, {gain}: {counts[gain, 'draws']}; shared |th0| beyond the dead zone "
              f"0.01 in {counts[gain, 'shared']}, compensated m != 0 in {counts[gain, 'm']}")
    print()
    base = base_controller_config(ResidualEnvConfig(scenario="wall_all_loops", base="cascade_pi_mfid"), env.scenario)
    variants = ((0.01, 0.0, 3), (0.01, 0.05, 3), (0.01, 0.1, 3), (0.01, 0.2, 3), (0.01, 0.5, 3), (0.05, 0.5, 3),
                (0.1, 0.5, 3), (0.01, 0.5, 2), (0.01, 0.5, 1))
    cfg = evaluation_config(ResidualEnvConfig(scenario="wall_all_loops", residual="setpoint"))
    rows, held = [], []
    for dead_zone, bound, joints in variants:
        fid = dataclasses.replace(base.friction_identification, mass_dead_zone=dead_zone,
                                  max_mass_compensation=bound, mass_min_joints=joints)
        ctrl = dataclasses.replace(base, friction_identification=fid)
        envs = {m: CoopImpedanceResidualEnv(cfg, mismatch=m, record=True, controller=ctrl)
                for m in ("randomized_heldout", "randomized", "nominal")}
        e = envs["randomized_heldout"]
        start, horizon = e.scenario.contact.ramp.start, commanded_force_profile(e)
        rs = [episode(e, lambda obs: zero, SEED0 + 200 + k) for k in range(episodes)]
        ms = [tracking_metrics(r, start, horizon) for r in rs]
        held.append((rs, ms))
        tr = _mean_errors(envs["randomized"], lambda obs: zero, range(VALIDATION, VALIDATION + episodes))
        nom = _mean_errors(envs["nominal"], lambda obs: zero, range(VALIDATION, VALIDATION + episodes))
        rows.append((dead_zone, bound, joints, tr, nom))
    complete = [k for k in range(episodes) if all(not rs[k].terminated for rs, _ in held)]
    print(f"| dead zone | bound | joints | held-out: touch / end early (of {episodes}) | held-out CF / IW, run | "
          f"horizon | IW, the {len(complete)} draws all complete | training mix CF / IW | nominal CF / IW |")
    print("|---|---|---|---|---|---|---|---|---|")
    for (dead_zone, bound, joints, tr, nom), (rs, ms) in zip(rows, held, strict=True):
        touch = sum(_touches(r, start) for r in rs)
        ended = sum(bool(r.terminated) for r in rs)

        def mean(key: str, ks: list[int] | range = range(episodes), ms: list[dict[str, float]] = ms) -> float:
            return float(np.mean([ms[k][key] for k in ks]))

        print(f"| {dead_zone} | {bound} | {joints} | {touch} / {ended} | {mean('contact_force_error_rms'):.3f} / "
              f"{mean('internal_wrench_error_rms'):.4f} | {mean('contact_force_error_rms_horizon'):.3f} / "
              f"{mean('internal_wrench_error_rms_horizon'):.3f} | {mean('internal_wrench_error_rms', complete):.4f} | "
              f"{tr[0]:.3f} / {tr[1]:.4f} | {nom[0]:.3f} / {nom[1]:.4f} |", flush=True)


class _PoseIntegral:
    """The zero residual of ``env`` that, at each decision before contact is commanded and from time
    ``t0`` [s] on, integrates the object position error p_c - p_o into the controller's commanded
    position (d_pose, ``ki`` [1/s], clipped to +-``bound`` [m]); the offset is held after. One episode."""

    def __init__(self, env: CoopImpedanceResidualEnv, ki: float, bound: float, t0: float) -> None:
        assert env._policy is not None
        self.env, self.ki, self.bound, self.t0 = env, ki, bound, t0
        self.controller, self.layout = env._policy.controller, env.inner.obs_layout
        self.dt = 1.0 / env.config.decision_hz
        self.offset = np.zeros(6)
        self.zero = np.zeros(env.action_space.shape, np.float32)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        o, lay = self.env._inner_obs.astype(float), self.layout
        before = self.env.obs_layout.get(obs, "contact_phase")[0] < 0.5
        if self.ki > 0.0 and before and lay.get(o, "time")[0] >= self.t0:
            err = lay.get(o, "ref_pos") - lay.get(o, "object_pos")
            self.offset[:3] = np.clip(self.offset[:3] + self.ki * self.dt * err, -self.bound, self.bound)
            self.controller.set_modulation(d_pose=self.offset)
        return self.zero


def pose_integral(episodes: int) -> None:
    """The candidate remedy for the no-contact draws, as an experiment (nothing of it is in the
    controller): cascade_pi_fid with, at every decision (50 Hz) before contact is commanded, the object
    position error p_c - p_o integrated into the commanded position (the controller's d_pose
    modulation, ki [1/s], clipped to +-bound; from time t0 on), held once contact is commanded. On the
    held-out draws of ``no_contact`` (seeds ``HELD_OUT_SEED_BASE + 9200 + k``) and on the nominal plant
    (seeds 95000 + k): how many held-out episodes touch the wall, how many end early, the mean RMS errors."""
    print("| ki [1/s] | bound [mm] | from t [s] | held-out: touch / ended early | held-out CF / IW | "
          "nominal CF / IW |")
    print("|---|---|---|---|---|---|")
    for ki, bound, t0 in ((0.0, 0.0, 0.0), (0.5, 0.04, 0.0), (1.0, 0.04, 0.0), (2.0, 0.04, 0.0), (5.0, 0.04, 0.0),
                          (10.0, 0.04, 0.0), (0.5, 0.04, 0.3), (2.0, 0.04, 0.3), (5.0, 0.04, 0.3)):
        cells = []
        for plant, seed0 in (("randomized_heldout", SEED0 + 200), ("nominal", VALIDATION)):
            env = _env(plant, "cascade_pi_fid")
            start = env.scenario.contact.ramp.start
            touch = ended = 0
            ms = []
            for k in range(episodes):
                act = _PoseIntegral(env, ki, bound, t0)
                r = episode(env, act, seed0 + k)
                act.controller.set_modulation()  # neutral again before the next episode
                touch += _touches(r, start)
                ended += r.terminated
                ms.append(tracking_metrics(r, start))
            cf = np.mean([m["contact_force_error_rms"] for m in ms])
            iw = np.mean([m["internal_wrench_error_rms"] for m in ms])
            cells.append((touch, ended, cf, iw))
            env.close()
        (t1, e1, cf1, iw1), (_, _, cf2, iw2) = cells
        print(f"| {ki:g} | {bound * 1e3:g} | {t0:g} | {t1} / {e1} of {episodes} | {cf1:.3f} / {iw1:.3f} | "
              f"{cf2:.3f} / {iw2:.4f} |", flush=True)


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


def extrapolation(episodes: int, models: list[str]) -> None:
    """Each agent against its base, without and with its run's fallback (agents.fallback), and the
    best constant wall action (chosen per wall with hindsight) on single walls inside the training
    range (5e3-1.5e4 N/m) and beyond it (2e4-3e4 N/m, the held-out range), nominal plant otherwise,
    seeds 95000 + k: whether what the learner gains over its base follows the wall's distance from
    the training range."""
    grid = [(z, s) for z in (-1.0, -0.5, -0.25, 0.0, 0.25, 0.5) for s in (-1.0, -0.5, -0.25, 0.0, 0.5, 1.0)]
    print("| model | wall [N/m] | base CF / IW | agent vs base CF / IW | largest \\|z\\| | with fallback (decisions "
          "in fallback) | best constant | its CF / IW vs base |")
    print("|---|---|---|---|---|---|---|---|")
    for path in models:
        config, model, stats = _agent(path)
        act, _ = policy_act(model, stats, None)
        gated, fallback = policy_act(model, stats, config.fallback_sigma or math.inf)
        assert fallback is not None
        sp = config.env.setpoint
        for wall in (5e3, 1e4, 1.5e4, 2e4, 2.5e4, 3e4):
            mismatch = MismatchConfig(name=f"wall_{wall:g}", plant=PlantMismatch(wall_stiffness=wall))
            env_config = evaluation_config(dataclasses.replace(config.env, scenario="wall_all_loops"))
            env = CoopImpedanceResidualEnv(env_config, mismatch=mismatch, record=True)
            seeds = range(VALIDATION, VALIDATION + episodes)
            base = _mean_errors(env, lambda obs: np.zeros(2, np.float32), seeds)
            fallback.reset_counts()
            watched = _LargestZ(act, stats)
            agent, with_fallback = _mean_errors(env, watched, seeds), _mean_errors(env, gated, seeds)
            const = [_mean_errors(env, lambda obs, a=a: np.array(a, np.float32), seeds) for a in grid]
            best = int(np.argmin([c[0] / base[0] + c[1] / base[1] for c in const]))
            z, s = grid[best]

            def vs(x: np.ndarray, base: np.ndarray = base) -> str:
                return f"{100 * (1 - x[0] / base[0]):+.1f}% / {100 * (1 - x[1] / base[1]):+.1f}%"

            print(f"| {path} | {wall:.3g} | {base[0]:.3f} / {base[1]:.4f} | {vs(agent)} | {watched.value:.1f} | "
                  f"{vs(with_fallback)} "
                  f"({100 * fallback.fraction:.0f}%) | {z * sp.position * 1e3:+.2f} mm, "
                  f"x{2.0 ** (sp.gain_log2 * s):.2f} | {vs(const[best])} |", flush=True)
            env.close()


def fallback_sensitivity(episodes: int, models: list[str]) -> None:
    """Each agent with the fallback (agents.fallback) at several sigma, against its base: the largest
    |z| of any observation entry over the nominal and training-mix episodes (seeds 95000 + k: the
    in-distribution reference), then the errors vs the base and the fraction of
    decisions in fallback on nominal, the training mix (same seeds) and the held-out mix (seeds
    ``HELD_OUT_SEED_BASE + 9200 + k``, no evaluation's)."""
    plants = (("nominal", VALIDATION), ("randomized", VALIDATION), ("randomized_heldout", SEED0 + 200))
    for path in models:
        config, model, stats = _agent(path)
        watched = _LargestZ(policy_act(model, stats, None)[0], stats)
        env_config = evaluation_config(dataclasses.replace(config.env, scenario="wall_all_loops"))
        envs = {p: CoopImpedanceResidualEnv(env_config, mismatch=p, record=True) for p, _ in plants}
        for plant, seed0 in plants[:2]:
            _mean_errors(envs[plant], watched, range(seed0, seed0 + episodes))
        z_max = watched.value
        print(f"\n{path}: largest |z| over the nominal and training-mix episodes: {z_max:.2f}\n")
        print("| sigma | " + " | ".join(f"{p}: CF / IW vs base (in fallback)" for p, _ in plants) + " |")
        print("|---|" + "---|" * len(plants))
        base = {p: _mean_errors(envs[p], lambda obs: np.zeros(2, np.float32), range(s0, s0 + episodes))
                for p, s0 in plants}
        for sigma in (math.inf, 12.0, 10.0, 8.0, 6.0, 4.0):
            cells = []
            gated, fallback = policy_act(model, stats, sigma)
            assert fallback is not None
            for plant, seed0 in plants:
                fallback.reset_counts()
                e, b = _mean_errors(envs[plant], gated, range(seed0, seed0 + episodes)), base[plant]
                cells.append(f"{100 * (1 - e[0] / b[0]):+.1f}% / {100 * (1 - e[1] / b[1]):+.1f}% "
                             f"({100 * fallback.fraction:.1f}%)")
            print(f"| {'off' if math.isinf(sigma) else f'{sigma:g}'} | " + " | ".join(cells) + " |", flush=True)


def mean_rms(episodes: int, models: list[str]) -> None:
    print("| model | IW mean | IW RMS | IW p99 | CF mean | CF RMS |")
    print("|---|---|---|---|---|---|")
    for path in models:
        config, act = load_policy(resolve_model(path))
        env = CoopImpedanceResidualEnv(evaluation_config(dataclasses.replace(config.env, scenario="wall_all_loops")),
                                       mismatch="nominal", record=True)
        start = env.scenario.contact.ramp.start
        zero = np.zeros(env.action_space.shape, np.float32)
        stats = []
        for policy in (lambda obs, zero=zero: zero, act):
            iw, cf = [], []
            for k in range(episodes):
                r = episode(env, policy, VALIDATION + k)
                c = r.time >= start
                iw.append(np.array([wrench_error(h, hd, MOMENT_WEIGHT) for h, hd in
                                    zip(r.internal_wrench[c], r.internal_wrench_desired[c], strict=True)]))
                cf.append(np.linalg.norm(r.contact_force[c] - r.contact_force_commanded[c], axis=1))
            e_iw, e_cf = np.concatenate(iw), np.concatenate(cf)
            stats.append(np.array([e_iw.mean(), np.sqrt(np.mean(e_iw ** 2)), np.percentile(e_iw, 99), e_cf.mean(),
                                   np.sqrt(np.mean(e_cf ** 2))]))
        ratio = stats[1] / stats[0]
        print(f"| {path} | " + " | ".join(f"{x:.3f}" for x in ratio) + " |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiment", choices=[*EXPERIMENTS, *MODEL_EXPERIMENTS])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--model", nargs="+", default=["residual_fid_ppo_squared"],
                        help="mean_rms, extrapolation, fallback: agents (model.zip paths or shipped names), "
                             "each against its base")
    args = parser.parse_args()
    if args.experiment in MODEL_EXPERIMENTS:
        MODEL_EXPERIMENTS[args.experiment](args.episodes, args.model)
    else:
        EXPERIMENTS[args.experiment](args.episodes)


EXPERIMENTS = {"types": types, "friction": friction, "authority": authority, "tradeoff": tradeoff,
               "calibrate": calibrate, "throughput": throughput, "attribution": attribution,
               "compensation": compensation, "solver": solver,
               "adaptive": adaptive, "fid_sensitivity": fid_sensitivity, "gains": gains,
               "split": split, "headroom": headroom, "no_contact": no_contact,
               "pose_integral": pose_integral, "mass_compensation": mass_compensation}
MODEL_EXPERIMENTS = {"mean_rms": mean_rms, "extrapolation": extrapolation, "fallback": fallback_sensitivity}

if __name__ == "__main__":
    main()
