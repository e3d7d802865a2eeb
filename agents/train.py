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
generator; training seeds must stay below :data:`HELD_OUT_SEED_BASE`, where evaluation seeds start.
"""

from __future__ import annotations

import importlib.metadata
import json
import math
import platform
import shlex
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import yaml
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv, ResidualEnvConfig

from coop_envs.config import load_yaml, non_negative, positive, to_dict
from coop_envs.errors import ConfigError

HELD_OUT_SEED_BASE = 100_000  # evaluation seeds are >= this; training seeds + n_envs stay below it
ALGORITHMS = ("SAC", "TD3", "PPO")
PACKAGES = ("coop-envs", "stable-baselines3", "torch", "gymnasium", "mujoco", "pin", "numpy")


@dataclass(frozen=True)
class TrainConfig:
    """A training run: algorithm, env, budget and hyper-parameters (counts are env decisions).

    Off-policy (SAC, TD3): ``gradient_steps`` per vector-env step (one decision per worker), so the
    update-to-data ratio is gradient_steps / n_envs. PPO: ``n_steps`` per worker per update,
    ``batch_size``, ``n_epochs``. ``log_std_init``: initial log standard deviation of the SAC/PPO
    Gaussian (before SAC's tanh); ``ent_coef``, ``target_entropy``: SAC's; ``action_noise_std``:
    TD3's Gaussian exploration noise; ``buffer_size``, ``learning_starts``, ``tau``,
    ``gradient_steps``, ``critic_warmup``, ``actor_lr_factor``, ``save_replay_buffer``: SAC and TD3.
    """

    name: str
    description: str = ""
    algorithm: Literal["SAC", "TD3", "PPO"] = "SAC"
    env: ResidualEnvConfig = field(default_factory=lambda: ResidualEnvConfig(mismatch="randomized"))
    total_timesteps: int = 100_000
    n_envs: int = 2
    vec_env: Literal["subproc", "dummy"] = "dummy"
    seed: int = 0
    torch_threads: int = 1
    net_arch: tuple[int, ...] = (128, 128)
    learning_rate: float = 3e-4
    gamma: float = 0.97
    batch_size: int = 256
    buffer_size: int = 200_000
    learning_starts: int = 2_000
    critic_warmup: int = 5_000  # gradient steps with the actor frozen (SAC, TD3)
    actor_lr_factor: float = 0.03  # actor (and SAC entropy) learning rate / learning_rate (SAC, TD3)
    tau: float = 0.005
    gradient_steps: int = 2
    ent_coef: str = "auto_0.1"
    target_entropy: float | None = None  # SAC; None: -(action dimension)
    log_std_init: float = -3.0
    action_noise_std: float = 0.1
    n_steps: int = 512
    n_epochs: int = 10
    checkpoint_every: int = 10_000
    time_limit_s: float | None = None  # stop (and save) after this wall time [s]
    save_replay_buffer: bool = True
    progress_bar: bool = True

    def __post_init__(self) -> None:
        for name in ("total_timesteps", "n_envs", "torch_threads", "batch_size", "buffer_size", "gradient_steps",
                     "n_steps", "n_epochs", "checkpoint_every"):
            positive(name, getattr(self, name))
        positive("learning_rate", self.learning_rate)
        positive("actor_lr_factor", self.actor_lr_factor)
        non_negative("learning_starts", self.learning_starts)
        non_negative("critic_warmup", self.critic_warmup)
        non_negative("action_noise_std", self.action_noise_std)
        if not 0.0 < self.gamma <= 1.0:
            raise ConfigError(f"gamma: expected a number in (0, 1], got {self.gamma}")
        if not 0 <= self.seed <= HELD_OUT_SEED_BASE - self.n_envs:
            raise ConfigError(
                f"seed: expected 0 to {HELD_OUT_SEED_BASE - self.n_envs} (evaluation seeds start at "
                f"{HELD_OUT_SEED_BASE}), got {self.seed}"
            )
        if self.time_limit_s is not None:
            positive("time_limit_s", self.time_limit_s)
        if not self.net_arch:
            raise ConfigError("net_arch: expected at least one hidden layer")


def load_train_config(path: str | Path) -> TrainConfig:
    """A :class:`TrainConfig` from a YAML file."""
    return load_yaml(TrainConfig, path)


def package_versions() -> dict[str, str]:
    """Installed versions of the packages a run depends on (plus Python's)."""
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def make_vec_env(config: TrainConfig) -> Any:
    """The training vector env: ``n_envs`` workers of CoopImpedanceResidual-v0, seeded seed + k."""
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    cls = SubprocVecEnv if config.vec_env == "subproc" and config.n_envs > 1 else DummyVecEnv
    return sb3_make_vec_env(
        CoopImpedanceResidualEnv,
        n_envs=config.n_envs,
        seed=config.seed,
        vec_env_cls=cls,
        env_kwargs={"config": config.env},
    )


def algorithm_class(name: str) -> Any:
    """The stable-baselines3 class of ``name`` (SAC, TD3 or PPO)."""
    from stable_baselines3 import PPO, SAC, TD3

    return {"SAC": SAC, "TD3": TD3, "PPO": PPO}[name]


def _with_warmup(cls: Any, critic_warmup: int, actor_lr_factor: float) -> Any:
    """``cls`` (SAC or TD3) with the measures that keep the early agent at the cascade's behaviour.

    Before ``learning_starts`` it acts with its own (zero-mean) policy, not uniformly at random:
    the first transitions are base-policy transitions with the exploration noise. For the first
    ``critic_warmup`` gradient steps only the critic learns (the actor's and the entropy
    coefficient's learning rates are held at 0), so the actor follows a critic that has seen data;
    after that the actor learns at ``actor_lr_factor`` times the critic's rate (Adam moves a
    zero-initialised output layer by ~lr per step whatever the gradient, and the critic's action
    gradient is an extrapolation beyond the small exploration noise).
    """

    class Warmup(cls):  # type: ignore[misc, valid-type]
        def _sample_action(self, learning_starts: int, action_noise: Any = None, n_envs: int = 1) -> Any:
            return super()._sample_action(0, action_noise, n_envs)

        def _update_learning_rate(self, optimizers: Any) -> None:
            super()._update_learning_rate(optimizers)
            factor = 0.0 if self._n_updates < critic_warmup else actor_lr_factor
            for optimizer in optimizers:
                if optimizer is not self.critic.optimizer:
                    for group in optimizer.param_groups:
                        group["lr"] *= factor

    Warmup.__name__ = Warmup.__qualname__ = cls.__name__
    return Warmup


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
        model = algorithm_class("PPO")(
            "MlpPolicy", env, n_steps=config.n_steps, n_epochs=config.n_epochs,
            policy_kwargs={"net_arch": {"pi": arch, "vf": arch}, "log_std_init": config.log_std_init}, **common,
        )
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
        cls = _with_warmup(algorithm_class(config.algorithm), config.critic_warmup, config.actor_lr_factor)
        model = cls("MlpPolicy", env, **off, **common)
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


def _gradient_steps(model: Any, config: TrainConfig) -> int:
    """Gradient steps taken so far: SB3 counts PPO's epochs, each of n_steps n_envs / batch_size steps."""
    if config.algorithm == "PPO":
        return model._n_updates * math.ceil(config.n_steps * config.n_envs / config.batch_size)
    return model._n_updates


def _replay_buffer_of(checkpoint: Path) -> Path:
    """The replay buffer CheckpointCallback saved with ``checkpoint`` (PREFIX_N_steps.zip)."""
    prefix, steps = checkpoint.stem.rsplit("_", 2)[0], checkpoint.stem.rsplit("_", 2)[1]
    return checkpoint.with_name(f"{prefix}_replay_buffer_{steps}_steps.pkl")


def train(config: TrainConfig, out_dir: Path, resume: Path | None = None, callbacks: list | None = None) -> Path:
    """Train ``config`` into ``out_dir`` (or continue from checkpoint ``resume``); returns model.zip's path.

    ``callbacks``: further SB3 callbacks, run after the built-in ones (e.g. the sweep's Tune reporter).
    """
    import torch
    from stable_baselines3.common.callbacks import CheckpointCallback

    torch.set_num_threads(config.torch_threads)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "config.yaml").write_text(yaml.safe_dump(to_dict(config), sort_keys=False))
    env = make_vec_env(config)
    tb = str(out_dir / "tb")
    if resume is None:
        model = build_model(config, env, tb)
    else:
        model = algorithm_class(config.algorithm).load(resume, env=env, device="cpu", tensorboard_log=tb)
        buffer = _replay_buffer_of(resume)
        if config.algorithm != "PPO" and buffer.exists():
            model.load_replay_buffer(buffer)
    start_steps = model.num_timesteps
    start_updates = _gradient_steps(model, config)
    checkpoint = CheckpointCallback(
        save_freq=max(config.checkpoint_every // config.n_envs, 1),
        save_path=str(out_dir / "checkpoints"),
        name_prefix="model",
        save_replay_buffer=config.save_replay_buffer,
    )
    builtin = [checkpoint] if config.time_limit_s is None else [checkpoint, _time_limit_callback(config.time_limit_s)]
    t0 = time.perf_counter()
    model.learn(
        total_timesteps=config.total_timesteps - start_steps,
        callback=[*builtin, *(callbacks or [])],
        progress_bar=config.progress_bar,
        reset_num_timesteps=resume is None,
        tb_log_name=config.algorithm,
    )
    wall = time.perf_counter() - t0
    path = out_dir / "model.zip"
    model.save(path)
    env.close()
    decisions = model.num_timesteps - start_steps
    updates = _gradient_steps(model, config) - start_updates
    run = {
        "name": config.name,
        "algorithm": config.algorithm,
        "seed": config.seed,
        "command": shlex.join(sys.argv),
        "resumed_from": str(resume) if resume is not None else None,
        "versions": package_versions(),
        "wall_time_s": wall,
        "env_decisions": decisions,
        "gradient_steps": updates,
        "env_decisions_per_s": decisions / wall,
        "gradient_steps_per_s": updates / wall,
        "torch_threads": config.torch_threads,
    }
    (out_dir / "run.json").write_text(json.dumps(run, indent=2))
    return path


def cmd_train(args: Any) -> int:
    """``coop-envs train --config YAML [--seed S] [--out DIR] [--resume CHECKPOINT]``."""
    config = load_train_config(args.config)
    if args.seed is not None:
        config = replace(config, seed=args.seed)
    if args.total_timesteps is not None:
        config = replace(config, total_timesteps=args.total_timesteps)
    out = Path(args.out) if args.out else Path("out") / "train" / config.name / f"seed_{config.seed}"
    path = train(config, out, Path(args.resume) if args.resume else None)
    run = json.loads((out / "run.json").read_text())
    print(
        f"wrote {path}: {run['env_decisions']} decisions in {run['wall_time_s']:.0f} s "
        f"({run['env_decisions_per_s']:.1f} decisions/s, {run['gradient_steps_per_s']:.1f} gradient steps/s)"
    )
    return 0


def add_parser(sub: Any) -> None:
    """Register ``train`` on an argparse subparsers object."""
    p = sub.add_parser(
        "train",
        help="train a residual (or from-scratch) agent with stable-baselines3",
        description="Train an agent on CoopImpedanceResidual-v0 from a configs/train/NAME.yaml.",
    )
    p.add_argument("--config", required=True, help="training config YAML (configs/train/NAME.yaml)")
    p.add_argument("--seed", type=int, default=None, help="overrides the config's seed")
    p.add_argument("--out", default=None, help="run directory (default out/train/NAME/seed_S)")
    p.add_argument("--resume", default=None, metavar="CHECKPOINT", help="continue from a checkpoint .zip")
    p.add_argument("--total-timesteps", type=int, default=None, help="overrides the config's budget (decisions)")
    p.set_defaults(func=cmd_train)
