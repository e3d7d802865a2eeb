"""The native vector env (coop_envs.agents.vector_env) and its SB3 adapter: registered through the spec's
vector entry point, Gymnasium's NEXT_STEP autoreset, and bit-identical to single envs stepped alike."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv, ResidualEnvConfig
from coop_envs.agents.sb3_vec_env import SB3VecEnv
from coop_envs.agents.train import TrainConfig, train
from coop_envs.agents.vector_env import CoopResidualVectorEnv, CoopVectorEnv
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import DummyVecEnv
from torch import equal as torch_equal

from coop_envs.task import TerminationLimits

# 1.5 s at 10 decisions/s: 15 decisions of 100 physics steps
SHORT = ResidualEnvConfig(scenario="free_motion_internal", mismatch="randomized", decision_hz=10.0)
# Episodes that the random actions below end by the pose-error limit within a few decisions (errors up to 10 mm).
EARLY = dataclasses.replace(SHORT, limits=TerminationLimits(max_position_error=0.008))


@pytest.mark.parametrize(("env_id", "cls"), [
    ("CoopImpedanceResidual-v2", CoopResidualVectorEnv), ("CoopImpedanceResidual-v1", CoopResidualVectorEnv),
    ("CoopImpedanceResidual-v0", CoopResidualVectorEnv),
    ("CoopImpedance-v1", CoopVectorEnv), ("CoopImpedance-v0", CoopVectorEnv),
])
def test_make_vec_builds_the_native_vector_env(env_id: str, cls: type) -> None:
    """gym.make_vec's default mode is the spec's vector entry point: the native vector env, with the id's
    version defaults, NEXT_STEP autoreset declared and batched spaces."""
    venv = gym.make_vec(env_id, num_envs=2)
    assert type(venv) is cls
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert venv.observation_space.shape == (2, *venv.single_observation_space.shape)
    assert venv.get_attr("rest_reset") == ((not env_id.endswith("-v0"),) * 2)
    assert type(gym.make_vec(env_id, num_envs=2, vectorization_mode="sync")) is gym.vector.SyncVectorEnv
    venv.close()


def _assert_same_vector_info(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert sorted(a) == sorted(b)
    for key, value in a.items():
        if isinstance(value, dict):
            _assert_same_vector_info(value, b[key])
        else:
            assert all(np.array_equal(x, y) for x, y in zip(value, b[key], strict=True)), key


def test_plain_vector_env_equals_gymnasiums_sync_vector_env() -> None:
    """CoopImpedance-v1's native vector env against Gymnasium's own SyncVectorEnv of the same envs (the
    reference of the NEXT_STEP autoreset): the same observations, rewards, flags and vector infos through
    terminations and autoresets."""
    kwargs = {"limits": {"max_position_error": 0.009}}
    ours = gym.make_vec("CoopImpedance-v1", num_envs=2, **kwargs)
    theirs = gym.make_vec("CoopImpedance-v1", num_envs=2, vectorization_mode="sync", **kwargs)
    (o1, i1), (o2, i2) = ours.reset(seed=95030), theirs.reset(seed=95030)
    assert o1.tobytes() == o2.tobytes()
    _assert_same_vector_info(i1, i2)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(200):
        actions = rng.uniform(-0.05, 0.05, ours.action_space.shape).astype(np.float32)
        (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) = ours.step(actions), theirs.step(actions)
        assert o1.tobytes() == o2.tobytes() and r1.tobytes() == r2.tobytes()
        assert np.array_equal(te1, te2) and np.array_equal(tr1, tr2)
        _assert_same_vector_info(i1, i2)
        ends += int(te1.sum())
    assert ends >= 4
    options = {"reset_mask": np.array([False, True])}  # one env reset, with a seed list
    (o1, i1), (o2, i2) = ours.reset(seed=[1, 2], options=dict(options)), theirs.reset(seed=[1, 2], options=options)
    assert o1.tobytes() == o2.tobytes()
    _assert_same_vector_info(i1, i2)


def _vector_and_singles(configs: list[Any], fast: list[bool]) -> tuple[CoopResidualVectorEnv, list[Any]]:
    make = [lambda c=c, f=f: CoopImpedanceResidualEnv(c, fast=f, rest_reset=False)  # (v0 reset: cheaper)
            for c, f in zip(configs, fast, strict=True)]
    return CoopResidualVectorEnv([m() for m in make]), [m() for m in make]


def _assert_same_info(vinfo: dict[str, Any], info: dict[str, Any], i: int) -> None:
    for key, value in info.items():
        assert vinfo[f"_{key}"][i], key
        if isinstance(value, dict):
            _assert_same_info(vinfo[key], value, i)
        elif isinstance(value, float | int | np.ndarray):
            assert np.array_equal(vinfo[key][i], value), key
        else:
            assert vinfo[key][i] == value, key


def test_vector_env_equals_single_envs_bit_for_bit() -> None:
    """Three envs (randomized plants; two terminating early, one of them on the reference path: its own
    decisions, the others in one compiled call) against three single envs seeded seed + i, stepped
    with the same actions through terminations, a truncation and NEXT_STEP autoresets: the same
    observations, rewards, flags and info terms, bit for bit."""
    reference = dataclasses.replace(EARLY, reward_baseline="none")  # no twin: the reference path's is slow
    venv, singles = _vector_and_singles([SHORT, EARLY, reference], [True, True, False])
    rng = np.random.default_rng(95000)
    obs, vinfo = venv.reset(seed=95010)
    for i, env in enumerate(singles):
        o, info = env.reset(seed=95010 + i)
        assert obs[i].tobytes() == o.tobytes()
        _assert_same_info(vinfo, info, i)
    done = [False] * 3
    ends = np.zeros(3, dtype=int)
    reasons = set()
    for _ in range(18):
        actions = rng.uniform(-0.5, 0.5, venv.action_space.shape).astype(np.float32)
        obs, rewards, terminated, truncated, vinfo = venv.step(actions)
        for i, env in enumerate(singles):
            if done[i]:  # NEXT_STEP: the reset, reward 0, neither flag
                o, info = env.reset()
                r, term, trunc = 0.0, False, False
            else:
                o, r, term, trunc, info = env.step(actions[i])
            assert obs[i].tobytes() == o.tobytes()
            assert (rewards[i], terminated[i], truncated[i]) == (r, term, trunc)
            _assert_same_info(vinfo, info, i)
            done[i] = term or trunc
            reasons.add(info["termination_reason"])
            ends[i] += done[i]
    assert {"time_limit", "position_error"} <= reasons
    assert ends[0] >= 1 and min(ends[1:]) >= 2  # a truncation of the 15-decision episode, terminations of the others


def test_sb3_adapter_equals_dummy_vec_env() -> None:
    """SB3VecEnv (same-step reset, terminal observation in the info) gives what DummyVecEnv of the same
    single envs gives: observations, float32 rewards, dones, terminal observations and TimeLimit.truncated."""
    configs = [EARLY, SHORT]
    ours = SB3VecEnv(CoopResidualVectorEnv([CoopImpedanceResidualEnv(c) for c in configs]))
    theirs = DummyVecEnv([lambda c=c: CoopImpedanceResidualEnv(c) for c in configs])
    ours.seed(95020)
    theirs.seed(95020)
    assert ours.reset().tobytes() == theirs.reset().tobytes()
    rng = np.random.default_rng(1)
    dones = 0
    for _ in range(12):
        actions = rng.uniform(-0.5, 0.5, (2, *ours.action_space.shape)).astype(np.float32)
        ours.step_async(actions)
        theirs.step_async(actions)
        (o1, r1, d1, i1), (o2, r2, d2, i2) = ours.step_wait(), theirs.step_wait()
        assert o1.tobytes() == o2.tobytes() and r1.tobytes() == r2.tobytes() and np.array_equal(d1, d2)
        for a, b in zip(i1, i2, strict=True):
            assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
            assert ("terminal_observation" in a) == ("terminal_observation" in b)
            if "terminal_observation" in a:
                assert a["terminal_observation"].tobytes() == b["terminal_observation"].tobytes()
            assert a["reward_terms"] == b["reward_terms"]
        dones += int(d1.sum())
    assert dones >= 2
    assert ours.get_attr("steps_per_decision") == [100, 100]
    ours.set_attr("record", True, indices=[1])
    assert ours.get_attr("record") == [False, True]
    ours.close()
    theirs.close()


def test_training_on_the_native_vector_env_equals_dummy_vec_env(tmp_path: Path) -> None:
    """A tiny PPO run with ``vec_env: native`` trains the same policy, parameter for parameter, as the same
    run on a DummyVecEnv of single envs (the same observations and rewards reach the learner)."""
    from stable_baselines3 import PPO

    cfg = TrainConfig(name="native", algorithm="PPO", env=SHORT, total_timesteps=64, n_envs=2, vec_env="native",
                      n_steps=32, batch_size=32, n_epochs=1, net_arch=(16,), checkpoint_every=64, progress_bar=False)
    params = []
    for vec_env in ("native", "dummy"):
        out = tmp_path / vec_env
        train(dataclasses.replace(cfg, vec_env=vec_env), out)
        assert json.loads((out / "run.json").read_text())["gradient_steps"] > 0  # the policy was updated
        params.append(PPO.load(out / "model.zip", device="cpu").policy.state_dict())
    assert params[0].keys() == params[1].keys()
    for key, value in params[0].items():
        assert torch_equal(value, params[1][key]), key


def test_native_training_env_with_the_lagrangian_constraint_steps_each_env_itself() -> None:
    """With ``constraint`` the workers are LagrangianReward-wrapped: ``vec_env: native`` then steps each
    through its wrapper (not batched), and the multiplier reaches every worker through ``env_method``."""
    from coop_envs.agents.constrained import ConstraintConfig
    from coop_envs.agents.train import make_vec_env

    cfg = TrainConfig(name="lagrange", algorithm="PPO", env=EARLY, n_envs=2, vec_env="native",
                      constraint=ConstraintConfig())
    env = make_vec_env(cfg)
    assert type(env.venv) is CoopVectorEnv
    env.env_method("set_multiplier", 2.5)
    assert env.get_attr("multiplier") == [2.5, 2.5]
    env.reset()
    env.step_async(np.zeros((2, *env.action_space.shape), np.float32))
    infos = env.step_wait()[3]
    assert all("constraint" in info["reward_terms"] and "cost_terms" in info for info in infos)
    env.close()
