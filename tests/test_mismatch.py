"""Tests of the mismatch suite: held-out ranges, the unseen mismatch types acting on the plant only."""

from __future__ import annotations

import numpy as np
import pytest
from coop_envs.agents.mismatch import GROUPS, PlantMismatch, PlantRanges, load_mismatch, overlap
from coop_envs.agents.residual_env import CoopImpedanceResidualEnv

from coop_envs.env import MEASURED_PARTS, CoopImpedanceEnv
from coop_envs.errors import ConfigError
from coop_envs.params import load_scene
from coop_envs.task import SensorNoise


def test_training_and_heldout_ranges_are_disjoint() -> None:
    """randomized (training) shares no range with randomized_heldout, which adds four unseen types."""
    train = load_mismatch("randomized").randomize
    held = load_mismatch("randomized_heldout").randomize
    assert train is not None and held is not None
    assert overlap(train, held) == {}
    assert overlap(held, held)  # the check can fail: a distribution overlaps itself
    unseen = set(held.groups()) - set(train.groups())
    assert unseen == {"actuator_gain_error", "sensor_delay_steps", "grasp_offset"}
    assert train.sensor is not None and train.sensor.force_bias == 0 and train.sensor.torque_bias == 0
    assert set(held.groups()) == set(GROUPS)


def test_single_heldout_values_lie_outside_the_training_ranges() -> None:
    """The single held-out configs (stiff walls, heavy object/links, friction, bias) are outside training's ranges."""
    train = load_mismatch("randomized").randomize
    assert train is not None and train.wall_stiffness and train.object_mass and train.link_mass_factor
    for name in ("stiff_wall", "very_stiff_wall"):
        assert load_mismatch(name).plant.wall_stiffness > train.wall_stiffness[1]
    assert load_mismatch("heavy_object").plant.object_mass > train.object_mass[1]
    assert load_mismatch("heavy_links").plant.link_mass_factor > train.link_mass_factor[1]
    assert train.joint_damping and load_mismatch("joint_friction").plant.joint_damping > train.joint_damping[1]


def test_heldout_draws_stay_in_their_ranges() -> None:
    """Every randomized_heldout draw lies in its ranges; gains are 1 +- e with e in the range; offsets tangent."""
    held = load_mismatch("randomized_heldout").randomize
    assert held is not None
    scene = load_scene()
    radial = scene.grasp_points_object() / scene.object.radius
    rng = np.random.default_rng(3)
    seen = set()
    for _ in range(200):
        p = held.draw(rng, scene)
        if p.wall_stiffness is not None:
            assert 2e4 <= p.wall_stiffness <= 3e4
            seen.add("wall")
        if p.actuator_gain:
            e = np.abs(np.asarray(p.actuator_gain) - 1.0)
            assert np.all((e >= 0.02 - 1e-12) & (e <= 0.1 + 1e-12))
            seen.add("gain")
        if p.grasp_offset:
            off = np.asarray(p.grasp_offset)
            assert np.allclose(np.linalg.norm(off, axis=1), 0.002)
            assert np.allclose(np.sum(off * radial, axis=1), 0.0, atol=1e-15)
            seen.add("grasp")
        if p.sensor_delay_steps:
            assert p.sensor_delay_steps == 1
            seen.add("delay")
    assert seen == {"wall", "gain", "grasp", "delay"}


def test_actuator_gain_scales_the_applied_joint_torque() -> None:
    """With actuator_gain g the plant's actuator torque is g times the commanded torque, joint by joint."""
    gain = (1.1, 0.9, 1.1, 0.9, 1.1, 0.9)
    env = CoopImpedanceResidualEnv(mismatch="actuator_gain", record=True)
    env.reset(seed=0)
    *_, info = env.step(np.zeros(env.action_space.shape, np.float32))
    ph = env.inner.physics
    applied = ph.data.qfrc_actuator[ph.arm_dof.ravel()]
    commanded = info["trace"]["torque"][-1]
    assert np.allclose(applied, np.tile(gain, 2) * commanded, rtol=1e-12, atol=1e-12)
    assert not np.allclose(applied, commanded)


def test_sensor_delay_shifts_the_measured_parts_by_one_step() -> None:
    """delay_steps=1: measured parts at step k equal the undelayed ones at step k-1; commands are current."""
    plain = CoopImpedanceEnv(sensor_noise=SensorNoise())
    late = CoopImpedanceEnv(sensor_noise=SensorNoise(delay_steps=1))
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.05, 0.05, (5, 12)).astype(np.float32)
    o_plain = [plain.reset(seed=1)[0]]
    o_late = [late.reset(seed=1)[0]]
    for a in actions:
        o_plain.append(plain.step(a)[0])
        o_late.append(late.step(a)[0])
    lay = plain.obs_layout
    for k in range(1, len(o_plain)):
        for name in lay.slices:
            expected = lay.get(o_plain[k - 1 if name in MEASURED_PARTS else k], name)
            assert np.array_equal(lay.get(o_late[k], name), expected), (k, name)
    assert not np.array_equal(lay.get(o_late[3], "q"), lay.get(o_plain[3], "q"))
    assert np.array_equal(o_late[0], o_plain[0])


def test_grasp_offset_moves_the_plant_grasp_not_the_commands() -> None:
    """grasp_offset moves the welded grasp sites 2 mm on the sphere; the commands keep the nominal grasp."""
    nominal = CoopImpedanceResidualEnv(mismatch="nominal")
    shifted = CoopImpedanceResidualEnv(mismatch="grasp_offset")
    ms, mn = shifted.inner.physics.model, nominal.inner.physics.model
    sites_s = ms.site_pos[shifted.inner.physics.object_sites]
    sites_n = mn.site_pos[nominal.inner.physics.object_sites]
    assert np.allclose(np.linalg.norm(sites_s - sites_n, axis=1), 0.002, rtol=1e-3)
    assert np.allclose(np.linalg.norm(sites_s, axis=1), 0.1)
    nominal.reset(seed=0)
    shifted.reset(seed=0)
    t = 0.7
    ref_s, ref_n = shifted.inner.reference, nominal.inner.reference
    from coop_envs.scenarios import References

    a, b = References.allocate(2), References.allocate(2)
    ref_s.evaluate(t, a)
    ref_n.evaluate(t, b)
    assert np.array_equal(a.h_int, b.h_int) and np.array_equal(a.p, b.p)


def test_bad_mismatch_fields_rejected() -> None:
    """Non-positive gain, gain length neither 1 nor nj (on the arms it is applied to), negative delay,
    one-sided friction ranges are errors naming the field."""
    with pytest.raises(ConfigError, match="actuator_gain"):
        PlantMismatch(actuator_gain=(1.0, 0.0))
    with pytest.raises(ConfigError, match=r"actuator_gain: expected 1 factor \(every joint\) or 6 .* got 2"):
        PlantMismatch(actuator_gain=(1.0, 1.0)).motor_gear(load_scene())
    with pytest.raises(ConfigError, match="sensor_delay_steps"):
        PlantMismatch(sensor_delay_steps=-1)
    with pytest.raises(ConfigError, match="joint_damping"):
        PlantRanges(joint_damping=(0.0, 0.1))
    with pytest.raises(ConfigError, match="delay_steps"):
        SensorNoise(delay_steps=-2)


@pytest.mark.parametrize(("name", "arm_model", "seed"), [
    ("sensor_delay", "philips", 5), ("actuator_gain", "philips", 5), ("grasp_offset", "philips", 5),
    ("randomized_heldout", "panda", 31),  # seed 31 draws 7 gain errors, a delay, grasp offsets, heavier links
])
def test_fast_and_reference_paths_agree_on_the_new_types(name: str, arm_model: str, seed: int) -> None:
    """The compiled env path and the reference path give bit-identical observations and rewards (Philips, Panda)."""
    envs = [CoopImpedanceResidualEnv({"arm_model": arm_model}, mismatch=name, fast=f) for f in (True, False)]
    obs = [e.reset(seed=seed)[0] for e in envs]
    assert np.array_equal(obs[0], obs[1])
    rng = np.random.default_rng(1)
    for _ in range(4):
        a = rng.uniform(-0.2, 0.2, envs[0].action_space.shape).astype(np.float32)
        out = [e.step(a) for e in envs]
        assert np.array_equal(out[0][0], out[1][0]) and out[0][1] == out[1][1]
