"""The privileged (asymmetric) critic: the plant's parameters in the observation, hidden from the actor."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
from coop_envs.agents.evaluate import load_policy
from coop_envs.agents.mismatch import PlantMismatch
from coop_envs.agents.policies import MaskedFlattenExtractor, PrivilegedCriticPolicy
from coop_envs.agents.residual_env import (
    CoopImpedanceResidualEnv,
    ResidualEnvConfig,
    privileged_features,
    privileged_size,
)
from coop_envs.agents.train import TrainConfig, train
from stable_baselines3 import PPO

from coop_envs.errors import ConfigError
from coop_envs.params import load_scene

PRIVILEGED = ResidualEnvConfig(mismatch="randomized", privileged=True)


def test_privileged_features_are_zero_on_nominal_and_follow_the_plant() -> None:
    """Nominal gives zeros; each parameter (wall, masses, friction, gains, delay, bias, offset) scales as stated."""
    nominal = load_scene()
    n = nominal.n_arms
    assert np.array_equal(privileged_features(PlantMismatch(), nominal, np.zeros(6 * n)), np.zeros(privileged_size(n)))
    plant = PlantMismatch(wall_stiffness=2.0 * nominal.wall.stiffness, object_mass=nominal.object.mass + 0.1,
                          link_mass_factor=1.1, joint_damping=0.05, joint_frictionloss=0.005, actuator_gain=(0.9,),
                          sensor_delay_steps=1, grasp_offset=((0.002, 0.0, 0.0), (0.0, -0.001, 0.0)))
    bias = np.tile([0.1, 0.0, 0.0, 0.0, 0.0, 0.01], n)
    f = privileged_features(plant, nominal, bias)
    np.testing.assert_allclose(f[:7], [1.0, 0.1 / nominal.object.mass, 1.0, 1.0, 1.0, -1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(f[7:7 + 6 * n], np.tile([1.0, 0, 0, 0, 0, 1.0], n), atol=1e-12)
    np.testing.assert_allclose(f[7 + 6 * n:], [1.0, 0, 0, 0, -0.5, 0], atol=1e-12)


@pytest.mark.parametrize("fast", [True, False])
def test_observation_carries_the_episode_plant(fast: bool) -> None:
    """The observation's last 7 + 9N entries are the drawn plant's privileged features (float32) all episode."""
    env = CoopImpedanceResidualEnv(PRIVILEGED, fast=fast)
    sl = env.obs_layout.slices["privileged"]
    assert sl.stop == env.observation_space.shape[0] and sl.stop - sl.start == privileged_size(env.n_arms)
    obs, _ = env.reset(seed=3)
    expected = np.clip(privileged_features(env.plant, env.nominal_scene, env.inner._bias), -10, 10).astype(np.float32)
    assert np.any(expected != 0.0)  # a randomized plant differs from nominal
    for _ in range(3):
        assert np.array_equal(obs[sl], expected)
        obs = env.step(np.zeros(env.action_space.shape, np.float32))[0]


def test_fast_and_reference_observations_agree_with_privileged_part() -> None:
    """fast=True and fast=False give the same observations bit for bit with the privileged part, over two plants."""
    envs = [CoopImpedanceResidualEnv(PRIVILEGED, fast=f) for f in (True, False)]
    rng = np.random.default_rng(2)
    for episode in range(2):
        outs = [e.reset(seed=8 + episode)[0] for e in envs]
        assert np.array_equal(outs[0], outs[1])
        for _ in range(5):
            a = rng.uniform(-0.3, 0.3, envs[0].action_space.shape).astype(np.float32)
            outs = [e.step(a)[0] for e in envs]
            assert np.array_equal(outs[0], outs[1])


def test_actor_ignores_the_privileged_entries_and_the_critic_uses_them() -> None:
    """Changing only the privileged entries leaves the action distribution bit-identical and changes the value."""
    env = CoopImpedanceResidualEnv(PRIVILEGED)
    size = env.observation_space.shape[0]
    hidden = (size - privileged_size(env.n_arms), size)
    torch.manual_seed(0)
    policy = PrivilegedCriticPolicy(env.observation_space, env.action_space, lambda _: 1e-3, hidden=hidden,
                                    net_arch={"pi": [16], "vf": [16]})
    obs = torch.as_tensor(np.stack([env.reset(seed=s)[0] for s in range(4)]))
    other = obs.clone()
    other[:, hidden[0]:] = torch.randn(4, hidden[1] - hidden[0])
    with torch.no_grad():
        assert torch.equal(policy.get_distribution(obs).distribution.mean,
                           policy.get_distribution(other).distribution.mean)
        assert not torch.allclose(policy.predict_values(obs), policy.predict_values(other))
        visible = obs.clone()
        visible[:, 0] += 1.0  # a measured entry does reach the actor
        assert not torch.equal(policy.get_distribution(obs).distribution.mean,
                               policy.get_distribution(visible).distribution.mean)


def test_privileged_entries_reach_only_an_asymmetric_ppo_critic() -> None:
    """env.privileged without privileged_critic, and privileged_critic with SAC or without the part, are rejected."""
    with pytest.raises(ConfigError, match="expected privileged_critic: true"):
        TrainConfig(name="x", algorithm="PPO", env=PRIVILEGED)
    with pytest.raises(ConfigError, match=r"expected algorithm PPO and env\.privileged: true, got SAC"):
        TrainConfig(name="x", algorithm="SAC", env=PRIVILEGED, privileged_critic=True)
    with pytest.raises(ConfigError, match=r"env\.privileged: false"):
        TrainConfig(name="x", algorithm="PPO", privileged_critic=True)


def test_privileged_critic_training_saves_and_loads(tmp_path: Path) -> None:
    """A tiny PPO run with the privileged critic saves a model that reloads as that policy, hiding the part."""
    cfg = TrainConfig(name="priv", algorithm="PPO", env=PRIVILEGED, privileged_critic=True, total_timesteps=64,
                      n_envs=2, n_steps=32, batch_size=32, n_epochs=1, net_arch=(16,), normalize=True,
                      checkpoint_every=64, progress_bar=False)
    path = train(cfg, tmp_path)
    config, act = load_policy(path)
    assert config.privileged_critic and config.env.privileged
    env = CoopImpedanceResidualEnv(dataclasses.replace(config.env, reward_baseline="none"))
    sl = env.obs_layout.slices["privileged"]
    policy = PPO.load(path, device="cpu").policy
    assert isinstance(policy, PrivilegedCriticPolicy) and policy.hidden == (sl.start, sl.stop)
    assert isinstance(policy.pi_features_extractor, MaskedFlattenExtractor)
    obs = env.reset(seed=0)[0]
    other = obs.copy()
    other[sl] = 5.0
    assert np.array_equal(act(obs), act(other))
