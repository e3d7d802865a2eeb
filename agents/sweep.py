"""Sweeps of training + held-out evaluation runs on Ray Tune (``coop-envs sweep``).

A sweep is described by a :class:`SweepConfig` (``configs/sweep/NAME.yaml``, strict YAML): a base
training config (``configs/train/NAME.yaml``), fixed ``overrides``, named ``variants`` (override sets,
e.g. ablations, crossed with the grid), a ``grid`` and/or a search
``space`` over any :class:`~coop_envs.agents.train.TrainConfig` field, written as dotted paths
(``seed``, ``algorithm``, ``learning_rate``, ``env.mismatch``, ``env.decision_hz``, ``env.reward.pose``
...), the search algorithm (``grid``, ``random`` or ``optuna`` through Tune's ``OptunaSearch``), the
resources of a trial and the held-out evaluation run at its end.

Each trial calls the project's own :func:`coop_envs.agents.train.train` (with a callback that reports
the learning curve and a checkpoint to Tune every ``report_every`` decisions) and then
:func:`coop_envs.agents.evaluate.evaluate_agent` on every evaluation mismatch: the same held-out
episodes (reset seeds ``HELD_OUT_SEED_BASE + seed + k``) as ``coop-envs evaluate --policy residual``.
A trial's metrics are, per evaluation mismatch M, ``M/contact_force_improvement`` and
``M/internal_wrench_improvement`` (1 - agent/cascade of the RMS errors, as the evaluation reports
them), the agent's and the cascade's RMS errors, and ``score``: the mean over the mismatches of the
mean of the two improvements (the default objective).

Fault tolerance is Tune's: a trial that dies is restarted from its last checkpoint up to
``max_failures`` times; ``--resume`` restores the experiment (``OUT/tune``) with
``Tuner.restore``, so finished trials are kept and unfinished ones continue from their checkpoints.

Ray is imported only inside the functions that run a sweep: the core package, ``gym.make`` and the
rest of the CLI never import it. Without an address Ray starts embedded on this machine, on the
loopback interface, with the dashboard off and usage statistics off (unless ``RAY_USAGE_STATS_ENABLED``
is set); ``address="auto"`` or ``"ray://host:port"`` attaches to a running cluster (its storage must
then be visible to every node at the same ``--out`` path).

Outputs in ``OUT``: ``sweep.json`` (every trial: parameters, full training config, metrics, status,
attempts, wall time, checkpoint and model paths, learning curve), ``sweep.md`` (per configuration and
evaluation mismatch, over seeds: mean and 95% bootstrap CI of the contact-force and internal-wrench
improvements; the best configuration), ``curves/*.png`` (learning curves per configuration, one line
per seed), ``sweep_config.yaml`` (the config as run) and ``tune/`` (Tune's experiment state).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import socket
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from coop_envs.agents.mismatch import load_mismatch
from coop_envs.agents.train import TrainConfig, save_model, vecnormalize_path

from coop_envs.config import CONFIG_ROOT, load_named, non_negative, positive, replace_nested, to_dict
from coop_envs.errors import ConfigError, CoopEnvsError

SWEEP_DIR = CONFIG_ROOT / "sweep"
TRAIN_DIR = CONFIG_ROOT / "train"
EXPERIMENT = "tune"  # Tune's experiment directory inside the sweep's --out
IMPROVEMENTS = {"contact_force": "contact_force_error_rms", "internal_wrench": "internal_wrench_error_rms"}
VARIANT = "variant"  # the trial parameter that names one of SweepConfig.variants
MANAGED = ("torch_threads", "progress_bar")  # set by the sweep (resources), not by grid/space/overrides


@dataclass(frozen=True)
class Distribution:
    """A search-space dimension: exactly one of ``uniform`` [low, high], ``loguniform`` [low, high]
    (both > 0), ``randint`` [low, high) (integers) or ``choice`` (a list of values)."""

    uniform: tuple[float, float] | None = None
    loguniform: tuple[float, float] | None = None
    randint: tuple[int, int] | None = None
    choice: tuple[Any, ...] | None = None

    def __post_init__(self) -> None:
        given = [f.name for f in dataclasses.fields(self) if getattr(self, f.name) is not None]
        if len(given) != 1:
            raise ConfigError(f"expected exactly one of uniform, loguniform, randint, choice, got {given or 'none'}")
        for name in ("uniform", "loguniform", "randint"):
            r = getattr(self, name)
            if r is not None and not r[0] < r[1]:
                raise ConfigError(f"{name}: expected [low, high] with low < high, got {list(r)}")
        if self.loguniform is not None:
            positive("loguniform[0]", self.loguniform[0])
        if self.choice is not None and not self.choice:
            raise ConfigError("choice: expected at least one value")

    def corners(self) -> tuple[Any, ...]:
        """Values that bound the dimension (each is validated before a sweep starts)."""
        if self.choice is not None:
            return self.choice
        if self.randint is not None:
            return (self.randint[0], self.randint[1] - 1)
        return tuple(self.uniform or self.loguniform or ())

    def tune_domain(self) -> Any:
        """The Ray Tune sampling domain of this dimension."""
        from ray import tune

        if self.uniform is not None:
            return tune.uniform(*self.uniform)
        if self.loguniform is not None:
            return tune.loguniform(*self.loguniform)
        if self.randint is not None:
            return tune.randint(*self.randint)
        return tune.choice(list(to_dict(v) for v in self.choice or ()))


@dataclass(frozen=True)
class Resources:
    """What one trial gets: ``cpus`` reserved in Ray, ``torch_threads`` (overrides the training
    config's), and at most ``max_concurrent_trials`` trials at once (0: as many as the CPUs allow)."""

    cpus: float = 1.0
    torch_threads: int = 1
    max_concurrent_trials: int = 0

    def __post_init__(self) -> None:
        positive("cpus", self.cpus)
        positive("torch_threads", self.torch_threads)
        non_negative("max_concurrent_trials", self.max_concurrent_trials)


@dataclass(frozen=True)
class Evaluation:
    """The held-out evaluation at the end of every trial (as ``coop-envs evaluate --policy residual``):
    ``episodes`` episodes of each mismatch config, reset seeds HELD_OUT_SEED_BASE + ``seed`` + k."""

    mismatches: tuple[str, ...] = ("nominal",)
    episodes: int = 20
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.mismatches:
            raise ConfigError("mismatches: expected at least one mismatch config")
        positive("episodes", self.episodes)
        non_negative("seed", self.seed)


@dataclass(frozen=True)
class SweepConfig:
    """A sweep (see the module docstring). ``grid``: dotted TrainConfig path -> values (Tune's
    grid_search; every combination is a trial, repeated ``num_samples`` times); ``space``: dotted path
    -> :class:`Distribution` (``random``: ``num_samples`` draws per grid point; ``optuna``:
    ``num_samples`` trials chosen by Optuna's sampler, no grid). ``metric``/``mode``: the objective
    (``score`` or any reported metric, e.g. ``randomized/contact_force_improvement``).
    ``report_every`` [decisions]: learning-curve report and Tune checkpoint interval.
    ``max_failures``: restarts of a trial that dies (from its last checkpoint). ``variants``: named
    sets of dotted overrides (e.g. the ablations ``{joint_torque: {env.residual: joint_torque}}``),
    crossed with the grid as the trial parameter ``variant``; each is one configuration of the table."""

    name: str
    description: str = ""
    train: str = "residual_mfid_ppo_fallback"  # configs/train/NAME.yaml or a YAML path
    overrides: dict[str, Any] = field(default_factory=dict)
    variants: dict[str, dict[str, Any]] = field(default_factory=dict)
    grid: dict[str, tuple[Any, ...]] = field(default_factory=dict)
    space: dict[str, Distribution] = field(default_factory=dict)
    search: Literal["grid", "random", "optuna"] = "grid"
    num_samples: int = 1
    search_seed: int = 0
    metric: str = "score"
    mode: Literal["max", "min"] = "max"
    resources: Resources = field(default_factory=Resources)
    evaluation: Evaluation = field(default_factory=Evaluation)
    max_failures: int = 2
    report_every: int = 1000

    def __post_init__(self) -> None:
        positive("num_samples", self.num_samples)
        positive("report_every", self.report_every)
        non_negative("max_failures", self.max_failures)
        for key, values in self.grid.items():
            if not values:
                raise ConfigError(f"grid.{key}: expected a non-empty list of values")
        both = sorted(set(self.grid) & set(self.space))
        if both:
            raise ConfigError(f"{both[0]!r}: expected in grid or in space, got both")
        if VARIANT in self.grid or VARIANT in self.space:
            raise ConfigError(f"{VARIANT!r}: expected under variants, got it in grid or space")
        if self.search == "optuna" and self.variants:
            raise ConfigError("search 'optuna' takes no variants (Optuna searches the space only)")
        keyed = [("overrides", self.overrides), ("grid", self.grid), ("space", self.space)]
        keyed += [(f"variants.{name}", v) for name, v in self.variants.items()]
        for where, keys in keyed:
            managed = sorted(set(keys) & set(MANAGED))
            if managed:
                raise ConfigError(f"{where}.{managed[0]}: set by the sweep (resources.torch_threads, no progress bar)")
        if self.search == "grid" and self.space:
            raise ConfigError("search 'grid' takes no space; use search 'random' or 'optuna' for a space")
        if self.search == "optuna" and (self.grid or not self.space):
            raise ConfigError("search 'optuna' expected a space and no grid (put seeds in the space as a choice)")


def load_sweep_config(name_or_path: str | Path) -> SweepConfig:
    """A :class:`SweepConfig` by name (configs/sweep/NAME.yaml) or YAML path."""
    return load_named(SweepConfig, SWEEP_DIR, name_or_path, "sweep config")


def _nested(flat: dict[str, Any]) -> dict[str, Any]:
    """{"env.mismatch": x, "seed": 1} -> {"env": {"mismatch": x}, "seed": 1} (nested mappings merge)."""
    out: dict[str, Any] = {}

    def put(dst: dict[str, Any], path: list[str], value: Any) -> None:
        head, *rest = path
        if not rest:
            if isinstance(value, dict) and isinstance(dst.get(head), dict):
                for k, v in value.items():
                    put(dst[head], [k], v)
            else:
                dst[head] = value
            return
        sub = dst.setdefault(head, {})
        if not isinstance(sub, dict):
            raise ConfigError(f"{'.'.join(path)}: {head!r} is set both as a value and as a mapping")
        put(sub, rest, value)

    for key, value in flat.items():
        put(out, key.split("."), to_dict(value))
    return out


def base_train_config(config: SweepConfig) -> TrainConfig:
    """The sweep's training config before the trial's parameters: base YAML + overrides + resources."""
    base = load_named(TrainConfig, TRAIN_DIR, config.train, "training config")
    base = replace_nested(base, _nested(config.overrides), "overrides")
    return replace(base, torch_threads=config.resources.torch_threads, progress_bar=False)


def trial_train_config(config: SweepConfig, base: TrainConfig, params: dict[str, Any]) -> TrainConfig:
    """The TrainConfig of one trial: ``base``, then the overrides of its ``variant`` (if the sweep has
    variants), then the trial's other dotted parameters."""
    rest = dict(params)
    if VARIANT in rest:
        name = rest.pop(VARIANT)
        base = replace_nested(base, _nested(config.variants[name]), f"variants.{name}")
    return replace_nested(base, _nested(rest), "trial")


def _validation_points(config: SweepConfig) -> list[dict[str, Any]]:
    """Parameter sets covering every grid value and every space bound (checked before Ray starts)."""
    points: list[dict[str, Any]] = [{VARIANT: name} for name in config.variants] or [{}]
    for key, values in config.grid.items():
        points = [{**p, key: v} for p in points for v in values]
    for key, dist in config.space.items():
        points = [{**p, key: v} for p in points for v in dist.corners()]
    return points


def validate(config: SweepConfig) -> TrainConfig:
    """Every trial configuration the sweep can produce is a valid TrainConfig with known mismatch
    configs, and no evaluation mismatch is trained on (held out means held out). Returns the base."""
    base = base_train_config(config)
    training_mismatches = set()
    for params in _validation_points(config):
        training_mismatches.add(load_mismatch(trial_train_config(config, base, params).env.mismatch).name)
    for name in config.evaluation.mismatches:
        if load_mismatch(name).name in training_mismatches:
            raise ConfigError(
                f"evaluation.mismatches: {name!r} is also a training mismatch of this sweep; "
                "held-out evaluation needs mismatch configs the agents are not trained on"
            )
    return base


# ----------------------------------------------------------------------------------------------
# The trial (runs in a Ray worker process)


def _report_callback(every: int, checkpoint_dir: Path, save_replay_buffer: bool, objective: str) -> Any:
    """An SB3 callback reporting the learning curve and a resumable checkpoint to Tune every ``every``
    decisions: decisions, mean return of the last (up to 100) finished training episodes, wall time,
    and the ``objective`` as NaN (Tune and its searchers expect it in every report; it exists only
    after the evaluation)."""
    from ray import tune
    from stable_baselines3.common.callbacks import BaseCallback

    class TuneReport(BaseCallback):
        def _on_training_start(self) -> None:
            self.last = self.num_timesteps
            self.t0 = time.perf_counter()

        def _on_step(self) -> bool:
            if self.num_timesteps - self.last >= every:
                self.last = self.num_timesteps
                self.report()
            return True

        def report(self) -> None:
            returns = [e["r"] for e in self.model.ep_info_buffer or ()]
            metrics = {
                "decisions": int(self.num_timesteps),
                "ep_return_mean": float(np.mean(returns)) if returns else float("nan"),
                "train_wall_s": time.perf_counter() - self.t0,
                objective: float("nan"),
            }
            shutil.rmtree(checkpoint_dir, ignore_errors=True)
            checkpoint_dir.mkdir(parents=True)
            n = self.num_timesteps
            save_model(self.model, checkpoint_dir / f"model_{n}_steps.zip")  # with its VecNormalize statistics
            if save_replay_buffer and hasattr(self.model, "replay_buffer"):
                self.model.save_replay_buffer(checkpoint_dir / f"model_replay_buffer_{n}_steps.pkl")
            tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(str(checkpoint_dir)))

    return TuneReport()


def _steps(checkpoint: Path) -> int:
    """The decisions of an SB3 checkpoint file named model_N_steps.zip."""
    return int(checkpoint.stem.split("_")[-2])


def _resume_point(checkpoint_dir: Path) -> Path | None:
    """The SB3 model file of a Tune checkpoint directory (None if it holds none)."""
    models = sorted(checkpoint_dir.glob("model_*_steps.zip"), key=_steps)
    return models[-1] if models else None


def trial_metrics(docs: list[dict[str, Any]]) -> dict[str, float]:
    """A trial's flat metrics from its evaluation documents (one per mismatch, evaluate_agent's form)."""
    metrics: dict[str, float] = {}
    scores = []
    for doc in docs:
        name = doc.get("name", doc["mismatch"])
        imps = []
        for short, metric in IMPROVEMENTS.items():
            s = doc["summary"][metric]
            agent, cascade = s["agent"]["mean"], s["cascade"]["mean"]
            imp = 1.0 - agent / cascade if cascade != 0 else float("nan")
            metrics[f"{name}/{short}_improvement"] = imp
            metrics[f"{name}/{short}_agent"] = agent
            metrics[f"{name}/{short}_cascade"] = cascade
            imps.append(imp)
        scores.append(float(np.mean(imps)))
    metrics["score"] = float(np.mean(scores))
    return metrics


def trial_dirname(trial_id: str) -> str:
    """The directory name of a trial inside the experiment (Tune's and ours)."""
    return f"trial_{trial_id}"


def run_trial(params: dict[str, Any], sweep: SweepConfig, base: TrainConfig, experiment: str) -> None:
    """One trial: train with the project's ``train`` (reporting to Tune), then the held-out evaluation.

    Its directory ``experiment/trial_ID`` (Tune's trial directory in the sweep's storage) gets
    ``attempts.log`` (one line per start: pid, time, resumed-from), ``run/`` (the training run
    directory, as ``coop-envs train`` writes it) and ``evaluation.json``; a restart continues from
    the last Tune checkpoint.
    """
    import torch
    from coop_envs.agents.evaluate import evaluate_agent
    from coop_envs.agents.train import train
    from ray import tune

    torch.set_num_threads(sweep.resources.torch_threads)
    trial_dir = Path(experiment) / trial_dirname(tune.get_context().get_trial_id())
    trial_dir.mkdir(parents=True, exist_ok=True)
    config = trial_train_config(sweep, base, params)
    run_dir = trial_dir / "run"
    staging = trial_dir / "staging"
    resume: Path | None = None
    checkpoint = tune.get_checkpoint()
    if checkpoint is not None:
        with checkpoint.as_directory() as d:
            point = _resume_point(Path(d))
            if point is not None:  # copy out: Tune may delete the checkpoint it handed us
                staging_resume = trial_dir / "resume"
                shutil.rmtree(staging_resume, ignore_errors=True)
                staging_resume.mkdir()
                for f in Path(d).iterdir():
                    shutil.copy2(f, staging_resume / f.name)
                resume = staging_resume / point.name
    if resume is None:  # a fresh start: nothing of an earlier attempt survives
        shutil.rmtree(run_dir, ignore_errors=True)
    with (trial_dir / "attempts.log").open("a") as log:
        log.write(json.dumps({"pid": os.getpid(), "time": time.time(), "resumed_from": str(resume or "")}) + "\n")
    t0, cpu0 = time.perf_counter(), time.process_time()
    callback = _report_callback(sweep.report_every, staging, config.save_replay_buffer, sweep.metric)
    model = train(config, run_dir, resume, callbacks=[callback])
    train_s = time.perf_counter() - t0
    ev = sweep.evaluation
    docs = [evaluate_agent(model, m, ev.episodes, ev.seed)[0] for m in ev.mismatches]
    (trial_dir / "evaluation.json").write_text(json.dumps(docs, indent=2, allow_nan=True))
    run = json.loads((run_dir / "run.json").read_text())
    metrics: dict[str, Any] = {
        **trial_metrics(docs),
        "decisions": int(run["env_decisions"]) + (_steps(resume) if resume else 0),
        "train_wall_s": train_s,
        "eval_wall_s": time.perf_counter() - t0 - train_s,
        "cpu_s": time.process_time() - cpu0,  # this process's CPU time for training + evaluation
        "model": str(model),
        "finished": True,
    }
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    shutil.copy2(model, staging / "model.zip")
    if vecnormalize_path(model).exists():
        shutil.copy2(vecnormalize_path(model), vecnormalize_path(staging / "model.zip"))
    shutil.copy2(run_dir / "config.yaml", staging / "config.yaml")
    tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(str(staging)))


# ----------------------------------------------------------------------------------------------
# The driver


def _param_space(config: SweepConfig) -> dict[str, Any]:
    from ray import tune

    space: dict[str, Any] = {k: tune.grid_search([to_dict(v) for v in vs]) for k, vs in config.grid.items()}
    space.update({k: d.tune_domain() for k, d in config.space.items()})
    if config.variants:
        space[VARIANT] = tune.grid_search(list(config.variants))
    return space


CONNECT_TIMEOUT_S = 5.0  # [s] to reach a cluster's address before Ray is asked to attach


def check_address(address: str | None) -> None:
    """Raise CoopEnvsError unless ``address`` is None (embedded), ``auto``, or ``ray://HOST:PORT`` /
    ``HOST:PORT`` accepting a TCP connection within CONNECT_TIMEOUT_S (Ray's own client retries for
    about half a minute and then raises a traceback)."""
    if address is None or address == "auto":
        return
    hostport = address.removeprefix("ray://")
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise CoopEnvsError(f"--address: expected auto, ray://HOST:PORT or HOST:PORT, got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        raise CoopEnvsError(f"--address: expected a reachable Ray cluster, got {address!r} "
                            f"({exc.strerror or exc or 'timed out'} within {CONNECT_TIMEOUT_S:g} s)") from None


def _init_ray(address: str | None) -> None:
    """Start Ray embedded (loopback, no dashboard) or attach to the cluster at ``address``."""
    if address is None:
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        # Bind every embedded Ray service to 127.0.0.1 (Ray otherwise picks the routable address).
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    import ray

    if ray.is_initialized():
        return
    if address is None:
        ray.init(address="local", include_dashboard=False, configure_logging=False)
        return
    try:
        ray.init(address=address)
    except (ConnectionError, RuntimeError, ValueError) as exc:  # e.g. auto with no cluster running
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CoopEnvsError(f"--address: cannot attach to the Ray cluster at {address!r}: {first}") from None


def _tuner(config: SweepConfig, base: TrainConfig, experiment: Path, resume: bool) -> Any:
    from ray import tune

    trainable = tune.with_resources(
        tune.with_parameters(run_trial, sweep=config, base=base, experiment=str(experiment)),
        {"cpu": config.resources.cpus},
    )
    if resume:
        return tune.Tuner.restore(str(experiment), trainable=trainable, resume_errored=True)
    if config.search == "optuna":
        from ray.tune.search.optuna import OptunaSearch

        search_alg: Any = OptunaSearch(metric=config.metric, mode=config.mode, seed=config.search_seed)
    else:
        from ray.tune.search import BasicVariantGenerator

        # Tune ignores TuneConfig.max_concurrent_trials for a BasicVariantGenerator passed in: set it here.
        search_alg = BasicVariantGenerator(
            random_state=config.search_seed, max_concurrent=config.resources.max_concurrent_trials
        )
    return tune.Tuner(
        trainable,
        param_space=_param_space(config),
        tune_config=tune.TuneConfig(
            metric=config.metric,
            mode=config.mode,
            search_alg=search_alg,
            num_samples=config.num_samples,
            max_concurrent_trials=config.resources.max_concurrent_trials or None,
            trial_dirname_creator=lambda trial: trial_dirname(trial.trial_id),
        ),
        run_config=tune.RunConfig(
            name=experiment.name,
            storage_path=str(experiment.parent),
            failure_config=tune.FailureConfig(max_failures=config.max_failures),
            checkpoint_config=tune.CheckpointConfig(num_to_keep=1),
        ),
    )


def _finite(x: Any) -> bool:
    return isinstance(x, int | float) and math.isfinite(x)


def collect(results: Any, config: SweepConfig, base: TrainConfig) -> list[dict[str, Any]]:
    """The sweep.json trial records of a Tune ResultGrid."""
    trials = []
    for result in results:
        trial_config = result.config or {}  # None for a trial that never started
        params = {k: trial_config[k] for k in (VARIANT, *config.grid, *config.space) if k in trial_config}
        metrics = dict(result.metrics or {})
        finished = bool(metrics.get("finished")) and result.error is None
        curve: list[list[float]] = []
        df = result.metrics_dataframe
        if df is not None and "ep_return_mean" in df:
            rows = df[df["finished"] != True] if "finished" in df else df  # noqa: E712 - pandas mask
            curve = [[int(d), float(r), float(w)] for d, r, w in
                     zip(rows["decisions"], rows["ep_return_mean"], rows["train_wall_s"], strict=True)]
        attempts_log = Path(result.path or ".") / "attempts.log"
        attempts = len(attempts_log.read_text().splitlines()) if result.path and attempts_log.exists() else 0
        evaluated = {k: v for k, v in metrics.items() if "/" in k or k == "score"} if finished else {}
        trials.append({
            "trial_id": metrics.get("trial_id", Path(result.path or "").name.removeprefix("trial_")),
            "status": "finished" if finished else ("errored" if result.error is not None else "unfinished"),
            "params": params,
            "config": to_dict(trial_train_config(config, base, params)),
            "metrics": evaluated,
            "finite": finished and all(_finite(v) for v in evaluated.values()),
            "decisions": metrics.get("decisions"),
            "wall_time_s": metrics.get("time_total_s"),
            "train_wall_s": metrics.get("train_wall_s"),
            "eval_wall_s": metrics.get("eval_wall_s"),
            "cpu_s": metrics.get("cpu_s"),
            "attempts": attempts,
            "checkpoint": result.checkpoint.path if result.checkpoint is not None else None,
            "model": metrics.get("model"),
            "path": result.path,
            "error": None if result.error is None else (str(result.error).splitlines() or [repr(result.error)])[0],
            "curve": curve,
        })
    return sorted(trials, key=lambda t: json.dumps(t["params"], sort_keys=True))


def configuration_key(params: dict[str, Any]) -> str:
    """The configuration a trial belongs to: its parameters except the seed (compact, stable)."""
    rest = {k: v for k, v in sorted(params.items()) if k != "seed"}
    return ", ".join(f"{k}={json.dumps(v)}" for k, v in rest.items()) or "(base)"


def aggregate(trials: list[dict[str, Any]], config: SweepConfig) -> list[dict[str, Any]]:
    """Per configuration and evaluation mismatch, over the finished trials (seeds): mean and 95%
    bootstrap CI of each improvement, and the configuration's mean score."""
    from coop_envs.agents.stats import mean_interval

    groups: dict[str, list[dict[str, Any]]] = {}
    for t in trials:
        if t["status"] == "finished":
            groups.setdefault(configuration_key(t["params"]), []).append(t)
    rows = []
    for key, members in groups.items():
        names = sorted({k.split("/")[0] for t in members for k in t["metrics"] if "/" in k})
        per_mismatch = {}
        for name in names:
            cells = {}
            for short in IMPROVEMENTS:
                values = np.array([t["metrics"][f"{name}/{short}_improvement"] for t in members])
                lo, hi = mean_interval(values)
                cells[short] = {"mean": float(np.mean(values)), "ci95": [lo, hi], "n": len(values)}
            per_mismatch[name] = cells
        rows.append({
            "configuration": key,
            "params": {k: v for k, v in members[0]["params"].items() if k != "seed"},
            "seeds": sorted(t["params"].get("seed", t["config"]["seed"]) for t in members),
            "score": float(np.mean([t["metrics"]["score"] for t in members])),
            "objective": float(np.mean([t["metrics"].get(config.metric, float("nan")) for t in members])),
            "per_mismatch": per_mismatch,
        })
    return sorted(rows, key=lambda r: -r["objective"] if config.mode == "max" else r["objective"])


def _pct(cell: dict[str, Any]) -> str:
    lo, hi = cell["ci95"]
    return f"{100 * cell['mean']:+.1f}% [{100 * lo:+.1f}, {100 * hi:+.1f}]"


def write_markdown(path: Path, config: SweepConfig, trials: list[dict[str, Any]], rows: list[dict[str, Any]],
                   wall_s: float) -> None:
    """sweep.md: the aggregated table and the best configuration."""
    finished = sum(t["status"] == "finished" for t in trials)
    ev = config.evaluation
    lines = [
        f"# Sweep `{config.name}`",
        "",
        config.description,
        "",
        f"Training config `{config.train}`; {len(trials)} trials ({finished} finished), search `{config.search}`; "
        f"driver wall time {wall_s:.0f} s. Evaluation: {ev.episodes} held-out episodes per mismatch, "
        f"seed {ev.seed}. Improvement = 1 - agent/cascade of the RMS error (positive = the agent is better); "
        "mean over the seeds of a configuration, 95% percentile-bootstrap CI over the seeds.",
        "",
        "| configuration | seeds | eval mismatch | contact-force improvement | internal-wrench improvement |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        for name, cells in r["per_mismatch"].items():
            lines.append(f"| {r['configuration']} | {len(r['seeds'])} | {name} | {_pct(cells['contact_force'])} | "
                         f"{_pct(cells['internal_wrench'])} |")
    lines.append("")
    if rows:
        best = rows[0]
        lines += [f"**Best configuration** ({config.metric}, {config.mode}): `{best['configuration']}`, "
                  f"{config.metric} = {best['objective']:.4g} over seeds {best['seeds']}.", ""]
    failed = [t for t in trials if t["status"] != "finished"]
    for t in failed:
        lines.append(f"- trial {t['trial_id']} {t['status']}: {t['params']} {t['error'] or ''}")
    path.write_text("\n".join(lines) + "\n")


def plot_curves(directory: Path, trials: list[dict[str, Any]]) -> list[Path]:
    """One learning-curve figure per configuration (mean training return against decisions, a line
    per seed); returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[str, list[dict[str, Any]]] = {}
    for t in trials:
        groups.setdefault(configuration_key(t["params"]), []).append(t)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, (key, members) in enumerate(sorted(groups.items())):
        fig, ax = plt.subplots(figsize=(6, 3.5))
        for t in members:
            if t["curve"]:
                d, r, _ = zip(*t["curve"], strict=True)
                ax.plot(d, r, marker=".", label=f"seed {t['params'].get('seed', t['config']['seed'])}")
        ax.set_xlabel("decisions")
        ax.set_ylabel("mean training episode return")
        ax.set_title(key, fontsize=8)
        if ax.lines:
            ax.legend(fontsize=7)
        fig.tight_layout()
        path = directory / f"config_{i}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths


def run_sweep(config: SweepConfig, out: Path, address: str | None = None, resume: bool = False) -> dict[str, Any]:
    """Run (or ``resume``) ``config`` into ``out``; returns the sweep.json document."""
    base = validate(config)
    check_address(address)
    out = out.resolve()
    experiment = out / EXPERIMENT
    stored = out / "sweep_config.yaml"
    as_yaml = yaml.safe_dump(to_dict(config), sort_keys=False)
    if resume:
        if not stored.exists():
            raise CoopEnvsError(f"--resume: no sweep to resume in {out} (no sweep_config.yaml)")
        if stored.read_text() != as_yaml:
            raise CoopEnvsError(f"--resume: the config differs from the one {out} was started with ({stored})")
    elif stored.exists() or experiment.exists():
        raise CoopEnvsError(f"{out} already holds a sweep; pass --resume to continue it, or choose another --out")
    _init_ray(address)  # before anything is written: a cluster that refuses leaves no half-started sweep
    out.mkdir(parents=True, exist_ok=True)
    stored.write_text(as_yaml)
    from ray import tune

    if resume and not tune.Tuner.can_restore(str(experiment)):
        raise CoopEnvsError(f"--resume: {experiment} holds no restorable Tune experiment")
    t0, load0 = time.perf_counter(), os.getloadavg()[0]
    results = _tuner(config, base, experiment, resume).fit()
    wall = time.perf_counter() - t0
    trials = collect(results, config, base)
    rows = aggregate(trials, config)
    doc = {
        "name": config.name,
        "config": to_dict(config),
        "address": address or "embedded",
        "wall_time_s": wall,
        "load_average_1min": [load0, os.getloadavg()[0]],  # at start and end: context for the wall times
        "resumed": resume,
        "trials": trials,
        "aggregate": rows,
        "best": rows[0] if rows else None,
    }
    (out / "sweep.json").write_text(json.dumps(doc, indent=2, allow_nan=True))
    write_markdown(out / "sweep.md", config, trials, rows, wall)
    plot_curves(out / "curves", trials)
    return doc


def cmd_sweep(args: Any) -> int:
    """``coop-envs sweep --config YAML [--address ADDR] [--out DIR] [--resume]``."""
    config = load_sweep_config(args.config)
    out = Path(args.out) if args.out else Path("out") / "sweep" / config.name
    doc = run_sweep(config, out, args.address, args.resume)
    counts: dict[str, int] = {}
    for t in doc["trials"]:
        counts[t["status"]] = counts.get(t["status"], 0) + 1
    print(f"wrote {out / 'sweep.json'}, sweep.md and curves/: {counts} in {doc['wall_time_s']:.0f} s")
    if doc["best"] is not None:
        print(f"best configuration ({config.metric}): {doc['best']['configuration']} = {doc['best']['objective']:.4g}")
    if counts.get("finished", 0) != len(doc["trials"]):
        print(f"coop-envs sweep: not every trial finished; continue with --resume --out {out}", file=sys.stderr)
        return 1
    return 0


__all__ = [
    "Distribution",
    "Evaluation",
    "Resources",
    "SweepConfig",
    "aggregate",
    "load_sweep_config",
    "run_sweep",
    "validate",
]
