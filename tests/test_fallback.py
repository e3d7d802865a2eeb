"""Tests of the fallback to the base controller outside the training envelope (coop_envs.agents.fallback)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from coop_envs.agents.evaluate import (
    agent_policy,
    episode,
    evaluate_agent,
    evaluation_config,
    load_model,
    policy_act,
    resolve_model,
    run_config,
    vec_normalize_stats,
)
from coop_envs.agents.fallback import Fallback
from coop_envs.agents.mismatch import MismatchConfig, PlantMismatch
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv, ResidualEnvConfig
from coop_envs.agents.train import TrainConfig, train

from coop_envs.cli import main
from coop_envs.errors import ConfigError

AGENT = "residual_mfid_ppo_fallback"  # the shipped agent trained with normalize: true (and sigma 6)


def _env(config: ResidualEnvConfig, mismatch: str | MismatchConfig = "nominal") -> CoopImpedanceResidualEnv:
    return CoopImpedanceResidualEnv(evaluation_config(dataclasses.replace(config, scenario="wall_all_loops")),
                                    mismatch=mismatch, record=True)


def test_envelope_is_sigma_standard_deviations_of_the_training_statistics() -> None:
    """An entry sigma sqrt(var + eps) from its mean is inside, a hair beyond or NaN is outside; counts follow."""
    mean, var = np.array([1.0, -2.0]), np.array([4.0, 0.25])
    fb = Fallback(mean, var, 0.0, 3.0)
    assert not fb.outside(np.array([1.0 + 3 * 2.0, -2.0 - 3 * 0.5], np.float32))
    assert fb.outside(np.array([1.0, -2.0 - 3 * 0.5 * 1.001], np.float32))
    assert fb.outside(np.array([1.0 + 3 * 2.0 * 1.001, -2.0], np.float32))
    assert (fb.decisions, fb.fallbacks, fb.fraction) == (3, 2, 2 / 3)
    assert fb.outside(np.array([math.nan, -2.0], np.float32))  # NaN is never inside
    zero_var = Fallback(np.zeros(1), np.zeros(1), 1e-8, 2.0)  # VecNormalize's epsilon keeps the envelope open
    assert not zero_var.outside(np.array([1.9e-4], np.float32)) and zero_var.outside(np.array([2.1e-4], np.float32))
    assert not Fallback(mean, var, 0.0, math.inf).outside(np.array([1e30, -1e30], np.float32))
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ConfigError, match="fallback_sigma: expected a value > 0"):
            Fallback(mean, var, 0.0, bad)


def test_wrapped_policy_acts_inside_and_gives_zero_outside() -> None:
    """wrap returns the policy's own action inside the envelope and exact zeros outside."""
    fb = Fallback(np.zeros(3), np.ones(3), 0.0, 2.0)
    action = np.array([0.3, -0.7], np.float32)
    act = fb.wrap(lambda obs: action)
    assert np.array_equal(act(np.array([1.0, -1.9, 0.0], np.float32)), action)
    assert np.array_equal(act(np.array([0.0, 2.5, 0.0], np.float32)), [0.0, 0.0])


def test_fallback_everywhere_is_the_base_bit_for_bit() -> None:
    """With a vanishing envelope every decision falls back: the agent's episode is the base's exactly."""
    config, act, fb = agent_policy(resolve_model(AGENT), 1e-12)
    assert fb is not None
    env = _env(config.env)
    agent = episode(env, act, 95000)
    base = episode(env, lambda obs: np.zeros(env.action_space.shape, np.float32), 95000)
    assert fb.fraction == 1.0
    for field in dataclasses.fields(agent):
        assert np.array_equal(getattr(agent, field.name), getattr(base, field.name)), field.name


def test_infinite_sigma_is_the_policy_without_fallback() -> None:
    """sigma = inf never falls back and gives the same episode as the run's policy without a fallback."""
    path = resolve_model(AGENT)
    config = run_config(path)
    plain, none = policy_act(load_model(path, config), vec_normalize_stats(Path(path), config), None)
    assert none is None
    _, act, fb = agent_policy(resolve_model(AGENT), math.inf)
    env = _env(config.env)
    a, b = episode(env, plain, 95001), episode(env, act, 95001)
    assert fb is not None and fb.decisions > 0 and fb.fallbacks == 0
    assert np.array_equal(a.contact_force, b.contact_force) and np.array_equal(a.torque, b.torque)
    zero = episode(env, lambda obs: np.zeros(env.action_space.shape, np.float32), 95001)
    assert not np.array_equal(a.torque, zero.torque)  # the agent does act here


def test_envelope_is_inert_on_the_nominal_plant() -> None:
    """At sigma 8 the shipped agent never falls back on the nominal plant (a wall beyond training at its
    own sigma: test_committed_agent_deploys_with_its_fallback)."""
    config, act, fb = agent_policy(resolve_model(AGENT), 8.0)
    assert fb is not None
    episode(_env(config.env), act, 95002)
    assert fb.decisions > 0 and fb.fallbacks == 0


def test_committed_agent_deploys_with_its_fallback() -> None:
    """The committed agent's run sets sigma 6, load_policy applies it, and it falls back on more than 5% of
    its decisions on a 3e4 N/m wall (training: 5e3-1.5e4), at least 4 times as often as on the nominal plant."""
    config, act, fb = agent_policy(resolve_model("residual_mfid_ppo_fallback"))
    assert config.fallback_sigma == 6.0 and fb is not None and fb.sigma == 6.0
    episode(_env(config.env), act, 95003)
    nominal = fb.fraction
    fb.reset_counts()
    episode(_env(config.env, MismatchConfig(name="wall_3e4", plant=PlantMismatch(wall_stiffness=3e4))), act, 95003)
    assert fb.fraction > max(0.05, 4.0 * nominal), (fb.fraction, nominal)


def test_fallback_needs_normalisation_statistics() -> None:
    """fallback_sigma is refused without VecNormalize (no envelope) and for sigma <= 0."""
    with pytest.raises(ConfigError, match="fallback_sigma: expected a value > 0 with normalize: true"):
        TrainConfig(name="x", fallback_sigma=8.0)
    with pytest.raises(ConfigError, match="fallback_sigma: expected a value > 0"):
        TrainConfig(name="x", normalize=True, fallback_sigma=0.0)
    with pytest.raises(ConfigError, match="expected a run with normalize: true"):
        agent_policy(resolve_model("scratch_ppo"), 8.0)


def test_training_validates_with_the_fallback(tmp_path: Path) -> None:
    """A run whose fallback covers every decision (sigma 1e-12) validates the base alone: every
    evaluation in eval.json is admissible with score exactly 0."""
    cfg = TrainConfig(
        name="fb", algorithm="PPO", env=ResidualEnvConfig(mismatch="randomized", setpoint_channels=("wall",)),
        total_timesteps=64, n_envs=1, n_steps=32, batch_size=32, n_epochs=1, net_arch=(16,), normalize=True,
        eval_every=32, eval_episodes=1, checkpoint_every=64, progress_bar=False, fallback_sigma=1e-12,
        eval_process=False,
    )
    train(cfg, tmp_path)
    curve = json.loads((tmp_path / "eval.json").read_text())
    assert len(curve) >= 2
    assert all(e["admissible"] and e["score"] == 0.0 for e in curve)
    for e in curve:
        for row in e["rows"]:
            assert row["policy"] == row["base"]


def test_evaluation_reports_the_fallback_fraction(tmp_path: Path) -> None:
    """evaluate_agent records the sigma and fraction; --fallback-sigma off records a fraction of 0."""
    doc, _ = evaluate_agent(resolve_model(AGENT), "nominal", 1, 0, baselines=(), fallback_sigma=1e-12)
    assert doc["fallback"] == {"sigma": 1e-12, "fraction": 1.0}
    assert doc["summary"]["contact_force_error_rms"]["agent"]["mean"] > 0
    assert main(["evaluate", "--policy", "residual", "--model", AGENT, "--mismatch", "nominal", "--episodes", "1",
                 "--fallback-sigma", "off", "--out", str(tmp_path)]) == 0
    saved = json.loads((tmp_path / "evaluation.json").read_text())["nominal"]
    assert saved["fallback"] == {"sigma": math.inf, "fraction": 0.0}
