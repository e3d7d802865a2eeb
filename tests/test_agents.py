"""Tests of the residual-RL layer: CoopImpedanceResidual-v1, the mismatch suite, training and evaluation."""

from __future__ import annotations

import dataclasses
import itertools
import json
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from coop_envs.agents.evaluate import episode, evaluate_agent, load_model, resolve_model, run_config
from coop_envs.agents.mismatch import MISMATCH_DIR, list_mismatches, load_mismatch
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv, ResidualEnvConfig, residual_scenario
from coop_envs.agents.train import HELD_OUT_SEED_BASE, TrainConfig, algorithm_class, build_model, make_vec_env, train
from coop_envs.baselines.cascade import CascadePolicy
from coop_envs.baselines.config import controller_variant, load_controller_config
from coop_envs.baselines.evaluate import rollout
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from coop_envs.config import load_yaml
from coop_envs.env import CoopImpedanceEnv
from coop_envs.errors import ConfigError
from coop_envs.params import load_scene
from coop_envs.scenarios import References

TRAINED = Path(__file__).resolve().parent.parent / "agents" / "trained" / "residual_mfid_ppo_fallback" / "model.zip"
TINY = TrainConfig(
    name="smoke",
    env=ResidualEnvConfig(mismatch="randomized"),
    total_timesteps=200,
    n_envs=2,
    vec_env="subproc",
    net_arch=(32, 32),
    batch_size=32,
    learning_starts=50,
    critic_warmup=20,
    checkpoint_every=100,
    progress_bar=False,
)


@pytest.mark.parametrize("residual", ["ee_wrench", "joint_torque"])
def test_zero_residual_equals_cascade(residual: str) -> None:
    """A zero residual gives exactly the (robust) cascade's rollout on CoopImpedance-v1 (torques, wrenches, forces)."""
    config = ResidualEnvConfig(residual=residual)
    env = CoopImpedanceResidualEnv(config, record=True)
    ours = episode(env, lambda obs: np.zeros(env.action_space.shape, np.float32), 7)
    plant = CoopImpedanceEnv(scenario=residual_scenario(config))
    theirs = rollout(plant, CascadePolicy(controller_variant(load_controller_config("all_loops"), "robust")), 7)
    for name in ("torque", "internal_wrench", "contact_force", "object_position_error", "time"):
        assert np.array_equal(getattr(ours, name), getattr(theirs, name)), name
    assert ours.terminated == theirs.terminated


def test_check_env_passes() -> None:
    """Gymnasium's check_env (warnings as errors) and SB3's pass for CoopImpedanceResidual-v1."""
    env = gym.make("CoopImpedanceResidual-v1", mismatch="randomized")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=True)


def test_reward_is_sum_of_named_terms_and_layout_tiles() -> None:
    """reward == sum(info["reward_terms"]) exactly; the layout's slices tile the observation."""
    env = CoopImpedanceResidualEnv(mismatch="stiff_wall")
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(10):
        obs, reward, *_, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        assert reward == sum(info["reward_terms"].values())
        assert set(info["reward_terms"]) == {"internal_wrench", "contact_force", "pose", "residual", "termination"}
    covered = sorted((s.start, s.stop) for s in env.obs_layout.slices.values())
    assert covered[0][0] == 0 and covered[-1][1] == env.obs_layout.size == obs.shape[0]
    assert all(a[1] == b[0] for a, b in itertools.pairwise(covered))


def _plant_signature(env: CoopImpedanceResidualEnv) -> tuple[object, ...]:
    """What the plant is built from: MuJoCo masses, inertias, joint friction, wall, sensor model."""
    m = env.inner.physics.model
    return (
        m.body_mass.tobytes(),
        m.body_inertia.tobytes(),
        m.dof_damping.tobytes(),
        m.dof_frictionloss.tobytes(),
        m.actuator_gear.tobytes(),
        m.site_pos.tobytes(),
        env.inner.scene.wall.stiffness,
        env.inner.sensor_noise,
    )


def _controller_signature(env: CoopImpedanceResidualEnv) -> tuple[object, ...]:
    """What the controller's models are: Pinocchio inertias of its arms, its wall model."""
    assert env.base_policy is not None
    c = env.base_policy.controller
    inertias = tuple(np.concatenate([y.toDynamicParameters() for y in a.model.inertias]).tobytes() for a in c.arms)
    return (inertias, c.config.environment, c.config.arm)


def test_mismatch_configs_change_the_plant_not_the_controller() -> None:
    """Every mismatch config loads; all but nominal change the built plant; none changes the controller's models."""
    names = list_mismatches()
    assert {"nominal", "heavy_object", "heavy_links", "joint_friction", "sensor_noise_bias", "stiff_wall",
            "soft_wall", "randomized", "randomized_heldout", "actuator_gain", "sensor_delay", "grasp_offset",
            "very_stiff_wall"} <= set(names)
    nominal = CoopImpedanceResidualEnv(mismatch="nominal")
    nominal.reset(seed=0)
    for name in names:
        env = CoopImpedanceResidualEnv(mismatch=name)
        env.reset(seed=HELD_OUT_SEED_BASE)
        assert _controller_signature(env) == _controller_signature(nominal), name
        assert (_plant_signature(env) == _plant_signature(nominal)) == (name == "nominal"), name
    heavy = CoopImpedanceResidualEnv(mismatch="heavy_links")
    scene = load_scene()
    assert heavy.inner.scene.arm.upper_arm.mass == pytest.approx(1.2 * scene.arm.upper_arm.mass)
    assert heavy.controller_config.arm == scene.arm
    assert CoopImpedanceResidualEnv(mismatch="heavy_object").inner.scene.object.mass == 0.5


def test_randomized_draws_follow_the_seed() -> None:
    """The randomized plant is a function of the reset seed; different seeds give different plants."""
    env = CoopImpedanceResidualEnv(mismatch="randomized")
    plants = [env.reset(seed=s)[1]["plant"] for s in (3, 4, 3)]
    assert plants[0] == plants[2] and plants[0] != plants[1]


def test_mismatch_yaml_unknown_key_rejected(tmp_path: Path) -> None:
    """A misspelt key in a mismatch YAML is an error naming it."""
    path = tmp_path / "bad.yaml"
    path.write_text((MISMATCH_DIR / "heavy_object.yaml").read_text().replace("object_mass", "object_mas"))
    with pytest.raises(ConfigError, match="object_mas"):
        load_mismatch(path)


def test_commanded_penetration_uses_the_controllers_wall_model() -> None:
    """On the stiff wall the commanded penetration is f_c / S_env of the controller (1e4), not the plant's."""
    env = CoopImpedanceResidualEnv(mismatch="stiff_wall")
    assert env.inner.scene.wall.stiffness == 2e4
    cfg = env.inner.scenario
    assert cfg.contact is not None
    out = References.allocate(2)
    env.inner.reference.evaluate(cfg.duration, out)
    moved = cfg.initial_pose.position[2] + cfg.translation[0].amplitude[2]
    assert out.p[2] == pytest.approx(moved + cfg.contact.force / 1e4, abs=1e-12)


def test_from_scratch_env_zero_action_is_zero_torque() -> None:
    """base 'none': the learner's action is the whole normalised torque (zero action, zero torque)."""
    env = CoopImpedanceResidualEnv(ResidualEnvConfig(base="none", residual="joint_torque"), record=True)
    env.reset(seed=0)
    *_, info = env.step(np.zeros(12, np.float32))
    assert not np.any(info["trace"]["torque"])
    with pytest.raises(ConfigError):
        ResidualEnvConfig(base="none", residual="ee_wrench")


def test_train_config_files_load() -> None:
    """Every configs/train/*.yaml maps onto TrainConfig."""
    paths = sorted((MISMATCH_DIR.parent / "train").glob("*.yaml"))
    assert paths
    for p in paths:
        load_yaml(TrainConfig, p)


@pytest.mark.parametrize("algorithm", ["SAC", "TD3", "PPO"])
def test_policy_starts_at_zero(algorithm: str) -> None:
    """The freshly built policy's deterministic action is exactly zero (training starts from the cascade)."""
    config = dataclasses.replace(TINY, algorithm=algorithm, n_envs=1)
    env = make_vec_env(config)
    model = build_model(config, env, None)
    obs = env.reset()
    assert not np.any(model.predict(obs, deterministic=True)[0])
    env.close()


@pytest.fixture(scope="module")
def smoke_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Two tiny SAC trainings with the same seed."""
    a, b = tmp_path_factory.mktemp("run_a"), tmp_path_factory.mktemp("run_b")
    train(TINY, a)
    train(TINY, b)
    return a, b


def test_smoke_training_saves_a_model_that_loads_and_predicts(smoke_runs: tuple[Path, Path]) -> None:
    """A few hundred decisions of SAC write model.zip, checkpoints and run.json; the model loads and predicts."""
    run = smoke_runs[0]
    assert (run / "config.yaml").exists() and (run / "run.json").exists() and (run / "tb").is_dir()
    model = load_model(run / "model.zip", run_config(run / "model.zip"))
    env = CoopImpedanceResidualEnv()
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert action.shape == env.action_space.shape and np.all(np.abs(action) <= 1)


def test_same_seed_same_first_checkpoint(smoke_runs: tuple[Path, Path]) -> None:
    """Two trainings with the same seed give identical actions from their first checkpoint."""
    cls = algorithm_class("SAC")
    models = [cls.load(r / "checkpoints" / "model_100_steps.zip", device="cpu") for r in smoke_runs]
    env = CoopImpedanceResidualEnv(mismatch="randomized")
    obs = np.stack([env.reset(seed=s)[0] for s in range(5)])
    a, b = (m.predict(obs, deterministic=True)[0] for m in models)
    assert np.any(a) and np.array_equal(a, b)


def test_resume_from_checkpoint(smoke_runs: tuple[Path, Path], tmp_path: Path) -> None:
    """Training resumes from a checkpoint (and its replay buffer) up to the configured total."""
    ckpt = smoke_runs[0] / "checkpoints" / "model_100_steps.zip"
    path = train(dataclasses.replace(TINY, total_timesteps=160), tmp_path, resume=ckpt)
    assert algorithm_class("SAC").load(path, device="cpu").num_timesteps == 160


def test_committed_agent_loads_and_evaluates() -> None:
    """The committed agent loads with its fallback and its evaluation on two held-out episodes runs."""
    doc, first = evaluate_agent(resolve_model("residual_mfid_ppo_fallback"), "randomized_heldout", 2, 0)
    assert doc["seeds"] == [HELD_OUT_SEED_BASE, HELD_OUT_SEED_BASE + 1] and doc["name"] == "randomized_heldout"
    assert doc["fallback"]["sigma"] == 6.0 and 0.0 <= doc["fallback"]["fraction"] <= 1.0
    s = doc["summary"]["contact_force_error_rms"]
    assert np.isfinite(s["agent"]["mean"]) and np.isfinite(s["cascade"]["mean"])
    assert all(len(r.time) > 0 for r in first.values())


def test_evaluate_cli_accepts_a_yaml_path_and_keys_by_name(tmp_path: Path) -> None:
    """--mismatch PATH.yaml works; evaluation.json is keyed by the config's name; the figure name is safe."""
    from coop_envs.cli import main

    path = tmp_path / "odd name.yaml"
    path.write_text((MISMATCH_DIR / "stiff_wall.yaml").read_text().replace("name: stiff_wall", "name: my/wall"))
    out = tmp_path / "ev"
    code = main(["evaluate", "--policy", "residual", "--model", str(TRAINED), "--mismatch", str(path),
                 "--episodes", "1", "--scenario", "wall_all_loops", "--controller", "all_loops", "--out", str(out)])
    assert code == 0
    doc = json.loads((out / "evaluation.json").read_text())
    assert list(doc) == ["my/wall"] and doc["my/wall"]["controller"] == "all_loops+pi_mfid"
    assert (out / "figure_my_wall.png").exists()


def test_evaluate_honours_scenario_and_controller() -> None:
    """--scenario / --controller replace the agent's env scenario and base controller (not ignored)."""
    doc, first = evaluate_agent(TRAINED, "nominal", 1, 0, scenario="free_motion_internal")
    assert doc["scenario"] == "free_motion_internal" and doc["controller"] == "motion_internal+pi_mfid"
    assert not np.any(first["cascade"].contact_force)
    doc, _ = evaluate_agent(TRAINED, "nominal", 1, 0, controller="motion_object")
    assert doc["scenario"] == "wall_all_loops" and doc["controller"] == "motion_object+pi_mfid"
