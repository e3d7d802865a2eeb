"""URDF arms (Franka Panda, UR5) from example-robot-data: scene, models, cross-checks, env API."""

from __future__ import annotations

import importlib.metadata
import warnings
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from coop_envs import robots
from coop_envs.arm_model import ArmModel, scene_arm_models
from coop_envs.env import CoopImpedanceEnv
from coop_envs.errors import ConfigError
from coop_envs.params import ArmParams, SceneParams
from coop_envs.scene import action_scale, build_mjcf

ROBOTS = ("panda", "ur5")
P0 = np.array([-0.4, 0.0, 0.2])


def _scene(arm_model: str, **kwargs: object) -> SceneParams:
    pos, rot = robots.default_layout(arm_model, 2)
    return SceneParams(arm_model=arm_model, base_positions=pos, base_rotations=rot, **kwargs)


def _random_states(m: mujoco.MjModel, nj: int, seed: int, count: int = 10) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-1.5, 1.5, 2 * nj), rng.uniform(-2.0, 2.0, 2 * nj)) for _ in range(count)]


@pytest.mark.parametrize("arm_model", ROBOTS)
def test_pinocchio_matches_mujoco_scene(arm_model: str) -> None:
    """M, bias forces, EE pose, J and J_dot qd of Pinocchio's URDF model equal the MJCF's to 1e-9."""
    scene = _scene(arm_model)
    m = mujoco.MjModel.from_xml_string(build_mjcf(scene, P0, np.eye(3)))
    d = mujoco.MjData(m)
    arms = scene_arm_models(scene)
    nj = arms[0].nj
    assert nj == (7 if arm_model == "panda" else 6)
    full = np.zeros((m.nv, m.nv))
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    worst = np.zeros(5)
    for q, v in _random_states(m, nj, seed=1):
        mujoco.mj_resetData(m, d)
        d.qpos[: 2 * nj], d.qvel[: 2 * nj] = q, v
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        for i, arm in enumerate(arms):
            sl = slice(i * nj, (i + 1) * nj)
            arm.update(q[sl], v[sl])
            site = m.site(f"arm{i}_grasp").id
            mujoco.mj_jacSite(m, d, jp, jr, site)
            jac = np.vstack([jp[:, sl], jr[:, sl]])
            mujoco.mj_jacDot(m, d, jp, jr, d.site_xpos[site], m.site_bodyid[site])
            jdot_qd = np.concatenate([jp[:, sl] @ v[sl], jr[:, sl] @ v[sl]])
            # Pinocchio's J_dot qd is the classical acceleration; MuJoCo's J_dot qd of the world point
            # is the same for the angular part and for the linear part of a point fixed on the body.
            worst = np.maximum(
                worst,
                [
                    np.abs(full[sl, sl] - arm.M).max(),
                    np.abs(d.qfrc_bias[sl] - arm.nle).max(),
                    np.abs(jac - arm.J).max(),
                    np.abs(jdot_qd - arm.Jdot_qdot).max(),
                    np.abs(d.site_xpos[site] - arm.p).max() + np.abs(d.site_xmat[site].reshape(3, 3) - arm.R).max(),
                ],
            )
    assert (worst < 1e-9).all(), f"M, bias, J, Jdot qd, pose errors: {worst}"


@pytest.mark.parametrize("arm_model", ROBOTS)
def test_mujoco_own_urdf_import_matches_pinocchio(arm_model: str) -> None:
    """MuJoCo's own URDF compiler (package:// resolved, collision meshes) gives Pinocchio's M and bias to 1e-9.

    An independent parse of the same URDF: the fingers stay movable there, so the arm block of M and
    the arm's bias forces at zero finger position and velocity are compared with the locked model.
    """
    m = mujoco.MjModel.from_xml_string(robots.mujoco_urdf_text(arm_model))
    m.opt.gravity[:] = (-9.81, 0.0, 0.0)
    d = mujoco.MjData(m)
    arm = ArmModel(ArmParams(sensor_mass=1e-300), np.zeros(3), np.array([-9.81, 0.0, 0.0]), arm_model)
    nj = arm.nj
    full = np.zeros((m.nv, m.nv))
    worst = np.zeros(2)
    for q, v in _random_states(m, nj, seed=2):
        d.qpos[:], d.qvel[:] = 0.0, 0.0
        d.qpos[:nj], d.qvel[:nj] = q[:nj], v[:nj]
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        arm.update(q[:nj], v[:nj])
        worst = np.maximum(worst, [np.abs(full[:nj, :nj] - arm.M).max(), np.abs(d.qfrc_bias[:nj] - arm.nle).max()])
    assert (worst < 1e-9).all(), f"M, bias errors: {worst}"


@pytest.mark.parametrize("arm_model", ROBOTS)
def test_scene_structure(arm_model: str) -> None:
    """Torque motors with the URDF's published limits, a F/T sensor body and weld per arm, fingers locked."""
    scene = _scene(arm_model)
    m = mujoco.MjModel.from_xml_string(build_mjcf(scene, P0, np.eye(3)))
    expected = {"panda": [87.0] * 4 + [12.0] * 3, "ur5": [150.0] * 3 + [28.0] * 3}[arm_model]
    np.testing.assert_array_equal(m.actuator_ctrlrange[:, 1], expected * 2)
    np.testing.assert_array_equal(action_scale(scene), expected * 2)
    assert m.nu == m.nv - 6 == 2 * len(expected)  # no finger joints: only the arms and the object's free joint
    for i in range(2):
        ft = m.body(f"arm{i}_ft")
        assert ft.mass[0] == pytest.approx(scene.arm.sensor_mass)
        assert m.site(f"arm{i}_grasp").bodyid[0] == ft.id
        assert m.sensor(f"arm{i}_force").objid[0] == m.site(f"arm{i}_grasp").id
    assert m.nmesh > 0 and m.neq == 2


def test_philips_scene_is_unchanged_by_the_robots_options() -> None:
    """The Philips scene's MJCF has no mesh asset and the same arm joints as before URDF arms existed."""
    text = build_mjcf(SceneParams(), P0, np.eye(3))
    assert "<mesh" not in text and "base_rotations" not in text
    m = mujoco.MjModel.from_xml_string(text)
    assert m.nu == 12 and m.nmesh == 0


def test_mass_factor_scales_both_models() -> None:
    """ArmParams.mass_factor scales the URDF arm's M in MuJoCo and Pinocchio alike (gravity-free, linear in mass)."""
    q = np.array([0.3, 0.9, -0.5, -2.0, -2.0, 1.5, -1.0])
    base = ArmModel(ArmParams(), np.zeros(3), np.zeros(3), "panda")
    heavy = ArmModel(ArmParams(mass_factor=1.5), np.zeros(3), np.zeros(3), "panda")
    base.update(q, np.zeros(7))
    heavy.update(q, np.zeros(7))
    np.testing.assert_allclose(heavy.M, 1.5 * base.M, rtol=0, atol=1e-7)  # the sensor's 1e-8 kg is not scaled
    scene = _scene("panda", arm=ArmParams(mass_factor=1.5, joint_damping=0.2, joint_frictionloss=0.01))
    m = mujoco.MjModel.from_xml_string(build_mjcf(scene, P0, np.eye(3)))
    assert m.body("arm0_link3").mass[0] == pytest.approx(1.5 * 3.228604)
    np.testing.assert_array_equal(m.dof_damping[:14], 0.2)
    np.testing.assert_array_equal(m.dof_frictionloss[:14], 0.01)


@pytest.mark.parametrize("arm_model", ROBOTS)
def test_env_checkers_pass(arm_model: str) -> None:
    """Gymnasium's and SB3's env checkers pass on gym.make(..., arm_model=...) with warnings as errors."""
    e = gym.make("CoopImpedance-v1", arm_model=arm_model).unwrapped
    nj = robots.joint_count(arm_model)
    assert e.action_space.shape == (2 * nj,)
    assert e.obs_layout.slices["q"] == slice(0, 2 * nj)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(e, skip_render_check=True)
        sb3_check_env(e, warn=True)
    e.close()


@pytest.mark.parametrize("arm_model", ROBOTS)
def test_reset_puts_the_arms_on_their_grasps_within_limits(arm_model: str) -> None:
    """IK puts the arms on their grasps: with the v0 reset the welds are unstrained (< 1e-9 m); the v1
    reset settles them into their rest deformation (< 1e-6 m, 1e-5 rad); every joint is inside its URDF range."""
    _, info = CoopImpedanceEnv(arm_model=arm_model, rest_reset=False).reset(seed=3)
    assert info["grasp_drift_position"] < 1e-9 and info["grasp_drift_rotation"] < 1e-9
    e = CoopImpedanceEnv(arm_model=arm_model)
    _, info = e.reset(seed=3)
    assert info["grasp_drift_position"] < 1e-6 and info["grasp_drift_rotation"] < 1e-5
    ranges = robots.joint_ranges(arm_model)
    q = e.physics.arm_q()
    assert ((q > ranges[:, 0]) & (q < ranges[:, 1])).all()


def test_missing_example_robot_data_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without example-robot-data, a URDF arm raises an error that names the [robots] extra."""

    def missing(name: str) -> importlib.metadata.Distribution:
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(robots.importlib.metadata, "distribution", missing)
    with pytest.raises(robots.RobotsUnavailableError, match=r"\[robots\] extra.*coop-envs\[robots\]"):
        robots.robots_dir()


def test_default_layout_only_for_two_arms() -> None:
    """URDF arms have a default base layout for two arms; three arms need explicit bases."""
    with pytest.raises(ConfigError, match="default layout for 2 arms"):
        robots.default_layout("panda", 3)


# --- null-space posture control of redundant arms (baselines/nullspace.py) ------------------------
def _panda_state(seed: int) -> tuple[ArmModel, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    arm = ArmModel(ArmParams(), np.zeros(3), np.array([-9.81, 0.0, 0.0]), "panda")
    q = np.array(robots.robot_spec("panda").seed) + rng.uniform(-0.3, 0.3, 7)
    qd = rng.uniform(-1.0, 1.0, 7)
    arm.update(q, qd)
    return arm, q, qd


@pytest.mark.parametrize("seed", range(5))
def test_nullspace_qdd_is_khatibs_dynamically_consistent_resolution(seed: int) -> None:
    """qdd = J_bar rhs + (I - J_bar J) qdd_0 (J_bar = M^-1 J^T Lambda) to 1e-9, and J qdd = rhs to 1e-9."""
    from coop_envs.baselines.nullspace import nullspace_qdd, nullspace_work

    arm, q, qd = _panda_state(seed)
    rng = np.random.default_rng(100 + seed)
    rhs, q_p = rng.normal(0.0, 1.0, 6), q + rng.normal(0.0, 0.2, 7)
    kp, kd = np.full(7, 25.0), np.full(7, 10.0)
    qdd = np.zeros(7)
    damped = nullspace_qdd(arm.J, arm.M, rhs, q, qd, q_p, kp, kd, 1e-4, 4e-4, nullspace_work(7), qdd)
    m_inv = np.linalg.inv(arm.M)
    lam = np.linalg.inv(arm.J @ m_inv @ arm.J.T)
    j_bar = m_inv @ arm.J.T @ lam
    qdd0 = kp * (q_p - q) - kd * qd
    expected = j_bar @ rhs + (np.eye(7) - j_bar @ arm.J) @ qdd0
    assert damped == 0
    np.testing.assert_allclose(qdd, expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(arm.J @ qdd, rhs, rtol=0, atol=1e-9)


def test_posture_acceleration_is_in_the_null_space_and_kinetically_decoupled() -> None:
    """The posture gains change qdd only by dq with J dq = 0, M-orthogonal to the task part J_bar rhs (1e-9).

    M-orthogonality (dq^T M J_bar rhs = 0) is what the dynamically consistent J_bar adds over J^+.
    """
    from coop_envs.baselines.nullspace import nullspace_qdd, nullspace_work

    arm, q, qd = _panda_state(7)
    rhs, q_p = np.linspace(-1.0, 1.0, 6), q + 0.3
    out = []
    for kp, kd in ((0.0, 0.0), (25.0, 10.0), (400.0, 40.0)):
        qdd = np.zeros(7)
        nullspace_qdd(arm.J, arm.M, rhs, q, qd, q_p, np.full(7, kp), np.full(7, kd), 1e-4, 4e-4, nullspace_work(7), qdd)
        out.append(qdd)
    for other in out[1:]:
        dq = other - out[0]
        assert np.abs(dq).max() > 1e-2  # the posture task does act
        np.testing.assert_allclose(arm.J @ dq, 0.0, atol=1e-9)
        assert abs(dq @ arm.M @ out[0]) < 1e-9 * np.linalg.norm(dq) * np.linalg.norm(arm.M @ out[0])


def test_scenarios_cli_with_arm_model(capsys: pytest.CaptureFixture[str]) -> None:
    """`coop-envs scenarios --arm-model panda` gives each arm scenario a peak torque below the Panda's limits."""
    from coop_envs.cli import main

    assert main(["scenarios", "--arm-model", "panda"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines()[1:]]
    checked = 0
    for name, torque, manipulability, ratio, *_ in rows:
        if not name.startswith("report_"):
            assert 1.0 < float(torque) < 87.0 and float(manipulability) > 0.01 and 0.0 < float(ratio) < 1.0
            checked += 1
    assert checked >= 10


@pytest.mark.parametrize("arm_model", ROBOTS)
def test_fast_env_matches_reference_path(arm_model: str) -> None:
    """Both URDF arms (UR5: 6 joints, Panda: 7) run the compiled env core bit-identically to fast=False."""
    runs = []
    for fast in (True, False):
        e = CoopImpedanceEnv(arm_model=arm_model, fast=fast)
        assert e.fast == fast
        obs, _ = e.reset(seed=5)
        rng = np.random.default_rng(5)
        out = [obs]
        for _ in range(30):
            obs, reward, *_ = e.step((0.05 * rng.uniform(-1, 1, e.action_space.shape)).astype(np.float32))
            out += [obs, np.array([reward], np.float32)]
        runs.append(np.concatenate(out))
    np.testing.assert_array_equal(runs[0], runs[1])


# --- the cascade on URDF arms ------------------------------------------------------------------
def _cascade_rollout(
    arm_model: str, scenario: str, duration: float | None = None, **nullspace: float
) -> dict[str, np.ndarray]:
    """The scenario's cascade on the URDF arms (nominal model); per-step series of the physical outcomes."""
    import dataclasses

    from coop_envs.baselines.cascade import CascadePolicy
    from coop_envs.baselines.config import NullspaceConfig, load_controller_config

    env = CoopImpedanceEnv(scenario=scenario, arm_model=arm_model)
    config = load_controller_config(env.scenario.controller).for_scene(env.scene)
    if nullspace:
        config = dataclasses.replace(config, nullspace=NullspaceConfig(**nullspace))
    policy = CascadePolicy(config, 2)
    policy.reset()
    obs, _ = env.reset(seed=0)
    keys = ("time", "contact", "pos_err", "rot_err", "h_int", "q", "ee", "clipped")
    out: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    steps = round((duration or env.scenario.duration) / env.dt)
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        assert not terminated
        for k, v in zip(keys, (info["time"], info["contact_force"][2], info["position_error"], info["rotation_error"],
                               info["internal_wrench"], env.physics.arm_q(), env.physics.grasp_points(),
                               info["action_clipped"]), strict=True):
            out[k].append(np.array(v, dtype=float))
        if truncated:
            break
    env.close()
    return {k: np.array(v) for k, v in out.items()}


def test_panda_wall_all_loops_reaches_5n_within_2_percent() -> None:
    """Two Pandas (7 DOF, null-space posture PD) press the sphere on the wall: mean force over the last
    0.3 s within 2 % of the commanded 5 N, no torque saturation, grasp held."""
    run = _cascade_rollout("panda", "wall_all_loops")
    late = run["time"] > run["time"][-1] - 0.3
    assert run["time"][-1] > 1.49
    assert abs(run["contact"][late].mean() - 5.0) <= 0.1
    assert run["clipped"].sum() == 0


def test_nullspace_gains_leave_ee_motion_and_internal_wrench_unchanged() -> None:
    """Changing the posture gains (25/10 -> 100/20) moves the Panda elbows (> 1e-3 rad) but changes the EE
    positions by < 1e-5 m, the object pose error by < 1e-5 m / 1e-5 rad and the internal wrench by
    < 1e-3 N (wall_all_loops, 0.7 s: approach and contact onset)."""
    soft = _cascade_rollout("panda", "wall_all_loops", 0.7, kp=25.0, kd=10.0)
    stiff = _cascade_rollout("panda", "wall_all_loops", 0.7, kp=100.0, kd=20.0)
    assert np.abs(soft["q"] - stiff["q"]).max() > 1e-3
    assert np.abs(soft["ee"] - stiff["ee"]).max() < 1e-5
    assert np.abs(soft["pos_err"] - stiff["pos_err"]).max() < 1e-5
    assert np.abs(soft["rot_err"] - stiff["rot_err"]).max() < 1e-5
    assert np.abs(soft["h_int"] - stiff["h_int"]).max() < 1e-3


def test_six_joint_arms_ignore_the_nullspace_gains() -> None:
    """For the 6-DOF UR5 the posture gains have no effect: torques bit-identical."""
    a = _cascade_rollout("ur5", "wall_all_loops", 0.05, kp=25.0, kd=10.0)
    b = _cascade_rollout("ur5", "wall_all_loops", 0.05, kp=400.0, kd=40.0)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_evaluate_cli_with_arm_model(tmp_path: Path) -> None:
    """`coop-envs evaluate --scenario wall_all_loops --arm-model ur5` holds 5 N within 2 % without clipping."""
    import json

    from coop_envs.cli import main

    assert main(["evaluate", "--scenario", "wall_all_loops", "--arm-model", "ur5", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["metrics"]["contact_force_steady_state_error"] < 0.1
    assert doc["metrics"]["clipped_actions"] == 0


def test_mismatch_suite_plant_on_panda_pair() -> None:
    """The mismatch suite's plant (heavier links, joint friction) applies to the Panda pair's MJCF, and the
    nominal-model cascade holds the grasp on that plant for 0.3 s of wall_all_loops."""
    from coop_envs.agents.mismatch import PlantMismatch
    from coop_envs.baselines.cascade import CascadePolicy
    from coop_envs.baselines.config import load_controller_config

    nominal = _scene("panda")
    plant = PlantMismatch(link_mass_factor=1.2, joint_damping=0.05, joint_frictionloss=0.005).scene(nominal)
    m = mujoco.MjModel.from_xml_string(build_mjcf(plant, P0, np.eye(3)))
    assert m.body("arm1_link4").mass[0] == pytest.approx(1.2 * 3.587895)
    np.testing.assert_array_equal(m.dof_damping[:14], 0.05)
    env = CoopImpedanceEnv(scenario="wall_all_loops", scene=plant)
    policy = CascadePolicy(load_controller_config("all_loops").for_scene(nominal), 2)
    obs, _ = env.reset(seed=0)
    for _ in range(300):
        obs, _, terminated, _, info = env.step(policy.act(obs))
        assert not terminated
    assert info["grasp_drift_position"] < 1e-4 and info["position_error"] < 0.02


def test_z_up_gravity_scene_matches_pinocchio() -> None:
    """Gravity is a scene vector: a z-up Panda pair (unrotated bases) has Pinocchio's gravity torques to 1e-9."""
    scene = SceneParams(
        arm_model="panda", base_positions=((0.0, 0.6, 0.0), (0.0, -0.6, 0.0)), gravity=(0.0, 0.0, -9.81)
    )
    m = mujoco.MjModel.from_xml_string(build_mjcf(scene, P0, np.eye(3)))
    d = mujoco.MjData(m)
    arms = scene_arm_models(scene)
    q = np.tile(np.array(robots.robot_spec("panda").seed), 2)
    d.qpos[:14] = q
    mujoco.mj_forward(m, d)
    for i, arm in enumerate(arms):
        np.testing.assert_allclose(d.qfrc_bias[7 * i : 7 * i + 7], arm.gravity(q[7 * i : 7 * i + 7]), rtol=0, atol=1e-9)
    assert abs(arms[0].gravity(q[:7])[1]) > 1.0  # the shoulder carries the arm's weight


# --- the residual env and the mismatch suite on URDF arms ------------------------------------------
@pytest.mark.parametrize(("arm_model", "residual"), [("panda", "joint_torque"), ("panda", "ee_wrench"),
                                                     ("panda", "setpoint"), ("ur5", "joint_torque")])
def test_zero_residual_equals_the_cascade_on_the_plain_env(arm_model: str, residual: str) -> None:
    """A zero action of every action space on the URDF arms' residual env is bit-identical to the (robust)
    cascade alone."""
    from coop_envs.agents.evaluate import episode
    from coop_envs.agents.residual_env import CoopImpedanceResidualEnv, ResidualEnvConfig, residual_scenario
    from coop_envs.baselines.cascade import CascadePolicy
    from coop_envs.baselines.config import controller_variant, load_controller_config
    from coop_envs.baselines.evaluate import rollout

    config = ResidualEnvConfig(arm_model=arm_model, residual=residual)
    env = CoopImpedanceResidualEnv(config, record=True)
    ours = episode(env, lambda obs: np.zeros(env.action_space.shape, np.float32), 7)
    plant = CoopImpedanceEnv(scenario=residual_scenario(config), arm_model=arm_model)
    cascade = controller_variant(load_controller_config("all_loops"), "robust")
    theirs = rollout(plant, CascadePolicy(cascade.for_scene(plant.scene), 2), 7)
    assert ours.torque.shape[1] == 2 * robots.joint_count(arm_model)
    for name in ("torque", "internal_wrench", "contact_force", "object_position_error", "time"):
        assert np.array_equal(getattr(ours, name), getattr(theirs, name)), name
    assert ours.terminated == theirs.terminated is False


@pytest.mark.parametrize(("arm_model", "residual", "torque_channel", "size"), [
    ("panda", "joint_torque", False, 14), ("panda", "setpoint", False, 22), ("panda", "setpoint", True, 34),
    ("panda", "ee_wrench", False, 12), ("ur5", "joint_torque", False, 12),
])
def test_residual_env_checkers_pass_and_sizes_follow_nj(
    arm_model: str, residual: str, torque_channel: bool, size: int
) -> None:
    """Gymnasium's and SB3's checkers pass on gym.make(CoopImpedanceResidual-v1, arm_model=...); sizes follow nj."""
    from coop_envs.agents.residual_env import action_size, residual_observation_layout

    config = {"residual": residual, "torque_channel": torque_channel}
    e = gym.make("CoopImpedanceResidual-v1", arm_model=arm_model, config=config).unwrapped
    nj = robots.joint_count(arm_model)
    assert e.action_space.shape == (action_size(e.config, 2, nj),) == (size,)
    for part in ("q", "qd", "base_action", "gravity_deficit"):
        assert e.obs_layout.slices[part].stop - e.obs_layout.slices[part].start == 2 * nj, part
    assert e.observation_space.shape == (residual_observation_layout(2, e.action_space.shape[0], 8, True, nj).size,)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(e, skip_render_check=True)
        sb3_check_env(e, warn=True)
    e.close()


def test_residual_layout_sizes_of_the_panda_pair() -> None:
    """The Panda pair's residual observation has the sizes the layout's docstring states (nj = 7)."""
    from coop_envs.agents.residual_env import residual_observation_layout

    assert residual_observation_layout(2, 22, 8, True, 7).size == 111 + 8 * 51 + 15 == 534
    assert residual_observation_layout(2, 14, 8, True, 7).size == 103 + 8 * 43 + 15 == 462
    assert residual_observation_layout(2, nj=7).size == 102
    assert residual_observation_layout(2).size == 94  # Philips: unchanged


@pytest.mark.parametrize("gain", [(1.1, 0.9, 1.1, 0.9, 1.1, 0.9, 1.1), (1.2,)])
def test_actuator_gain_on_the_panda_pair_scales_the_applied_torque(gain: tuple[float, ...]) -> None:
    """actuator_gain of 7 factors (or one, broadcast): the Panda plant applies gain x the commanded torque per joint."""
    from coop_envs.agents.mismatch import MismatchConfig, PlantMismatch
    from coop_envs.agents.residual_env import CoopImpedanceResidualEnv

    mm = MismatchConfig(name="gain", plant=PlantMismatch(actuator_gain=gain))
    env = CoopImpedanceResidualEnv({"arm_model": "panda"}, mismatch=mm, record=True)
    env.reset(seed=0)
    *_, info = env.step(np.zeros(env.action_space.shape, np.float32))
    ph = env.inner.physics
    applied = ph.data.qfrc_actuator[ph.arm_dof.ravel()]
    commanded = info["trace"]["torque"][-1]
    expected = np.tile(np.broadcast_to(gain, 7), 2) * commanded
    np.testing.assert_allclose(applied, expected, rtol=1e-12, atol=1e-12)
    assert np.abs(applied - commanded).max() > 0.1  # N m: the gain error is visible


def test_mismatch_suite_on_the_panda_pair_changes_the_plant_as_stated() -> None:
    """heavy_links, joint_friction, randomized_heldout on the Panda residual env change the plant as their configs
    state, never the controller's model; the 6-factor actuator_gain config is refused naming the 7 joints."""
    from coop_envs.agents.residual_env import CoopImpedanceResidualEnv

    nominal = CoopImpedanceResidualEnv({"arm_model": "panda"})
    heavy = CoopImpedanceResidualEnv({"arm_model": "panda"}, mismatch="heavy_links")
    m0, m1 = nominal.inner.physics.model, heavy.inner.physics.model
    links = [m0.body(f"arm{i}_link{j}").id for i in range(2) for j in range(1, 8)]
    np.testing.assert_allclose(m1.body_mass[links], 1.2 * m0.body_mass[links], rtol=1e-12)
    np.testing.assert_allclose(m1.body_inertia[links], 1.2 * m0.body_inertia[links], rtol=1e-12)
    assert heavy.controller_config == nominal.controller_config and heavy.controller_config.arm_model == "panda"
    friction = CoopImpedanceResidualEnv({"arm_model": "panda"}, mismatch="joint_friction").inner.physics
    np.testing.assert_array_equal(friction.model.dof_damping[friction.arm_dof.ravel()], 0.05)
    np.testing.assert_array_equal(friction.model.dof_frictionloss[friction.arm_dof.ravel()], 0.005)
    env = CoopImpedanceResidualEnv({"arm_model": "panda"}, mismatch="randomized_heldout")
    plants = [env.reset(seed=s)[1]["plant"] for s in range(100_000, 100_020)]
    gains = [p.actuator_gain for p in plants if p.actuator_gain]
    assert gains and all(len(g) == 7 and all(0.02 <= abs(x - 1.0) <= 0.1 for x in g) for g in gains)
    with pytest.raises(ConfigError, match=r"actuator_gain: expected 1 factor \(every joint\) or 7 .* got 6"):
        CoopImpedanceResidualEnv({"arm_model": "panda"}, mismatch="actuator_gain")


def test_residual_evaluate_cli_on_the_panda_pair(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`evaluate --policy residual --arm-model panda` runs the zero residual (= the cascade, improvement 0); a
    Philips-trained agent is refused with one error line naming the observation sizes."""
    import json

    from coop_envs.cli import main

    assert main(["evaluate", "--policy", "residual", "--arm-model", "panda", "--mismatch", "nominal", "stiff_wall",
                 "--episodes", "1", "--out", str(tmp_path / "e")]) == 0
    docs = json.loads((tmp_path / "e" / "evaluation.json").read_text())
    assert set(docs) == {"nominal", "stiff_wall"}
    for doc in docs.values():
        assert doc["model"] == "zero" and doc["arm_model"] == "panda"
        s = doc["summary"]["contact_force_error_rms"]
        assert s["agent"]["mean"] == s["cascade"]["mean"] > 0 and s["improvement"] == 0.0
    assert docs["stiff_wall"]["summary"]["contact_force_error_rms"]["cascade"]["mean"] > \
        docs["nominal"]["summary"]["contact_force_error_rms"]["cascade"]["mean"]
    capsys.readouterr()
    assert main(["evaluate", "--policy", "residual", "--model", "scratch_ppo", "--arm-model", "panda",
                 "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "trained on arm_model 'philips': expected an observation of size 94, got 102" in err[0]
    assert not (tmp_path / "f").exists()
