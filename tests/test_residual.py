"""Tests of the residual env's identification observation, counterfactual reward, curriculum and the
do-no-harm selection of training."""

from __future__ import annotations

import dataclasses
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from coop_envs.agents.evaluate import Validator, load_policy
from coop_envs.agents.mismatch import GROUPS, PlantMismatch, load_mismatch
from coop_envs.agents.residual_env import (
    CoopImpedanceResidualEnv,
    CurriculumConfig,
    ResidualEnvConfig,
    residual_observation_layout,
)
from coop_envs.agents.train import TrainConfig, train

from coop_envs.errors import ConfigError
from coop_envs.params import load_scene


def _rollout(env: CoopImpedanceResidualEnv, seed: int, n: int, action: np.ndarray | None = None) -> list:
    obs, _ = env.reset(seed=seed)
    out = [(obs, None)]
    a = np.zeros(env.action_space.shape, np.float32) if action is None else action
    for _ in range(n):
        obs, _, term, trunc, info = env.step(a)
        out.append((obs, info))
        if term or trunc:
            break
    return out


def test_counterfactual_reward_is_zero_for_the_base_and_negative_for_harm() -> None:
    """Zero action: every tracking term is exactly 0 (the base's own rollout); a constant residual scores < 0."""
    env = CoopImpedanceResidualEnv(ResidualEnvConfig(mismatch="randomized"))
    for _, info in _rollout(env, 3, 30)[1:]:
        assert all(info["reward_terms"][t] == 0.0 for t in ("internal_wrench", "contact_force", "pose"))
    harm = np.full(12, 0.3, np.float32)
    total = sum(info["reward_terms"]["internal_wrench"] + info["reward_terms"]["pose"]
                for _, info in _rollout(env, 3, 30, harm)[1:])
    assert total < 0.0


def test_layout_sizes_follow_the_documented_formula() -> None:
    """94 floats without history/features (the old layout), 83 + A + k(3 + 24 + A) + 13 with them (N = 2)."""
    assert residual_observation_layout(2, 12).size == 94
    for a, k in ((12, 8), (22, 8), (34, 3)):
        assert residual_observation_layout(2, a, k, True).size == 83 + a + k * (3 + 24 + a) + 13
    env = CoopImpedanceResidualEnv()
    assert env.observation_space.shape == (env.obs_layout.size,) == (420,)


def test_history_window_shifts_by_one_decision() -> None:
    """The window's newest entry becomes the second newest at the next decision (oldest dropped)."""
    env = CoopImpedanceResidualEnv(ResidualEnvConfig(reward_baseline="none"))
    lay, e = env.obs_layout, env._entry_size
    obs = [o for o, _ in _rollout(env, 1, 6, np.full(12, 0.1, np.float32))]
    for prev, cur in itertools.pairwise(obs[1:]):
        h0, h1 = lay.get(prev, "history"), lay.get(cur, "history")
        assert np.array_equal(h1[:-e], h0[e:])
    h = lay.get(obs[0], "history").reshape(env.config.history, e)
    assert np.all(h == h[0])  # filled with the reset values


def test_integrals_restart_when_contact_is_commanded() -> None:
    """At the first decision with contact commanded each integral equals that decision's error / decision_hz."""
    env = CoopImpedanceResidualEnv(ResidualEnvConfig(reward_baseline="none"))
    lay = env.obs_layout
    s = env._obs_scale
    seen = False
    for obs, _ in _rollout(env, 2, 40)[1:]:
        if lay.get(obs, "contact_phase")[0] == 1.0:
            for integral, source in (("pose_error_integral", "pose_error"),
                                     ("internal_wrench_error_integral", "internal_wrench_error")):
                i_val = lay.get(obs * s, integral)
                e_val = lay.get(obs * s, source) / env.config.decision_hz
                assert np.allclose(i_val, e_val, rtol=1e-5, atol=1e-9), integral
            seen = True
            break
        before = obs
    assert seen and np.any(lay.get(before, "pose_error_integral") != 0.0)


def test_curriculum_draws_nominal_and_single_mismatches() -> None:
    """nominal_fraction 1 gives only nominal plants; single_episodes gives exactly one active group."""
    env = CoopImpedanceResidualEnv(ResidualEnvConfig(
        mismatch="randomized", reward_baseline="none", curriculum=CurriculumConfig(nominal_fraction=1.0)))
    assert all(env.reset(seed=s)[1]["plant"] == PlantMismatch() for s in range(5))
    ranges = load_mismatch("randomized").randomize
    assert ranges is not None
    scene = load_scene()
    rng = np.random.default_rng(0)
    for g in ranges.groups():
        p = ranges.draw(rng, scene, only=g)
        changed = {
            "object_mass": p.object_mass is not None, "link_mass_factor": p.link_mass_factor != 1.0,
            "friction": p.joint_damping > 0, "sensor": p.sensor_noise != PlantMismatch().sensor_noise,
            "wall_stiffness": p.wall_stiffness is not None,
        }
        assert [k for k, v in changed.items() if v] == [g]
    with pytest.raises(ConfigError, match="only"):
        ranges.draw(rng, scene, only="grasp_offset")
    assert set(ranges.groups()) < set(GROUPS)


def test_from_scratch_cannot_have_a_counterfactual() -> None:
    """base 'none' defaults to the raw reward; asking it for a counterfactual is an error."""
    assert not ResidualEnvConfig(base="none").counterfactual
    assert ResidualEnvConfig().counterfactual
    with pytest.raises(ConfigError, match="no base rollout"):
        ResidualEnvConfig(base="none", reward_baseline="counterfactual")


def test_validator_admits_the_base_with_score_zero() -> None:
    """The zero-residual policy is admissible on nominal and scores exactly 0 on the training mix."""
    v = Validator((ResidualEnvConfig(),), "randomized", 1, 0.02)
    res = v.run(lambda obs: np.zeros(12, np.float32))
    assert res["admissible"] and res["score"] == 0.0
    bad = v.run(lambda obs: np.full(12, 0.5, np.float32))
    assert not bad["admissible"]


def test_do_no_harm_training_with_vecnormalize(tmp_path: Path) -> None:
    """A tiny PPO run on two scenarios with VecNormalize writes eval.json, model.zip (selected) and
    its normalisation statistics; load_policy applies them and predicts."""
    cfg = TrainConfig(
        name="dnh", algorithm="PPO", env=ResidualEnvConfig(mismatch="randomized"),
        scenarios=("wall_all_loops", "free_motion_internal"), total_timesteps=128, n_envs=2, n_steps=32,
        batch_size=32, n_epochs=1, net_arch=(16,), normalize=True, eval_every=64, eval_episodes=1,
        checkpoint_every=64, progress_bar=False,
    )
    path = train(cfg, tmp_path)
    curve = json.loads((tmp_path / "eval.json").read_text())
    assert curve[0]["decisions"] == 0 and curve[0]["selected"] and curve[0]["score"] == 0.0
    assert {r["scenario"] for r in curve[0]["rows"]} == {"wall_all_loops", "free_motion_internal"}
    assert (tmp_path / "model_vecnormalize.pkl").exists() and (tmp_path / "final_model.zip").exists()
    config, act = load_policy(path)
    assert config.normalize
    obs = CoopImpedanceResidualEnv(dataclasses.replace(config.env, reward_baseline="none")).reset(seed=0)[0]
    assert act(obs).shape == (12,)
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["env_decisions"] >= 128 and run["gradient_steps"] > 0
