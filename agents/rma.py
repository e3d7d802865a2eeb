"""Adaptation from history as a teacher and a student (Rapid Motor Adaptation, Kumar et al. 2021).

The **teacher** is a PPO run with ``role: teacher`` (:class:`~coop_envs.agents.run_config.TrainConfig`):
its env appends the plant's parameters (``env.privileged``, :func:`~coop_envs.agents.residual_env.
privileged_features`) to the observation and its actor sees them, so it can act on the plant it is on.
It is not deployable (on a real set-up the parameters are unknown); ``coop-envs evaluate`` refuses it.

The **student** sees only the deployable observation, which is the teacher's without its last
``privileged`` entries (the residual observation's layout puts that part last) and already holds the
identification window (``env.history`` past observations and actions). It is trained to act as the
teacher by DAgger (Ross et al. 2011): iteration i rolls out, on the teacher's training mix (its
scenarios, plants and curriculum, training seeds), the teacher with probability ``beta_i = 0.5 ** i``
per decision and the student otherwise; every visited state is labelled with the teacher's
deterministic action on the privileged observation; the student's action mean is regressed onto the
labels of all states gathered so far (mean squared error, Adam).

The student is saved as an SB3 PPO model (its actor trained by the regression, its critic untouched)
with the teacher's observation statistics restricted to the deployable entries as its VecNormalize,
and a ``config.yaml`` that is the teacher's with ``role: agent`` and ``env.privileged: false``: it
loads and runs as any trained agent (``coop-envs evaluate --policy residual --model DIR/model.zip``),
with the teacher's ``fallback_sigma`` (the do-no-harm fallback to the base outside that envelope).
"""

from __future__ import annotations

import json
import shlex
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from coop_envs.agents.run_config import VALIDATION_SEED_BASE, TrainConfig, vecnormalize_path
from numpy.typing import NDArray

from coop_envs.config import positive, to_dict
from coop_envs.errors import ConfigError
from coop_envs.paths import atomic_write_text


@dataclass(frozen=True)
class DistillConfig:
    """DAgger's budget: ``iterations`` of ``decisions_per_iteration`` env decisions (over the teacher's
    ``n_envs`` workers), then ``epochs`` passes of Adam (``learning_rate``, ``batch_size``) over the
    aggregated states; rollouts reset first with ``seed + k`` (a training seed)."""

    iterations: int = 4
    decisions_per_iteration: int = 2048
    epochs: int = 30
    learning_rate: float = 1e-3
    batch_size: int = 256
    seed: int = 1000

    def __post_init__(self) -> None:
        for name in ("iterations", "decisions_per_iteration", "epochs", "batch_size"):
            positive(name, getattr(self, name))
        positive("learning_rate", self.learning_rate)
        if not 0 <= self.seed < VALIDATION_SEED_BASE - 64:
            raise ConfigError(f"--seed: expected a training seed 0 to {VALIDATION_SEED_BASE - 65}, got {self.seed}")


def student_config(teacher: TrainConfig) -> TrainConfig:
    """The student's run config: the teacher's, deployable (``role: agent``, no privileged part)."""
    return replace(teacher, name=f"{teacher.name}_student", role="agent", privileged_critic=False,
                   env=replace(teacher.env, privileged=False),
                   description=f"RMA student distilled from {teacher.name} (deployable observation only)")


class Distiller:
    """The teacher (model + frozen observation statistics), the student, the rollout env and the
    aggregated data set of one distillation (module docstring)."""

    def __init__(self, teacher: Any, teacher_vn: Any, config: TrainConfig, distill: DistillConfig) -> None:
        from coop_envs.agents.residual_env import privileged_size
        from coop_envs.agents.train import build_model, make_vec_env
        from stable_baselines3.common.vec_env import VecNormalize

        self.teacher, self.teacher_vn, self.distill = teacher, teacher_vn, distill
        self.student_cfg = student_config(config)
        self.env = make_vec_env(replace(config, normalize=False, fallback_sigma=None, seed=distill.seed))
        self.obs = self.env.reset()
        shell = make_vec_env(replace(self.student_cfg, normalize=False, fallback_sigma=None, n_envs=1))
        self.n_obs = int(shell.observation_space.shape[0])
        hidden = int(self.env.observation_space.shape[0]) - self.n_obs
        if hidden != privileged_size(int(self.env.get_attr("n_arms")[0])):
            raise ConfigError(f"--teacher: expected the deployable observation followed by the privileged part, got "
                              f"{self.n_obs} deployable and {hidden} further entries")
        self.student_vn = VecNormalize(shell, norm_obs=True, norm_reward=False, clip_obs=teacher_vn.clip_obs,
                                       gamma=config.gamma, epsilon=teacher_vn.epsilon)
        self.student_vn.obs_rms.mean = np.array(teacher_vn.obs_rms.mean[: self.n_obs], float)
        self.student_vn.obs_rms.var = np.array(teacher_vn.obs_rms.var[: self.n_obs], float)
        self.student_vn.obs_rms.count = float(teacher_vn.obs_rms.count)
        self.student_vn.training = False
        self.student = build_model(self.student_cfg, self.student_vn, None)
        self.rng = np.random.default_rng(distill.seed)
        self.states: list[NDArray[np.float32]] = []
        self.labels: list[NDArray[np.float32]] = []
        self.plant_dependence: list[float] = []  # of the last collect

    def teacher_action(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """The teacher's deterministic action on the privileged (whole) observations ``obs`` (n_envs, n)."""
        return self.teacher.predict(self.teacher_vn.normalize_obs(obs).astype(np.float32), deterministic=True)[0]

    def student_input(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """The student's normalised input: the deployable entries (all but the last privileged ones)."""
        return self.student_vn.normalize_obs(obs[:, : self.n_obs]).astype(np.float32)

    def collect(self, beta: float) -> None:
        """``decisions_per_iteration`` decisions of the teacher (probability ``beta`` per decision and
        worker) or the student, each state labelled with the teacher's action, added to the data set.
        ``plant_dependence``: per decision, the mean square of the teacher's action minus its action on
        the same observation with the plant's parameters set to the nominal plant's (how much the teacher
        uses what the student cannot see)."""
        n_envs = self.env.num_envs
        self.plant_dependence = []
        for _ in range(-(-self.distill.decisions_per_iteration // n_envs)):
            label = self.teacher_action(self.obs)
            nominal = self.obs.copy()
            nominal[:, self.n_obs:] = 0.0  # the nominal plant's privileged features are zeros
            self.plant_dependence.append(float(np.mean((label - self.teacher_action(nominal)) ** 2)))
            x = self.student_input(self.obs)
            own = self.student.predict(x, deterministic=True)[0]
            action = np.where((self.rng.random(n_envs) < beta)[:, None], label, own)
            self.states.append(x)
            self.labels.append(label.astype(np.float32))
            self.obs = self.env.step(action)[0]

    def dataset(self) -> tuple[Any, Any]:
        import torch

        return torch.as_tensor(np.concatenate(self.states)), torch.as_tensor(np.concatenate(self.labels))

    def loss(self) -> float:
        """Mean squared error of the student's action mean against the teacher's labels, all states so far."""
        import torch

        x, y = self.dataset()
        with torch.no_grad():
            return float(torch.mean((self._mean(x) - y) ** 2))

    def _mean(self, x: Any) -> Any:
        return self.student.policy.get_distribution(x).distribution.mean

    def fit(self) -> None:
        """``epochs`` passes of Adam over the data set on the student's actor (features, policy net, action net)."""
        import torch

        policy = self.student.policy
        params = [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters()]
        optimizer = torch.optim.Adam(params, lr=self.distill.learning_rate)
        x, y = self.dataset()
        gen = torch.Generator().manual_seed(self.distill.seed)
        for _ in range(self.distill.epochs):
            for idx in torch.randperm(len(x), generator=gen).split(self.distill.batch_size):
                optimizer.zero_grad()
                loss = torch.mean((self._mean(x[idx]) - y[idx]) ** 2)
                loss.backward()
                optimizer.step()

    def iteration(self, i: int) -> dict[str, float]:
        """DAgger iteration ``i``: collect with beta = 0.5 ** i, fit; the loss on all states before and after."""
        t0 = time.perf_counter()
        beta = 0.5**i
        self.collect(beta)
        before = self.loss()
        self.fit()
        after = self.loss()
        if not (np.isfinite(before) and np.isfinite(after)):
            raise FloatingPointError(f"distill: expected a finite regression loss, got {before} -> {after}")
        _, y = self.dataset()
        return {"iteration": i, "beta": beta, "states": sum(len(s) for s in self.states),
                "loss_before": before, "loss_after": after, "label_mean_square": float((y**2).mean()),
                "teacher_plant_dependence": float(np.mean(self.plant_dependence)),
                "wall_time_s": time.perf_counter() - t0}

    def validator(self) -> Any:
        """The do-no-harm validation of training (:class:`~coop_envs.agents.evaluate.Validator`: validation
        seeds, nominal and the run's ``eval_mismatch``, each scenario) for the student's env configs."""
        from coop_envs.agents.evaluate import Validator
        from coop_envs.agents.train import validation_envs

        cfg = self.student_cfg
        return Validator(validation_envs(cfg), cfg.eval_mismatch, cfg.eval_episodes, cfg.harm_tolerance)

    def validate(self, validator: Any) -> dict[str, Any]:
        """The student as deployed (its fallback_sigma) through ``validator``: admissible, score, rows."""
        from coop_envs.agents.evaluate import policy_act

        return validator.run(policy_act(self.student, self.student_vn, self.student_cfg.fallback_sigma)[0])

    def save(self, out: Path) -> Path:
        """The student as a run directory: config.yaml, model.zip and its VecNormalize statistics."""
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "config.yaml", yaml.safe_dump(to_dict(self.student_cfg), sort_keys=False))
        path = out / "model.zip"
        self.student_vn.save(str(vecnormalize_path(path)))
        self.student.save(path)
        return path

    def close(self) -> None:
        self.env.close()
        self.student_vn.close()


def distill(teacher_path: Path, out: Path, config: DistillConfig) -> Path:
    """Distil the teacher at ``teacher_path`` (a model of a ``role: teacher`` run) into a student in
    ``out`` (module docstring). After every iteration the student, as deployed, goes through training's
    do-no-harm validation (validation seeds, never held-out ones); ``model.zip`` is the admissible
    iteration with the best score (the initial zero-residual student when none beats it). Writes
    ``distill.json`` (per iteration: states, beta, loss before and after the fit, the labels' mean square,
    the teacher's plant dependence (:meth:`Distiller.collect`), the validation, wall time; the selected
    iteration). Returns the student's model.zip."""
    import torch
    from coop_envs.agents.evaluate import load_model, run_config, vec_normalize_stats

    teacher_cfg = run_config(teacher_path)
    if teacher_cfg.role != "teacher":  # before any model or env is built
        raise ConfigError(f"--teacher: expected a model of a run with role: teacher, got role: {teacher_cfg.role} "
                          f"({teacher_path})")
    vn = vec_normalize_stats(teacher_path, teacher_cfg)
    if vn is None:
        raise ConfigError(f"--teacher: expected a run with normalize: true, got {teacher_path}")
    torch.set_num_threads(teacher_cfg.torch_threads)
    torch.manual_seed(config.seed)
    distiller = Distiller(load_model(teacher_path, teacher_cfg), vn, teacher_cfg, config)
    t0 = time.perf_counter()
    log: list[dict[str, Any]] = []
    try:
        validator = distiller.validator()
        initial = distiller.validate(validator)  # the initial student: the zero residual, i.e. the base
        path, best, selected = distiller.save(out), initial["score"], None
        for i in range(config.iterations):
            entry = distiller.iteration(i)
            entry["validation"] = check = distiller.validate(validator)
            if check["admissible"] and check["score"] > best:  # the do-no-harm selection of training
                best, selected = check["score"], i
                distiller.save(out)
            log.append(entry)
    finally:
        distiller.close()
    doc = {"teacher": str(teacher_path), "command": shlex.join(sys.argv), "config": to_dict(config),
           "initial_validation": initial, "selected_iteration": selected, "iterations": log,
           "wall_time_s": time.perf_counter() - t0}
    atomic_write_text(out / "distill.json", json.dumps(doc, indent=2))
    return path


def cmd_distill(args: Any) -> int:
    """``coop-envs distill --teacher MODEL --out DIR [--iterations N --decisions-per-iteration M ...]``."""
    from coop_envs.paths import output_dir

    config = DistillConfig(iterations=args.iterations, decisions_per_iteration=args.decisions_per_iteration,
                           epochs=args.epochs, seed=args.seed)
    teacher = Path(args.teacher)
    if not teacher.is_file():
        raise ConfigError(f"--teacher: expected a model .zip file, got {args.teacher!r} (no such file)")
    out = Path(args.out)
    if (out / "model.zip").exists():
        raise ConfigError(f"--out: {out} already holds a model.zip")
    output_dir(out)
    path = distill(teacher, out, config)
    log = json.loads((out / "distill.json").read_text())
    last = log["iterations"][-1]
    print(f"wrote {path}: {config.iterations} DAgger iterations, {last['states']} states, regression loss "
          f"{last['loss_before']:.3g} -> {last['loss_after']:.3g} (labels' mean square "
          f"{last['label_mean_square']:.3g}); selected iteration {log['selected_iteration']} "
          f"(None: the initial zero residual) in {log['wall_time_s']:.0f} s")
    return 0
