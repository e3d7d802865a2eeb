"""Evaluation of a trained agent against the classical baselines on the same seeded, held-out episodes.

``coop-envs evaluate --policy residual --model PATH --mismatch NAME|YAML [...] --episodes N --seed S
[--scenario NAME] [--controller NAME]`` runs, for each mismatch config, episode k with reset seed
``HELD_OUT_SEED_BASE + S + k`` (training never uses seeds that high, see :mod:`coop_envs.agents.train`;
for a randomized mismatch the seed also fixes the plant draw) once with the agent and once with each
baseline: ``cascade`` (the agent's base controller with a zero residual, bit-identical to the cascade
alone on that plant), ``cascade_pi`` (the same controller with the integral set-point adaptation
of ``configs/controllers/cascade_pi.yaml``, :func:`with_adaptation`), ``cascade_fid`` (with the
online friction identification of ``configs/controllers/cascade_fid.yaml``), ``cascade_pi_fid``
(both), and ``cascade_mfid`` / ``cascade_pi_mfid`` (the same with the identified link-mass error
compensated as well, ``configs/controllers/cascade_mfid.yaml``). The env config is the one the
agent was trained with (``config.yaml`` of its run directory); ``--scenario`` / ``--controller``
replace its scenario / base controller for agent and baselines alike.

Arms: an agent runs on the arms it was trained on (``ResidualEnvConfig.arm_model`` of its run; the
shipped agents: Philips). ``--arm-model`` other than those is refused before any episode: the
network takes observations of its own arms' layout (Panda: 7 joints per arm, a larger observation;
UR5: the same size as the Philips arm's but other joints), see :func:`agent_env_config`.
Fallback: an agent whose run sets ``fallback_sigma`` (or ``--fallback-sigma SIGMA``) acts only at
decisions whose observation lies within SIGMA standard deviations of its training statistics, and
leaves the others to its base alone (:mod:`coop_envs.agents.fallback`); ``--fallback-sigma off``
evaluates the bare network. ``evaluation.json`` records the fraction of decisions that fell back.

``--model zero`` (:data:`ZERO_RESIDUAL`) is the zero residual on the default residual env, on any
arms: agent and ``cascade`` baseline then coincide (an improvement of exactly 0), a check of the
residual env and the mismatch suite on arms without a trained agent.

Metrics per episode (N, m, rad; RMS over the whole episode, which starts in static equilibrium):
``contact_force_error_rms`` ||f_ext - f_ext,c||; ``internal_wrench_error_rms`` the reward's
||f_I - f_Id|| + 10 ||mu_I - mu_Id|| (N-equivalent, moments weighted 10 N/(N m));
``internal_force_error_rms`` ||f_I - f_Id|| alone (stacked arms); ``position_error_rms`` and
``rotation_error_rms`` of the object; the same two wrench RMS over the contact phase only
(``*_rms_contact``: from the contact command's start, scenarios with contact) and over the phase
before it (``*_rms_free``); ``episode_return`` (the env's reward); ``duration`` (s, simulated time
until the episode ended); ``terminated``. A phase the episode never reached is NaN and left out of its mean.
These RMS cover the steps an episode ran, so an episode that ends early (e.g. "damage" before the
contact phase) scores no contact-force error for the contact it never made. The ``*_rms_horizon``
pair scores every episode over the scenario's whole duration instead: after an early end the
contact-force error is the commanded force (none delivered) and the internal-wrench error holds
its last value (equal to the run RMS for an episode that ran to the end).
Reported: mean and 95% bootstrap CI over episodes per policy, and the relative improvement of the
agent over each baseline, 1 - mean(agent) / mean(baseline) (for the return: (R_agent - R_base) /
|R_base|), with a paired bootstrap CI; ``improvement`` is the one over ``cascade``.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from coop_envs.agents.fallback import Act, Fallback
from coop_envs.agents.mismatch import MismatchConfig, load_mismatch
from coop_envs.agents.residual_env import (
    ADAPTIVE_BASES,
    CoopImpedanceResidualEnv,
    ResidualEnvConfig,
    action_size,
    residual_observation_layout,
    with_adaptation,
)
from coop_envs.agents.train import (
    HELD_OUT_SEED_BASE,
    VALIDATION_SEED_BASE,
    TrainConfig,
    model_algorithm,
    model_class,
    vecnormalize_path,
)
from coop_envs.baselines.config import CascadeConfig, load_controller_config
from coop_envs.baselines.evaluate import Rollout, plot_rollouts
from numpy.typing import NDArray

from coop_envs.config import from_dict
from coop_envs.errors import ConfigError, UnknownNameError
from coop_envs.params import load_scene
from coop_envs.robots import joint_count
from coop_envs.scenarios import References
from coop_envs.task import wrench_error

METRICS = (
    "contact_force_error_rms",
    "internal_wrench_error_rms",
    "internal_force_error_rms",
    "position_error_rms",
    "rotation_error_rms",
    "contact_force_error_rms_contact",
    "internal_wrench_error_rms_contact",
    "contact_force_error_rms_free",
    "internal_wrench_error_rms_free",
    "contact_force_error_rms_horizon",
    "internal_wrench_error_rms_horizon",
    "episode_return",
    "duration",
    "terminated",
)
MOMENT_WEIGHT = 10.0  # [N / (N m)], as RewardWeights.moment_scale
BOOTSTRAP_SAMPLES = 10_000
VALIDATION_METRICS = ("contact_force_error_rms", "internal_wrench_error_rms")
ZERO_RESIDUAL = "zero"  # --model zero: the zero residual (no trained agent)
# The baselines evaluated beside the agent on the same episodes.
DEFAULT_BASELINES = ("cascade", "cascade_pi", "cascade_fid", "cascade_pi_fid", "cascade_mfid", "cascade_pi_mfid")


def episode(env: CoopImpedanceResidualEnv, act: Act, seed: int) -> Rollout:
    """One episode of ``act`` on ``env`` (constructed with ``record=True``) as a Rollout."""
    return episode_with_info(env, act, seed)[0]


def episode_with_info(env: CoopImpedanceResidualEnv, act: Act, seed: int) -> tuple[Rollout, dict[str, Any]]:
    """:func:`episode`, and the last decision's ``info`` (e.g. its ``termination_reason``)."""
    obs, _ = env.reset(seed=seed)
    traces: list[dict[str, NDArray[np.float64]]] = []
    while True:
        obs, _, terminated, truncated, info = env.step(act(obs))
        traces.append(info["trace"])
        if terminated or truncated:
            break
    series = {k: np.concatenate([t[k] for t in traces]) for k in traces[0] if k != "clipped"}
    clipped = int(sum(t["clipped"].sum() for t in traces))
    return Rollout(**series, clipped=clipped, terminated=bool(terminated)), info


def commanded_force_profile(env: CoopImpedanceResidualEnv) -> NDArray[np.float64]:
    """||f_ext,c|| [N] at every physics step of ``env``'s scenario (times dt, 2 dt, ..., duration), as
    the rollouts record it: the ``*_rms_horizon`` metrics' contact-force error after an early end."""
    ref, refs, dt = env.inner.reference, References.allocate(env.n_arms), env.dt
    out, t = np.empty(round(env.scenario.duration / dt)), 0.0
    for k in range(out.size):
        t += dt  # accumulated as MuJoCo accumulates its time
        ref.evaluate(t, refs)
        out[k] = np.linalg.norm(refs.f_contact)
    return out


def tracking_metrics(
    r: Rollout, contact_start: float | None = None, horizon_force: NDArray[np.float64] | None = None
) -> dict[str, float]:
    """The module's metrics of one rollout (see the module docstring); ``contact_start`` [s] of the
    scenario's contact command (None: no contact phase, the ``*_contact`` / ``*_free`` metrics are NaN);
    ``horizon_force``: :func:`commanded_force_profile` of the scenario (None: the ``*_rms_horizon``
    metrics are NaN)."""
    run = np.ones(len(r.time), bool)

    def rms(x: NDArray[np.float64], mask: NDArray[np.bool_] = run) -> float:
        return float(np.sqrt(np.mean(x[mask] ** 2))) if mask.any() else float("nan")

    dh = r.internal_wrench - r.internal_wrench_desired
    force_err = np.linalg.norm(r.contact_force - r.contact_force_commanded, axis=1)
    wrench_err = np.array(
        [wrench_error(h, hd, MOMENT_WEIGHT) for h, hd in zip(r.internal_wrench, r.internal_wrench_desired, strict=True)]
    )
    out = {
        "contact_force_error_rms": rms(force_err),
        "internal_wrench_error_rms": rms(wrench_err),
        "internal_force_error_rms": rms(np.linalg.norm(dh.reshape(len(dh), -1, 2, 3)[:, :, 0], axis=(1, 2))),
        "position_error_rms": rms(np.linalg.norm(r.object_position_error, axis=1)),
        "rotation_error_rms": rms(np.linalg.norm(r.object_rotation_error, axis=1)),
    }
    contact = r.time >= contact_start if contact_start is not None else np.zeros(len(r.time), bool)
    free = run & ~contact
    for name, err in (("contact_force_error", force_err), ("internal_wrench_error", wrench_err)):
        out[f"{name}_rms_contact"] = rms(err, contact) if contact_start is not None else float("nan")
        out[f"{name}_rms_free"] = rms(err, free)
    if horizon_force is not None:
        rest = max(horizon_force.size - len(r.time), 0)
        force_h = np.concatenate([force_err, horizon_force[len(r.time) :]])
        wrench_h = np.concatenate([wrench_err, np.full(rest, wrench_err[-1])])
        out["contact_force_error_rms_horizon"] = float(np.sqrt(np.mean(force_h**2)))
        out["internal_wrench_error_rms_horizon"] = float(np.sqrt(np.mean(wrench_h**2)))
    else:
        out["contact_force_error_rms_horizon"] = out["internal_wrench_error_rms_horizon"] = float("nan")
    return out | {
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
    lo, hi = np.nanpercentile(draws, [2.5, 97.5]) if np.isfinite(draws).any() else (np.nan, np.nan)
    return float(lo), float(hi)


def _improvement(pair: NDArray[np.float64], metric: str) -> float:
    """Relative improvement of column 0 (agent) over column 1 (a baseline), see the module docstring."""
    agent, base = np.nanmean(pair[:, 0]), np.nanmean(pair[:, 1])
    if metric == "episode_return":
        return float((agent - base) / abs(base)) if base != 0 else float("nan")
    return float(1.0 - agent / base) if base != 0 else float("nan")


def _mean_ci(values: NDArray[np.float64]) -> dict[str, Any]:
    ok = values[np.isfinite(values)]
    if not ok.size:
        return {"mean": float("nan"), "ci95": (float("nan"), float("nan")), "n": 0}
    return {"mean": float(ok.mean()), "ci95": bootstrap_ci(ok, np.mean), "n": int(ok.size)}


def summarize(runs: dict[str, list[dict[str, float]]]) -> dict[str, dict[str, Any]]:
    """Per metric: mean and CI of every policy (``agent`` first, then the baselines), and the agent's
    relative improvement over each baseline with its paired CI (``improvement``: over ``cascade``)."""
    out: dict[str, dict[str, Any]] = {}
    names = list(runs)
    for m in METRICS:
        cols = np.array([[ep[m] for ep in runs[n]] for n in names]).T  # (episodes, policies)
        if not np.isfinite(cols).any():
            continue
        out[m] = {n: _mean_ci(cols[:, k]) for k, n in enumerate(names)}
        if m in ("terminated", "duration"):
            continue
        over: dict[str, dict[str, Any]] = {}
        for k, n in enumerate(names[1:], start=1):
            pair = cols[:, [0, k]]
            pair = pair[np.isfinite(pair).all(axis=1)]
            if len(pair):
                over[n] = {"mean": _improvement(pair, m), "ci95": bootstrap_ci(pair, lambda p, m=m: _improvement(p, m))}
        out[m]["improvement_over"] = over
        if "cascade" in over:
            out[m]["improvement"] = over["cascade"]["mean"]
            out[m]["improvement_ci95"] = over["cascade"]["ci95"]
    return out


def trained_agents() -> dict[str, Path]:
    """The agents shipped with the package (``agents/trained/NAME/model.zip``): name -> model path."""
    root = Path(str(importlib.resources.files("coop_envs.agents") / "trained"))
    return {p.parent.name: p for p in sorted(root.glob("*/model.zip"))}


def resolve_model(name_or_path: str) -> Path:
    """The model.zip of a shipped agent's name, or an existing model file; checked to be an SB3 model
    of the algorithm its run's config.yaml names.

    Raises ConfigError (file not found, not a model, algorithm differs from the config) or
    UnknownNameError (neither a file nor a shipped agent's name).
    """
    path = Path(name_or_path)
    shipped = trained_agents()
    if not path.exists():
        if name_or_path in shipped:
            path = shipped[name_or_path]
        elif path.suffix == ".zip" or len(path.parts) > 1:
            raise ConfigError(f"--model: file not found: {name_or_path}")
        else:
            raise UnknownNameError(
                f"--model: unknown agent {name_or_path!r} (not a file either); shipped agents: {sorted(shipped)}"
            )
    if path.is_dir():
        raise ConfigError(f"--model: expected a model .zip file, got the directory {name_or_path!r}")
    config = run_config(path)
    algorithm = model_algorithm(path)
    if algorithm != config.algorithm:
        raise ConfigError(
            f"--model: {path} holds a {algorithm} model, but its run's config.yaml says {config.algorithm}"
        )
    return path


def check_mismatches(sources: list[str]) -> list[MismatchConfig]:
    """The mismatch configs of ``--mismatch`` (names or YAML paths), all loaded before any episode runs;
    raises (UnknownNameError / ConfigError) on an unknown or malformed one or a repeated config name."""
    configs = [load_mismatch(source) for source in sources]
    names = [mm.name for mm in configs]
    for name in names:
        if names.count(name) > 1:
            raise ConfigError(f"--mismatch: expected distinct config names, got {name!r} twice")
    return configs


def run_config(model_path: str | Path) -> TrainConfig:
    """The TrainConfig of the run a model (run_dir/model.zip or run_dir/checkpoints/*.zip) belongs to."""
    path = Path(model_path).resolve()
    for d in (path.parent, path.parent.parent):
        if (d / "config.yaml").exists():
            return from_dict(TrainConfig, yaml.safe_load((d / "config.yaml").read_text()), str(d / "config.yaml"))
    raise ConfigError(
        f"{model_path}: no config.yaml in its run directory (the model's directory or the one above it)"
    )


def load_model(model_path: str | Path, config: TrainConfig) -> Any:
    """The SB3 model at ``model_path`` (CPU)."""
    return model_class(config).load(model_path, device="cpu")


def load_policy(model_path: str | Path, fallback_sigma: float | None = None) -> tuple[TrainConfig, Act]:
    """The run's config and the agent's deterministic action function: observation normalisation
    of ``vecnormalize.pkl`` beside the model applied when present, and the fallback to the base
    outside the training envelope (:mod:`coop_envs.agents.fallback`) with the run's
    ``fallback_sigma``, or ``fallback_sigma`` when given (``math.inf``: none)."""
    config, act, _ = agent_policy(model_path, fallback_sigma)
    return config, act


def agent_policy(
    model_path: str | Path, fallback_sigma: float | None = None
) -> tuple[TrainConfig, Act, Fallback | None]:
    """:func:`load_policy`, and its :class:`~coop_envs.agents.fallback.Fallback` (None without one),
    whose counts tell how often the agent left its envelope."""
    config = run_config(model_path)
    model = load_model(model_path, config)
    vn = vec_normalize_stats(Path(model_path), config)
    sigma = config.fallback_sigma if fallback_sigma is None else fallback_sigma
    if sigma is not None and vn is None:
        raise ConfigError(f"fallback_sigma: expected a run with normalize: true (its statistics are the envelope), "
                          f"got {model_path}, which does not normalise")
    act, fallback = policy_act(model, vn, sigma)
    return config, act, fallback


def policy_act(model: Any, vn: Any, sigma: float | None) -> tuple[Act, Fallback | None]:
    """The deterministic action function of an SB3 ``model`` as deployed: observations normalised by
    the VecNormalize ``vn`` (None: raw) and, with ``sigma``, the fallback to the base outside its
    statistics' envelope (needs ``vn``); used by :func:`agent_policy` and by training's do-no-harm
    validation (with the statistics of that moment)."""

    def act(obs: NDArray[np.float32]) -> NDArray[np.float32]:
        return model.predict(vn.normalize_obs(obs).astype(np.float32) if vn is not None else obs, deterministic=True)[0]

    if sigma is None:
        return act, None
    fallback = Fallback.from_running_stats(vn.obs_rms, vn.epsilon, sigma)
    return fallback.wrap(act), fallback


def vec_normalize_stats(model_path: Path, config: TrainConfig) -> Any:
    """The frozen VecNormalize saved with ``model_path`` (:func:`~coop_envs.agents.train.vecnormalize_path`;
    ``training`` off, so ``normalize_obs`` no longer updates its statistics); None when the run does not
    normalise. Raises ConfigError when the run normalised but its statistics are missing."""
    if not config.normalize:
        return None
    path = vecnormalize_path(model_path)
    if not path.exists():
        raise ConfigError(f"--model: expected the VecNormalize statistics {path} beside the model, got no such file")
    import pickle

    with path.open("rb") as f:
        vn = pickle.load(f)
    vn.training = False
    return vn


def baseline_controller(name: str, base: CascadeConfig) -> CascadeConfig:
    """The controller of baseline ``name``: ``cascade`` = ``base``; an adaptive baseline (``cascade_pi``,
    ``cascade_fid``, ``cascade_pi_fid``, ``cascade_mfid``, ``cascade_pi_mfid``; ADAPTIVE_BASES) = ``base``
    with its adaptive parts; any other name is a controller config."""
    if name in ADAPTIVE_BASES:
        return with_adaptation(base, name)
    return load_controller_config(name)


def evaluation_config(config: ResidualEnvConfig) -> ResidualEnvConfig:
    """``config`` for evaluation: the raw (not counterfactual) reward, so that returns compare across
    policies, and no training curriculum."""
    return dataclasses.replace(config, reward_baseline="none", curriculum=None)


class Validator:
    """The do-no-harm check of :mod:`coop_envs.agents.train`: a policy against the base controller on
    ``episodes`` validation episodes (seeds VALIDATION_SEED_BASE + k) of the nominal plant and of
    ``mismatch`` (a training distribution), for each env config in ``configs`` (one per scenario).

    :meth:`run` returns per config and plant the mean RMS contact-force and internal-wrench errors
    of policy and base, ``admissible`` (nominal errors <= (1 + tolerance) base + 1e-4 each) and
    ``score``: the mean relative improvement 1 - policy / base on ``mismatch`` over the configs and
    both metrics (metrics whose base error is below 1e-3 are skipped). The base is run once.
    """

    def __init__(self, configs: tuple[ResidualEnvConfig, ...], mismatch: str, episodes: int, tolerance: float) -> None:
        self.envs = {
            (c.scenario, plant): CoopImpedanceResidualEnv(evaluation_config(c), mismatch=plant, record=True)
            for c in configs for plant in ("nominal", mismatch)
        }
        self.mismatch = mismatch
        self.seeds = [VALIDATION_SEED_BASE + k for k in range(episodes)]
        self.tolerance = tolerance
        self.base: dict[tuple[str, str], dict[str, float]] = {}
        for key, env in self.envs.items():
            self.base[key] = self._means(env, zero_policy(env.action_space.shape))

    def _means(self, env: CoopImpedanceResidualEnv, act: Act) -> dict[str, float]:
        contact = env.scenario.contact
        start = contact.ramp.start if contact is not None else None
        ms = [tracking_metrics(episode(env, act, s), start) for s in self.seeds]
        return {m: float(np.mean([x[m] for x in ms])) for m in VALIDATION_METRICS}

    def run(self, act: Act) -> dict[str, Any]:
        """The validation of ``act`` (see the class docstring)."""
        rows, admissible, gains = [], True, []
        for (scenario, plant), env in self.envs.items():
            pol, base = self._means(env, act), self.base[(scenario, plant)]
            rows.append({"scenario": scenario, "mismatch": plant, "policy": pol, "base": base})
            for m in VALIDATION_METRICS:
                if plant == "nominal" and pol[m] > (1 + self.tolerance) * base[m] + 1e-4:
                    admissible = False
                if plant == self.mismatch and base[m] > 1e-3:
                    gains.append(1.0 - pol[m] / base[m])
        return {"admissible": admissible, "score": float(np.mean(gains)) if gains else 0.0, "rows": rows}


def zero_policy(shape: tuple[int, ...]) -> Act:
    """The action function of the zero residual: zeros of ``shape`` for any observation."""
    zero = np.zeros(shape, np.float32)
    return lambda obs: zero


def _observation_size(config: ResidualEnvConfig, arm_model: str) -> int:
    """Size of the residual env's observation for ``config`` on the default scene's count of ``arm_model`` arms."""
    n, nj = load_scene().n_arms, joint_count(arm_model)
    return residual_observation_layout(n, action_size(config, n, nj), config.history, config.features, nj,
                                       config.privileged).size


def agent_env_config(model_path: str | Path, arm_model: str | None = None) -> ResidualEnvConfig:
    """The env config an agent runs in: its run's (for :data:`ZERO_RESIDUAL` the default
    ResidualEnvConfig), on ``arm_model``'s arms (None: the run's).

    Raises ConfigError "expected an observation of size X, got Y" when a trained agent would meet
    other arms than its own.
    """
    if str(model_path) == ZERO_RESIDUAL:
        default = ResidualEnvConfig()
        return default if arm_model is None else dataclasses.replace(default, arm_model=arm_model)
    trained = run_config(model_path).env
    if arm_model is None or arm_model == trained.arm_model:
        return trained
    want, got = _observation_size(trained, trained.arm_model), _observation_size(trained, arm_model)
    raise ConfigError(
        f"--arm-model: the agent {model_path} was trained on arm_model {trained.arm_model!r}: expected an "
        f"observation of size {want}, got {got} from arm_model {arm_model!r}"
        + (" (the same size, but other joints)" if want == got else "")
        + f"; an agent runs only on the arms it was trained on (train one with env: {{arm_model: {arm_model}}}, "
        f"or evaluate --model {ZERO_RESIDUAL})"
    )


def evaluate_agent(
    model_path: str | Path,
    mismatch: str | Path | MismatchConfig,
    episodes: int,
    seed: int,
    *,
    scenario: str | None = None,
    controller: str | None = None,
    baselines: tuple[str, ...] = DEFAULT_BASELINES,
    arm_model: str | None = None,
    fallback_sigma: float | None = None,
) -> tuple[dict[str, Any], dict[str, Rollout]]:
    """Agent and baselines on ``episodes`` held-out episodes of ``mismatch``: summary and first rollouts.

    ``model_path``: a model.zip, or :data:`ZERO_RESIDUAL`. ``scenario`` / ``controller`` replace the
    run's env scenario / base controller (None: the run's); ``arm_model`` the arms (see
    :func:`agent_env_config`; None: the run's); ``fallback_sigma`` the envelope of the fallback to the
    base (:mod:`coop_envs.agents.fallback`; None: the run's; ``math.inf``: none). The document's
    ``fallback`` gives its sigma and the fraction of the agent's decisions that fell back (null without one).
    """
    if episodes < 1:
        raise ConfigError(f"episodes: expected >= 1, got {episodes}")
    mm = mismatch if isinstance(mismatch, MismatchConfig) else load_mismatch(mismatch)
    env_config = agent_env_config(model_path, arm_model)
    act, fallback = (None, None) if str(model_path) == ZERO_RESIDUAL else agent_policy(model_path, fallback_sigma)[1:]
    if scenario is not None:
        env_config = dataclasses.replace(env_config, scenario=scenario, controller=controller)
    elif controller is not None:
        env_config = dataclasses.replace(env_config, controller=controller)
    env_config = evaluation_config(env_config)
    agent_env = CoopImpedanceResidualEnv(env_config, mismatch=mm, record=True)
    if act is None:
        act = zero_policy(agent_env.action_space.shape)
    seeds = [HELD_OUT_SEED_BASE + seed + k for k in range(episodes)]
    from tqdm import tqdm

    label = mm.name
    rollouts = {"agent": [episode(agent_env, act, s) for s in tqdm(seeds, desc=f"{label} / agent", unit="ep")]}
    base_config = dataclasses.replace(env_config, base="cascade", residual="joint_torque")
    for name in baselines:
        probe = CoopImpedanceResidualEnv(base_config, mismatch=mm)
        ctrl = baseline_controller(name, probe.controller_config)
        env = CoopImpedanceResidualEnv(base_config, mismatch=mm, record=True, controller=ctrl)
        zero = zero_policy(env.action_space.shape)
        rollouts[name] = [episode(env, zero, s) for s in tqdm(seeds, desc=f"{label} / {name}", unit="ep")]
    contact = agent_env.scenario.contact
    start = contact.ramp.start if contact is not None else None
    horizon = commanded_force_profile(agent_env)
    per_ep = {k: [tracking_metrics(r, start, horizon) for r in v] for k, v in rollouts.items()}
    doc = {
        "model": str(model_path),
        "name": mm.name,
        "mismatch": str(mismatch) if not isinstance(mismatch, MismatchConfig) else mm.name,
        "scenario": agent_env.scenario.name,
        "arm_model": env_config.arm_model,
        "controller": agent_env.controller_config.name,
        "episodes": episodes,
        "seeds": seeds,
        "summary": summarize(per_ep),
        "per_episode": per_ep,
        "fallback": None if fallback is None else {"sigma": fallback.sigma, "fraction": fallback.fraction},
    }
    return doc, {k: v[0] for k, v in rollouts.items()}


def _cell(s: dict[str, Any]) -> str:
    return f"{s['mean']:.4g} [{s['ci95'][0]:.4g}, {s['ci95'][1]:.4g}]"


def print_summary(title: str, summary: dict[str, dict[str, Any]]) -> None:
    """Every policy side by side, with the agent's relative improvement over each baseline (%)."""
    print(f"\n== {title} ==")
    names = [k for k in next(iter(summary.values())) if k not in ("improvement", "improvement_ci95",
                                                                    "improvement_over")]
    head = f"{'metric':<32}" + "".join(f"{n + ' (mean [95% CI])':>34}" for n in names)
    bases = names[1:]
    print(head + "".join(f"{'vs ' + b + ' %':>26}" for b in bases))
    for m, s in summary.items():
        row = f"{m:<32}" + "".join(f"{_cell(s[n]):>34}" for n in names)
        for b in bases:
            imp = s.get("improvement_over", {}).get(b)
            row += f"{100 * imp['mean']:>10.1f} [{100 * imp['ci95'][0]:.1f}, {100 * imp['ci95'][1]:.1f}]" if imp else ""
        print(row)


def safe_name(name: str) -> str:
    """``name`` usable as a file-name part: anything but letters, digits, '-', '_', '.' becomes '_'."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name).strip(".") or "mismatch"


def cmd_evaluate_agent(args: Any) -> int:
    """The ``--policy residual`` branch of ``coop-envs evaluate``: tables, evaluation.json, figures.

    evaluation.json maps each mismatch config's ``name`` to its document; figure_NAME.png per config.
    """
    import torch

    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    docs: dict[str, Any] = {}
    for mm in check_mismatches(args.mismatch):
        doc, first = evaluate_agent(
            args.model, mm, args.episodes, args.seed, scenario=args.scenario, controller=args.controller,
            arm_model=args.arm_model, fallback_sigma=args.fallback_sigma,
        )
        print_summary(f"{mm.name} / {doc['scenario']}", doc["summary"])
        if doc["fallback"] is not None:
            print(f"agent: base alone (fallback, sigma {doc['fallback']['sigma']:g}) at "
                  f"{100 * doc['fallback']['fraction']:.1f}% of its decisions")
        title = f"{mm.name} on {doc['scenario']}: agent vs baselines (seed {doc['seeds'][0]})"
        plot_rollouts(first, title, out / f"figure_{safe_name(mm.name)}.png")
        docs[mm.name] = doc
    (out / "evaluation.json").write_text(json.dumps(docs, indent=2, allow_nan=True))
    print(f"wrote {out / 'evaluation.json'} and {len(docs)} figure(s) in {out}")
    return 0
