"""CoopImpedanceResidual-v2 against -v1 (docs/versioning.md): v2's reward baseline defaults to none (no
counterfactual twin), v1 keeps the counterfactual bit for bit, both through gym.make and gym.make_vec."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv, ResidualEnvConfig

from coop_envs.errors import ConfigError

# 1.5 s at 10 decisions/s: 15 decisions of 100 physics steps; reward_baseline left unset (the id decides)
SHORT = ResidualEnvConfig(scenario="free_motion_internal", mismatch="randomized", decision_hz=10.0)


def _episode(env: gym.Env, seed: int) -> tuple[list[bytes], list[float], list[dict[str, float]]]:
    """One episode with seeded random actions: the observations' bytes, the rewards and the reward terms."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    observations, rewards, terms = [obs.tobytes()], [], []
    done = False
    while not done:
        action = rng.uniform(-0.5, 0.5, env.action_space.shape).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs.tobytes())
        rewards.append(reward)
        terms.append(info["reward_terms"])
        done = terminated or truncated
    return observations, rewards, terms


def test_v2_defaults_to_no_twin_and_an_explicit_baseline_wins() -> None:
    """v2 resolves an unset reward_baseline to none (no twin built); v1 and the class keep the counterfactual;
    an explicit config value wins on v2; a bad default is rejected by name."""
    v1, v2 = gym.make("CoopImpedanceResidual-v1").unwrapped, gym.make("CoopImpedanceResidual-v2").unwrapped
    assert ResidualEnvConfig().reward_baseline is None and CoopImpedanceResidualEnv().config.counterfactual
    assert v1.config.reward_baseline is None and v1.config.counterfactual and v1._counterfactual is not None
    assert v2.config.reward_baseline == "none" and not v2.config.counterfactual and v2._counterfactual is None
    assert dataclasses.replace(v2.config, reward_baseline=None) == v1.config  # nothing else differs
    explicit = gym.make("CoopImpedanceResidual-v2", config={"reward_baseline": "counterfactual"}).unwrapped
    assert explicit.config.counterfactual and explicit._counterfactual is not None
    scratch = {"base": "none", "residual": "joint_torque"}
    assert gym.make("CoopImpedanceResidual-v2", config=scratch).unwrapped.config.reward_baseline is None
    with pytest.raises(ConfigError, match="default_reward_baseline: expected 'counterfactual', 'none' or None, got"):
        CoopImpedanceResidualEnv(default_reward_baseline="twin")  # type: ignore[arg-type]


def test_v1_keeps_the_counterfactual_and_v2_is_v1_without_it() -> None:
    """Same seeds and actions: v1 equals the class with reward_baseline counterfactual stated, bit for bit
    (its default unchanged); v2 equals v1 with reward_baseline none, bit for bit; the dynamics (observations)
    are the same under both rewards, and each reward is exactly the sum of its named terms."""
    v1 = _episode(gym.make("CoopImpedanceResidual-v1", config=SHORT), 95001)
    stated = _episode(CoopImpedanceResidualEnv(dataclasses.replace(SHORT, reward_baseline="counterfactual")), 95001)
    v2 = _episode(gym.make("CoopImpedanceResidual-v2", config=SHORT), 95001)
    v1_none = _episode(gym.make("CoopImpedanceResidual-v1", config=dataclasses.replace(SHORT, reward_baseline="none")),
                       95001)
    assert v1 == stated
    assert v2 == v1_none
    assert v2[0] == v1[0]  # same plant, same observations: only the reward differs
    assert v2[1] != v1[1]
    for _, rewards, terms in (v1, v2):
        assert len(rewards) == 15
        assert all(r == sum(t.values()) for r, t in zip(rewards, terms, strict=True))
    # v1's tracking terms are improvements over the base (either sign); v2's are the plain penalties (<= 0)
    assert all(t[k] <= 0.0 for t in v2[2] for k in ("internal_wrench", "contact_force", "pose"))
    assert any(t["internal_wrench"] > 0.0 for t in v1[2]) or any(t["pose"] > 0.0 for t in v1[2])


def test_make_vec_of_v2_equals_single_v2_envs() -> None:
    """gym.make_vec("CoopImpedanceResidual-v2", num_envs=2) carries v2's default to every env and steps as two
    single v2 envs do, bit for bit."""
    venv = gym.make_vec("CoopImpedanceResidual-v2", num_envs=2, config=SHORT)
    assert [c.reward_baseline for c in venv.get_attr("config")] == ["none", "none"]
    singles = [gym.make("CoopImpedanceResidual-v2", config=SHORT) for _ in range(2)]
    obs, _ = venv.reset(seed=95010)
    assert obs.tobytes() == np.stack([e.reset(seed=95010 + i)[0] for i, e in enumerate(singles)]).tobytes()
    rng = np.random.default_rng(1)
    for _ in range(6):
        actions = rng.uniform(-0.5, 0.5, venv.action_space.shape).astype(np.float32)
        obs, rewards, _, _, _ = venv.step(actions)
        steps = [e.step(a) for e, a in zip(singles, actions, strict=True)]
        assert obs.tobytes() == np.stack([s[0] for s in steps]).tobytes()
        assert rewards.tolist() == [s[1] for s in steps]
    venv.close()
