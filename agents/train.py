"""Training of residual (and from-scratch) agents with stable-baselines3 (``coop-envs train``).

A run is described by a :class:`TrainConfig` (``configs/train/NAME.yaml``, strict YAML). The run
directory gets ``config.yaml`` (the config as run, with the seed), ``run.json`` (seed, command,
package versions, wall time, env decisions/s and gradient steps/s), ``tb/`` (TensorBoard),
``checkpoints/`` (model and replay buffer every ``checkpoint_every`` decisions) and ``model.zip``.

The policy's output layer is zero-initialised (SAC: mean layer zero, log-std layer zero weights
and bias ``log_std_init``; TD3: the actor's last linear layer and its target; PPO: the action
net), so the residual starts at exactly zero and training begins from the cascade's behaviour.
SAC/TD3: before ``learning_starts`` decisions no gradient step is taken and the agent acts with
its own (zero-mean) policy, not uniformly at random as stable-baselines3 would; then for
``critic_warmup`` gradient steps only the critic learns (critic warm-up on base-policy
transitions), so the residual stays exactly zero until the critic has seen data.

Seeds: the vector env's worker k resets first with ``seed + k`` and then continues its own
generator; training seeds must stay below :data:`VALIDATION_SEED_BASE`, where the do-no-harm
validation seeds start (``VALIDATION_SEED_BASE + k``, training-distribution plants only); the
held-out evaluation seeds start at :data:`HELD_OUT_SEED_BASE`.

Scenarios: with ``scenarios`` set, worker k runs ``scenarios[k % len(scenarios)]`` (its own base
controller), so one run trains on several scenarios. ``normalize`` (PPO): a VecNormalize wrapper
(observations and rewards); its statistics are saved beside every model as ``NAME_vecnormalize.pkl``
and applied by :func:`coop_envs.agents.evaluate.load_policy`.

Do-no-harm selection (``eval_every`` > 0): every ``eval_every`` decisions the deterministic policy is
rolled out on ``eval_episodes`` validation episodes of the nominal plant and of ``eval_mismatch`` (a
training distribution, never a held-out one) beside the base controller on the same seeds. A
policy is admissible when its RMS contact-force and internal-wrench errors on nominal are each at
most (1 + ``harm_tolerance``) times the base's; ``model.zip`` is the admissible policy with the best
mean improvement on ``eval_mismatch`` (the initial, zero-residual policy when none beats it) and
``final_model.zip`` the last one. ``eval.json`` is the training curve (each evaluation's decisions,
wall time, metrics and score). With ``fallback_sigma`` the validation runs the policy as it is
deployed, with the fallback to the base outside the training envelope (:mod:`coop_envs.agents.fallback`;
the envelope is the VecNormalize statistics at that moment); the actions training collects are the
policy's own. With ``eval_process`` the validation runs in a spawned process on snapshots of the policy
(:mod:`coop_envs.agents.selection`): training does not wait for it, the curve and the selection are
the same. ``eval_process: auto`` (the default) does so when a core is free at the start
(:func:`validation_in_another_process`; ``run.json`` records the choice as ``validation_in_another_process``).

With ``constraint`` (PPO-Lagrangian, :mod:`coop_envs.agents.constrained`) every worker is wrapped in
:class:`~coop_envs.agents.constrained.LagrangianReward` and a callback updates the multiplier after each
rollout (``constraint.json``, TensorBoard ``constraint/*``).
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import json
import math
import os
import pickle
import platform
import random
import shlex
import shutil
import signal
import sys
import time
import warnings
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml
from coop_envs.agents.constrained import LagrangianReward, dual_ascent_callback
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv, ResidualEnvConfig
from coop_envs.agents.run_config import ALGORITHMS as ALGORITHMS
from coop_envs.agents.run_config import HELD_OUT_SEED_BASE as HELD_OUT_SEED_BASE
from coop_envs.agents.run_config import TRAIN_CONFIG_DIR as TRAIN_CONFIG_DIR
from coop_envs.agents.run_config import VALIDATION_SEED_BASE as VALIDATION_SEED_BASE
from coop_envs.agents.run_config import TrainConfig as TrainConfig
from coop_envs.agents.run_config import algorithm_class as algorithm_class
from coop_envs.agents.run_config import load_train_config as load_train_config
from coop_envs.agents.run_config import model_algorithm as model_algorithm
from coop_envs.agents.run_config import model_class as model_class
from coop_envs.agents.run_config import vecnormalize_path as vecnormalize_path

from coop_envs.config import to_dict
from coop_envs.errors import ConfigError
from coop_envs.paths import atomic_path, atomic_write_text, output_dir

PACKAGES = ("coop-envs", "stable-baselines3", "torch", "gymnasium", "mujoco", "pin", "numpy")
RUN_ENTRIES = ("config.yaml", "run.json", "model.zip", "checkpoints", "tb")  # what a run directory holds
# Fields a resumed run may change; every other field must equal the run's config.yaml.
RESUMABLE_CHANGES = frozenset({"total_timesteps", "time_limit_s", "progress_bar", "description", "eval_process"})


def package_versions() -> dict[str, str]:
    """Installed versions of the packages a run depends on (plus Python's)."""
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def check_env_names(config: TrainConfig) -> None:
    """Raise (UnknownNameError / ConfigError) unless the config's scenario, mismatch and controller load."""
    from coop_envs.agents.mismatch import load_mismatch
    from coop_envs.baselines.config import load_controller_config

    from coop_envs.scenarios import load_scenario

    load_scenario(config.env.scenario)
    load_mismatch(config.env.mismatch)
    if config.env.controller is not None:
        load_controller_config(config.env.controller)


def worker_env_config(config: TrainConfig, k: int) -> ResidualEnvConfig:
    """The env config of worker ``k``: ``config.env`` on ``scenarios[k % len]`` when scenarios are set."""
    if not config.scenarios:
        return config.env
    return replace(config.env, scenario=config.scenarios[k % len(config.scenarios)], controller=None)


def validation_envs(config: TrainConfig) -> tuple[ResidualEnvConfig, ...]:
    """The distinct env configs of the workers (:func:`worker_env_config`), in worker order: what the
    do-no-harm validation runs (one per scenario)."""
    return tuple(dict.fromkeys(worker_env_config(config, k) for k in range(config.n_envs)))


def make_vec_env(config: TrainConfig) -> Any:
    """The training vector env: ``n_envs`` workers of CoopImpedanceResidual-v1, seeded seed + k
    (Monitor-wrapped; with ``constraint`` in :class:`LagrangianReward`; ``vec_env: native``: the native vector
    env, :mod:`coop_envs.agents.sb3_vec_env`, in VecMonitor), in VecNormalize when ``normalize``."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    cls = SubprocVecEnv if config.vec_env == "subproc" and config.n_envs > 1 else DummyVecEnv
    native = config.vec_env == "native"

    def factory(k: int) -> Any:
        def make() -> Any:
            if cls is SubprocVecEnv:
                # a terminal's Ctrl-C reaches the whole process group: the workers ignore it, so that
                # the main process can stop training and save while they still run
                signal.signal(signal.SIGINT, signal.SIG_IGN)
            single = CoopImpedanceResidualEnv(worker_env_config(config, k))
            if native and config.constraint is None:
                env = single  # batched by CoopResidualVectorEnv, in VecMonitor
            else:
                env = Monitor(single)
                if config.constraint is not None:  # outside Monitor: the episode returns logged are the env's
                    env = LagrangianReward(env, config.constraint)
            env.action_space.seed(config.seed + k)
            return env

        return make

    if native:  # one compiled call per decision of all workers; VecMonitor records what Monitor does
        from coop_envs.agents.sb3_vec_env import SB3VecEnv
        from coop_envs.agents.vector_env import CoopResidualVectorEnv, CoopVectorEnv
        from stable_baselines3.common.vec_env import VecMonitor

        envs = [factory(k)() for k in range(config.n_envs)]
        if config.constraint is None:
            env = VecMonitor(SB3VecEnv(CoopResidualVectorEnv(envs)))
        else:  # the Lagrangian wrapper's own step per env, not batched
            env = SB3VecEnv(CoopVectorEnv(envs))
    else:
        env = cls([factory(k) for k in range(config.n_envs)])
    env.seed(config.seed)  # worker k's first reset uses seed + k
    if config.normalize:
        env = VecNormalize(env, norm_obs=True, norm_reward=True, clip_obs=10.0, gamma=config.gamma)
    return env


def build_model(config: TrainConfig, env: Any, tensorboard_log: str | None) -> Any:
    """A new SB3 model for ``config`` on ``env``, its policy output zero-initialised."""
    import numpy as np
    import torch
    from stable_baselines3.common.noise import NormalActionNoise

    common: dict[str, Any] = {
        "learning_rate": config.learning_rate,
        "gamma": config.gamma,
        "batch_size": config.batch_size,
        "seed": config.seed,
        "device": "cpu",
        "tensorboard_log": tensorboard_log,
        "verbose": 0,
    }
    arch = list(config.net_arch)
    if config.algorithm == "PPO":
        policy: Any = "MlpPolicy"
        kwargs: dict[str, Any] = {"net_arch": {"pi": arch, "vf": arch}, "log_std_init": config.log_std_init}
        if config.privileged_critic:  # the privileged part is the observation's last entries
            from coop_envs.agents.policies import PrivilegedCriticPolicy
            from coop_envs.agents.residual_env import privileged_size

            size = env.observation_space.shape[0]
            n_arms = int(env.get_attr("n_arms")[0])
            policy, kwargs["hidden"] = PrivilegedCriticPolicy, (size - privileged_size(n_arms), size)
        model = algorithm_class("PPO")(policy, env, n_steps=config.n_steps, n_epochs=config.n_epochs,
                                       policy_kwargs=kwargs, **common)
    else:
        off: dict[str, Any] = {
            "buffer_size": config.buffer_size,
            "learning_starts": config.learning_starts,
            "tau": config.tau,
            "gradient_steps": config.gradient_steps,
            "policy_kwargs": {"net_arch": arch},
        }
        if config.algorithm == "SAC":
            off["ent_coef"] = config.ent_coef
            off["target_entropy"] = "auto" if config.target_entropy is None else config.target_entropy
        else:
            n = env.action_space.shape[0]
            off["action_noise"] = NormalActionNoise(np.zeros(n), config.action_noise_std * np.ones(n))
        model = model_class(config)("MlpPolicy", env, **off, **common)
    with torch.no_grad():
        if config.algorithm == "SAC":
            for layer in (model.actor.mu, model.actor.log_std):
                torch.nn.init.zeros_(layer.weight)
                torch.nn.init.zeros_(layer.bias)
            model.actor.log_std.bias.fill_(config.log_std_init)
        elif config.algorithm == "TD3":
            last = model.actor.mu[-2]
            torch.nn.init.zeros_(last.weight)
            torch.nn.init.zeros_(last.bias)
            model.actor_target.load_state_dict(model.actor.state_dict())
        else:
            torch.nn.init.zeros_(model.policy.action_net.weight)
            torch.nn.init.zeros_(model.policy.action_net.bias)
    return model


def _time_limit_callback(seconds: float) -> Any:
    """An SB3 callback that ends training once ``seconds`` of wall time have passed."""
    from stable_baselines3.common.callbacks import BaseCallback

    class TimeLimit(BaseCallback):
        def _on_training_start(self) -> None:
            self.deadline = time.perf_counter() + seconds

        def _on_step(self) -> bool:
            return time.perf_counter() < self.deadline

    return TimeLimit()


def learn_steps(model: Any, remaining: int) -> int:
    """The env steps ``model.learn`` takes for ``remaining`` more: SB3 stops only between rollouts, so a
    PPO run takes whole rollouts of ``n_steps * n_envs`` steps, an off-policy run whole collection
    rounds of ``train_freq * n_envs`` (a per-episode ``train_freq`` has no fixed size: ``remaining``)."""
    if hasattr(model, "n_steps"):
        chunk = model.n_steps * model.n_envs
    elif model.train_freq.unit.value == "step":
        chunk = model.train_freq.frequency * model.n_envs
    else:
        return remaining
    return -(-remaining // chunk) * chunk


def _progress_bar_callback() -> Any:
    """SB3's progress bar with the total the run takes (:func:`learn_steps`), resumed or not (SB3's
    counts the remaining budget, so a run's last rollout took it past 100 %)."""
    from stable_baselines3.common.callbacks import ProgressBarCallback, tqdm  # SB3's tqdm (rich)
    from tqdm import TqdmExperimentalWarning

    class ProgressBar(ProgressBarCallback):  # type: ignore[misc]
        def _on_training_start(self) -> None:
            remaining = self.locals["total_timesteps"] - self.model.num_timesteps
            with warnings.catch_warnings():  # tqdm.rich is "experimental", as SB3's own bar says nothing of
                warnings.simplefilter("ignore", TqdmExperimentalWarning)
                self.pbar = tqdm(total=learn_steps(self.model, remaining))

    return ProgressBar()


def _vec_normalize(env: Any) -> Any:
    """The VecNormalize wrapper of ``env`` (None when the run does not normalise)."""
    from stable_baselines3.common.vec_env import VecNormalize

    return env if isinstance(env, VecNormalize) else None


def save_model(model: Any, path: Path) -> None:
    """``model`` to ``path`` (.zip) and, when it trains on a VecNormalize env, its statistics to
    :func:`vecnormalize_path` ``(path)``; each file atomically, the model last."""
    vn = _vec_normalize(model.get_env())
    if vn is not None:
        with atomic_path(vecnormalize_path(path)) as tmp:
            vn.save(str(tmp))
    with atomic_path(path) as tmp:
        model.save(tmp)


def _do_no_harm_callback(config: TrainConfig, out_dir: Path, separate: bool) -> Any:
    """The SB3 callback of the do-no-harm selection (module docstring): evaluates every
    ``eval_every`` decisions, keeps the best admissible policy as ``model.zip``, writes ``eval.json``;
    with ``separate`` (:func:`validation_in_another_process`) in another process (:mod:`coop_envs.agents.selection`).
    Its ``evaluate()`` takes the current policy as a candidate, its ``close()`` waits for the pending ones."""
    from coop_envs.agents.evaluate import policy_act
    from coop_envs.agents.selection import Selection, SelectionProcess
    from stable_baselines3.common.callbacks import BaseCallback

    envs = validation_envs(config)
    selection = SelectionProcess(config, envs, out_dir) if separate else Selection(config, envs, out_dir)

    class DoNoHarm(BaseCallback):
        def _on_training_start(self) -> None:
            self.t0 = time.perf_counter()
            self.evaluate()  # the initial (zero-residual) policy is the first candidate
            self.next_eval = self.num_timesteps + config.eval_every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_eval:
                self.evaluate()
                self.next_eval = self.num_timesteps + config.eval_every
            return True

        def evaluate(self) -> None:
            model, vn = self.model, _vec_normalize(self.training_env)
            decisions, wall = int(self.num_timesteps), time.perf_counter() - self.t0
            if isinstance(selection, SelectionProcess):
                selection.submit(model, vn, decisions, wall)
                return
            act, _ = policy_act(model, vn, config.fallback_sigma)  # as deployed
            selection.evaluate(act, decisions, wall, lambda path: save_model(model, path))

        def close(self) -> None:
            if isinstance(selection, SelectionProcess):
                selection.close()

    return DoNoHarm()


def validation_in_another_process(config: TrainConfig) -> bool:
    """Whether the do-no-harm validation runs in another process: ``eval_process`` True / False, or with
    "auto" when a core is free now: this process may run on at least two CPUs and the 1-minute load
    average leaves at least one of them idle (where the load is unknown, no). On a machine without a free
    core the other process cost more CPU than it took off the training thread (docs/benchmarks.md)."""
    if config.eval_process != "auto":
        return bool(config.eval_process)
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float(cpus)
    return cpus >= 2 and cpus - load >= 1.0


def _gradient_steps(model: Any, config: TrainConfig) -> int:
    """Gradient steps taken so far: SB3 counts PPO's epochs, each of n_steps n_envs / batch_size steps."""
    if config.algorithm == "PPO":
        return model._n_updates * math.ceil(config.n_steps * config.n_envs / config.batch_size)
    return model._n_updates


def _rng_states() -> dict[str, Any]:
    """The states of the generators training draws from (torch, NumPy's global, Python's)."""
    import numpy as np
    import torch

    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "random": random.getstate()}


def _set_rng_states(states: dict[str, Any]) -> None:
    import numpy as np
    import torch

    torch.set_rng_state(states["torch"])
    np.random.set_state(states["numpy"])
    random.setstate(states["random"])


def _rng_file(checkpoint: Path) -> Path:
    """The generator states saved with ``checkpoint`` (``model_N_steps.zip`` -> ``model_N_steps.rng.pkl``)."""
    return checkpoint.with_suffix(".rng.pkl")


def _replay_buffer_of(checkpoint: Path) -> Path:
    """The replay buffer saved with ``checkpoint`` (``model_N_steps.zip`` -> ``replay_buffer_N_steps.pkl``)."""
    return checkpoint.with_name(checkpoint.stem.replace("model_", "replay_buffer_", 1) + ".pkl")


def save_checkpoint(model: Any, directory: Path, save_replay_buffer: bool) -> Path:
    """Write ``model_N_steps.zip`` (N = decisions so far), its generator states and, if asked and
    off-policy, its replay buffer (older buffers are deleted: only the latest is kept). Each file is
    written atomically, the model last, so a checkpoint zip always has complete companions."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"model_{model.num_timesteps}_steps.zip"
    if save_replay_buffer and hasattr(model, "replay_buffer"):
        buffer = _replay_buffer_of(path)
        with atomic_path(buffer) as tmp:
            model.save_replay_buffer(tmp)
        for old in directory.glob("replay_buffer_*_steps.pkl"):
            if old != buffer:
                old.unlink()
    with atomic_path(_rng_file(path)) as tmp:
        tmp.write_bytes(pickle.dumps(_rng_states()))
    save_model(model, path)
    return path


def _checkpoint_callback(directory: Path, every: int, save_replay_buffer: bool, stop: dict[str, Any]) -> Any:
    """An SB3 callback that checkpoints every ``every`` decisions and stops training once ``stop["signal"]``
    is set. Checkpoints are taken at the start of a rollout, i.e. after the previous update, so the
    weights, optimiser, step counters and replay buffer of a checkpoint belong to the same instant."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Checkpoint(BaseCallback):
        def _init_callback(self) -> None:
            self.next_save = (self.model.num_timesteps // every + 1) * every
            self.last: Path | None = None

        def _on_rollout_start(self) -> None:
            if self.model.num_timesteps >= self.next_save:
                self.last = save_checkpoint(self.model, directory, save_replay_buffer)
                self.next_save = (self.model.num_timesteps // every + 1) * every

        def _on_step(self) -> bool:
            return stop["signal"] is None

    return Checkpoint()


@contextlib.contextmanager
def _stop_on_signals() -> Iterator[dict[str, Any]]:
    """Turn SIGINT / SIGTERM into a request to stop (``state["signal"]`` = its name) so that training
    ends at the next env step and saves; a second signal aborts at once (KeyboardInterrupt). Only in
    the main thread (elsewhere, e.g. in a Ray trial, signals stay as they are)."""
    import threading

    state: dict[str, Any] = {"signal": None}
    if threading.current_thread() is not threading.main_thread():
        yield state
        return

    def handler(signum: int, frame: Any) -> None:
        if state["signal"] is not None:
            raise KeyboardInterrupt
        state["signal"] = signal.Signals(signum).name
        print(f"\n{state['signal']}: stopping and saving (send it again to abort)", file=sys.stderr, flush=True)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield state
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def _differing_fields(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Dotted names of the (nested) fields where the plain-data forms of two configs differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [f for k in sorted(set(a) | set(b)) for f in _differing_fields(a.get(k), b.get(k), f"{prefix}{k}.")]
    return [] if a == b else [prefix.rstrip(".")]


def check_resume(config: TrainConfig, out_dir: Path, checkpoint: Path) -> None:
    """Raise ConfigError unless ``checkpoint`` is a model of ``config``'s algorithm and ``config`` equals
    the run's config.yaml (if any) up to :data:`RESUMABLE_CHANGES`."""
    if not checkpoint.is_file():
        raise ConfigError(f"--resume: file not found: {checkpoint}")
    algorithm = model_algorithm(checkpoint)
    if algorithm != config.algorithm:
        raise ConfigError(f"--resume: {checkpoint} holds a {algorithm} model, but the config says {config.algorithm}")
    saved = out_dir / "config.yaml"
    if saved.exists():
        differ = [
            f for f in _differing_fields(yaml.safe_load(saved.read_text()), to_dict(config))
            if f.split(".")[0] not in RESUMABLE_CHANGES
        ]
        if differ:
            raise ConfigError(
                f"--resume: the config differs from the run's {saved} in {', '.join(differ)} "
                f"(a resumed run may only change {', '.join(sorted(RESUMABLE_CHANGES))})"
            )


def prepare_run_dir(out_dir: Path, resume: Path | None, overwrite: bool) -> Path:
    """Check ``out_dir`` before any work: writable; an existing run in it is refused unless ``resume``
    (continue it) or ``overwrite`` (its run files are deleted) is given."""
    if resume is not None and overwrite:
        raise ConfigError("--resume and --overwrite exclude each other")
    output_dir(out_dir)
    existing = [name for name in RUN_ENTRIES if (out_dir / name).exists()]
    if existing and resume is None:
        if not overwrite:
            raise ConfigError(
                f"--out: {out_dir} already holds a run ({', '.join(existing)}); pass --resume CHECKPOINT to "
                "continue it or --overwrite to replace it"
            )
        for name in existing:
            entry = out_dir / name
            shutil.rmtree(entry) if entry.is_dir() else entry.unlink()
    return out_dir


def train(config: TrainConfig, out_dir: Path, resume: Path | None = None, callbacks: list | None = None) -> Path:
    """Train ``config`` into ``out_dir`` (or continue from checkpoint ``resume``); returns model.zip's
    path (the do-no-harm selection when ``eval_every`` > 0).

    ``callbacks``: further SB3 callbacks, run after the built-in ones (e.g. the sweep's Tune reporter).
    SIGINT / SIGTERM end training early: model.zip, run.json (``interrupted``: the signal's name) and
    a final checkpoint are still written. ``resume`` restores the run's exact class (the SAC/TD3
    warm-up subclass), step and update counters, schedules, replay buffer and generator states.
    """
    import torch

    torch.set_num_threads(config.torch_threads)
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out_dir / "config.yaml", yaml.safe_dump(to_dict(config), sort_keys=False))
    env = make_vec_env(config)
    tb = str(out_dir / "tb")
    if resume is None:
        model = build_model(config, env, tb)
    else:
        if config.normalize:
            from stable_baselines3.common.vec_env import VecNormalize

            env = VecNormalize.load(str(vecnormalize_path(resume)), env.venv)
        model = model_class(config).load(resume, env=env, device="cpu", tensorboard_log=tb)
        buffer = _replay_buffer_of(resume)
        if config.algorithm != "PPO" and buffer.exists():
            model.load_replay_buffer(buffer)
        if _rng_file(resume).exists():
            _set_rng_states(pickle.loads(_rng_file(resume).read_bytes()))
    start_steps = model.num_timesteps
    start_updates = _gradient_steps(model, config)
    checkpoints = out_dir / "checkpoints"
    t0 = time.perf_counter()
    with _stop_on_signals() as stop:
        checkpoint = _checkpoint_callback(checkpoints, config.checkpoint_every, config.save_replay_buffer, stop)
        builtin: list[Any] = [checkpoint]
        if config.time_limit_s is not None:
            builtin.append(_time_limit_callback(config.time_limit_s))
        if config.constraint is not None:
            builtin.append(dual_ascent_callback(config.constraint, out_dir))
        separate = validation_in_another_process(config) if config.eval_every else None
        selector = _do_no_harm_callback(config, out_dir, bool(separate)) if config.eval_every else None
        if selector is not None:
            builtin.append(selector)
        if config.progress_bar:
            builtin.append(_progress_bar_callback())
        model.learn(
            total_timesteps=config.total_timesteps - start_steps,
            callback=[*builtin, *(callbacks or [])],
            progress_bar=False,  # _progress_bar_callback, with the run's true total
            reset_num_timesteps=resume is None,
            tb_log_name=config.algorithm,
        )
        wall = time.perf_counter() - t0
        last = save_checkpoint(model, checkpoints, config.save_replay_buffer)
        path = out_dir / "model.zip"
        if selector is None:
            save_model(model, path)
        else:
            save_model(model, out_dir / "final_model.zip")
            selector.evaluate()  # the last policy is a candidate too
            selector.close()
        env.close()
        decisions = model.num_timesteps - start_steps
        updates = _gradient_steps(model, config) - start_updates
        run = {
            "name": config.name,
            "algorithm": config.algorithm,
            "seed": config.seed,
            "command": shlex.join(sys.argv),
            "resumed_from": str(resume) if resume is not None else None,
            "interrupted": stop["signal"],
            "last_checkpoint": str(last),
            "versions": package_versions(),
            "wall_time_s": wall,
            "env_decisions": decisions,
            "gradient_steps": updates,
            "env_decisions_per_s": decisions / wall,
            "gradient_steps_per_s": updates / wall,
            "torch_threads": config.torch_threads,
            "selected": "do-no-harm (eval.json)" if selector is not None else "last",
            "validation_in_another_process": separate,  # eval_process as resolved ("auto"); None: no validation
        }
        atomic_write_text(out_dir / "run.json", json.dumps(run, indent=2))
    return path


def cmd_train(args: Any) -> int:
    """``coop-envs train --config NAME|YAML [--seed S] [--out DIR] [--resume CHECKPOINT | --overwrite]``;
    every input is checked before the first env is built."""
    config = load_train_config(args.config)
    if args.seed is not None:
        config = replace(config, seed=args.seed)
    if args.total_timesteps is not None:
        config = replace(config, total_timesteps=args.total_timesteps)
    out = Path(args.out) if args.out else Path("out") / "train" / config.name / f"seed_{config.seed}"
    resume = Path(args.resume) if args.resume else None
    check_env_names(config)
    prepare_run_dir(out, resume, args.overwrite)
    if resume is not None:
        check_resume(config, out, resume)
    path = train(config, out, resume)
    run = json.loads((out / "run.json").read_text())
    stopped = f" (stopped by {run['interrupted']})" if run["interrupted"] else ""
    print(
        f"wrote {path}{stopped}: {run['env_decisions']} decisions in {run['wall_time_s']:.0f} s "
        f"({run['env_decisions_per_s']:.1f} decisions/s, {run['gradient_steps_per_s']:.1f} gradient steps/s); "
        f"checkpoint {run['last_checkpoint']}"
    )
    return 0
