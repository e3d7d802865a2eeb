"""Why held-out episodes end early, and what the classical bases do about it (``wall_all_loops``,
the zero residual, i.e. a base controller alone; seeds ``SEED0 + 100 + k`` unless stated):

- ``types``: the cascade and cascade_pi on each single held-out mismatch type and on both randomized
  mixes: RMS contact-force and internal-wrench errors, the fraction of episodes that end early and why.
- ``attribution``: every ``randomized_heldout`` draw that ends early under the cascade, re-run with
  each active mismatch group removed alone: which group the early end follows.
- ``compensation``: the cascade with a 1 kHz joint-friction compensation tau += b qd + c tanh(qd / eps)
  with the plant's (b, c), half of them, a constant guess, or identified online by recursive least
  squares: whether the early ends follow the unmodelled friction torque.
- ``adaptive``: the four classical baselines (cascade, cascade_pi, cascade_fid, cascade_pi_fid) on
  nominal, joint_friction and randomized_heldout, both scenarios, RMS over the steps run and over the
  whole horizon, early ends.
- ``fid_sensitivity``: cascade_fid with its dead zone and forgetting factor varied.
- ``gains``: cascade_pi_fid on ``randomized_heldout``: every draw that still ends early, re-run with the
  plant's actuator gains divided out of the command: whether the gain error ends it.
- ``no_contact``: cascade_pi_fid on held-out draws: the episodes that never touch the wall while contact
  is commanded, their active groups and object z error, and the same draws with nominal links.
- ``mass_compensation``: cascade_pi_mfid's link-mass compensation, its bound and dead zone varied, and
  the shared estimate against the per-joint consensus: whether the held-out contacts follow the
  compensation and what it costs on nominal and the training mix.
"""

from __future__ import annotations

import collections
import dataclasses

import numpy as np
from coop_envs.agents.evaluate import (
    MOMENT_WEIGHT,
    commanded_force_profile,
    episode,
    episode_with_info,
    evaluation_config,
    tracking_metrics,
)
from coop_envs.agents.experiments.common import (
    GROUPS,
    SEED0,
    TYPES,
    VALIDATION,
    _active,
    _env,
    _mean_errors,
    _row,
    _run,
)
from coop_envs.agents.mismatch import MismatchConfig, PlantMismatch
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv, ResidualEnvConfig, base_controller_config
from coop_envs.baselines.evaluate import Rollout

from coop_envs.task import wrench_error


def types(episodes: int) -> None:
    print("| mismatch / base | contact-force RMS [N] | internal-wrench RMS [N-eq] | ended early | reasons |")
    print("|---|---|---|---|---|")
    for name in TYPES:
        for base in ("cascade", "cascade_pi"):
            env = _env(name, base)
            m, reasons = _run(env, np.zeros(env.action_space.shape, np.float32), episodes)
            print(_row(f"{name} / {base}", m, reasons), flush=True)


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


EXPERIMENTS = {"types": types, "attribution": attribution, "compensation": compensation, "adaptive": adaptive,
               "fid_sensitivity": fid_sensitivity, "gains": gains, "no_contact": no_contact,
               "mass_compensation": mass_compensation}
