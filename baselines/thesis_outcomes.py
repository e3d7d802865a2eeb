"""The thesis's statements about its scenarios (figs. 4.5-4.10, 5.3-5.5, D.1-D.3), checked on N seeds.

Each :class:`Statement` is one claim of the thesis (spec scenarios.md, "what it must show", and the
orderings of fig. 5.5) as a predicate over the metrics of one seed's runs of every thesis scenario
with its own controller (:data:`coop_envs.baselines.experiments.THESIS_SCENARIOS`). ``table(seeds)``
runs every scenario on seeds 0..N-1 (the seed draws the random part of the initial offset) and
prints, per statement, on how many seeds it holds and the median of the quantity it compares. The
``cause`` column names the factor that docs/scenarios.md varies alone, under the figure's heading,
for a statement that fails.

Generated page: ``python -m coop_envs.baselines.experiments thesis-outcomes --seeds 5 --out
docs/thesis_outcomes.md``.

Conventions: SI units; "converges" = final error below 2% of the initial offset (5 mm, 0.02 rad per
axis: 0.17 mm, 0.7 mrad); "settles" = the 2%-band settling time of the contact force (never = inf).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from coop_envs.baselines.evaluate import Rollout

Metrics = dict[str, Any]
Runs = dict[str, tuple[Metrics, Rollout]]  # scenario -> (metrics, rollout) of one seed

POS_TOL, ROT_TOL = 0.02 * 5e-3 * math.sqrt(3), 0.02 * 0.02 * math.sqrt(3)  # 2% of the initial offset norm


def _settle(m: Metrics) -> float:
    t = float(m["contact_force_settling_time"])
    return math.inf if math.isnan(t) else t


def _m(runs: Runs, name: str, key: str) -> float:
    return float(runs[name][0][key])


def _converges(name: str) -> Callable[[Runs], tuple[bool, float]]:
    def pred(runs: Runs) -> tuple[bool, float]:
        p, r = _m(runs, name, "position_error_final"), _m(runs, name, "rotation_error_final")
        return p < POS_TOL and r < ROT_TOL, p

    return pred


def _xz_share(runs: Runs) -> tuple[bool, float]:
    """Fig. 4.5: f_I along x and z (thesis), i.e. the x-z part dominates at the peak of arm 1's ||f_I||."""
    f = runs["free_motion_motion_only"][1].internal_wrench[:, :3]
    k = int(np.argmax(np.linalg.norm(f, axis=1)))
    share = float(np.hypot(f[k, 0], f[k, 2]) / np.linalg.norm(f[k]))
    return share > 0.5, share


def _disturbance_19hz_least(runs: Runs) -> tuple[bool, float]:
    """Fig. 4.10: the internal force's response at 19 Hz relative to 2 and 7 Hz (same disturbance scale
    per sine), after the first 0.2 s: the 19 Hz amplitude over the larger of the others."""
    r = runs["disturbance"][1]
    keep = r.time > 0.2
    t, f = r.time[keep], r.internal_wrench[keep, :3]
    amp = []
    for hz in (2.0, 7.0, 19.0):
        basis = np.exp(-2j * np.pi * hz * t)
        amp.append(float(np.linalg.norm(np.abs(basis @ (f - f.mean(axis=0))) * 2 / len(t))))
    ratio = amp[2] / max(amp[0], amp[1])
    return ratio > 1.0, ratio


FIRST_STEPS = 0.01  # [s] the internal loop's first steps: x_ir starts at x_id, so it has not acted yet


def _moment_after(a: str, b: str) -> Callable[[Runs], tuple[bool, float]]:
    """``a``'s peak internal moment (max over arms) after FIRST_STEPS above ``b``'s; the quantity is the
    ratio. Within the first step every internal-loop setting gives the same moment (the motion loop's
    answer to the initial offset, before x_ir has moved), so it cannot order those settings."""

    def peak(r: Rollout) -> float:
        mu = r.internal_wrench.reshape(len(r.time), -1, 6)[:, :, 3:]
        return float(np.linalg.norm(mu, axis=2).max(axis=1)[r.time >= FIRST_STEPS].max())

    def pred(runs: Runs) -> tuple[bool, float]:
        ratio = peak(runs[a][1]) / peak(runs[b][1])
        return ratio > 1.0, ratio

    return pred


@dataclass(frozen=True)
class Statement:
    """One thesis claim: figure, the thesis's words, the quantity compared (with its unit) and the
    predicate over one seed's runs returning (holds, quantity); ``cause``: where docs/scenarios.md
    isolates why it differs, if it does."""

    figure: str
    claim: str
    quantity: str
    predicate: Callable[[Runs], tuple[bool, float]]
    cause: str = ""


def _cmp(a: str, b: str, key: str, less: bool = True, factor: float = 1.0) -> Callable[[Runs], tuple[bool, float]]:
    """``a``'s metric below (``less``) or above ``factor`` times ``b``'s; the quantity is their ratio."""

    def pred(runs: Runs) -> tuple[bool, float]:
        x, y = _m(runs, a, key), _m(runs, b, key)
        ratio = x / y if y else math.inf
        return (x < factor * y) if less else (x > factor * y), ratio

    return pred


def _settle_cmp(a: str, b: str, faster: bool = True) -> Callable[[Runs], tuple[bool, float]]:
    def pred(runs: Runs) -> tuple[bool, float]:
        x, y = _settle(runs[a][0]), _settle(runs[b][0])
        return (x < y) if faster else (x > y), x

    return pred


def _threshold(name: str, key: str, below: float | None = None, above: float | None = None,
               target: float | None = None, rel: float = 0.0) -> Callable[[Runs], tuple[bool, float]]:
    def pred(runs: Runs) -> tuple[bool, float]:
        v = _m(runs, name, key)
        if target is not None:
            return abs(v - target) <= rel * target, v
        ok = (below is None or v < below) and (above is None or v > above)
        return ok, v

    return pred


def _settles(name: str) -> Callable[[Runs], tuple[bool, float]]:
    def pred(runs: Runs) -> tuple[bool, float]:
        t = _settle(runs[name][0])
        return math.isfinite(t), t

    return pred


FM, FI, G10, ST, CP, DI = ("free_motion_motion_only", "free_motion_internal", "free_motion_gains_x10",
                           "free_motion_stiff", "compression_2n", "disturbance")
WO, WI, WOB, WA, WU = ("wall_motion_only", "wall_motion_internal", "wall_motion_object", "wall_all_loops",
                       "wall_underdamped")
FIP, MIP = "internal_force_peak", "internal_moment_peak"

STATEMENTS: tuple[Statement, ...] = (
    Statement("4.5", "pose errors converge to zero", "final position error [m]", _converges(FM)),
    Statement("4.5", "internal forces build up and are not negligible (> 0.1 N)", "f_I peak [N]",
              _threshold(FM, FIP, above=0.1)),
    Statement("4.5", "f_I peak ≈ 0.27 N (within a factor 2)", "f_I peak [N]",
              _threshold(FM, FIP, above=0.135, below=0.54),
              "size: the initial rotation offset (fig. 4.5)"),
    Statement("4.5", "f_I along x and z", "x-z share of f_I at its peak", _xz_share,
              "the welds' stretch along the grasp axis: f_I is along the EE stick (share ≥ 0.998 at the peak in "
              "every one-factor variation), ≈ k_f ΔL u with k_f the weld's stiffness; the thesis's grasp is a rigid "
              "constraint (eq. 4.5), which cannot stretch (fig. 4.5, seed 0)"),
    Statement("4.5", "μ_I peak ≈ 0.005 N m (within a factor 2)", "μ_I peak [N m]",
              _threshold(FM, MIP, above=0.0025, below=0.01),
              "the welds' relative rotation: μ_I ≈ K δ (δ the EEs' relative rotation, R² 0.89–0.998), "
              "0.015–0.046 N m in every one-factor variation; a rigid grasp has no δ (fig. 4.5, seed 0)"),
    Statement("4.6", "pose errors converge to zero", "final position error [m]", _converges(FI)),
    Statement("4.6", "f_I peak clearly below motion only (< 0.5×)", "f_I peak ratio to 4.5",
              _cmp(FI, FM, FIP, factor=0.5)),
    Statement("4.6", "μ_I peak below motion only", "μ_I peak ratio to 4.5", _cmp(FI, FM, MIP)),
    Statement("4.6", "internal wrench converges to zero (settled RMS < 1 mN)", "f_I RMS, last 0.5 s [N]",
              _threshold(FI, "internal_force_rms_settled", below=1e-3)),
    Statement("4.7", "pose errors converge to zero", "final position error [m]", _converges(G10)),
    Statement("4.7", "f_I larger than fig. 4.6", "f_I peak ratio to 4.6", _cmp(G10, FI, FIP, less=False)),
    Statement("4.8", "f_I larger than fig. 4.6", "f_I peak ratio to 4.6", _cmp(ST, FI, FIP, less=False)),
    Statement("4.8", "μ_I larger than fig. 4.6", "μ_I peak ratio to 4.6", _cmp(ST, FI, MIP, less=False),
              "the initial offset's first-step moment, equal for every internal setting (fig. 4.8)"),
    Statement("4.8", "μ_I larger than fig. 4.6, after the internal loop's first 10 ms",
              "μ_I peak ratio to 4.6, t ≥ 10 ms", _moment_after(ST, FI)),
    Statement("4.9", "pose errors converge to zero", "final position error [m]", _converges(CP)),
    Statement("4.9", "internal force error converges to zero (< 2% of 2 N)", "f_I error, final [N]",
              _threshold(CP, "internal_force_error_final", below=0.04)),
    Statement("4.9", "the object is squeezed by 2 N (settled RMS within 2%)", "f_I RMS, last 0.5 s [N]",
              _threshold(CP, "internal_force_rms_settled", target=2.0, rel=0.02)),
    Statement("4.10", "pose errors converge", "final position error [m]", _converges(DI)),
    Statement("4.10", "internal wrench about zero apart from a transient (settled RMS < 10 mN)",
              "f_I RMS, last 0.5 s [N]", _threshold(DI, "internal_force_rms_settled", below=0.01)),
    Statement("4.10", "the 19 Hz part is suppressed least", "f_I amplitude, 19 Hz / max(2, 7 Hz)",
              _disturbance_19hz_least),
    Statement("5.3", "contact force overshoots", "f_ext overshoot [%]",
              _threshold(WO, "contact_force_overshoot_pct", above=0.0)),
    Statement("5.3", "internal wrench uncontrolled and significant (> 0.1 N)", "f_I peak [N]",
              _threshold(WO, FIP, above=0.1)),
    Statement("5.3", "contact force settles (2% band)", "2% settling [s]", _settles(WO),
              "the weld compliance (fig. 5.3)"),
    Statement("D.1", "internal wrench converges to zero (settled RMS < 1 mN)", "f_I RMS, last 0.5 s [N]",
              _threshold(WI, "internal_force_rms_settled", below=1e-3)),
    Statement("D.1", "contact force without overshoot (< 0.1%)", "f_ext overshoot [%]",
              _threshold(WI, "contact_force_overshoot_pct", below=0.1),
              "the contact ramp's shape (fig. D.1)"),
    Statement("D.1", "settling about as fig. 5.3 (both settle, within 0.1 s)", "2% settling [s]",
              lambda r: (abs(_settle(r[WI][0]) - _settle(r[WO][0])) < 0.1, _settle(r[WI][0])),
              "fig. 5.3 never settles: the weld compliance (fig. 5.3)"),
    Statement("D.2", "contact force settles faster than motion only", "2% settling [s]", _settle_cmp(WOB, WO),
              "the weld compliance (fig. 5.3)"),
    Statement("D.2", "internal wrench not controlled (> 0.1 N)", "f_I peak [N]", _threshold(WOB, FIP, above=0.1)),
    Statement("5.4", "internal wrench → 0 (settled RMS < 1 mN)", "f_I RMS, last 0.5 s [N]",
              _threshold(WA, "internal_force_rms_settled", below=1e-3)),
    Statement("5.4", "contact force → 5 N (steady-state error < 2%)", "f_ext steady-state error [N]",
              _threshold(WA, "contact_force_steady_state_error", below=0.1)),
    Statement("5.5", "all loops overshoot less than motion only", "overshoot ratio to 5.3",
              _cmp(WA, WO, "contact_force_overshoot_pct")),
    Statement("5.5", "all loops settle faster than motion only", "2% settling [s]", _settle_cmp(WA, WO)),
    Statement("5.5", "all loops overshoot less than motion + internal", "overshoot ratio to D.1",
              _cmp(WA, WI, "contact_force_overshoot_pct"),
              "the object-loop lag of the linear ramp (figs. D.2, D.3, 5.5)"),
    Statement("5.5", "all loops settle faster than motion + internal", "2% settling [s]", _settle_cmp(WA, WI),
              "the object-loop lag of the linear ramp (figs. D.2, D.3, 5.5)"),
    Statement("5.5", "motion + internal overshoots less than motion only", "overshoot ratio to 5.3",
              _cmp(WI, WO, "contact_force_overshoot_pct")),
    Statement("D.3", "underdamped object impedance settles later than critically damped", "2% settling [s]",
              _settle_cmp(WU, WA, faster=False),
              "the motion loop sets the settling (K_v 12 → 6: 0.29 → 0.73 s), the object loop only prefilters "
              "x_oc: its underdamping settles later in the 1% band once the object loop is the slower loop "
              "(5/5 seeds), in the 2% band in no variation (fig. D.3)"),
    Statement("D.3", "underdamped object impedance: the contact force overshoots more than critically damped",
              "overshoot ratio to 5.4", _cmp(WU, WA, "contact_force_overshoot_pct", less=False)),
    Statement("D.3", "internal wrench and pose errors converge", "final position error [m]",
              lambda r: (_converges(WU)(r)[0] and _m(r, WU, "internal_force_rms_settled") < 1e-3,
                         _m(r, WU, "position_error_final"))),
)


def evaluate_statements(per_seed: Sequence[Runs]) -> list[tuple[Statement, int, float]]:
    """(statement, number of seeds it holds on, median quantity) for every statement."""
    out = []
    for s in STATEMENTS:
        results = [s.predicate(runs) for runs in per_seed]
        out.append((s, sum(bool(h) for h, _ in results), float(np.median([q for _, q in results]))))
    return out


def outcomes_markdown(per_seed: Sequence[Runs], command: str) -> str:
    """The generated page docs/thesis_outcomes.md."""
    n = len(per_seed)
    rows = evaluate_statements(per_seed)
    held = sum(k == n for _, k, _ in rows)
    lines = [
        "# Thesis outcomes",
        "",
        f"Generated by `{command}` (do not edit by hand). Every thesis scenario ran with its own controller "
        f"on seeds 0–{n - 1} (the seed draws the random part of the initial offset). A statement *holds* on a "
        "seed when its predicate is true on that seed's runs; *quantity* is the median over the seeds of what "
        "the predicate compares. Where a statement fails, *cause* points to the experiment of "
        "[scenarios.md](scenarios.md) that varies one factor and shows the outcome follows it.",
        "",
        f"{held} of {len(rows)} statements hold on all {n} seeds.",
        "",
        "| fig. | thesis | holds on (seeds) | quantity | ours (median) | cause, if not on all seeds |",
        "|---|---|---|---|---|---|",
    ]
    for s, k, q in rows:
        cause = s.cause if k < n else ""
        lines.append(f"| {s.figure} | {s.claim} | {k}/{n} | {s.quantity} | {q:.3g} | {cause} |")
    return "\n".join(lines) + "\n"
