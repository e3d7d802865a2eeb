"""The compiled env core (fast=True) against the reference Python path (fast=False), and its primitives."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from coop_envs import core
from coop_envs.env import CoopImpedanceEnv
from coop_envs.errors import InvalidActionError
from coop_envs.geometry import internal_wrench, orientation_error, rotvec_to_matrix
from coop_envs.scenarios import References, list_scenarios, load_scenario

Same = Callable[..., None]  # the assert_same_steps fixture (tests/conftest.py)

NOISE = {"force_std": 0.1, "torque_std": 0.01, "force_bias": (0.02, -0.01, 0.03), "torque_bias": (0.001, 0.0, -0.002),
         "random_bias_std": 0.05, "mocap_position_std": 1e-4, "mocap_rotation_std": 1e-3}


def _rollout(fast: bool, steps: int, amplitude: float, seed: int = 3, **kwargs: Any) -> list[tuple[Any, ...]]:
    """reset + ``steps`` steps of uniform random actions in [-1.2, 1.2] * amplitude (0: zero action)."""
    env = CoopImpedanceEnv(fast=fast, **kwargs)
    obs, info = env.reset(seed=seed)
    out: list[tuple[Any, ...]] = [(obs, 0.0, False, False, info)]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        a = (amplitude * rng.uniform(-1.2, 1.2, env.action_space.shape)).astype(np.float32)
        res = env.step(a)
        out.append(res)
        if res[2] or res[3]:
            break
    env.close()
    return out


@pytest.mark.parametrize("scenario", sorted(list_scenarios()))
def test_fast_matches_reference_every_scenario(scenario: str, assert_same_steps: Same) -> None:
    """Every scenario: zero action, then random actions with sensor noise on, bit-identical to fast=False."""
    assert_same_steps(_rollout(True, 40, 0.0, scenario=scenario), _rollout(False, 40, 0.0, scenario=scenario))
    kw = {"scenario": scenario, "sensor_noise": NOISE}
    assert_same_steps(_rollout(True, 40, 0.05, **kw), _rollout(False, 40, 0.05, **kw))


def test_one_call_step_matches_python_mj_step_path(monkeypatch: pytest.MonkeyPatch, assert_same_steps: Same) -> None:
    """env.step's one compiled call (pre-step, mj_step, post-step) equals its Python mj_step fallback bit for bit."""
    one_call = _rollout(True, 60, 0.3)
    monkeypatch.setattr("coop_envs.env.mj_step_address", lambda: None)  # as where libmujoco cannot be found
    assert_same_steps(one_call, _rollout(True, 60, 0.3))


@pytest.mark.parametrize("n_arms", [2, 3])
def test_fast_matches_reference_ideal_arms(n_arms: int, assert_same_steps: Same) -> None:
    """Ideal end-effectors (the allocator study's arms), 2 and 3 of them, with noise and all info fields."""
    kw = {"arm_model": "ideal", "n_arms": n_arms, "sensor_noise": NOISE, "all_internal_wrench_definitions": True}
    assert_same_steps(_rollout(True, 60, 0.3, **kw), _rollout(False, 60, 0.3, **kw))


def test_fast_matches_reference_hunt_crossley_wall_and_truncation(assert_same_steps: Same) -> None:
    """Hunt-Crossley wall, a 30 ms episode run to truncation: same flags at the same step on both paths."""
    short = dataclasses.replace(load_scenario("wall_all_loops"), duration=0.03)
    kw = {"scene_overrides": {"wall": {"model": "hunt_crossley"}}, "scenario": short}
    fast, ref = _rollout(True, 100, 0.01, **kw), _rollout(False, 100, 0.01, **kw)
    assert len(fast) == 31 and fast[-1][3] and not fast[-1][2]
    assert_same_steps(fast, ref)


@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
def test_divergence_restores_state_on_both_paths(assert_same_steps: Same) -> None:
    """A step made to diverge (huge velocity) is undone, reported and terminates identically on both paths."""
    results = []
    for fast in (True, False):
        env = CoopImpedanceEnv(fast=fast)
        env.reset(seed=0)
        env.step(np.zeros(12, np.float32))
        d = env.physics.data
        qpos = d.qpos.copy()
        d.qvel[0] = 1e300
        qvel = d.qvel.copy()
        t = d.time
        res = env.step(np.zeros(12, np.float32))
        assert res[2] and res[4]["diverged"]
        assert np.array_equal(d.qpos, qpos) and np.array_equal(d.qvel, qvel) and d.time == t
        results.append([(res[0], res[1], res[2], res[3], res[4])])
    assert_same_steps(results[0], results[1])


def test_invalid_actions_raise_the_same_errors_and_leave_the_state() -> None:
    """NaN and wrong-shape actions raise InvalidActionError with the reference's message; nothing moves."""
    messages = []
    for fast in (True, False):
        env = CoopImpedanceEnv(fast=fast)
        env.reset(seed=0)
        qpos = env.physics.data.qpos.copy()
        bad = np.zeros(12)
        bad[4] = np.nan
        row = []
        for action in (bad, np.zeros(5), "x"):
            with pytest.raises(InvalidActionError) as exc:
                env.step(action)
            row.append(str(exc.value))
        assert np.array_equal(env.physics.data.qpos, qpos)
        messages.append(row)
    assert messages[0] == messages[1]


def test_reference_table_equals_evaluate() -> None:
    """Each row of the cached reference table equals ScenarioReference.evaluate at MuJoCo's step times."""
    env = CoopImpedanceEnv(scenario="disturbance", fast=True)
    env.reset(seed=0)
    ref = env.reference
    table = ref.table(0.0, env.dt, 200)
    assert ref.table(0.0, env.dt, 200) is table  # cached
    refs = References.allocate(env.n_arms)
    t = 0.0
    for k in range(200):
        ref.evaluate(t, refs)
        flat = np.concatenate([refs.p, refs.R.ravel(), refs.v, refs.w, refs.a, refs.dw, refs.h_int, refs.f_contact,
                               refs.disturbance])
        assert np.array_equal(table[k, :-1], flat) and table[k, -1] == t
        t += env.dt
    assert np.any(table[:, -7:-1] != 0.0)  # the disturbance is in the table


def test_compiled_primitives_match_numpy_definitions() -> None:
    """Internal wrench (T3.43), orientation error (T3.13) and the sensor-to-world rotation vs numpy, 1e-12."""
    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 4):
        r = rng.normal(0.0, 0.1, (n, 3))
        h = rng.normal(0.0, 5.0, 6 * n)
        out = np.empty(6 * n)
        core.internal_wrench_into(h, r, np.full((6, 8), np.nan), out)  # stale scratch must not leak in
        np.testing.assert_allclose(out, internal_wrench(h, r), rtol=0, atol=1e-12)
    for _ in range(20):
        ra, rb = rotvec_to_matrix(rng.normal(0, 1, 3)), rotvec_to_matrix(rng.normal(0, 1, 3))
        expected = float(np.linalg.norm(orientation_error(ra, rb)))
        assert abs(core.orientation_error_norm(ra.ravel(), rb.ravel()) - expected) < 1e-12
    env = CoopImpedanceEnv()
    env.reset(seed=0)
    env.step(np.full(12, 0.1, np.float32))
    ph, d = env.physics, env.physics.data
    rot = d.site_xmat[ph.arm_sites].reshape(-1, 3, 3)
    sensed = d.sensordata[ph.ft_index].reshape(-1, 2, 3)
    expected = np.einsum("nij,nkj->nki", rot, sensed).reshape(-1)
    np.testing.assert_allclose(ph.ee_wrenches().ravel(), expected, rtol=0, atol=1e-12)


def test_set_plant_equals_a_rebuilt_env() -> None:
    """set_plant (no rebuild) gives the MjModel and the rollout of an env constructed for that plant."""
    from coop_envs.agents.mismatch import PlantMismatch

    from coop_envs.params import load_scene
    from coop_envs.physics import _array_fields

    plant = PlantMismatch(object_mass=0.3, link_mass_factor=1.15, joint_damping=0.02, joint_frictionloss=0.003,
                          wall_stiffness=7e3)
    scene = plant.scene(load_scene())
    noise = {"force_std": 0.05, "torque_std": 0.002, "random_bias_std": 0.01}
    switched = CoopImpedanceEnv()
    switched.reset(seed=1)
    switched.set_plant(scene, switched.sensor_noise.__class__(**noise))
    built = CoopImpedanceEnv(scene=scene, sensor_noise=noise)
    for name in _array_fields():
        assert np.array_equal(getattr(switched.physics.model, name), getattr(built.physics.model, name)), name
    runs = []
    for env in (switched, built):
        obs, _ = env.reset(seed=4)
        rows = [obs]
        for _ in range(30):
            rows.append(env.step(np.full(12, 0.02, np.float32))[0])
        runs.append(np.array(rows))
    assert np.array_equal(runs[0], runs[1])
