"""Robustness of the cascade to unmodelled joint torques (``coop-envs robustness``).

Two experiments on a scenario (default ``wall_all_loops``), each episode on the nominal plant with one
thing added that the controller does not model:

- :func:`torque_margin`: a constant generalised force on one joint of one arm (MuJoCo ``qfrc_applied``,
  from the first step on, both signs); the largest magnitude the controller survives (episode not
  ended early), by bisection;
- :func:`friction_dose`: viscous friction b [N m s/rad] in every plant joint; the smallest b that ends
  an episode, by bisection;
- :func:`gain_margin`: a uniform plant motor gain g = 1 +- e on every joint; the largest e survived, by bisection.

:func:`discrete_joint_radius` is the stated method behind the robust variant's joint-space floor
(:data:`coop_envs.baselines.config.ROBUST`): the spectral radius of one joint's discrete closed loop
M qdd = -(K_p M + k) q - (K_v M + d) qd at the control rate (semi-implicit Euler, as MuJoCo integrates),
with the feedback delayed by 0, 1, 2 steps.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from coop_envs.baselines.cascade import CascadePolicy
from coop_envs.baselines.config import CascadeConfig, controller_variant, load_controller_config
from coop_envs.baselines.kernel import log_error3

from coop_envs.env import CoopImpedanceEnv
from coop_envs.params import SceneParams


@dataclass(frozen=True)
class Outcome:
    """One episode: ended early, its length [steps] and the largest internal-reference windup (the
    deviation of x_ir from x_id, max over arms and steps): rotation angle [rad] and distance [m]."""

    ended: bool
    steps: int
    windup: float
    windup_position: float


def _episode(env: CoopImpedanceEnv, config: CascadeConfig, dof: int | None, torque: float, seed: int) -> Outcome:
    policy = CascadePolicy(config.for_scene(env.scene), env.n_arms)
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    data = env.physics.data
    if dof is not None:
        data.qfrc_applied[dof] = torque
    views, n = policy.controller.views, env.n_arms
    steps, windup, windup_p = 0, 0.0, 0.0
    try:
        while True:
            obs, _, terminated, truncated, _ = env.step(policy.act(obs))
            steps += 1
            tr, tp = views["tr"], views["tp"]
            for i in range(n):
                e = log_error3(tuple(tr[2 + i].ravel()), tuple(tr[2 + n + i].ravel()))
                windup = max(windup, math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2))
                windup_p = max(windup_p, float(np.linalg.norm(tp[2 + n + i] - tp[2 + i])))
            if terminated or truncated:
                return Outcome(bool(terminated), steps, windup, windup_p)
    finally:
        data.qfrc_applied[:] = 0.0


def _bisect(survives: Callable[[float], bool], hi: float, tol: float) -> float:
    """The largest level in [0, hi] at which ``survives`` holds (to ``tol``), assuming it holds below;
    ``hi`` when it holds there."""
    if survives(hi):
        return hi
    lo = 0.0
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if survives(mid) else (lo, mid)
    return lo


def torque_margin(config: CascadeConfig, scenario: str, arm_model: str | None, arm: int, joint: int,
                  max_torque: float, tol: float, seed: int = 0) -> float:
    """The largest constant unmodelled torque [N m] on ``joint`` of ``arm`` (both signs) that ``config``
    survives on ``scenario``'s nominal plant, up to ``max_torque``, to ``tol``."""
    env = CoopImpedanceEnv(scenario=scenario, arm_model=arm_model)
    dof = int(env.physics.arm_dof[arm, joint])

    def survives(tau: float) -> bool:
        return all(not _episode(env, config, dof, s * tau, seed).ended for s in (1.0, -1.0))

    try:
        return _bisect(survives, max_torque, tol)
    finally:
        env.close()


def friction_scene(scene: SceneParams, damping: float) -> SceneParams:
    """``scene`` with viscous friction ``damping`` [N m s/rad] in every arm joint."""
    return dataclasses.replace(scene, arm=dataclasses.replace(scene.arm, joint_damping=damping))


def friction_dose(config: CascadeConfig, scenario: str, arm_model: str | None, max_damping: float, tol: float,
                  seed: int = 0) -> float:
    """The largest plant joint viscous friction [N m s/rad] (every joint) that ``config`` survives on
    ``scenario``, up to ``max_damping``, to ``tol``."""
    nominal = CoopImpedanceEnv(scenario=scenario, arm_model=arm_model).scene

    def survives(b: float) -> bool:
        env = CoopImpedanceEnv(scenario=scenario, scene=friction_scene(nominal, b))
        try:
            return not _episode(env, config, None, 0.0, seed).ended
        finally:
            env.close()

    return _bisect(survives, max_damping, tol)


def gain_margin(config: CascadeConfig, scenario: str, arm_model: str | None, max_error: float, tol: float,
                seed: int = 0) -> float:
    """The largest error e of a uniform plant motor gain (MuJoCo ``actuator_gear``: every joint of every arm applies
    g times the commanded torque) that ``config`` survives on ``scenario`` with g = 1 + e and with g = 1 - e, up to
    ``max_error`` (< 1), to ``tol``."""
    env = CoopImpedanceEnv(scenario=scenario, arm_model=arm_model)
    gear = env.physics.model.actuator_gear

    def survives(e: float) -> bool:
        for g in (1.0 + e, 1.0 - e):
            gear[:, 0] = g
            if _episode(env, config, None, 0.0, seed).ended:
                return False
        return True

    try:
        return _bisect(survives, max_error, tol)
    finally:
        env.close()


def nominal_windup(config: CascadeConfig, scenario: str, arm_model: str | None, seed: int = 0) -> Outcome:
    """One nominal episode (no added torque)."""
    env = CoopImpedanceEnv(scenario=scenario, arm_model=arm_model)
    try:
        return _episode(env, config, None, 0.0, seed)
    finally:
        env.close()


def discrete_joint_radius(inertia: float, config: CascadeConfig, delay: int, dt: float) -> float:
    """Spectral radius of one joint's discrete closed loop under the motion loop and the joint-space floor:
    M qdd = -(K_p M + k) q - (K_v M + d) qd with M = ``inertia`` [kg m^2] (the joint's diagonal of the
    model's M(q0)), K_p, K_v the motion loop's largest task-axis gains (the loop acts on a joint through
    J^-1 as on the task axes), (k, d) the floor; semi-implicit Euler at ``dt`` with the feedback ``delay``
    steps old. Below 1: stable."""
    m = config.motion
    w2 = max(m.kp) + m.joint_stiffness / inertia
    c = max(m.kv) + m.joint_damping / inertia
    n = 2 * (delay + 1)
    a = np.zeros((n, n))  # state [q_k, v_k, q_k-1, v_k-1, ...]
    a[1, 1] = 1.0
    a[1, 2 * delay] -= dt * w2
    a[1, 2 * delay + 1] -= dt * c
    a[0, 0] = 1.0
    a[0, :] += dt * a[1, :]
    for j in range(1, delay + 1):
        a[2 * j, 2 * j - 2] = a[2 * j + 1, 2 * j - 1] = 1.0
    return float(max(abs(np.linalg.eigvals(a))))


# The robust variant with one of its three options returned to the thesis's, and robust-consistent with its
# floor not made consistent (same k, d) (the ablations of ``coop-envs robustness --variant``): isolates what
# each option contributes.
ABLATIONS = ("robust-no-log", "robust-no-floor", "robust-no-bound", "robust-plain-floor")
MAX_GAIN_ERROR = 0.5  # [-], the largest motor gain error the gain margin tries (g in [0.5, 1.5])


def variant_config(base: CascadeConfig, name: str) -> CascadeConfig:
    """``base`` as a cascade variant (:data:`coop_envs.baselines.config.VARIANTS`) or one of the
    :data:`ABLATIONS`."""
    rob = controller_variant(base, "robust")
    if name not in ABLATIONS:
        return controller_variant(base, name)
    if name == "robust-no-log":
        return dataclasses.replace(rob, orientation_error=base.orientation_error)
    if name == "robust-plain-floor":
        con = controller_variant(base, "robust-consistent")
        return dataclasses.replace(con, motion=dataclasses.replace(con.motion, joint_floor_consistent="none"))
    if name == "robust-no-floor":
        return dataclasses.replace(rob, motion=base.motion)
    return dataclasses.replace(rob, internal=base.internal)


def robustness_table(variants: dict[str, CascadeConfig], scenario: str, arm_model: str | None, max_torque: float,
                     max_damping: float, tol: float, seed: int) -> dict[str, dict[str, object]]:
    """Per variant: the torque margin of every joint of every arm, the friction dose, the motor gain margin
    (:func:`gain_margin`, up to MAX_GAIN_ERROR) and the nominal episode's windup (the rows of
    ``coop-envs robustness``)."""
    from tqdm import tqdm

    env = CoopImpedanceEnv(scenario=scenario, arm_model=arm_model)
    n, nj = env.physics.arm_dof.shape
    env.close()
    out: dict[str, dict[str, object]] = {}
    for name, cfg in variants.items():
        margins = [[torque_margin(cfg, scenario, arm_model, i, j, max_torque, tol, seed) for j in range(nj)]
                   for i in tqdm(range(n), desc=f"{name}: torque margins", unit="arm")]
        nominal = nominal_windup(cfg, scenario, arm_model, seed)
        out[name] = {
            "torque_margin": margins,
            "friction_dose": friction_dose(cfg, scenario, arm_model, max_damping, tol, seed),
            "gain_margin": gain_margin(cfg, scenario, arm_model, MAX_GAIN_ERROR, tol, seed),
            "nominal_windup_rad": nominal.windup,
            "nominal_windup_m": nominal.windup_position,
            "nominal_ended": nominal.ended,
        }
    return out


def cmd_robustness(args: argparse.Namespace) -> int:
    """``coop-envs robustness``: print the table, write robustness.json."""
    import json
    from pathlib import Path

    from coop_envs.scenarios import load_scenario

    base = load_controller_config(args.controller or load_scenario(args.scenario).controller)
    variants = {v: variant_config(base, v) for v in args.variant}
    table = robustness_table(variants, args.scenario, args.arm_model, args.max_torque, args.max_damping, args.tol,
                             args.seed)
    names = list(table)
    nj = len(table[names[0]]["torque_margin"][0])  # type: ignore[index]
    print(f"largest constant unmodelled torque survived [N m] on {args.scenario} (both signs, to {args.tol}; "
          f"capped at {args.max_torque}):")
    print(f"{'':>26}  " + "  ".join(f"{v:>15}" for v in names))
    for i in range(len(table[names[0]]["torque_margin"])):  # type: ignore[arg-type]
        for j in range(nj):
            cells = "  ".join(f"{table[v]['torque_margin'][i][j]:>15.3g}" for v in names)  # type: ignore[index]
            print(f"{f'arm {i} joint {j + 1}':>26}  {cells}")
    for key, label in (("friction_dose", "friction dose [N m s/rad]"), ("gain_margin", "motor gain error, 1 +- [-]"),
                       ("nominal_windup_rad", "nominal windup [rad]"),
                       ("nominal_windup_m", "nominal windup [m]")):
        print(f"{label:>26}  " + "  ".join(f"{table[v][key]:>15.3g}" for v in names))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"scenario": args.scenario, "arm_model": args.arm_model or "philips", "max_torque": args.max_torque,
           "max_damping": args.max_damping, "tol": args.tol, "seed": args.seed, "variants": table}
    (out / "robustness.json").write_text(json.dumps(doc, indent=2))
    print(f"wrote {out / 'robustness.json'}")
    return 0
