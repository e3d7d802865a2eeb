"""Tests of the ideal-manipulator impedance controller (coop_envs.baselines.ideal) and the allocator study."""

from __future__ import annotations

import dataclasses
import json
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from coop_envs.baselines.allocator_study import rollout, run_allocator_study
from coop_envs.baselines.ideal import IdealImpedanceConfig, IdealImpedancePolicy, load_ideal_config
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import coop_envs  # noqa: F401 - registers CoopImpedance-v1
from coop_envs.errors import ConfigError


def _tight_solver_rollout(n_arms: int, approach: str, horizon: float) -> tuple[np.ndarray, np.ndarray]:
    """Object positions (T, 3) and internal wrenches (T, 6N) with MuJoCo's solver tolerance at 1e-12.

    From the v0 reset (unstrained welds, ``rest_reset=False``), where these residuals were measured.
    From the settled (v1) reset the N = 2 internal wrenches of the two approaches agree to 6e-12 N
    until 0.52 s and then differ by 2.4e-7 N (f_x of both arms; positions still agree to 3e-16 m):
    measured, cause not isolated (issue 25 report)."""
    env = gym.make("CoopImpedance-v1", n_arms=n_arms, arm_model="ideal", scenario="report_translation",
                   rest_reset=False).unwrapped
    env.physics.model.opt.tolerance = 1e-12
    env.physics.model.opt.iterations = 1000
    policy = IdealImpedancePolicy(load_ideal_config(f"ideal_{approach}"), n_arms)
    obs, _ = env.reset(seed=0)
    positions, wrenches = [], []
    for _ in range(round(horizon / env.dt)):
        obs, _, _, _, info = env.step(policy.act(obs))
        positions.append(env.physics.object_position().copy())
        wrenches.append(info["internal_wrench"])
    return np.array(positions), np.array(wrenches)


def test_configs_load_and_reject_unknown_keys(tmp_path: Path) -> None:
    """Both YAML configs load with their approach, and an unknown key is rejected."""
    assert load_ideal_config("ideal_nullspace").approach == "nullspace"
    assert load_ideal_config("ideal_allocator").approach == "allocator"
    bad = tmp_path / "bad.yaml"
    bad.write_text("approach: allocator\nstiffnes_rotation: 3.0\n")
    with pytest.raises(ConfigError, match="stiffnes_rotation"):
        load_ideal_config(bad)


@pytest.mark.parametrize("n_arms", [2, 4])
def test_pure_translation_approaches_agree(n_arms: int) -> None:
    """In pure translation both approaches give the same object pose (1e-9 m) and internal wrench (1e-6 N)."""
    a = rollout("report_translation", n_arms, "nullspace", 0.7, {})
    b = rollout("report_translation", n_arms, "allocator", 0.7, {})
    assert np.abs(a.p_object - b.p_object).max() < 1e-9
    assert np.abs(a.r_object - b.r_object).max() < 1e-9
    # Measured 2.4e-7 N (N = 2; 2.7e-7 N with the numpy controller) and 6.7e-7 N (N = 4): MuJoCo's
    # solver tolerance (1e-8) on the welds' 10 N constraint forces, see the next test and
    # docs/allocator_study.md.
    assert np.abs(a.h_def1 - b.h_def1).max() < 1e-6


def test_pure_translation_agree_to_1e9_with_tight_solver() -> None:
    """N = 2, solver tolerance 1e-12: pure-translation trajectories of both approaches agree to 1e-9."""
    p_a, h_a = _tight_solver_rollout(2, "nullspace", 0.7)
    p_b, h_b = _tight_solver_rollout(2, "allocator", 0.7)
    assert np.abs(p_a - p_b).max() < 1e-9
    assert np.abs(h_a - h_b).max() < 1e-9  # measured 6e-12 N


def test_pure_translation_four_arms_residual_with_tight_solver() -> None:
    """N = 4, solver tolerance 1e-12: a 3.4e-7 N residual remains (documented, cause not identified)."""
    p_a, h_a = _tight_solver_rollout(4, "nullspace", 0.7)
    p_b, h_b = _tight_solver_rollout(4, "allocator", 0.7)
    assert np.abs(p_a - p_b).max() < 1e-9
    assert 1e-8 < np.abs(h_a - h_b).max() < 1e-6


@pytest.mark.parametrize("n_arms", [3, 4])
def test_ideal_env_passes_check_env(n_arms: int) -> None:
    """N = 3 and N = 4 ideal envs pass Gymnasium's check_env (warnings as errors) and SB3's check_env."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make("CoopImpedance-v1", n_arms=n_arms, arm_model="ideal", scenario="report_rotation_step")
        # Rendering needs an OpenGL backend: tested headless in a subprocess by test_env.py.
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=True)
    assert env.action_space.shape == (6 * n_arms,)


def test_predict_batch_matches_act() -> None:
    """predict on a batch of two equal observations gives the clipped act() action for each."""
    env = gym.make("CoopImpedance-v1", n_arms=4, arm_model="ideal", scenario="report_rotation_step").unwrapped
    obs, _ = env.reset(seed=0)
    policy = IdealImpedancePolicy(IdealImpedanceConfig(approach="allocator"), 4)
    single = np.clip(policy.act(obs), -1.0, 1.0)
    batch, _ = policy.predict(np.stack([obs, obs]), episode_start=np.array([True, True]))
    assert batch.shape == (2, 24)
    np.testing.assert_allclose(batch, np.stack([single, single]), atol=1e-7)


def test_allocator_holds_internal_wrench_after_velocity_step() -> None:
    """After the raw velocity step the allocator's peak internal-force error is < 1/10 of the null space's."""
    peaks = {}
    for approach in ("nullspace", "allocator"):
        run = rollout("report_rotation_step", 4, approach, 0.8, {})
        after = run.t > 0.5
        dev = np.linalg.norm(run.h_def1[..., :3] - run.h_desired[..., :3], axis=2).max(axis=1)
        peaks[approach] = dev[after].max()
    # Measured (full study): 1.37 N against 0.034 N; the 2% band is 0.2 N.
    assert peaks["nullspace"] > 0.2 > peaks["allocator"]
    assert peaks["allocator"] < 0.1 * peaks["nullspace"]


def test_study_runs_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The study on a 0.3 s horizon writes study.json, study.md and four figures with the documented keys,
    with a progress bar over its 16 runs on stderr."""
    result = run_allocator_study(tmp_path, horizon=0.3, progress=True)
    err = capsys.readouterr().err
    assert "allocator study" in err and "16/16" in err
    data = json.loads((tmp_path / "study.json").read_text())
    assert data == json.loads(json.dumps(result))
    assert len(data["runs"]) == 4 * 2 * 2
    metric_keys = {
        "band_N",
        "settling_time_s",
        "peak_deviation_N",
        "peak_moment_deviation_Nm",
        "thd",
        "fundamental_N",
        "harmonics_N",
    }
    for run in data["runs"]:
        assert set(run["definition_1"]) == metric_keys == set(run["definition_2"])
        assert {"scenario", "n_arms", "approach", "analysis_start_s", "definition_gap_N"} <= set(run)
    assert "| report_rotation_step | 4 | allocator |" in (tmp_path / "study.md").read_text()
    for name in data["figures"]:
        assert (tmp_path / name).stat().st_size > 0


def test_env_reports_three_internal_wrench_definitions() -> None:
    """info carries definitions 1-3; for equal ideal EEs holding still, 1 and 2 agree and 3 adds the weight share."""
    from coop_envs.env import CoopImpedanceEnv

    env = CoopImpedanceEnv(
        scenario="report_translation", n_arms=4, arm_model="ideal", all_internal_wrench_definitions=True
    )
    policy = IdealImpedancePolicy(load_ideal_config("ideal_nullspace"), 4)
    obs, _ = env.reset(seed=0)
    for _ in range(300):  # the commanded motion starts at 0.5 s
        obs, _, _, _, info = env.step(policy.act(obs))
    d = info["internal_wrench_definitions"]
    np.testing.assert_allclose(d["nullspace"], info["internal_wrench"], atol=1e-12)
    np.testing.assert_allclose(d["gauss"], d["nullspace"], atol=1e-3)
    # Definition 3 counts the wrench that holds the object up as internal: each arm carries a quarter
    # of the sphere's weight along +x (gravity is -x), on top of the squeeze.
    f3 = d["reduced"].reshape(4, 6)[:, :3] - d["nullspace"].reshape(4, 6)[:, :3]
    np.testing.assert_allclose(f3[:, 0], 0.1 * 9.81 / 4, rtol=0.02)


@pytest.mark.parametrize("approach", ["nullspace", "allocator"])
def test_study_fused_run_is_bit_identical_to_python_loop(approach: str) -> None:
    """A study run (N = 4, time-variant rotation, 0.3 s): the compiled step in the fused loop gives exactly
    the Python loop's series; the numpy controller agrees to round-off (measured <= 3.5e-8 N over 0.5 s)."""
    runs = {path: rollout("report_rotation_timevariant", 4, approach, 0.3, {}, path)
            for path in ("fused", "python", "numpy")}
    fused, python, numpy_ = runs["fused"], runs["python"], runs["numpy"]
    assert len(fused.t) == 300
    for field in ("t", "h_def1", "h_def2", "h_desired", "p_object", "r_object"):
        np.testing.assert_array_equal(getattr(fused, field), getattr(python, field), err_msg=field)
        np.testing.assert_allclose(getattr(fused, field), getattr(numpy_, field), rtol=0, atol=1e-6, err_msg=field)
    assert (fused.position_error, fused.rotation_error) == (python.position_error, python.rotation_error)
    np.testing.assert_allclose(fused.p_object, numpy_.p_object, rtol=0, atol=1e-12)


@pytest.mark.parametrize("ee_state", ["rigid_grasp", "measured"])
def test_compiled_step_matches_numpy_controller(ee_state: str) -> None:
    """On the observations of a rotating 4-arm run, the compiled ideal_step's EE wrenches equal the numpy
    implementation's to 1e-12 relative (measured <= 1.7e-15), for both approaches and EE-state feedbacks."""
    from coop_envs.env import CoopImpedanceEnv

    env = CoopImpedanceEnv(n_arms=4, arm_model="ideal", scenario="report_rotation_timevariant")
    for approach in ("nullspace", "allocator"):
        cfg = dataclasses.replace(load_ideal_config(f"ideal_{approach}"), ee_state=ee_state)
        compiled, reference = IdealImpedancePolicy(cfg, 4), IdealImpedancePolicy(cfg, 4, compiled=False)
        obs, _ = env.reset(seed=0)
        for _ in range(200):
            u, u_ref = compiled.controller.compute(obs).copy(), reference.controller.compute(obs)
            assert np.abs(u - u_ref).max() <= 1e-12 * np.abs(u_ref).max()
            obs, *_ = env.step((u / compiled._scale).astype(np.float32))


@pytest.mark.parametrize("fast", [False, True])
def test_ideal_observation_is_one_instant(fast: bool) -> None:
    """The ideal arms' EE poses and twists are of qpos/qvel's instant, the object's (issue 25, item 6):
    after mj_step they equal the EE free joints' qpos (float32), and the EE-to-object offset is the
    captured grasp up to the welds' compliance. ``same_instant_ee=False`` keeps the v0 observation (EE
    pose of the previous mj_forward, up to 0.13 mm older)."""
    from coop_envs.env import CoopImpedanceEnv

    old_gap = 0.0
    for same in (True, False):
        env = CoopImpedanceEnv(arm_model="ideal", scenario="report_rotation_step", fast=fast, same_instant_ee=same)
        policy = IdealImpedancePolicy(load_ideal_config("ideal_nullspace"), 2)
        obs, _ = env.reset(seed=0)
        ph, lay = env.physics, env.obs_layout
        adr = [ph.model.jnt_qposadr[ph.model.body_jntadr[b]] for b in ph.ee_bodies]
        for _ in range(200):
            obs, *_ = env.step(policy.act(obs))
            qpos_pose = np.concatenate([ph.data.qpos[a:a + 3] for a in adr]).astype(np.float32)
            gap = np.abs(lay.get(obs, "ee_pos") - qpos_pose).max()
            if same:
                assert gap == 0.0
            else:
                old_gap = max(old_gap, float(gap))
    assert old_gap > 1e-5  # the v0 observation mixed instants


def _rotated_object_observation(n: int, rotvec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two float64 ideal-arm observations at rest, no feedforward inputs: the first with the object on its
    commanded pose (identity) and EEs on ±y grasps (the controller reads its grasp from it), the second
    with the object rotated by ``rotvec`` (commanded pose unchanged)."""
    from coop_envs.env import observation_layout
    from coop_envs.geometry import matrix_to_quat, rotvec_to_matrix

    lay = observation_layout(n, "ideal")
    obs = np.zeros(lay.size)
    p_o = np.array([-0.4, 0.0, 0.2])
    grasps = np.array([[0.0, 0.1 * (1 - 2 * (i % 2)), 0.0] for i in range(n)])
    obs[lay.slices["ref_pos"]] = p_o
    obs[lay.slices["ref_rot"]] = np.eye(3).ravel()
    obs[lay.slices["object_pos"]] = p_o
    obs[lay.slices["object_quat"]] = [1.0, 0.0, 0.0, 0.0]
    obs[lay.slices["ee_pos"]] = (p_o + grasps).ravel()
    obs[lay.slices["ee_quat"]] = np.tile([1.0, 0.0, 0.0, 0.0], n)
    rotated = obs.copy()
    rotated[lay.slices["object_quat"]] = matrix_to_quat(rotvec_to_matrix(rotvec))
    return obs, rotated


@pytest.mark.parametrize("angle", [0.3, 2.6])
def test_ideal_orientation_error_log_map_matches_scipy(angle: float) -> None:
    """The ideal impedance's stiffness moment with ``orientation_error: log`` is -K_r theta axis of R R_d^T
    (SciPy's rotation vector), on the compiled and the numpy path, also beyond pi/2 where the thesis's
    sin(theta) axis form shrinks (and reverses its growth); the default stays the thesis's form."""
    from scipy.spatial.transform import Rotation

    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    first, rotated = _rotated_object_observation(2, angle * axis)
    base = dataclasses.replace(load_ideal_config("ideal_nullspace"), object_mass=0.0)
    assert base.orientation_error == "thesis"
    rotvec = Rotation.from_rotvec(angle * axis).as_rotvec()  # of R R_d^T = R_o R_c^T, R_c = I
    expected = {"log": -base.stiffness_rotation * rotvec,
                "thesis": -base.stiffness_rotation * np.sin(angle) * axis}
    for form, moment in expected.items():
        cfg = dataclasses.replace(base, orientation_error=form)
        for compiled in (True, False):
            ctrl = IdealImpedancePolicy(cfg, 2, compiled=compiled).controller
            ctrl.compute(first)
            u = ctrl.compute(rotated).reshape(2, 6)
            for i in range(2):
                np.testing.assert_allclose(u[i, 3:], moment, rtol=0, atol=1e-9, err_msg=f"{form} {compiled} {i}")
    with pytest.raises(ConfigError, match="orientation_error: expected 'thesis' or 'log', got 'quat'"):
        dataclasses.replace(base, orientation_error="quat")


def test_ideal_thesis_orientation_error_is_bit_identical_to_t3_13() -> None:
    """The default (thesis) form is exactly the kernel's T3.13 error: at rest, no feedforward, the compiled
    step's moment is -K_r orientation_error3(R_d, R) to the bit, for each arm of a 4-arm grasp."""
    from coop_envs.baselines.kernel import mm3, orientation_error3, unit_quat_rot3

    first, rotated = _rotated_object_observation(4, np.array([0.4, -0.2, 0.7]))
    cfg = dataclasses.replace(load_ideal_config("ideal_nullspace"), object_mass=0.0)
    ctrl = IdealImpedancePolicy(cfg, 4).controller
    ctrl.compute(first)
    u = ctrl.compute(rotated).reshape(4, 6)
    r_o = unit_quat_rot3(*rotated[ctrl.layout.slices["object_quat"]])
    for i in range(4):
        rot_i = tuple(ctrl.grasp_rot[i].ravel())
        r, r_d = mm3(r_o, rot_i), mm3(tuple(np.eye(3).ravel()), rot_i)  # rigid-grasp EE and desired rotations
        assert np.array_equal(u[i, 3:], -cfg.stiffness_rotation * np.array(orientation_error3(r_d, r)))


def test_definition2_pairs_wrenches_with_their_instants_positions() -> None:
    """Definition 2 pairs the (one step old) wrench sensors with the EE positions of their instant: with
    the v1 same-instant observation those of the previous observation, with v0 the observation's own.
    Both give the same series to the bit (time-variant rotation, allocator, 0.3 s); pairing v1's
    positions of the next instant instead made the allocator's def. 2 peak 3.63 mN where it is 0.38 mN."""
    v1 = rollout("report_rotation_timevariant", 2, "allocator", 0.3, {}, "fused")
    v0 = rollout("report_rotation_timevariant", 2, "allocator", 0.3, {}, "fused", {"same_instant_ee": False})
    np.testing.assert_array_equal(v1.h_def1, v0.h_def1)
    np.testing.assert_array_equal(v1.h_def2, v0.h_def2)
