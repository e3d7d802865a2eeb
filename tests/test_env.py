"""Tests of the Gymnasium environment CoopImpedance-v1: API conformance, determinism, bad input,
divergence handling and headless rendering."""

from __future__ import annotations

import dataclasses
import itertools
import os
import subprocess
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from coop_envs.env import CoopImpedanceEnv
from coop_envs.errors import ConfigError, UnknownNameError
from coop_envs.scenarios import load_scenario

SAMPLE_SCENARIOS = ("wall_all_loops", "free_motion_internal", "compression_2n")
REGISTERED = sorted(k for k, spec in gym.registry.items() if str(spec.entry_point).startswith("coop_envs"))
# Termination limits out of reach: the rollout runs until the scenario's end (or a divergence).
NO_LIMITS = {
    "max_internal_force": 1e9,
    "max_internal_moment": 1e9,
    "max_position_error": 1e9,
    "max_rotation_error": 1e9,
}
N_ACTIONS = 12


@pytest.fixture
def env() -> Iterator[CoopImpedanceEnv]:
    """The default environment, reset with seed 0."""
    e = gym.make("CoopImpedance-v1").unwrapped
    e.reset(seed=0)
    yield e
    e.close()


def _state(e: CoopImpedanceEnv) -> tuple[np.ndarray, np.ndarray, float]:
    """Copies of the simulation state: qpos, qvel, time."""
    d = e.physics.data
    return d.qpos.copy(), d.qvel.copy(), float(d.time)


def _rollout(e: gym.Env, seed: int, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Observations (reset's first) and rewards of a rollout with the given actions."""
    obs, _ = e.reset(seed=seed)
    observations, rewards = [obs], []
    for a in actions:
        obs, reward, terminated, truncated, _ = e.step(a)
        observations.append(obs)
        rewards.append(reward)
        assert not (terminated or truncated)
    return np.array(observations), np.array(rewards)


def _warning_counts(e: CoopImpedanceEnv) -> list[int]:
    """MuJoCo's warning counters of the env's physics."""
    return [int(w.number) for w in e.physics.data.warning]


def _random_actions(seed: int, n: int, scale: float = 0.05) -> np.ndarray:
    """n seeded pseudorandom normalised actions."""
    return (scale * np.random.default_rng(seed).standard_normal((n, N_ACTIONS))).astype(np.float32)


# --- API conformance -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("env_id", "scenario"), [("CoopImpedance-v1", s) for s in SAMPLE_SCENARIOS] + [(r, None) for r in REGISTERED]
)
def test_gymnasium_and_sb3_check_env(env_id: str, scenario: str | None) -> None:
    """Gymnasium's and SB3's env checkers pass with every warning turned into an error."""
    kwargs = {} if scenario is None else {"scenario": scenario}
    e = gym.make(env_id, **kwargs).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # Rendering needs an OpenGL backend: checked headless in a subprocess (test_render_rgb_array).
        gym_check_env(e, skip_render_check=True)
        sb3_check_env(e, warn=True)
    e.close()


def test_make_with_module_prefix_in_fresh_process() -> None:
    """gym.make("coop_envs:CoopImpedance-v1") works without importing coop_envs first."""
    code = (
        "import sys, gymnasium as gym\n"
        "assert 'coop_envs' not in sys.modules\n"
        "env = gym.make('coop_envs:CoopImpedance-v1')\n"
        "obs, _ = env.reset(seed=0)\n"
        "obs, *_ = env.step(env.action_space.sample())\n"
        "print(obs.shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    size = gym.make("CoopImpedance-v1").observation_space.shape[0]
    assert out.stdout.strip() == f"({size},)"


def test_seeded_rollouts_are_bit_identical() -> None:
    """Two rollouts with the same seed and actions give bit-identical observations and rewards."""
    e = gym.make("CoopImpedance-v1")
    actions = _random_actions(3, 50)
    obs_a, rew_a = _rollout(e, 7, actions)
    obs_b, rew_b = _rollout(e, 7, actions)
    assert np.array_equal(obs_a, obs_b)
    assert np.array_equal(rew_a, rew_b)


def test_configured_randomness_follows_the_seed() -> None:
    """With sensor noise and a random initial offset, equal seeds agree and different seeds differ."""
    base = load_scenario("free_motion_internal")
    scenario = dataclasses.replace(
        base, initial_offset=dataclasses.replace(base.initial_offset, random_position_std=0.002)
    )
    e = CoopImpedanceEnv(scenario=scenario, sensor_noise={"force_std": 0.05})
    actions = _random_actions(4, 20)
    obs_a, rew_a = _rollout(e, 1, actions)
    obs_b, rew_b = _rollout(e, 1, actions)
    obs_c, _ = _rollout(e, 2, actions)
    assert np.array_equal(obs_a, obs_b) and np.array_equal(rew_a, rew_b)
    lay = e.obs_layout
    offset_a = lay.get(obs_a[0], "object_pos") - np.array(base.initial_pose.position)
    offset_c = lay.get(obs_c[0], "object_pos") - np.array(base.initial_pose.position)
    assert np.abs(offset_a - offset_c).max() > 1e-4  # the random initial offset
    assert np.abs(lay.get(obs_a, "wrench") - lay.get(obs_c, "wrench")).min() > 0.0  # fresh noise everywhere


def test_reward_equals_sum_of_terms(env: CoopImpedanceEnv) -> None:
    """The reward is exactly the sum of info["reward_terms"], whose terms are named and non-positive."""
    for a in _random_actions(5, 30):
        _, reward, _, _, info = env.step(a)
        terms = info["reward_terms"]
        assert set(terms) >= {"internal_wrench", "contact_force", "pose", "effort"}
        assert reward == sum(terms.values())
        assert all(v <= 0.0 for v in terms.values())


@pytest.mark.parametrize("fast", [True, False])
def test_squared_reward_terms_are_the_squares_of_the_linear_errors(fast: bool) -> None:
    """RewardWeights.squared: each tracking term is -w e^2 for the linear terms' e; the effort term is unchanged."""
    w = {"internal_wrench": 3.0, "contact_force": 2.0, "pose": 100.0, "effort": 0.5}
    lin, sq = (CoopImpedanceEnv(fast=fast, reward_weights={**w, "squared": s}) for s in (False, True))
    lin.reset(seed=2)
    sq.reset(seed=2)
    for a in _random_actions(7, 30):
        t_lin, t_sq = lin.step(a)[4]["reward_terms"], sq.step(a)[4]["reward_terms"]
        for name in ("internal_wrench", "contact_force", "pose"):
            assert t_sq[name] == pytest.approx(-w[name] * (t_lin[name] / w[name]) ** 2, rel=1e-12, abs=1e-300)
        assert t_sq["effort"] == t_lin["effort"]
    assert any(t_lin[name] < 0.0 for name in ("internal_wrench", "contact_force", "pose"))


def test_obs_layout_tiles_the_observation(env: CoopImpedanceEnv) -> None:
    """The layout's slices cover the observation exactly, in order, and read the right quantities."""
    obs, *_ = env.step(np.zeros(N_ACTIONS, np.float32))
    lay = env.obs_layout
    slices = sorted(lay.slices.values(), key=lambda s: s.start)
    assert slices[0].start == 0
    assert all(a.stop == b.start and a.stop > a.start for a, b in itertools.pairwise(slices))
    assert slices[-1].stop == lay.size == obs.size == env.observation_space.shape[0]
    ph = env.physics
    assert np.array_equal(lay.get(obs, "q"), ph.arm_q().ravel().astype(np.float32))
    assert np.array_equal(lay.get(obs, "object_pos"), ph.object_position().astype(np.float32))
    assert lay.get(obs, "time")[0] == np.float32(ph.time)


# --- bad input -----------------------------------------------------------------------------------
def _assert_untouched_and_working(e: CoopImpedanceEnv, before: tuple[np.ndarray, np.ndarray, float]) -> None:
    """The state equals ``before`` and a valid step from it matches a clean env's step bit for bit."""
    after = _state(e)
    assert np.array_equal(after[0], before[0]) and np.array_equal(after[1], before[1]) and after[2] == before[2]
    clean = gym.make("CoopImpedance-v1").unwrapped
    clean.reset(seed=0)
    a = _random_actions(6, 1)[0]
    assert np.array_equal(e.step(a)[0], clean.step(a)[0])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_action_rejected(env: CoopImpedanceEnv, bad: float) -> None:
    """A NaN/inf action raises ValueError naming the entries and leaves the state unchanged."""
    before = _state(env)
    action = np.zeros(N_ACTIONS, np.float32)
    action[[3, 7]] = bad
    with pytest.raises(ValueError, match=r"entries \[3, 7\]"):
        env.step(action)
    _assert_untouched_and_working(env, before)


@pytest.mark.parametrize(
    ("action", "given"),
    [(np.zeros(11), r"\(11,\)"), (np.zeros((2, 6)), r"\(2, 6\)"), (None, r"object \(NoneType\)"), ("abc", "str")],
)
def test_malformed_action_rejected(env: CoopImpedanceEnv, action: Any, given: str) -> None:
    """A wrong shape or non-numeric action raises ValueError with the expected and the given shape/type."""
    before = _state(env)
    with pytest.raises(ValueError, match=rf"expected .*\(12,\).*got .*{given}"):
        env.step(action)
    _assert_untouched_and_working(env, before)


def test_out_of_range_action_is_clipped(env: CoopImpedanceEnv) -> None:
    """Entries outside [-1, 1] are clipped, counted in info, and act exactly like the clipped action."""
    action = _random_actions(8, 1)[0]
    action[[0, 6]] = (3.0, -7.5)
    clean = gym.make("CoopImpedance-v1").unwrapped
    clean.reset(seed=0)
    obs, reward, *_, info = env.step(action)
    obs_c, reward_c, *_, info_c = clean.step(np.clip(action, -1.0, 1.0))
    assert info["action_clipped"] == 2 and info_c["action_clipped"] == 0
    assert np.array_equal(obs, obs_c) and reward == reward_c
    np.testing.assert_array_equal(info["torque"][[0, 6]], [40.0, -40.0])  # joint 1 of each arm: its limit


def test_step_before_reset_raises() -> None:
    """step() before reset() raises Gymnasium's ResetNeeded; after reset it works."""
    e = CoopImpedanceEnv()
    with pytest.raises(ResetNeeded):
        e.step(np.zeros(N_ACTIONS, np.float32))
    e.reset(seed=0)
    e.step(np.zeros(N_ACTIONS, np.float32))


def test_unknown_scenario_lists_valid_names(env: CoopImpedanceEnv) -> None:
    """An unknown scenario, in the constructor or in reset(options), is an error listing the valid names."""
    with pytest.raises(UnknownNameError, match=r"'nope'.*free_motion_internal.*wall_all_loops"):
        gym.make("CoopImpedance-v1", scenario="nope")
    before = _state(env)
    with pytest.raises(UnknownNameError, match=r"'nope'.*free_motion_internal.*wall_all_loops"):
        env.reset(options={"scenario": "nope"})
    assert env.scenario.name == "wall_all_loops"
    _assert_untouched_and_working(env, before)


def test_scenario_yaml_with_unknown_key(tmp_path: Path) -> None:
    """A scenario YAML with an unknown key is rejected naming the key and the file."""
    path = tmp_path / "custom.yaml"
    path.write_text("name: custom\ndescription: test\nduration: 1.0\ncontroller: motion_only\ncolour: red\n")
    with pytest.raises(ConfigError, match=rf"{path}.*unknown key 'colour'"):
        CoopImpedanceEnv(scenario=path)
    path.write_text("name: custom\ndescription: test\nduration: 1.0\ncontroller: motion_only\n")
    e = CoopImpedanceEnv(scenario=path)  # the same file without the key loads and runs
    e.reset(seed=0)
    e.step(np.zeros(N_ACTIONS, np.float32))


def test_reward_weights_with_unknown_key() -> None:
    """A reward_weights mapping with an unknown key is rejected naming the key."""
    with pytest.raises(ConfigError, match="unknown key 'bogus'"):
        CoopImpedanceEnv(reward_weights={"pose": 1.0, "bogus": 2.0})
    e = CoopImpedanceEnv(reward_weights={"pose": 2.0})
    e.reset(seed=0)
    assert e.step(np.zeros(N_ACTIONS, np.float32))[4]["reward_terms"]["pose"] <= 0.0


def test_reset_switches_scenario() -> None:
    """reset(options={"scenario": ...}) switches the references and the episode length."""
    env = CoopImpedanceEnv(limits=NO_LIMITS)
    actions = np.zeros((300, N_ACTIONS), np.float32)
    obs_default, _ = _rollout(env, 0, actions)
    env.reset(options={"scenario": "free_motion_internal"})
    assert env.scenario.name == "free_motion_internal"
    obs_switched, _ = _rollout(env, 0, actions)
    obs_fresh, _ = _rollout(CoopImpedanceEnv(scenario="free_motion_internal", limits=NO_LIMITS), 0, actions)
    assert np.array_equal(obs_switched, obs_fresh)
    ref_x = env.obs_layout.get(obs_switched[-1], "ref_pos")[0]
    assert ref_x > env.obs_layout.get(obs_default[-1], "ref_pos")[0] + 1e-3  # moves up in x; the wall one does not

    short = dataclasses.replace(load_scenario("free_motion_internal"), duration=0.02)
    env.reset(options={"scenario": short})
    truncations = [env.step(actions[0])[3] for _ in range(20)]
    assert truncations == [False] * 19 + [True]


# --- divergence ----------------------------------------------------------------------------------
def test_random_torques_raise_no_mujoco_warning(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """1 s under seeded random torques: no MuJoCo warning, or a clean termination flagged diverged."""
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT to the working directory on warnings
    e = CoopImpedanceEnv(limits=NO_LIMITS)
    e.reset(seed=0)
    for a in _random_actions(9, 1000):
        obs, _, terminated, truncated, info = e.step(a)
        assert np.isfinite(obs).all()
        if terminated:
            assert info["diverged"]
            break
        assert _warning_counts(e) == [0] * len(_warning_counts(e)) and not info["diverged"]
        assert not truncated


def _assert_clean_divergence(e: CoopImpedanceEnv, action: np.ndarray, max_steps: int) -> None:
    """Step until the physics diverges: flagged, terminated, finite obs, state kept (not MuJoCo's reset)."""
    for _ in range(max_steps):
        before = _state(e)
        obs, _, terminated, _, info = e.step(action)
        if info["diverged"]:
            break
    assert info["diverged"] and terminated
    assert np.isfinite(obs).all()
    after = _state(e)
    assert np.array_equal(after[0], before[0]) and after[2] == before[2]  # rolled back to before the step
    assert not np.allclose(after[0], e.physics.model.qpos0)  # not MuJoCo's automatic reset
    with pytest.raises(ResetNeeded):
        e.step(action)
    e.reset(seed=0)  # and the env recovers
    assert not e.step(np.zeros(N_ACTIONS, np.float32))[4]["diverged"]


def test_divergence_from_injected_velocity(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """A huge joint velocity written into MuJoCo's data is detected as a divergence."""
    monkeypatch.chdir(tmp_path)
    e = CoopImpedanceEnv()
    e.reset(seed=0)
    e.physics.data.qvel[:] = 1e11
    _assert_clean_divergence(e, np.zeros(N_ACTIONS, np.float32), 1)


def test_divergence_from_huge_torques(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Torque limits of 1e9 N m at full action make the physics diverge, cleanly."""
    monkeypatch.chdir(tmp_path)
    e = CoopImpedanceEnv(scene_overrides={"arm": {"torque_limit": [1e9] * 6}}, limits=NO_LIMITS)
    e.reset(seed=0)
    _assert_clean_divergence(e, np.ones(N_ACTIONS, np.float32), 100)


# --- rendering -----------------------------------------------------------------------------------
def test_render_rgb_array_headless() -> None:
    """rgb_array rendering with MUJOCO_GL=osmesa gives a non-constant (480, 640, 3) uint8 image."""
    code = (
        "import gymnasium as gym, numpy as np, coop_envs\n"
        "env = gym.make('CoopImpedance-v1', render_mode='rgb_array')\n"
        "env.reset(seed=0)\n"
        "img = env.render()\n"
        "print(img.shape, img.dtype, int(img.min()), int(img.max()), len(np.unique(img.reshape(-1, 3), axis=0)))\n"
        "env.close()\n"
    )
    envvars = {**os.environ, "MUJOCO_GL": "osmesa"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120, env=envvars
    )
    shape, dtype, lo, hi, colours = out.stdout.strip().rsplit(" ", 4)
    assert (shape, dtype) == ("(480, 640, 3)", "uint8")
    assert int(hi) - int(lo) > 100 and int(colours) > 100
