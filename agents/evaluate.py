"""Evaluation of a trained agent against the cascade alone on the same seeded, held-out episodes.

``coop-envs evaluate --policy residual --model PATH --mismatch NAME [NAME ...] --episodes N --seed S``
runs, for each mismatch config, episode k with reset seed ``HELD_OUT_SEED_BASE + S + k`` (training
never uses seeds that high, see :mod:`coop_envs.agents.train`; for ``randomized`` the seed also fixes the
plant draw) once with the agent and once with the cascade alone (the same env with a zero
residual, bit-identical to the cascade on that plant). The agent's env config is the one it was
trained with (``config.yaml`` of its run directory).

Metrics per episode (N, m, rad; RMS over the episode after ``STARTUP_WINDOW``):
``contact_force_error_rms`` ||f_ext - f_ext,c||; ``internal_wrench_error_rms`` the reward's
||f_I - f_Id|| + 10 ||mu_I - mu_Id|| (N-equivalent, moments weighted 10 N/(N m));
``internal_force_error_rms`` ||f_I - f_Id|| alone (stacked arms); ``position_error_rms`` and
``rotation_error_rms`` of the object; ``episode_return`` (the env's reward); ``duration`` (s,
simulated time until the episode ended); ``terminated``. An episode that ends within the start-up
window is measured over all its steps.
Reported: mean and 95% bootstrap CI over episodes, and the relative improvement of the agent over
the cascade, 1 - mean(agent) / mean(cascade) (for the return: (R_agent - R_cascade) / |R_cascade|),
with a paired bootstrap CI.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv, ResidualEnvConfig
from coop_envs.agents.train import HELD_OUT_SEED_BASE, TrainConfig, algorithm_class
from coop_envs.baselines.evaluate import STARTUP_WINDOW, Rollout, plot_rollouts
from numpy.typing import NDArray

from coop_envs.config import from_dict
from coop_envs.errors import ConfigError
from coop_envs.task import wrench_error

Act = Callable[[NDArray[np.float32]], NDArray[np.float32]]
METRICS = (
    "contact_force_error_rms",
    "internal_wrench_error_rms",
    "internal_force_error_rms",
    "position_error_rms",
    "rotation_error_rms",
    "episode_return",
    "duration",
    "terminated",
)
MOMENT_WEIGHT = 10.0  # [N / (N m)], as RewardWeights.moment_scale
BOOTSTRAP_SAMPLES = 10_000


def episode(env: CoopImpedanceResidualEnv, act: Act, seed: int) -> Rollout:
    """One episode of ``act`` on ``env`` (constructed with ``record=True``) as a Rollout."""
    obs, _ = env.reset(seed=seed)
    traces: list[dict[str, NDArray[np.float64]]] = []
    while True:
        obs, _, terminated, truncated, info = env.step(act(obs))
        traces.append(info["trace"])
        if terminated or truncated:
            break
    series = {k: np.concatenate([t[k] for t in traces]) for k in traces[0] if k != "clipped"}
    clipped = int(sum(t["clipped"].sum() for t in traces))
    return Rollout(**series, clipped=clipped, terminated=bool(terminated))


def tracking_metrics(r: Rollout) -> dict[str, float]:
    """The module's metrics of one rollout (see the module docstring)."""
    run = r.time >= STARTUP_WINDOW
    if not run.any():  # ended within the start-up window: the whole episode
        run[:] = True

    def rms(x: NDArray[np.float64]) -> float:
        return float(np.sqrt(np.mean(x[run] ** 2)))

    dh = r.internal_wrench - r.internal_wrench_desired
    return {
        "contact_force_error_rms": rms(np.linalg.norm(r.contact_force - r.contact_force_commanded, axis=1)),
        "internal_wrench_error_rms": rms(
            np.array([wrench_error(h, hd, MOMENT_WEIGHT) for h, hd in zip(r.internal_wrench, r.internal_wrench_desired,
                                                                          strict=True)])
        ),
        "internal_force_error_rms": rms(np.linalg.norm(dh.reshape(len(dh), -1, 2, 3)[:, :, 0], axis=(1, 2))),
        "position_error_rms": rms(np.linalg.norm(r.object_position_error, axis=1)),
        "rotation_error_rms": rms(np.linalg.norm(r.object_rotation_error, axis=1)),
        "episode_return": float(r.reward.sum()),
        "duration": float(r.time[-1]),
        "terminated": float(r.terminated),
    }


def bootstrap_ci(
    values: NDArray[np.float64], stat: Callable[[NDArray[np.float64]], float], seed: int = 0
) -> tuple[float, float]:
    """95% percentile-bootstrap interval of ``stat`` over the first axis of ``values``."""
    rng = np.random.default_rng(seed)
    n = len(values)
    draws = np.array([stat(values[rng.integers(0, n, n)]) for _ in range(BOOTSTRAP_SAMPLES)])
    lo, hi = np.nanpercentile(draws, [2.5, 97.5])
    return float(lo), float(hi)


def _improvement(pair: NDArray[np.float64], metric: str) -> float:
    """Relative improvement of column 0 (agent) over column 1 (cascade), see the module docstring."""
    agent, cascade = pair[:, 0].mean(), pair[:, 1].mean()
    if metric == "episode_return":
        return float((agent - cascade) / abs(cascade)) if cascade != 0 else float("nan")
    return float(1.0 - agent / cascade) if cascade != 0 else float("nan")


def summarize(agent: list[dict[str, float]], cascade: list[dict[str, float]]) -> dict[str, dict[str, Any]]:
    """Per metric: mean and CI of agent and cascade, and the relative improvement with its CI."""
    out: dict[str, dict[str, Any]] = {}
    for m in METRICS:
        pair = np.array([[a[m], c[m]] for a, c in zip(agent, cascade, strict=True)])
        out[m] = {
            "agent": {"mean": float(pair[:, 0].mean()), "ci95": bootstrap_ci(pair[:, 0], np.mean)},
            "cascade": {"mean": float(pair[:, 1].mean()), "ci95": bootstrap_ci(pair[:, 1], np.mean)},
        }
        if m not in ("terminated", "duration"):
            out[m]["improvement"] = _improvement(pair, m)
            out[m]["improvement_ci95"] = bootstrap_ci(pair, lambda p, m=m: _improvement(p, m))
    return out


def run_config(model_path: str | Path) -> TrainConfig:
    """The TrainConfig of the run a model (run_dir/model.zip or run_dir/checkpoints/*.zip) belongs to."""
    path = Path(model_path).resolve()
    for d in (path.parent, path.parent.parent):
        if (d / "config.yaml").exists():
            return from_dict(TrainConfig, yaml.safe_load((d / "config.yaml").read_text()), str(d / "config.yaml"))
    raise ConfigError(f"{model_path}: no config.yaml in its run directory")


def load_model(model_path: str | Path, config: TrainConfig) -> Any:
    """The SB3 model at ``model_path`` (CPU)."""
    return algorithm_class(config.algorithm).load(model_path, device="cpu")


def evaluate_agent(
    model_path: str | Path, mismatch: str, episodes: int, seed: int
) -> tuple[dict[str, Any], tuple[Rollout, Rollout]]:
    """Agent and cascade on ``episodes`` held-out episodes of ``mismatch``: summary and first rollouts."""
    config = run_config(model_path)
    model = load_model(model_path, config)
    env_config: ResidualEnvConfig = config.env
    agent_env = CoopImpedanceResidualEnv(env_config, mismatch=mismatch, record=True)
    cascade_config = dataclasses.replace(env_config, base="cascade")
    cascade_env = CoopImpedanceResidualEnv(cascade_config, mismatch=mismatch, record=True)
    zero = np.zeros(cascade_env.action_space.shape, np.float32)

    def act(obs: NDArray[np.float32]) -> NDArray[np.float32]:
        return model.predict(obs, deterministic=True)[0]

    seeds = [HELD_OUT_SEED_BASE + seed + k for k in range(episodes)]
    agent_runs = [episode(agent_env, act, s) for s in seeds]
    cascade_runs = [episode(cascade_env, lambda obs: zero, s) for s in seeds]
    agent_m = [tracking_metrics(r) for r in agent_runs]
    cascade_m = [tracking_metrics(r) for r in cascade_runs]
    doc = {
        "model": str(model_path),
        "mismatch": mismatch,
        "episodes": episodes,
        "seeds": seeds,
        "summary": summarize(agent_m, cascade_m),
        "per_episode": {"agent": agent_m, "cascade": cascade_m},
    }
    return doc, (agent_runs[0], cascade_runs[0])


def _cell(s: dict[str, Any]) -> str:
    return f"{s['mean']:.4g} [{s['ci95'][0]:.4g}, {s['ci95'][1]:.4g}]"


def print_summary(mismatch: str, summary: dict[str, dict[str, Any]]) -> None:
    """Agent and cascade side by side, with the relative improvement (%)."""
    print(f"\n== {mismatch} ==")
    print(f"{'metric':<26} {'agent (mean [95% CI])':>34} {'cascade (mean [95% CI])':>34} {'improvement %':>26}")
    for m, s in summary.items():
        imp = ""
        if "improvement" in s:
            lo, hi = s["improvement_ci95"]
            imp = f"{100 * s['improvement']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"
        print(f"{m:<26} {_cell(s['agent']):>34} {_cell(s['cascade']):>34} {imp:>26}")


def cmd_evaluate_agent(args: Any) -> int:
    """The ``--policy residual`` branch of ``coop-envs evaluate``: tables, evaluation.json, figures."""
    import torch

    torch.set_num_threads(1)
    if args.model is None:
        raise ConfigError("--policy residual needs --model PATH (a model.zip of coop-envs train)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    docs = []
    for name in args.mismatch:
        doc, (agent_run, cascade_run) = evaluate_agent(args.model, name, args.episodes, args.seed)
        print_summary(name, doc["summary"])
        title = f"{name}: agent vs cascade (seed {doc['seeds'][0]})"
        plot_rollouts({"agent": agent_run, "cascade": cascade_run}, title, out / f"figure_{name}.png")
        docs.append(doc)
    (out / "evaluation.json").write_text(json.dumps(docs, indent=2, allow_nan=True))
    print(f"wrote {out / 'evaluation.json'} and {len(docs)} figure(s) in {out}")
    return 0
