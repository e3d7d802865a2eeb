"""Experiments behind the README's explanations of the cascade's behaviour (issue 10).

Each experiment varies the suspected cause and prints a Markdown table; run one with
``python -m coop_envs.baselines.experiments NAME`` (``--help`` lists them):

- ``results DIR``: the metrics table of ``coop-envs evaluate --out DIR/SCENARIO`` runs.
- ``internal-frame``: ``free_motion_internal`` without the filter, for each ``internal.frame``,
  with the filter, with a smaller dt, a softer weld and D_i scaled: the period-2 (Nyquist)
  oscillation of the world-frozen form, and the band of eig(Lambda_i(q) D_i^-1) along the run.
- ``eigen-band``: that band along every thesis scenario's closed loop, for each frame law.
- ``motion-only``: the motion-only internal force against dt, weld stiffness and initial rotation offset.
- ``orderings``: the wall scenarios' contact-force metrics with each contact ramp (linear 5 ms,
  min-jerk 5 and 50 ms), the lag of x_od behind x_oc, and which thesis orderings (figs. 5.5, D.2,
  D.3) hold.
- ``measured-form``: the object impedance's measured-force form (positive feedback of gain
  S_env/S_o, varied through S_o - S_env) against the model and corrected forms.
- ``decay``, ``motion-factors``, ``wall-shortfall``, ``ramp``, ``first-step``, ``reset``, ``grasp-axis``,
  ``settling-loops``: the experiments of
  :mod:`coop_envs.baselines.isolation` (one factor varied per row; docs/scenarios.md; run through
  ``coop-envs experiment NAME``).
- ``thesis-outcomes --seeds N [--out PATH]``: which thesis statements hold, on how many of seeds
  0..N-1 (:mod:`coop_envs.baselines.thesis_outcomes`; the page docs/thesis_outcomes.md).

Conventions: SI units; the internal force is max over arms of ||f_I,i|| (N); eigenvalues are those
of Lambda_i(q) D_i^-1 with Lambda_i = (J M^-1 J^T)^-1 (T4.14) of the nominal arm model.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from coop_envs.baselines.cascade import CascadePolicy
from coop_envs.baselines.config import CascadeConfig, load_controller_config
from coop_envs.baselines.evaluate import Rollout, metrics, rollout
from coop_envs.baselines.kernel import SLOT_OD
from coop_envs.baselines.thesis_outcomes import outcomes_markdown

from coop_envs.arm_model import ArmModel
from coop_envs.config import replace_nested
from coop_envs.env import CoopImpedanceEnv
from coop_envs.scenarios import ScenarioConfig, load_scenario

THESIS_SCENARIOS = (
    "free_motion_motion_only",
    "free_motion_internal",
    "free_motion_gains_x10",
    "free_motion_stiff",
    "compression_2n",
    "disturbance",
    "wall_motion_only",
    "wall_motion_internal",
    "wall_motion_object",
    "wall_all_loops",
    "wall_underdamped",
)


@dataclass(frozen=True)
class Case:
    """One closed-loop run: a scenario and controller with overrides (None = unchanged).

    dt [s] sets both the physics step and the control period; weld_solref [s] the welds' time
    constant; motion / internal / object: fields of the controller's motion / internal / object loop to
    replace;
    model: fields replaced alike in the plant's scene and the controller's model (``gravity``,
    ``arm``, ``base_positions``: nested mappings as ``scene_overrides``), so that the two still match;
    scenario_edit: a function of the ScenarioConfig returning the edited one.
    """

    scenario: str
    controller: str | None = None
    dt: float | None = None
    weld_solref: float | None = None
    motion: tuple[tuple[str, Any], ...] = ()
    internal: tuple[tuple[str, Any], ...] = ()
    object: tuple[tuple[str, Any], ...] = ()
    model: tuple[tuple[str, Any], ...] = ()
    scenario_edit: Any = None


def build(case: Case) -> tuple[CoopImpedanceEnv, CascadeConfig]:
    """The env and the controller config of a case."""
    sc: ScenarioConfig = load_scenario(case.scenario)
    if case.scenario_edit is not None:
        sc = case.scenario_edit(sc)
    overrides: dict[str, Any] = dict(case.model)
    if case.dt is not None:
        overrides["timestep"] = case.dt
    if case.weld_solref is not None:
        overrides["weld"] = {"solref": (case.weld_solref, 1.0)}
    env = CoopImpedanceEnv(scenario=sc, scene_overrides=overrides)
    cfg = replace_nested(load_controller_config(case.controller or sc.controller), dict(case.model), "model")
    cfg = dataclasses.replace(
        cfg,
        timestep=env.dt,
        motion=dataclasses.replace(cfg.motion, **dict(case.motion)),
        internal=dataclasses.replace(cfg.internal, **dict(case.internal)),
        object=dataclasses.replace(cfg.object, **dict(case.object)),
    )
    return env, cfg


def run(case: Case, seed: int = 0, record_q: bool = False) -> tuple[dict[str, Any], Rollout, np.ndarray]:
    """Metrics, rollout and (with ``record_q``) the joint angles q (T, n, 6) the controller saw at every
    step, else an empty (0, n, 6) array.

    Recording q steps through the Gym API (the fused rollout calls ``policy.act`` once, for the first
    action only); both paths give the same series.
    """
    env, cfg = build(case)
    policy = CascadePolicy(cfg, env.n_arms)
    qs: list[np.ndarray] = []
    target: Any = env
    if record_q:
        lay = env.obs_layout
        inner = policy.act

        def act(obs: np.ndarray) -> np.ndarray:
            qs.append(lay.get(obs, "q").astype(float).reshape(env.n_arms, 6))
            return inner(obs)

        policy.act = act  # type: ignore[method-assign]
        target = gym.Wrapper(env)  # not the bare env: rollout steps through the Gym API
    r = rollout(target, policy, seed)
    c = env.scenario.contact
    q = np.array(qs) if qs else np.zeros((0, env.n_arms, 6))
    return metrics(r, c.ramp.start if c else None), r, q


def eigen_band(
    q: np.ndarray, frame: str, env: CoopImpedanceEnv | None = None, scale: float = 1.0
) -> tuple[float, float]:
    """Min and max over steps and arms of eig(Lambda_i(q) D_i^-1) for the frame law of D_i.

    q: (T, n, 6) joint angles; D_i0 = scale Lambda_i(q_0); "world": D_i = D_i0; "hand": D_i = T D_i0 T^T,
    T = blkdiag(R_i R_i0^T, R_i R_i0^T); "retune": D_i = Lambda_i(q) (eigenvalues 1).
    """
    env = env or CoopImpedanceEnv()
    sc = env.scene
    arms = [ArmModel(sc.arm, np.array(b), np.array(sc.gravity)) for b in sc.base_positions]
    lo, hi = math.inf, -math.inf
    t = np.zeros((6, 6))
    for i, arm in enumerate(arms):
        d0 = scale * arm.ee_inertia(q[0, i])
        r0 = arm.forward(q[0, i])[1]
        for qk in q[:, i]:
            lam = arm.ee_inertia(qk)
            if frame == "world":
                d = d0
            elif frame == "hand":
                t[:3, :3] = t[3:, 3:] = arm.forward(qk)[1] @ r0.T
                d = t @ d0 @ t.T
            else:
                d = scale * lam
            ev = np.linalg.eigvals(lam @ np.linalg.inv(d)).real
            lo, hi = min(lo, float(ev.min())), max(hi, float(ev.max()))
    return lo, hi


def nyquist_amplitude(x: np.ndarray, window: int = 20) -> float:
    """Largest amplitude of the period-2 component (-1)^k of x over sliding windows (x's units)."""
    alt = x * (-1.0) ** np.arange(len(x))
    kernel = np.ones(window) / window
    return float(np.abs(np.convolve(alt, kernel, mode="valid")).max())


def dominant_frequency(x: np.ndarray, dt: float) -> float:
    """Frequency [Hz] of the largest non-DC FFT bin of x (mean removed)."""
    spec = np.abs(np.fft.rfft(x - x.mean()))
    freqs = np.fft.rfftfreq(len(x), dt)
    return float(freqs[1:][np.argmax(spec[1:])])


def _fmt(v: float) -> str:
    return "nan" if isinstance(v, float) and math.isnan(v) else f"{v:.3g}"


# --- tables ------------------------------------------------------------------------------------
RESULT_COLUMNS = (
    ("internal_force_peak", "f_I peak [N]"),
    ("internal_moment_peak", "μ_I peak [N m]"),
    ("internal_force_rms_settled", "f_I RMS, settled [N]"),
    ("internal_force_error_final", "f_I error, final [N]"),
    ("position_error_final", "pos. error, final [m]"),
    ("rotation_error_final", "rot. error, final [rad]"),
    ("contact_force_overshoot_pct", "f_ext overshoot [%]"),
    ("contact_force_settling_time", "f_ext 2% settling [s]"),
    ("contact_force_steady_state_error", "f_ext steady-state error [N]"),
    ("peak_torque", "peak τ [N m]"),
    ("grasp_drift_max_position", "max drift [m]"),
    ("grasp_drift_max_rotation", "max drift [rad]"),
)


def results_table(root: Path) -> str:
    """The README's results table from ``coop-envs evaluate --out ROOT/SCENARIO`` outputs."""
    lines = ["| scenario | controller | " + " | ".join(h for _, h in RESULT_COLUMNS) + " |",
             "|---|---|" + "---|" * len(RESULT_COLUMNS)]
    for name in THESIS_SCENARIOS:
        path = root / name / "metrics.json"
        if not path.exists():
            continue
        doc = json.loads(path.read_text())
        cells = [_fmt(float(doc["metrics"][k])) for k, _ in RESULT_COLUMNS]
        lines.append(f"| `{name}` | `{doc['controller']}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def internal_frame_table() -> str:
    """free_motion_internal (motion + internal loop) without the filter, varying the frame law of
    D_i, S_i, B_i, the filter, dt, the weld's time constant and the scale of D_i."""
    base = "free_motion_internal"
    cases: list[tuple[str, Case]] = [
        ("hand, no filter (default)", Case(base)),
        ("retune, no filter", Case(base, internal=(("frame", "retune"),))),
        ("world, no filter", Case(base, internal=(("frame", "world"),))),
        ("world, 100 Hz filter", Case(base, internal=(("frame", "world"), ("filter_hz", 100.0)))),
        ("world, no filter, dt 0.5 ms", Case(base, dt=0.0005, internal=(("frame", "world"),))),
        ("world, no filter, weld solref 4 ms", Case(base, weld_solref=0.004, internal=(("frame", "world"),))),
        ("world, no filter, weld solref 8 ms", Case(base, weld_solref=0.008, internal=(("frame", "world"),))),
        ("world, no filter, D_i S_i B_i ×1.5", Case(base, internal=(("frame", "world"), ("scale", 1.5)))),
        ("world, no filter, D_i S_i B_i ×0.8", Case(base, internal=(("frame", "world"), ("scale", 0.8)))),
        ("hand, no filter, dt 0.5 ms", Case(base, dt=0.0005)),
        ("hand, no filter, dt 2 ms (weld solref 4 ms = 2 dt)", Case(base, dt=0.002, weld_solref=0.004)),
    ]
    lines = ["| case | f_I peak [N] | f_I RMS, last 0.5 s [N] | period-2 amplitude of f_I,y [N] | "
             "dominant freq. of f_I,y [Hz] | eig(Λ_i D_i⁻¹) band | terminated |",
             "|---|---|---|---|---|---|---|"]
    env = CoopImpedanceEnv()
    for label, case in cases:
        m, r, q = run(case, record_q=True)
        ic = dict(case.internal)
        lo, hi = eigen_band(q, ic.get("frame", "hand"), env, ic.get("scale", 1.0))
        fy = r.internal_wrench[:, 1]
        dt = float(r.time[1] - r.time[0])
        lines.append(
            f"| {label} | {_fmt(m['internal_force_peak'])} | {_fmt(m['internal_force_rms_settled'])} | "
            f"{_fmt(nyquist_amplitude(fy))} | {_fmt(dominant_frequency(fy[len(fy) // 3:], dt))} | "
            f"{lo:.3g}–{hi:.3g} | {bool(m['terminated'])} |"
        )
    return "\n".join(lines)


def eigen_band_table(scenarios: Sequence[str] = THESIS_SCENARIOS) -> str:
    """eig(Lambda_i(q) D_i^-1) along each scenario's closed loop (its own controller, hand frame)."""
    lines = ["| scenario | world-frozen D_i | hand-frame D_i (default) |", "|---|---|---|"]
    env = CoopImpedanceEnv()
    for name in scenarios:
        _, _, q = run(Case(name), record_q=True)
        w, h = eigen_band(q, "world", env), eigen_band(q, "hand", env)
        lines.append(f"| `{name}` | {w[0]:.3g}–{w[1]:.3g} | {h[0]:.3g}–{h[1]:.3g} |")
    return "\n".join(lines)


def _offset(rot: float, random: bool = False) -> Any:
    """Scenario edit: fixed rotation offset ``rot`` (rad per axis); random parts off unless ``random``."""

    def edit(sc: ScenarioConfig) -> ScenarioConfig:
        off = dataclasses.replace(sc.initial_offset, rotvec=(rot, rot, rot))
        if not random:
            off = dataclasses.replace(off, random_position_std=0.0, random_rotvec_std=0.0)
        return dataclasses.replace(sc, initial_offset=off)

    return edit


def motion_only_cases() -> list[tuple[str, Case]]:
    """free_motion_motion_only varying dt, the weld's time constant and the initial rotation offset
    (random offset parts off; position offset 5 mm per axis)."""
    base = "free_motion_motion_only"
    cases = [
        ("dt 2 ms (weld solref 4 ms = 2 dt)", Case(base, dt=0.002, weld_solref=0.004, scenario_edit=_offset(0.02))),
        ("dt 1 ms (default)", Case(base, scenario_edit=_offset(0.02))),
        ("dt 0.5 ms", Case(base, dt=0.0005, scenario_edit=_offset(0.02))),
        ("weld solref 4 ms", Case(base, weld_solref=0.004, scenario_edit=_offset(0.02))),
        ("weld solref 8 ms", Case(base, weld_solref=0.008, scenario_edit=_offset(0.02))),
    ]
    cases += [(f"rotation offset {r:g} rad", Case(base, scenario_edit=_offset(r))) for r in (0.0, 0.005, 0.01)]
    return cases


def motion_only_table() -> str:
    """The motion-only internal force's sensitivity to dt, weld stiffness and initial rotation offset."""
    lines = ["| case | f_I peak [N] | f_I RMS, last 0.5 s [N] | share of f_I,y at the peak | μ_I peak [N m] |",
             "|---|---|---|---|---|"]
    for label, case in motion_only_cases():
        m, r, _ = run(case)
        f = r.internal_wrench.reshape(len(r.time), -1, 6)[:, 0, :3]
        k = int(np.argmax(np.linalg.norm(f, axis=1)))
        share = abs(f[k, 1]) / float(np.linalg.norm(f[k]))
        lines.append(f"| {label} | {_fmt(m['internal_force_peak'])} | {_fmt(m['internal_force_rms_settled'])} | "
                     f"{share:.3f} | {_fmt(m['internal_moment_peak'])} |")
    return "\n".join(lines)


def contact_ramp(shape: str, duration: float) -> Any:
    """Scenario edit: the contact-force ramp's shape ("linear" or "min_jerk") and duration [s]."""

    def edit(sc: ScenarioConfig) -> ScenarioConfig:
        c = sc.contact
        assert c is not None
        ramp = dataclasses.replace(c.ramp, shape=shape, duration=duration)
        return dataclasses.replace(sc, contact=dataclasses.replace(c, ramp=ramp))

    return edit


RAMPS = (("linear", 0.005), ("min_jerk", 0.005), ("min_jerk", 0.05))


# Thesis claims about the wall scenarios' contact force (figs. 5.3-5.5, D.1-D.3), as (label,
# predicate over {controller: metrics}); "settles" = 2% settling time (NaN = never).
def _settle(m: dict[str, Any]) -> float:
    t = float(m["contact_force_settling_time"])
    return math.inf if math.isnan(t) else t


ORDERING_CONTROLLERS = ("motion_only", "motion_internal", "motion_object", "all_loops", "all_loops_underdamped")
ORDERINGS: tuple[tuple[str, Any], ...] = (
    ("5.5: all loops settle faster than motion only", lambda m: _settle(m["all_loops"]) < _settle(m["motion_only"])),
    ("5.5: all loops settle faster than motion + internal",
     lambda m: _settle(m["all_loops"]) < _settle(m["motion_internal"])),
    ("5.5: all loops overshoot less than motion only",
     lambda m: m["all_loops"]["contact_force_overshoot_pct"] < m["motion_only"]["contact_force_overshoot_pct"]),
    ("5.5: all loops overshoot less than motion + internal",
     lambda m: m["all_loops"]["contact_force_overshoot_pct"] < m["motion_internal"]["contact_force_overshoot_pct"]),
    ("5.3/D.1: motion + internal overshoots less than motion only",
     lambda m: m["motion_internal"]["contact_force_overshoot_pct"] < m["motion_only"]["contact_force_overshoot_pct"]),
    ("D.2: motion + object settles faster than motion only",
     lambda m: _settle(m["motion_object"]) < _settle(m["motion_only"])),
    ("D.2: motion + object settles faster than motion + internal",
     lambda m: _settle(m["motion_object"]) < _settle(m["motion_internal"])),
    ("D.3: underdamped object impedance settles later than critically damped",
     lambda m: _settle(m["all_loops_underdamped"]) > _settle(m["all_loops"])),
)


def desired_object_lag(case: Case, window: tuple[float, float] = (0.5, 0.8), seed: int = 0) -> float:
    """max |z_oc(t_k) - z_od(t_k)| [m] over t_k in ``window`` (s): how far the object impedance's x_od
    lags its command, both at the observation's instant t_k.

    The controller's step at t_k ends by integrating x_od to t_k+1, so x_od(t_k) is read before the
    step's ``act`` (from the second step on; at the first, x_od = x_oc by initialisation).
    """
    env, cfg = build(case)
    policy = CascadePolicy(cfg, env.n_arms)
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    od = policy.controller.views["tp"][SLOT_OD]
    lag = 0.0
    first = True
    while True:
        t = float(env.physics.time)
        if not first and window[0] <= t <= window[1]:
            lag = max(lag, abs(float(env.references.p[2] - od[2])))
        first = False
        obs, _, terminated, truncated, _ = env.step(policy.act(obs))
        if terminated or truncated:
            return lag


def orderings_table() -> tuple[str, str]:
    """The wall scenarios' contact-force metrics for each ramp shape, and which thesis orderings hold."""
    metrics_rows = ["| ramp | controller | overshoot [%] | 2% settling [s] | steady-state error [N] | "
                    "max z_oc − z_od, 0.5–0.8 s [mm] | peak τ [N m] |", "|---|---|---|---|---|---|---|"]
    holds: dict[str, list[bool]] = {label: [] for label, _ in ORDERINGS}
    for shape, duration in RAMPS:
        m: dict[str, dict[str, Any]] = {}
        for ctrl in ORDERING_CONTROLLERS:
            case = Case("wall_all_loops", ctrl, scenario_edit=contact_ramp(shape, duration))
            m[ctrl], _, _ = run(case)
            lag = desired_object_lag(case) if load_controller_config(ctrl).object.enabled else 0.0
            metrics_rows.append(
                f"| {shape} {1e3 * duration:g} ms | `{ctrl}` | {_fmt(m[ctrl]['contact_force_overshoot_pct'])} | "
                f"{_fmt(m[ctrl]['contact_force_settling_time'])} | "
                f"{_fmt(m[ctrl]['contact_force_steady_state_error'])} | {1e3 * lag:.3g} | "
                f"{_fmt(m[ctrl]['peak_torque'])} |"
            )
        for label, pred in ORDERINGS:
            holds[label].append(bool(pred(m)))
    ramps = " | ".join(f"ours, {s.replace('_', '-')} {1e3 * d:g} ms ramp" for s, d in RAMPS)
    order_rows = [f"| thesis ordering | thesis | {ramps} |", "|---|---|" + "---|" * len(RAMPS)]
    for label, flags in holds.items():
        order_rows.append(f"| {label} | holds | " + " | ".join("holds" if f else "fails" for f in flags) + " |")
    return "\n".join(metrics_rows), "\n".join(order_rows)


def measured_form_table(duration: float = 4.0) -> str:
    """The object impedance's contact-force forms on wall_all_loops (``duration`` s): the measured form's
    positive-feedback loop gain S_env/S_o varied through S_o - S_env, against the model and corrected forms."""
    longer = functools.partial(_with_duration, duration=duration)
    nominal = CascadeConfig().object.stiffness_net
    cases = [
        ("model", (("form", "model"),)),
        ("corrected (k_c 0.02 1/s, c_max 0.01 N)", (("form", "corrected"),)),
        ("measured", (("form", "measured"),)),
        ("measured, S_o − S_env ×10", (("form", "measured"), ("stiffness_net", tuple(10 * s for s in nominal)))),
        ("measured, S_o − S_env ×100", (("form", "measured"), ("stiffness_net", tuple(100 * s for s in nominal)))),
    ]
    lines = ["| form | force feedback (gain S_env/S_o) | error amplification 1/(1 − gain) | "
             "f_ext after 1 s: min / mean / max [N] | dominant freq. [Hz] | contact lost [% of time after 1 s] | "
             "2% settling [s] | steady-state error [N] |",
             "|---|---|---|---|---|---|---|---|"]
    s_env = CascadeConfig().environment.stiffness
    for label, obj in cases:
        case = Case("wall_all_loops", "all_loops", object=obj, scenario_edit=longer)
        m, r, _ = run(case)
        s_net = dict(obj).get("stiffness_net", nominal)[2]
        form = dict(obj)["form"]
        if form == "measured":
            gain = s_env / (s_env + s_net)
            loop = f"+{gain:.3g} (positive) | {1 / (1 - gain):.3g}"
        elif form == "corrected":
            pole = CascadeConfig().object.correction_gain * s_env / s_net
            loop = f"integral, negative: pole −{pole:.3g} 1/s | 1"
        else:
            loop = "none | 1"
        f = r.contact_force[r.time > 1.0, 2]
        lines.append(
            f"| {label} | {loop} | {f.min():.3g} / {f.mean():.3g} / {f.max():.3g} | "
            f"{dominant_frequency(f, float(r.time[1] - r.time[0])):.3g} | {100 * float(np.mean(f == 0.0)):.3g} | "
            f"{_fmt(m['contact_force_settling_time'])} | {_fmt(m['contact_force_steady_state_error'])} |"
        )
    return "\n".join(lines)


def _with_duration(sc: ScenarioConfig, duration: float) -> ScenarioConfig:
    return dataclasses.replace(sc, duration=duration)



def thesis_runs(seeds: int) -> list[dict[str, tuple[dict[str, Any], Rollout]]]:
    """Every thesis scenario with its own controller on seeds 0..seeds-1: per seed, {scenario: (metrics, rollout)}."""
    return [{name: run(Case(name), seed)[:2] for name in THESIS_SCENARIOS} for seed in range(seeds)]


def main(argv: Sequence[str] | None = None) -> int:
    """Print one experiment's table."""
    p = argparse.ArgumentParser(prog="python -m coop_envs.baselines.experiments", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="name", required=True)
    sub.add_parser("results").add_argument("dir", type=Path)
    for name in ("internal-frame", "eigen-band", "motion-only", "orderings", "measured-form"):
        sub.add_parser(name)
    t = sub.add_parser("thesis-outcomes", help="which thesis statements hold, on how many seeds")
    t.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 (default 5)")
    t.add_argument("--out", type=Path, default=None, help="write the Markdown page here (default: print it)")
    args = p.parse_args(argv)
    if args.name == "thesis-outcomes":
        if args.seeds < 1:
            p.error(f"--seeds: expected a positive integer, got {args.seeds}")
        command = f"python -m coop_envs.baselines.experiments thesis-outcomes --seeds {args.seeds}"
        if args.out is not None:
            command += f" --out {args.out}"
        page = outcomes_markdown(thesis_runs(args.seeds), command)
        if args.out is None:
            print(page, end="")
        else:
            args.out.write_text(page)
    elif args.name == "results":
        print(results_table(args.dir))
    elif args.name == "internal-frame":
        print(internal_frame_table())
    elif args.name == "eigen-band":
        print(eigen_band_table())
    elif args.name == "motion-only":
        print(motion_only_table())
    elif args.name == "orderings":
        print("\n\n".join(orderings_table()))
    else:
        print(measured_form_table())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
