"""Experiments that isolate why a thesis outcome differs (issue 25): each varies ONE factor from the
scenario's default and prints the outcome next to it (Markdown tables for docs/scenarios.md).

- :func:`motion_only_decay_table` (fig. 4.5): the motion-only internal force over 8 s, and its peak
  against dt at a fixed weld (the dt exponent).
- :func:`motion_only_factors_table` (fig. 4.5): the motion-only internal force's size and direction
  with the initial offset, the commanded rotation or the weld varied alone.
- :func:`wall_shortfall_table` (figs. 5.3, D.1): where the motion-only steady-state contact-force
  shortfall sits (sphere, end-effectors, welds) and how the weld stiffness sets it, at a fixed dt.
- :func:`ramp_table` (figs. 5.3, D.1, D.2, D.3, 5.5): the contact-force outcomes of each controller
  against the contact ramp's duration and, separately, its shape (which set the object-loop lag).
- :func:`grasp_axis_table` (fig. 4.5): the motion-only internal wrench against the welds' stretch:
  f_I along the grasp axis, the stick's length change, the EEs' relative rotation, with each suspected
  factor (offset, trajectory, gravity, link inertias, weld, dt) varied alone.
- :func:`settling_loops_table` (fig. D.3): critically damped against underdamped object impedance on
  seeds 0..N-1, with the motion loop's or the object loop's speed or the settling band varied alone.
- :func:`reset_table`: the v0 and v1 resets (acceleration and internal moment at t = 0).
- :func:`first_step_table` (fig. 4.8): where the peak internal moment sits, with and without the
  initial offset.

Run with ``coop-envs experiment NAME`` (``decay``, ``motion-factors``,
``wall-shortfall``, ``ramp``, ``first-step``, ``reset``, ``grasp-axis``, ``settling-loops``). Units SI;
internal force = arm 1's f_I (N) unless "max" says max over arms.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from coop_envs.baselines.cascade import CascadePolicy
from coop_envs.baselines.config import load_controller_config
from coop_envs.baselines.evaluate import metrics, rollout, settling_time
from coop_envs.baselines.experiments import Case, build, contact_ramp, desired_object_lag, run
from coop_envs.baselines.kernel import slot_id

from coop_envs.params import ArmParams
from coop_envs.scenarios import ScenarioConfig, load_scenario


def _fmt(v: float) -> str:
    return "nan" if isinstance(v, float) and math.isnan(v) else f"{v:.3g}"


def _duration(seconds: float) -> Any:
    return lambda sc: dataclasses.replace(sc, duration=seconds)


def motion_only_decay_table() -> str:
    """free_motion_motion_only (seed 0) run for 8 s: arm 1's ||f_I|| at 1, 2, 4 and 8 s; then its peak
    and settled RMS for dt = 0.5, 1, 2 ms at one fixed weld (solref 4 ms, the smallest that 2 ms allows),
    and the exponent p of peak ∝ dt^p between neighbouring dt."""
    _, r, _ = run(Case("free_motion_motion_only", scenario_edit=_duration(8.0)))
    f = np.linalg.norm(r.internal_wrench[:, :3], axis=1)
    at = {t: float(f[np.argmin(np.abs(r.time - t))]) for t in (1.0, 2.0, 4.0, 8.0)}
    lines = ["| t [s] | " + " | ".join(f"{t:g}" for t in at) + " |", "|---|" + "---|" * len(at),
             "| ‖f_I,1‖ [N] | " + " | ".join(_fmt(v) for v in at.values()) + " |", "",
             "| dt [ms] (weld solref 4 ms) | f_I peak [N] | f_I RMS, last 0.5 s [N] | exponent p (peak ∝ dt^p) |",
             "|---|---|---|---|"]
    prev = None
    for dt in (0.0005, 0.001, 0.002):
        m, _, _ = run(Case("free_motion_motion_only", dt=dt, weld_solref=0.004))
        peak = float(m["internal_force_peak"])
        p = "" if prev is None else _fmt(math.log(peak / prev[1]) / math.log(dt / prev[0]))
        lines.append(f"| {1e3 * dt:g} | {_fmt(peak)} | {_fmt(m['internal_force_rms_settled'])} | {p} |")
        prev = (dt, peak)
    return "\n".join(lines)


def _offset(position: float | None = None, rotation: float | None = None) -> Any:
    """Scenario edit: the fixed initial offset per axis (None = unchanged); the random parts off."""

    def edit(sc: ScenarioConfig) -> ScenarioConfig:
        off = dataclasses.replace(sc.initial_offset, random_position_std=0.0, random_rotvec_std=0.0)
        if position is not None:
            off = dataclasses.replace(off, position=(position,) * 3)
        if rotation is not None:
            off = dataclasses.replace(off, rotvec=(rotation,) * 3)
        return dataclasses.replace(sc, initial_offset=off)

    return edit


def _no_rotation(sc: ScenarioConfig) -> ScenarioConfig:
    return _offset()(dataclasses.replace(sc, rotation=dataclasses.replace(sc.rotation, components=())))


def _no_translation(sc: ScenarioConfig) -> ScenarioConfig:
    return _offset()(dataclasses.replace(sc, translation=()))


def motion_only_factors_table() -> str:
    """free_motion_motion_only with one factor changed (random offset parts off in every row): arm 1's
    f_I at its peak (components), the x-z share there, and μ_I peak (max over arms)."""
    cases = [
        ("fixed offset 5 mm, 0.02 rad (default, random parts off)", Case("free_motion_motion_only",
                                                                        scenario_edit=_offset())),
        ("rotation offset 0", Case("free_motion_motion_only", scenario_edit=_offset(rotation=0.0))),
        ("position offset 0", Case("free_motion_motion_only", scenario_edit=_offset(position=0.0))),
        ("no initial offset", Case("free_motion_motion_only", scenario_edit=_offset(0.0, 0.0))),
        ("no commanded rotation", Case("free_motion_motion_only", scenario_edit=_no_rotation)),
        ("no commanded translation", Case("free_motion_motion_only", scenario_edit=_no_translation)),
        ("weld solref 8 ms (4× softer)", Case("free_motion_motion_only", weld_solref=0.008, scenario_edit=_offset())),
    ]
    lines = ["| case | ‖f_I,1‖ peak [N] | f_I,1 at the peak (x, y, z) [N] | x-z share | μ_I peak [N m] |",
             "|---|---|---|---|---|"]
    for label, case in cases:
        m, r, _ = run(case)
        f = r.internal_wrench[:, :3]
        k = int(np.argmax(np.linalg.norm(f, axis=1)))
        norm = float(np.linalg.norm(f[k]))
        share = float(np.hypot(f[k, 0], f[k, 2])) / norm
        comps = ", ".join(_fmt(float(v)) for v in f[k])
        lines.append(f"| {label} | {_fmt(norm)} | {comps} | {share:.3f} | {_fmt(m['internal_moment_peak'])} |")
    return "\n".join(lines)


def _wall_route(case: Any, seed: int = 0) -> dict[str, float]:
    """Contact-force metrics of a wall case and, at its end, the z shortfalls (actual - desired, m):
    sphere centre against x_oc, end-effectors (mean over arms) against x_id, and the welds' deformation
    (object grasp site - EE grasp site, mean over arms, z)."""
    env, cfg = build(case)
    policy = CascadePolicy(cfg, env.n_arms)
    r = rollout(env, policy, seed)
    c = env.scenario.contact
    m = metrics(r, c.ramp.start if c else None)
    ph, views = env.physics, policy.controller.views
    d = ph.data
    ee = d.site_xpos[ph.arm_sites][:, 2]
    obj_sites = d.site_xpos[ph.object_sites][:, 2]
    desired = np.array([views["tp"][slot_id(i), 2] for i in range(env.n_arms)])
    return {
        **{k: float(m[k]) for k in ("contact_force_steady_state_error", "contact_force_settling_time",
                                     "contact_force_overshoot_pct", "internal_force_peak")},
        "sphere": float(ph.object_position()[2] - env.references.p[2]),
        "ee": float(np.mean(ee - desired)),
        "weld": float(np.mean(obj_sites - ee)),
    }


def wall_shortfall_table() -> str:
    """wall_motion_only, wall_motion_object and wall_motion_internal at dt = 0.25 ms (so that a 10×
    stiffer weld, solref 2/√10 ms, is allowed), the weld's stiffness varied alone; and the default
    dt = 1 ms row of each."""
    stiff = 0.002 / math.sqrt(10.0)
    rows = [
        ("motion only, dt 1 ms, weld solref 2 ms (default)", Case("wall_motion_only")),
        ("motion only, dt 0.25 ms, weld solref 2 ms", Case("wall_motion_only", dt=0.00025)),
        (f"motion only, dt 0.25 ms, weld solref {1e3 * stiff:.3g} ms (10× stiffer)",
         Case("wall_motion_only", dt=0.00025, weld_solref=stiff)),
        ("motion + object, dt 1 ms (default)", Case("wall_motion_object")),
        ("motion + object, dt 0.25 ms, weld solref 2 ms", Case("wall_motion_object", dt=0.00025)),
        (f"motion + object, dt 0.25 ms, weld solref {1e3 * stiff:.3g} ms (10× stiffer)",
         Case("wall_motion_object", dt=0.00025, weld_solref=stiff)),
        ("motion + internal, dt 1 ms (default)", Case("wall_motion_internal")),
        ("motion + internal, dt 0.25 ms, weld solref 2 ms", Case("wall_motion_internal", dt=0.00025)),
        (f"motion + internal, dt 0.25 ms, weld solref {1e3 * stiff:.3g} ms (10× stiffer)",
         Case("wall_motion_internal", dt=0.00025, weld_solref=stiff)),
    ]
    lines = ["| case | f_ext steady-state error [N] | 2% settling [s] | overshoot [%] | sphere z − z_oc [µm] | "
             "EE z − z_id (mean) [µm] | weld deformation z (mean) [µm] |", "|---|---|---|---|---|---|---|"]
    for label, case in rows:
        w = _wall_route(case)
        lines.append(
            f"| {label} | {_fmt(w['contact_force_steady_state_error'])} | {_fmt(w['contact_force_settling_time'])} | "
            f"{_fmt(w['contact_force_overshoot_pct'])} | {1e6 * w['sphere']:.3g} | {1e6 * w['ee']:.3g} | "
            f"{1e6 * w['weld']:.3g} |"
        )
    return "\n".join(lines)


RAMP_CONTROLLERS = ("motion_only", "motion_internal", "motion_object", "all_loops", "all_loops_underdamped")


RAMPS = (("linear", 0.005), ("linear", 0.05), ("min_jerk", 0.05))


def ramp_table() -> str:
    """wall_all_loops with each controller and each contact ramp: the duration varied alone (linear 5 ->
    50 ms), then the shape alone (linear -> min-jerk at 50 ms): overshoot, 2% settling, steady-state
    error and the same-instant lag max |z_oc - z_od| over 0.5-0.8 s."""
    lines = ["| contact ramp | controller | overshoot [%] | 2% settling [s] | steady-state error [N] | "
             "max z_oc − z_od, 0.5–0.8 s [mm] |", "|---|---|---|---|---|---|"]
    for shape, duration in RAMPS:
        for ctrl in RAMP_CONTROLLERS:
            case = Case("wall_all_loops", ctrl, scenario_edit=contact_ramp(shape, duration))
            m, _, _ = run(case)
            lag = desired_object_lag(case) if load_controller_config(ctrl).object.enabled else 0.0
            lines.append(f"| {shape.replace('_', '-')} {1e3 * duration:g} ms | `{ctrl}` | "
                         f"{_fmt(m['contact_force_overshoot_pct'])} | {_fmt(m['contact_force_settling_time'])} | "
                         f"{_fmt(m['contact_force_steady_state_error'])} | {1e3 * lag:.3g} |")
    return "\n".join(lines)


def first_step_table() -> str:
    """free_motion_internal and free_motion_stiff (seed 0): the peak internal moment (max over arms), its
    step, and the peak after the first 10 ms, with the scenario's initial offset and without it (the
    initial offset varied alone)."""
    lines = ["| scenario | initial offset | μ_I peak [N m] | at t [ms] | μ_I peak, t ≥ 10 ms [N m] |",
             "|---|---|---|---|---|"]
    for name in ("free_motion_internal", "free_motion_stiff"):
        for label, edit in (("5 mm, 0.02 rad + random (default)", None), ("none", _offset(0.0, 0.0))):
            _, r, _ = run(Case(name, scenario_edit=edit))
            mu = np.linalg.norm(r.internal_wrench.reshape(len(r.time), -1, 6)[:, :, 3:], axis=2).max(axis=1)
            k = int(np.argmax(mu))
            late = float(mu[r.time >= 0.01].max())
            lines.append(f"| `{name}` | {label} | {_fmt(float(mu[k]))} | {1e3 * r.time[k]:.3g} | {_fmt(late)} |")
    return "\n".join(lines)


def reset_table() -> str:
    """free_motion_internal (seed 0) with the v0 and the v1 reset: the largest acceleration at t = 0, the
    internal moment (max over arms) at t = 0 and after the cascade's first step, and the settle's cost."""
    import time

    from coop_envs.env import CoopImpedanceEnv

    lines = ["| reset | max abs q_dd at t = 0 [m/s², rad/s²] | object acceleration at t = 0 [m/s²] | "
             "μ_I at t = 0 [N m] | μ_I after step 1 [N m] | reset CPU time [ms] |", "|---|---|---|---|---|---|"]
    for label, rest in (("v0 (`rest_reset=False`)", False), ("v1 (default)", True)):
        env = CoopImpedanceEnv(scenario="free_motion_internal", rest_reset=rest)
        env.reset(seed=0)  # the first reset builds the compiled core's tables
        t0 = time.thread_time()
        obs, info = env.reset(seed=0)
        cpu = time.thread_time() - t0
        d, ph = env.physics.data, env.physics
        acc = (float(np.abs(d.qacc).max()), float(np.linalg.norm(d.qacc[ph.object_dof][:3])))
        mu0 = float(np.linalg.norm(info["internal_wrench"].reshape(-1, 6)[:, 3:], axis=1).max())
        policy = CascadePolicy(load_controller_config("motion_internal"), env.n_arms)
        _, _, _, _, info = env.step(policy.act(obs))
        mu1 = float(np.linalg.norm(info["internal_wrench"].reshape(-1, 6)[:, 3:], axis=1).max())
        lines.append(f"| {label} | {_fmt(acc[0])} | {_fmt(acc[1])} | {_fmt(mu0)} | {_fmt(mu1)} | {1e3 * cpu:.3g} |")
    return "\n".join(lines)


def _weld_series(case: Case, seed: int = 0) -> dict[str, np.ndarray]:
    """After every step of a Gym loop: arm 1's internal wrench (T, 6), the EE stick's length change
    L(t) - L(t_1) (T,) and unit vector (T, 3) from EE 2 to EE 1, and the EEs' relative rotation since
    t_1 = dt, the first step (T, 3, world axes: the rotation vector of R_1(t_1)^T R_2(t_1) ->
    R_1(t)^T R_2(t), rotated by R_1(t))."""
    from coop_envs.geometry import matrix_to_rotvec

    env, cfg = build(case)
    policy = CascadePolicy(cfg, env.n_arms)
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    ph = env.physics
    rows: dict[str, list[np.ndarray]] = {"wrench": [], "stretch": [], "axis": [], "twist": []}
    rel0 = length0 = None
    while True:
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        p, r = ph.data.site_xpos[ph.arm_sites], ph.data.site_xmat[ph.arm_sites].reshape(-1, 3, 3)
        d = p[0] - p[1]
        length, rel = float(np.linalg.norm(d)), r[0].T @ r[1]
        if rel0 is None:
            rel0, length0 = rel.copy(), length
        rows["wrench"].append(info["internal_wrench"][:6].copy())
        rows["stretch"].append(np.array(length - length0))
        rows["axis"].append(d / length)
        rows["twist"].append(r[0] @ matrix_to_rotvec(rel0.T @ rel))
        if terminated or truncated:
            return {k: np.array(v) for k, v in rows.items()}


def _r2(y: np.ndarray, x: np.ndarray) -> tuple[float, np.ndarray]:
    """Least-squares fit y ≈ x @ k ((T, m) on (T, n)): R² over all components and k (n, m)."""
    k = np.linalg.lstsq(x, y, rcond=None)[0]
    res = y - x @ k
    return 1.0 - float((res**2).sum() / ((y - y.mean(axis=0)) ** 2).sum()), k


def grasp_axis_table() -> str:
    """free_motion_motion_only (seed 0, random offset parts off) with one factor varied per row: arm 1's
    f_I at its peak, its share along the grasp axis (EE 2 -> EE 1), its largest part across the axis and
    its largest x component; R² and slope of f_I ≈ k_f ΔL u (ΔL the stick's length change, u its unit
    vector); μ_I,1 peak, its x component, and R² of μ_I,1 ≈ K δ (δ the EEs' relative rotation, K 3×3)."""
    base = "free_motion_motion_only"
    light = ArmParams().scaled(0.1)
    cases = [
        ("fixed offset 5 mm, 0.02 rad (default, random parts off)", Case(base, scenario_edit=_offset())),
        ("no initial offset", Case(base, scenario_edit=_offset(0.0, 0.0))),
        ("translation only (no commanded rotation, no rotation offset)",
         Case(base, scenario_edit=lambda sc: _offset(rotation=0.0)(_no_rotation(sc)))),
        ("gravity 0 (plant and model)", Case(base, model=(("gravity", (0.0, 0.0, 0.0)),), scenario_edit=_offset())),
        ("link masses and inertias ×0.1 (plant and model)",
         Case(base, model=(("arm", light),), scenario_edit=_offset())),
        ("bases at y = ±0.25 m (plant and model; thesis ±0.21)",
         Case(base, model=(("base_positions", ((0.0, 0.25, 0.0), (0.0, -0.25, 0.0))),), scenario_edit=_offset())),
        ("weld solref 8 ms (16× softer)", Case(base, weld_solref=0.008, scenario_edit=_offset())),
        ("dt 0.5 ms", Case(base, dt=0.0005, scenario_edit=_offset())),
        ("dt 0.5 ms, weld solref 1 ms (4× stiffer)", Case(base, dt=0.0005, weld_solref=0.001, scenario_edit=_offset())),
        ("dt 0.25 ms, weld solref 0.5 ms (16× stiffer)",
         Case(base, dt=0.00025, weld_solref=0.0005, scenario_edit=_offset())),
    ]
    lines = ["| case | ‖f_I,1‖ peak [N] | share along the grasp axis | max across the axis [N] | max abs f_I,1x [N] | "
             "R² of f_I ≈ k_f ΔL u | k_f [N/µm] | max abs ΔL [µm] | μ_I,1 peak [N m] | max abs μ_I,1x [N m] | "
             "R² of μ_I ≈ K δ |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for label, case in cases:
        s = _weld_series(case)
        f, mu, u = s["wrench"][:, :3], s["wrench"][:, 3:], s["axis"]
        norm = np.linalg.norm(f, axis=1)
        k = int(np.argmax(norm))
        along = np.einsum("ij,ij->i", f, u)
        across = float(np.linalg.norm(f - along[:, None] * u, axis=1).max())
        r2f, kf = _r2(f.ravel()[:, None], (s["stretch"][:, None] * u).ravel()[:, None])
        r2m, _ = _r2(mu, s["twist"])
        lines.append(
            f"| {label} | {_fmt(float(norm[k]))} | {abs(along[k]) / norm[k]:.4f} | {_fmt(across)} | "
            f"{_fmt(float(np.abs(f[:, 0]).max()))} | {r2f:.4f} | {_fmt(float(kf[0, 0]) * 1e-6)} | "
            f"{_fmt(1e6 * float(np.abs(s['stretch']).max()))} | {_fmt(float(np.linalg.norm(mu, axis=1).max()))} | "
            f"{_fmt(float(np.abs(mu[:, 0]).max()))} | {r2m:.4f} |")
    return "\n".join(lines)


def _object_pairs() -> list[tuple[str, dict[str, Any], tuple[tuple[str, Any], ...], tuple[tuple[str, Any], ...]]]:
    """(label, Case fields common to both, object overrides critical, underdamped) per row."""
    crit = load_controller_config("all_loops").object
    under = load_controller_config("all_loops_underdamped").object

    def slower(o: Any) -> tuple[tuple[str, Any], ...]:  # natural frequency / 4, damping ratio kept
        return (("stiffness_net", tuple(v / 16 for v in o.stiffness_net)),
                ("damping_net", tuple(v / 4 for v in o.damping_net)))

    faster = {"motion": (("kp", (1600.0,) * 6), ("kv", (48.0,) * 6))}
    return [
        ("default (motion loop K_p 100, K_v 12: 1.6 Hz, ζ 0.6; object loop 5 Hz)", {}, (), ()),
        ("motion loop 4× faster (K_p 1600, K_v 48)", faster, (), ()),
        ("object loop 4× slower (S_o − S_env ÷16, B_o − B_env ÷4)", {}, slower(crit), slower(under)),
    ]


def settling_loops_table(seeds: int = 5) -> str:
    """wall_all_loops on seeds 0..seeds-1, critically damped (``all_loops``) against underdamped
    (``all_loops_underdamped``) object impedance, per row one factor varied for both: the contact
    force's 2% and 1% settling (median over seeds), its overshoot, and on how many seeds the underdamped
    one settles later / overshoots more; last, the motion loop's damping halved (K_v 12 -> 6) with the
    critically damped object loop."""
    lines = ["| case | 2% settling, critical / underdamped [s] | underdamped settles later (2%) | "
             "1% settling [s] | underdamped settles later (1%) | overshoot [%] | underdamped overshoots more |",
             "|---|---|---|---|---|---|---|"]

    contact = load_scenario("wall_all_loops").contact
    assert contact is not None
    start = contact.ramp.start

    def measure(case: Case, seed: int) -> tuple[float, float, float]:
        m, r, _ = run(case, seed)
        f, target = r.contact_force[:, 2], float(r.contact_force_commanded[-1, 2])
        s1 = settling_time(r.time, f, target, start, 0.01)
        return (_inf(float(m["contact_force_settling_time"])), _inf(s1), float(m["contact_force_overshoot_pct"]))

    for label, common, obj_c, obj_u in _object_pairs():
        a = np.array([measure(Case("wall_all_loops", "all_loops", object=obj_c, **common), s) for s in range(seeds)])
        b = np.array([measure(Case("wall_all_loops", "all_loops_underdamped", object=obj_u, **common), s)
                      for s in range(seeds)])
        med_a, med_b = np.median(a, axis=0), np.median(b, axis=0)
        later = [int((b[:, j] > a[:, j]).sum()) for j in range(3)]
        lines.append(f"| {label} | {_fmt(med_a[0])} / {_fmt(med_b[0])} | {later[0]}/{seeds} | "
                     f"{_fmt(med_a[1])} / {_fmt(med_b[1])} | {later[1]}/{seeds} | "
                     f"{_fmt(med_a[2])} / {_fmt(med_b[2])} | {later[2]}/{seeds} |")
    half = np.array([measure(Case("wall_all_loops", "all_loops", motion=(("kv", (6.0,) * 6),)), s)
                     for s in range(seeds)])
    med = np.median(half, axis=0)
    lines.append(f"| motion loop K_v 12 → 6 (ζ 0.3), critically damped object loop | {_fmt(med[0])} | | "
                 f"{_fmt(med[1])} | | {_fmt(med[2])} | |")
    return "\n".join(lines)


def _inf(t: float) -> float:
    """A settling time with NaN (never settles) as inf, so that it orders and its median is defined."""
    return math.inf if math.isnan(t) else t


# The experiments of this module (``coop-envs experiment NAME``): name -> its table function.
ISOLATION = {"decay": motion_only_decay_table, "motion-factors": motion_only_factors_table,
             "wall-shortfall": wall_shortfall_table, "ramp": ramp_table, "first-step": first_step_table,
             "reset": reset_table, "grasp-axis": grasp_axis_table, "settling-loops": settling_loops_table}
