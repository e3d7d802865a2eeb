"""The reset's settle (CoopPhysics.settle): its fast path (MuJoCo's partial pipeline, preallocated
buffers) against the reference (hold_static's two mj_forward per iteration), byte for byte: every MjData
array, the solver statistics and warnings, and the iteration count; and whole episodes unchanged."""

from __future__ import annotations

import dataclasses
import pickle
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from coop_envs.agents.mismatch import PlantMismatch, load_mismatch

from coop_envs import robots
from coop_envs.env import CoopImpedanceEnv
from coop_envs.params import SceneParams
from coop_envs.physics import CoopPhysics

SEEDS = (0, 1, 7)
PLANTS = {
    "nominal": PlantMismatch(),
    "joint_friction": load_mismatch("joint_friction").plant,  # frictionloss rows in the constraint solver
    "heavy_links": load_mismatch("heavy_links").plant,
    "actuator_gain": load_mismatch("actuator_gain").plant,  # the gear the torques are divided by
}


def _scene(arm_model: str) -> SceneParams:
    if arm_model in ("panda", "ur5"):
        pos, rot = robots.default_layout(arm_model, 2)
        return SceneParams(arm_model=arm_model, base_positions=pos, base_rotations=rot)
    return SceneParams(arm_model=arm_model)


def _env(arm_model: str, plant: PlantMismatch, **kwargs: Any) -> CoopImpedanceEnv:
    if arm_model == "panda" and plant.actuator_gain:  # the config's six factors, and one for joint 7
        plant = dataclasses.replace(plant, actuator_gain=(*plant.actuator_gain, 1.1))
    env = CoopImpedanceEnv(scene=plant.scene(_scene(arm_model)), **kwargs)
    gear = plant.motor_gear(env.scene)
    if gear is not None:
        env.physics.model.actuator_gear[:, 0] = gear
    return env


# The constraint Jacobian's sparse structure (MuJoCo's XNV arena fields): allocated but not written with
# a dense Jacobian (these models: nv < 60), so they hold whatever the arena's memory held before; after
# other tests, two reference envs' first resets differ in them too.
SPARSE_ONLY = {f"efc_{m}_{f}" for m in ("J", "Y", "AR") for f in ("rownnz", "rowadr", "colind")} | {"efc_J_rowsuper"}


def _state(m: mujoco.MjModel, d: mujoco.MjData) -> dict[str, bytes]:
    """Every array of MjData (qpos, qvel, qacc, ctrl, act, sensordata, xfrc_applied, qfrc_bias, efc_*, ...;
    with a dense Jacobian not its unwritten sparse structure), the solver statistics and the warning
    counters, as bytes."""
    skip = set() if mujoco.mj_isSparse(m) else SPARSE_ONLY
    out = {name: value.tobytes() for name in dir(d) if not name.startswith("_") and name not in skip
           and isinstance(value := getattr(d, name), np.ndarray)}
    out["solver"] = np.array([[s.improvement, s.gradient, s.lineslope, s.nactive, s.nchange, s.neval, s.nupdate]
                              for s in d.solver]).tobytes()
    out["warning"] = np.array([[w.number, w.lastinfo] for w in d.warning]).tobytes()
    return out


def _assert_same_state(a: dict[str, bytes], b: dict[str, bytes]) -> None:
    assert a.keys() == b.keys()
    differ = [name for name in a if a[name] != b[name]]
    assert not differ, f"MjData fields differ: {differ}"


@pytest.fixture
def settle_calls(monkeypatch: pytest.MonkeyPatch) -> list[tuple[bool, int]]:
    """(fast, iterations) of every CoopPhysics.settle call while the test runs."""
    calls: list[tuple[bool, int]] = []
    settle = CoopPhysics.settle

    def recorded(self: CoopPhysics, wrenches: np.ndarray, *args: Any, fast: bool = True, **kw: Any) -> int:
        k = settle(self, wrenches, *args, fast=fast, **kw)
        calls.append((fast, k))
        return k

    monkeypatch.setattr(CoopPhysics, "settle", recorded)
    return calls


# every arm pair with every plant; ideal EEs have no joints or motors to mismatch
CASES = [(arm, plant) for arm in ("philips", "panda", "ur5") for plant in sorted(PLANTS)] + [("ideal", "nominal")]


@pytest.mark.parametrize(("arm_model", "plant"), CASES)
def test_fast_settle_is_the_reference_byte_for_byte(arm_model: str, plant: str,
                                                    settle_calls: list[tuple[bool, int]]) -> None:
    """The reset of the fast env (fast settle) leaves the MjData of the reference env (reference settle),
    with the same iteration count, for every arm pair, plant and seed; the states differ across seeds
    (the comparison can fail), and the settle ran (welds at rest: max |q_dd| < 1e-6)."""
    ref, fast = _env(arm_model, PLANTS[plant], fast=False), _env(arm_model, PLANTS[plant], fast=True)
    states = []
    for seed in SEEDS:
        ref.reset(seed=seed)
        fast.reset(seed=seed)
        a, b = _state(ref.physics.model, ref.physics.data), _state(fast.physics.model, fast.physics.data)
        _assert_same_state(a, b)
        states.append(a["qpos"])
        assert np.abs(fast.physics.data.qacc).max() < 1e-6
    assert len(set(states)) == len(SEEDS)
    assert fast.physics._fast_hold is not None  # the compiled path ran, not the reference in its place
    assert [f for f, _ in settle_calls] == [False, True] * len(SEEDS)
    counts = [k for _, k in settle_calls]
    assert counts[0::2] == counts[1::2] and min(counts) > 10


@pytest.mark.parametrize("arm_model", ["philips", "ideal", "panda"])
def test_fast_settle_matches_when_it_runs_out_of_iterations(arm_model: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Stopped by max_iter (the state mid-relaxation, not at rest), the fast path leaves the reference's
    MjData too, with the same warning and count."""
    wrenches: list[np.ndarray] = []
    hold = CoopPhysics.hold_static
    monkeypatch.setattr(CoopPhysics, "hold_static", lambda self, w: (wrenches.append(w.copy()), hold(self, w))[1])
    envs = [_env(arm_model, PLANTS["nominal"], fast=f, rest_reset=False) for f in (False, True)]
    for env in envs:
        env.reset(seed=2)  # held, welds unstrained (hold_static once)
    np.testing.assert_array_equal(wrenches[0], wrenches[1])
    _assert_same_state(*(_state(e.physics.model, e.physics.data) for e in envs))
    for env, fast in zip(envs, (False, True), strict=True):
        with pytest.warns(UserWarning, match="settle: expected max"):
            assert env.physics.settle(wrenches[0], max_iter=6, fast=fast) == 6
    _assert_same_state(*(_state(e.physics.model, e.physics.data) for e in envs))
    assert np.abs(envs[1].physics.data.qacc).max() > 1e-6


def _episode(env: gym.Env[Any, Any], seeds: tuple[int, ...]) -> list[tuple[Any, ...]]:
    """Whole episodes (zero action) from resets with ``seeds``: every reset and step result."""
    out: list[tuple[Any, ...]] = []
    zero = np.zeros(env.action_space.shape, np.float32)
    for seed in seeds:
        out.append(env.reset(seed=seed))
        done = False
        while not done:
            step = env.step(zero)
            out.append(step)
            done = step[2] or step[3]
    env.close()
    return out


@pytest.mark.parametrize(("env_id", "kwargs"), [
    ("CoopImpedance-v1", {"scenario": "free_motion_internal"}),
    ("CoopImpedanceResidual-v1", {"mismatch": "randomized"}),
])
def test_episodes_are_unchanged_by_the_fast_settle(env_id: str, kwargs: dict[str, Any],
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """Whole fast-path episodes (the residual env's with its per-episode plants and the counterfactual
    twin's resets) are the same bit for bit when every settle takes the reference path."""
    fast = _episode(gym.make(env_id, fast=True, **kwargs), (3, 4))
    settle = CoopPhysics.settle

    def reference_settle(self: CoopPhysics, wrenches: np.ndarray, *args: Any, fast: bool = True, **kw: Any) -> int:
        return settle(self, wrenches, *args, fast=False, **kw)

    monkeypatch.setattr(CoopPhysics, "settle", reference_settle)
    reference = _episode(gym.make(env_id, fast=True, **kwargs), (3, 4))
    assert len(fast) == len(reference) > 100
    for a, b in zip(fast, reference, strict=True):
        np.testing.assert_equal(a, b)


def test_fast_settle_falls_back_to_the_reference_without_compiled_mujoco(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where MuJoCo's functions cannot be called from compiled code (no library of the bindings' version),
    a fast env's settle is the reference path, with the reference's state."""
    monkeypatch.setattr("coop_envs.settle.mj_function_address", lambda name: None)
    envs = [_env("philips", PLANTS["nominal"], fast=f) for f in (False, True)]
    for env in envs:
        env.reset(seed=5)
    assert envs[1].physics._fast_hold is None
    _assert_same_state(*(_state(e.physics.model, e.physics.data) for e in envs))


def test_a_pickled_env_settles_on_its_own_mujoco_data() -> None:
    """An env pickled after a fast settle (as for a worker process) settles its copy's MjData, not the
    original's: the copy's resets are the reference's, and the original's state is untouched."""
    ref = _env("philips", PLANTS["nominal"], fast=False)
    env = _env("philips", PLANTS["nominal"], fast=True)
    env.reset(seed=1)
    before = _state(env.physics.model, env.physics.data)
    copy = pickle.loads(pickle.dumps(env))
    for seed in (4, 6):
        ref.reset(seed=seed)
        copy.reset(seed=seed)
        _assert_same_state(_state(ref.physics.model, ref.physics.data), _state(copy.physics.model, copy.physics.data))
    assert copy.physics._fast_hold is not None and copy.physics._fast_hold is not env.physics._fast_hold
    _assert_same_state(before, _state(env.physics.model, env.physics.data))
