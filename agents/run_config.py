"""The training run's configuration (:class:`TrainConfig`, configs/train/NAME.yaml) and the model
classes and files it names; the seed ranges of training, validation and evaluation. Separate from
:mod:`coop_envs.agents.train` so that evaluation and the do-no-harm selection read runs without
importing the trainer (no import cycle)."""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from coop_envs.agents.constrained import ConstraintConfig
from coop_envs.agents.residual_env import ResidualEnvConfig

from coop_envs.config import CONFIG_ROOT, load_named, non_negative, positive
from coop_envs.errors import ConfigError

HELD_OUT_SEED_BASE = 100_000  # evaluation seeds are >= this
VALIDATION_SEED_BASE = 90_000  # do-no-harm validation seeds are >= this; training seeds + n_envs stay below it
ALGORITHMS = ("SAC", "TD3", "PPO")
TRAIN_CONFIG_DIR = CONFIG_ROOT / "train"


@dataclass(frozen=True)
class TrainConfig:
    """A training run: algorithm, env, budget and hyper-parameters (counts are env decisions).

    Off-policy (SAC, TD3): ``gradient_steps`` per vector-env step (one decision per worker), so the
    update-to-data ratio is gradient_steps / n_envs. PPO: ``n_steps`` per worker per update,
    ``batch_size``, ``n_epochs``. ``log_std_init``: initial log standard deviation of the SAC/PPO
    Gaussian (before SAC's tanh); ``ent_coef``, ``target_entropy``: SAC's; ``action_noise_std``:
    TD3's Gaussian exploration noise; ``buffer_size``, ``learning_starts``, ``tau``,
    ``gradient_steps``, ``critic_warmup``, ``actor_lr_factor``, ``save_replay_buffer``: SAC and TD3.
    ``role``: ``agent`` (deployable: the plant's parameters reach at most an asymmetric critic) or
    ``teacher`` (PPO whose actor sees them too; not deployable, only distilled into a student by
    ``coop-envs distill``, :mod:`coop_envs.agents.rma`).
    ``constraint`` (PPO): one tracking term becomes a cost under a Lagrange multiplier instead of a
    reward term (PPO-Lagrangian, :mod:`coop_envs.agents.constrained`).
    """

    name: str
    description: str = ""
    algorithm: Literal["SAC", "TD3", "PPO"] = "SAC"
    env: ResidualEnvConfig = field(default_factory=lambda: ResidualEnvConfig(mismatch="randomized"))
    total_timesteps: int = 100_000
    n_envs: int = 2
    vec_env: Literal["subproc", "dummy", "native"] = "dummy"  # native: agents.vector_env, one call per decision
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
    scenarios: tuple[str, ...] = ()  # worker k runs scenarios[k % len]; () = env.scenario
    normalize: bool = False  # VecNormalize observations and rewards (PPO)
    eval_every: int = 0  # [decisions] between do-no-harm evaluations; 0 = off
    eval_episodes: int = 3  # per plant (nominal, eval_mismatch) and evaluation
    eval_mismatch: str = "randomized"  # training distribution used for the selection score
    harm_tolerance: float = 0.02  # admissible: nominal errors <= (1 + tol) x the base's
    # the do-no-harm validation in another process (agents.selection); "auto": when a core is free at the start
    eval_process: bool | Literal["auto"] = "auto"
    privileged_critic: bool = False  # PPO: the critic also sees the plant's parameters (agents.policies)
    fallback_sigma: float | None = None  # [std devs] base alone outside the training envelope (agents.fallback)
    role: Literal["agent", "teacher"] = "agent"  # teacher: the actor sees the plant's parameters (agents.rma)
    constraint: ConstraintConfig | None = None  # PPO-Lagrangian: a tracking term as a cost (agents.constrained)

    def __post_init__(self) -> None:
        for name in ("total_timesteps", "n_envs", "torch_threads", "batch_size", "buffer_size", "gradient_steps",
                     "n_steps", "n_epochs", "checkpoint_every"):
            positive(name, getattr(self, name))
        positive("learning_rate", self.learning_rate)
        positive("actor_lr_factor", self.actor_lr_factor)
        non_negative("learning_starts", self.learning_starts)
        non_negative("critic_warmup", self.critic_warmup)
        non_negative("action_noise_std", self.action_noise_std)
        non_negative("eval_every", self.eval_every)
        positive("eval_episodes", self.eval_episodes)
        non_negative("harm_tolerance", self.harm_tolerance)
        if self.fallback_sigma is not None and not (self.fallback_sigma > 0.0 and self.normalize):
            raise ConfigError("fallback_sigma: expected a value > 0 with normalize: true (the envelope is the "
                              f"VecNormalize statistics), got {self.fallback_sigma} with normalize: "
                              f"{str(self.normalize).lower()}")
        if self.privileged_critic and (self.algorithm != "PPO" or not self.env.privileged):
            raise ConfigError("privileged_critic: expected algorithm PPO and env.privileged: true, got "
                              f"{self.algorithm} and env.privileged: {str(self.env.privileged).lower()}")
        if self.role == "teacher" and (self.algorithm != "PPO" or not self.env.privileged or self.privileged_critic):
            raise ConfigError("role: teacher: expected algorithm PPO, env.privileged: true and privileged_critic: "
                              f"false (the teacher's actor sees the plant's parameters), got {self.algorithm}, "
                              f"env.privileged: {str(self.env.privileged).lower()}, privileged_critic: "
                              f"{str(self.privileged_critic).lower()}")
        if self.env.privileged and not self.privileged_critic and self.role != "teacher":
            raise ConfigError("env.privileged: the plant's parameters may reach only an asymmetric critic; "
                              "expected privileged_critic: true, got false")
        if self.constraint is not None and not (self.algorithm == "PPO" and self.env.counterfactual
                                                and self.env.harm_weight == 1.0):
            raise ConfigError("constraint: expected algorithm PPO, the counterfactual reward and env.harm_weight 1 "
                              f"(the cost is the signed degradation relative to the base), got {self.algorithm}, "
                              f"reward_baseline {self.env.reward_baseline} with base {self.env.base!r} and "
                              f"harm_weight {self.env.harm_weight}")
        if "heldout" in self.eval_mismatch:
            raise ConfigError(f"eval_mismatch: expected a training distribution, got {self.eval_mismatch!r}")
        if not 0.0 < self.gamma <= 1.0:
            raise ConfigError(f"gamma: expected a number in (0, 1], got {self.gamma}")
        if not 0 <= self.seed <= VALIDATION_SEED_BASE - self.n_envs:
            raise ConfigError(
                f"seed: expected 0 to {VALIDATION_SEED_BASE - self.n_envs} (validation seeds start at "
                f"{VALIDATION_SEED_BASE}, evaluation seeds at {HELD_OUT_SEED_BASE}), got {self.seed}"
            )
        if self.time_limit_s is not None:
            positive("time_limit_s", self.time_limit_s)
        if not self.net_arch:
            raise ConfigError("net_arch: expected at least one hidden layer")


def load_train_config(name_or_path: str | Path) -> TrainConfig:
    """A :class:`TrainConfig` by name (configs/train/NAME.yaml) or from a YAML file."""
    return load_named(TrainConfig, TRAIN_CONFIG_DIR, name_or_path, "training config")


def algorithm_class(name: str) -> Any:
    """The stable-baselines3 class of ``name`` (SAC, TD3 or PPO)."""
    from stable_baselines3 import PPO, SAC, TD3

    return {"SAC": SAC, "TD3": TD3, "PPO": PPO}[name]


def model_class(config: TrainConfig) -> Any:
    """The exact class a run of ``config`` trains (and resumes): PPO, or the warm-up subclass of SAC/TD3."""
    cls = algorithm_class(config.algorithm)
    return cls if config.algorithm == "PPO" else _with_warmup(cls, config.critic_warmup, config.actor_lr_factor)


def model_algorithm(path: str | Path) -> str:
    """The algorithm (SAC, TD3, PPO) of a stable-baselines3 model file, read from its ``data`` entry.

    Raises ConfigError if the file is not a readable stable-baselines3 zip.
    """
    try:
        with zipfile.ZipFile(path) as archive:
            if "policy.pth" not in archive.namelist():
                raise KeyError("policy.pth")
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, ValueError, OSError) as exc:
        raise ConfigError(f"{path}: not a stable-baselines3 model file ({type(exc).__name__}: {exc})") from exc
    for key, algorithm in (("clip_range", "PPO"), ("policy_delay", "TD3"), ("target_entropy", "SAC")):
        if key in data:
            return algorithm
    raise ConfigError(f"{path}: a stable-baselines3 model of an algorithm other than SAC, TD3 and PPO")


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


def vecnormalize_path(model_path: Path) -> Path:
    """The VecNormalize statistics saved with a model: ``STEM_vecnormalize.pkl`` beside ``STEM.zip``
    (for a checkpoint ``model_N_steps.zip``: ``model_N_steps_vecnormalize.pkl``)."""
    return model_path.with_name(model_path.stem + "_vecnormalize.pkl")
