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
residual env and the mismatch suite on arms without a trained agent. ``--variant V`` (only with
``--model zero``; a trained agent's base is its run's) sets that env's ``ResidualEnvConfig.variant``,
so that agent and every baseline run on the cascade variant V (``controller_variant``);
``evaluation.json`` records it as ``variant``.

Metrics per episode (N, m, rad; RMS over the whole episode, which starts in static equilibrium):
``contact_force_error_rms`` ||f_ext - f_ext,c||; ``internal_wrench_error_rms`` the reward's
||f_I - f_Id|| + 10 ||mu_I - mu_Id|| (N-equivalent, moments weighted 10 N/(N m));
``internal_force_error_rms`` ||f_I - f_Id|| alone (stacked arms); ``position_error_rms`` and
``rotation_error_rms`` of the object; the same two wrench RMS over the contact phase only
(``*_rms_contact``: from the contact command's start, scenarios with contact) and over the phase
before it (``*_rms_free``); ``episode_return`` (the env's reward); ``duration`` (s, simulated time
until the episode ended); ``terminated`` (1: ended early); ``contact_force_settled`` (1: the
contact force settled, see :func:`settled`). A phase the episode never reached is NaN and left out.
These RMS cover the steps an episode ran, so an episode that ends early (e.g. "damage" before the
contact phase) scores no contact-force error for the contact it never made. The ``*_rms_horizon``
pair (:data:`PRIMARY_METRICS`, the fair read) scores every episode over the scenario's whole
duration instead: after an early end the contact-force error is the commanded force (none
delivered) and the internal-wrench error holds its last value (equal to the run RMS for an episode
that ran to the end).
Reported per metric (:func:`summarize`, :mod:`coop_envs.agents.stats`, docs/statistics.md): per
policy the interquartile mean (IQM) and the mean, each with a 95% bootstrap CI over episodes; the
agent against each baseline on the paired episodes (same seeds, same plants): the relative
improvement of the IQM and of the mean, 1 - agent / baseline (for the return: (R_agent - R_base) /
|R_base|), and the probability of improvement, each with a paired bootstrap CI; ``improvement`` is
the mean's over ``cascade``. For the rates (``terminated``, ``contact_force_settled``) the fraction
of episodes with its CI.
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
from coop_envs.agents.run_config import (
    HELD_OUT_SEED_BASE,
    VALIDATION_SEED_BASE,
    TrainConfig,
    model_algorithm,
    model_class,
    vecnormalize_path,
)
from coop_envs.agents.stats import as_rate, compare_all, location, paired_comparison, strata_indices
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
    "contact_force_settled",
)
PRIMARY_METRICS = ("contact_force_error_rms_horizon", "internal_wrench_error_rms_horizon")  # whole episode
RATE_METRICS = ("terminated", "contact_force_settled")  # 0/1 per episode: reported as fractions
SETTLE_WINDOW = 0.2  # [s]: the contact force must be within SETTLE_TOLERANCE over the scenario's last 0.2 s
SETTLE_TOLERANCE = 0.05  # [-] of the commanded contact force
MOMENT_WEIGHT = 10.0  # [N / (N m)], as RewardWeights.moment_scale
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
        dt = float(r.time[1] - r.time[0]) if len(r.time) > 1 else float(r.time[0])
        out["contact_force_settled"] = settled(force_h, horizon_force, max(round(SETTLE_WINDOW / dt), 1))
    else:
        out["contact_force_error_rms_horizon"] = out["internal_wrench_error_rms_horizon"] = float("nan")
        out["contact_force_settled"] = float("nan")
    return out | {
        "episode_return": float(r.reward.sum()),
        "duration": float(r.time[-1]),
        "terminated": float(r.terminated),
    }


def settled(force_error: NDArray[np.float64], commanded: NDArray[np.float64], window: int) -> float:
    """1.0 when the contact force settled within SETTLE_TOLERANCE of its command: ||f - f_c|| <=
    0.05 ||f_c|| at every physics step of the scenario's last ``window`` steps (SETTLE_WINDOW), else 0.0;
    NaN when contact is not commanded (||f_c|| = 0) somewhere in that window. ``force_error`` and
    ``commanded`` cover the whole scenario (the ``*_horizon`` series: after an early end the error
    is the command itself, so an episode that ended early has not settled)."""
    err, cmd = force_error[-window:], commanded[-window:]
    if len(cmd) < window or not np.all(cmd > 0):
        return float("nan")
    return float(np.all(err <= SETTLE_TOLERANCE * cmd))


def summarize(
    runs: dict[str, list[dict[str, float]]], strata: list[object] | None = None, progress: bool = True
) -> dict[str, dict[str, Any]]:
    """Per metric (:data:`METRICS`, the whole-episode :data:`PRIMARY_METRICS` first): of every policy
    (``agent`` first, then the baselines) the IQM and mean with their 95% CIs (rates: the fraction),
    and the agent against each baseline on paired episodes (``improvement_over``: relative
    improvement of the IQM and of the mean, probability of improvement; ``improvement`` /
    ``improvement_ci95``: the mean's over ``cascade``). ``strata``: a label per episode (e.g. its
    mismatch config) whose groups are resampled separately (None: one stratum); see
    :mod:`coop_envs.agents.stats`. ``progress``: a tqdm bar over the metrics."""
    from tqdm import tqdm

    names = list(runs)
    n = len(runs[names[0]])
    groups = strata_indices(strata if strata is not None else [0] * n)
    out: dict[str, dict[str, Any]] = {}
    order = PRIMARY_METRICS + tuple(m for m in METRICS if m not in PRIMARY_METRICS)
    for m in tqdm(order, desc="summary", unit="metric", disable=not progress, leave=False):
        cols = np.array([[ep[m] for ep in runs[name]] for name in names], dtype=float)  # (policies, episodes)
        if not np.isfinite(cols).any():
            continue
        compared, higher = m not in (*RATE_METRICS, "duration"), m == "episode_return"
        if np.isfinite(cols).all():  # every statistic of the metric from the same resamples, one call
            per, over = compare_all(cols, names, groups, higher, compared)
        else:  # each policy over its finite episodes, each pair over the finite pairs
            per = {name: location(cols[k], groups) for k, name in enumerate(names)}
            over = {name: c for k, name in enumerate(names[1:], start=1)
                    if compared and (c := paired_comparison(cols[0], cols[k], groups, higher)) is not None}
        out[m] = {name: as_rate(c) for name, c in per.items()} if m in RATE_METRICS else dict(per)
        if not compared:
            continue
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
    if config.role == "teacher":
        raise ConfigError(f"--model: expected a deployable agent, got the teacher {path} (role: teacher: its actor "
                          "sees the plant's parameters); distil it first: coop-envs distill --teacher MODEL --out DIR")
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


def deterministic_actor(model: Any) -> Callable[[NDArray[np.float32]], NDArray[np.float32]]:
    """``model.predict(obs, deterministic=True)[0]`` for one observation of the model's Box space, the
    same bits (test), without what ``predict`` repeats at every call: the recursive switch of the policy
    into eval mode (done once here; PPO's MLP policies have no dropout or batch norm either way) and the
    vectorisation checks. Valid until the model trains again (build a new one after)."""
    import torch

    policy = model.policy
    policy.set_training_mode(False)
    obs_shape, act_shape = policy.observation_space.shape, policy.action_space.shape
    low, high = policy.action_space.low, policy.action_space.high

    def predict(obs: NDArray[np.float32]) -> NDArray[np.float32]:
        x = torch.as_tensor(np.array(obs).reshape((-1, *obs_shape)), device=policy.device)
        with torch.no_grad():
            a = policy._predict(x, deterministic=True).cpu().numpy().reshape((-1, *act_shape))
        out = policy.unscale_action(a) if policy.squash_output else np.clip(a, low, high)
        return out.squeeze(axis=0)  # type: ignore[no-any-return]

    return predict


def policy_act(model: Any, vn: Any, sigma: float | None) -> tuple[Act, Fallback | None]:
    """The deterministic action function of an SB3 ``model`` as deployed: observations normalised by
    the VecNormalize ``vn`` (None: raw) and, with ``sigma``, the fallback to the base outside its
    statistics' envelope (needs ``vn``); used by :func:`agent_policy` and by training's do-no-harm
    validation (with the statistics of that moment). :func:`deterministic_actor` is ``model.predict``."""
    predict = deterministic_actor(model)

    def act(obs: NDArray[np.float32]) -> NDArray[np.float32]:
        return predict(vn.normalize_obs(obs).astype(np.float32) if vn is not None else obs)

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


def agent_env_config(
    model_path: str | Path, arm_model: str | None = None, variant: str | None = None
) -> ResidualEnvConfig:
    """The env config an agent runs in: its run's (for :data:`ZERO_RESIDUAL` the default
    ResidualEnvConfig), on ``arm_model``'s arms (None: the run's); for :data:`ZERO_RESIDUAL` with
    the base controller's ``variant`` (None: the default's, robust).

    Raises ConfigError "expected an observation of size X, got Y" when a trained agent would meet
    other arms than its own, and "expected --model zero, got ..." for a ``variant`` with a trained
    agent (its base is its run's).
    """
    if str(model_path) == ZERO_RESIDUAL:
        default = ResidualEnvConfig()
        if variant is not None:
            default = dataclasses.replace(default, variant=variant)
        return default if arm_model is None else dataclasses.replace(default, arm_model=arm_model)
    trained = run_config(model_path).env
    if variant is not None:
        raise ConfigError(
            f"--variant: expected --model {ZERO_RESIDUAL} (a trained agent's base is its run's), got the agent "
            f"{model_path}, trained on variant {trained.variant!r}"
        )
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


def held_out_seeds(seed: int, episodes: int, base: int = HELD_OUT_SEED_BASE) -> list[int]:
    """The reset seeds of ``episodes`` held-out episodes from ``seed``: HELD_OUT_SEED_BASE + seed + k
    (``base``: another base, e.g. training-mix seeds for design work, which must not use held-out ones)."""
    return [base + seed + k for k in range(episodes)]


def evaluation_env_config(
    model_path: str | Path,
    scenario: str | None = None,
    controller: str | None = None,
    arm_model: str | None = None,
    variant: str | None = None,
) -> ResidualEnvConfig:
    """The env config an evaluation of ``model_path`` runs (:func:`agent_env_config`, ``variant``
    only for :data:`ZERO_RESIDUAL`), its scenario / base controller replaced by ``scenario`` /
    ``controller`` (None: the run's), for evaluation (:func:`evaluation_config`)."""
    env_config = agent_env_config(model_path, arm_model, variant)
    if scenario is not None:
        env_config = dataclasses.replace(env_config, scenario=scenario, controller=controller)
    elif controller is not None:
        env_config = dataclasses.replace(env_config, controller=controller)
    return evaluation_config(env_config)


def baseline_envs(
    env_config: ResidualEnvConfig, mismatch: MismatchConfig, baselines: tuple[str, ...] = DEFAULT_BASELINES
) -> dict[str, CoopImpedanceResidualEnv]:
    """Recording envs of the classical baselines (:func:`baseline_controller`) on ``env_config``'s
    scenario and arms and on ``mismatch``'s plants; each run with the zero residual is its controller alone."""
    base_config = dataclasses.replace(env_config, base="cascade", residual="joint_torque")
    out = {}
    for name in baselines:
        probe = CoopImpedanceResidualEnv(base_config, mismatch=mismatch)
        ctrl = baseline_controller(name, probe.controller_config)
        out[name] = CoopImpedanceResidualEnv(base_config, mismatch=mismatch, record=True, controller=ctrl)
    return out


def run_episodes(env: CoopImpedanceResidualEnv, act: Act, seeds: list[int], label: str) -> list[Rollout]:
    """:func:`episode` of ``act`` on ``env`` for each reset seed, with a tqdm progress bar named ``label``."""
    from tqdm import tqdm

    return [episode(env, act, s) for s in tqdm(seeds, desc=label, unit="ep")]


def episode_scorer(env: CoopImpedanceResidualEnv) -> Callable[[Rollout], dict[str, float]]:
    """:func:`tracking_metrics` with the contact start and commanded-force profile of ``env``'s scenario."""
    contact = env.scenario.contact
    start = contact.ramp.start if contact is not None else None
    horizon = commanded_force_profile(env)
    return lambda r: tracking_metrics(r, start, horizon)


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
    variant: str | None = None,
    seed_base: int = HELD_OUT_SEED_BASE,
) -> tuple[dict[str, Any], dict[str, Rollout]]:
    """Agent and baselines on ``episodes`` held-out episodes of ``mismatch``: summary and first rollouts.

    ``model_path``: a model.zip, or :data:`ZERO_RESIDUAL`. ``scenario`` / ``controller`` replace the
    run's env scenario / base controller (None: the run's); ``arm_model`` the arms (see
    :func:`agent_env_config`; None: the run's); ``variant`` the base controller's variant, for agent
    and baselines alike (only with :data:`ZERO_RESIDUAL`; None: the default env's, robust);
    ``fallback_sigma`` the envelope of the fallback to the base (:mod:`coop_envs.agents.fallback`;
    None: the run's; ``math.inf``: none). ``seed_base``: episode k's reset seed is seed_base + seed +
    k (default the held-out HELD_OUT_SEED_BASE; design work passes a training-mix base, e.g. 95000).
    The document's ``fallback`` gives its sigma and the fraction of the agent's decisions that fell
    back (null without one).
    """
    if episodes < 1:
        raise ConfigError(f"episodes: expected >= 1, got {episodes}")
    mm = mismatch if isinstance(mismatch, MismatchConfig) else load_mismatch(mismatch)
    env_config = evaluation_env_config(model_path, scenario, controller, arm_model, variant)
    act, fallback = (None, None) if str(model_path) == ZERO_RESIDUAL else agent_policy(model_path, fallback_sigma)[1:]
    agent_env = CoopImpedanceResidualEnv(env_config, mismatch=mm, record=True)
    if act is None:
        act = zero_policy(agent_env.action_space.shape)
    seeds = held_out_seeds(seed, episodes, seed_base)
    rollouts = {"agent": run_episodes(agent_env, act, seeds, f"{mm.name} / agent")}
    for name, env in baseline_envs(env_config, mm, baselines).items():
        rollouts[name] = run_episodes(env, zero_policy(env.action_space.shape), seeds, f"{mm.name} / {name}")
    score = episode_scorer(agent_env)
    per_ep = {k: [score(r) for r in v] for k, v in rollouts.items()}
    doc = {
        "model": str(model_path),
        "name": mm.name,
        "mismatch": str(mismatch) if not isinstance(mismatch, MismatchConfig) else mm.name,
        "scenario": agent_env.scenario.name,
        "arm_model": env_config.arm_model,
        "controller": agent_env.controller_config.name,
        "variant": env_config.variant,
        "episodes": episodes,
        "seeds": seeds,
        "summary": summarize(per_ep),
        "per_episode": per_ep,
        "fallback": None if fallback is None else {"sigma": fallback.sigma, "fraction": fallback.fraction},
    }
    return doc, {k: v[0] for k, v in rollouts.items()}


def stratified_summary(docs: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """:func:`summarize` over the episodes of several evaluation documents (mismatch name -> document,
    the same policies), each document a stratum of the bootstrap (rliable's tasks)."""
    names = list(docs)
    policies = list(docs[names[0]]["per_episode"])
    runs = {p: [ep for n in names for ep in docs[n]["per_episode"][p]] for p in policies}
    return summarize(runs, strata=[n for n in names for _ in docs[n]["per_episode"][policies[0]]])


COMPARISON_KEYS = ("improvement", "improvement_ci95", "improvement_over")


def _ci(value: float, ci: tuple[float, float], scale: float = 1.0, fmt: str = ".4g") -> str:
    return f"{scale * value:{fmt}} [{scale * ci[0]:{fmt}}, {scale * ci[1]:{fmt}}]"


def print_summary(title: str, summary: dict[str, dict[str, Any]]) -> None:
    """Per metric (whole-episode ones first) every policy's IQM and mean with 95% CIs, and the agent
    against each baseline: IQM and mean gain (%) and the probability of improvement; then the rates
    (ended early, contact force settled) per policy."""
    print(f"\n== {title} ==")
    names = [k for k in next(iter(summary.values())) if k not in COMPARISON_KEYS]
    head = (f"  {'policy':<18}{'IQM [95% CI]':>32}{'mean [95% CI]':>32}{'agent IQM gain % [CI]':>26}"
            f"{'agent mean gain % [CI]':>26}{'P(agent better) [CI]':>24}")
    for m, s in summary.items():
        if m in RATE_METRICS:
            continue
        print(f"{m}" + (" (whole episode: the primary read)" if m in PRIMARY_METRICS else ""))
        print(head)
        for name in names:
            cell = s[name]
            row = f"  {name:<18}{_ci(cell['iqm'], cell['iqm_ci95']):>32}{_ci(cell['mean'], cell['ci95']):>32}"
            c = s.get("improvement_over", {}).get(name)
            if c is not None:
                row += (f"{_ci(c['iqm'], c['iqm_ci95'], 100, '+.1f'):>26}{_ci(c['mean'], c['ci95'], 100, '+.1f'):>26}"
                        f"{_ci(c['probability'], c['probability_ci95'], 1, '.2f'):>24}")
            print(row)
    rates = [m for m in RATE_METRICS if m in summary]
    if rates:
        print("rates, % of episodes [95% CI]: terminated = ended early; contact_force_settled = within "
              f"{100 * SETTLE_TOLERANCE:g}% of the command over the last {1000 * SETTLE_WINDOW:g} ms")
        print(f"  {'policy':<18}" + "".join(f"{m:>32}" for m in rates))
        for name in names:
            print(f"  {name:<18}" + "".join(f"{_ci(summary[m][name]['mean'], summary[m][name]['ci95'], 100, '.0f'):>32}"
                                          for m in rates))


def safe_name(name: str) -> str:
    """``name`` usable as a file-name part: anything but letters, digits, '-', '_', '.' becomes '_'."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name).strip(".") or "mismatch"


def cmd_evaluate_agent(args: Any) -> int:
    """The ``--policy residual`` branch of ``coop-envs evaluate``: tables, evaluation.json, figures.

    evaluation.json maps each mismatch config's ``name`` to its document; figure_NAME.png per config;
    with several configs also overall.json, their episodes pooled (:func:`stratified_summary`).
    """
    if args.model != ZERO_RESIDUAL:  # a network to run: torch (seconds to import), one thread
        import torch

        torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    docs: dict[str, Any] = {}
    for mm in check_mismatches(args.mismatch):
        doc, first = evaluate_agent(
            args.model, mm, args.episodes, args.seed, scenario=args.scenario, controller=args.controller,
            arm_model=args.arm_model, fallback_sigma=args.fallback_sigma, variant=args.variant,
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
    if len(docs) > 1:
        overall = stratified_summary(docs)
        print_summary(f"all {len(docs)} mismatch configs (stratified bootstrap, one stratum per config)", overall)
        (out / "overall.json").write_text(json.dumps({"mismatches": list(docs), "summary": overall}, indent=2,
                                                     allow_nan=True))
        print(f"wrote {out / 'overall.json'}")
    return 0
