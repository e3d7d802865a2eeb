"""The cascade controller: reproduction of the thesis's scenarios and the controller's identities."""

from __future__ import annotations

import dataclasses
import functools
import json

import numpy as np
import pytest
from coop_envs.baselines import CascadePolicy, load_controller_config
from coop_envs.baselines.cascade import impedance_tuning
from coop_envs.baselines.config import CascadeConfig
from coop_envs.baselines.evaluate import metrics, rollout

from coop_envs.arm_model import ArmModel
from coop_envs.config import from_dict
from coop_envs.env import CoopImpedanceEnv
from coop_envs.errors import ConfigError
from coop_envs.geometry import grasp_matrix
from coop_envs.scenarios import load_scenario


@functools.cache
def run(scenario: str, controller: str | None = None) -> dict[str, float]:
    """Metrics of one seeded episode of the cascade (cached: scenarios are shared by tests)."""
    env = CoopImpedanceEnv(scenario=scenario)
    name = controller or env.scenario.controller
    r = rollout(env, CascadePolicy(load_controller_config(name)), 0)
    c = env.scenario.contact
    return metrics(r, c.ramp.start if c else None)


def test_free_motion_pose_errors_converge() -> None:
    """Free motion: every loop configuration drives the object pose error to zero, grasp intact."""
    for sc in ("free_motion_motion_only", "free_motion_internal", "free_motion_gains_x10", "free_motion_stiff"):
        m = run(sc)
        assert m["position_error_final"] < 2e-4 and m["rotation_error_final"] < 2e-3, (sc, m)
        assert not m["terminated"] and m["grasp_drift_ok"]


def test_internal_impedance_reduces_internal_wrench() -> None:
    """Internal wrench: motion-only > with internal impedance, which converges to zero."""
    mo, mi = run("free_motion_motion_only"), run("free_motion_internal")
    assert mo["internal_force_peak"] > 10 * mi["internal_force_peak"]
    assert mo["internal_moment_peak"] > mi["internal_moment_peak"]
    assert mi["internal_force_rms_settled"] < 0.01 and mo["internal_force_rms_settled"] > 0.1


def test_gain_variants_raise_internal_wrench() -> None:
    """Gains x10 (fig. 4.7) and S_i0 = 2000 (fig. 4.8) give larger internal forces than nominal (4.6)."""
    nominal = run("free_motion_internal")["internal_force_peak"]
    assert run("free_motion_gains_x10")["internal_force_peak"] > 2 * nominal
    assert run("free_motion_stiff")["internal_force_peak"] > 2 * nominal


def test_compression_converges_to_2n() -> None:
    """Fig. 4.9: the desired 2 N squeeze is reached: internal force error vanishes."""
    m = run("compression_2n")
    assert m["internal_force_error_final"] < 0.01
    assert abs(m["internal_force_rms_settled"] - 2.0) < 0.01


def test_tension_converges() -> None:
    """The sign test of controllers.md §2: a desired tension (negative squeeze) is reached too."""
    src = load_scenario("compression_2n")
    cfg = dataclasses.replace(src, internal_wrench=dataclasses.replace(src.internal_wrench, squeeze=-2.0))
    env = CoopImpedanceEnv(scenario="compression_2n")
    env._set_scenario(cfg)
    r = rollout(env, CascadePolicy(load_controller_config("motion_internal")), 0)
    f1 = r.internal_wrench[-1, :3]
    assert f1[1] == pytest.approx(2.0, abs=0.01)  # arm 1 (+y side) pulls the object towards +y


def test_disturbance_rejected() -> None:
    """Fig. 4.10: pose errors converge and the internal wrench stays near zero under the sines."""
    m = run("disturbance")
    assert m["position_error_final"] < 5e-4
    assert m["internal_force_rms_settled"] < 0.05


def test_wall_all_loops_reaches_5n_better_than_motion_only() -> None:
    """Figs. 5.3/5.4: all loops reach 5 N with less overshoot and shorter settling than motion-only."""
    mo, al = run("wall_motion_only"), run("wall_all_loops")
    assert al["contact_force_steady_state_error"] < 0.05
    assert al["contact_force_overshoot_pct"] < mo["contact_force_overshoot_pct"]
    settle_mo = mo["contact_force_settling_time"]
    assert np.isnan(settle_mo) or al["contact_force_settling_time"] < settle_mo
    assert al["internal_force_rms_settled"] < 0.01 < mo["internal_force_rms_settled"]


def test_underdamped_object_impedance_converges() -> None:
    """Fig. D.3: underdamped object impedance: contact force and internal wrench still converge."""
    m = run("wall_underdamped")
    assert m["contact_force_steady_state_error"] < 0.05 and m["internal_force_rms_settled"] < 0.01


def test_motion_loop_error_dynamics() -> None:
    """Motion-only free start: the object error follows x'' + K_v x' + K_p x = 0 (T3.23)."""
    env = CoopImpedanceEnv(scenario="free_motion_motion_only")
    r = rollout(env, CascadePolicy(load_controller_config("motion_only")), 0)
    t = r.time
    sel = t < 0.1  # before the commanded motion starts: pure decay of the 5 mm initial offset
    # Analytic solution with x(0) = -5 mm (error = commanded - actual), x'(0) = 0: zeta = 0.6, wn = 10 rad/s.
    wn, z = 10.0, 0.6
    wd = wn * np.sqrt(1 - z**2)
    x = -0.005 * np.exp(-z * wn * t) * (np.cos(wd * t) + z * wn / wd * np.sin(wd * t))
    assert np.max(np.abs(r.object_position_error[sel, 0] - x[sel])) < 1.5e-4


def test_internal_wrench_in_null_space_and_opposite() -> None:
    """T3.43: the controller's internal wrench lies in Ker(G); for two arms f_I2 = -f_I1."""
    env = CoopImpedanceEnv(scenario="free_motion_motion_only")
    pol = CascadePolicy(load_controller_config("motion_only"))
    obs, _ = env.reset(seed=0)
    for _ in range(200):
        obs, *_ = env.step(pol.act(obs))
    ph = env.physics
    g = grasp_matrix(ph.grasp_points() - ph.object_position())
    h = env.true_internal_wrench()
    assert np.abs(h).max() > 1e-3  # motion-only: a real internal wrench has built up
    assert np.abs(g @ h).max() < 1e-9
    assert np.allclose(h[6:9], -h[0:3], atol=1e-9)


def test_tuning_identities() -> None:
    """T4.14-T4.17: D = Q Q^T and the decoupled eigenfrequencies are sqrt(S_i0)."""
    arm = ArmModel(CascadeConfig().arm, np.array([0.0, 0.21, 0.0]), np.array([-9.81, 0.0, 0.0]))
    q0 = np.array([-0.22, -0.2, -0.15, 0.24, 0.35, 1.65])
    lam = arm.ee_inertia(q0)
    s0 = np.array([100.0, 200.0, 300.0, 400.0, 500.0, 600.0])
    d, s, _ = impedance_tuning(lam, s0, np.ones(6), 1.0)
    q = np.linalg.cholesky(d)
    assert np.allclose(q @ q.T, lam)
    eig = np.sort(np.linalg.eigvals(np.linalg.solve(d, s)).real)
    assert np.allclose(np.sqrt(eig), np.sqrt(np.sort(s0)), rtol=1e-9)


def test_predict_batch_equals_act() -> None:
    """predict on a batch of observations equals act on each observation."""
    envs = [CoopImpedanceEnv(scenario=s) for s in ("wall_all_loops", "free_motion_internal")]
    obs = np.stack([e.reset(seed=k)[0] for k, e in enumerate(envs)])
    cfg = load_controller_config("all_loops")
    batch, _ = CascadePolicy(cfg).predict(obs, episode_start=np.array([True, True]))
    for k in range(2):
        single = CascadePolicy(cfg).act(obs[k])
        assert np.allclose(batch[k], np.clip(single, -1, 1), atol=1e-6)


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"motion": {"kp": [100, 100, 100, 100, -1, 100]}}, "motion.kp"),
        ({"object": {"stiffness_net": [98.7, 98.7, 0.0, 98.7, 98.7, 98.7]}}, "object.stiffness_net"),
        ({"internal": {"b0": [1, 1, 1, 1, 1, 0]}}, "internal.b0"),
        ({"gains": {}}, "gains"),
    ],
)
def test_bad_controller_config_rejected(data: dict, field: str) -> None:
    """A non-positive-definite gain, a non-PD S_o - S_env or an unknown key is rejected, naming it."""
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        from_dict(CascadeConfig, data)


def test_near_singular_jacobian_no_nan() -> None:
    """A near-singular arm (wrist pitch at 90 deg) gets finite torques from the damped inverse."""
    from coop_envs.baselines.cascade import CascadeController

    env = CoopImpedanceEnv(scenario="free_motion_motion_only")
    obs, _ = env.reset(seed=0)
    ctrl = CascadeController(load_controller_config("motion_only"), 2)
    ctrl.compute(obs)
    o = obs.copy()
    q = env.obs_layout.slices["q"]
    o[q.start + 4] = np.pi / 2  # arm 1 wrist pitch: J4 and J6 align
    tau = ctrl.compute(o)
    assert np.isfinite(tau).all() and ctrl.singular_steps == 1


def test_cli_evaluate_writes_files(tmp_path) -> None:
    """coop-envs evaluate writes metrics.json with the documented keys, the series and the figure."""
    from coop_envs.cli import main

    assert main(["evaluate", "--scenario", "free_motion_internal", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("internal_force_peak", "internal_moment_rms", "position_error_final", "contact_force_overshoot_pct",
                "contact_force_settling_time", "contact_force_steady_state_error", "peak_torque", "grasp_drift_ok"):
        assert key in doc["metrics"]
    assert (tmp_path / "timeseries.npz").stat().st_size > 0 and (tmp_path / "figure.png").stat().st_size > 0


@pytest.mark.parametrize("n_arms", [3, 4])
def test_cascade_generalises_to_n_philips_arms(n_arms: int) -> None:
    """N Philips arms around the sphere: the cascade reaches the 2 N squeeze and the commanded pose."""
    env = CoopImpedanceEnv(n_arms=n_arms, scenario="compression_2n")
    cfg = dataclasses.replace(load_controller_config("motion_internal"), base_positions=env.scene.base_positions)
    m = metrics(rollout(env, CascadePolicy(cfg, n_arms), 0), None)
    assert m["internal_force_error_final"] < 0.01 and m["position_error_final"] < 2e-4
    assert not m["terminated"] and m["grasp_drift_ok"]


def test_kernel_geometry_matches_reference() -> None:
    """The compiled kernel's e, L, L_dot and Rodrigues equal their sum-of-columns definitions (T3.13,
    T3.16) and finite differences."""
    from coop_envs.baselines import kernel

    from coop_envs import geometry as geo

    def skew(x: np.ndarray) -> np.ndarray:
        return np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])

    def e_def(ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
        return 0.5 * sum(np.cross(ra[:, k], rb[:, k]) for k in range(3))

    def l_def(ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
        return -0.5 * sum(skew(rb[:, k]) @ skew(ra[:, k]) for k in range(3))

    rng = np.random.default_rng(3)
    eps = 1e-6
    for _ in range(20):
        ra, rb = geo.rotvec_to_matrix(rng.normal(size=3)), geo.rotvec_to_matrix(rng.normal(size=3))
        wa, wb, rv = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(kernel.orientation_error3(ra, rb), e_def(ra, rb), atol=1e-14)
        np.testing.assert_allclose(geo.orientation_error(ra, rb), e_def(ra, rb), atol=1e-14)
        np.testing.assert_allclose(kernel.error_jacobian3(ra, rb), l_def(ra, rb), atol=1e-14)
        np.testing.assert_allclose(kernel.rodrigues3(rv), geo.rotvec_to_matrix(rv), atol=1e-14)
        np.testing.assert_allclose(geo.matrix_to_rotvec(kernel.rodrigues3(rv * 0.3)), rv * 0.3, atol=1e-12)
        ra_p, rb_p = geo.rotvec_to_matrix(eps * wa) @ ra, geo.rotvec_to_matrix(eps * wb) @ rb
        ra_m, rb_m = geo.rotvec_to_matrix(-eps * wa) @ ra, geo.rotvec_to_matrix(-eps * wb) @ rb
        l_dot = (l_def(ra_p, rb_p) - l_def(ra_m, rb_m)) / (2 * eps)
        np.testing.assert_allclose(kernel.error_jacobian_dot3(ra, rb, wa, wb), l_dot, atol=1e-8)
        e_dot = (e_def(ra_p, rb_p) - e_def(ra_m, rb_m)) / (2 * eps)  # d/dt e = L^T w_b - L w_a
        lm = kernel.error_jacobian3(ra, rb)
        np.testing.assert_allclose(e_dot, lm.T @ wb - lm @ wa, atol=1e-8)
