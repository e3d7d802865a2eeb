"""Experiments behind the README's explanations of the cascade's behaviour (issue 10).

Each experiment varies the suspected cause and prints a Markdown table; run one with
``python -m coop_envs.baselines.experiments NAME`` (``--help`` lists them):

- ``results DIR``: the metrics table of ``coop-envs evaluate --out DIR/SCENARIO`` runs.
- ``internal-frame``: ``free_motion_internal`` without the filter, for each ``internal.frame``,
  with the filter, with a smaller dt, a softer weld and D_i scaled: the period-2 (Nyquist)
  oscillation of the world-frozen form, and the band of eig(Lambda_i(q) D_i^-1) along the run.
- ``eigen-band``: that band along every thesis scenario's closed loop, for each frame law.

Conventions: SI units; the internal force is max over arms of ||f_I,i|| (N); eigenvalues are those
of Lambda_i(q) D_i^-1 with Lambda_i = (J M^-1 J^T)^-1 (T4.14) of the nominal arm model.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from coop_envs.baselines.cascade import CascadePolicy
from coop_envs.baselines.config import CascadeConfig, load_controller_config
from coop_envs.baselines.evaluate import Rollout, metrics, rollout

from coop_envs.arm_model import ArmModel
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
    constant; internal / object: fields of the controller's internal / object loop to replace;
    scenario_edit: a function of the ScenarioConfig returning the edited one.
    """

    scenario: str
    controller: str | None = None
    dt: float | None = None
    weld_solref: float | None = None
    internal: tuple[tuple[str, Any], ...] = ()
    object: tuple[tuple[str, Any], ...] = ()
    scenario_edit: Any = None


def build(case: Case) -> tuple[CoopImpedanceEnv, CascadeConfig]:
    """The env and the controller config of a case."""
    sc: ScenarioConfig = load_scenario(case.scenario)
    if case.scenario_edit is not None:
        sc = case.scenario_edit(sc)
    overrides: dict[str, Any] = {}
    if case.dt is not None:
        overrides["timestep"] = case.dt
    if case.weld_solref is not None:
        overrides["weld"] = {"solref": (case.weld_solref, 1.0)}
    env = CoopImpedanceEnv(scenario=sc, scene_overrides=overrides)
    cfg = load_controller_config(case.controller or sc.controller)
    cfg = dataclasses.replace(
        cfg,
        timestep=env.dt,
        internal=dataclasses.replace(cfg.internal, **dict(case.internal)),
        object=dataclasses.replace(cfg.object, **dict(case.object)),
    )
    return env, cfg


def run(case: Case, seed: int = 0) -> tuple[dict[str, Any], Rollout, np.ndarray]:
    """Metrics, rollout and the joint angles q (T, n, 6) seen by the controller at every step."""
    env, cfg = build(case)
    policy = CascadePolicy(cfg, env.n_arms)
    qs: list[np.ndarray] = []
    lay = env.obs_layout

    def act(obs: np.ndarray) -> np.ndarray:
        qs.append(lay.get(obs, "q").astype(float).reshape(env.n_arms, 6))
        return inner(obs)

    inner = policy.act
    policy.act = act  # type: ignore[method-assign]
    r = rollout(env, policy, seed)
    c = env.scenario.contact
    return metrics(r, c.ramp.start if c else None), r, np.array(qs)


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
        m, r, q = run(case)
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
        _, _, q = run(Case(name))
        w, h = eigen_band(q, "world", env), eigen_band(q, "hand", env)
        lines.append(f"| `{name}` | {w[0]:.3g}–{w[1]:.3g} | {h[0]:.3g}–{h[1]:.3g} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Print one experiment's table."""
    p = argparse.ArgumentParser(prog="python -m coop_envs.baselines.experiments", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="name", required=True)
    sub.add_parser("results").add_argument("dir", type=Path)
    sub.add_parser("internal-frame")
    sub.add_parser("eigen-band")
    args = p.parse_args(argv)
    if args.name == "results":
        print(results_table(args.dir))
    elif args.name == "internal-frame":
        print(internal_frame_table())
    elif args.name == "eigen-band":
        print(eigen_band_table())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
