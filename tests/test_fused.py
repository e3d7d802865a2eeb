"""The fused per-decision loop (one compiled call: env core, mj_step, controller) against the Python loops."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from coop_envs.agents.mismatch import list_mismatches
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv
from coop_envs.baselines.cascade import CascadePolicy
from coop_envs.baselines.config import load_controller_config
from coop_envs.baselines.evaluate import rollout

from coop_envs.env import CoopImpedanceEnv
from coop_envs.mjcall import mj_step_address
from coop_envs.scenarios import load_scenario

Same = Callable[..., None]  # the assert_same_steps fixture (tests/conftest.py)


def _decisions(fast: bool, n: int, seed: int, amplitude: float, **kwargs: Any) -> list[tuple[Any, ...]]:
    """reset(seed) + up to n decisions of random residuals (amplitude 0: zero residual); then a second episode."""
    env = CoopImpedanceResidualEnv(fast=fast, **kwargs)
    rng = np.random.default_rng(seed)
    out: list[tuple[Any, ...]] = []
    for episode in range(2):
        obs, info = env.reset(seed=seed + episode) if episode == 0 else env.reset()
        out.append((obs, 0.0, False, False, {"plant": info["plant"]}))
        for _ in range(n):
            a = (amplitude * rng.uniform(-1.0, 1.0, env.action_space.shape)).astype(np.float32)
            res = env.step(a)
            out.append(res)
            if res[2] or res[3]:
                break
    env.close()
    return out


def test_mj_step_is_callable_from_compiled_code() -> None:
    """The mujoco package's own shared library is found and matches the bindings' version."""
    assert mj_step_address() is not None


@pytest.mark.parametrize("mismatch", sorted(list_mismatches()))
def test_residual_decisions_match_python_loop_every_mismatch(mismatch: str, assert_same_steps: Same) -> None:
    """Every mismatch (randomized: plants redrawn per episode), random joint-torque residuals: bit-identical."""
    assert_same_steps(_decisions(True, 6, 11, 0.5, mismatch=mismatch), _decisions(False, 6, 11, 0.5, mismatch=mismatch))


def test_residual_ee_wrench_and_zero_residual_match(assert_same_steps: Same) -> None:
    """The EE-wrench residual (J^T w with the controller's Jacobians) and a zero residual, noisy sensors."""
    cfg = {"residual": "ee_wrench"}
    kw = {"config": cfg, "mismatch": "sensor_noise_bias"}
    assert_same_steps(_decisions(True, 6, 5, 1.0, **kw), _decisions(False, 6, 5, 1.0, **kw))
    kw = {"mismatch": "randomized"}
    assert_same_steps(_decisions(True, 6, 5, 0.0, **kw), _decisions(False, 6, 5, 0.0, **kw))


@pytest.mark.parametrize(("base", "mismatch"), [
    ("cascade_pi_fid", "joint_friction"), ("cascade_pi_fid", "randomized_heldout"),
    ("cascade_pi_mfid", "heavy_links"), ("cascade_pi_mfid", "randomized_heldout"),
])
def test_friction_identification_and_channel_match(base: str, mismatch: str, assert_same_steps: Same) -> None:
    """cascade_pi_fid / cascade_pi_mfid (identification + friction and link-mass compensation inside
    the kernel) under random set-point residuals on the wall and friction channels, two episodes: bit-identical."""
    kw = {"config": {"base": base, "setpoint_channels": ["wall", "friction"]}, "mismatch": mismatch}
    assert_same_steps(_decisions(True, 40, 3, 0.5, **kw), _decisions(False, 40, 3, 0.5, **kw))


def test_recorded_decisions_match(assert_same_steps: Same) -> None:
    """record=True (the agents' evaluation): the per-step traces of the compiled decision equal the Python loop's."""
    kw = {"mismatch": "heavy_object", "record": True}
    assert_same_steps(_decisions(True, 4, 8, 0.5, **kw), _decisions(False, 4, 8, 0.5, **kw))


def test_from_scratch_learner_matches(assert_same_steps: Same) -> None:
    """base='none' (no cascade): the learner's action is the whole torque; large actions diverge or terminate."""
    cfg = {"base": "none", "residual": "joint_torque"}
    assert_same_steps(_decisions(True, 8, 2, 1.0, config=cfg), _decisions(False, 8, 2, 1.0, config=cfg))


def test_fused_ideal_rollout_matches_python_rollout() -> None:
    """baselines.evaluate.rollout of an ideal controller (the CLI's ideal_* rollouts) through the fused loop
    equals the Python loop on the reference env path: rewards bit-identical, every series to 1e-12."""
    from coop_envs.baselines.ideal import IdealImpedancePolicy, load_ideal_config

    runs = []
    short = dataclasses.replace(load_scenario("report_rotation_step"), duration=0.2)
    for fast in (True, False):
        env = CoopImpedanceEnv(scenario=short, fast=fast, arm_model="ideal", n_arms=3)
        runs.append(rollout(env, IdealImpedancePolicy(load_ideal_config("ideal_allocator"), 3), None))
        env.close()
    a, b = runs
    assert a.clipped == b.clipped and a.terminated == b.terminated and len(a.time) == 200
    for key, arr in a.arrays().items():
        np.testing.assert_allclose(arr, getattr(b, key), rtol=0, atol=1e-12, err_msg=key)
    np.testing.assert_array_equal(a.reward, b.reward)


@pytest.mark.parametrize("arm_model", ["philips", "panda"])
def test_fused_rollout_matches_python_rollout(arm_model: str) -> None:
    """The CLI's cascade rollout (baselines.evaluate.rollout) through the fused loop equals the Python loop
    on the reference env path, for the Philips pair and the 7-joint Panda pair (null-space posture PD)."""
    runs = []
    short = dataclasses.replace(load_scenario("wall_all_loops"), duration=0.4)
    for fast in (True, False):
        env = CoopImpedanceEnv(scenario=short, fast=fast, arm_model=arm_model,
                               sensor_noise={"force_std": 0.05, "torque_std": 0.005, "random_bias_std": 0.02})
        assert env.fast == fast
        policy = CascadePolicy(load_controller_config(env.scenario.controller).for_scene(env.scene), env.n_arms)
        runs.append(rollout(env, policy, 7))
        env.close()
    a, b = runs
    assert a.clipped == b.clipped and a.terminated == b.terminated
    for key, arr in a.arrays().items():
        assert arr.shape == getattr(b, key).shape, key
        np.testing.assert_allclose(arr, getattr(b, key), rtol=0, atol=1e-12, err_msg=key)
    np.testing.assert_array_equal(a.reward, b.reward)
    assert len(a.time) > 100
