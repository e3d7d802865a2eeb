"""What a residual learner on the wall channels can buy, and where it hurts (seeds ``VALIDATION + k``
for nominal and the training mix, ``SEED0 + 200 + k`` for the held-out mix):

- ``calibrate``: the harm on the nominal plant (the counterfactual tracking terms per decision) of a
  constant action of random sign and magnitude m = 0.1, 0.3 per action space; harm / m is the L1
  penalty per unit mean |a| at which an unneeded residual costs what it harms.
- ``headroom``: every constant contact-phase wall action of a grid (z offset, S_env factor) over
  cascade_pi_fid on nominal, the training mix and the held-out mix: the per-episode best (an oracle
  that knows the plant) and the best single constant.
- ``extrapolation --model M [M ...]``: each agent against its base, without and with its run's
  fallback, on single walls from 5e3 to 3e4 N/m (training: 5e3-1.5e4): whether the learner's effect
  follows the wall's distance from the training range.
- ``fallback --model M [M ...]``: the fallback's sigma from off to 4: the largest |z| on nominal and
  training-mix episodes, and per sigma the errors against the base and the fraction of decisions in
  fallback.
- ``mean_rms --model M [M ...]``: each agent against its base on the nominal plant, contact phase: the
  ratios agent / base of the per-step errors' mean, RMS and 99th percentile (a linear reward counts
  the mean, the evaluation the RMS).
"""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np
from coop_envs.agents.evaluate import (
    MOMENT_WEIGHT,
    episode,
    evaluation_config,
    load_policy,
    policy_act,
    resolve_model,
    tracking_metrics,
)
from coop_envs.agents.experiments.common import (
    SEED0,
    VALIDATION,
    _active,
    _agent,
    _LargestZ,
    _mean_errors,
)
from coop_envs.agents.mismatch import MismatchConfig, PlantMismatch
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv, ResidualEnvConfig
from coop_envs.agents.train import load_train_config

from coop_envs.task import wrench_error


def calibrate(episodes: int) -> None:
    print("| action space | m | harm per decision | harm / m |")
    print("|---|---|---|---|")
    mfid = dataclasses.replace(load_train_config("residual_mfid_ppo_fallback").env, curriculum=None)
    for label, cfg in (("setpoint, all channels", ResidualEnvConfig(base="cascade_pi")),
                       ("setpoint, wall channels", ResidualEnvConfig(base="cascade_pi", setpoint_channels=("wall",))),
                       ("joint_torque", ResidualEnvConfig(base="cascade_pi", residual="joint_torque")),
                       ("residual_mfid_ppo_fallback's env", mfid),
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


def headroom(episodes: int) -> None:
    """How much the committed design's two wall channels can buy: every constant contact-phase action
    of a grid (commanded z offset, S_env factor; gated, so zero before contact) over cascade_pi_fid on
    nominal, on the training mix and on the held-out mix, per episode; the per-episode oracle (the
    grid point with the lowest CF / CF_base + IW / IW_base, i.e. a policy that knows the plant) and
    the best single constant (plant-blind), each as 1 - mean / base-mean, with the episodes split by
    where the base's episode ends; then the held-out episodes the oracle changes, one row each."""
    # The recommended agent's env over cascade_pi_fid (the base these numbers were first taken on; the L1
    # penalty does not enter the tracking errors compared here).
    cfg = dataclasses.replace(load_train_config("residual_mfid_ppo_fallback").env, base="cascade_pi_fid")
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


EXPERIMENTS = {"calibrate": calibrate, "headroom": headroom}
MODEL_EXPERIMENTS = {"mean_rms": mean_rms, "extrapolation": extrapolation, "fallback": fallback_sensitivity}
