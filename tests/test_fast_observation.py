"""The residual learner's compiled observation (fast=True, coop_envs.agents.obs_kernel) against the NumPy
reference (fast=False): observations, rewards and flags bit-identical over whole episodes; the shared
primitives against NumPy and Pinocchio."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from coop_envs.agents.mismatch import MismatchConfig, PlantMismatch
from coop_envs.agents.obs_kernel import ObservationKernel
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv
from numpy.typing import NDArray

from coop_envs.geometry import internal_wrench, orientation_error, quat_to_matrix, rotvec_to_matrix
from coop_envs.task import SensorNoise

Same = Callable[..., None]  # the assert_same_steps fixture (tests/conftest.py)

# White noise and a fixed and a per-episode random bias on the F/T sensors.
NOISE = SensorNoise(force_std=0.1, torque_std=0.005, force_bias=(0.05, -0.05, 0.05),
                    torque_bias=(0.002, 0.002, -0.002), random_bias_std=0.02)
NOISY = MismatchConfig(name="noisy", plant=PlantMismatch(sensor_noise=NOISE))


def _episodes(fast: bool, amplitude: float, seed: int, episodes: int = 2,
              **kwargs: Any) -> tuple[list[tuple[Any, ...]], list[NDArray[np.float64]]]:
    """reset(seed), then ``episodes`` whole episodes (to termination or truncation) of uniform random
    actions in [-amplitude, amplitude] (0: the zero action): every step's (obs, reward, terminated,
    truncated, info), the resets' first in their episode, and after each the observation's float64 state
    (the error integrals, then the history window), which the float32 observation may round away."""
    env = CoopImpedanceResidualEnv(fast=fast, **kwargs)
    rng = np.random.default_rng(seed)
    out: list[tuple[Any, ...]] = []
    states: list[NDArray[np.float64]] = []
    for episode in range(episodes):
        obs, info = env.reset(seed=seed) if episode == 0 else env.reset()
        out.append((obs, 0.0, False, False, {"plant": info["plant"]}))
        states.append(np.concatenate([env._observation.integral, env._observation.history.ravel()]))
        while True:
            a = (amplitude * rng.uniform(-1.0, 1.0, env.action_space.shape)).astype(np.float32)
            res = env.step(a)
            out.append(res)
            states.append(np.concatenate([env._observation.integral, env._observation.history.ravel()]))
            if res[2] or res[3]:
                break
    env.close()
    return out, states


def _check(assert_same_steps: Same, amplitude: float, seed: int, episodes: int = 2, **kwargs: Any) -> None:
    """Both paths' episodes are the same bit for bit (assert_same_steps, and the float64 state) and at
    least one decision long."""
    fast, fast_states = _episodes(True, amplitude, seed, episodes, **kwargs)
    ref, ref_states = _episodes(False, amplitude, seed, episodes, **kwargs)
    assert len(fast) > episodes
    assert_same_steps(fast, ref)
    assert all(np.array_equal(a, b) for a, b in zip(fast_states, ref_states, strict=True))


@pytest.mark.parametrize("residual", ["setpoint", "joint_torque"])
def test_zero_and_random_actions_with_sensor_noise(residual: str, assert_same_steps: Same) -> None:
    """Both residual kinds, F/T noise and bias on: three whole episodes of zero actions (one at least to
    the time limit), then random actions; observations, rewards (counterfactual) and flags bit-identical."""
    kw = {"config": {"residual": residual}, "mismatch": NOISY}
    zero, _ = _episodes(True, 0.0, 5, 3, **kw)
    assert any(r[3] for r in zero)  # truncated: an episode ran to its time limit
    _check(assert_same_steps, 0.0, 5, 3, **kw)
    _check(assert_same_steps, 0.4, 5, **kw)


@pytest.mark.parametrize(("history", "features"), [(0, False), (0, True), (3, False), (8, True)])
def test_history_and_features_on_and_off(history: int, features: bool, assert_same_steps: Same) -> None:
    """Every observation layout (identification window and features on/off), set-point actions, noisy sensors."""
    _check(assert_same_steps, 0.3, 5, config={"history": history, "features": features}, mismatch=NOISY)


@pytest.mark.parametrize("mismatch", ["sensor_delay", "randomized", "randomized_heldout", "grasp_offset"])
def test_mismatches_with_delay_and_randomized_plants(mismatch: str, assert_same_steps: Same) -> None:
    """A sensor delay, the randomized training and held-out plants (redrawn every episode, delay included)
    and an offset grasp: joint-torque residuals, three episodes, bit-identical."""
    _check(assert_same_steps, 0.3, 7, 3, config={"residual": "joint_torque"}, mismatch=mismatch)


def test_motion_capture_noise_on_the_python_decision_loop(assert_same_steps: Same) -> None:
    """Motion-capture noise (the decision falls back to the Python loop of inner steps, the observation
    stays compiled): set-point actions, bit-identical."""
    noise = SensorNoise(force_std=0.05, torque_std=0.002, mocap_position_std=1e-4, mocap_rotation_std=1e-3)
    mocap = MismatchConfig(name="mocap", plant=PlantMismatch(sensor_noise=noise))
    env = CoopImpedanceResidualEnv(mismatch=mocap)
    assert env._loop is not None and not env._loop.available(env.inner)
    _check(assert_same_steps, 0.3, 8, mismatch=mocap)


def test_panda_arms(assert_same_steps: Same) -> None:
    """Two 7-joint Pandas (arm_model='panda'): set-point actions with noisy sensors, bit-identical."""
    _check(assert_same_steps, 0.3, 9, config={"arm_model": "panda"}, mismatch=NOISY)


@pytest.mark.parametrize("arm_model", ["philips", "panda"])
def test_shared_primitives_match_numpy_and_pinocchio(arm_model: str) -> None:
    """The primitives both paths call: the rotation error and measured internal wrench equal the NumPy
    geometry (quaternion renormalised) and g(q) Pinocchio's computeGeneralizedGravity, to 1e-12."""
    env = CoopImpedanceResidualEnv(config={"arm_model": arm_model})
    kernel: ObservationKernel = env._observation.kernel
    rng = np.random.default_rng(12)
    for _ in range(20):
        quat = rng.normal(size=4)
        quat *= (1.0 + 1e-3 * rng.normal()) / np.linalg.norm(quat)  # not exactly unit, as measured
        wrench = rng.normal(size=6 * env.n_arms)
        r_c = rotvec_to_matrix(0.3 * rng.normal(size=3))
        rot_err, h_int = kernel.object_terms(quat, wrench, r_c.ravel())
        r_o = quat_to_matrix(quat / np.linalg.norm(quat))
        np.testing.assert_allclose(rot_err, orientation_error(r_o, r_c), rtol=0, atol=1e-12)
        np.testing.assert_allclose(h_int, internal_wrench(wrench, env._grasp_o @ r_o.T), rtol=0, atol=1e-12)
        q = rng.uniform(-1.5, 1.5, env.n_arms * env.nj)
        pin_g = np.concatenate([arm.gravity(qi) for arm, qi in zip(env._model_arms, q.reshape(env.n_arms, -1),
                                                                    strict=True)])
        np.testing.assert_allclose(kernel.gravity(q), pin_g, rtol=0, atol=1e-12)
    env.close()


@pytest.mark.parametrize("channels", [("pose", "internal", "gains", "friction"), ("wall",), ("internal",)])
def test_compiled_setpoint_decoding_equals_the_numpy_reference(channels: tuple[str, ...]) -> None:
    """decode_setpoint_into writes exactly decode_setpoint's modulation (dead band, gating on and off, every group)."""
    cfg = {"setpoint_channels": list(channels), "setpoint": {"deadband": 0.1}}
    fast, ref = (CoopImpedanceResidualEnv(fast=f, config=cfg, mismatch="randomized") for f in (True, False))
    rng = np.random.default_rng(11)
    fast.reset(seed=4)
    for k in range(40):
        a = rng.uniform(-1.0, 1.0, fast.action_space.shape)
        a[rng.random(a.shape) < 0.2] = 0.05  # inside the dead band
        fast._residual[:] = a
        fast._contact = bool(k % 2)  # gating on and off
        fast._apply_setpoint()
        ref._inner_obs, ref._contact = fast._inner_obs, fast._contact
        expected = np.concatenate(ref.decode_setpoint(a))
        assert np.array_equal(fast._policy.controller.modulation, expected)
        fast.step(rng.uniform(-0.2, 0.2, fast.action_space.shape).astype(np.float32))  # a new state


def test_squared_reward_counterfactual_matches_reference(assert_same_steps: Same) -> None:
    """The squared tracking reward (RewardWeights.squared) with the counterfactual baseline: bit-identical paths."""
    cfg = {"reward": {"internal_wrench": 3.0, "pose": 100.0, "effort": 1.0, "squared": True},
           "reward_floor": [0.001, 0.01, 0.001], "setpoint_channels": ["wall"]}
    _check(assert_same_steps, 0.3, 6, config=cfg, mismatch=NOISY)
