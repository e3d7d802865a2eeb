"""The report's allocator study: null-space approach against the De Pascali allocator (spec scenarios.md).

Runs every report scenario (``configs/scenarios/report_*.yaml``) on N ideal manipulators for each
N and both approaches (``configs/controllers/ideal_nullspace.yaml``, ``ideal_allocator.yaml``) and
measures the internal wrench against its desired value h^int,d (``info["internal_wrench_desired"]``):

- definition 1 (null-space projection, T3.43): ``info["internal_wrench"]``;
- definition 2 (De Pascali, R29), from the observation: P_M h with the measured wrenches h and the
  plant's EE inertias, which equals R29 applied to the total EE wrench for a rigid grasp
  (:func:`coop_envs.allocator.internal_wrench_gauss` with h^Sigma = h has no velocity-product term).

Metrics per run and definition (forces in N, times in s):

- ``deviation`` d(t) = max_i |f_I,i(t) - f_I,i^d(t)|, the worst arm's internal-force error;
- analysis start t_a = max(t_e, 0.05 s), t_e the scenario's last motion change (the latest start of
  a translation or rotation component, 0 if that is beyond the horizon); the 0.05 s skip the
  response to the squeeze commanded as a step at t = 0 (a 3 ms weld transient, identical for both
  approaches since nothing moves yet);
- ``settling_time_s``: time after t_a until d(t) stays within the 2% band (2% of the largest
  desired internal force); 0 if it never leaves it, None if it has not settled 0.1 s before the
  end of the run;
- ``peak_deviation_N`` = max d(t) for t > t_a; ``peak_moment_deviation_Nm`` likewise for moments;
- ``thd``: total harmonic distortion of the internal forces f_I,i in the object frame (where the
  desired squeeze is constant) during the periodic part (one period after t_a to the end, whole
  periods of the scenario's sine frequency f_0), linear trend removed: RMS of the harmonics
  2 f_0 .. 20 f_0 over the RMS of the fundamental, pooled over arms and axes; with the amplitudes
  ``fundamental_N`` and ``harmonics_N`` (RMS, N), since the ratio is meaningless when the
  fundamental vanishes. None without periodic motion.

Also per run: ``definition_gap_N`` = max_t,i |f_I,i (def. 1) - f_I,i (def. 2)|, and the final
object pose errors. Writes study.json, study.md and one figure per scenario (like the report's
figures 1-3) into the output directory.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from coop_envs.allocator import internal_wrench_gauss
from coop_envs.errors import ConfigError
from coop_envs.scenarios import ScenarioConfig, load_scenario

if TYPE_CHECKING:
    from coop_envs.baselines.fused import FusedLoop
    from coop_envs.baselines.ideal import IdealImpedancePolicy

    from coop_envs.env import CoopImpedanceEnv

Array = NDArray[np.float64]

REPORT_SCENARIOS = ("report_translation", "report_rotation_step", "report_rotation_pt1", "report_rotation_timevariant")
APPROACHES = ("nullspace", "allocator")
BAND = 0.02  # settling band, fraction of the largest desired internal force
WARMUP = 0.05  # s: the squeeze-step response skipped at the start of a run
SETTLED_MARGIN = 0.1  # s: a run must stay in the band this long before its end to count as settled
N_HARMONICS = 20  # harmonics 2 f_0 .. N_HARMONICS f_0 enter the THD
PATHS = ("fused", "python", "numpy")  # how a run is computed, see rollout


@dataclass(frozen=True)
class Rollout:
    """Time series of one run, sampled after every env step (world axes).

    t (T,) s; internal wrenches by definitions 1 and 2 and the desired one (T, N, 6) [N; N m];
    measured object position (T, 3) m and rotation (T, 3, 3), object to world; final object pose
    errors (m, rad).
    """

    t: Array
    h_def1: Array
    h_def2: Array
    h_desired: Array
    p_object: Array
    r_object: Array
    position_error: float
    rotation_error: float


def rollout(
    scenario: str, n_arms: int, approach: str, horizon: float | None, overrides: Mapping[str, Any],
    path: str = "fused", env_options: Mapping[str, Any] | None = None,
) -> Rollout:
    """Run the ideal impedance controller ``ideal_<approach>`` on ``scenario`` for ``horizon`` s (None: all).

    ``path`` (PATHS): ``fused``, the controller's compiled step inside the fused loop, the whole run in
    one compiled call (:mod:`coop_envs.baselines.fused`; the Python loop where that is unavailable);
    ``python``, the Python loop of ``env.step(policy.act(obs))`` with the same compiled step (equal to
    ``fused`` bit for bit); ``numpy``, that loop with the controller's numpy implementation
    (:meth:`IdealImpedanceController.compute_numpy`, the reference; equal to round-off).
    ``env_options``: constructor options of the env (e.g. ``{"same_instant_ee": False}``, the v0
    observation; None: the defaults).
    """
    if path not in PATHS:
        raise ConfigError(f"path: expected one of {', '.join(PATHS)}, got {path!r}")
    import gymnasium as gym
    from coop_envs.baselines.fused import FusedLoop
    from coop_envs.baselines.ideal import IdealImpedancePolicy, load_ideal_config

    from coop_envs.config import replace_nested

    config = replace_nested(load_ideal_config(f"ideal_{approach}"), dict(overrides), "config_overrides")
    env = gym.make("CoopImpedance-v1", n_arms=n_arms, arm_model="ideal", scenario=scenario,
                   **dict(env_options or {})).unwrapped
    policy = IdealImpedancePolicy(config, n_arms, compiled=path != "numpy")
    duration = env.scenario.duration if horizon is None else min(horizon, env.scenario.duration)
    steps = max(round(duration / env.dt), 1)
    loop = FusedLoop(policy, None, n_arms, steps) if path == "fused" else None
    if loop is not None and loop.available(env):
        run = _rollout_fused(env, policy, loop, steps)
    else:
        run = _rollout_python(env, policy, steps)
    env.close()
    return run


def _plant_inertias(env: CoopImpedanceEnv) -> Array:
    """The plant's EE inertias M_i (n, 6, 6) [kg, kg m^2] for definition 2."""
    scene = env.scene
    m_true = np.diag([scene.ideal_ee_mass] * 3 + [scene.ideal_ee_inertia] * 3)
    return np.repeat(m_true[None], env.n_arms, axis=0)


def _definition2(env: CoopImpedanceEnv, obs: Array, previous: Array, m_blocks: Array) -> Array:
    """Definition 2 of one observation (float64): P_M h, R29 with h^Sigma = h (the velocity-product
    term belongs to h^Sigma, not to h), from the measured wrenches and the EE positions of their
    instant; (n, 6). The wrench sensors are one step old: with the same-instant observation (env v1,
    ``same_instant_ee``) their instant's EE positions are those of the ``previous`` observation; with
    the v0 observation (EE poses of the sensors' mj_forward) those of ``obs`` itself."""
    lay, n = env.obs_layout, env.n_arms
    p = lay.get(previous if env.same_instant_ee else obs, "ee_pos").reshape(n, 3)
    return internal_wrench_gauss(lay.get(obs, "wrench"), p, np.zeros(3), m_blocks).reshape(n, 6)


def _rollout_python(env: CoopImpedanceEnv, policy: IdealImpedancePolicy, steps: int) -> Rollout:
    """:func:`rollout` as a Python loop of env steps."""
    n_arms = env.n_arms
    m_blocks = _plant_inertias(env)
    obs, _ = env.reset(seed=0)
    policy.reset()
    t, p_obj, r_obj = np.zeros(steps), np.zeros((steps, 3)), np.zeros((steps, 3, 3))
    h1, h2, hd = np.zeros((3, steps, n_arms, 6))
    info: dict[str, Any] = {}
    for k in range(steps):
        previous = obs.astype(float)
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        t[k] = info["time"]
        h1[k] = info["internal_wrench"].reshape(n_arms, 6)
        h2[k] = _definition2(env, obs.astype(float), previous, m_blocks)
        hd[k] = info["internal_wrench_desired"].reshape(n_arms, 6)
        p_obj[k] = env.physics.object_position()
        r_obj[k] = env.physics.object_rotation()
        if terminated or truncated:
            t, h1, h2, hd, p_obj, r_obj = (x[: k + 1] for x in (t, h1, h2, hd, p_obj, r_obj))
            break
    return Rollout(t, h1, h2, hd, p_obj, r_obj, float(info["position_error"]), float(info["rotation_error"]))


def _rollout_fused(env: CoopImpedanceEnv, policy: IdealImpedancePolicy, loop: FusedLoop, steps: int) -> Rollout:
    """:func:`rollout` as one compiled call of every physics step (per-step info and state records)."""
    from coop_envs.baselines.fused import record_series, record_state_width, record_width, reward_weight_vector

    from coop_envs import core

    n_arms = env.n_arms
    obs, _ = env.reset(seed=0)
    policy.reset()
    base = policy.act(obs).astype(float)
    rec = np.zeros((steps, record_width(n_arms, 6 * n_arms)))
    states = np.zeros((steps, record_state_width(env)))
    k, _code, info = loop.run(env, steps, base, None, None, reward_weight_vector(env.reward_weights), env._act, rec,
                              states)
    series = record_series(rec[:k], n_arms)
    m_blocks = _plant_inertias(env)
    size, oq = env.obs_layout.size, env.physics.object_qpos.start
    obs_rows, qpos = states[:k, :size], states[:k, size:]
    previous_rows = np.vstack([obs.astype(float)[None], obs_rows[:-1]])
    r_obj = np.zeros((k, 3, 3))
    for j in range(k):  # as CoopPhysics.object_rotation(), from qpos's quaternion
        core.quat_to_matrix_into(qpos[j, oq + 3 : oq + 7], r_obj[j].reshape(9))
    return Rollout(
        series["time"], series["internal_wrench"].reshape(k, n_arms, 6),
        np.array([_definition2(env, o, q, m_blocks) for o, q in zip(obs_rows, previous_rows, strict=True)]
                 ).reshape(k, n_arms, 6),
        series["internal_wrench_desired"].reshape(k, n_arms, 6), qpos[:, oq : oq + 3].copy(), r_obj,
        float(info["position_error"]), float(info["rotation_error"]),
    )


def analysis_start(config: ScenarioConfig, end: float) -> float:
    """t_a = max(t_e, WARMUP) (s), t_e the latest start of a motion component before ``end``, else 0."""
    starts = [c.start for c in (*config.translation, *config.rotation.components) if c.start < end]
    return max(*starts, WARMUP) if starts else WARMUP


def motion_frequency(config: ScenarioConfig) -> float | None:
    """The frequency (Hz) of the scenario's sine components (the lowest one), None if it has none."""
    freqs = [c.frequency for c in (*config.translation, *config.rotation.components) if c.kind == "sine_velocity"]
    return min(freqs) if freqs else None


def settling_time(t: Array, deviation: Array, band: float, t_start: float) -> float | None:
    """Time (s) after ``t_start`` until ``deviation`` stays within ``band`` (see the module docstring)."""
    after = t > t_start
    outside = np.flatnonzero(after & (deviation > band))
    if outside.size == 0:
        return 0.0
    last = t[outside[-1]]
    if last > t[-1] - SETTLED_MARGIN:
        return None
    return float(last - t_start)


def harmonic_distortion(t: Array, signal: Array, f0: float, start: float) -> dict[str, float] | None:
    """THD of ``signal`` (T, N) over whole periods of ``f0`` (Hz) from ``start`` (s); None if none fit.

    Each column is linearly detrended over the window, its spectrum taken by FFT; the bins at
    k f0 give the amplitudes. Returns {"thd", "fundamental_N", "harmonics_N"} (RMS amplitudes pooled
    over the columns).
    """
    dt = float(t[1] - t[0])
    per_period = round(1.0 / (f0 * dt))
    first = int(np.searchsorted(t, start))
    periods = (len(t) - first) // per_period
    if periods < 1:
        return None
    window = signal[first : first + periods * per_period]
    x = np.arange(len(window))
    trend = np.polynomial.polynomial.polyfit(x, window, 1)
    window = window - np.polynomial.polynomial.polyval(x, trend).T
    spectrum = np.abs(np.fft.rfft(window, axis=0)) * np.sqrt(2.0) / len(window)  # RMS amplitude per bin
    bins = periods * np.arange(1, N_HARMONICS + 1)
    bins = bins[bins < spectrum.shape[0]]
    fundamental = float(np.sqrt(np.sum(spectrum[bins[0]] ** 2)))
    harmonics = float(np.sqrt(np.sum(spectrum[bins[1:]] ** 2)))
    return {
        "thd": harmonics / fundamental if fundamental > 0 else float("inf"),
        "fundamental_N": fundamental,
        "harmonics_N": harmonics,
    }


def definition_metrics(run: Rollout, h: Array, t_start: float, f0: float | None) -> dict[str, Any]:
    """Settling time, peak deviations and THD of one internal-wrench definition ``h`` (T, N, 6) from ``t_start``."""
    force_dev = np.linalg.norm(h[..., :3] - run.h_desired[..., :3], axis=2).max(axis=1)
    moment_dev = np.linalg.norm(h[..., 3:] - run.h_desired[..., 3:], axis=2).max(axis=1)
    band = BAND * float(np.linalg.norm(run.h_desired[..., :3], axis=2).max())
    after = run.t > t_start
    f_object = np.einsum("tji,tnj->tni", run.r_object, h[..., :3]).reshape(len(run.t), -1)
    thd = None if f0 is None else harmonic_distortion(run.t, f_object, f0, t_start + 1.0 / f0)
    return {
        "band_N": band,
        "settling_time_s": settling_time(run.t, force_dev, band, t_start),
        "peak_deviation_N": float(force_dev[after].max()) if after.any() else 0.0,
        "peak_moment_deviation_Nm": float(moment_dev[after].max()) if after.any() else 0.0,
        "thd": None if thd is None else thd["thd"],
        "fundamental_N": None if thd is None else thd["fundamental_N"],
        "harmonics_N": None if thd is None else thd["harmonics_N"],
    }


def run_allocator_study(
    out_dir: str | Path,
    horizon: float | None = None,
    n_arms_list: tuple[int, ...] = (2, 4),
    config_overrides: Mapping[str, Any] | None = None,
    path: str = "fused",
    progress: bool = False,
    env_options: Mapping[str, Any] | None = None,
    scenarios: tuple[str, ...] = REPORT_SCENARIOS,
) -> dict[str, Any]:
    """Run the study, write study.json, study.md and figures into ``out_dir``; return the JSON content.

    ``horizon`` (s) cuts every run short (None: each scenario's duration); ``config_overrides``
    replaces fields of both controller configs (e.g. the rotational gains); ``path``: how the runs
    are computed (see :func:`rollout`); ``progress``: a progress bar (tqdm, stderr) over the runs;
    ``env_options``: the env's constructor options (see :func:`rollout`); ``scenarios``: a subset of
    REPORT_SCENARIOS.
    """
    from tqdm import tqdm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    overrides = dict(config_overrides or {})
    runs: list[dict[str, Any]] = []
    series: dict[tuple[str, int, str], Rollout] = {}
    bar = tqdm(total=len(scenarios) * len(n_arms_list) * len(APPROACHES), desc="allocator study",
               unit="run", disable=not progress)
    for name in scenarios:
        config = load_scenario(name)
        f0 = motion_frequency(config)
        for n in n_arms_list:
            for approach in APPROACHES:
                bar.set_postfix_str(f"{name}, N = {n}, {approach}")
                run = rollout(name, n, approach, horizon, overrides, path, env_options)
                bar.update()
                series[name, n, approach] = run
                t_start = analysis_start(config, float(run.t[-1]))
                gap = np.linalg.norm(run.h_def1[..., :3] - run.h_def2[..., :3], axis=2).max()
                runs.append(
                    {
                        "scenario": name,
                        "n_arms": n,
                        "approach": approach,
                        "duration_s": float(run.t[-1]),
                        "analysis_start_s": t_start,
                        "motion_frequency_Hz": f0,
                        "definition_1": definition_metrics(run, run.h_def1, t_start, f0),
                        "definition_2": definition_metrics(run, run.h_def2, t_start, f0),
                        "definition_gap_N": float(gap),
                        "final_position_error_m": run.position_error,
                        "final_rotation_error_rad": run.rotation_error,
                    }
                )
    bar.close()
    figures = [_plot_scenario(out / f"fig_{name}.png", name, n_arms_list, series) for name in scenarios]
    result = {
        "horizon_s": horizon,
        "path": path,
        "n_arms": list(n_arms_list),
        "config_overrides": overrides,
        **({"env_options": dict(env_options)} if env_options else {}),
        "runs": runs,
        "figures": [f.name for f in figures],
    }
    (out / "study.json").write_text(json.dumps(result, indent=2) + "\n")
    (out / "study.md").write_text(markdown_table(runs))
    return result


def _fmt(value: float | None, digits: int = 3) -> str:
    """A table cell: ``-`` for None (not settled / not applicable)."""
    return "-" if value is None else f"{value:.{digits}g}"


def markdown_table(runs: list[dict[str, Any]]) -> str:
    """The study table (Markdown): one row per scenario, N and approach, both definitions."""
    head = (
        "| scenario | N | approach | settling def. 1 [s] | settling def. 2 [s] | peak dev. def. 1 [N] | "
        "peak dev. def. 2 [N] | peak moment dev. [N m] | THD def. 1 | fundamental / harmonics def. 1 [N] | "
        "THD def. 2 | def. 1-2 gap [N] |\n"
    )
    lines = [head, "|" + "---|" * 12 + "\n"]
    for r in runs:
        d1, d2 = r["definition_1"], r["definition_2"]
        amplitudes = "-" if d1["thd"] is None else f"{_fmt(d1['fundamental_N'])} / {_fmt(d1['harmonics_N'])}"
        lines.append(
            f"| {r['scenario']} | {r['n_arms']} | {r['approach']} | {_fmt(d1['settling_time_s'])} | "
            f"{_fmt(d2['settling_time_s'])} | {_fmt(d1['peak_deviation_N'])} | {_fmt(d2['peak_deviation_N'])} | "
            f"{_fmt(d1['peak_moment_deviation_Nm'])} | {_fmt(d1['thd'])} | {amplitudes} | {_fmt(d2['thd'])} | "
            f"{_fmt(r['definition_gap_N'])} |\n"
        )
    lines.append(
        "\nSettling: 2% band around the desired internal force, measured from max(last motion change, 0.05 s); "
        "'-' = not settled (or no periodic motion for THD). Definition 1: null-space projection of the "
        "measured wrenches; definition 2: De Pascali (R29), P_M h.\n"
    )
    return "".join(lines)


def _plot_scenario(
    path: Path, name: str, n_arms_list: tuple[int, ...], series: Mapping[tuple[str, int, str], Rollout]
) -> Path:
    """Internal-force deviation per arm |f_I,i - f_I,i^d| (N, log scale; def. 1 solid, def. 2 dashed).

    Rows: N; columns: approach. The report's figures 1-3 show the internal forces themselves; their
    deviation from the desired 10 N squeeze spans orders of magnitude here, hence the log scale.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(n_arms_list), len(APPROACHES), figsize=(11, 3.2 * len(n_arms_list)), squeeze=False)
    for row, n in enumerate(n_arms_list):
        for col, approach in enumerate(APPROACHES):
            run, ax = series[name, n, approach], axes[row, col]
            for h, style in ((run.h_def1, "-"), (run.h_def2, "--")):
                deviation = np.linalg.norm(h[..., :3] - run.h_desired[..., :3], axis=2)
                for i in range(n):
                    label = f"arm {i}" + (" def. 1" if style == "-" else " def. 2")
                    ax.semilogy(run.t, np.maximum(deviation[:, i], 1e-9), style, color=f"C{i}", lw=0.9, label=label)
            ax.axhline(BAND * float(np.linalg.norm(run.h_desired[-1, :, :3], axis=1).max()), color="k", ls=":", lw=1)
            ax.set_ylim(1e-9, 10.0)
            ax.set_title(f"{name}, N = {n}, {approach}")
            ax.set_xlabel("t [s]")
            ax.set_ylabel("|f_I - f_I^d| [N]")
            ax.grid(True, alpha=0.3)
        axes[row, 0].legend(fontsize=6, loc="lower right", ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_study_command(args: argparse.Namespace) -> int:
    """Run the study selected by ``args.study`` and print its table; returns the exit status."""
    result = run_allocator_study(args.out, args.horizon, path=args.path, progress=True)
    print(markdown_table(result["runs"]), end="")
    print(f"wrote {Path(args.out) / 'study.json'}, study.md and {len(result['figures'])} figures")
    return 0
