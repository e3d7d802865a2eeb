"""Rapid Motor Adaptation (coop_envs.agents.rma): the teacher sees the plant, the student does not and learns
to act as the teacher by DAgger; real residual envs throughout."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from coop_envs.agents.evaluate import load_policy, resolve_model, trained_agents
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv, ResidualEnvConfig, privileged_size
from coop_envs.agents.rma import DistillConfig, Distiller
from coop_envs.agents.run_config import TrainConfig
from coop_envs.agents.train import build_model, make_vec_env

from coop_envs.cli import main
from coop_envs.config import from_dict, to_dict
from coop_envs.errors import ConfigError

ENV = ResidualEnvConfig(mismatch="randomized", privileged=True)
TEACHER = TrainConfig(name="t", algorithm="PPO", role="teacher", env=ENV, n_envs=1, normalize=True, n_steps=64,
                      batch_size=64, net_arch=(16,), fallback_sigma=6.0, eval_episodes=1, torch_threads=1)


def _teacher() -> tuple[object, object]:
    """A teacher model on its (VecNormalize) env, its action layer random so that its actions vary."""
    env = make_vec_env(TEACHER)
    model = build_model(TEACHER, env, None)
    with torch.no_grad():
        torch.manual_seed(0)
        torch.nn.init.normal_(model.policy.action_net.weight, std=0.05)
    return model, env


def test_teacher_actor_sees_the_plant_and_the_student_does_not() -> None:
    """The teacher's actor takes the whole observation and its action moves with the privileged entries; the
    student's input is the deployable observation, which is the privileged one without its last 7 + 9N entries."""
    teacher, env = _teacher()
    distiller = Distiller(teacher, env, TEACHER, DistillConfig(iterations=1, decisions_per_iteration=2, epochs=1))
    full = teacher.policy.observation_space.shape[0]
    n_arms = int(env.get_attr("n_arms")[0])
    assert distiller.n_obs == full - privileged_size(n_arms)
    assert distiller.student.policy.observation_space.shape[0] == distiller.n_obs
    assert teacher.policy.mlp_extractor.policy_net[0].in_features == full
    assert distiller.student.policy.mlp_extractor.policy_net[0].in_features == distiller.n_obs
    obs = torch.zeros(1, full)
    moved = obs.clone()
    moved[0, distiller.n_obs:] = 1.0
    with torch.no_grad():
        mean = [teacher.policy.get_distribution(o).distribution.mean for o in (obs, moved)]
    assert not torch.equal(mean[0], mean[1])
    # the slice is the deployable observation: same seed, same actions, privileged env and deployable env
    envs = [CoopImpedanceResidualEnv(dataclasses.replace(ENV, privileged=p)) for p in (True, False)]
    o = [e.reset(seed=7)[0] for e in envs]
    for k in range(3):
        assert np.array_equal(o[0][: distiller.n_obs], o[1]), k
        a = np.full(envs[0].action_space.shape, 0.1 * k, np.float32)
        o = [e.step(a)[0] for e in envs]
    distiller.close()


def test_one_dagger_iteration_reduces_the_regression_loss_and_saves_a_deployable_agent(tmp_path: Path) -> None:
    """One iteration (teacher rollouts, labels, fit) lowers the student's loss against the teacher on the states
    it collected; the saved student loads as a trained agent and acts on the deployable observation."""
    teacher, env = _teacher()
    distiller = Distiller(teacher, env, TEACHER, DistillConfig(iterations=1, decisions_per_iteration=24, epochs=20))
    entry = distiller.iteration(0)
    assert entry["states"] == 24 and entry["beta"] == 1.0
    assert entry["label_mean_square"] > 1e-6  # the teacher acts: there is something to match
    assert entry["loss_after"] < 0.5 * entry["loss_before"]
    assert distiller.loss() == pytest.approx(entry["loss_after"])
    path = distiller.save(tmp_path / "student")
    x = distiller.states[0]
    expected = distiller.student.predict(x, deterministic=True)[0][0]
    distiller.close()
    config, act = load_policy(path, fallback_sigma=float("inf"))
    assert config.role == "agent" and not config.env.privileged and config.fallback_sigma == 6.0
    deployable = CoopImpedanceResidualEnv(config.env)
    obs = deployable.reset(seed=5)[0]
    assert act(obs).shape == deployable.action_space.shape
    raw = distiller.student_vn.unnormalize_obs(x[0])  # the first collected state, un-normalised
    np.testing.assert_allclose(act(raw.astype(np.float32)), expected, atol=1e-5)


def test_teacher_role_is_checked_by_name(tmp_path: Path) -> None:
    """role: teacher needs PPO with env.privileged and no asymmetric critic; a deployable agent still may
    not give the actor the plant's parameters; an unknown role is rejected by name; evaluate refuses a
    teacher and distill a non-teacher, on one line with exit status 2."""
    with pytest.raises(ConfigError, match=r"role: teacher: expected algorithm PPO, env\.privileged: true"):
        dataclasses.replace(TEACHER, env=dataclasses.replace(ENV, privileged=False))
    with pytest.raises(ConfigError, match="role: teacher"):
        dataclasses.replace(TEACHER, privileged_critic=True)
    with pytest.raises(ConfigError, match="may reach only an asymmetric critic"):
        dataclasses.replace(TEACHER, role="agent")
    with pytest.raises(ConfigError, match="role"):
        from_dict(TrainConfig, {**to_dict(TEACHER), "role": "student"}, "x.yaml")
    run = tmp_path / "teacher"
    run.mkdir()
    (run / "config.yaml").write_text(yaml.safe_dump(to_dict(TEACHER)))
    teacher, _ = _teacher()
    teacher.save(run / "model.zip")
    with pytest.raises(ConfigError, match="expected a deployable agent, got the teacher"):
        resolve_model(str(run / "model.zip"))


def test_distill_cli_refuses_a_deployable_agent(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    shipped = trained_agents()["residual_mfid_ppo_fallback"]
    assert main(["distill", "--teacher", str(shipped), "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("coop-envs distill: error: --teacher: expected a model of a run with role: teacher, "
                          "got role: agent") and "Traceback" not in err
    assert not (tmp_path / "s" / "model.zip").exists()
