"""What makes training faster without changing what it learns: the validation's action function
(coop_envs.agents.evaluate.deterministic_actor) is SB3's ``model.predict(obs, deterministic=True)[0]``, bit for
bit, for PPO (clipped Gaussian mean) and SAC (squashed, unscaled), also after the model trained and with
VecNormalize in front (policy_act); ``eval_process: auto`` resolves as documented."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from coop_envs.agents.evaluate import deterministic_actor, policy_act
from coop_envs.agents.train import TrainConfig, validation_in_another_process
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize


@pytest.mark.parametrize("algorithm", [PPO, SAC])
def test_deterministic_actor_is_predict_bit_for_bit(algorithm: type) -> None:
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
    kwargs = {"n_steps": 32, "batch_size": 32, "n_epochs": 1} if algorithm is PPO else {"learning_starts": 24}
    model = algorithm("MlpPolicy", venv, seed=0, device="cpu", **kwargs)
    model.learn(32)  # trained weights, not the initial ones; the policy left in training mode by learn
    if algorithm is PPO:  # means on both sides of the action bound [-2, 2], so that the clip acts
        model.policy.action_net.bias.data += 2.0
    rng = np.random.default_rng(0)
    obs = rng.normal(0.0, 3.0, (200, 3)).astype(np.float32)
    fast = deterministic_actor(model)
    expected = [model.predict(o, deterministic=True)[0] for o in obs]
    got = [fast(o) for o in obs]
    assert all(e.shape == g.shape == (1,) and e.dtype == g.dtype and e.tobytes() == g.tobytes()
               for e, g in zip(expected, got, strict=True))
    if algorithm is PPO:
        assert 0 < sum(float(e[0]) == 2.0 for e in expected) < len(expected)
    vn = venv
    vn.training = False
    act, _ = policy_act(model, vn, None)
    reference = [model.predict(vn.normalize_obs(o).astype(np.float32), deterministic=True)[0] for o in obs[:50]]
    assert all(act(o).tobytes() == r.tobytes() for o, r in zip(obs[:50], reference, strict=True))


def test_eval_process_auto_takes_another_process_only_when_a_core_is_free(monkeypatch: pytest.MonkeyPatch) -> None:
    """True / False are kept; "auto" (the default): another process when at least two CPUs are usable and the
    1-minute load average leaves one of them idle."""
    auto = TrainConfig(name="t", algorithm="PPO")
    assert auto.eval_process == "auto"
    for cpus, load, expected in ((2, 0.5, True), (2, 1.2, False), (1, 0.0, False), (4, 2.9, True), (4, 3.1, False)):
        monkeypatch.setattr("os.sched_getaffinity", lambda pid, n=cpus: set(range(n)))
        monkeypatch.setattr("os.getloadavg", lambda v=load: (v, v, v))
        assert validation_in_another_process(auto) is expected, (cpus, load)
        for fixed in (True, False):
            assert validation_in_another_process(TrainConfig(name="t", algorithm="PPO", eval_process=fixed)) is fixed
